"""Coverage of per-angle intervals against the gold standard (issue 15, "honest uncertainty").

An estimator that reports a 90% interval for each anatomical angle of each joint is
*calibrated* when about 90% of the scored frames' gold angles fall inside it. This module
is the harness side, written against arrays so that it does not depend on how an
estimator carries its intervals:

* :func:`gaussian_intervals`: ``mean ± z·sd`` (a Gaussian interval of level ``level``);
* :func:`covariance_intervals`: a tangent-space state covariance (the UKF's, radians²)
  mapped to anatomical angles by the finite-difference Jacobian of the angle map at the
  state, then a Gaussian interval per angle (first-order, as an EKF would);
* :func:`particle_intervals`: weighted quantiles of the particles' angles, taken on
  angle differences from the weighted circular mean, so that an interval never spans
  the ±180° wrap the wrong way;
* :func:`interval_hits`: frame by frame, whether the gold angle is inside (the shortest
  angular difference decides, as for errors), with a mask of what was scored;
* :func:`coverage_table`: inside / scored per subject, joint and component, then pooled
  over subjects with each subject weighing the same (the subject is the independent
  unit; issue 12), next to the frame-pooled fraction.

Angles are radians everywhere here; an interval array has shape ``(T, C, 2)`` (lower,
upper) with ``C`` the components (flexion, abduction, rotation of one joint, or any
angle vector). A NaN bound or gold value leaves the frame unscored for that angle.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from jointbench.evaluation.tables import Table
from jointbench.models import rotations

#: The level the issue asks every filter to report.
DEFAULT_LEVEL = 0.90
COMPONENTS = ("flexion", "abduction", "rotation")


def _z(level: float) -> float:
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level must be in (0, 1), got {level}")
    return float(stats.norm.ppf(0.5 + level / 2.0))


def gaussian_intervals(mean: np.ndarray, sd: np.ndarray, level: float = DEFAULT_LEVEL):
    """Central Gaussian intervals ``mean ± z·sd``.

    Parameters
    ----------
    mean, sd : array, shape (T, C)
        Radians.
    level : float

    Returns
    -------
    array, shape (T, C, 2)
        (lower, upper), radians; NaN where ``mean`` or ``sd`` is.
    """
    mean = np.asarray(mean, float)
    half = _z(level) * np.asarray(sd, float)
    return np.stack([mean - half, mean + half], axis=-1)


def angle_jacobian(
    angle_fn: Callable[[np.ndarray], np.ndarray], state: np.ndarray, step: float = 1e-6
) -> np.ndarray:
    """Central finite-difference Jacobian of an angle map in the state's tangent space.

    Parameters
    ----------
    angle_fn : callable, (N, 19) -> (N, K)
        E.g. a joint's anatomical angles of each state (radians).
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
    moved = rotations.integrate(np.broadcast_to(state, deltas.shape), deltas)
    values = np.asarray(angle_fn(moved), float)
    diff = rotations.wrap_angle(values[:n] - values[n:])
    return (diff / (2.0 * step)).T


def covariance_intervals(
    states: np.ndarray,
    covariances: np.ndarray,
    angle_fn: Callable[[np.ndarray], np.ndarray],
    level: float = DEFAULT_LEVEL,
    step: float = 1e-6,
) -> np.ndarray:
    """Per-angle intervals from tangent-space state covariances (first order).

    Parameters
    ----------
    states : array, shape (T, 19)
    covariances : array, shape (T, 19, 19)
        Radians², in the tangent space at each state (``Trajectory.covariances``).
    angle_fn : callable, (N, 19) -> (N, K)
    level : float
    step : float

    Returns
    -------
    array, shape (T, K, 2)
        Radians; NaN rows where the state or its covariance is not finite.
    """
    states = np.asarray(states, float)
    covariances = np.asarray(covariances, float)
    centre = np.asarray(angle_fn(states), float)
    sd = np.full(centre.shape, np.nan)
    for t in range(len(states)):
        if not (np.isfinite(states[t]).all() and np.isfinite(covariances[t]).all()):
            continue
        jac = angle_jacobian(angle_fn, states[t], step)
        var = np.einsum("ki,ij,kj->k", jac, covariances[t], jac)
        sd[t] = np.sqrt(np.maximum(var, 0.0))
    return gaussian_intervals(centre, sd, level)


def particle_intervals(
    angles: np.ndarray, weights: np.ndarray, level: float = DEFAULT_LEVEL
) -> np.ndarray:
    """Equal-tailed weighted quantile intervals of one frame's particle angles.

    Parameters
    ----------
    angles : array, shape (N, K)
        Each particle's angles, radians.
    weights : array, shape (N,)
        Non-negative, any positive sum.
    level : float

    Returns
    -------
    array, shape (K, 2)
        Radians; the bounds are the circular mean plus the weighted quantiles of the
        wrapped differences from it.
    """
    angles = np.asarray(angles, float)
    w = np.asarray(weights, float)
    if w.sum() <= 0 or not np.isfinite(w).all():
        return np.full((angles.shape[1], 2), np.nan)
    w = w / w.sum()
    centre = np.angle(w @ np.exp(1j * angles))
    diff = rotations.wrap_angle(angles - centre)
    tail = (1.0 - level) / 2.0
    out = np.empty((angles.shape[1], 2))
    for k in range(angles.shape[1]):
        order = np.argsort(diff[:, k])
        cdf = np.cumsum(w[order])
        lo = diff[order, k][np.searchsorted(cdf, tail, side="left")]
        hi = diff[order, k][min(np.searchsorted(cdf, 1.0 - tail, side="left"), len(cdf) - 1)]
        out[k] = (centre[k] + lo, centre[k] + hi)
    return out


