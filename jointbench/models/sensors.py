"""Sensor skeletons and how they map onto the model's 13 points and 9 segments.

A :class:`SensorLayout` names a sensor's joints and says which of them is each model
point (trunk joint + ``skeleton.POINTS``) and whose orientation is each model segment.
:func:`model_points`, :func:`sensor_segment_rotations` and :func:`to_observations` turn
a :class:`~jointbench.recordings.SensorStream` into the model's terms, the last with the
sensor-to-body transform found at calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from jointbench.models.skeleton import MODEL_POINTS, SEGMENT_NAMES

if TYPE_CHECKING:
    from jointbench.estimators.base import Observations
    from jointbench.models.calibration import Calibration
    from jointbench.recordings import SensorStream


class SensorMappingError(ValueError):
    """A sensor layout does not map onto the model; the message names the layout."""


@dataclass(frozen=True)
class SensorLayout:
    """A sensor's joint set and how it maps onto the model.

    Attributes
    ----------
    name : str
        ``"nite"`` (15 joints), ``"kinect-v2"`` (22 joints, UI-PRMD), ...
    joints : tuple of str
        Sensor joint names, in the order of the stream's arrays.
    model_points : dict[str, str]
        Model point (``skeleton.MODEL_POINTS``: trunk + 12) -> sensor joint name.
    segment_joints : dict[str, str]
        Model segment (``skeleton.SEGMENT_NAMES``) -> sensor joint whose orientation is
        that segment's. Empty when the sensor gives no orientations.
    """

    name: str
    joints: tuple[str, ...]
    model_points: dict[str, str]
    segment_joints: dict[str, str] = field(default_factory=dict)

    def index(self, joint: str) -> int:
        return self.joints.index(joint)


#: PrimeSense NITE 1.x: 15 joints; orientations are global 3x3 matrices; a joint's
#: orientation is that of the segment it starts (SHOULDER -> upper arm). LEFT/RIGHT are
#: the subject's own sides (readers un-mirror where needed).
NITE = SensorLayout(
    name="nite",
    joints=(
        "HEAD", "NECK", "TORSO",
        "LEFT_SHOULDER", "LEFT_ELBOW", "LEFT_HAND",
        "RIGHT_SHOULDER", "RIGHT_ELBOW", "RIGHT_HAND",
        "LEFT_HIP", "LEFT_KNEE", "LEFT_FOOT",
        "RIGHT_HIP", "RIGHT_KNEE", "RIGHT_FOOT",
    ),
    model_points={
        "trunk": "TORSO",
        "r_shoulder": "RIGHT_SHOULDER", "r_elbow": "RIGHT_ELBOW", "r_hand": "RIGHT_HAND",
        "l_shoulder": "LEFT_SHOULDER", "l_elbow": "LEFT_ELBOW", "l_hand": "LEFT_HAND",
        "r_hip": "RIGHT_HIP", "r_knee": "RIGHT_KNEE", "r_foot": "RIGHT_FOOT",
        "l_hip": "LEFT_HIP", "l_knee": "LEFT_KNEE", "l_foot": "LEFT_FOOT",
    },
    segment_joints={
        "trunk": "TORSO",
        "r_upper_arm": "RIGHT_SHOULDER", "r_forearm": "RIGHT_ELBOW",
        "l_upper_arm": "LEFT_SHOULDER", "l_forearm": "LEFT_ELBOW",
        "r_thigh": "RIGHT_HIP", "r_shank": "RIGHT_KNEE",
        "l_thigh": "LEFT_HIP", "l_shank": "LEFT_KNEE",
    },
)  # fmt: skip

#: Kinect v2 as stored in UI-PRMD (22 joints, names of the dataset's README). A joint's
#: orientation frame holds its children's offsets, so the upper arm's is UpperArm's.
KINECT_V2 = SensorLayout(
    name="kinect-v2",
    joints=(
        "Waist", "Spine", "Chest", "Neck", "Head", "HeadTip",
        "LCollar", "LUpperArm", "LForearm", "LHand",
        "RCollar", "RUpperArm", "RForearm", "RHand",
        "LUpperLeg", "LLowerLeg", "LFoot", "LToes",
        "RUpperLeg", "RLowerLeg", "RFoot", "RToes",
    ),
    model_points={
        "trunk": "Spine",
        "r_shoulder": "RUpperArm", "r_elbow": "RForearm", "r_hand": "RHand",
        "l_shoulder": "LUpperArm", "l_elbow": "LForearm", "l_hand": "LHand",
        "r_hip": "RUpperLeg", "r_knee": "RLowerLeg", "r_foot": "RFoot",
        "l_hip": "LUpperLeg", "l_knee": "LLowerLeg", "l_foot": "LFoot",
    },
    segment_joints={
        "trunk": "Spine",
        "r_upper_arm": "RUpperArm", "r_forearm": "RForearm",
        "l_upper_arm": "LUpperArm", "l_forearm": "LForearm",
        "r_thigh": "RUpperLeg", "r_shank": "RLowerLeg",
        "l_thigh": "LUpperLeg", "l_shank": "LLowerLeg",
    },
)  # fmt: skip
#: Parent of each KINECT_V2 joint (index), -1 for the root (UI-PRMD README).
KINECT_V2_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 4, 2, 6, 7, 8, 2, 10, 11, 12, 0, 14, 15, 16, 0, 18, 19, 20,
)  # fmt: skip

LAYOUTS: dict[str, SensorLayout] = {NITE.name: NITE, KINECT_V2.name: KINECT_V2}


# --- from a sensor stream to the model's points, segments and observations ---------


def model_points(stream: SensorStream) -> tuple[np.ndarray, np.ndarray]:
    """The model's 13 points picked out of a sensor stream, in the sensor frame.

    Parameters
    ----------
    stream : SensorStream
        Positions in metres, sensor frame, with the stream's layout.

    Returns
    -------
    points : array, shape (T, 13, 3)
        ``skeleton.MODEL_POINTS`` order (trunk joint, then ``skeleton.POINTS``), metres,
        sensor frame; NaN where not tracked.
    tracked : array of bool, shape (T, 13)
        Tracked by the sensor and finite.
    """
    layout = stream.layout
    missing = [p for p in MODEL_POINTS if p not in layout.model_points]
    if missing:
        raise SensorMappingError(f"layout {layout.name!r} maps no sensor joint to {missing}")
    idx = [layout.index(layout.model_points[p]) for p in MODEL_POINTS]
    points = np.array(stream.positions[:, idx], dtype=float)
    tracked = np.asarray(stream.tracked[:, idx], bool) & np.all(np.isfinite(points), axis=-1)
    points[~tracked] = np.nan
    return points, tracked


def sensor_segment_rotations(stream: SensorStream) -> np.ndarray | None:
    """The sensor's own global orientation of each model segment, sensor frame.

    Parameters
    ----------
    stream : SensorStream
        Its ``orientations`` are global joint orientations in the sensor frame (readers
        turn NITE's global matrices and Kinect v2's hierarchical ones into these).

    Returns
    -------
    array, shape (T, 9, 3, 3), or None
        ``skeleton.SEGMENT_NAMES`` order; a matrix with any non-finite entry is NaN as a
        whole. None when the stream or its layout has no orientations.
    """
    layout = stream.layout
    if stream.orientations is None or not layout.segment_joints:
        return None
    missing = [s for s in SEGMENT_NAMES if s not in layout.segment_joints]
    if missing:
        raise SensorMappingError(f"layout {layout.name!r} maps no sensor joint to {missing}")
    idx = [layout.index(layout.segment_joints[s]) for s in SEGMENT_NAMES]
    rots = np.array(stream.orientations[:, idx], dtype=float)
    bad = ~np.all(np.isfinite(rots), axis=(-2, -1))
    rots[bad] = np.nan
    return rots


def to_observations(stream: SensorStream, calibration: Calibration) -> Observations:
    """A sensor stream in model terms: what estimators consume.

    Points become positions relative to the trunk joint in body axes,
    ``body_R_sensor @ (p - p_trunk)``; a frame whose trunk joint is not tracked has
    every point untracked (there is nothing to measure them from). Segment orientations
    become ``body_R_sensor @ R_sensor @ segment_alignment``.

    Parameters
    ----------
    stream : SensorStream
    calibration : Calibration
        Its ``body_R_sensor`` and ``segment_alignment``.

    Returns
    -------
    Observations
        ``segment_rotations`` is None when the stream has no orientations or the
        calibration no ``segment_alignment``; NaN where the sensor gave none.
    """
    # Imported here: the estimator contract sits above models/ in the package layers.
    from jointbench.estimators.base import Observations

    points, tracked = model_points(stream)
    body_r_sensor = np.asarray(calibration.body_R_sensor, float)
    relative = points[:, 1:] - points[:, :1]
    body_points = relative @ body_r_sensor.T
    body_tracked = tracked[:, 1:] & tracked[:, :1]
    body_points[~body_tracked] = np.nan
    rotations = None
    sensor_rots = sensor_segment_rotations(stream)
    if sensor_rots is not None and calibration.segment_alignment is not None:
        # NaN matrices stay NaN through the products.
        rotations = body_r_sensor @ sensor_rots @ np.asarray(calibration.segment_alignment)
    return Observations(
        time=np.array(stream.time, dtype=float),
        points=body_points,
        tracked=body_tracked,
        segment_rotations=rotations,
    )
