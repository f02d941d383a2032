"""Per-angle intervals of a filter's belief, in the anatomical angles the harness scores.

The harness hands an estimator an :class:`~jointbench.types.contract.IntervalMap` (which
joints, and the map from states to their anatomical angles); a filter applies it to what
it believes:

* :func:`particle_intervals` / :func:`cloud_intervals`: the particle filter's weighted
  particles, each particle's angles, then equal-tailed weighted quantiles taken on the
  wrapped differences from the weighted circular mean, so that an interval never spans
  the ±180° wrap the wrong way;
* :func:`angle_jacobian` / :func:`covariance_interval`: the UKF's tangent-space covariance
  mapped to the angles by the finite-difference Jacobian of the map at the mean (first
  order, as an EKF would), then a Gaussian interval per angle.

Radians throughout. :mod:`jointbench.evaluation.scoring.coverage` scores the intervals.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit
from scipy import stats

from jointbench.models import rotations
from jointbench.models.kernels import cache
from jointbench.models.kernels.scalar import CACHE
from jointbench.types.contract import INTERVAL_LEVEL, IntervalMap

# Its kernels inline the kernels' scalar math: cached against those sources too.
cache.drop_stale(__file__)


def normal_quantile(level: float) -> float:
    """``z`` of a central Gaussian interval of probability ``level`` (1.645 at 0.90)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level must be in (0, 1), got {level}")
    return float(stats.norm.ppf(0.5 + level / 2.0))


def gaussian_intervals(
    mean: np.ndarray, sd: np.ndarray, level: float = INTERVAL_LEVEL
) -> np.ndarray:
    """Central Gaussian intervals ``mean ± z·sd``.

    Parameters
    ----------
    mean, sd : array, shape (..., C)
        Radians.
    level : float

    Returns
    -------
    array, shape (..., C, 2)
        (lower, upper), radians; NaN where ``mean`` or ``sd`` is.
    """
    mean = np.asarray(mean, float)
    half = normal_quantile(level) * np.asarray(sd, float)
    return np.stack([mean - half, mean + half], axis=-1)


def angle_jacobian(
    angle_fn: Callable[[np.ndarray], np.ndarray], state: np.ndarray, step: float = 1e-6
) -> np.ndarray:
    """Central finite-difference Jacobian of an angle map in the state's tangent space.

    Parameters
    ----------
    angle_fn : callable, (N, 19) -> (N, K) or (N, J, 3)
        E.g. joints' anatomical angles of each state (radians); trailing axes flattened.
    state : array, shape (19,)
    step : float
        Tangent step, radians.

    Returns
    -------
    array, shape (K, 19)
        ``d angles / d delta`` at ``delta = 0``, with ``state ⊕ delta``
        (:func:`jointbench.models.rotations.integrate`); angle differences wrapped.
    """
    state = np.asarray(state, float)
    n = state.shape[-1]
    deltas = np.concatenate([np.eye(n) * step, -np.eye(n) * step])
    # scipy's integrate, not the compiled one (fast.integrate, ~0.3 ms less a frame): the
    # joints a step does not move are still round-tripped through a quaternion, and that
    # last-bit noise over the 2e-6 step is part of the Jacobian (~5e-11). The compiled
    # integrate rounds differently, which moved the UKF's study intervals by 1.5e-8 deg.
    moved = rotations.integrate(np.broadcast_to(state, deltas.shape), deltas)
    values = np.asarray(angle_fn(moved), float).reshape(2 * n, -1)
    diff = rotations.wrap_angle(values[:n] - values[n:])
    return (diff / (2.0 * step)).T


