"""Compiled twins of the particle filter's hot path (numba, one core, no Python per particle).

Every kernel computes the math of its numpy reference and is tested equal to it
(``tests/test_fast_kernels.py``, to 1e-10 or better on random states, near-pi included):

=============================  ===========================================================
kernel                         reference
=============================  ===========================================================
:func:`forward_kinematics`     :func:`jointbench.models.kinematics.forward_kinematics`
:class:`Likelihood`,           ``scipy.stats.multivariate_normal.logpdf`` of the observed
:func:`log_likelihood`         coordinates under Σy's observed sub-block, around the FK
:func:`integrate`              :func:`jointbench.models.rotations.integrate`
:func:`random_walk`            ``rotations.integrate(θ, step_sd * rng.standard_normal(θ.shape))``
:func:`difference`             :func:`jointbench.models.rotations.difference` (one origin)
:func:`weighted_mean`          :func:`jointbench.models.rotations.weighted_mean`
:func:`tangent_covariance`     :func:`jointbench.models.rotations.tangent_covariance`
:func:`within_box`             ``RangeOfMotion.within(θ, "attitude")`` (``models.limits``)
:func:`pose_jacobian`          ``kinematics.forward_kinematics`` and ``kinematics.jacobian``
                               of one state (and central differences)
:func:`clamp_box`              ``RangeOfMotion.clamp(θ, "attitude")``, bit for bit
``_fit_pose_kernel``           ``fitting.fit_pose`` with that clamp as ``project``
                               (through ``fitting.fit_pose_box``; same states, same
                               iterations at the tolerances in use)
:func:`log_matrices`           :func:`jointbench.models.rotations.log` (scipy's
                               ``from_matrix``, its orthonormalisation included)
:func:`twist_angles`           :func:`jointbench.models.rotations.revolute_angle`
``_passthrough_kernel``        ``SensorPassthrough._step_reference`` (one frame)
=============================  ===========================================================

The single-state kernels at the end of the module (IK, passthrough) are plain compiled
loops: there one call per frame replaces dozens of numpy/scipy calls, and it is the
Python overhead, not the arithmetic, that they remove.

The likelihood fuses, per particle, the forward kinematics (Rodrigues' formula down the
chain in ``skeleton.LIMBS`` order, as :mod:`jointbench.models.kinematics`) with the
Gaussian log-density of the observed coordinates under the full Σy::

    log g(y | θ) = -1/2 |W (y_o - f_o(θ))|^2 - sum(log diag L) - m/2 log(2 pi)

where ``o`` are the ``m`` observed coordinates, ``L`` the lower Cholesky factor of
``Σy[o, o]`` and ``W = L^-1``. ``W`` depends only on the mask, so :class:`Likelihood`
caches it per mask; a diagonal Σy takes a diagonal path (m instead of m(m+1)/2 products).

Why it is fast: particles are processed in blocks of 64 laid out as structures of arrays,
and every per-particle body is free of branches and of libm calls (sin/cos/atan are
polynomials here, conditionals are selects), so LLVM vectorises it across particles
(8 at a time with AVX-512). Compilation alone, per particle with libm, was 4-5x slower.

Kernels compile on first use and are cached on disk (``cache=True``; set
``JOINTBENCH_NO_CACHE`` to disable), so only the first run on a machine pays the compile
time. ``fastmath`` is off and ``error_model="numpy"`` (IEEE division, no Python
exceptions in the loops): the results must equal the references, not approximately.
The kernels release the GIL (threaded executors can run filters side by side); none is
parallel (one core per filter).
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict

import numpy as np
from numba import njit

from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_OBS,
    REVOLUTE_AXES,
    REVOLUTE_INDEX,
    SPHERICAL_STARTS,
    TRUNK_ATTACHMENTS,
    Skeleton,
)
from jointbench.models.whitening import BlockWhitening

__all__ = [
    "Likelihood",
    "clamp_box",
    "difference",
    "forward_kinematics",
    "integrate",
    "log_likelihood",
    "log_matrices",
    "pose_jacobian",
    "random_walk",
    "tangent_covariance",
    "twist_angles",
    "weighted_mean",
    "within_box",
]

_CACHE = os.environ.get("JOINTBENCH_NO_CACHE") is None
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
_BLOCK = 64
#: Particles per BLAS product (likelihood whitening, covariance): few calls, small buffers.
_CHUNK = 8 * _BLOCK

# The kernels below spell the state layout out (so that LLVM sees constants); this is it.
_LAYOUT = ((3, 6), (7, 10), (11, 14), (15, 18))  # (3-DOF start, 1-DOF index) per limb
_SPH = (0, 3, 7, 11, 15)
_REV = (6, 10, 14, 18)
if (
    tuple((JOINT_SLICES[p].start, JOINT_SLICES[r].start) for p, r, _, _ in LIMBS) != _LAYOUT
    or JOINT_SLICES["trunk"].start != 0
    or tuple(SPHERICAL_STARTS) != _SPH
    or tuple(REVOLUTE_INDEX) != _REV
):  # pragma: no cover - guards an edit of skeleton.py that this module did not follow
    raise ImportError("jointbench.models.fast: the state layout of skeleton.py has changed")
_REV_AXES = np.ascontiguousarray(np.stack([REVOLUTE_AXES[r] for _, r, _, _ in LIMBS]), float)
_ATTACH_ORDER = np.array([TRUNK_ATTACHMENTS.index(prox) for prox, _, _, _ in LIMBS])
_ONES = np.ones(N_DOF)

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
_TWO_PI = 2.0 * math.pi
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


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _select(condition: bool, if_true: float, if_false: float) -> float:
    """``if_true if condition else if_false`` with both already computed: an LLVM select.

    Written inline, the conditional expression becomes a branch whenever an arm holds a
    division, and branches stop the vectoriser.
    """
    return if_true if condition else if_false


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _sincos(x: float) -> tuple[float, float]:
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
    sin_x = _select(odd, c, s)
    cos_x = _select(odd, s, c)
    sin_x = _select(quadrant >= 2.0, -sin_x, sin_x)
    cos_x = _select((quadrant == 1.0) | (quadrant == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _atan_unit(t: float) -> float:
    """``atan(t)`` for t in [0, 1], branch-free."""
    reduced = t > _TAN_PI_8
    u = _select(reduced, (t - 1.0) / (t + 1.0), t)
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
    return _select(reduced, a + _PI_4, a)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _atan2_nonneg(y: float, x: float) -> float:
    """``atan2(y, x)`` for y, x >= 0 not both zero: an angle in [0, pi/2]."""
    swap = y > x
    t = _select(swap, x, y) / _select(swap, y, x)
    a = _atan_unit(t)
    return _select(swap, _PI_2 - a, a)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _rodrigues_coefficients(angle2: float) -> tuple[float, float]:
    """``a = sin(t)/t`` and ``b = (1 - cos t)/t^2`` of ``exp(K) = I + a K + b K^2``, t^2 given.

    The series below 1e-8 rad is ``kinematics.rodrigues``'; above, the half-angle forms
    ``2 s c / t`` and ``2 s^2 / t^2`` avoid the cancellation of ``1 - cos t``.
    """
    angle = math.sqrt(angle2)
    s, c = _sincos(0.5 * angle)
    small = angle < _RODRIGUES_SMALL
    # One division; the series' constants are multiplications (the terms they scale
    # are below 1e-16 where the series is used).
    inv = 1.0 / angle
    a = _select(small, 1.0 - angle2 * _SIXTH, 2.0 * s * c * inv)
    b = _select(small, 0.5 - angle2 * _TWENTY_FOURTH, 2.0 * s * s * (inv * inv))
    return a, b


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _rotmat(v0: float, v1: float, v2: float):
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


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _mv(m, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    """A row-major 9-tuple matrix times a vector."""
    return (
        m[0] * x0 + m[1] * x1 + m[2] * x2,
        m[3] * x0 + m[4] * x1 + m[5] * x2,
        m[6] * x0 + m[7] * x1 + m[8] * x2,
    )


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _rotate(w0: float, w1: float, w2: float, x0: float, x1: float, x2: float):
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


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _quat_from_rotvec(v0: float, v1: float, v2: float):
    """Unit quaternion (x, y, z, w) of a rotation vector: scipy's ``from_rotvec`` math."""
    angle2 = v0 * v0 + v1 * v1 + v2 * v2
    angle = math.sqrt(angle2)
    s, c = _sincos(0.5 * angle)
    small = angle <= _QUAT_SMALL
    scale = _select(small, 0.5 - angle2 * _Q2 + angle2 * angle2 * _Q4, s / angle)
    w = _select(small, 1.0 - 0.125 * angle2 + angle2 * angle2 * _W4, c)
    return v0 * scale, v1 * scale, v2 * scale, w


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _rotvec_from_quat(x: float, y: float, z: float, w: float):
    """Rotation vector, angle in [0, pi], of a unit quaternion: scipy's ``as_rotvec`` math.

    The angle is ``2 atan2(|v|, w)``, accurate near 0 and near pi where ``arccos`` of the
    trace is not; ``sin(angle / 2)`` of a unit quaternion is ``|v|`` itself.
    """
    # Canonical sign, as scipy: w >= 0, then the first non-zero of x, y, z positive.
    flip = (w < 0.0) | (
        (w == 0.0) & ((x < 0.0) | ((x == 0.0) & ((y < 0.0) | ((y == 0.0) & (z < 0.0)))))
    )
    sign = _select(flip, -1.0, 1.0)
    x = sign * x
    y = sign * y
    z = sign * z
    w = sign * w
    norm = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * _atan2_nonneg(norm, w)
    angle2 = angle * angle
    small = angle <= _QUAT_SMALL
    scale = _select(small, 2.0 + angle2 * _R2 + angle2 * angle2 * _R4, angle / norm)
    return scale * x, scale * y, scale * z


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _quat_product(px, py, pz, pw, qx, qy, qz, qw):
    """The Hamilton product p q of quaternions (x, y, z, w): scipy's composition."""
    return (
        pw * qx + qw * px + (py * qz - pz * qy),
        pw * qy + qw * py + (pz * qx - px * qz),
        pw * qz + qw * pz + (px * qy - py * qx),
        pw * qw - px * qx - py * qy - pz * qz,
    )


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _compose_rotvec(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float):
    """Rotation vector of ``exp(a) @ exp(b)``, through the quaternion product."""
    px, py, pz, pw = _quat_from_rotvec(a0, a1, a2)
    qx, qy, qz, qw = _quat_from_rotvec(b0, b1, b2)
    x, y, z, w = _quat_product(px, py, pz, pw, qx, qy, qz, qw)
    return _rotvec_from_quat(x, y, z, w)


