"""Shared scalar building blocks of the compiled kernels: polynomial trigonometry,
Rodrigues coefficients, quaternions, the block layout and the argument checks.

Every per-particle body of :mod:`jointbench.models.kernels` is built from these, free of
branches and libm calls so LLVM vectorises it (see :mod:`jointbench.models.kernels`).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    REVOLUTE_AXES,
    REVOLUTE_INDEX,
    SPHERICAL_STARTS,
    TRUNK_ATTACHMENTS,
)

CACHE = os.environ.get("JOINTBENCH_NO_CACHE") is None
_LOG_2PI = math.log(2.0 * math.pi)
# Thresholds of the references, kept identical so the branches switch at the same angles:
# kinematics.rodrigues (second-order series below 1e-8 rad) and scipy's Rotation
# (from_rotvec / as_rotvec series at or below 1e-3 rad).
_RODRIGUES_SMALL = 1e-8
# Series coefficients: kinematics.rodrigues' (1/6, 1/24) and scipy's Rotation's.
_SIXTH = 1.0 / 6.0
_TWENTY_FOURTH = 1.0 / 24.0
_Q2 = 1.0 / 48.0  # sin(t/2)/t = 1/2 - t^2/48 + t^4/3840
_Q4 = 1.0 / 3840.0
_W4 = 1.0 / 384.0  # cos(t/2) = 1 - t^2/8 + t^4/384
_R2 = 1.0 / 12.0  # t/sin(t/2) = 2 + t^2/12 + 7 t^4/2880
_R4 = 7.0 / 2880.0
_QUAT_SMALL = 1e-3
#: Particles per block: the block's structure-of-arrays scratch stays in L1/L2.
BLOCK = 64
#: Particles per BLAS product (likelihood whitening, covariance): few calls, small buffers.
CHUNK = 8 * BLOCK

# The kernels below spell the state layout out (so that LLVM sees constants); this is it.
_LAYOUT = ((3, 6), (7, 10), (11, 14), (15, 18))  # (3-DOF start, 1-DOF index) per limb
SPH = (0, 3, 7, 11, 15)
REV = (6, 10, 14, 18)
if (
    tuple((JOINT_SLICES[p].start, JOINT_SLICES[r].start) for p, r, _, _ in LIMBS) != _LAYOUT
    or JOINT_SLICES["trunk"].start != 0
    or tuple(SPHERICAL_STARTS) != SPH
    or tuple(REVOLUTE_INDEX) != REV
):  # pragma: no cover - guards an edit of skeleton.py that this module did not follow
    raise ImportError("jointbench.models.kernels: the state layout of skeleton.py has changed")
REV_AXES = np.ascontiguousarray(np.stack([REVOLUTE_AXES[r] for _, r, _, _ in LIMBS]), float)
ATTACH_ORDER = np.array([TRUNK_ATTACHMENTS.index(prox) for prox, _, _, _ in LIMBS])
ONES = np.ones(N_DOF)

# --- scalar building blocks -------------------------------------------------------------
#
# Every kernel loops over the particles of a block with a body free of branches and of
# libm calls, so LLVM turns it into SIMD code over particles (8 at a time with AVX-512):
# that, not the compilation alone, is where the speed comes from. Conditionals below are
# selects (both sides are computed). Scalar helpers are inlined by LLVM (``forceinline``);
# helpers that take arrays are inlined by numba (``inline="always"``), since an array
# passed to a call costs reference counting, a call LLVM cannot vectorise.

# sin and cos: a Cody-Waite reduction to [-pi/4, pi/4] and Taylor polynomials (truncation
# below 1e-19), within 2 ulp of libm (tested). pi/2 in three parts (fdlibm's pio2_1,
# pio2_2, pio2_2t): the first two have 33 significant bits, so k * part is exact for
# |k| < 2^20, i.e. |x| < 1.6e6; beyond, the error grows like |x| * 1e-16 (the rounding of
# x itself), never catastrophically. Inf and NaN give NaN.
_PIO2_HI = 1.5707963267341256
_PIO2_MID = 6.077100506303966e-11
_PIO2_LO = 2.0222662487959506e-21
_TWO_OVER_PI = 0.6366197723675814
_S3 = -1.0 / 6.0
_S5 = 1.0 / 120.0
_S7 = -1.0 / 5040.0
_S9 = 1.0 / 362880.0
_S11 = -1.0 / 39916800.0
_S13 = 1.0 / 6227020800.0
_S15 = -1.0 / 1307674368000.0
_S17 = 1.0 / 355687428096000.0
_C4 = 1.0 / 24.0
_C6 = -1.0 / 720.0
_C8 = 1.0 / 40320.0
_C10 = -1.0 / 3628800.0
_C12 = 1.0 / 479001600.0
_C14 = -1.0 / 87178291200.0
_C16 = 1.0 / 20922789888000.0
_C18 = -1.0 / 6402373705728000.0
# atan on [0, 1]: reduced to |u| <= tan(pi/8) (u = (t - 1) / (t + 1) above it) and a
# Taylor polynomial of 20 terms (truncation below 3e-17).
_TAN_PI_8 = 0.41421356237309503
_PI_4 = math.pi / 4.0
_PI_2 = math.pi / 2.0
TWO_PI = 2.0 * math.pi
_A0 = 1.0 / 1.0
_A1 = -1.0 / 3.0
_A2 = 1.0 / 5.0
_A3 = -1.0 / 7.0
_A4 = 1.0 / 9.0
_A5 = -1.0 / 11.0
_A6 = 1.0 / 13.0
_A7 = -1.0 / 15.0
_A8 = 1.0 / 17.0
_A9 = -1.0 / 19.0
_A10 = 1.0 / 21.0
_A11 = -1.0 / 23.0
_A12 = 1.0 / 25.0
_A13 = -1.0 / 27.0
_A14 = 1.0 / 29.0
_A15 = -1.0 / 31.0
_A16 = 1.0 / 33.0
_A17 = -1.0 / 35.0
_A18 = 1.0 / 37.0
_A19 = -1.0 / 39.0


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def select_float(condition: bool, if_true: float, if_false: float) -> float:
    """``if_true if condition else if_false`` with both already computed: an LLVM select.

    Written inline, the conditional expression becomes a branch whenever an arm holds a
    division, and branches stop the vectoriser.
    """
    return if_true if condition else if_false


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``, branch-free (vectorisable)."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    y = ((x - k * _PIO2_HI) - k * _PIO2_MID) - k * _PIO2_LO
    z = y * y
    s = y + y * z * (
        _S3 + z * (_S5 + z * (_S7 + z * (_S9 + z * (_S11 + z * (_S13 + z * (_S15 + z * _S17))))))
    )
    c = (
        1.0
        - 0.5 * z
        + z
        * z
        * (
            _C4
            + z * (_C6 + z * (_C8 + z * (_C10 + z * (_C12 + z * (_C14 + z * (_C16 + z * _C18))))))
        )
    )
    quadrant = k - 4.0 * np.floor(0.25 * k)  # 0, 1, 2 or 3
    odd = (quadrant == 1.0) | (quadrant == 3.0)
    sin_x = select_float(odd, c, s)
    cos_x = select_float(odd, s, c)
    sin_x = select_float(quadrant >= 2.0, -sin_x, sin_x)
    cos_x = select_float((quadrant == 1.0) | (quadrant == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _atan_unit(t: float) -> float:
    """``atan(t)`` for t in [0, 1], branch-free."""
    reduced = t > _TAN_PI_8
    u = select_float(reduced, (t - 1.0) / (t + 1.0), t)
    z = u * u
    p = _A19
    p = _A18 + z * p
    p = _A17 + z * p
    p = _A16 + z * p
    p = _A15 + z * p
    p = _A14 + z * p
    p = _A13 + z * p
    p = _A12 + z * p
    p = _A11 + z * p
    p = _A10 + z * p
    p = _A9 + z * p
    p = _A8 + z * p
    p = _A7 + z * p
    p = _A6 + z * p
    p = _A5 + z * p
    p = _A4 + z * p
    p = _A3 + z * p
    p = _A2 + z * p
    p = _A1 + z * p
    p = _A0 + z * p
    a = u * p
    return select_float(reduced, a + _PI_4, a)


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def atan2_nonneg(y: float, x: float) -> float:
    """``atan2(y, x)`` for y, x >= 0 not both zero: an angle in [0, pi/2]."""
    swap = y > x
    t = select_float(swap, x, y) / select_float(swap, y, x)
    a = _atan_unit(t)
    return select_float(swap, _PI_2 - a, a)


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _rodrigues_coefficients(angle2: float) -> tuple[float, float]:
    """``a = sin(t)/t`` and ``b = (1 - cos t)/t^2`` of ``exp(K) = I + a K + b K^2``, t^2 given.

    The series below 1e-8 rad is ``kinematics.rodrigues``'; above, the half-angle forms
    ``2 s c / t`` and ``2 s^2 / t^2`` avoid the cancellation of ``1 - cos t``.
    """
    angle = math.sqrt(angle2)
    s, c = sincos(0.5 * angle)
    small = angle < _RODRIGUES_SMALL
    # One division; the series' constants are multiplications (the terms they scale
    # are below 1e-16 where the series is used).
    inv = 1.0 / angle
    a = select_float(small, 1.0 - angle2 * _SIXTH, 2.0 * s * c * inv)
    b = select_float(small, 0.5 - angle2 * _TWENTY_FOURTH, 2.0 * s * s * (inv * inv))
    return a, b


#: Public name of ``_rodrigues_coefficients`` (the range-of-motion kernel uses it).
rodrigues_coefficients = _rodrigues_coefficients


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def rotmat(v0: float, v1: float, v2: float):
    """Rotation matrix of a rotation vector, row-major 9-tuple (``kinematics.rodrigues``)."""
    angle2 = v0 * v0 + v1 * v1 + v2 * v2
    a, b = _rodrigues_coefficients(angle2)
    # I + a K + b K^2, with K^2 = v v^T - |v|^2 I
    return (
        1.0 + b * (v0 * v0 - angle2),
        -a * v2 + b * v0 * v1,
        a * v1 + b * v0 * v2,
        a * v2 + b * v0 * v1,
        1.0 + b * (v1 * v1 - angle2),
        -a * v0 + b * v1 * v2,
        -a * v1 + b * v0 * v2,
        a * v0 + b * v1 * v2,
        1.0 + b * (v2 * v2 - angle2),
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def mv(m, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    """A row-major 9-tuple matrix times a vector."""
    return (
        m[0] * x0 + m[1] * x1 + m[2] * x2,
        m[3] * x0 + m[4] * x1 + m[5] * x2,
        m[6] * x0 + m[7] * x1 + m[8] * x2,
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def rotate(w0: float, w1: float, w2: float, x0: float, x1: float, x2: float):
    """``exp([w]x) @ x`` without forming the matrix: ``x + a (w × x) + b w × (w × x)``."""
    a, b = _rodrigues_coefficients(w0 * w0 + w1 * w1 + w2 * w2)
    c0 = w1 * x2 - w2 * x1
    c1 = w2 * x0 - w0 * x2
    c2 = w0 * x1 - w1 * x0
    return (
        x0 + a * c0 + b * (w1 * c2 - w2 * c1),
        x1 + a * c1 + b * (w2 * c0 - w0 * c2),
        x2 + a * c2 + b * (w0 * c1 - w1 * c0),
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def quat_from_rotvec(v0: float, v1: float, v2: float):
    """Unit quaternion (x, y, z, w) of a rotation vector: scipy's ``from_rotvec`` math."""
    angle2 = v0 * v0 + v1 * v1 + v2 * v2
    angle = math.sqrt(angle2)
    s, c = sincos(0.5 * angle)
    small = angle <= _QUAT_SMALL
    scale = select_float(small, 0.5 - angle2 * _Q2 + angle2 * angle2 * _Q4, s / angle)
    w = select_float(small, 1.0 - 0.125 * angle2 + angle2 * angle2 * _W4, c)
    return v0 * scale, v1 * scale, v2 * scale, w


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def rotvec_from_quat(x: float, y: float, z: float, w: float):
    """Rotation vector, angle in [0, pi], of a unit quaternion: scipy's ``as_rotvec`` math.

    The angle is ``2 atan2(|v|, w)``, accurate near 0 and near pi where ``arccos`` of the
    trace is not; ``sin(angle / 2)`` of a unit quaternion is ``|v|`` itself.
    """
    # Canonical sign, as scipy: w >= 0, then the first non-zero of x, y, z positive.
    flip = (w < 0.0) | (
        (w == 0.0) & ((x < 0.0) | ((x == 0.0) & ((y < 0.0) | ((y == 0.0) & (z < 0.0)))))
    )
    sign = select_float(flip, -1.0, 1.0)
    x = sign * x
    y = sign * y
    z = sign * z
    w = sign * w
    norm = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * atan2_nonneg(norm, w)
    angle2 = angle * angle
    small = angle <= _QUAT_SMALL
    scale = select_float(small, 2.0 + angle2 * _R2 + angle2 * angle2 * _R4, angle / norm)
    return scale * x, scale * y, scale * z


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def quat_product(px, py, pz, pw, qx, qy, qz, qw):
    """The Hamilton product p q of quaternions (x, y, z, w): scipy's composition."""
    return (
        pw * qx + qw * px + (py * qz - pz * qy),
        pw * qy + qw * py + (pz * qx - px * qz),
        pw * qz + qw * pz + (px * qy - py * qx),
        pw * qw - px * qx - py * qy - pz * qz,
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def compose_rotvec(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float):
    """Rotation vector of ``exp(a) @ exp(b)``, through the quaternion product."""
    px, py, pz, pw = quat_from_rotvec(a0, a1, a2)
    qx, qy, qz, qw = quat_from_rotvec(b0, b1, b2)
    x, y, z, w = quat_product(px, py, pz, pw, qx, qy, qz, qw)
    return rotvec_from_quat(x, y, z, w)


# --- block kernels ------------------------------------------------------------------------
#
# A block holds up to BLOCK particles as a structure of arrays in one flat buffer: DOF or
# coordinate j of particle i is at ``j * BLOCK + i``. With the row stride a compile-time
# constant, LLVM proves the buffers' accesses apart with one check per buffer pair and
# vectorises the loops over i.


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def load_block(rows: np.ndarray, start: int, count: int, soa: np.ndarray) -> None:
    """``soa[j * B + i] = rows[start + i, j]`` for the block's ``count`` rows."""
    width = rows.shape[1]
    for i in range(count):
        for j in range(width):
            soa[j * BLOCK + i] = rows[start + i, j]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def load_columns(rows: np.ndarray, start: int, count: int, soa: np.ndarray, columns) -> None:
    """:func:`load_block` of ``columns`` (int array) only; the other rows of ``soa`` are
    left as they were (issue 16, round 5: a partitioned stage's check and FK read three
    to seven of the 19 columns, and the strided load of all 19 was a large part of them).
    """
    for i in range(count):
        for c in range(columns.shape[0]):
            j = columns[c]
            soa[j * BLOCK + i] = rows[start + i, j]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def store_block(soa: np.ndarray, start: int, count: int, rows: np.ndarray) -> None:
    """``rows[start + i, j] = soa[j * B + i]`` for the block's ``count`` rows."""
    width = rows.shape[1]
    for i in range(count):
        for j in range(width):
            rows[start + i, j] = soa[j * BLOCK + i]


# --- public API -----------------------------------------------------------------------


def as_states(thetas: np.ndarray, name: str = "thetas") -> np.ndarray:
    # The common case (a C-contiguous float64 array) skips the conversion call.
    if not (
        isinstance(thetas, np.ndarray) and thetas.dtype == np.float64 and thetas.flags.c_contiguous
    ):
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    if thetas.ndim != 2 or thetas.shape[1] != N_DOF:
        raise ValueError(f"{name} must have shape (N, {N_DOF}), got {thetas.shape}")
    return thetas


def checked_out(out: np.ndarray | None, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """``out``, checked to be a C-contiguous array the kernels can write, or a new one."""
    if out is None:
        return np.empty(shape, dtype=dtype)
    if (
        not isinstance(out, np.ndarray)
        or out.shape != shape
        or out.dtype != dtype
        or not out.flags.c_contiguous
        or not out.flags.writeable
    ):
        raise ValueError(
            f"out must be a writeable C-contiguous {np.dtype(dtype)} array of shape {shape}"
        )
    return out
