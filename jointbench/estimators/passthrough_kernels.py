"""The passthrough estimator's compiled per-frame step (:func:`passthrough_kernel`).

One call per frame: the orthonormality check, the flip correction and scipy's
matrix-to-quaternion conversion, tested equal frame by frame to the numpy step in
``tests/test_passthrough.py`` (``reference_step``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels import cache
from jointbench.models.kernels.matrices import quat_from_matrix, twist_angle
from jointbench.models.kernels.scalar import CACHE, rotvec_from_quat

# Its kernels inline the kernels' scalar math: cached against those sources too.
cache.drop_stale(__file__)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _matmul3(a, b, out) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _matmul3_tn(a, b, out) -> None:
    """``aᵀ b``."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _angle_of(m) -> float:
    x, y, z, w = quat_from_matrix(m)
    r0, r1, r2 = rotvec_from_quat(x, y, z, w)
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def passthrough_kernel(
    rots,
    flipped,
    previous,
    half_turns,
    limb_index,
    threshold,
    correct_flips,
    orthonormal_tolerance,
    joint_parent,
    joint_child,
    joint_start,
    joint_axis,
    state,
    seen,
    present,
):
    """One frame of ``SensorPassthrough.step`` (its reference: ``_step_reference``).

    ``rots`` (9, 3, 3) is overwritten with the corrected orientations; ``flipped``,
    ``previous``, ``state``, ``seen`` are the run state, updated; ``present`` (9,) is
    written. Returns ``(flips, joints computed, segments present, segments flipped,
    every joint seen)``.
    """
    n_seg = rots.shape[0]
    work = np.empty((3, 3))
    turned = np.empty((3, 3))
    relative = np.empty((3, 3))
    for c in range(n_seg):
        m = rots[c]
        ok = True
        for i in range(3):
            for j in range(3):
                if not np.isfinite(m[i, j]):
                    ok = False
        if ok:
            _matmul3_tn(m, m, work)
            for i in range(3):
                for j in range(3):
                    target = 1.0 if i == j else 0.0
                    if not abs(work[i, j] - target) < orthonormal_tolerance:
                        ok = False
            det = (
                m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
            )
            ok = ok and det > 0
        present[c] = ok
        if ok and flipped[c]:
            _matmul3(m, half_turns[c], work)
            m[:, :] = work
    flips = 0
    if correct_flips:
        for c in limb_index:
            if not present[c]:
                continue
            _matmul3_tn(previous[c], rots[c], work)
            jump = _angle_of(work)
            _matmul3(rots[c], half_turns[c], turned)
            _matmul3_tn(previous[c], turned, work)
            jump_turned = _angle_of(work)
            if jump > threshold and jump_turned < math.pi - threshold:
                rots[c, :, :] = turned
                flipped[c] = not flipped[c]
                flips += 1
    for c in range(n_seg):
        if present[c]:
            previous[c, :, :] = rots[c]
    computed = 0
    for k in range(joint_child.shape[0]):
        c = joint_child[k]
        p = joint_parent[k]
        if not present[c] or (p >= 0 and not present[p]):
            continue
        if p < 0:
            relative[:, :] = rots[c]
        else:
            _matmul3_tn(rots[p], rots[c], relative)
        s = joint_start[k]
        a = joint_axis[k]
        if a[0] == 0.0 and a[1] == 0.0 and a[2] == 0.0:
            x, y, z, w = quat_from_matrix(relative)
            state[s], state[s + 1], state[s + 2] = rotvec_from_quat(x, y, z, w)
        else:
            state[s] = twist_angle(relative, a[0], a[1], a[2])
        seen[k] = True
        computed += 1
    n_present = 0
    n_flipped = 0
    for c in range(n_seg):
        n_present += present[c]
        n_flipped += flipped[c]
    all_seen = True
    for k in range(seen.shape[0]):
        all_seen = all_seen and seen[k]
    return flips, computed, n_present, n_flipped, all_seen
