"""OpenSim files as gold standards: ``.trc`` (markers or joint centres) and ``.mot`` (angles).

``.trc`` (OpenSim's marker trajectories; what Pose2Sim and OpenCap write)
    Tab-separated. Line 1 ``PathFileType 4 (X/Y/Z) <name>``; line 2 the names of line
    3's values (``DataRate CameraRate NumFrames NumMarkers Units OrigDataRate ...``);
    line 4 ``Frame# Time <marker> <blank> <blank> <marker> ...``; line 5 ``X1 Y1 Z1 X2
    ...``; then one row per frame (``frame, time, x, y, z, ...``; an empty cell is
    missing). ``Units`` is ``mm``, ``cm`` or ``m``.
    :func:`read_trc` returns the markers (metres) and the time;
    :func:`read_trc_gold` also turns joint centres into gold angles
    (:mod:`jointbench.evaluation.data.joint_centres`), with the names of
    :data:`POSE2SIM_NAMES` by default (Pose2Sim's and OpenPose's ``RHip``, ``RKnee``,
    ``RAnkle``, ``RShoulder``, ``RElbow``, ``RWrist`` and their ``L`` twins).
``.mot`` (OpenSim's coordinates, e.g. from inverse kinematics)
    A header ending at a line ``endheader`` (``inDegrees=yes|no`` read), then a line of
    column names (``time`` first) and one row per sample, separated by tabs or spaces.
    Columns of :data:`MOT_ANGLES` (the gait models' names, which jointbench's own
    ``.mot`` export writes) become gold angles, others are ignored. Signs: hip flexion,
    adduction and internal rotation positive, knee flexion positive (Rajagopal 2016's
    ``knee_angle_r``; gait2392's is negative in flexion: ``knee_sign=-1``), elbow flexion
    positive. OpenSim's hip angles are pelvis-relative, not trunk-relative: expect a
    constant flexion offset (``alignment.offset = "first-frames"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.evaluation.data.joint_centres import (
    DEFAULT_MAX_LENGTH_CHANGE,
    angles_from_joint_centres,
)
from jointbench.types.recordings import GoldStandard, RecordingError

_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
#: Joint-centre names of Pose2Sim / OpenPose TRC files, by model point.
POSE2SIM_NAMES: dict[str, str] = {
    f"{s}_{p}": f"{S}{name}"
    for s, S in (("r", "R"), ("l", "L"))
    for p, name in (
        ("shoulder", "Shoulder"), ("elbow", "Elbow"), ("hand", "Wrist"),
        ("hip", "Hip"), ("knee", "Knee"), ("foot", "Ankle"),
    )
}  # fmt: skip
#: .mot column -> (joint, component index: 0 flexion, 1 abduction (adduction +), 2 rotation).
MOT_ANGLES: dict[str, tuple[str, int]] = {
    "hip_flexion_r": ("r_hip", 0), "hip_adduction_r": ("r_hip", 1),
    "hip_rotation_r": ("r_hip", 2), "knee_angle_r": ("r_knee", 0),
    "hip_flexion_l": ("l_hip", 0), "hip_adduction_l": ("l_hip", 1),
    "hip_rotation_l": ("l_hip", 2), "knee_angle_l": ("l_knee", 0),
    "elbow_flex_r": ("r_elbow", 0), "elbow_flex_l": ("l_elbow", 0),
}  # fmt: skip


def read_trc(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time (T,) seconds and markers (name -> (T, 3) metres, lab frame) of a ``.trc``."""
    path = Path(path)
    lines = _lines(path)
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise RecordingError(f"{path}, line 1: not a .trc file (expected 'PathFileType')")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    meta = dict(zip((k.strip() for k in keys), (v.strip() for v in values), strict=False))
    units = meta.get("Units", "mm")
    if units not in _UNITS:
        raise RecordingError(f"{path}, line 3: Units {units!r}; known: {', '.join(_UNITS)}")
    head = lines[3].split("\t")
    if len(head) < 3 or head[0].strip() != "Frame#" or head[1].strip() != "Time":
        raise RecordingError(f"{path}, line 4: expected 'Frame#<tab>Time<tab><markers>'")
    names = [h.strip() for h in head[2:] if h.strip()]
    if len(set(names)) != len(names):
        raise RecordingError(f"{path}, line 4: duplicate marker names")
    rows, numbers = [], []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        try:
            row = [float(c) if c.strip() else np.nan for c in cells[: 2 + 3 * len(names)]]
        except ValueError:
            raise RecordingError(f"{path}, line {lineno}: a cell is not a number") from None
        row += [np.nan] * (2 + 3 * len(names) - len(row))  # trailing empty cells
        rows.append(row)
        numbers.append(lineno)
    if not rows:
        raise RecordingError(f"{path}: no data rows")
    data = np.asarray(rows, float)
    time = data[:, 1]
    _check_increasing(path, time, numbers)
    scale = _UNITS[units]
    markers = {name: data[:, 2 + 3 * k : 5 + 3 * k] * scale for k, name in enumerate(names)}
    return time, markers


