"""Compiled point-wise log-likelihood of a subset of points, summed, for many particles.

Reference: :class:`jointbench.estimators.likelihoods.PointLikelihood`'s ``point_terms``
summed over some points (the particle filter's partitioned stages,
``jointbench.estimators.pf.likelihood.Pointwise``): for each tracked point ``k`` of the
subset, the residual ``r = y_k - f_k(θ)`` whitened by ``W_k = L_k⁻¹`` (the inverse
lower Cholesky factor of its 3×3 block of ``Σy``), ``q = |W_k r|²``, and

- Gaussian: ``log_norm_k - q / 2``;
- Student t with ``ν`` degrees of freedom: ``log_norm_k - (ν + 3) / 2 · log1p(q / ν)``.

One call replaces the reference's dozen numpy calls per stage (fancy indexing, a
batched matmul, reductions) and the (N, 12) terms array; the sums are accumulated in
point order, so they equal the reference's to rounding (about 1e-15 relative), not
bit for bit (numpy's reductions and its matmul order the additions differently).
A NaN sum becomes ``-inf``, as the reference's ``_no_nan``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.kinematics import WHOLE, block_limb_points, block_trunk_rotations
from jointbench.models.kernels.scalar import BLOCK, CACHE, as_states, load_columns
from jointbench.models.skeleton import N_OBS, N_POINTS

#: ``density`` codes of :func:`point_log_g`.
GAUSSIAN, STUDENT_T = 0, 1


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _point_log_g_kernel(fk, y, points, whitening, log_norm, density, nu, out) -> None:
    half_nu3 = 0.5 * (nu + 3.0)
    for i in range(fk.shape[0]):
        total = 0.0
        for p in range(points.shape[0]):
            k = points[p]
            r0 = y[3 * k] - fk[i, 3 * k]
            r1 = y[3 * k + 1] - fk[i, 3 * k + 1]
            r2 = y[3 * k + 2] - fk[i, 3 * k + 2]
            q = 0.0
            for j in range(3):  # W is lower triangular; its zeros cost nothing here
                w = whitening[k, j, 0] * r0 + whitening[k, j, 1] * r1 + whitening[k, j, 2] * r2
                q += w * w
            if density == 0:
                total += log_norm[k] - 0.5 * q
            else:
                total += log_norm[k] - half_nu3 * math.log1p(q / nu)
        out[i] = -np.inf if math.isnan(total) else total


def point_log_g(
    fk: np.ndarray,
    y: np.ndarray,
    points: np.ndarray,
    whitening: np.ndarray,
    log_norm: np.ndarray,
    density: int,
    nu: float,
) -> np.ndarray:
    """``Σ_k log g_k(y_k | θ_i)`` over ``points`` for every particle, NaN made ``-inf``.

    Parameters
    ----------
    fk : array, shape (N, 36)
        The particles' forward kinematics, metres.
    y : array, shape (36,)
        The observation, metres.
    points : array of int, shape (k,)
        The points summed (indices into the 12), every one tracked.
    whitening : array, shape (12, 3, 3)
        ``L_k⁻¹`` per point, 1/m.
    log_norm : array, shape (12,)
        The densities' log normalisers.
    density : {GAUSSIAN, STUDENT_T}
    nu : float
        Student t degrees of freedom (ignored by the Gaussian).

    Returns
    -------
    array, shape (N,)
    """
    fk = np.ascontiguousarray(fk, dtype=np.float64)
    if fk.ndim != 2 or fk.shape[1] != N_OBS:
        raise ValueError(f"fk must have shape (N, {N_OBS}), got {fk.shape}")
    out = np.empty(fk.shape[0])
    _point_log_g_kernel(
        fk, *_likelihood_arguments(y, points, whitening, log_norm, density, nu), out
    )
    return out


def _likelihood_arguments(y, points, whitening, log_norm, density, nu) -> tuple:
    """The point likelihood's arguments checked and typed as its kernels take them."""
    if whitening.shape != (N_POINTS, 3, 3) or log_norm.shape != (N_POINTS,):
        raise ValueError("whitening must have shape (12, 3, 3) and log_norm (12,)")
    return (
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(points, dtype=np.int64),
        np.ascontiguousarray(whitening, dtype=np.float64),
        np.ascontiguousarray(log_norm, dtype=np.float64),
        int(density),
        float(nu),
    )


