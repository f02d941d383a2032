"""Compiled anatomical-space range-of-motion check of many states.

Reference: ``RangeOfMotion.within(θ, "anatomical")`` (:mod:`jointbench.models.limits`):
each 3-DOF attitude vector is brought to an angle in [0, pi]
(``limits.canonical_attitude``); the trunk's and the hips' are then read as Z-X'-Y''
angles (``limits.zxy_angles``, the left hip mirrored first), the shoulders keep their
attitude components, the 1-DOF joints their angle; every value is compared with
``rom.anatomical_lower`` / ``rom.anatomical_upper``. NaN is outside.

The decisions must be the reference's (a flipped one redraws a particle and changes
the random stream from there on). Blocks of 64 states are checked branch-free with the
libm-free polynomials of :mod:`jointbench.models.kernels.scalar`, which LLVM
vectorises (a first version calling libm's ``atan2``, ``sin`` and ``cos`` per state
spent 80% of its time there, and still differed from numpy's SIMD functions by an ulp
on a bound). A state with an angle within ``_UNSURE`` of a bound or of the +-pi seam,
an attitude beyond 3 rad or below 1e-5 rad, or near gimbal lock is left undecided and
handed to the numpy reference, so every decision is the reference's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import (
    BLOCK,
    CACHE,
    as_states,
    atan2_nonneg,
    load_block,
    load_columns,
    rodrigues_coefficients,
    select_float,
)
from jointbench.models.limits import RangeOfMotion
from jointbench.models.skeleton import JOINT_SLICES

#: Radians: a polynomial angle this close to a bound is left to the reference. The
#: polynomials' angles are within about 1e-15 rad of libm's and numpy's, so a margin a
#: million times larger cannot let a decision differ.
_UNSURE = 1e-9
#: The kernel's codes per state.
OUTSIDE, INSIDE, UNDECIDED = 0, 1, 2


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _atan2(y: float, x: float) -> float:
    """``atan2`` from the polynomial ``atan2_nonneg``, branch-free (NaN for (0, 0))."""
    a = atan2_nonneg(abs(y), abs(x))
    a = select_float(x < 0.0, math.pi - a, a)
    return select_float(y < 0.0, -a, a)


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _far(value: float, lo: float, hi: float) -> bool:
    """Whether an approximate angle is farther than ``_UNSURE`` from both bounds and
    from the +-pi seam where atan2 jumps (False for NaN)."""
    return (
        (abs(value - lo) > _UNSURE)
        & (abs(value - hi) > _UNSURE)
        & (abs(abs(value) - math.pi) > _UNSURE)
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _fast_zxy(states, i: int, s: int, sign: float, lower, upper):
    """(inside, sure) of joint s..s+2 of block row i, polynomials only (vectorisable).

    ``sure`` is False where the exact path must decide: an angle beyond 3 rad (its
    canonical wrap), below 1e-5 rad (the reference's series), near gimbal lock, or an
    anatomical angle near a bound or the seam.
    """
    b = BLOCK
    x = states[s * b + i] * sign
    y = states[(s + 1) * b + i] * sign
    z = states[(s + 2) * b + i]
    t2 = x * x + y * y + z * z
    a, c = rodrigues_coefficients(t2)
    diag = 1.0 - c * t2
    r01 = -a * z + c * x * y
    r11 = diag + c * y * y
    r20 = -a * y + c * z * x
    r21 = a * x + c * z * y
    r22 = diag + c * z * z
    cos_d = math.sqrt(r01 * r01 + r11 * r11)
    flexion = _atan2(-r01, r11)
    adduction = _atan2(r21, cos_d)
    rotation = _atan2(-r20, r22)
    sure = (
        (t2 > 1e-10)
        & (t2 < 9.0)
        & (cos_d > 1e-6)
        & _far(flexion, lower[s], upper[s])
        & _far(adduction, lower[s + 1], upper[s + 1])
        & _far(rotation, lower[s + 2], upper[s + 2])
    )
    inside = (
        (flexion >= lower[s])
        & (flexion <= upper[s])
        & (adduction >= lower[s + 1])
        & (adduction <= upper[s + 1])
        & (rotation >= lower[s + 2])
        & (rotation <= upper[s + 2])
    )
    return inside, sure


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _fast_box3(states, i: int, s: int, lower, upper):
    """(inside, sure) of a shoulder's attitude components; unsure beyond 3 rad (wrap)."""
    b = BLOCK
    v0 = states[s * b + i]
    v1 = states[(s + 1) * b + i]
    v2 = states[(s + 2) * b + i]
    sure = v0 * v0 + v1 * v1 + v2 * v2 < 9.0
    inside = (
        (v0 >= lower[s])
        & (v0 <= upper[s])
        & (v1 >= lower[s + 1])
        & (v1 <= upper[s + 1])
        & (v2 >= lower[s + 2])
        & (v2 <= upper[s + 2])
    )
    return inside, sure


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _fast_range1(states, i: int, r: int, lower, upper) -> bool:
    v = states[r * BLOCK + i]
    return (v >= lower[r]) & (v <= upper[r])


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _fast_block(states, count: int, lower, upper, inside, sure) -> None:
    """``inside``/``sure`` (1.0 or 0.0) of the block's rows, branch-free per row.

    The layout is spelled out (trunk and hips Z-X'-Y'', the left hip mirrored,
    shoulders as boxes, the 1-DOF joints as ranges; ``kernels.scalar`` guards it).
    """
    for i in range(count):
        in_t, ok_t = _fast_zxy(states, i, 0, 1.0, lower, upper)
        in_rs, ok_rs = _fast_box3(states, i, 3, lower, upper)
        in_ls, ok_ls = _fast_box3(states, i, 7, lower, upper)
        in_rh, ok_rh = _fast_zxy(states, i, 11, 1.0, lower, upper)
        in_lh, ok_lh = _fast_zxy(states, i, 15, -1.0, lower, upper)
        ones = (
            _fast_range1(states, i, 6, lower, upper)
            & _fast_range1(states, i, 10, lower, upper)
            & _fast_range1(states, i, 14, lower, upper)
            & _fast_range1(states, i, 18, lower, upper)
        )
        inside[i] = select_float(in_t & in_rs & in_ls & in_rh & in_lh & ones, 1.0, 0.0)
        sure[i] = select_float(ok_t & ok_rs & ok_ls & ok_rh & ok_lh, 1.0, 0.0)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _store_codes(inside, sure, start: int, count: int, out) -> int:
    """A block's codes into ``out[start:start + count]``; returns how many are undecided."""
    undecided = 0
    for i in range(count):
        code = INSIDE if inside[i] != 0.0 else OUTSIDE
        if sure[i] != 0.0:
            out[start + i] = code
        else:
            out[start + i] = UNDECIDED
            undecided += 1
    return undecided


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _anatomical_codes_kernel(thetas, lower, upper, out) -> int:
    """``out[i]``: the code of state i; returns how many are ``UNDECIDED``."""
    undecided = 0
    states = np.empty(19 * BLOCK)
    inside = np.empty(BLOCK)
    sure = np.empty(BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_block(thetas, start, count, states)
        _fast_block(states, count, lower, upper, inside, sure)
        undecided += _store_codes(inside, sure, start, count, out)
    return undecided


def within_anatomical(thetas: np.ndarray, rom: RangeOfMotion) -> np.ndarray:
    """Whether each state is inside the ranges of motion in the anatomical space.

    ``rom.within(thetas, "anatomical")``, compiled: the states the polynomial path
    leaves undecided (module docstring; a few in a thousand near the limits) are
    decided by ``rom.within`` itself.

    Parameters
    ----------
    thetas : array, shape (N, 19)
        States, radians.
    rom : RangeOfMotion
        Its ``anatomical_lower`` / ``anatomical_upper`` (19,), radians.

    Returns
    -------
    array of bool, shape (N,)
    """
    thetas = as_states(thetas)
    codes = np.empty(thetas.shape[0], dtype=np.int8)
    count = _anatomical_codes_kernel(thetas, rom.anatomical_lower, rom.anatomical_upper, codes)
    out = codes == INSIDE
    if count:  # a few in a thousand near the limits
        undecided = np.flatnonzero(codes == UNDECIDED)
        out[undecided] = rom.within(thetas[undecided], "anatomical")
    return out


# --- some joints only (the partitioned stages: issue 16) -------------------------------


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _fast_block_some(states, count: int, lower, upper, joints, inside, sure) -> None:
    """:func:`_fast_block` over the joints flagged in ``joints`` (9, skeleton order).

    Joint by joint over the block's rows (each inner loop branch-free, as above), so a
    stage that moves one limb checks that limb's one or two joints instead of nine.
    """
    for i in range(count):
        inside[i] = 1.0
        sure[i] = 1.0
    for joint in range(9):
        if joints[joint] == 0:
            continue
        if joint == 0 or joint == 5 or joint == 7:  # trunk, hips: Z-X'-Y'' (left mirrored)
            s = 0 if joint == 0 else (11 if joint == 5 else 15)
            sign = -1.0 if joint == 7 else 1.0
            for i in range(count):
                a, b = _fast_zxy(states, i, s, sign, lower, upper)
                inside[i] *= select_float(a, 1.0, 0.0)
                sure[i] *= select_float(b, 1.0, 0.0)
        elif joint == 1 or joint == 3:  # shoulders: boxes
            s = 3 if joint == 1 else 7
            for i in range(count):
                a, b = _fast_box3(states, i, s, lower, upper)
                inside[i] *= select_float(a, 1.0, 0.0)
                sure[i] *= select_float(b, 1.0, 0.0)
        else:  # elbows and knees: ranges
            r = 6 if joint == 2 else (10 if joint == 4 else (14 if joint == 6 else 18))
            for i in range(count):
                inside[i] *= select_float(_fast_range1(states, i, r, lower, upper), 1.0, 0.0)


#: First DOF and DOF count of each joint, skeleton order (``skeleton.JOINT_SLICES``).
_JOINT_START = np.array([s.start for s in JOINT_SLICES.values()], dtype=np.int64)
_JOINT_WIDTH = np.array([s.stop - s.start for s in JOINT_SLICES.values()], dtype=np.int64)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _joint_columns(joints):
    """The state columns of the joints flagged in ``joints`` (9,), ascending (int64)."""
    m = 0
    for joint in range(9):
        if joints[joint] != 0:
            m += _JOINT_WIDTH[joint]
    columns = np.empty(m, dtype=np.int64)
    m = 0
    for joint in range(9):
        if joints[joint] != 0:
            for c in range(_JOINT_WIDTH[joint]):
                columns[m] = _JOINT_START[joint] + c
                m += 1
    return columns


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _anatomical_codes_some_kernel(thetas, lower, upper, joints, out) -> int:
    """:func:`_anatomical_codes_kernel` on the flagged joints only."""
    undecided = 0
    states = np.empty(19 * BLOCK)
    inside = np.empty(BLOCK)
    sure = np.empty(BLOCK)
    columns = _joint_columns(joints)  # _fast_block_some reads only the flagged joints'
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_columns(thetas, start, count, states, columns)
        _fast_block_some(states, count, lower, upper, joints, inside, sure)
        undecided += _store_codes(inside, sure, start, count, out)
    return undecided


#: DOFs per joint of ``skeleton.JOINT_SLICES`` (a flag per joint repeated over its DOFs).
_JOINT_SIZES = np.array([s.stop - s.start for s in JOINT_SLICES.values()])


def joint_flags(dofs: np.ndarray) -> np.ndarray:
    """Per joint of ``skeleton.JOINT_SLICES`` (9), 1 if any of ``dofs`` is one of its DOFs."""
    dofs = set(int(d) for d in np.asarray(dofs).ravel())
    return np.array(
        [int(any(d in dofs for d in range(s.start, s.stop))) for s in JOINT_SLICES.values()],
        dtype=np.int64,
    )


def within_anatomical_joints(
    thetas: np.ndarray, rom: RangeOfMotion, joints: np.ndarray
) -> np.ndarray:
    """:func:`within_anatomical` judged on some joints only.

    Whether each state's flagged joints are inside their anatomical ranges; the other
    joints are not looked at. For the partitioned stages, which move only their own
    joints (the others were trimmed by their own stages): a state whose unmoved joints
    are inside gets the answer of the whole-state check. The few states the polynomials
    leave undecided are decided by ``rom.inside_dof`` on the flagged joints' DOFs.

    Parameters
    ----------
    thetas : array, shape (N, 19)
        States, radians.
    rom : RangeOfMotion
    joints : array of int, shape (9,)
        :func:`joint_flags` of the DOFs to judge.

    Returns
    -------
    array of bool, shape (N,)
    """
    thetas = as_states(thetas)
    codes = np.empty(thetas.shape[0], dtype=np.int8)
    count = _anatomical_codes_some_kernel(
        thetas, rom.anatomical_lower, rom.anatomical_upper, joints, codes
    )
    out = codes == INSIDE
    if count:
        undecided = np.flatnonzero(codes == UNDECIDED)
        out[undecided] = decide_joints(thetas[undecided], rom, joints)
    return out


def decide_joints(thetas: np.ndarray, rom: RangeOfMotion, joints: np.ndarray) -> np.ndarray:
    """The numpy reference's decision on some joints: what the polynomials leave undecided.

    Parameters
    ----------
    thetas : array, shape (M, 19)
        States, radians.
    rom : RangeOfMotion
    joints : array of int, shape (9,)
        :func:`joint_flags` of the DOFs to judge.

    Returns
    -------
    array of bool, shape (M,)
        ``rom.inside_dof(θ, "anatomical")`` on every DOF of the flagged joints.
    """
    judged = np.repeat(np.asarray(joints) != 0, _JOINT_SIZES)
    return np.all(rom.inside_dof(thetas, "anatomical")[:, judged], axis=1)