def covariance_interval(
    state: np.ndarray, covariance: np.ndarray, interval_map: IntervalMap, step: float = 1e-6
) -> np.ndarray:
    """One frame's intervals from a tangent-space mean and covariance (first order).

    Parameters
    ----------
    state : array, shape (19,)
    covariance : array, shape (19, 19)
        Radians², in the tangent space at ``state``.
    interval_map : IntervalMap

    Returns
    -------
    array, shape (J, 3, 2)
        Radians; NaN when the state or covariance is not finite.
    """
    n_joints = len(interval_map.joints)
    state = np.asarray(state, float)
    covariance = np.asarray(covariance, float)
    if not (np.isfinite(state).all() and np.isfinite(covariance).all()):
        return np.full((n_joints, 3, 2), np.nan)
    centre = np.asarray(interval_map.angles(state[None]), float).reshape(n_joints, 3)
    jac = angle_jacobian(interval_map.angles, state, step)
    var = np.einsum("ki,ij,kj->k", jac, covariance, jac).reshape(n_joints, 3)
    return gaussian_intervals(centre, np.sqrt(np.maximum(var, 0.0)), interval_map.level)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _quantile_kernel(angles, w, tail, out) -> None:
    """Per column of ``angles`` (N, K), the circular mean and the two tail bounds.

    ``w`` (N,) is normalised; ``out`` (K, 2) receives ``centre + d[lo]`` and
    ``centre + d[hi]``, ``d`` the wrapped differences from the weighted circular mean
    sorted ascending and ``lo`` / ``hi`` the first indices whose cumulative weight
    reaches ``tail`` / ``1 - tail`` (the last when rounding leaves it short).
    """
    n, k_cols = angles.shape
    diff = np.empty(n)
    for k in range(k_cols):
        re = 0.0
        im = 0.0
        for i in range(n):
            re += w[i] * math.cos(angles[i, k])
            im += w[i] * math.sin(angles[i, k])
        centre = math.atan2(im, re)
        for i in range(n):
            diff[i] = (angles[i, k] - centre + math.pi) % (2 * math.pi) - math.pi
        order = np.argsort(diff)
        cdf = 0.0
        lo = n - 1
        hi = n - 1
        found_lo = False
        for r in range(n):
            cdf += w[order[r]]
            if not found_lo and not cdf < tail:
                lo = r
                found_lo = True
            if not cdf < 1.0 - tail:
                hi = r
                break
        out[k, 0] = centre + diff[order[lo]]
        out[k, 1] = centre + diff[order[hi]]


def particle_intervals(
    angles: np.ndarray, weights: np.ndarray, level: float = INTERVAL_LEVEL
) -> np.ndarray:
    """Equal-tailed weighted quantile intervals of one frame's particle angles.

    Parameters
    ----------
    angles : array, shape (N, K)
        Each particle's angles, radians; finite.
    weights : array, shape (N,)
        Non-negative, any positive sum.
    level : float

    Returns
    -------
    array, shape (K, 2)
        Radians; the bounds are the circular mean plus the weighted quantiles of the
        wrapped differences from it. NaN when the weights are not usable.

    Notes
    -----
    Compiled (one pass per column: the mean, the sort, the cumulative weight), where
    the numpy version cost ~16 ms a frame at 512 particles x 24 angles (1.6 ms
    compiled, both measured at a load of ~8 on 2 cores). The bounds are
    those of a per-column ``np.searchsorted`` on the cumulative weights (tested); the
    circular mean is summed in order, not by BLAS, so it may differ in the last bit.
    """
    angles = np.ascontiguousarray(angles, dtype=np.float64)
    w = np.asarray(weights, float)
    if w.sum() <= 0 or not np.isfinite(w).all():
        return np.full((angles.shape[1], 2), np.nan)
    w = np.ascontiguousarray(w / w.sum())
    out = np.empty((angles.shape[1], 2))
    _quantile_kernel(angles, w, (1.0 - level) / 2.0, out)
    return out


def cloud_intervals(
    thetas: np.ndarray, weights: np.ndarray, interval_map: IntervalMap
) -> np.ndarray:
    """One frame's intervals from weighted particles.

    Parameters
    ----------
    thetas : array, shape (N, 19)
        The particles' states, radians.
    weights : array, shape (N,)
    interval_map : IntervalMap

    Returns
    -------
    array, shape (J, 3, 2)
        Radians. Particles whose angles are not finite are left out.
    """
    n_joints = len(interval_map.joints)
    angles = np.asarray(interval_map.angles(np.asarray(thetas, float)), float)
    angles = angles.reshape(len(thetas), n_joints * 3)
    ok = np.isfinite(angles).all(axis=1)
    if not ok.any():
        return np.full((n_joints, 3, 2), np.nan)
    out = particle_intervals(angles[ok], np.asarray(weights, float)[ok], interval_map.level)
    return out.reshape(n_joints, 3, 2)


__all__ = [
    "angle_jacobian",
    "cloud_intervals",
    "covariance_interval",
    "gaussian_intervals",
    "normal_quantile",
    "particle_intervals",
]
