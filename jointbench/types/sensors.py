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

LAYOUTS: dict[str, SensorLayout] = {NITE.name: NITE, KINECT_V2.name: KINECT_V2}


# --- layouts of the trackers labs bring ---------------------------
# Readers: jointbench/evaluation/data/readers/{kinect_v1,kinect_v2_sdk,azure_kinect,
# mediapipe}.py; docs/own-data.md says where each name and convention comes from.

#: Kinect v1 SDK (NUI_SKELETON_POSITION_INDEX order, 20 joints). A bone's orientation is
#: stored at its end joint (ElbowRight: the upper arm), hence the segment map.
KINECT_V1 = SensorLayout(
    name="kinect-v1",
    joints=(
        "HipCenter", "Spine", "ShoulderCenter", "Head",
        "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
        "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
        "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
        "HipRight", "KneeRight", "AnkleRight", "FootRight",
    ),
    model_points={
        "trunk": "Spine",
        "r_shoulder": "ShoulderRight", "r_elbow": "ElbowRight", "r_hand": "WristRight",
        "l_shoulder": "ShoulderLeft", "l_elbow": "ElbowLeft", "l_hand": "WristLeft",
        "r_hip": "HipRight", "r_knee": "KneeRight", "r_foot": "AnkleRight",
        "l_hip": "HipLeft", "l_knee": "KneeLeft", "l_foot": "AnkleLeft",
    },
    segment_joints={
        "trunk": "ShoulderCenter",
        "r_upper_arm": "ElbowRight", "r_forearm": "WristRight",
        "l_upper_arm": "ElbowLeft", "l_forearm": "WristLeft",
        "r_thigh": "KneeRight", "r_shank": "AnkleRight",
        "l_thigh": "KneeLeft", "l_shank": "AnkleLeft",
    },
)  # fmt: skip
#: Parent of each KINECT_V1 joint (index), -1 for the root (the SDK's bone hierarchy).
KINECT_V1_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 2, 4, 5, 6, 2, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18,
)  # fmt: skip

#: Kinect v2 SDK (JointType order, 25 joints). A joint's orientation is that of the bone
#: from its parent to it (ElbowRight: the upper arm), absolute in camera space.
KINECT_V2_SDK = SensorLayout(
    name="kinect-v2-sdk",
    joints=(
        "SpineBase", "SpineMid", "Neck", "Head",
        "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
        "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
        "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
        "HipRight", "KneeRight", "AnkleRight", "FootRight",
        "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
    ),
    model_points={
        "trunk": "SpineMid",
        "r_shoulder": "ShoulderRight", "r_elbow": "ElbowRight", "r_hand": "WristRight",
        "l_shoulder": "ShoulderLeft", "l_elbow": "ElbowLeft", "l_hand": "WristLeft",
        "r_hip": "HipRight", "r_knee": "KneeRight", "r_foot": "AnkleRight",
        "l_hip": "HipLeft", "l_knee": "KneeLeft", "l_foot": "AnkleLeft",
    },
    segment_joints={
        "trunk": "SpineShoulder",
        "r_upper_arm": "ElbowRight", "r_forearm": "WristRight",
        "l_upper_arm": "ElbowLeft", "l_forearm": "WristLeft",
        "r_thigh": "KneeRight", "r_shank": "AnkleRight",
        "l_thigh": "KneeLeft", "l_shank": "AnkleLeft",
    },
)  # fmt: skip

#: Azure Kinect Body Tracking (k4abt_joint_id_t order, 32 joints; names as its offline
#: processor writes them). Orientations are absolute (depth camera frame); a joint's is
#: taken as that of the bone it starts (ELBOW_RIGHT: the forearm), an assumption
#: docs/own-data.md states.
AZURE_KINECT = SensorLayout(
    name="azure-kinect",
    joints=(
        "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK",
        "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT", "WRIST_LEFT",
        "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT",
        "CLAVICLE_RIGHT", "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT",
        "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT",
        "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT",
        "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT",
        "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
    ),
    model_points={
        "trunk": "SPINE_NAVEL",
        "r_shoulder": "SHOULDER_RIGHT", "r_elbow": "ELBOW_RIGHT", "r_hand": "WRIST_RIGHT",
        "l_shoulder": "SHOULDER_LEFT", "l_elbow": "ELBOW_LEFT", "l_hand": "WRIST_LEFT",
        "r_hip": "HIP_RIGHT", "r_knee": "KNEE_RIGHT", "r_foot": "ANKLE_RIGHT",
        "l_hip": "HIP_LEFT", "l_knee": "KNEE_LEFT", "l_foot": "ANKLE_LEFT",
    },
    segment_joints={
        "trunk": "SPINE_CHEST",
        "r_upper_arm": "SHOULDER_RIGHT", "r_forearm": "ELBOW_RIGHT",
        "l_upper_arm": "SHOULDER_LEFT", "l_forearm": "ELBOW_LEFT",
        "r_thigh": "HIP_RIGHT", "r_shank": "KNEE_RIGHT",
        "l_thigh": "HIP_LEFT", "l_shank": "KNEE_LEFT",
    },
)  # fmt: skip

#: MediaPipe BlazePose (PoseLandmark order, 33 landmarks) plus ``TORSO``, the mean of
#: the shoulders and hips that the reader adds as the trunk joint. No orientations.
MEDIAPIPE_POSE = SensorLayout(
    name="mediapipe-pose",
    joints=(
        "nose", "left_eye_inner", "left_eye", "left_eye_outer",
        "right_eye_inner", "right_eye", "right_eye_outer", "left_ear", "right_ear",
        "mouth_left", "mouth_right", "left_shoulder", "right_shoulder",
        "left_elbow", "right_elbow", "left_wrist", "right_wrist",
        "left_pinky", "right_pinky", "left_index", "right_index",
        "left_thumb", "right_thumb", "left_hip", "right_hip",
        "left_knee", "right_knee", "left_ankle", "right_ankle",
        "left_heel", "right_heel", "left_foot_index", "right_foot_index",
        "TORSO",
    ),
    model_points={
        "trunk": "TORSO",
        "r_shoulder": "right_shoulder", "r_elbow": "right_elbow", "r_hand": "right_wrist",
        "l_shoulder": "left_shoulder", "l_elbow": "left_elbow", "l_hand": "left_wrist",
        "r_hip": "right_hip", "r_knee": "right_knee", "r_foot": "right_ankle",
        "l_hip": "left_hip", "l_knee": "left_knee", "l_foot": "left_ankle",
    },
)  # fmt: skip

LAYOUTS.update(
    {layout.name: layout for layout in (KINECT_V1, KINECT_V2_SDK, AZURE_KINECT, MEDIAPIPE_POSE)}
)