# --- the stage's forward kinematics fused with its likelihood (issue 16) ---------------


@njit(cache=CACHE, fastmath=False, error_model="numpy", forceinline=True)
def _whitened_square(y0: float, y1: float, y2: float, pts, o: int, i: int, w) -> float:
    """``|W (y - p_i)|²`` of one point of lane i (``pts`` from offset ``o``, lanes of
    ``BLOCK``), ``w`` its 3x3 whitening factor row-major: the squares added in row order."""
    b = BLOCK
    r0 = y0 - pts[o + i]
    r1 = y1 - pts[o + b + i]
    r2 = y2 - pts[o + 2 * b + i]
    q = 0.0
    u = w[0] * r0 + w[1] * r1 + w[2] * r2
    q += u * u
    u = w[3] * r0 + w[4] * r1 + w[5] * r2
    q += u * u
    u = w[6] * r0 + w[7] * r1 + w[8] * r2
    q += u * u
    return q


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _block_log_g(pts, start, count, y, points, whitening, log_norm, density, nu, out) -> None:
    """``_point_log_g_kernel``'s sum for a block's points (``pts``, structure of arrays)."""
    b = BLOCK
    half_nu3 = 0.5 * (nu + 3.0)
    # Points outer, particles inner (issue 16, round 5): each particle's sum still adds
    # its points' terms in ``points`` order from 0.0, the same operations on the same
    # values, but the inner loop now runs over the block's lanes without a branch.
    totals = np.zeros(b)
    for m in range(points.shape[0]):
        k = points[m]
        y0, y1, y2 = y[3 * k], y[3 * k + 1], y[3 * k + 2]
        w = (
            whitening[k, 0, 0],
            whitening[k, 0, 1],
            whitening[k, 0, 2],
            whitening[k, 1, 0],
            whitening[k, 1, 1],
            whitening[k, 1, 2],
            whitening[k, 2, 0],
            whitening[k, 2, 1],
            whitening[k, 2, 2],
        )
        norm = log_norm[k]
        o = 3 * k * b
        if density == 0:
            for i in range(count):
                q = _whitened_square(y0, y1, y2, pts, o, i, w)
                totals[i] += norm - 0.5 * q
        else:
            for i in range(count):
                q = _whitened_square(y0, y1, y2, pts, o, i, w)
                totals[i] += norm - half_nu3 * math.log1p(q / nu)
    for i in range(count):
        total = totals[i]
        out[start + i] = -np.inf if math.isnan(total) else total


#: ``trunk_mode`` of :func:`_fk_log_g_kernel`: compute the trunk's rotations (and keep
#: nothing), compute and keep them, or read the ones kept.
COMPUTE_TRUNK, KEEP_TRUNK, READ_TRUNK = 0, 1, 2