def read_trc_gold(
    path: str | Path,
    *,
    names: Mapping[str, str] | None = None,
    max_length_change: float = DEFAULT_MAX_LENGTH_CHANGE,
) -> GoldStandard:
    """A ``.trc`` of joint centres as a gold standard (angles) with its markers.

    Parameters
    ----------
    path : path
    names : mapping, optional
        Model point (``r_hip``, ``r_knee``, ``r_foot`` = ankle, ``r_hand`` = wrist, ...)
        -> marker name in the file; default :data:`POSE2SIM_NAMES`. Points absent from
        the file are left out (their angles are not computed); the trunk's four are
        required.
    max_length_change : float
        Glitch mask of :func:`angles_from_joint_centres`.
    """
    path = Path(path)
    time, markers = read_trc(path)
    sanity.check_frame_rate(time, str(path), "gold")
    names = POSE2SIM_NAMES if names is None else dict(names)
    centres = {point: markers[name] for point, name in names.items() if name in markers}
    try:
        result = angles_from_joint_centres(time, centres, max_length_change=max_length_change)
    except RecordingError as e:
        raise RecordingError(f"{path}: {e} (markers in the file: {', '.join(markers)})") from None
    g = result.gold
    return GoldStandard(time=g.time, angles=g.angles, convention=g.convention, markers=markers)


def read_mot(path: str | Path, *, knee_sign: float = 1.0) -> GoldStandard:
    """A ``.mot`` file's hip, knee and elbow angles as a gold standard (module docstring).

    Raises
    ------
    RecordingError
        No ``endheader``, no ``time`` column, no known angle column, a bad cell.
    """
    path = Path(path)
    if knee_sign not in (1.0, -1.0):
        raise RecordingError(f"knee_sign must be 1 or -1, got {knee_sign}")
    lines = _lines(path)
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise RecordingError(f"{path}: no 'endheader' line (not an OpenSim .mot file?)") from None
    in_degrees = True
    for line in lines[:end]:
        key, _, value = line.partition("=")
        if key.strip() == "inDegrees":
            in_degrees = value.strip().lower() == "yes"
    if end + 1 >= len(lines):
        raise RecordingError(f"{path}: no column names after 'endheader'")
    names = lines[end + 1].split()
    if not names or names[0] != "time":
        raise RecordingError(f"{path}, line {end + 2}: the first column must be 'time'")
    known = [n for n in names if n in MOT_ANGLES]
    if not known:
        raise RecordingError(
            f"{path}, line {end + 2}: none of the angle columns {', '.join(MOT_ANGLES)}"
        )
    rows, numbers = [], []
    for lineno, line in enumerate(lines[end + 2 :], start=end + 3):
        if not line.strip():
            continue
        cells = line.split()
        if len(cells) != len(names):
            raise RecordingError(
                f"{path}, line {lineno}: {len(cells)} values for {len(names)} columns"
            )
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise RecordingError(f"{path}, line {lineno}: a cell is not a number") from None
        numbers.append(lineno)
    if not rows:
        raise RecordingError(f"{path}: no data rows")
    data = np.asarray(rows, float)
    time = data[:, 0]
    _check_increasing(path, time, numbers)
    sanity.check_frame_rate(time, str(path), "gold")
    angles: dict[str, np.ndarray] = {}
    for k, name in enumerate(names):
        if name not in MOT_ANGLES:
            continue
        joint, comp = MOT_ANGLES[name]
        a = angles.setdefault(joint, np.full((len(time), 3), np.nan))
        v = data[:, k] if not in_degrees else np.deg2rad(data[:, k])
        a[:, comp] = v * (knee_sign if joint.endswith("knee") else 1.0)
    return GoldStandard(time=time, angles=angles, convention="jointbench")


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot be read as text ({err})") from None


def _check_increasing(path: Path, time: np.ndarray, numbers: list[int]) -> None:
    bad = np.flatnonzero(~np.isfinite(time))
    if len(bad):
        raise RecordingError(f"{path}, line {numbers[bad[0]]}: time is missing")
    steps = np.flatnonzero(np.diff(time) <= 0)
    if len(steps):
        raise RecordingError(f"{path}, line {numbers[steps[0] + 1]}: time does not increase")
