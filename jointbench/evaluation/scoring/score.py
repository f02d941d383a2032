"""One trajectory scored against its trial's gold standard: alignment, then metrics.

The explicit, ordered pipeline of a unit's scoring (each step a pure function of
:mod:`~jointbench.evaluation.scoring.alignment` or :mod:`~jointbench.evaluation.scoring.metrics`):

1. the gold standard's reference angle and the sensor side's give the lag
   (``alignment.lag = "xcorr"``; 0 for ``"none"``);
2. the gold standard is resampled onto the sensor frames' times plus the lag;
3. per joint, the offset policy is applied against the estimate;
4. per joint, the error components are computed: error attitude vectors against full
   gold rotations, angle by angle against gold anatomical angles (convention mapped).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from jointbench.estimators.base import IntervalMap, Observations, Trajectory
from jointbench.evaluation.scoring import alignment, metrics
from jointbench.evaluation.scoring.alignment import AlignmentSettings, LagEstimate
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES
from jointbench.types.errors import ScoringError
from jointbench.types.recordings import GoldStandard


@dataclass(frozen=True)
class ScoredTrajectory:
    """A trajectory's scores, on the sensor frames' time base.

    Attributes
    ----------
    time : array, shape (T,)
        Sensor time of each frame, seconds.
    scores : dict[str, JointScore]
        Per scored joint (those of the requested joints the gold standard has).
    lag : LagEstimate
        The lag applied (``lag_s`` 0 and NaN correlation when not estimated).
    offsets : dict[str, array, shape (3,)]
        Per joint, the offset applied as anatomical angles (flexion, abduction,
        rotation), radians; zeros under policy ``none``.
    kind : str
        ``"rotations"`` or ``"angles"``: what the gold standard gave.
    intervals : dict[str, array, shape (T, 3, 2)]
        Per scored joint the estimator reported intervals for, its per-angle intervals
        (lower, upper), radians, on the same frames as ``scores[joint].estimate``; the
        gold there is already offset into the estimate's frame, so coverage compares
        ``scores[joint].gold`` with these directly. Empty for estimators with none.
    """

    time: np.ndarray
    scores: dict[str, metrics.JointScore]
    lag: LagEstimate
    offsets: dict[str, np.ndarray]
    kind: str
    intervals: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def interval_map(joints: tuple[str, ...]) -> IntervalMap:
    """The map an estimator reports its intervals through: the scored joints' angles.

    Parameters
    ----------
    joints : tuple of str
        Keys of :data:`metrics.SCORABLE_JOINTS`.

    Returns
    -------
    IntervalMap
        ``angles`` maps states (N, 19) to (N, J, 3) anatomical angles (radians), exactly
        as :func:`score_trajectory` computes the estimate's angles.
    """
    joints = tuple(joints)
    for joint in joints:
        metrics.joint_kind(joint)  # an unscorable joint fails here, named
    # The compiled metrics.estimated_angles of all the joints at once (tested equal to it
    # to 1e-12 rad): a filter applies this to 512 particles or 39 sigma-like states
    # every frame, where scipy's per-joint path cost ~44 ms a call at 512 states x 8 joints
    # (2-3 ms compiled; both at a load of ~8 on 2 cores).
    return IntervalMap(joints=joints, angles=metrics.anatomical_map(joints))


def scored_joints(gold: GoldStandard, joints: tuple[str, ...]) -> tuple[str, ...]:
    """The requested joints the gold standard has, in the requested order.

    What :func:`score_trajectory` scores; also the joints worth an estimator's intervals
    (intervals of a joint without gold are never scored).
    """
    return tuple(j for j in joints if j in gold.rotations or j in gold.angles)


def gold_angles_of(gold: GoldStandard, joint: str, unverified: bool = False) -> np.ndarray:
    """The gold standard's anatomical angles of a joint on its own time base, (Tg, 3) rad
    (components of an unverified convention NaN unless ``unverified``)."""
    if joint in gold.rotations:
        return metrics.joint_angles(joint, gold.rotations[joint])
    if joint in gold.angles:
        return metrics.map_gold_angles(joint, gold.angles[joint], gold.convention, unverified)
    raise ScoringError(f"the gold standard has no {joint} (it has: {', '.join(gold.joints)})")


def estimate_trial_lag(
    trajectory: Trajectory,
    observations: Observations,
    gold: GoldStandard,
    settings: AlignmentSettings,
    side: str = "right",
) -> LagEstimate:
    """The lag of the gold standard against the sensor (see :mod:`alignment`).

    ``side`` is the side doing the exercise (for a reference angle given without one).
    """
    if settings.lag == "none":
        return LagEstimate(0.0, np.nan, 0)
    if settings.lag == "file":
        raise ScoringError("lag 'file' must be resolved per trial (alignment.settings_for_trial)")
    angle = alignment.resolve_angle(settings.angle, side)
    joint, comp = alignment.parse_angle(angle)
    if joint.endswith("elbow"):
        gold_signal, sensor_signal = _elbow_signals(trajectory, observations, gold, joint, settings)
    else:
        gold_signal = gold_angles_of(gold, joint)[:, comp]
        if settings.reference == "positions":
            sensor_signal = alignment.positions_angle(observations.points, angle)
        else:
            sensor_signal = metrics.estimated_angles(trajectory.states, joint)[:, comp]
    if settings.lag == "fixed":
        return alignment.correlation_at_lag(
            observations.time, sensor_signal, gold.time, gold_signal, settings.lag_s
        )
    return alignment.estimate_lag(
        observations.time,
        sensor_signal,
        gold.time,
        gold_signal,
        settings.max_lag_s,
        min_overlap=settings.min_overlap,
    )


def _elbow_signals(
    trajectory: Trajectory,
    observations: Observations,
    gold: GoldStandard,
    joint: str,
    settings: AlignmentSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """(gold, sensor) elbow flexion signals, radians, for a lag reference.

    The elbow is a 1-DOF joint (flexion about body +y on the right, -y on the left,
    CONVENTIONS.md): the gold's is the rotation vector's component on that axis, or its
    ``flexion`` angle column; the sensor side's is the positions' elbow angle or the
    estimate's state value.
    """
    if joint in gold.rotations:
        rot = gold.rotations[joint]
        ok = np.isfinite(rot).all(axis=(-2, -1))
        vec = np.full((len(rot), 3), np.nan)
        vec[ok] = rotations.log(rot[ok])
        gold_signal = vec[:, 1] * (1.0 if joint.startswith("r_") else -1.0)
    elif joint in gold.angles:
        gold_signal = gold.angles[joint][:, 0]
    else:
        raise ScoringError(
            f"the gold standard has no {joint} for the lag reference "
            f"(it has: {', '.join(gold.joints) or 'none'})"
        )
    if settings.reference == "positions":
        sensor_signal = alignment.positions_angle(observations.points, f"{joint}.flexion")
    else:
        sensor_signal = np.asarray(trajectory.states, float)[:, JOINT_SLICES[joint].start]
    return gold_signal, sensor_signal


def score_trajectory(
    trajectory: Trajectory,
    observations: Observations,
    gold: GoldStandard,
    settings: AlignmentSettings,
    joints: tuple[str, ...],
    side: str = "right",
    unverified: bool = False,
) -> ScoredTrajectory:
    """Align the gold standard with a trajectory and score the requested joints.

    Parameters
    ----------
    trajectory : Trajectory
        The estimator's output, one estimate per sensor frame.
    observations : Observations
        The sensor frames the trajectory was estimated from (time base, raw points for
        the positions lag reference).
    gold : GoldStandard
    settings : AlignmentSettings
    joints : tuple of str
        Joints to score (:data:`metrics.SCORABLE_JOINTS`); those the gold standard lacks
        are left out.
    side : str
        The side doing the exercise (``TrialMeta.side``), for a lag reference angle
        given without a side.
    unverified : bool
        Also compare gold angle components whose convention is unverified
        (:data:`metrics.GOLD_CONVENTIONS`).

    Raises
    ------
    ScoringError
        The gold standard has none of the joints, or lacks the lag's reference joint.
    """
    present = scored_joints(gold, tuple(joints))
    if not present:
        raise ScoringError(
            f"the gold standard has none of the scored joints {', '.join(joints)} "
            f"(it has: {', '.join(gold.joints) or 'none'})"
        )
    lag = estimate_trial_lag(trajectory, observations, gold, settings, side)
    times = observations.time + lag.lag_s
    scores, offsets = {}, {}
    kind = "rotations" if all(j in gold.rotations for j in present) else "angles"
    for joint in present:
        estimate = metrics.estimated_rotations(trajectory.states, joint)
        if joint in gold.rotations:
            gold_r = alignment.resample_rotations(gold.time, gold.rotations[joint], times)
            c = alignment.rotation_offset(estimate, gold_r, settings.offset, settings.offset_frames)
            gold_r = alignment.apply_rotation_offset(gold_r, c)
            offsets[joint] = metrics.joint_angles(joint, c[None])[0]
            scores[joint] = metrics.score_rotations(joint, estimate, gold_r)
        else:
            mapped = gold_angles_of(gold, joint, unverified)
            gold_a = alignment.resample_angles(gold.time, mapped, times)
            est_a = metrics.joint_angles(joint, estimate)
            off = alignment.angle_offset(est_a, gold_a, settings.offset, settings.offset_frames)
            gold_a = alignment.apply_angle_offset(gold_a, off)
            offsets[joint] = off
            scores[joint] = metrics.score_angles(joint, estimate, gold_a)
    intervals = {}
    if trajectory.intervals is not None:
        for joint in present:
            if joint in trajectory.interval_joints:
                intervals[joint] = trajectory.intervals[:, trajectory.interval_joints.index(joint)]
    return ScoredTrajectory(
        time=np.asarray(observations.time, float),
        scores=scores,
        lag=lag,
        offsets=offsets,
        kind=kind,
        intervals=intervals,
    )
