"""The shared skeleton: joint order, state layout and the immutable body model.

Everything here follows CONVENTIONS.md. The body frame has x forward (anterior),
y up (superior) and z to the subject's right; positions are metres, angles radians.

The state is 19 joint relative attitude vectors (Woltring 1994): one rotation vector
(3 numbers) per 3-DOF joint (trunk, shoulders, hips) and one signed angle about a
fixed axis per 1-DOF joint (elbows, knees). The null state is the reference posture
(the paper's T-posture): trunk upright, legs straight down, arms horizontal to the sides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jointbench.types.layout import (
    DOF_NAMES,
    JOINT_NAMES,
    JOINT_SLICES,
    JOINTS,
    LIMB_SEGMENTS,
    LIMBS,
    MODEL_POINTS,
    N_DOF,
    N_OBS,
    N_POINTS,
    POINTS,
    REVOLUTE_INDEX,
    REVOLUTE_JOINTS,
    SEGMENT_NAMES,
    SEGMENTS,
    SPHERICAL_JOINTS,
    SPHERICAL_STARTS,
    TRUNK_ATTACHMENTS,
)

# The vocabulary is defined in jointbench.types.layout and re-exported as the model's.
__all__ = [
    "DOF_NAMES",
    "JOINTS",
    "JOINT_NAMES",
    "JOINT_SLICES",
    "LIMBS",
    "LIMB_SEGMENTS",
    "MODEL_POINTS",
    "N_DOF",
    "N_OBS",
    "N_POINTS",
    "POINTS",
    "REVOLUTE_INDEX",
    "REVOLUTE_JOINTS",
    "SEGMENTS",
    "SEGMENT_NAMES",
    "SPHERICAL_JOINTS",
    "SPHERICAL_STARTS",
    "TRUNK_ATTACHMENTS",
    "BONE_DIRECTIONS",
    "REVOLUTE_AXES",
    "Skeleton",
]


#: Axis (body frame, reference posture, child segment frame) of each revolute joint.
#: A positive angle is anatomical flexion: the elbows bring the hand forward from the
#: T-posture, the knees bring the foot backward.
REVOLUTE_AXES: dict[str, np.ndarray] = {
    "r_elbow": np.array([0.0, 1.0, 0.0]),
    "l_elbow": np.array([0.0, -1.0, 0.0]),
    "r_knee": np.array([0.0, 0.0, -1.0]),
    "l_knee": np.array([0.0, 0.0, -1.0]),
}

#: Unit direction of each limb segment (proximal to distal) in the reference posture.
BONE_DIRECTIONS: dict[str, np.ndarray] = {
    "r_upper_arm": np.array([0.0, 0.0, 1.0]),
    "r_forearm": np.array([0.0, 0.0, 1.0]),
    "l_upper_arm": np.array([0.0, 0.0, -1.0]),
    "l_forearm": np.array([0.0, 0.0, -1.0]),
    "r_thigh": np.array([0.0, -1.0, 0.0]),
    "r_shank": np.array([0.0, -1.0, 0.0]),
    "l_thigh": np.array([0.0, -1.0, 0.0]),
    "l_shank": np.array([0.0, -1.0, 0.0]),
}


@dataclass(frozen=True)
class Skeleton:
    """The immutable body model of one subject, built from a calibration.

    Parameters
    ----------
    segment_lengths : dict[str, float]
        Length in metres of every limb segment in ``LIMB_SEGMENTS``.
    attachments : dict[str, array, shape (3,)]
        Position in metres of each shoulder and hip joint relative to the trunk joint,
        in the trunk frame (``TRUNK_ATTACHMENTS``).
    """

    segment_lengths: dict[str, float]
    attachments: dict[str, np.ndarray]
    _arrays: dict[str, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        missing = set(LIMB_SEGMENTS) - set(self.segment_lengths)
        if missing:
            raise ValueError(f"segment lengths missing for {sorted(missing)}")
        missing = set(TRUNK_ATTACHMENTS) - set(self.attachments)
        if missing:
            raise ValueError(f"trunk attachments missing for {sorted(missing)}")
        for name in LIMB_SEGMENTS:
            length = float(self.segment_lengths[name])
            if not np.isfinite(length) or length <= 0:
                raise ValueError(f"segment length of {name} must be positive, got {length}")
        lengths = {k: float(self.segment_lengths[k]) for k in LIMB_SEGMENTS}
        attach = {}
        for k in TRUNK_ATTACHMENTS:
            a = np.array(self.attachments[k], dtype=float).reshape(3)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"attachment of {k} must be finite, got {a}")
            a.setflags(write=False)
            attach[k] = a
        object.__setattr__(self, "segment_lengths", lengths)
        object.__setattr__(self, "attachments", attach)
        # Bone vectors in their segment frame, used by every kinematics kernel.
        bones = np.stack([BONE_DIRECTIONS[s] * lengths[s] for s in LIMB_SEGMENTS])
        bones.setflags(write=False)
        attach_arr = np.stack([attach[k] for k in TRUNK_ATTACHMENTS])
        attach_arr.setflags(write=False)
        object.__setattr__(self, "_arrays", {"bones": bones, "attachments": attach_arr})

    @property
    def bone_vectors(self) -> np.ndarray:
        """Bone vectors of ``LIMB_SEGMENTS`` in their own frame, shape (8, 3), metres."""
        return self._arrays["bones"]

    @property
    def attachment_array(self) -> np.ndarray:
        """``TRUNK_ATTACHMENTS`` stacked, shape (4, 3), metres, trunk frame."""
        return self._arrays["attachments"]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return self.segment_lengths == other.segment_lengths and all(
            np.array_equal(self.attachments[k], other.attachments[k]) for k in TRUNK_ATTACHMENTS
        )

    def __hash__(self) -> int:
        return hash(
            (
                tuple(sorted(self.segment_lengths.items())),
                tuple(tuple(self.attachments[k]) for k in TRUNK_ATTACHMENTS),
            )
        )

    def to_dict(self) -> dict:
        return {
            "segment_lengths": dict(self.segment_lengths),
            "attachments": {k: v.tolist() for k, v in self.attachments.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        return cls(segment_lengths=d["segment_lengths"], attachments=d["attachments"])

    @classmethod
    def default(cls) -> Skeleton:
        """An adult of about 1.75 m (segment lengths from anthropometric tables)."""
        return cls(
            segment_lengths={
                "r_upper_arm": 0.29,
                "r_forearm": 0.27,
                "l_upper_arm": 0.29,
                "l_forearm": 0.27,
                "r_thigh": 0.42,
                "r_shank": 0.41,
                "l_thigh": 0.42,
                "l_shank": 0.41,
            },
            attachments={
                "r_shoulder": [0.0, 0.22, 0.18],
                "l_shoulder": [0.0, 0.22, -0.18],
                "r_hip": [0.0, -0.25, 0.09],
                "l_hip": [0.0, -0.25, -0.09],
            },
        )
