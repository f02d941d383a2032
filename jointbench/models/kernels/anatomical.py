"""Anatomical angles of many states' joints, compiled (the scoring's scipy path, per row).

The reference is ``jointbench.evaluation.scoring.metrics.estimated_angles``: a joint's
attitude vector taken from the state, ``Rotation.from_rotvec(...).as_matrix()``, the
joint's change of axes ``T R Tᵀ`` (the sagittal mirror for a left joint, the elbow axes
for an elbow), ``Rotation.from_matrix(...).as_euler("ZXY")`` and the joint's sign per
component. This module holds no convention of its own: each joint's slice of the state,
hinge axis, change of axes ``T`` and signs are arguments, built by the scoring layer from
its one definition (``metrics.anatomical_frame``) and tested equal to the scipy path
there (``tests/test_anatomical_kernel.py``, to 1e-12 rad, gimbal and near-pi included).

Every step repeats scipy's arithmetic in scipy's order, with libm's ``sin``, ``cos``,
``atan2`` and ``hypot`` (not the polynomial ones of :mod:`.scalar`): near the gimbal lock
of the Z-X'-Y'' sequence the first and third angles amplify any rounding difference, so
the kernel follows scipy's rounding rather than approximating it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.matrices import quat_from_matrix
from jointbench.models.kernels.scalar import CACHE
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, REVOLUTE_AXES

# scipy's as_euler treats a middle angle within this of 0 or pi as gimbal lock.
_GIMBAL_EPS = 1e-7
_TWO_PI = 2.0 * math.pi


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _quat_from_rotvec(v0: float, v1: float, v2: float):
    """scipy's ``from_rotvec``: (x, y, z, w), with its series below 1e-3 rad."""
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48 + angle2 * angle2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    return v0 * scale, v1 * scale, v2 * scale, math.cos(angle / 2)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _matrix_from_quat(x: float, y: float, z: float, w: float, out) -> None:
    """scipy's ``as_matrix`` into ``out`` (3, 3)."""
    x2 = x * x
    y2 = y * y
    z2 = z * z
    w2 = w * w
    xy = x * y
    zw = z * w
    xz = x * z
    yw = y * w
    yz = y * z
    xw = x * w
    out[0, 0] = x2 - y2 - z2 + w2
    out[0, 1] = 2 * (xy - zw)
    out[0, 2] = 2 * (xz + yw)
    out[1, 0] = 2 * (xy + zw)
    out[1, 1] = -x2 + y2 - z2 + w2
    out[1, 2] = 2 * (yz - xw)
    out[2, 0] = 2 * (xz - yw)
    out[2, 1] = 2 * (yz + xw)
    out[2, 2] = -x2 - y2 + z2 + w2


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _wrap(angle: float) -> float:
    return (angle + math.pi) % _TWO_PI - math.pi


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _zxy_from_quat(x: float, y: float, z: float, w: float, out) -> None:
    """scipy's ``as_euler("ZXY")`` (intrinsic) of a unit quaternion into ``out`` (3,).

    scipy's quaternion method (Bernardes & Viollet 2022) with the axes of the intrinsic
    Z-X'-Y'' sequence substituted: reversed to (i, j, k) = (y, x, z), an asymmetric
    sequence of sign -1. At gimbal lock (middle angle within 1e-7 of 0 or pi) the third
    angle is set to zero, as scipy does (without its warning).
    """
    a = w - x
    b = y - z
    c = x + w
    d = -z - y
    half_sum = math.atan2(b, a)
    half_diff = math.atan2(d, c)
    middle = 2 * math.atan2(math.hypot(c, d), math.hypot(a, b))
    case1 = abs(middle) <= _GIMBAL_EPS
    case2 = abs(middle - math.pi) <= _GIMBAL_EPS
    first = 0.0
    if case1 or case2:
        third = 2 * half_sum if case1 else 2 * half_diff
    else:
        first = half_sum - half_diff
        third = half_sum + half_diff
    # The intrinsic sequence's first angle is scipy's third column and vice versa.
    out[0] = _wrap(-third)
    out[1] = _wrap(middle - math.pi / 2)
    out[2] = _wrap(first)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _angles_kernel(states, starts, hinges, axes, frames, signs, out) -> None:
    n_joints = starts.shape[0]
    r = np.empty((3, 3))
    tr = np.empty((3, 3))
    m = np.empty((3, 3))
    euler = np.empty(3)
    for n in range(states.shape[0]):
        finite = True
        for i in range(states.shape[1]):
            if not math.isfinite(states[n, i]):
                finite = False
        if not finite:
            for j in range(n_joints):
                for c in range(3):
                    out[n, j, c] = np.nan
            continue
        for j in range(n_joints):
            s = starts[j]
            if hinges[j]:
                v0 = states[n, s] * axes[j, 0]
                v1 = states[n, s] * axes[j, 1]
                v2 = states[n, s] * axes[j, 2]
            else:
                v0 = states[n, s]
                v1 = states[n, s + 1]
                v2 = states[n, s + 2]
            qx, qy, qz, qw = _quat_from_rotvec(v0, v1, v2)
            _matrix_from_quat(qx, qy, qz, qw, r)
            t = frames[j]
            # (T R) Tᵀ, in numpy's order: T's entries are 0 and ±1, so every product
            # is exact and the order cannot change a bit.
            for p in range(3):
                for q in range(3):
                    tr[p, q] = t[p, 0] * r[0, q] + t[p, 1] * r[1, q] + t[p, 2] * r[2, q]
            for p in range(3):
                for q in range(3):
                    m[p, q] = tr[p, 0] * t[q, 0] + tr[p, 1] * t[q, 1] + tr[p, 2] * t[q, 2]
            x, y, z, w = quat_from_matrix(m)
            _zxy_from_quat(x, y, z, w, euler)
            for c in range(3):
                out[n, j, c] = euler[c] * signs[j, c]


