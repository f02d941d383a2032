"""Estimated angles out of jointbench: OpenSim ``.mot`` motion files and per-frame CSV.

OpenSim motion files (``.mot``, the Storage format biomechanists load into OpenSim) are
tab-separated text with a header ending in ``endheader``, a ``time`` column and one
column per model coordinate, here in degrees (``inDegrees=yes``). Every joint angle
jointbench estimates is exported, whether a study scored it or not:

- hips and knees are named as in the OpenSim full-body models of Rajagopal et al. (2016)
  and gait2392 — ``hip_flexion_r``, ``hip_adduction_r``, ``hip_rotation_r``,
  ``knee_angle_r`` and the ``_l`` twins — with jointbench's signs (CONVENTIONS.md): hip
  flexion, adduction and internal rotation positive, and **knee flexion positive** as in
  Rajagopal's model (gait2392's ``knee_angle`` is negative in flexion: negate it for that
  model);
- elbows as Rajagopal's ``elbow_flex_r``/``_l`` (flexion positive, 0 straight);
- shoulders as ``shoulder_flexion_r``, ``shoulder_abduction_r``, ``shoulder_rotation_r``
  (and ``_l``): jointbench's own columns, in model terms relative to the T-posture
  (CONVENTIONS.md, ``models/limits.py``: ``flexion`` is axial rotation, external positive;
  ``abduction`` lowers the arm from horizontal; ``rotation`` swings it forward). They are
  **not** OpenSim's ``arm_flex``/``arm_add``/``arm_rot``, which OpenSim would read with
  another meaning, hence the different names.

Knees and elbows are hinges in the model: only their flexion is an estimate. Every angle
is wrapped into the 360° window centred on the middle of its range of motion
(:func:`jointbench.models.limits.wrap_to_range`), so a flexion past 180° does not jump to
-180°. Frames with no valid estimate are left out of a ``.mot`` file (OpenSim has no
missing value).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jointbench.evaluation.scoring import metrics
from jointbench.models import limits
from jointbench.models.skeleton import DOF_NAMES

#: OpenSim coordinate of each (joint, component) exported, in column order.
MOT_COORDINATES: dict[tuple[str, str], str] = {
    ("r_hip", "flexion"): "hip_flexion_r",
    ("r_hip", "abduction"): "hip_adduction_r",
    ("r_hip", "rotation"): "hip_rotation_r",
    ("r_knee", "flexion"): "knee_angle_r",
    ("l_hip", "flexion"): "hip_flexion_l",
    ("l_hip", "abduction"): "hip_adduction_l",
    ("l_hip", "rotation"): "hip_rotation_l",
    ("l_knee", "flexion"): "knee_angle_l",
    ("r_shoulder", "flexion"): "shoulder_flexion_r",
    ("r_shoulder", "abduction"): "shoulder_abduction_r",
    ("r_shoulder", "rotation"): "shoulder_rotation_r",
    ("r_elbow", "flexion"): "elbow_flex_r",
    ("l_shoulder", "flexion"): "shoulder_flexion_l",
    ("l_shoulder", "abduction"): "shoulder_abduction_l",
    ("l_shoulder", "rotation"): "shoulder_rotation_l",
    ("l_elbow", "flexion"): "elbow_flex_l",
}
#: Joints whose model is a hinge: only flexion is an estimate.
HINGES = ("r_knee", "l_knee", "r_elbow", "l_elbow")


def estimated_angles(
    states: np.ndarray, joints: Sequence[str] = tuple(metrics.SCORABLE_JOINTS)
) -> dict[str, np.ndarray]:
    """Anatomical angles of estimated states, wrapped to each joint's range of motion.

    Parameters
    ----------
    states : array, shape (T, 19)
        Estimated states; NaN rows give NaN angles.
    joints : sequence of str
        Keys of :data:`metrics.SCORABLE_JOINTS` (default: all eight).

    Returns
    -------
    dict
        joint -> array, shape (T, 3): flexion, abduction, rotation, radians, jointbench's
        signs, each in the 360° window centred on its range of motion.
    """
    out = {}
    for joint in joints:
        _side, kind = metrics.joint_kind(joint)
        out[joint] = limits.wrap_to_range(kind, metrics.estimated_angles(states, joint))
    return out


def lower_limb_angles(states: np.ndarray) -> dict[str, np.ndarray]:
    """Hip and knee angles of estimated states, (T, 19) -> joint -> (T, 3) rad (wrapped)."""
    return estimated_angles(states, ("r_hip", "l_hip", "r_knee", "l_knee"))


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_mot(path: str | Path, time: np.ndarray, states: np.ndarray, name: str = "") -> Path:
    """Write every estimated joint angle as an OpenSim ``.mot`` file (degrees).

    Columns ``time`` then :data:`MOT_COORDINATES` (see the module doc for their names and
    signs), each angle wrapped to its joint's range of motion.

    Parameters
    ----------
    path : path
    time : array, shape (T,)
        Seconds.
    states : array, shape (T, 19)
        Estimated states; rows with NaN are left out.
    name : str
        The header's first line (OpenSim shows it as the motion's name).
    """
    path = Path(path)
    angles = estimated_angles(states)
    columns = [
        np.rad2deg(angles[joint][:, metrics.COMPONENTS.index(comp)])
        for (joint, comp) in MOT_COORDINATES
    ]
    data = np.column_stack([np.asarray(time, float), *columns])
    data = data[np.isfinite(data).all(axis=1)]
    header = [
        name or path.stem,
        "version=1",
        f"nRows={len(data)}",
        f"nColumns={data.shape[1]}",
        "inDegrees=yes",
        "",
        "Joint angles estimated by jointbench (hip flexion, adduction, internal rotation",
        "and knee and elbow flexion positive; shoulder_* are jointbench's model terms",
        "relative to the T-posture, not OpenSim's arm_* coordinates).",
        "endheader",
        "\t".join(["time", *MOT_COORDINATES.values()]),
    ]
    body = ["\t".join(f"{v:.6f}" for v in row) for row in data]
    _atomic_write(path, "\n".join(header + body) + "\n")
    return path


def read_mot(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Column names and data (N, M) of a ``.mot`` file (for checks and tests)."""
    lines = Path(path).read_text().splitlines()
    end = lines.index("endheader")
    names = lines[end + 1].split("\t")
    data = np.array([[float(v) for v in line.split("\t")] for line in lines[end + 2 :] if line])
    return names, data.reshape(-1, len(names))


