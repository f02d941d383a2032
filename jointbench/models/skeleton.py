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

# --- joints (degrees of freedom) -------------------------------------------------

#: Joints carrying the state, in state order, with their number of DOF.
JOINTS: tuple[tuple[str, int], ...] = (
    ("trunk", 3),
    ("r_shoulder", 3),
    ("r_elbow", 1),
    ("l_shoulder", 3),
    ("l_elbow", 1),
    ("r_hip", 3),
    ("r_knee", 1),
    ("l_hip", 3),
    ("l_knee", 1),
)
JOINT_NAMES: tuple[str, ...] = tuple(name for name, _ in JOINTS)
N_DOF = sum(n for _, n in JOINTS)  # 19


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, n in JOINTS:
        out[name] = slice(start, start + n)
        start += n
    return out


#: Where each joint lives in the state vector.
JOINT_SLICES: dict[str, slice] = _slices()
#: Index of the first state element of each 3-DOF joint.
SPHERICAL_JOINTS: tuple[str, ...] = tuple(n for n, k in JOINTS if k == 3)
REVOLUTE_JOINTS: tuple[str, ...] = tuple(n for n, k in JOINTS if k == 1)
SPHERICAL_STARTS: np.ndarray = np.array([JOINT_SLICES[n].start for n in SPHERICAL_JOINTS])
REVOLUTE_INDEX: np.ndarray = np.array([JOINT_SLICES[n].start for n in REVOLUTE_JOINTS])
#: Name of each state element, e.g. "r_hip.y" or "r_knee".
DOF_NAMES: tuple[str, ...] = tuple(
    (f"{name}.{'xyz'[i]}" if n == 3 else name) for name, n in JOINTS for i in range(n)
)

#: Axis (body frame, reference posture, child segment frame) of each revolute joint.
#: A positive angle is anatomical flexion: the elbows bring the hand forward from the
#: T-posture, the knees bring the foot backward.
REVOLUTE_AXES: dict[str, np.ndarray] = {
    "r_elbow": np.array([0.0, 1.0, 0.0]),
    "l_elbow": np.array([0.0, -1.0, 0.0]),
    "r_knee": np.array([0.0, 0.0, -1.0]),
    "l_knee": np.array([0.0, 0.0, -1.0]),
}

# --- tracked points -----------------------------------------------------------------

#: The 12 tracked points, in observation order. The observation is their position
#: relative to the trunk joint, flattened point-major: y[3*i:3*i+3] is POINTS[i].
POINTS: tuple[str, ...] = (
    "r_shoulder",
    "r_elbow",
    "r_hand",
    "l_shoulder",
    "l_elbow",
    "l_hand",
    "r_hip",
    "r_knee",
    "r_foot",
    "l_hip",
    "l_knee",
    "l_foot",
)
N_POINTS = len(POINTS)  # 12
N_OBS = 3 * N_POINTS  # 36
#: The 13 model points a sensor skeleton is mapped to: the trunk joint, then POINTS.
MODEL_POINTS: tuple[str, ...] = ("trunk", *POINTS)

#: Rigid segments, each with the joint that moves it (its proximal joint) and the
#: tracked point at its distal end (None for the trunk).
SEGMENTS: tuple[tuple[str, str, str | None], ...] = (
    ("trunk", "trunk", None),
    ("r_upper_arm", "r_shoulder", "r_elbow"),
    ("r_forearm", "r_elbow", "r_hand"),
    ("l_upper_arm", "l_shoulder", "l_elbow"),
    ("l_forearm", "l_elbow", "l_hand"),
    ("r_thigh", "r_hip", "r_knee"),
    ("r_shank", "r_knee", "r_foot"),
    ("l_thigh", "l_hip", "l_knee"),
    ("l_shank", "l_knee", "l_foot"),
)
SEGMENT_NAMES: tuple[str, ...] = tuple(s for s, _, _ in SEGMENTS)
#: Limb segments (everything but the trunk) in SEGMENTS order.
LIMB_SEGMENTS: tuple[str, ...] = SEGMENT_NAMES[1:]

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

#: Joint attachments on the trunk, in the trunk frame.
TRUNK_ATTACHMENTS: tuple[str, ...] = ("r_shoulder", "l_shoulder", "r_hip", "l_hip")

#: Chains from the trunk: (proximal 3-DOF joint, 1-DOF joint, upper segment, lower segment).
LIMBS: tuple[tuple[str, str, str, str], ...] = (
    ("r_shoulder", "r_elbow", "r_upper_arm", "r_forearm"),
    ("l_shoulder", "l_elbow", "l_upper_arm", "l_forearm"),
    ("r_hip", "r_knee", "r_thigh", "r_shank"),
    ("l_hip", "l_knee", "l_thigh", "l_shank"),
)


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


def null_state() -> np.ndarray:
    """The reference posture, shape (19,)."""
    return np.zeros(N_DOF)
