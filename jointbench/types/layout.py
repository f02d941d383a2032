"""The model's vocabulary: joint, DOF, point and segment names, sizes and state layout.

Shared by every layer (CONVENTIONS.md gives the meaning of each name). The geometry of
the body model (bone directions, joint axes, segment lengths) is in
:mod:`jointbench.models.skeleton`.
"""

from __future__ import annotations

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

#: Joint attachments on the trunk, in the trunk frame.
TRUNK_ATTACHMENTS: tuple[str, ...] = ("r_shoulder", "l_shoulder", "r_hip", "l_hip")

#: Chains from the trunk: (proximal 3-DOF joint, 1-DOF joint, upper segment, lower segment).
LIMBS: tuple[tuple[str, str, str, str], ...] = (
    ("r_shoulder", "r_elbow", "r_upper_arm", "r_forearm"),
    ("l_shoulder", "l_elbow", "l_upper_arm", "l_forearm"),
    ("r_hip", "r_knee", "r_thigh", "r_shank"),
    ("l_hip", "l_knee", "l_thigh", "l_shank"),
)
