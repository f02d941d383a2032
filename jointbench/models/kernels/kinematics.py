"""Compiled forward kinematics of many states (:func:`forward_kinematics`).

The numpy reference: :func:`jointbench.models.kinematics.forward_kinematics`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import (
    ATTACH_ORDER,
    BLOCK,
    CACHE,
    REV_AXES,
    as_states,
    checked_out,
    load_block,
    mv,
    rotate,
    rotmat,
    store_block,
)
from jointbench.models.skeleton import (
    N_OBS,
    Skeleton,
)


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def limb_points(rt, c, p0: float, p1: float, p2: float, angle: float):
    """Shoulder/hip, elbow/knee and hand/foot (9-tuple) of one limb.

    ``rt`` is the trunk's rotation (9-tuple), ``c`` the limb's constants (attachment,
    upper bone, lower bone, revolute axis: 12-tuple), ``p`` its 3-DOF joint's rotation
    vector and ``angle`` its 1-DOF joint's. The chain of ``kinematics._chain`` associated
    to the right, so only matrix-vector products remain:
    ``p_dist = p_mid + R_trunk (R_prox (R_rev b_lower))``.
    """
    q0, q1, q2 = mv(rt, c[0], c[1], c[2])
    rp = rotmat(p0, p1, p2)
    u0, u1, u2 = mv(rp, c[3], c[4], c[5])
    u0, u1, u2 = mv(rt, u0, u1, u2)
    l0, l1, l2 = rotate(angle * c[9], angle * c[10], angle * c[11], c[6], c[7], c[8])
    l0, l1, l2 = mv(rp, l0, l1, l2)
    l0, l1, l2 = mv(rt, l0, l1, l2)
    m0 = q0 + u0
    m1 = q1 + u1
    m2 = q2 + u2
    return q0, q1, q2, m0, m1, m2, m0 + l0, m1 + l1, m2 + l2


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def limb_constants(chain: np.ndarray, k: int):
    """Row ``k`` of the (4, 12) chain constants as a tuple (a value LLVM keeps in registers)."""
    r = chain[k]
    return (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _store9(pts: np.ndarray, o: int, i: int, p) -> None:
    """``pts[(o + r) * B + i] = p[r]`` for r < 9, spelled out.

    (A loop over a tuple indexed at run time becomes a switch, which stops the vectoriser.)
    """
    b = BLOCK
    pts[o * b + i] = p[0]
    pts[(o + 1) * b + i] = p[1]
    pts[(o + 2) * b + i] = p[2]
    pts[(o + 3) * b + i] = p[3]
    pts[(o + 4) * b + i] = p[4]
    pts[(o + 5) * b + i] = p[5]
    pts[(o + 6) * b + i] = p[6]
    pts[(o + 7) * b + i] = p[7]
    pts[(o + 8) * b + i] = p[8]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def fk_block(states: np.ndarray, count: int, chain: np.ndarray, pts: np.ndarray) -> None:
    """Forward kinematics of a block: states (19 x B) to points (36 x B)."""
    limb0 = limb_constants(chain, 0)
    limb1 = limb_constants(chain, 1)
    limb2 = limb_constants(chain, 2)
    limb3 = limb_constants(chain, 3)
    b = BLOCK
    for i in range(count):
        rt = rotmat(states[i], states[b + i], states[2 * b + i])
        p = limb_points(
            rt, limb0, states[3 * b + i], states[4 * b + i], states[5 * b + i], states[6 * b + i]
        )
        _store9(pts, 0, i, p)
        p = limb_points(
            rt, limb1, states[7 * b + i], states[8 * b + i], states[9 * b + i], states[10 * b + i]
        )
        _store9(pts, 9, i, p)
        p = limb_points(
            rt,
            limb2,
            states[11 * b + i],
            states[12 * b + i],
            states[13 * b + i],
            states[14 * b + i],
        )
        _store9(pts, 18, i, p)
        p = limb_points(
            rt,
            limb3,
            states[15 * b + i],
            states[16 * b + i],
            states[17 * b + i],
            states[18 * b + i],
        )
        _store9(pts, 27, i, p)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fk_kernel(thetas, chain, out):
    states = np.empty(19 * BLOCK)
    pts = np.empty(36 * BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_block(thetas, start, count, states)
        fk_block(states, count, chain, pts)
        store_block(pts, start, count, out)


#: ``limbs`` levels of :func:`forward_kinematics_some`, per limb: none of its points,
#: its attachment (shoulder or hip) only, or all three of its points.
SKIP, ATTACHMENT, WHOLE = 0, 1, 2


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _rt_tuple(rts: np.ndarray, i: int):
    b = BLOCK
    return (
        rts[i], rts[b + i], rts[2 * b + i], rts[3 * b + i], rts[4 * b + i],
        rts[5 * b + i], rts[6 * b + i], rts[7 * b + i], rts[8 * b + i],
    )  # fmt: skip


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fk_some_kernel(thetas, chain, limbs, out):
    """``_fk_kernel`` computing per limb only what ``limbs`` (4,) asks; the rest is NaN.

    The same operations as :func:`fk_block` on what it computes (equal bit for bit): the
    trunk's rotation once per particle (kept in ``rts``), then limb by limb.
    """
    b = BLOCK
    states = np.empty(19 * b)
    rts = np.empty(9 * b)
    pts = np.full(36 * b, np.nan)  # rows of skipped points stay NaN
    n = thetas.shape[0]
    for start in range(0, n, b):
        count = min(b, n - start)
        load_block(thetas, start, count, states)
        block_points_some(states, count, chain, limbs, rts, pts)
        store_block(pts, start, count, out)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def block_points_some(states, count: int, chain, limbs, rts, pts) -> None:
    """A loaded block's points of the limbs ``limbs`` asks for, into ``pts`` (row
    ``3k + c``: coordinate c of point k); the other rows are left as they are.

    The trunk's rotation once per particle (kept in ``rts``, 9 rows), then limb by limb.
    Shared by :func:`_fk_some_kernel` and the fused FK + likelihood kernel
    (:mod:`jointbench.models.kernels.points`).
    """
    block_trunk_rotations(states, count, rts)
    block_limb_points(states, count, chain, limbs, rts, pts)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def block_trunk_rotations(states, count: int, rts) -> None:
    """The trunk's rotation of each particle of a loaded block, into ``rts`` (9 rows)."""
    b = BLOCK
    for i in range(count):
        rt = rotmat(states[i], states[b + i], states[2 * b + i])
        for j in range(9):
            rts[j * b + i] = rt[j]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def block_limb_points(states, count: int, chain, limbs, rts, pts) -> None:
    """:func:`block_points_some` after the trunk's rotations (``rts``, however got:
    computed by :func:`block_trunk_rotations` or carried from an earlier stage)."""
    b = BLOCK
    for k in range(4):
        level = limbs[k]
        if level == SKIP:
            continue
        c = limb_constants(chain, k)
        s = 3 + 4 * k  # the limb's 3-DOF joint; its 1-DOF joint follows (_LAYOUT)
        o = 9 * k
        if level == ATTACHMENT:
            for i in range(count):
                q0, q1, q2 = mv(_rt_tuple(rts, i), c[0], c[1], c[2])
                pts[o * b + i] = q0
                pts[(o + 1) * b + i] = q1
                pts[(o + 2) * b + i] = q2
        else:
            for i in range(count):
                p = limb_points(
                    _rt_tuple(rts, i),
                    c,
                    states[s * b + i],
                    states[(s + 1) * b + i],
                    states[(s + 2) * b + i],
                    states[(s + 3) * b + i],
                )
                _store9(pts, o, i, p)