class AnatomicalMap:
    """States (N, 19) to the anatomical angles (N, J, 3) of a fixed tuple of joints.

    Parameters
    ----------
    joints : tuple of str
        Joint names (``skeleton.JOINT_SLICES``), in the order of the output's axis 1.
    frames : array, shape (J, 3, 3)
        Each joint's change of axes ``T`` (entries 0 and ±1, a proper rotation or the
        sagittal mirror), applied as ``T R Tᵀ`` before the Z-X'-Y'' decomposition.
    signs : array, shape (J, 3)
        Factor (±1) of each angle (flexion, abduction, rotation).

    Notes
    -----
    The scoring layer builds one per interval map from its convention
    (``metrics.anatomical_map``); this class only computes.
    """

    def __init__(self, joints: tuple[str, ...], frames: np.ndarray, signs: np.ndarray):
        self.joints = tuple(joints)
        n = len(self.joints)
        self.starts = np.array([JOINT_SLICES[j].start for j in self.joints], dtype=np.int64)
        self.hinges = np.array([j in REVOLUTE_AXES for j in self.joints], dtype=np.bool_)
        self.axes = np.zeros((n, 3))
        for i, joint in enumerate(self.joints):
            if joint in REVOLUTE_AXES:
                self.axes[i] = REVOLUTE_AXES[joint]
        self.frames = np.ascontiguousarray(frames, dtype=np.float64).reshape(n, 3, 3)
        self.signs = np.ascontiguousarray(signs, dtype=np.float64).reshape(n, 3)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """Anatomical angles of each state's joints.

        Parameters
        ----------
        states : array, shape (N, 19) or (19,)
            Radians (attitude vectors and hinge angles); rows with any non-finite
            element give NaN.

        Returns
        -------
        array, shape (N, J, 3)
            Flexion, abduction, rotation per joint, radians, in [-pi, pi).
        """
        states = np.ascontiguousarray(np.atleast_2d(states), dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != N_DOF:
            raise ValueError(f"states must have shape (N, {N_DOF}), got {states.shape}")
        out = np.empty((states.shape[0], len(self.joints), 3))
        _angles_kernel(states, self.starts, self.hinges, self.axes, self.frames, self.signs, out)
        return out


__all__ = ["AnatomicalMap"]