# --- block kernels ------------------------------------------------------------------------
#
# A block holds up to _BLOCK particles as a structure of arrays in one flat buffer: DOF or
# coordinate j of particle i is at ``j * _BLOCK + i``. With the row stride a compile-time
# constant, LLVM proves the buffers' accesses apart with one check per buffer pair and
# vectorises the loops over i.


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _load_block(rows: np.ndarray, start: int, count: int, soa: np.ndarray) -> None:
    """``soa[j * B + i] = rows[start + i, j]`` for the block's ``count`` rows."""
    width = rows.shape[1]
    for i in range(count):
        for j in range(width):
            soa[j * _BLOCK + i] = rows[start + i, j]


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _store_block(soa: np.ndarray, start: int, count: int, rows: np.ndarray) -> None:
    """``rows[start + i, j] = soa[j * B + i]`` for the block's ``count`` rows."""
    width = rows.shape[1]
    for i in range(count):
        for j in range(width):
            rows[start + i, j] = soa[j * _BLOCK + i]


@njit(cache=_CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _limb(rt, c, p0: float, p1: float, p2: float, angle: float):
    """Shoulder/hip, elbow/knee and hand/foot (9-tuple) of one limb.

    ``rt`` is the trunk's rotation (9-tuple), ``c`` the limb's constants (attachment,
    upper bone, lower bone, revolute axis: 12-tuple), ``p`` its 3-DOF joint's rotation
    vector and ``angle`` its 1-DOF joint's. The chain of ``kinematics._chain`` associated
    to the right, so only matrix-vector products remain:
    ``p_dist = p_mid + R_trunk (R_prox (R_rev b_lower))``.
    """
    q0, q1, q2 = _mv(rt, c[0], c[1], c[2])
    rp = _rotmat(p0, p1, p2)
    u0, u1, u2 = _mv(rp, c[3], c[4], c[5])
    u0, u1, u2 = _mv(rt, u0, u1, u2)
    l0, l1, l2 = _rotate(angle * c[9], angle * c[10], angle * c[11], c[6], c[7], c[8])
    l0, l1, l2 = _mv(rp, l0, l1, l2)
    l0, l1, l2 = _mv(rt, l0, l1, l2)
    m0 = q0 + u0
    m1 = q1 + u1
    m2 = q2 + u2
    return q0, q1, q2, m0, m1, m2, m0 + l0, m1 + l1, m2 + l2


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _limb_constants(chain: np.ndarray, k: int):
    """Row ``k`` of the (4, 12) chain constants as a tuple (a value LLVM keeps in registers)."""
    r = chain[k]
    return (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _store9(pts: np.ndarray, o: int, i: int, p) -> None:
    """``pts[(o + r) * B + i] = p[r]`` for r < 9, spelled out.

    (A loop over a tuple indexed at run time becomes a switch, which stops the vectoriser.)
    """
    b = _BLOCK
    pts[o * b + i] = p[0]
    pts[(o + 1) * b + i] = p[1]
    pts[(o + 2) * b + i] = p[2]
    pts[(o + 3) * b + i] = p[3]
    pts[(o + 4) * b + i] = p[4]
    pts[(o + 5) * b + i] = p[5]
    pts[(o + 6) * b + i] = p[6]
    pts[(o + 7) * b + i] = p[7]
    pts[(o + 8) * b + i] = p[8]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _fk_block(states: np.ndarray, count: int, chain: np.ndarray, pts: np.ndarray) -> None:
    """Forward kinematics of a block: states (19 x B) to points (36 x B)."""
    limb0 = _limb_constants(chain, 0)
    limb1 = _limb_constants(chain, 1)
    limb2 = _limb_constants(chain, 2)
    limb3 = _limb_constants(chain, 3)
    b = _BLOCK
    for i in range(count):
        rt = _rotmat(states[i], states[b + i], states[2 * b + i])
        p = _limb(
            rt, limb0, states[3 * b + i], states[4 * b + i], states[5 * b + i], states[6 * b + i]
        )
        _store9(pts, 0, i, p)
        p = _limb(
            rt, limb1, states[7 * b + i], states[8 * b + i], states[9 * b + i], states[10 * b + i]
        )
        _store9(pts, 9, i, p)
        p = _limb(
            rt,
            limb2,
            states[11 * b + i],
            states[12 * b + i],
            states[13 * b + i],
            states[14 * b + i],
        )
        _store9(pts, 18, i, p)
        p = _limb(
            rt,
            limb3,
            states[15 * b + i],
            states[16 * b + i],
            states[17 * b + i],
            states[18 * b + i],
        )
        _store9(pts, 27, i, p)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fk_kernel(thetas, chain, out):
    states = np.empty(19 * _BLOCK)
    pts = np.empty(36 * _BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, _BLOCK):
        count = min(_BLOCK, n - start)
        _load_block(thetas, start, count, states)
        _fk_block(states, count, chain, pts)
        _store_block(pts, start, count, out)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _loglik_kernel(thetas, chain, y_obs, obs_index, whiten, diagonal, constant, out):
    """Log-densities of the observed coordinates, chunk by chunk of ``_CHUNK`` particles.

    Per block: forward kinematics, then the residuals ``y_o - f_o`` into the chunk's
    (m, chunk) array; per chunk, ``|W r|^2`` for every column: elementwise for a
    diagonal Σy, else by one BLAS product ``W @ R`` (W is lower triangular; BLAS on the
    full square is faster than the triangle in loops).
    """
    states = np.empty(19 * _BLOCK)
    pts = np.empty(36 * _BLOCK)
    m = obs_index.shape[0]
    resid = np.zeros((max(m, 1), _CHUNK))
    total = np.empty(_CHUNK)
    n = thetas.shape[0]
    for chunk in range(0, n, _CHUNK):
        used = min(_CHUNK, n - chunk)
        for start in range(chunk, chunk + used, _BLOCK):
            count = min(_BLOCK, n - start)
            _load_block(thetas, start, count, states)
            _fk_block(states, count, chain, pts)
            o = start - chunk
            for j in range(m):
                y_j = y_obs[j]
                row = obs_index[j] * _BLOCK
                for i in range(count):
                    resid[j, o + i] = y_j - pts[row + i]
        for i in range(used):
            total[i] = 0.0
        if diagonal:
            for j in range(m):
                w_j = whiten[j, j]
                for i in range(used):
                    d = w_j * resid[j, i]
                    total[i] += d * d
        elif m > 0:
            if used < _CHUNK:  # the last chunk's unused columns must stay finite
                resid[:, used:] = 0.0
            white = np.dot(whiten, resid)
            for j in range(m):
                for i in range(used):
                    total[i] += white[j, i] * white[j, i]
        for i in range(used):
            out[chunk + i] = constant - 0.5 * total[i]


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _compose_into(states, steps, result, i: int, s: int) -> None:
    o = s * _BLOCK + i
    c0, c1, c2 = _compose_rotvec(
        states[o],
        states[o + _BLOCK],
        states[o + 2 * _BLOCK],
        steps[o],
        steps[o + _BLOCK],
        steps[o + 2 * _BLOCK],
    )
    result[o] = c0
    result[o + _BLOCK] = c1
    result[o + 2 * _BLOCK] = c2


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _integrate_block(states, steps, count, result) -> None:
    """``result = states ⊕ steps`` on (19 x B) blocks."""
    b = _BLOCK
    for i in range(count):
        _compose_into(states, steps, result, i, 0)
        _compose_into(states, steps, result, i, 3)
        _compose_into(states, steps, result, i, 7)
        _compose_into(states, steps, result, i, 11)
        _compose_into(states, steps, result, i, 15)
        result[6 * b + i] = states[6 * b + i] + steps[6 * b + i]
        result[10 * b + i] = states[10 * b + i] + steps[10 * b + i]
        result[14 * b + i] = states[14 * b + i] + steps[14 * b + i]
        result[18 * b + i] = states[18 * b + i] + steps[18 * b + i]


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _integrate_kernel(thetas, deltas, scale, out):
    """``out = thetas ⊕ (scale * deltas)``, scale per DOF (19,); ``out`` may be ``thetas``."""
    states = np.empty(19 * _BLOCK)
    steps = np.empty(19 * _BLOCK)
    result = np.empty(19 * _BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, _BLOCK):
        count = min(_BLOCK, n - start)
        _load_block(thetas, start, count, states)
        _load_block(deltas, start, count, steps)
        for j in range(19):
            scale_j = scale[j]
            for i in range(count):
                steps[j * _BLOCK + i] *= scale_j
        _integrate_block(states, steps, count, result)
        _store_block(result, start, count, out)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _accumulate_moments(work, i: int, w_i: float, j: int, s: int, p: int) -> None:
    """Add ``w q q^T`` of joint j (state rows s..s+2) to its partial sums at row ``p``."""
    o = s * _BLOCK + i
    q0, q1, q2, q3 = _quat_from_rotvec(work[o], work[o + _BLOCK], work[o + 2 * _BLOCK])
    b = _BLOCK
    e = p + 10 * j * b + i
    work[e] += w_i * q0 * q0
    work[e + b] += w_i * q0 * q1
    work[e + 2 * b] += w_i * q0 * q2
    work[e + 3 * b] += w_i * q0 * q3
    work[e + 4 * b] += w_i * q1 * q1
    work[e + 5 * b] += w_i * q1 * q2
    work[e + 6 * b] += w_i * q1 * q3
    work[e + 7 * b] += w_i * q2 * q2
    work[e + 8 * b] += w_i * q2 * q3
    work[e + 9 * b] += w_i * q3 * q3


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _moments_block(work: np.ndarray, count: int) -> None:
    """Add a block's ``w q q^T`` and ``w angle`` to the per-lane partial sums.

    ``work`` holds the states (rows 0-18), the weights (row 19) and the partial sums
    (rows 20-73: 10 upper-triangle entries per 3-DOF joint, then the 4 angles). One buffer,
    so that LLVM sees every access at a constant distance and vectorises without checks.
    """
    b = _BLOCK
    p = 20 * b
    for i in range(count):
        w_i = work[19 * b + i]
        _accumulate_moments(work, i, w_i, 0, 0, p)
        _accumulate_moments(work, i, w_i, 1, 3, p)
        _accumulate_moments(work, i, w_i, 2, 7, p)
        _accumulate_moments(work, i, w_i, 3, 11, p)
        _accumulate_moments(work, i, w_i, 4, 15, p)
        work[p + 50 * b + i] += w_i * work[6 * b + i]
        work[p + 51 * b + i] += w_i * work[10 * b + i]
        work[p + 52 * b + i] += w_i * work[14 * b + i]
        work[p + 53 * b + i] += w_i * work[18 * b + i]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _moments_kernel(thetas, weights, moments, rev_mean):
    """Sums over particles of ``w q q^T`` per 3-DOF joint (5, 4, 4) and of ``w angle`` (4,)."""
    b = _BLOCK
    # Per-lane partial sums, added across lanes only at the end: the block loop stays a
    # SIMD loop without reassociating any sum.
    work = np.zeros(74 * b)
    p = 20 * b
    n = thetas.shape[0]
    for start in range(0, n, b):
        count = min(b, n - start)
        _load_block(thetas, start, count, work)
        for i in range(count):
            work[19 * b + i] = weights[start + i]
        _moments_block(work, count)
    for j in range(5):
        e = 10 * j
        for a in range(4):
            for c in range(a, 4):
                value = 0.0
                for i in range(b):
                    value += work[p + e * b + i]
                moments[j, a, c] = value
                moments[j, c, a] = value
                e += 1
    for j in range(4):
        value = 0.0
        for i in range(b):
            value += work[p + (50 + j) * b + i]
        rev_mean[j] = value


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _relative_into(states, result, i: int, s: int, q) -> None:
    """``result[s:s+3] = log(exp(a)^T exp(θ_i[s:s+3]))`` with ``q`` the quaternion of a."""
    o = s * _BLOCK + i
    bx, by, bz, bw = _quat_from_rotvec(states[o], states[o + _BLOCK], states[o + 2 * _BLOCK])
    x, y, z, w = _quat_product(-q[0], -q[1], -q[2], q[3], bx, by, bz, bw)
    c0, c1, c2 = _rotvec_from_quat(x, y, z, w)
    result[o] = c0
    result[o + _BLOCK] = c1
    result[o + 2 * _BLOCK] = c2


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _quat4(quats: np.ndarray, j: int):
    return quats[j, 0], quats[j, 1], quats[j, 2], quats[j, 3]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _difference_block(states, count, quats, origin, result) -> None:
    """``result = difference(origin, states)`` on (19 x B) blocks; ``quats`` (5, 4) of origin."""
    q0 = _quat4(quats, 0)
    q1 = _quat4(quats, 1)
    q2 = _quat4(quats, 2)
    q3 = _quat4(quats, 3)
    q4 = _quat4(quats, 4)
    r6 = origin[6]
    r10 = origin[10]
    r14 = origin[14]
    r18 = origin[18]
    b = _BLOCK
    for i in range(count):
        _relative_into(states, result, i, 0, q0)
        _relative_into(states, result, i, 3, q1)
        _relative_into(states, result, i, 7, q2)
        _relative_into(states, result, i, 11, q3)
        _relative_into(states, result, i, 15, q4)
        result[6 * b + i] = states[6 * b + i] - r6
        result[10 * b + i] = states[10 * b + i] - r10
        result[14 * b + i] = states[14 * b + i] - r14
        result[18 * b + i] = states[18 * b + i] - r18


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _difference_kernel(origin, thetas, out):
    """``out = difference(origin, thetas)``: origin (19,), thetas and out (N, 19)."""
    quats = np.empty((5, 4))
    for j in range(5):
        s = _SPH[j]
        q = _quat_from_rotvec(origin[s], origin[s + 1], origin[s + 2])
        for k in range(4):
            quats[j, k] = q[k]
    states = np.empty(19 * _BLOCK)
    result = np.empty(19 * _BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, _BLOCK):
        count = min(_BLOCK, n - start)
        _load_block(thetas, start, count, states)
        _difference_block(states, count, quats, origin, result)
        _store_block(result, start, count, out)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _covariance_kernel(origin, thetas, weights, cov):
    """``cov = sum_i w_i d_i d_i^T`` with ``d_i = difference(origin, thetas[i])`` (19, 19).

    The tangent vectors of a chunk of particles are gathered as rows of a (19, chunk)
    array (one DOF per row) and multiplied with their weighted copy by BLAS, chunk after
    chunk: a few products, and no temporary growing with N.
    """
    quats = np.empty((5, 4))
    for j in range(5):
        s = _SPH[j]
        q = _quat_from_rotvec(origin[s], origin[s + 1], origin[s + 2])
        for k in range(4):
            quats[j, k] = q[k]
    n = thetas.shape[0]
    d = np.zeros((19, _CHUNK))
    dw = np.zeros((19, _CHUNK))
    states = np.empty(19 * _BLOCK)
    result = np.empty(19 * _BLOCK)
    cov[:, :] = 0.0
    for chunk in range(0, n, _CHUNK):
        used = min(_CHUNK, n - chunk)
        for start in range(chunk, chunk + used, _BLOCK):
            count = min(_BLOCK, n - start)
            _load_block(thetas, start, count, states)
            _difference_block(states, count, quats, origin, result)
            o = start - chunk
            for j in range(19):
                for i in range(count):
                    value = result[j * _BLOCK + i]
                    d[j, o + i] = value
                    dw[j, o + i] = value * weights[start + i]
        if used < _CHUNK:  # the last chunk's unused columns count for nothing
            d[:, used:] = 0.0
            dw[:, used:] = 0.0
        cov += np.dot(dw, d.T)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _in_box3(states, i: int, s: int, lower, upper) -> bool:
    """Whether the canonical attitude vector of DOF s..s+2 lies in its box (``limits``).

    As ``limits.canonical_attitude``: an angle beyond pi is wrapped into [-pi, pi), which
    flips the axis when negative; then each component is compared with its bounds.
    NaN is outside.
    """
    b = _BLOCK
    v0 = states[s * b + i]
    v1 = states[(s + 1) * b + i]
    v2 = states[(s + 2) * b + i]
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    wrapped = angle - _TWO_PI * math.floor((angle + math.pi) / _TWO_PI)
    scale = _select(angle > math.pi, wrapped / angle, 1.0)
    c0 = v0 * scale
    c1 = v1 * scale
    c2 = v2 * scale
    return (
        (c0 >= lower[s])
        & (c0 <= upper[s])
        & (c1 >= lower[s + 1])
        & (c1 <= upper[s + 1])
        & (c2 >= lower[s + 2])
        & (c2 <= upper[s + 2])
    )


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _in_range1(states, i: int, r: int, lower, upper) -> bool:
    a = states[r * _BLOCK + i]
    return (a >= lower[r]) & (a <= upper[r])


@njit(cache=_CACHE, fastmath=False, error_model="numpy", inline="always")
def _tuple19(a: np.ndarray):
    return (
        a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9],
        a[10], a[11], a[12], a[13], a[14], a[15], a[16], a[17], a[18],
    )  # fmt: skip


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _within_block(states, count: int, lower_array, upper_array, inside) -> None:
    """``inside[i] = 1.0`` where state i of the block is inside the box, else 0.0."""
    lower = _tuple19(lower_array)
    upper = _tuple19(upper_array)
    for i in range(count):
        ok = (
            _in_box3(states, i, 0, lower, upper)
            & _in_box3(states, i, 3, lower, upper)
            & _in_range1(states, i, 6, lower, upper)
            & _in_box3(states, i, 7, lower, upper)
            & _in_range1(states, i, 10, lower, upper)
            & _in_box3(states, i, 11, lower, upper)
            & _in_range1(states, i, 14, lower, upper)
            & _in_box3(states, i, 15, lower, upper)
            & _in_range1(states, i, 18, lower, upper)
        )
        inside[i] = _select(ok, 1.0, 0.0)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _within_kernel(thetas, lower, upper, out):
    states = np.empty(19 * _BLOCK)
    inside = np.empty(_BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, _BLOCK):
        count = min(_BLOCK, n - start)
        _load_block(thetas, start, count, states)
        _within_block(states, count, lower, upper, inside)
        for i in range(count):
            out[start + i] = inside[i] != 0.0


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _mean_kernel(thetas, weights, out):
    """``rotations.weighted_mean``: per 3-DOF joint the principal eigenvector of
    ``sum w q q^T`` (scipy's ``Rotation.mean``: LAPACK's symmetric eigensolver), per
    1-DOF joint the weighted mean angle. ``weights`` sum to 1."""
    moments = np.empty((5, 4, 4))
    rev_mean = np.empty(4)
    _moments_kernel(thetas, weights, moments, rev_mean)
    for j in range(5):
        _, vectors = np.linalg.eigh(moments[j])  # ascending eigenvalues
        s = _SPH[j]
        c0, c1, c2 = _rotvec_from_quat(vectors[0, 3], vectors[1, 3], vectors[2, 3], vectors[3, 3])
        out[s] = c0
        out[s + 1] = c1
        out[s + 2] = c2
    for j in range(4):
        out[_REV[j]] = rev_mean[j]


# --- public API -----------------------------------------------------------------------


def _as_states(thetas: np.ndarray, name: str = "thetas") -> np.ndarray:
    # The common case (a C-contiguous float64 array) skips the conversion call.
    if not (
        isinstance(thetas, np.ndarray) and thetas.dtype == np.float64 and thetas.flags.c_contiguous
    ):
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    if thetas.ndim != 2 or thetas.shape[1] != N_DOF:
        raise ValueError(f"{name} must have shape (N, {N_DOF}), got {thetas.shape}")
    return thetas


def _out(out: np.ndarray | None, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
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


def _chain_constants(skeleton: Skeleton) -> np.ndarray:
    """Per limb (``LIMBS`` order): attachment, upper bone, lower bone, revolute axis, (4, 12)."""
    bones = skeleton.bone_vectors
    attach = skeleton.attachment_array[_ATTACH_ORDER]
    chain = np.concatenate([attach, bones[0::2], bones[1::2], _REV_AXES], axis=1)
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
    thetas = _as_states(thetas)
    out = _out(out, (thetas.shape[0], N_OBS))
    _fk_kernel(thetas, _chain_constants(skeleton), out)
    return out


def integrate(thetas: np.ndarray, deltas: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """States moved by tangent vectors (local frame): the compiled ``rotations.integrate``.

    Parameters
    ----------
    thetas, deltas : array, shape (N, 19) or (19,)
        Broadcast against each other (one state moved by many steps, or many by one).
    out : array, shape (N, 19), optional
        May be ``thetas`` itself (each row is read before it is written).

    Returns
    -------
    array, shape (N, 19), or (19,) when both inputs are single states
        ``thetas ⊕ deltas``: rotation vectors composed ``exp(a) @ exp(d)`` (angle in
        [0, pi]), revolute angles added.
    """
    single = np.ndim(thetas) == 1 and np.ndim(deltas) == 1
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    deltas = np.atleast_2d(np.asarray(deltas, dtype=np.float64))
    if thetas.shape != deltas.shape:
        try:
            thetas, deltas = np.broadcast_arrays(thetas, deltas)
        except ValueError:
            raise ValueError(
                f"thetas {thetas.shape} and deltas {deltas.shape} do not broadcast"
            ) from None
    thetas = _as_states(thetas)
    deltas = _as_states(deltas, "deltas")
    out = _out(out, thetas.shape)
    _integrate_kernel(thetas, deltas, _ONES, out)
    return out[0] if single else out


def random_walk(
    thetas: np.ndarray,
    step_sd: np.ndarray,
    rng: np.random.Generator,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """One step of the random walk in the tangent space, for every particle.

    Equal to ``rotations.integrate(thetas, step_sd * rng.standard_normal(thetas.shape))``
    with the same generator state (the same draws, in the same order).

    Parameters
    ----------
    thetas : array, shape (N, 19)
    step_sd : array, shape (19,)
        Standard deviation of the step per DOF (radians).
    rng : numpy.random.Generator
    out : array, shape (N, 19), optional
        May be ``thetas`` itself (in-place step).

    Returns
    -------
    array, shape (N, 19)
    """
    thetas = _as_states(thetas)
    step_sd = np.ascontiguousarray(step_sd, dtype=np.float64)
    if step_sd.shape != (N_DOF,):
        raise ValueError(f"step_sd must have shape ({N_DOF},), got {step_sd.shape}")
    out = _out(out, thetas.shape)
    normals = rng.standard_normal(thetas.shape)
    _integrate_kernel(thetas, normals, step_sd, out)
    return out


def weighted_mean(thetas: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean posture on the manifold: the compiled ``rotations.weighted_mean``.

    The chordal L2 mean of each 3-DOF joint (the principal eigenvector of the weighted sum
    of ``q q^T`` over the particles' quaternions, as ``scipy``'s ``Rotation.mean``) and the
    weighted arithmetic mean of each 1-DOF angle.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    weights : array, shape (N,), optional
        Non-negative, summing to anything positive; uniform when None.

    Returns
    -------
    array, shape (19,)
    """
    thetas = _as_states(thetas)
    n = thetas.shape[0]
    if weights is None:
        weights = np.full(n, 1.0 / n)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {weights.shape}")
    weights = weights / weights.sum()
    out = np.empty(N_DOF)
    _mean_kernel(thetas, weights, out)
    return out


def difference(origin: np.ndarray, thetas: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Tangent vectors from one state to many: the compiled ``rotations.difference``.

    Parameters
    ----------
    origin : array, shape (19,)
    thetas : array, shape (N, 19)
    out : array, shape (N, 19), optional

    Returns
    -------
    array, shape (N, 19)
        ``delta_i`` with ``integrate(origin, delta_i) == thetas[i]``: for the 3-DOF joints
        the rotation vector of ``exp(a0).T @ exp(a_i)``, for the 1-DOF joints the difference.
    """
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    if origin.shape != (N_DOF,):
        raise ValueError(f"origin must have shape ({N_DOF},), got {origin.shape}")
    thetas = _as_states(thetas)
    out = _out(out, thetas.shape)
    _difference_kernel(origin, thetas, out)
    return out


def tangent_covariance(
    thetas: np.ndarray, mean: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Weighted covariance of states around ``mean`` in its tangent space: the compiled
    ``rotations.tangent_covariance``.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    mean : array, shape (19,)
    weights : array, shape (N,), optional
        Non-negative, any positive total; uniform when None.

    Returns
    -------
    array, shape (19, 19)
        Radians squared.
    """
    thetas = _as_states(thetas)
    mean = np.ascontiguousarray(mean, dtype=np.float64)
    if mean.shape != (N_DOF,):
        raise ValueError(f"mean must have shape ({N_DOF},), got {mean.shape}")
    n = thetas.shape[0]
    w = np.full(n, 1.0 / n) if weights is None else np.asarray(weights, float) / np.sum(weights)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {w.shape}")
    cov = np.empty((N_DOF, N_DOF))
    _covariance_kernel(mean, thetas, np.ascontiguousarray(w), cov)
    return cov


def within_box(thetas: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each state is inside a box on its canonical attitude components.

    The compiled ``RangeOfMotion.within(thetas, "attitude")`` with
    ``lower = rom.lower``, ``upper = rom.upper``: every 3-DOF attitude vector is first
    brought to an angle in [0, pi] (``limits.canonical_attitude``), then all 19
    components are compared with their bounds. NaN is outside.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    lower, upper : array, shape (19,)
        Radians.

    Returns
    -------
    array of bool, shape (N,)
    """
    thetas = _as_states(thetas)
    lower = np.ascontiguousarray(lower, dtype=np.float64)
    upper = np.ascontiguousarray(upper, dtype=np.float64)
    if lower.shape != (N_DOF,) or upper.shape != (N_DOF,):
        raise ValueError(f"lower and upper must have shape ({N_DOF},)")
    out = np.empty(thetas.shape[0], dtype=np.bool_)
    _within_kernel(thetas, lower, upper, out)
    return out


class Likelihood:
    """The Gaussian observation log-likelihood of many states, fused with the FK.

    Built once per run from the skeleton and Σy; the whitening factor of each observed
    mask is computed on first use and kept (a few masks recur along a recording).

    Parameters
    ----------
    skeleton : Skeleton
    obs_cov : array, shape (36, 36)
        Σy in square metres (``NoiseModel.obs_cov``), symmetric positive definite.
    max_masks : int
        How many masks' factors to keep (least recently used dropped first).

    Notes
    -----
    In a particle filter::

        lik = Likelihood(skeleton, noise_model.obs_cov)                    # in reset
        log_g = lik(particles, frame.observation, frame.observed_mask)     # in step, (N,)

    """

    def __init__(self, skeleton: Skeleton, obs_cov: np.ndarray, max_masks: int = 64) -> None:
        cov = np.array(obs_cov, dtype=np.float64)
        if cov.shape != (N_OBS, N_OBS):
            raise ValueError(f"obs_cov must have shape ({N_OBS}, {N_OBS}), got {cov.shape}")
        if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=0, atol=1e-12):
            raise ValueError("obs_cov must be finite and symmetric")
        self.skeleton = skeleton
        self.obs_cov = cov
        self.diagonal = bool(np.all(cov[~np.eye(N_OBS, dtype=bool)] == 0.0))
        self.max_masks = int(max_masks)
        self._chain = _chain_constants(skeleton)
        self._factors = BlockWhitening(cov, max_masks)

    def factor(self, observed_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Observed indices (m,), whitening ``W = L^-1`` (m, m) and the log-normaliser.

        ``L`` is the lower Cholesky factor of ``obs_cov[o][:, o]``; the constant is
        ``-sum(log diag L) - m/2 log(2 pi)`` (:class:`jointbench.models.whitening.BlockWhitening`).
        """
        mask = np.asarray(observed_mask, dtype=bool).reshape(-1)
        if mask.shape != (N_OBS,):
            raise ValueError(f"observed_mask must have shape ({N_OBS},), got {mask.shape}")
        return self._factors.factor(mask)

    def __call__(
        self,
        particles: np.ndarray,
        y: np.ndarray,
        observed_mask: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Log-likelihood of the observation for every particle.

        Parameters
        ----------
        particles : array, shape (N, 19)
        y : array, shape (36,)
            Observed coordinates in metres (NaN where not observed: they are not read).
        observed_mask : array of bool, shape (36,)
        out : array, shape (N,), optional

        Returns
        -------
        array, shape (N,)
            ``log N(y_o; f_o(θ_i), Σy[o, o])``; all zeros when nothing is observed.
        """
        particles = _as_states(particles, "particles")
        y = np.asarray(y, dtype=np.float64)
        if y.size != N_OBS:
            raise ValueError(f"y must have {N_OBS} values, got shape {y.shape}")
        index, whiten, constant = self.factor(observed_mask)
        y_obs = np.ascontiguousarray(y.reshape(N_OBS)[index])
        out = _out(out, (particles.shape[0],))
        _loglik_kernel(
            particles,
            self._chain,
            y_obs,
            index,
            whiten,
            self.diagonal,
            constant,
            out,
        )
        return out


# Likelihoods built by log_likelihood(), keyed by the identity of their inputs. Entries
# hold the skeleton and Σy themselves, so an id cannot be reused while it is cached.
_LIKELIHOODS: OrderedDict[tuple, tuple[Skeleton, np.ndarray, Likelihood]] = OrderedDict()
_MAX_LIKELIHOODS = 8


def log_likelihood(
    skeleton: Skeleton,
    particles: np.ndarray,
    y: np.ndarray,
    observed_mask: np.ndarray,
    obs_cov: np.ndarray,
) -> np.ndarray:
    """Log-likelihood of ``y`` for every particle, fused with the FK (see :class:`Likelihood`).

    Convenience form of ``Likelihood(skeleton, obs_cov)(particles, y, observed_mask)``
    that keeps the :class:`Likelihood` (and its per-mask factors) between calls for the
    same ``skeleton`` and ``obs_cov`` objects. A writeable ``obs_cov`` is keyed by its
    content instead, so editing it in place cannot serve a stale factor.

    Parameters
    ----------
    skeleton : Skeleton
    particles : array, shape (N, 19)
    y : array, shape (36,)
    observed_mask : array of bool, shape (36,)
    obs_cov : array, shape (36, 36)

    Returns
    -------
    array, shape (N,)
    """
    cov_key = (
        np.asarray(obs_cov).tobytes()
        if getattr(obs_cov, "flags", None) is None or obs_cov.flags.writeable
        else id(obs_cov)
    )
    key = (id(skeleton), cov_key)
    hit = _LIKELIHOODS.get(key)
    if hit is None or hit[0] is not skeleton:
        lik = Likelihood(skeleton, obs_cov)
        _LIKELIHOODS[key] = (skeleton, obs_cov, lik)
        if len(_LIKELIHOODS) > _MAX_LIKELIHOODS:
            _LIKELIHOODS.popitem(last=False)
    else:
        _LIKELIHOODS.move_to_end(key)
        lik = hit[2]
    return lik(particles, y, observed_mask)


# --- one state at a time: forward kinematics with its Jacobian, and the pose solver ------
#
# The per-frame solvers (``dls-ik``, calibration) work on one state, where the cost is
# Python overhead, not arithmetic: the whole Levenberg-Marquardt loop of
# ``fitting.fit_pose`` is compiled here so a frame is one call. Scalar math as above
# (polynomial trig, scipy's quaternion formulas); no blocks (one state has nothing to
# vectorise across).


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _pose_jacobian_kernel(theta, chain, points, jac) -> None:
    """FK ``points`` (36,) and its Jacobian ``jac`` (36, 19) of one state (zeroed here).

    The math of ``kinematics.jacobian``: a 3-DOF joint's column ``i`` moves every point
    downstream of it by ``w × (p - p_joint)`` with ``w`` the ``i``-th axis of the joint's
    child frame; the 1-DOF joint's column uses its axis in the upper segment's frame.
    """
    jac[:, :] = 0.0
    rt = _rotmat(theta[0], theta[1], theta[2])
    for k in range(4):
        c = _limb_constants(chain, k)
        s = 3 + 4 * k
        r = s + 3
        p = _limb(rt, c, theta[s], theta[s + 1], theta[s + 2], theta[r])
        for j in range(9):
            points[9 * k + j] = p[j]
        rp = _rotmat(theta[s], theta[s + 1], theta[s + 2])
        # Columns of R_upper = R_trunk R_prox: R_trunk times the columns of R_prox.
        for i in range(3):
            w0, w1, w2 = _mv(rt, rp[i], rp[3 + i], rp[6 + i])
            for q in range(1, 3):
                d0 = p[3 * q] - p[0]
                d1 = p[3 * q + 1] - p[1]
                d2 = p[3 * q + 2] - p[2]
                o = 9 * k + 3 * q
                jac[o, s + i] = w1 * d2 - w2 * d1
                jac[o + 1, s + i] = w2 * d0 - w0 * d2
                jac[o + 2, s + i] = w0 * d1 - w1 * d0
        a0, a1, a2 = _mv(rp, c[9], c[10], c[11])
        w0, w1, w2 = _mv(rt, a0, a1, a2)
        d0 = p[6] - p[3]
        d1 = p[7] - p[4]
        d2 = p[8] - p[5]
        o = 9 * k + 6
        jac[o, r] = w1 * d2 - w2 * d1
        jac[o + 1, r] = w2 * d0 - w0 * d2
        jac[o + 2, r] = w0 * d1 - w1 * d0
    # Trunk: rotating about its own axes (its joint at the origin) moves every point.
    for i in range(3):
        w0 = rt[i]
        w1 = rt[3 + i]
        w2 = rt[6 + i]
        for n in range(12):
            x0 = points[3 * n]
            x1 = points[3 * n + 1]
            x2 = points[3 * n + 2]
            jac[3 * n, i] = w1 * x2 - w2 * x1
            jac[3 * n + 1, i] = w2 * x0 - w0 * x2
            jac[3 * n + 2, i] = w0 * x1 - w1 * x0


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _integrate_one(theta, delta, out) -> None:
    """``rotations.integrate`` of one state (scipy's quaternion composition per joint)."""
    for s in _SPH:
        r0, r1, r2 = _compose_rotvec(
            theta[s], theta[s + 1], theta[s + 2], delta[s], delta[s + 1], delta[s + 2]
        )
        out[s] = r0
        out[s + 1] = r1
        out[s + 2] = r2
    for r in _REV:
        out[r] = theta[r] + delta[r]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _difference_norm(theta0, theta1) -> float:
    """``|rotations.difference(theta0, theta1)|`` of one pair of states."""
    total = 0.0
    for s in _SPH:
        r0, r1, r2 = _compose_rotvec(
            -theta0[s], -theta0[s + 1], -theta0[s + 2], theta1[s], theta1[s + 1], theta1[s + 2]
        )
        total += r0 * r0 + r1 * r1 + r2 * r2
    for r in _REV:
        d = theta1[r] - theta0[r]
        total += d * d
    return math.sqrt(total)


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _clamp_box_one(theta, lower, upper, out) -> None:
    """``RangeOfMotion.clamp(θ, "attitude")`` of one state, into ``out``.

    As the reference: each attitude vector is first canonicalised (angle wrapped into
    [0, pi]); a joint inside its box keeps its input components bit for bit, a joint
    outside gets its canonical components clipped. 1-DOF joints are clipped as they are.
    """
    for j in range(N_DOF):
        out[j] = theta[j]
    for s in _SPH:
        v0 = theta[s]
        v1 = theta[s + 1]
        v2 = theta[s + 2]
        angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if angle > math.pi:
            # rotations.wrap_angle: (x + pi) % 2 pi - pi (Python's float modulo)
            wrapped = ((angle + math.pi) % (2 * math.pi)) - math.pi
            scale = wrapped / angle
            v0 *= scale
            v1 *= scale
            v2 *= scale
        bad = (
            (v0 < lower[s])
            or (v0 > upper[s])
            or (v1 < lower[s + 1])
            or (v1 > upper[s + 1])
            or (v2 < lower[s + 2])
            or (v2 > upper[s + 2])
        )
        if bad:
            out[s] = min(max(v0, lower[s]), upper[s])
            out[s + 1] = min(max(v1, lower[s + 1]), upper[s + 1])
            out[s + 2] = min(max(v2, lower[s + 2]), upper[s + 2])
    for r in _REV:
        v = theta[r]
        if v < lower[r] or v > upper[r]:
            out[r] = min(max(v, lower[r]), upper[r])


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac):
    """``e = W (f_o(θ) - y_o)`` and ``jac = W J_o(θ)`` (the fit's residual and Jacobian)."""
    _pose_jacobian_kernel(theta, chain, points, jac_full)
    m = obs_index.shape[0]
    for a in range(m):
        raw[a] = points[obs_index[a]] - y_o[a]
        raw_jac[a, :] = jac_full[obs_index[a], :]
    np.dot(whiten, raw, e)
    np.dot(whiten, raw_jac, jac)


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _solve_spd(system, rhs, chol, out) -> None:
    """``out = system⁻¹ rhs`` for a symmetric positive definite (19, 19) ``system``.

    Cholesky and two triangular substitutions in loops: the damped normal matrix
    ``JᵀJ + μ I`` (μ > 0) is SPD, and LAPACK's general solver costs more in call
    overhead than the arithmetic at this size. Falls back to LU when the factorisation
    meets a non-positive pivot (rounding on a numerically singular system).
    """
    n = system.shape[0]
    for j in range(n):
        d = system[j, j]
        for k in range(j):
            d -= chol[j, k] * chol[j, k]
        if not d > 0.0:
            out[:] = np.linalg.solve(system, rhs)
            return
        d = math.sqrt(d)
        chol[j, j] = d
        for i in range(j + 1, n):
            v = system[i, j]
            for k in range(j):
                v -= chol[i, k] * chol[j, k]
            chol[i, j] = v / d
    for i in range(n):
        v = rhs[i]
        for k in range(i):
            v -= chol[i, k] * out[k]
        out[i] = v / chol[i, i]
    for i in range(n - 1, -1, -1):
        v = out[i]
        for k in range(i + 1, n):
            v -= chol[k, i] * out[k]
        out[i] = v / chol[i, i]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _points_one(theta, chain, points) -> None:
    """Forward kinematics of one state into ``points`` (36,)."""
    rt = _rotmat(theta[0], theta[1], theta[2])
    for k in range(4):
        s = 3 + 4 * k
        p = _limb(rt, _limb_constants(chain, k), theta[s], theta[s + 1], theta[s + 2], theta[s + 3])
        for j in range(9):
            points[9 * k + j] = p[j]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _residual_only(theta, chain, y_o, obs_index, whiten, points, raw, e) -> None:
    """``e = W (f_o(θ) - y_o)``."""
    _points_one(theta, chain, points)
    m = obs_index.shape[0]
    for a in range(m):
        raw[a] = points[obs_index[a]] - y_o[a]
    np.dot(whiten, raw, e)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fit_pose_kernel(
    initial,
    chain,
    y_o,
    obs_index,
    whiten,
    damping,
    max_iterations,
    tolerance,
    use_box,
    lower,
    upper,
    max_damping,
    theta_out,
):
    """``fitting.fit_pose`` without a prior, the projection a box: one compiled call.

    The same Levenberg-Marquardt iteration, step for step (see that function). Returns
    ``(iterations, residual_norm, converged)``; the state goes into ``theta_out``.
    """
    m = obs_index.shape[0]
    theta = np.empty(N_DOF)
    if use_box:
        _clamp_box_one(initial, lower, upper, theta)
    else:
        theta[:] = initial
    points = np.empty(N_OBS)
    jac_full = np.empty((N_OBS, N_DOF))
    e = np.empty(m)
    e_new = np.empty(m)
    jac = np.empty((m, N_DOF))
    raw = np.empty(m)
    raw_jac = np.empty((m, N_DOF))
    hessian = np.empty((N_DOF, N_DOF))
    gradient = np.empty(N_DOF)
    _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac)
    jac_t = np.ascontiguousarray(jac.T)
    np.dot(jac_t, jac, hessian)
    np.dot(jac_t, e, gradient)
    cost = 0.5 * np.dot(e, e)
    mu = 0.0
    for j in range(N_DOF):
        mu = max(mu, hessian[j, j])
    mu = damping * mu
    if not mu > 0:
        mu = damping
    nu = 2.0
    converged = np.max(np.abs(gradient)) <= tolerance
    iterations = 0
    candidate = np.empty(N_DOF)
    moved_state = np.empty(N_DOF)
    system = np.empty((N_DOF, N_DOF))
    chol = np.zeros((N_DOF, N_DOF))
    step = np.empty(N_DOF)
    minus_gradient = np.empty(N_DOF)
    while not converged and iterations < max_iterations:
        iterations += 1
        system[:, :] = hessian
        for j in range(N_DOF):
            system[j, j] += mu
            minus_gradient[j] = -gradient[j]
        _solve_spd(system, minus_gradient, chol, step)
        if use_box:
            _integrate_one(theta, step, moved_state)
            _clamp_box_one(moved_state, lower, upper, candidate)
            moved = _difference_norm(theta, candidate)
        else:
            _integrate_one(theta, step, candidate)
            moved = math.sqrt(np.dot(step, step))
        if moved <= tolerance * (math.sqrt(np.dot(theta, theta)) + tolerance):
            converged = True
            break
        _residual_only(candidate, chain, y_o, obs_index, whiten, points, raw, e_new)
        cost_new = 0.5 * np.dot(e_new, e_new)
        predicted = 0.5 * np.dot(step, mu * step - gradient)
        gain = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if cost_new < cost and gain > 0:
            theta[:] = candidate
            cost = cost_new
            _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac)
            jac_t[:, :] = jac.T
            np.dot(jac_t, jac, hessian)
            np.dot(jac_t, e, gradient)
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            nu = 2.0
            converged = np.max(np.abs(gradient)) <= tolerance
        else:
            mu *= nu
            nu *= 2.0
            if mu > max_damping:
                converged = True
                break
    theta_out[:] = theta
    return iterations, math.sqrt(np.dot(e, e)), converged


def pose_jacobian(skeleton: Skeleton, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics and its Jacobian of one state: compiled ``kinematics.jacobian``.

    Parameters
    ----------
    skeleton : Skeleton
    theta : array, shape (19,)

    Returns
    -------
    points : array, shape (36,)
        As :func:`forward_kinematics` (metres, body frame).
    jacobian : array, shape (36, 19)
        W.r.t. the local tangent, as :func:`jointbench.models.kinematics.jacobian`.
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(N_DOF)
    points = np.empty(N_OBS)
    jac = np.empty((N_OBS, N_DOF))
    _pose_jacobian_kernel(theta, _chain_constants(skeleton), points, jac)
    return points, jac


def clamp_box(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``RangeOfMotion.clamp(θ, "attitude")`` of one state, given the box's bounds.

    Parameters
    ----------
    theta : array, shape (19,)
    lower, upper : array, shape (19,)
        ``RangeOfMotion.lower`` and ``.upper`` (radians).

    Returns
    -------
    array, shape (19,)
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(N_DOF)
    out = np.empty(N_DOF)
    _clamp_box_one(
        theta,
        np.ascontiguousarray(lower, dtype=np.float64),
        np.ascontiguousarray(upper, dtype=np.float64),
        out,
    )
    return out


# --- rotation matrices to rotation vectors (the passthrough estimator's per-frame work) ---


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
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


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _quat_from_matrix(m):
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


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _log_kernel(matrices, out) -> None:
    for n in range(matrices.shape[0]):
        x, y, z, w = _quat_from_matrix(matrices[n])
        out[n, 0], out[n, 1], out[n, 2] = _rotvec_from_quat(x, y, z, w)


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _twist_angle(m, a0: float, a1: float, a2: float) -> float:
    """``rotations.revolute_angle``: twist of ``m`` about the unit axis ``a``, in [-pi, pi)."""
    x, y, z, w = _quat_from_matrix(m)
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
    return np.array([_twist_angle(m, a[0], a[1], a[2]) for m in matrices])


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _matmul3(a, b, out) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _matmul3_tn(a, b, out) -> None:
    """``aᵀ b``."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@njit(cache=_CACHE, fastmath=False, error_model="numpy")
def _angle_of(m) -> float:
    x, y, z, w = _quat_from_matrix(m)
    r0, r1, r2 = _rotvec_from_quat(x, y, z, w)
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@njit(cache=_CACHE, fastmath=False, error_model="numpy", nogil=True)
def _passthrough_kernel(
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
            x, y, z, w = _quat_from_matrix(relative)
            state[s], state[s + 1], state[s + 2] = _rotvec_from_quat(x, y, z, w)
        else:
            state[s] = _twist_angle(relative, a[0], a[1], a[2])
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
