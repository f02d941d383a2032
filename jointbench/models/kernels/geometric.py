"""The geometric posture of one frame's points, compiled (the fit proposal's centre).

Reference: :func:`jointbench.models.fitting.geometric_pose` without a previous frame's
limb rotations (its ``.state``): the trunk's rotation from the frame of its four points,
each limb's 1-DOF flexion from the angle between its segments, and its 3-DOF joint from
the segment's long axis and the plane of its three points (or the smallest rotation onto
the long axis when the limb is straight). The same steps in one call instead of about a
hundred small numpy calls and scipy's rotation conversions (issue 16: about 220 µs per
frame of ``pf-real``, whose fit proposal reads it at every frame). Equal to the reference
to rounding (tested to 1e-12 rad): the rotation-vector exponential is the Rodrigues
formula here and scipy's quaternion path there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.matrices import quat_from_matrix
from jointbench.models.kernels.scalar import CACHE, rotmat, rotvec_from_quat


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _norm3(a0: float, a1: float, a2: float) -> float:
    return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _put_log(m, state, start: int) -> None:
    """``state[start:start + 3]`` = the rotation vector of the 3x3 ``m``."""
    x, y, z, w = quat_from_matrix(m)
    state[start], state[start + 1], state[start + 2] = rotvec_from_quat(x, y, z, w)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _trunk_frame(points, trunk, out) -> bool:
    """:func:`fitting.trunk_frame` of ``points[trunk]`` into ``out`` (columns x, y, z)."""
    rs, ls, rh, lh = trunk[0], trunk[1], trunk[2], trunk[3]
    up = np.empty(3)
    lateral = np.empty(3)
    for k in range(3):
        up[k] = 0.5 * (points[rs, k] + points[ls, k]) - 0.5 * (points[rh, k] + points[lh, k])
        lateral[k] = points[rh, k] - points[lh, k]
    norm = _norm3(up[0], up[1], up[2])
    if not norm > 1e-9:
        return False
    y0, y1, y2 = up[0] / norm, up[1] / norm, up[2] / norm
    along = lateral[0] * y0 + lateral[1] * y1 + lateral[2] * y2
    r0, r1, r2 = lateral[0] - along * y0, lateral[1] - along * y1, lateral[2] - along * y2
    norm = _norm3(r0, r1, r2)
    if not norm > 1e-9:
        return False
    z0, z1, z2 = r0 / norm, r1 / norm, r2 / norm
    out[0, 0], out[1, 0], out[2, 0] = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    out[0, 1], out[1, 1], out[2, 1] = y0, y1, y2
    out[0, 2], out[1, 2], out[2, 2] = z0, z1, z2
    return True


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _swing(u, v, out) -> None:
    """:func:`fitting.swing`: the smallest rotation taking unit ``u`` onto unit ``v``."""
    a0 = u[1] * v[2] - u[2] * v[1]
    a1 = u[2] * v[0] - u[0] * v[2]
    a2 = u[0] * v[1] - u[1] * v[0]
    sin = _norm3(a0, a1, a2)
    cos = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if sin < 1e-12:
        if cos > 0:
            for i in range(3):
                for j in range(3):
                    out[i, j] = 1.0 if i == j else 0.0
            return
        # opposite vectors: a half-turn about an axis perpendicular to u (u × e_k, k the
        # smallest |u_k|, first on ties as np.argmin)
        k = 0
        for j in range(1, 3):
            if abs(u[j]) < abs(u[k]):
                k = j
        e = np.zeros(3)
        e[k] = 1.0
        a0 = u[1] * e[2] - u[2] * e[1]
        a1 = u[2] * e[0] - u[0] * e[2]
        a2 = u[0] * e[1] - u[1] * e[0]
        scale = math.pi / _norm3(a0, a1, a2)
    else:
        scale = math.atan2(sin, cos) / sin
    m = rotmat(a0 * scale, a1 * scale, a2 * scale)
    for i in range(3):
        for j in range(3):
            out[i, j] = m[3 * i + j]


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _geometric_kernel(points, ok, reference, trunk, limbs, bones, axes, threshold, state):
    """Fill ``state`` (19,), NaN first, from the points; see :func:`geometric_state`."""
    for j in range(19):
        state[j] = np.nan
    for k in range(4):
        if not ok[trunk[k]]:
            return
    observed = np.empty((3, 3))
    if not _trunk_frame(points, trunk, observed):
        return
    r_trunk = observed @ reference.T
    _put_log(r_trunk, state, 0)
    d = np.empty(3)
    s = np.empty(3)
    joint = np.empty((3, 3))
    target = np.empty((3, 3))
    source = np.empty((3, 3))
    for limb in range(limbs.shape[0]):
        i_prox, i_mid, i_dist = limbs[limb, 0], limbs[limb, 1], limbs[limb, 2]
        start, rev = limbs[limb, 3], limbs[limb, 4]
        if not (ok[i_prox] and ok[i_mid]):
            continue
        for k in range(3):  # r_trunk.T @ (mid - prox)
            d[k] = (
                r_trunk[0, k] * (points[i_mid, 0] - points[i_prox, 0])
                + r_trunk[1, k] * (points[i_mid, 1] - points[i_prox, 1])
                + r_trunk[2, k] * (points[i_mid, 2] - points[i_prox, 2])
            )
        norm = _norm3(d[0], d[1], d[2])
        if not norm > 1e-9:
            continue
        for k in range(3):
            d[k] /= norm
        has_normal = False
        n0, n1, n2 = 0.0, 0.0, 0.0
        if ok[i_dist]:
            for k in range(3):
                s[k] = (
                    r_trunk[0, k] * (points[i_dist, 0] - points[i_mid, 0])
                    + r_trunk[1, k] * (points[i_dist, 1] - points[i_mid, 1])
                    + r_trunk[2, k] * (points[i_dist, 2] - points[i_mid, 2])
                )
            norm = _norm3(s[0], s[1], s[2])
            if norm > 1e-9:
                for k in range(3):
                    s[k] /= norm
                c0 = d[1] * s[2] - d[2] * s[1]
                c1 = d[2] * s[0] - d[0] * s[2]
                c2 = d[0] * s[1] - d[1] * s[0]
                sin = _norm3(c0, c1, c2)
                flexion = math.atan2(sin, d[0] * s[0] + d[1] * s[1] + d[2] * s[2])
                state[rev] = flexion
                if flexion >= threshold and flexion > 0.0:
                    has_normal = True
                    n0, n1, n2 = c0 / sin, c1 / sin, c2 / sin
        if has_normal:
            # fitting.limb_rotation: [d, n, d × n] @ [bone, axis, bone × axis]ᵀ
            b = bones[limb]
            a = axes[limb]
            target[0, 0], target[1, 0], target[2, 0] = d[0], d[1], d[2]
            target[0, 1], target[1, 1], target[2, 1] = n0, n1, n2
            target[0, 2] = d[1] * n2 - d[2] * n1
            target[1, 2] = d[2] * n0 - d[0] * n2
            target[2, 2] = d[0] * n1 - d[1] * n0
            source[0, 0], source[1, 0], source[2, 0] = b[0], b[1], b[2]
            source[0, 1], source[1, 1], source[2, 1] = a[0], a[1], a[2]
            source[0, 2] = b[1] * a[2] - b[2] * a[1]
            source[1, 2] = b[2] * a[0] - b[0] * a[2]
            source[2, 2] = b[0] * a[1] - b[1] * a[0]
            for i in range(3):
                for j in range(3):
                    joint[i, j] = (
                        target[i, 0] * source[j, 0]
                        + target[i, 1] * source[j, 1]
                        + target[i, 2] * source[j, 2]
                    )
        else:
            _swing(bones[limb], d, joint)
        _put_log(joint, state, start)


def geometric_state(
    points: np.ndarray,
    ok: np.ndarray,
    reference: np.ndarray,
    trunk: np.ndarray,
    limbs: np.ndarray,
    bones: np.ndarray,
    axes: np.ndarray,
    threshold: float,
) -> np.ndarray:
    """The posture read off one frame's points (``fitting.geometric_pose(...).state``).

    Parameters
    ----------
    points : array, shape (12, 3)
        ``skeleton.POINTS`` relative to the trunk joint, body axes, metres.
    ok : array of bool, shape (12,)
        Tracked and finite.
    reference : array, shape (3, 3)
        The trunk frame of the skeleton's attachments (``fitting.trunk_frame``).
    trunk : array of int, shape (4,)
        Indices of r_shoulder, l_shoulder, r_hip, l_hip.
    limbs : array of int, shape (4, 5)
        Per limb: proximal, middle and distal point, the 3-DOF joint's first state
        index and the 1-DOF joint's index.
    bones, axes : array, shape (4, 3)
        Per limb: the upper segment's bone direction and the 1-DOF joint's axis.
    threshold : float
        Flexion below which a limb counts as straight, radians.

    Returns
    -------
    array, shape (19,)
        Radians; NaN for joints whose points are missing.
    """
    state = np.empty(19)
    _geometric_kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(ok, dtype=np.bool_),
        np.ascontiguousarray(reference, dtype=np.float64),
        trunk,
        limbs,
        bones,
        axes,
        float(threshold),
        state,
    )
    return state
