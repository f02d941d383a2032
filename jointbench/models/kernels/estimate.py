"""The particle filter's estimate in one compiled call: the weighted mean on the manifold
and, optionally, the tangent covariance around it (issue 16).

:func:`weighted_mean_covariance` equals :func:`jointbench.models.kernels.manifold.weighted_mean`
followed by :func:`~jointbench.models.kernels.manifold.tangent_covariance` bit for bit
(the same formulas, the same order of additions, the same BLAS product), and so
:func:`jointbench.models.rotations.weighted_mean` / ``tangent_covariance`` to rounding.
What it saves: each particle's five joint quaternions are computed once (the mean's
moments need them, and the covariance's tangent vectors reuse them instead of
converting every rotation vector again), one call instead of two with their checks.

Kept small on purpose: ``pf`` (the README's main job) compiles it on first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.manifold import (
    add_chunk_covariance,
    add_outer_moments,
    gather_tangents,
)
from jointbench.models.kernels.scalar import (
    BLOCK,
    CACHE,
    CHUNK,
    REV,
    SPH,
    as_states,
    load_block,
    quat_from_rotvec,
    quat_product,
    rotvec_from_quat,
)
from jointbench.models.skeleton import N_DOF

# Row offsets of the per-block scratch ``work`` (rows of BLOCK lanes): the states (0-18),
# the weights (19), the per-lane partial sums (20-73: 10 upper-triangle entries of
# ``w q q^T`` per 3-DOF joint, then the 4 weighted angles), as ``manifold._moments_block``.
_W = 19
_P = 20
#: then the block's quaternions (rows 74-93: component c of joint q at row 74 + 4q + c),
#: in the same buffer so that LLVM sees constant distances and vectorises without checks
_Q = 74
_ROWS = 94


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _quat_moments(work, i: int, w_i: float, j: int, s: int) -> None:
    """Joint j's (state rows s..s+2) quaternion of lane i into its rows and its
    ``w q q^T`` into the sums (``manifold.add_outer_moments``, as the mean kernel adds it).
    """
    b = BLOCK
    o = s * b + i
    q0, q1, q2, q3 = quat_from_rotvec(work[o], work[o + b], work[o + 2 * b])
    g = (_Q + 4 * j) * b + i
    work[g] = q0
    work[g + b] = q1
    work[g + 2 * b] = q2
    work[g + 3 * b] = q3
    add_outer_moments(work, _P * b + 10 * j * b + i, w_i, q0, q1, q2, q3)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _moments_block(work, count: int) -> None:
    """A block's quaternions and its partial sums of ``w q q^T`` and ``w angle``."""
    b = BLOCK
    p = _P * b
    for i in range(count):
        w_i = work[_W * b + i]
        _quat_moments(work, i, w_i, 0, 0)
        _quat_moments(work, i, w_i, 1, 3)
        _quat_moments(work, i, w_i, 2, 7)
        _quat_moments(work, i, w_i, 3, 11)
        _quat_moments(work, i, w_i, 4, 15)
        work[p + 50 * b + i] += w_i * work[6 * b + i]
        work[p + 51 * b + i] += w_i * work[10 * b + i]
        work[p + 52 * b + i] += w_i * work[14 * b + i]
        work[p + 53 * b + i] += w_i * work[18 * b + i]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _relative(quats, result, i: int, j: int, s: int, q) -> None:
    """``result[s:s+3] = log(exp(mean_s)^T exp(θ_i[s:s+3]))`` from lane i's stored
    quaternion of joint j, ``q`` the mean's (``manifold._relative_into``'s product and
    logarithm)."""
    b = BLOCK
    g = 4 * j * b + i
    x, y, z, w = quat_product(
        -q[0], -q[1], -q[2], q[3], quats[g], quats[g + b], quats[g + 2 * b], quats[g + 3 * b]
    )
    c0, c1, c2 = rotvec_from_quat(x, y, z, w)
    o = s * b + i
    result[o] = c0
    result[o + b] = c1
    result[o + 2 * b] = c2


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _difference_block(thetas, start, count, quats, mq, mean, result) -> None:
    """``result`` (19 x B) = ``difference(mean, θ)`` of the block from its stored quaternions."""
    q0 = (mq[0, 0], mq[0, 1], mq[0, 2], mq[0, 3])
    q1 = (mq[1, 0], mq[1, 1], mq[1, 2], mq[1, 3])
    q2 = (mq[2, 0], mq[2, 1], mq[2, 2], mq[2, 3])
    q3 = (mq[3, 0], mq[3, 1], mq[3, 2], mq[3, 3])
    q4 = (mq[4, 0], mq[4, 1], mq[4, 2], mq[4, 3])
    r6, r10, r14, r18 = mean[6], mean[10], mean[14], mean[18]
    b = BLOCK
    for i in range(count):
        _relative(quats, result, i, 0, 0, q0)
        _relative(quats, result, i, 1, 3, q1)
        _relative(quats, result, i, 2, 7, q2)
        _relative(quats, result, i, 3, 11, q3)
        _relative(quats, result, i, 4, 15, q4)
    for i in range(count):
        result[6 * b + i] = thetas[start + i, 6] - r6
        result[10 * b + i] = thetas[start + i, 10] - r10
        result[14 * b + i] = thetas[start + i, 14] - r14
        result[18 * b + i] = thetas[start + i, 18] - r18


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _estimate_kernel(thetas, weights, with_covariance, mean, cov):
    """``mean = weighted_mean(thetas, weights)``; with ``with_covariance`` also
    ``cov = sum_i w_i d_i d_i^T``, ``d_i = difference(mean, thetas[i])``. ``weights`` sum to 1.
    """
    n = thetas.shape[0]
    b = BLOCK
    n_blocks = (n + b - 1) // b
    work = np.zeros(_ROWS * b)
    quats = np.empty((n_blocks, 20 * b))
    for k in range(n_blocks):
        start = k * b
        count = min(b, n - start)
        load_block(thetas, start, count, work)
        for i in range(count):
            work[_W * b + i] = weights[start + i]
        _moments_block(work, count)
        for r in range(20 * b):  # kept for the covariance's tangent vectors
            quats[k, r] = work[_Q * b + r]
    # the lanes' partial sums added lane after lane, then LAPACK's eigenvectors, as
    # manifold._moments_kernel / _mean_kernel
    moments = np.empty((4, 4))
    mq = np.empty((5, 4))
    for j in range(5):
        e = 10 * j
        for a in range(4):
            for c in range(a, 4):
                value = 0.0
                for i in range(b):
                    value += work[_P * b + e * b + i]
                moments[a, c] = value
                moments[c, a] = value
                e += 1
        _, vectors = np.linalg.eigh(moments)  # ascending eigenvalues
        s = SPH[j]
        c0, c1, c2 = rotvec_from_quat(vectors[0, 3], vectors[1, 3], vectors[2, 3], vectors[3, 3])
        mean[s] = c0
        mean[s + 1] = c1
        mean[s + 2] = c2
        # the mean's own quaternion, from its rotation vector (as the covariance kernel's
        # origin), not the eigenvector: the same tangent vectors bit for bit
        q = quat_from_rotvec(c0, c1, c2)
        for m in range(4):
            mq[j, m] = q[m]
    for j in range(4):
        value = 0.0
        for i in range(b):
            value += work[_P * b + (50 + j) * b + i]
        mean[REV[j]] = value
    if not with_covariance:
        return
    # manifold._covariance_kernel's chunks of tangent vectors and BLAS products
    d = np.zeros((19, CHUNK))
    dw = np.zeros((19, CHUNK))
    result = np.empty(19 * b)
    cov[:, :] = 0.0
    for chunk in range(0, n, CHUNK):
        used = min(CHUNK, n - chunk)
        for start in range(chunk, chunk + used, b):
            count = min(b, n - start)
            _difference_block(thetas, start, count, quats[start // b], mq, mean, result)
            gather_tangents(result, b, count, start - chunk, start, weights, d, dw)
        add_chunk_covariance(used, d, dw, cov)


#: Normalised weights below this count as 0. A sharp likelihood leaves particles with
#: subnormal weights (or products), and each subnormal operation costs about a hundred
#: normal ones on x86: five such weights of 512 doubled this kernel's time (91 -> 185 µs,
#: issue 16). 512 of them add under 1e-197 to a sum, below half an ulp of any moment or
#: covariance entry above 1e-181, so the result keeps its bits unless an entry is that
#: small (the 336 reference arrays are unchanged).
NEGLIGIBLE_WEIGHT = 1e-200


def weighted_mean_covariance(
    thetas: np.ndarray, weights: np.ndarray, covariance: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """The weighted mean posture and (optionally) the tangent covariance around it.

    Weights below :data:`NEGLIGIBLE_WEIGHT` of the total count as 0 (see there).

    Parameters
    ----------
    thetas : array, shape (N, 19)
        Radians.
    weights : array, shape (N,)
        Non-negative, any positive total (normalised here, as the references do).
    covariance : bool
        Whether to compute the covariance (the filter's ``covariance`` setting).

    Returns
    -------
    mean : array, shape (19,)
        ``manifold.weighted_mean(thetas, weights)``, radians.
    cov : array, shape (19, 19), or None without ``covariance``
        ``manifold.tangent_covariance(thetas, mean, weights)``, rad².
    """
    thetas = as_states(thetas)
    n = thetas.shape[0]
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {weights.shape}")
    weights = weights / weights.sum()
    weights = np.ascontiguousarray(np.where(weights < NEGLIGIBLE_WEIGHT, 0.0, weights))
    mean = np.empty(N_DOF)
    cov = np.empty((N_DOF, N_DOF))
    _estimate_kernel(thetas, weights, bool(covariance), mean, cov)
    return mean, (cov if covariance else None)
