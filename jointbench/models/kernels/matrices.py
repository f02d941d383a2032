"""Rotation matrices to rotation vectors and twist angles, compiled (scipy's
``from_matrix`` math, orthonormalisation included).

References: :func:`jointbench.models.rotations.log` and ``rotations.revolute_angle``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import CACHE, rotvec_from_quat

# --- rotation matrices to rotation vectors (the passthrough estimator's per-frame work) ---


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _orthonormalised(m, out) -> None:
    """The nearest rotation (polar factor) of a 3x3 ``m``, as scipy's ``from_matrix``.

    scipy replaces a matrix whose Gram matrix is not within ``isclose(·, I, atol=1e-12)``
    by ``U Vᵀ`` of its SVD: its polar factor. Here Newton's iteration
    ``X <- (X + X⁻ᵀ) / 2`` computes the same factor (quadratic convergence; a sensor's
    float32 matrix, 1e-7 off, takes three steps). Inputs must be near-orthonormal with
    a positive determinant (the callers check ``|MᵀM - I| < 1e-3``).
    """
    gram_ok = True
    for i in range(3):
        for j in range(3):
            g = m[i, 0] * m[j, 0] + m[i, 1] * m[j, 1] + m[i, 2] * m[j, 2]
            target = 1.0 if i == j else 0.0
            # numpy's isclose: |a - b| <= atol + rtol |b| (rtol 1e-5)
            if not abs(g - target) <= 1e-12 + 1e-5 * abs(target):
                gram_ok = False
    out[:, :] = m
    if gram_ok:
        return
    for _ in range(30):
        # X^-T = cofactor(X) / det(X)
        c00 = out[1, 1] * out[2, 2] - out[1, 2] * out[2, 1]
        c01 = out[1, 2] * out[2, 0] - out[1, 0] * out[2, 2]
        c02 = out[1, 0] * out[2, 1] - out[1, 1] * out[2, 0]
        c10 = out[0, 2] * out[2, 1] - out[0, 1] * out[2, 2]
        c11 = out[0, 0] * out[2, 2] - out[0, 2] * out[2, 0]
        c12 = out[0, 1] * out[2, 0] - out[0, 0] * out[2, 1]
        c20 = out[0, 1] * out[1, 2] - out[0, 2] * out[1, 1]
        c21 = out[0, 2] * out[1, 0] - out[0, 0] * out[1, 2]
        c22 = out[0, 0] * out[1, 1] - out[0, 1] * out[1, 0]
        inv_det = 1.0 / (out[0, 0] * c00 + out[0, 1] * c01 + out[0, 2] * c02)
        change = 0.0
        for i, row in enumerate(((c00, c01, c02), (c10, c11, c12), (c20, c21, c22))):
            for j in range(3):
                new = 0.5 * (out[i, j] + row[j] * inv_det)
                change = max(change, abs(new - out[i, j]))
                out[i, j] = new
        if change <= 1e-16:
            break


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def quat_from_matrix(m):
    """Unit quaternion (x, y, z, w) of a near-rotation ``m``: scipy's ``from_matrix``.

    The orthonormalisation above, then Markley's method with scipy's case choice (the
    largest of the diagonal and the trace, first on ties) and its normalisation.
    """
    r = np.empty((3, 3))
    _orthonormalised(m, r)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    choice = 0
    best = r[0, 0]
    if r[1, 1] > best:
        choice = 1
        best = r[1, 1]
    if r[2, 2] > best:
        choice = 2
        best = r[2, 2]
    if trace > best:
        choice = 3
    if choice == 0:
        x = 1.0 - trace + 2.0 * r[0, 0]
        y = r[1, 0] + r[0, 1]
        z = r[2, 0] + r[0, 2]
        w = r[2, 1] - r[1, 2]
    elif choice == 1:
        x = r[1, 0] + r[0, 1]
        y = 1.0 - trace + 2.0 * r[1, 1]
        z = r[2, 1] + r[1, 2]
        w = r[0, 2] - r[2, 0]
    elif choice == 2:
        x = r[2, 0] + r[0, 2]
        y = r[2, 1] + r[1, 2]
        z = 1.0 - trace + 2.0 * r[2, 2]
        w = r[1, 0] - r[0, 1]
    else:
        x = r[2, 1] - r[1, 2]
        y = r[0, 2] - r[2, 0]
        z = r[1, 0] - r[0, 1]
        w = 1.0 + trace
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    return x / norm, y / norm, z / norm, w / norm


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _log_kernel(matrices, out) -> None:
    for n in range(matrices.shape[0]):
        x, y, z, w = quat_from_matrix(matrices[n])
        out[n, 0], out[n, 1], out[n, 2] = rotvec_from_quat(x, y, z, w)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def twist_angle(m, a0: float, a1: float, a2: float) -> float:
    """``rotations.revolute_angle``: twist of ``m`` about the unit axis ``a``, in [-pi, pi)."""
    x, y, z, w = quat_from_matrix(m)
    angle = 2.0 * math.atan2(x * a0 + y * a1 + z * a2, w)
    return ((angle + math.pi) % (2 * math.pi)) - math.pi


def log_matrices(matrices: np.ndarray) -> np.ndarray:
    """Rotation vectors of near-rotation matrices: the compiled ``rotations.log``.

    Parameters
    ----------
    matrices : array, shape (N, 3, 3)
        Rotation matrices to within ``|MᵀM - I| < 1e-3`` and with a positive
        determinant (not checked; scipy's own orthonormalisation is reproduced).

    Returns
    -------
    array, shape (N, 3)
        Angle in [0, pi].
    """
    matrices = np.ascontiguousarray(matrices, dtype=np.float64)
    if matrices.ndim != 3 or matrices.shape[1:] != (3, 3):
        raise ValueError(f"matrices must have shape (N, 3, 3), got {matrices.shape}")
    out = np.empty((matrices.shape[0], 3))
    _log_kernel(matrices, out)
    return out


def twist_angles(matrices: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Twist about ``axis`` of near-rotation matrices: the compiled ``rotations.revolute_angle``.

    Parameters
    ----------
    matrices : array, shape (N, 3, 3)
        As :func:`log_matrices`.
    axis : array, shape (3,)
        Unit axis (``skeleton.REVOLUTE_AXES[joint]``).

    Returns
    -------
    array, shape (N,)
        Radians in [-pi, pi).
    """
    matrices = np.ascontiguousarray(matrices, dtype=np.float64)
    if matrices.ndim != 3 or matrices.shape[1:] != (3, 3):
        raise ValueError(f"matrices must have shape (N, 3, 3), got {matrices.shape}")
    a = np.asarray(axis, dtype=np.float64).reshape(3)
    return np.array([twist_angle(m, a[0], a[1], a[2]) for m in matrices])
