"""Sensor layouts: a tracker's joint set and how it maps onto the model's points and segments.

A :class:`SensorLayout` names a sensor's joints and says which of them is each model
point (trunk joint + ``layout.POINTS``) and whose orientation is each model segment.
The functions that apply a layout to a stream are in :mod:`jointbench.models.sensors`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from jointbench.types.errors import SensorMappingError as SensorMappingError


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