def write_angles_csv(
    path: str | Path,
    time: np.ndarray,
    states: np.ndarray,
    valid: np.ndarray,
    partial: np.ndarray,
    extra: dict[str, np.ndarray] | None = None,
) -> Path:
    """Per-frame estimated angles as CSV.

    Columns: ``time_s, valid, partial``, then ``<joint>_<component>_deg`` for every
    joint of :data:`metrics.SCORABLE_JOINTS` (hinges: flexion only; wrapped to the joint's
    range of motion, as in :func:`estimated_angles`), then the 19 state values
    ``<dof>_rad`` (``skeleton.DOF_NAMES``), then any ``extra`` columns (e.g.
    diagnostics). Empty cells are missing values.
    """
    path = Path(path)
    angles = estimated_angles(states)
    names: list[str] = ["time_s", "valid", "partial"]
    cols: list[Sequence] = [time, valid, partial]
    for joint, a in angles.items():
        for k, comp in enumerate(metrics.COMPONENTS):
            if joint in HINGES and comp != "flexion":
                continue  # the model's knees and elbows are hinges: only flexion is estimated
            names.append(f"{joint}_{comp}_deg")
            cols.append(np.rad2deg(a[:, k]))
    for i, dof in enumerate(DOF_NAMES):
        names.append(f"{dof}_rad")
        cols.append(states[:, i])
    for k, v in (extra or {}).items():
        names.append(k)
        cols.append(v)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in zip(*cols, strict=True):
            w.writerow([_cell(v) for v in row])
    os.replace(tmp, path)
    return path


def _cell(v: object) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)