#: ``trunk`` of :func:`_fk_log_g_kernel` with :data:`COMPUTE_TRUNK`: nothing kept.
NO_TRUNK = np.empty((0, 9))


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fk_log_g_kernel(
    thetas, trunk, trunk_mode, chain, limbs, y, points, whitening, log_norm, density, nu, out
):
    """``_point_log_g_kernel`` of ``kinematics._fk_some_kernel``'s points, per block.

    The FK is ``_fk_some_kernel``'s (the same ``block_points_some`` steps; its points stay
    in the block's structure of arrays, row ``3k + c`` the coordinate c of point k,
    instead of going through an (N, 36) array), and the sum ``_point_log_g_kernel``'s:
    the result is theirs bit for bit.

    The trunk's rotation of each particle can be carried (issue 16, round 4): ``trunk``
    (N, 9) is written (:data:`KEEP_TRUNK`: the trunk's stage) or read
    (:data:`READ_TRUNK`: a limb's stage, whose particles kept the trunk of the stage that
    wrote them, gathered through each resampling) instead of each limb's stage
    recomputing it; :data:`COMPUTE_TRUNK` uses it not at all (:data:`NO_TRUNK`). The
    same ``rotmat`` of the same trunk values, so the same bits.
    """
    b = BLOCK
    states = np.empty(19 * b)
    rts = np.empty(9 * b)
    pts = np.empty(36 * b)
    n = thetas.shape[0]
    # Only the columns the FK reads are loaded (issue 16, round 5): the trunk's unless
    # its rotations are read, and each whole limb's four (its 3-DOF joint, then 1-DOF).
    m = 0 if trunk_mode == READ_TRUNK else 3
    for k in range(4):
        if limbs[k] == WHOLE:
            m += 4
    columns = np.empty(m, dtype=np.int64)
    m = 0
    if trunk_mode != READ_TRUNK:
        for j in range(3):
            columns[m] = j
            m += 1
    for k in range(4):
        if limbs[k] == WHOLE:
            for j in range(4):
                columns[m] = 3 + 4 * k + j
                m += 1
    for start in range(0, n, b):
        count = min(b, n - start)
        load_columns(thetas, start, count, states, columns)
        if trunk_mode == READ_TRUNK:
            for i in range(count):
                for j in range(9):
                    rts[j * b + i] = trunk[start + i, j]
        else:
            block_trunk_rotations(states, count, rts)
            if trunk_mode == KEEP_TRUNK:
                for i in range(count):
                    for j in range(9):
                        trunk[start + i, j] = rts[j * b + i]
        block_limb_points(states, count, chain, limbs, rts, pts)
        _block_log_g(pts, start, count, y, points, whitening, log_norm, density, nu, out)


def fk_point_log_g(
    thetas: np.ndarray,
    chain: np.ndarray,
    limbs: np.ndarray,
    y: np.ndarray,
    points: np.ndarray,
    whitening: np.ndarray,
    log_norm: np.ndarray,
    density: int,
    nu: float,
) -> np.ndarray:
    """:func:`point_log_g` of :func:`kinematics.forward_kinematics_some`, in one call.

    ``point_log_g(forward_kinematics_some(skeleton, thetas, limbs, chain=chain), y, points,
    ...)`` bit for bit, without the (N, 36) positions between them (a partitioned stage
    weighs one limb's points: the two calls, their array and their checks cost more
    than the arithmetic).

    Parameters
    ----------
    thetas : array, shape (N, 19)
        Radians.
    chain : array, shape (4, 12)
        ``kinematics.chain_constants(skeleton)``.
    limbs : array of int, shape (4,)
        ``kinematics.limb_levels(points)`` (or any levels computing every point summed).
    y : array, shape (36,)
        The observation, metres.
    points : array of int, shape (k,)
        The points summed, every one tracked.
    whitening, log_norm, density, nu
        As :func:`point_log_g`.

    Returns
    -------
    array, shape (N,)
    """
    thetas = as_states(thetas)
    limbs = np.ascontiguousarray(limbs, dtype=np.int64)
    if limbs.shape != (4,) or chain.shape != (4, 12):
        raise ValueError("limbs must have shape (4,) and chain (4, 12)")
    arguments = _likelihood_arguments(y, points, whitening, log_norm, density, nu)
    out = np.empty(thetas.shape[0])
    chain = np.ascontiguousarray(chain, dtype=np.float64)
    _fk_log_g_kernel(thetas, NO_TRUNK, COMPUTE_TRUNK, chain, limbs, *arguments, out)
    return out
