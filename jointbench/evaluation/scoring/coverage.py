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

The interval builders live in :mod:`jointbench.estimators.intervals` (the filters use
them on their own beliefs) and are re-exported here (imported on first use).

Angles are radians everywhere here; an interval array has shape ``(T, C, 2)`` (lower,
upper) with ``C`` the components (flexion, abduction, rotation of one joint, or any
angle vector). A NaN bound or gold value leaves the frame unscored for that angle.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jointbench.evaluation.tables import Table
from jointbench.types.contract import INTERVAL_LEVEL

if TYPE_CHECKING:  # re-exported on first use (__getattr__ below)
    from jointbench.estimators.intervals import (
        angle_jacobian,
        gaussian_intervals,
        particle_intervals,
    )

#: The level the issue asks every filter to report.
DEFAULT_LEVEL = INTERVAL_LEVEL
COMPONENTS = ("flexion", "abduction", "rotation")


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
    from jointbench.estimators.intervals import angle_jacobian, gaussian_intervals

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
        Columns ``estimator, joint, component, subject, n_frames, coverage,
        coverage_frames, width_deg, nominal``; ``subject = "all"`` rows hold the mean of
        the subjects' coverages (each subject weighs the same) and ``coverage_frames``,
        the fraction over all their frames. Coverage NaN where nothing was counted;
        ``width_deg`` (mean interval width) NaN here (records carry no widths; see
        :func:`coverage_from_frames`).
    """
    sums: dict[tuple[str, str, str, str], list[float]] = {}
    for r in records:
        inside = np.asarray(r.inside, bool)
        counted = np.asarray(r.counted, bool)
        for c, comp in enumerate(components[: inside.shape[1]]):
            acc = sums.setdefault((r.estimator, r.joint, comp, r.subject), [0, 0, np.nan])
            acc[0] += int(inside[:, c].sum())
            acc[1] += int(counted[:, c].sum())
    return _table(sums, level)


def coverage_from_frames(frames: Table, level: float = DEFAULT_LEVEL) -> Table:
    """The coverage table of a study's per-frame table (``frames.csv``).

    Parameters
    ----------
    frames : Table
        Columns ``subject, estimator, side, joint, component, gold, lower, upper``
        (degrees, as :func:`jointbench.evaluation.studies.results.unit_frames` writes
        them). Sides, seeds and repetitions of a subject are pooled frame by frame;
        rows of the ``module`` component, of estimators that report no interval at
        all, and of angles whose interval has zero width everywhere (angles the model
        fixes, e.g. a knee's abduction) are left out.
    level : float
        The nominal level written next to the coverage.

    Returns
    -------
    Table
        As :func:`coverage_table`, with ``joint`` the joint kind (hip, knee...) and
        ``width_deg`` the mean interval width over the counted frames, degrees.
    """
    if len(frames) == 0 or "lower" not in frames.columns:
        return _table({}, level)
    comp = np.asarray(frames["component"], dtype=object)
    lower = np.deg2rad(np.asarray(frames["lower"], float))
    upper = np.deg2rad(np.asarray(frames["upper"], float))
    gold = np.deg2rad(np.asarray(frames["gold"], float))
    inside, counted = interval_hits(gold[:, None], np.stack([lower, upper], axis=-1)[:, None, :])
    inside, counted = inside[:, 0], counted[:, 0] & np.isin(comp, COMPONENTS)
    width = np.where(counted, np.rad2deg(upper - lower), 0.0)
    estimators = np.asarray(frames["estimator"], dtype=object)
    reporting = {e for e in set(estimators) if np.isfinite(lower[estimators == e]).any()}
    keys = zip(
        estimators,
        np.asarray(frames["joint"], dtype=object),
        comp,
        np.asarray(frames["subject"], dtype=object),
        strict=True,
    )
    sums: dict[tuple[str, str, str, str], list[float]] = {}
    for i, key in enumerate(keys):
        if key[0] not in reporting or key[2] not in COMPONENTS:
            continue
        acc = sums.setdefault(tuple(str(k) for k in key), [0, 0, 0.0])
        acc[0] += int(inside[i])
        acc[1] += int(counted[i])
        acc[2] += float(width[i])
    # An angle whose interval has zero width in every frame of every subject is one the
    # model does not move (a 1-DOF joint's abduction and rotation): a constraint, not a
    # belief, so it has no coverage to report.
    fixed = {k[:3] for k in sums} - {k[:3] for k, acc in sums.items() if acc[2] > 0}
    sums = {k: acc for k, acc in sums.items() if k[:3] not in fixed}
    return _table(sums, level)


_COLUMNS = (
    "estimator",
    "joint",
    "component",
    "subject",
    "n_frames",
    "coverage",
    "coverage_frames",
    "width_deg",
    "nominal",
)


def _table(sums: dict[tuple[str, str, str, str], list[float]], level: float) -> Table:
    """Rows per subject, then the subjects' ``all`` row, per estimator × joint × component.

    ``sums`` maps (estimator, joint, component, subject) to [inside, counted, width sum]
    (width sum NaN: widths unknown).
    """
    rows: dict[str, list] = {k: [] for k in _COLUMNS}

    def add(*values):
        for k, v in zip(_COLUMNS, (*values, level), strict=True):
            rows[k].append(v)

    groups: dict[tuple[str, str, str], list[tuple[str, int, int, float]]] = {}
    for (est, joint, comp, subject), (hit, n, wsum) in sums.items():
        groups.setdefault((est, joint, comp), []).append((subject, hit, n, wsum))
    for (est, joint, comp), per_subject in groups.items():
        fractions = []
        for subject, hit, n, wsum in sorted(per_subject):
            frac = hit / n if n else float("nan")
            fractions.append(frac)
            add(est, joint, comp, subject, n, frac, frac, wsum / n if n else float("nan"))
        hits = sum(p[1] for p in per_subject)
        total = sum(p[2] for p in per_subject)
        wsum = sum(p[3] for p in per_subject)
        finite = [f for f in fractions if np.isfinite(f)]
        add(
            est,
            joint,
            comp,
            "all",
            total,
            float(np.mean(finite)) if finite else float("nan"),
            hits / total if total else float("nan"),
            wsum / total if total else float("nan"),
        )
    return Table({k: np.asarray(v) for k, v in rows.items()})


#: Interval builders re-exported from :mod:`jointbench.estimators.intervals`, imported on
#: first use (PEP 562): that module loads numba (0.1-0.3 s), which the report's coverage
#: table, read from the per-frame table, never needs.
_FROM_INTERVALS = ("angle_jacobian", "gaussian_intervals", "particle_intervals")


def __getattr__(name: str) -> object:
    if name in _FROM_INTERVALS:
        from jointbench.estimators import intervals

        return getattr(intervals, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "COMPONENTS",
    "DEFAULT_LEVEL",
    "CoverageRecord",
    "angle_jacobian",
    "coverage_from_frames",
    "coverage_table",
    "covariance_intervals",
    "gaussian_intervals",
    "interval_hits",
    "particle_intervals",
]
