"""Gold joint angles from joint centres (OpenSim .trc of Pose2Sim or OpenCap, C3D model outputs).

A motion-capture system that exports only joint centres (no segment frames) still
gives the joint angles that two or three points define. The segment definitions are
those of the marker gold standard and of the calibration (CONVENTIONS.md):

* **trunk**: y from mid-hips to mid-shoulders, z from the left to the right hip
  orthogonalised against y, x = y × z (forward);
* **thigh, shank, upper arm, forearm**: the line from the proximal to the distal joint
  centre (hip → knee, knee → ankle, shoulder → elbow, elbow → wrist).

From these, in the ``jointbench`` convention (radians):

* **hip** flexion and adduction: the thigh's direction ``d`` in the trunk frame (the
  left side mirrored, z -> -z) decomposed as the Z-X′-Y″ Cardan angles take the null
  direction ``-y`` to it: ``flexion = atan2(d_x, -d_y)``, ``adduction = asin(-d_z)``;
  **rotation** is NaN (a line has no axial rotation);
* **knee** and **elbow** flexion: the angle between the proximal and distal segment
  lines (0 straight; never negative: hyperextension reads as flexion);
* everything else NaN.

**Glitches** (a joint centre swapped or lost for a frame) show as a segment whose length
jumps: frames where a segment's length differs from its median over the trial by more
than ``max_length_change`` (a fraction, default 0.15) are masked (NaN) in every angle
that uses the segment. The masks are returned too.

Unification note: ``jointbench/evaluation/data/markers.py`` (another module,
markers to segment frames) builds the same trunk frame; once both are merged, the trunk
frame and segment lines here should come from one function there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from jointbench.types.recordings import GoldStandard, RecordingError

#: Joint centres used, by model point name (``skeleton.MODEL_POINTS`` minus the trunk).
CENTRES = (
    "r_shoulder", "r_elbow", "r_hand", "l_shoulder", "l_elbow", "l_hand",
    "r_hip", "r_knee", "r_foot", "l_hip", "l_knee", "l_foot",
)  # fmt: skip
#: Segment lines: name -> (proximal centre, distal centre).
SEGMENT_LINES = {
    "r_thigh": ("r_hip", "r_knee"),
    "r_shank": ("r_knee", "r_foot"),
    "l_thigh": ("l_hip", "l_knee"),
    "l_shank": ("l_knee", "l_foot"),
    "r_upper_arm": ("r_shoulder", "r_elbow"),
    "r_forearm": ("r_elbow", "r_hand"),
    "l_upper_arm": ("l_shoulder", "l_elbow"),
    "l_forearm": ("l_elbow", "l_hand"),
}
DEFAULT_MAX_LENGTH_CHANGE = 0.15


@dataclass(frozen=True)
class CentreAngles:
    """Result of :func:`angles_from_joint_centres`.

    Attributes
    ----------
    gold : GoldStandard
        ``angles`` of r_hip, l_hip, r_knee, l_knee, r_elbow, l_elbow (those whose centres
        are given), convention ``jointbench``.
    glitches : dict[str, array of bool, shape (T,)]
        Per segment, the frames masked because its length jumped.
    """

    gold: GoldStandard
    glitches: dict[str, np.ndarray]


def angles_from_joint_centres(
    time: np.ndarray,
    centres: Mapping[str, np.ndarray],
    *,
    max_length_change: float = DEFAULT_MAX_LENGTH_CHANGE,
) -> CentreAngles:
    """Gold joint angles from joint-centre trajectories (module docstring).

    Parameters
    ----------
    time : array, shape (T,)
        Seconds, strictly increasing.
    centres : mapping str -> array, shape (T, 3)
        Joint centres by model point name (:data:`CENTRES`), any right-handed lab frame,
        any unit (only directions and length ratios are used); NaN where missing. The
        trunk needs all four of r_shoulder, l_shoulder, r_hip, l_hip.
    max_length_change : float
        Relative change of a segment's length from its median that masks a frame.

    Raises
    ------
    RecordingError
        A centre of the wrong shape, or the trunk's four centres incomplete.
    """
    time = np.asarray(time, float)
    n = len(time)
    pts = {}
    for name, value in centres.items():
        if name not in CENTRES:
            raise RecordingError(f"unknown joint centre {name!r}; known: {', '.join(CENTRES)}")
        value = np.asarray(value, float)
        if value.shape != (n, 3):
            raise RecordingError(f"joint centre {name} must be ({n}, 3), got {value.shape}")
        pts[name] = value
    trunk_names = ("r_shoulder", "l_shoulder", "r_hip", "l_hip")
    missing = [k for k in trunk_names if k not in pts]
    if missing:
        raise RecordingError(f"the trunk frame needs the joint centres {', '.join(missing)}")
    if not 0 < max_length_change:
        raise RecordingError(f"max_length_change must be positive, got {max_length_change}")

    frame = _trunk_frame(pts)  # (T, 3, 3): rows x, y, z of the trunk in lab axes
    lines, glitches = {}, {}
    for seg, (a, b) in SEGMENT_LINES.items():
        if a in pts and b in pts:
            vec = pts[b] - pts[a]
            length = np.linalg.norm(vec, axis=-1)
            med = np.nanmedian(length) if np.isfinite(length).any() else np.nan
            with np.errstate(invalid="ignore"):
                bad = np.abs(length - med) > max_length_change * med
            glitches[seg] = bad
            vec = np.where(bad[:, None], np.nan, vec)
            lines[seg] = vec
    angles: dict[str, np.ndarray] = {}
    for side in ("r", "l"):
        thigh = lines.get(f"{side}_thigh")
        if thigh is not None:
            d = np.einsum("tij,tj->ti", frame, _unit(thigh))
            if side == "l":
                d[:, 2] *= -1.0  # mirror through the sagittal plane (CONVENTIONS.md)
            a = np.full((n, 3), np.nan)
            a[:, 0] = np.arctan2(d[:, 0], -d[:, 1])
            a[:, 1] = np.arcsin(np.clip(-d[:, 2], -1.0, 1.0))
            angles[f"{side}_hip"] = a
        for joint, upper, lower in (
            (f"{side}_knee", f"{side}_thigh", f"{side}_shank"),
            (f"{side}_elbow", f"{side}_upper_arm", f"{side}_forearm"),
        ):
            if upper in lines and lower in lines:
                a = np.full((n, 3), np.nan)
                a[:, 0] = _angle_between(lines[upper], lines[lower])
                angles[joint] = a
    gold = GoldStandard(time=time, angles=angles, convention="jointbench")
    return CentreAngles(gold=gold, glitches=glitches)


def _unit(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _trunk_frame(p: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per frame, the trunk axes (rows x, y, z) in lab axes, (T, 3, 3); NaN if missing."""
    up = _unit(0.5 * (p["r_shoulder"] + p["l_shoulder"]) - 0.5 * (p["r_hip"] + p["l_hip"]))
    right = p["r_hip"] - p["l_hip"]
    right = _unit(right - np.sum(right * up, -1, keepdims=True) * up)
    forward = np.cross(up, right)
    return np.stack([forward, up, right], axis=1)


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(_unit(a) * _unit(b), -1)
    return np.arccos(np.clip(cos, -1.0, 1.0))
