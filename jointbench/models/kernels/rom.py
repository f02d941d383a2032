"""Compiled anatomical-space range-of-motion check of many states.

Reference: ``RangeOfMotion.within(θ, "anatomical")`` (:mod:`jointbench.models.limits`):
each 3-DOF attitude vector is brought to an angle in [0, pi]
(``limits.canonical_attitude``); the trunk's and the hips' are then read as Z-X'-Y''
angles (``limits.zxy_angles``, the left hip mirrored first), the shoulders keep their
attitude components, the 1-DOF joints their angle; every value is compared with
``rom.anatomical_lower`` / ``rom.anatomical_upper``. NaN is outside.

Unlike the vectorised kernels of :mod:`jointbench.models.kernels` this one calls libm
(``math.sin``, ``atan2``, ``hypot``) in the same order of operations as the numpy
reference, so its decisions equal the reference's (a state within an ulp of a bound is
the only one that could be decided differently); the check is a handful of scalar
operations per joint, and the cost it removes is numpy's per-call overhead, about 40
array operations per call on (N, 3) slices.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import CACHE, as_states
from jointbench.models.skeleton import JOINT_SLICES, JOINTS, N_DOF

#: How each joint is checked: 0 its components as they are (1-DOF joints, shoulders),
#: 1 Z-X'-Y'' angles of the right side, 2 of the left side (mirrored).
PLAIN, ZXY_RIGHT, ZXY_LEFT = 0, 1, 2


def joint_modes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joints' (start, size, mode) in state order, as the kernel reads them.

    Returns
    -------
    starts, sizes, modes : arrays of int64, shape (9,)
    """
    starts, sizes, modes = [], [], []
    for name, n in JOINTS:
        starts.append(JOINT_SLICES[name].start)
        sizes.append(n)
        kind = name.removeprefix("r_").removeprefix("l_")
        if n == 1 or kind == "shoulder":  # as limits.RangeOfMotion._anatomical_values
            modes.append(PLAIN)
        else:
            modes.append(ZXY_LEFT if name.startswith("l_") else ZXY_RIGHT)
    return (np.array(starts, np.int64), np.array(sizes, np.int64), np.array(modes, np.int64))


_STARTS, _SIZES, _MODES = joint_modes()


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _inside(value: float, lo: float, hi: float) -> bool:
    return (value >= lo) and (value <= hi)  # False for NaN


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _zxy_inside(x, y, z, lower, upper, s: int) -> bool:
    """``limits.zxy_angles`` of (x, y, z) inside [lower, upper][s:s+3], term for term."""
    t2 = x * x + y * y + z * z
    t = math.sqrt(t2)
    if t < 1e-6:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    diag = 1.0 - b * t2
    r00 = diag + b * x * x
    r01 = -a * z + b * x * y
    r10 = a * z + b * x * y
    r11 = diag + b * y * y
    r20 = -a * y + b * z * x
    r21 = a * x + b * z * y
    r22 = diag + b * z * z
    cos_d = math.hypot(r01, r11)
    adduction = math.atan2(r21, cos_d)
    if cos_d < 1e-9:  # gimbal lock: scipy's choice, rotation 0
        flexion = math.atan2(r10, r00)
        rotation = 0.0
    else:
        flexion = math.atan2(-r01, r11)
        rotation = math.atan2(-r20, r22)
    return (
        _inside(flexion, lower[s], upper[s])
        and _inside(adduction, lower[s + 1], upper[s + 1])
        and _inside(rotation, lower[s + 2], upper[s + 2])
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _within_anatomical_kernel(thetas, lower, upper, starts, sizes, modes, out) -> None:
    two_pi = 2.0 * math.pi
    for i in range(thetas.shape[0]):
        ok = True
        for j in range(starts.shape[0]):
            s = starts[j]
            if sizes[j] == 1:
                ok = _inside(thetas[i, s], lower[s], upper[s])
            else:
                v0, v1, v2 = thetas[i, s], thetas[i, s + 1], thetas[i, s + 2]
                # limits.canonical_attitude: wrap an angle beyond pi into [-pi, pi)
                angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                if angle > math.pi:
                    scale = (((angle + math.pi) % two_pi) - math.pi) / angle
                    v0, v1, v2 = v0 * scale, v1 * scale, v2 * scale
                if modes[j] == PLAIN:
                    ok = (
                        _inside(v0, lower[s], upper[s])
                        and _inside(v1, lower[s + 1], upper[s + 1])
                        and _inside(v2, lower[s + 2], upper[s + 2])
                    )
                elif modes[j] == ZXY_RIGHT:
                    ok = _zxy_inside(v0, v1, v2, lower, upper, s)
                else:  # the sagittal mirror of exp(v) is exp((-vx, -vy, vz))
                    ok = _zxy_inside(v0 * -1.0, v1 * -1.0, v2 * 1.0, lower, upper, s)
            if not ok:
                break
        out[i] = ok


def within_anatomical(thetas: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each state is inside the ranges of motion in the anatomical space.

    The compiled ``RangeOfMotion.within(thetas, "anatomical")`` with
    ``lower = rom.anatomical_lower`` and ``upper = rom.anatomical_upper``.

    Parameters
    ----------
    thetas : array, shape (N, 19)
        States, radians.
    lower, upper : array, shape (19,)
        Bounds in the layout of ``limits.ANATOMICAL_DOF_NAMES``, radians.

    Returns
    -------
    array of bool, shape (N,)
    """
    thetas = as_states(thetas)
    lower = np.ascontiguousarray(lower, dtype=np.float64)
    upper = np.ascontiguousarray(upper, dtype=np.float64)
    if lower.shape != (N_DOF,) or upper.shape != (N_DOF,):
        raise ValueError(f"lower and upper must have shape ({N_DOF},)")
    out = np.empty(thetas.shape[0], dtype=np.bool_)
    _within_anatomical_kernel(thetas, lower, upper, _STARTS, _SIZES, _MODES, out)
    return out