def interval_hits(
    gold: np.ndarray, intervals: np.ndarray, scored: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Whether each gold angle is inside its interval.

    Parameters
    ----------
    gold : array, shape (T, C)
        Radians, NaN where missing.
    intervals : array, shape (T, C, 2)
        (lower, upper), radians; ``upper - lower`` is the width (below 2π).
    scored : array of bool, shape (T,), optional
        Frames that count (e.g. aligned and not a calibration frame); default all.

    Returns
    -------
    inside : array of bool, shape (T, C)
        False where not counted.
    counted : array of bool, shape (T, C)
        Scored frames with a finite gold value and finite bounds.
    """
    gold = np.asarray(gold, float)
    intervals = np.asarray(intervals, float)
    if intervals.shape != (*gold.shape, 2):
        raise ValueError(
            f"intervals must have shape {(*gold.shape, 2)} to match gold, got {intervals.shape}"
        )
    lower, upper = intervals[..., 0], intervals[..., 1]
    counted = np.isfinite(gold) & np.isfinite(lower) & np.isfinite(upper)
    if scored is not None:
        counted &= np.asarray(scored, bool)[:, None]
    width = np.where(counted, upper - lower, 0.0)
    # Position of the gold value from the lower bound, in [0, 2π): the wrap never decides.
    offset = np.mod(np.where(counted, gold - lower, 0.0), 2.0 * np.pi)
    inside = counted & (width >= 0) & ((offset <= width) | (width >= 2.0 * np.pi))
    return inside, counted


@dataclass(frozen=True)
class CoverageRecord:
    """One scored trial's hits for one joint (the input to :func:`coverage_table`)."""

    subject: str
    estimator: str
    joint: str
    inside: np.ndarray  # (T, C) bool
    counted: np.ndarray  # (T, C) bool


def coverage_table(
    records: Sequence[CoverageRecord],
    level: float = DEFAULT_LEVEL,
    components: Sequence[str] = COMPONENTS,
) -> Table:
    """Coverage per subject and pooled over subjects, per estimator × joint × component.

    Returns
    -------
    Table
        Columns ``estimator, joint, component, subject, n_frames, coverage, nominal``;
        ``subject = "all"`` rows hold the mean of the subjects' coverages (each subject
        weighs the same) and ``coverage_frames``, the fraction over all their frames.
        Coverage NaN where nothing was counted.
    """
    sums: dict[tuple[str, str, str, str], list[int]] = {}
    for r in records:
        inside = np.asarray(r.inside, bool)
        counted = np.asarray(r.counted, bool)
        for c, comp in enumerate(components[: inside.shape[1]]):
            key = (r.estimator, r.joint, comp, r.subject)
            acc = sums.setdefault(key, [0, 0])
            acc[0] += int(inside[:, c].sum())
            acc[1] += int(counted[:, c].sum())
    rows: dict[str, list] = {
        k: []
        for k in (
            "estimator",
            "joint",
            "component",
            "subject",
            "n_frames",
            "coverage",
            "coverage_frames",
            "nominal",
        )
    }

    def add(est, joint, comp, subject, n, cov, cov_frames):
        for k, v in zip(rows, (est, joint, comp, subject, n, cov, cov_frames, level), strict=True):
            rows[k].append(v)

    groups: dict[tuple[str, str, str], list[tuple[str, int, int]]] = {}
    for (est, joint, comp, subject), (hit, n) in sums.items():
        groups.setdefault((est, joint, comp), []).append((subject, hit, n))
    for (est, joint, comp), per_subject in groups.items():
        fractions = []
        for subject, hit, n in sorted(per_subject):
            frac = hit / n if n else float("nan")
            fractions.append(frac)
            add(est, joint, comp, subject, n, frac, frac)
        hits = sum(h for _, h, _ in per_subject)
        total = sum(n for _, _, n in per_subject)
        finite = [f for f in fractions if np.isfinite(f)]
        add(
            est,
            joint,
            comp,
            "all",
            total,
            float(np.mean(finite)) if finite else float("nan"),
            hits / total if total else float("nan"),
        )
    return Table({k: np.asarray(v) for k, v in rows.items()})


__all__ = [
    "COMPONENTS",
    "DEFAULT_LEVEL",
    "CoverageRecord",
    "angle_jacobian",
    "coverage_table",
    "covariance_intervals",
    "gaussian_intervals",
    "interval_hits",
    "particle_intervals",
]
