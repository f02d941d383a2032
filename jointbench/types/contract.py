"""What an estimator consumes and returns: the contract types every layer shares.

:class:`Observations` is a recording in model terms (body frame, relative to the trunk
joint); :class:`Frame` is one of its frames; :class:`Estimate` is one step's result and
:class:`Trajectory` stacks them, time first. The estimator contract itself (``reset``,
``step``) is :class:`jointbench.estimators.base.Estimator`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from jointbench.types.layout import N_DOF, N_OBS, N_POINTS, SEGMENT_NAMES

#: The level of the per-angle intervals every filter reports (issue 15, honest uncertainty).
INTERVAL_LEVEL = 0.90


@dataclass(frozen=True)
class IntervalMap:
    """The anatomical angles an estimator reports intervals for, handed to it by the harness.

    The anatomical-angle conventions belong to the scoring layer; an estimator only applies
    this map to what it believes (its particles, or its mean and covariance), so that the
    intervals are in exactly the angles the harness scores.

    Attributes
    ----------
    joints : tuple of str
        The joints, in the order of the intervals' first axis.
    angles : callable, (N, 19) -> (N, J, 3)
        Joint relative attitude vectors (radians) to each joint's flexion, abduction and
        rotation (radians, the report's signs); NaN rows for NaN states.
    level : float
        Central probability of each interval.
    """

    joints: tuple[str, ...]
    angles: Callable[[np.ndarray], np.ndarray]
    level: float = INTERVAL_LEVEL


@dataclass(frozen=True)
class Frame:
    """One sensor frame in model terms (body frame, relative to the trunk joint).

    Attributes
    ----------
    time : float
        Seconds from the start of the recording.
    points : array, shape (12, 3)
        Tracked points (``skeleton.POINTS`` order) in metres; NaN where not tracked.
    tracked : array of bool, shape (12,)
        Which points were tracked in this frame.
    segment_rotations : array, shape (9, 3, 3), or None
        The sensor's own orientation of each segment (``SEGMENT_NAMES``), already mapped
        to the model's segment frames and body axes by the calibration; NaN where the
        sensor gave none. None when the sensor gives no orientations at all.
    """

    time: float
    points: np.ndarray
    tracked: np.ndarray
    segment_rotations: np.ndarray | None = None

    @property
    def observation(self) -> np.ndarray:
        """The 36 observed coordinates (NaN where not tracked)."""
        return self.points.reshape(N_OBS)

    @property
    def observed_mask(self) -> np.ndarray:
        """Which of the 36 coordinates are observed, shape (36,)."""
        return np.repeat(self.tracked, 3)

    @property
    def complete(self) -> bool:
        return bool(self.tracked.all())


@dataclass(frozen=True)
class Observations:
    """A recording in model terms: what :func:`run` feeds an estimator, time first.

    Attributes
    ----------
    time : array, shape (T,)
        Seconds, strictly increasing.
    points : array, shape (T, 12, 3)
        Metres, body frame, relative to the trunk joint; NaN where not tracked.
    tracked : array of bool, shape (T, 12)
    segment_rotations : array, shape (T, 9, 3, 3), or None
    """

    time: np.ndarray
    points: np.ndarray
    tracked: np.ndarray
    segment_rotations: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = len(self.time)
        if self.points.shape != (t, N_POINTS, 3):
            raise ValueError(
                f"points must have shape ({t}, {N_POINTS}, 3), got {self.points.shape}"
            )
        if self.tracked.shape != (t, N_POINTS):
            raise ValueError(f"tracked must have shape ({t}, {N_POINTS}), got {self.tracked.shape}")
        if self.segment_rotations is not None and self.segment_rotations.shape != (
            t,
            len(SEGMENT_NAMES),
            3,
            3,
        ):
            raise ValueError(
                f"segment_rotations must have shape ({t}, {len(SEGMENT_NAMES)}, 3, 3), "
                f"got {self.segment_rotations.shape}"
            )

    def __len__(self) -> int:
        return len(self.time)

    def frames(self) -> Iterator[Frame]:
        rots = self.segment_rotations
        for i in range(len(self.time)):
            yield Frame(
                time=float(self.time[i]),
                points=self.points[i],
                tracked=self.tracked[i],
                segment_rotations=None if rots is None else rots[i],
            )


@dataclass(frozen=True)
class Estimate:
    """What an estimator returns for one frame.

    Attributes
    ----------
    state : array, shape (19,)
        Joint relative attitude vectors (radians), ``skeleton.DOF_NAMES`` order.
    covariance : array, shape (19, 19), or None
        In the tangent space at ``state``, radians squared.
    valid : bool
        False when the estimator had nothing to base a state on (the state is then NaN).
    partial : bool
        True when the frame had missing joints (the estimate rests on partial data).
    diagnostics : Mapping[str, float]
        Estimator-specific numbers (ESS, log-likelihood, iterations, residual...).
        Each estimator always reports the same keys.
    intervals : array, shape (J, 3, 2), or None
        Per joint of ``interval_joints``, per anatomical angle (flexion, abduction,
        rotation), the central :data:`INTERVAL_LEVEL` interval (lower, upper), radians,
        the report's signs; ``upper - lower`` is the width (the bounds may pass ±π).
        None from estimators that report no uncertainty, or when no
        :class:`IntervalMap` was given.
    interval_joints : tuple of str
        The joints of ``intervals`` (empty when there are none).
    """

    state: np.ndarray
    covariance: np.ndarray | None = None
    valid: bool = True
    partial: bool = False
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    intervals: np.ndarray | None = None
    interval_joints: tuple[str, ...] = ()


@dataclass(frozen=True)
class Trajectory:
    """Estimates stacked time first: the only thing the harness reads from a run.

    ``intervals`` (T, J, 3, 2) stacks the estimates' intervals (radians) for
    ``interval_joints``; a frame whose estimate has none (e.g. a smoothed revision) is NaN
    there. None when no estimate has intervals.
    """

    time: np.ndarray  # (T,)
    states: np.ndarray  # (T, 19)
    covariances: np.ndarray | None  # (T, 19, 19) or None
    valid: np.ndarray  # (T,) bool
    partial: np.ndarray  # (T,) bool
    diagnostics: dict[str, np.ndarray]  # each (T,)
    intervals: np.ndarray | None = None  # (T, J, 3, 2) or None
    interval_joints: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.time)

    @classmethod
    def from_estimates(cls, times: np.ndarray, estimates: list[Estimate]) -> Trajectory:
        n = len(estimates)
        states = np.full((n, N_DOF), np.nan)
        valid = np.zeros(n, bool)
        partial = np.zeros(n, bool)
        has_cov = n > 0 and all(e.covariance is not None for e in estimates)
        covs = np.full((n, N_DOF, N_DOF), np.nan) if has_cov else None
        keys = sorted({k for e in estimates for k in e.diagnostics})
        diags = {k: np.full(n, np.nan) for k in keys}
        joints = next((e.interval_joints for e in estimates if e.intervals is not None), ())
        intervals = np.full((n, len(joints), 3, 2), np.nan) if joints else None
        for i, e in enumerate(estimates):
            states[i] = e.state
            valid[i] = e.valid
            partial[i] = e.partial
            if covs is not None:
                covs[i] = e.covariance
            for k, v in e.diagnostics.items():
                diags[k][i] = v
            if intervals is not None and e.intervals is not None:
                if e.interval_joints != joints:
                    raise ValueError(
                        f"estimate {i} has intervals for {e.interval_joints}, "
                        f"the others for {joints}"
                    )
                intervals[i] = e.intervals
        return cls(np.asarray(times, float), states, covs, valid, partial, diags, intervals, joints)