def limb_levels(points: np.ndarray) -> np.ndarray:
    """The ``limbs`` levels (4,) that compute ``points`` (indices into the 12)."""
    chosen = np.zeros(12, dtype=bool)
    chosen[np.asarray(points, dtype=np.int64)] = True
    by_limb = chosen.reshape(4, 3)  # skeleton.POINTS: per limb attachment, middle, distal
    levels = np.where(by_limb[:, 1:].any(axis=1), WHOLE, np.where(by_limb[:, 0], ATTACHMENT, SKIP))
    return levels.astype(np.int64)


def forward_kinematics_some(
    skeleton: Skeleton,
    thetas: np.ndarray,
    limbs: np.ndarray,
    out: np.ndarray | None = None,
    chain: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`forward_kinematics` of some points only, equal to it bit for bit on them.

    Partitioned sampling weighs a stage by a few points (a limb's, or the trunk's four
    attachments): this spares the rest of the chain.

    Parameters
    ----------
    skeleton : Skeleton
    thetas : array, shape (N, 19)
    limbs : array of int, shape (4,)
        Per limb (``skeleton.LIMBS`` order) :data:`SKIP`, :data:`ATTACHMENT` or
        :data:`WHOLE` (:func:`limb_levels` of the points wanted).
    out : array, shape (N, 36), optional
    chain : array, shape (4, 12), optional
        :func:`chain_constants` of ``skeleton``, for a caller that keeps it (it is
        constant per skeleton, and building it cost a fifth of the call).

    Returns
    -------
    array, shape (N, 36)
        Metres, as :func:`forward_kinematics` on the computed points; NaN on the others.
    """
    thetas = as_states(thetas)
    limbs = np.ascontiguousarray(limbs, dtype=np.int64)
    if limbs.shape != (4,):
        raise ValueError(f"limbs must have shape (4,), got {limbs.shape}")
    out = checked_out(out, (thetas.shape[0], N_OBS))
    if chain is None:
        chain = chain_constants(skeleton)
    elif chain.shape != (4, 12) or chain.dtype != np.float64 or not chain.flags.c_contiguous:
        raise ValueError("chain must be chain_constants(skeleton), a (4, 12) float64 array")
    _fk_some_kernel(thetas, chain, limbs, out)
    return out


def chain_constants(skeleton: Skeleton) -> np.ndarray:
    """Per limb (``LIMBS`` order): attachment, upper bone, lower bone, revolute axis, (4, 12)."""
    bones = skeleton.bone_vectors
    attach = skeleton.attachment_array[ATTACH_ORDER]
    chain = np.concatenate([attach, bones[0::2], bones[1::2], REV_AXES], axis=1)
    return np.ascontiguousarray(chain, dtype=np.float64)


def forward_kinematics(
    skeleton: Skeleton, thetas: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Tracked points relative to the trunk joint: the compiled ``kinematics.forward_kinematics``.

    Parameters
    ----------
    skeleton : Skeleton
    thetas : array, shape (N, 19)
        States (radians).
    out : array, shape (N, 36), optional
        Where to write the result (C-contiguous float64).

    Returns
    -------
    array, shape (N, 36)
        Metres, body frame, ``skeleton.POINTS`` order, x/y/z per point.
    """
    thetas = as_states(thetas)
    out = checked_out(out, (thetas.shape[0], N_OBS))
    _fk_kernel(thetas, chain_constants(skeleton), out)
    return out
