"""Reader for UI-PRMD (University of Idaho Physical Rehabilitation Movement Data).

Vakanski A., Jun H., Paul D., Baker R. "A Data Set of Human Body Movements for Physical
Rehabilitation Exercises", *Data* 2018, 3(1):2. The reader works on the dataset's own
folder layout, for any subset of it, with plain or gzipped files::

    <root>/Segmented Movements/Kinect/Positions/mMM_sSS_eEE_positions.txt[.gz]
    <root>/Segmented Movements/Kinect/Angles/mMM_sSS_eEE_angles.txt[.gz]
    <root>/Segmented Movements/Vicon/Positions/mMM_sSS_eEE_positions.txt[.gz]
    <root>/Segmented Movements/Vicon/Angles/mMM_sSS_eEE_angles.txt[.gz]

Sensor stream (Kinect v2, 30 Hz, 22 joints, layout ``types.sensors.KINECT_V2``)
    The files hold, per frame, joint 0's absolute position and every other joint's offset
    from its parent in the parent's local frame (cm), plus per-joint Euler angles relative
    to the parent (degrees). World positions and global joint rotations are rebuilt down
    the chain as the data README states::

        R_0 = Rz(z0) Rx(x0) Ry(y0),   R_j = R_parent Rz(z) Rx(x) Ry(y)
        p_0 = offset_0,                p_j = p_parent + R_parent offset_j

    Positions become metres; ``SensorStream.orientations`` are the ``R_j`` (a joint's
    frame is the one its children's offsets are expressed in). The rebuilt frame has +x
    to the subject's left, y up, z towards the camera. Times are ``frame / 30`` s (the
    files carry none). The files have no tracking state: every finite joint is tracked.

Gold standard (Vicon, 100 Hz, Plug-in-Gait)
    ``GoldStandard.angles`` holds ``l_hip``, ``r_hip``, ``l_knee``, ``r_knee`` from the
    0-based angle triplets 15, 16, 19, 20, in radians, convention ``"plug-in-gait"``. A
    triplet that is exactly (0, 0, 0) is Plug-in-Gait's output for a frame it could not
    compute (it coincides with marker dropouts, e.g. m03 s01 e01's RTHI) and becomes NaN.
    ``GoldStandard.markers`` holds the 39 markers (names in ``VICON_MARKERS``) in metres,
    in Vicon's lab frame (x forward, y left, z up); a marker at exactly (0, 0, 0) is a
    dropout and becomes NaN. Times are ``frame / 100`` s on Vicon's own clock: the two
    systems are not synchronised (see ``jointbench.evaluation`` alignment).

Marker-derived gold standard (``gold="markers"``)
    The same Vicon files, but ``GoldStandard.rotations`` holds the joint rotations of the
    model itself (``r_hip``, ``l_hip`` trunk-relative, ``r_knee``, ``l_knee``,
    ``r_shoulder``, ``l_shoulder``, ``r_elbow``, ``l_elbow``), built from the markers by
    :mod:`jointbench.evaluation.data.markers` (Davis hip centres, chord-function knee and
    ankle, segment frames that are the identity in the T-posture; short gaps filled,
    longer ones NaN). The Plug-in-Gait angles stay in ``angles`` for checks (scoring uses
    a joint's rotations when it has them). The Vicon position file is then required.
    Checked against Plug-in-Gait on m02/m05/m06 of s01-s02 (``tests/test_readers_uiprmd``):
    the pelvis-relative hip flexion and the knee flexion from the markers correlate with
    Plug-in-Gait's at a median r of 1.000 per side-file.

What the Plug-in-Gait components mean (checked against the markers)
    The data README verifies only the first component (flexion). The second and third
    were checked here against the raw markers on all 10 repetitions of m01-m06 of s01
    and s02 (240 side-files): a pelvis frame from LASI/RASI/LPSI/RPSI, a hip centre by
    Bell's regression (30 % of the inter-ASIS width medial and inferior, 19 % posterior),
    the thigh axis from the hip centre to the knee marker, the shank from knee to ankle
    marker, decomposed with the same Z-X'-Y'' sequence as jointbench (left mirrored).

    * component 1 = flexion, positive thigh forward: r >= 0.998 against the markers in
      95 % of side-files (the exceptions are the marker-dropout files below);
    * component 2 = **adduction positive** (abduction negative), on both sides: the
      median correlation with the marker adduction is 0.98-1.00 for every movement,
      subject and side (0.92 for m04 s02 right, whose range is only 4-6 deg), with the
      same range of motion (m04 s01 e01 left: 33 deg by the markers, 36 deg by
      Plug-in-Gait). The two values below 0.86 (0.11, 0.22) are m03 s01/s02 e01 right,
      whose RTHI/RKNE markers drop out. The crude marker estimate reads 9-14 deg more abducted
      throughout because the knee marker is lateral;
    * component 3 = **internal rotation positive**, on both sides: with the knee flexed
      more than 30 deg (the knee plane then fixes the thigh's axial rotation), the
      rotation of the knee plane about the thigh correlates with it at r = 0.87-1.00 in
      every repetition where Plug-in-Gait's rotation range exceeds ~12 deg (m01, m04 s02,
      m05, m04 s01 right). Where its range is small (m02, m03, m06: 1-9 deg) the marker
      estimate's own error dominates and the correlation has either sign, so those
      files neither confirm nor contradict it;
    * knee component 1 = flexion, positive with the foot backward: median r = 1.00 (5th
      percentile 0.89: legs that hardly bend).

    So Plug-in-Gait's hip and knee triplets are jointbench's anatomical angles
    (CONVENTIONS.md: flexion, adduction +, internal rotation +, left mirrored, the
    intrinsic flexion / floating-axis / long-axis sequence) component by component. They
    are *not* the same joint: Plug-in-Gait's proximal segment is the pelvis defined by
    the ASIS/PSIS markers (typically tilted forward by 10-15 deg from upright) and
    its thigh frame comes from marker geometry, so expect constant offsets against a
    jointbench model of the same posture (remove them with the static frames). Knee
    components 2 and 3 and every other triplet remain unverified and are not read.

Metadata
    ``TrialMeta.exercise`` is the movement's name (``MOVEMENT_NAMES``); ``side`` is the
    limb doing the exercise: for the one-leg movements (m02, m03, m04, m06) the leg with
    the larger Plug-in-Gait hip-flexion range (the range of the Kinect thigh's
    inclination to the trunk instead when a Vicon hip angle is missing in more than 10 %
    of the frames, or the trial has no Vicon angles); for the arm movements (m07-m10)
    the arm whose elbow moves most in height (Kinect); ``"both"`` for the two-leg
    movements (m01 deep squat, m05 sit to stand). In this sample s01 does the hurdle
    step with the right leg and s02 with the left, as the README says; the rule gives
    one side per subject and movement except in two lunge repetitions, where both legs
    bend: m03 s01 e01 (the right thigh marker drops out; the Kinect thigh also moves
    more on the left) and m04 s02 e01 (hip ranges of 61 and 65 deg) read "left" against
    "right" for the rest.

Errors
    A missing file, a wrong column count, a non-numeric or infinite cell, or Kinect
    position and angle files of different lengths raise :class:`RecordingError` naming
    the file and the line (and column). ``read_uiprmd_trial(..., require_gold=False)``
    reads a trial without Vicon angles (gold None).
"""

from __future__ import annotations

import gzip
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from jointbench.evaluation.data import markers as marker_model
from jointbench.models import rotations
from jointbench.types.recordings import GoldStandard, RecordingError, SensorStream, Trial, TrialMeta
from jointbench.types.sensors import KINECT_V2, KINECT_V2_PARENTS

KINECT_RATE = 30.0
VICON_RATE = 100.0
N_KINECT_JOINTS = len(KINECT_V2.joints)  # 22
N_VICON_TRIPLETS = 39

#: Plug-in-Gait marker order of the Vicon position files.
VICON_MARKERS: tuple[str, ...] = tuple(
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAK LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO "
    "RUPA RELB RFRM RWRA RWRB RFIN LASI RASI LPSI RPSI LTHI LKNE LTIB LANK LHEE LTOE "
    "RTHI RKNE RTIB RANK RHEE RTOE".split()
)
#: Gold-standard kinds the reader offers (``read_uiprmd(..., gold=...)``).
GOLD_KINDS = ("plug-in-gait", "markers")
#: 0-based Plug-in-Gait angle triplets read as the gold standard (data README).
PIG_TRIPLETS: dict[str, int] = {"l_hip": 15, "r_hip": 16, "l_knee": 19, "r_knee": 20}

#: UI-PRMD's ten movements (Vakanski et al. 2018, Table 1).
MOVEMENT_NAMES: dict[int, str] = {
    1: "deep squat",
    2: "hurdle step",
    3: "inline lunge",
    4: "side lunge",
    5: "sit to stand",
    6: "standing active straight leg raise",
    7: "standing shoulder abduction",
    8: "standing shoulder extension",
    9: "standing shoulder internal-external rotation",
    10: "standing shoulder scaption",
}
_BILATERAL = frozenset({1, 5})
_ARM_MOVEMENTS = frozenset({7, 8, 9, 10})

_FOLDER = "Segmented Movements"
_NAME = re.compile(r"^m(\d+)_s(\d+)_e(\d+)_positions\.txt(\.gz)?$")


# --- public API -----------------------------------------------------------------


def read_uiprmd(
    root: str | Path,
    movements: Iterable[int | str] | None = None,
    subjects: Iterable[int | str] | None = None,
    repetitions: Iterable[int | str] | None = None,
    *,
    require_gold: bool = True,
    gold: str = "plug-in-gait",
) -> list[Trial]:
    """Read every UI-PRMD trial under ``root`` that matches the filters.

    Parameters
    ----------
    root : path
        The dataset folder (the one holding ``Segmented Movements``), or that folder.
    movements, subjects, repetitions : iterable of int or str, optional
        Numbers (``2``) or the dataset's spelling (``"m02"``, ``"s01"``, ``"e03"``).
        None means all found. A requested value that matches no file is an error.
    require_gold : bool
        If False, trials without Vicon angle files are read with ``gold=None``.
    gold : {"plug-in-gait", "markers"}
        The gold standard's kind (see the module docstring).

    Returns
    -------
    list of Trial
        Sorted by movement, subject, repetition.
    """
    folder = _resolve_root(root)
    wanted = {
        "movement": _id_set(movements, "m", "movements"),
        "subject": _id_set(subjects, "s", "subjects"),
        "repetition": _id_set(repetitions, "e", "repetitions"),
    }
    found: set[tuple[int, int, int]] = set()
    kinect_positions = folder / "Kinect" / "Positions"
    if not kinect_positions.is_dir():
        raise RecordingError(f"{folder}: no 'Kinect/Positions' folder (not a UI-PRMD copy?)")
    for path in kinect_positions.iterdir():
        match = _NAME.match(path.name)
        if match:
            found.add((int(match[1]), int(match[2]), int(match[3])))
    keys = sorted(
        key
        for key in found
        if all(w is None or k in w for w, k in zip(wanted.values(), key, strict=True))
    )
    for i, (what, values) in enumerate(wanted.items()):
        if values is None:
            continue
        missing = sorted(values - {key[i] for key in found})
        if missing:
            raise RecordingError(f"{kinect_positions}: no files for {what} {missing}")
    if not keys:
        raise RecordingError(f"{kinect_positions}: no UI-PRMD trial matches the filters")
    return [
        read_uiprmd_trial(folder, m, s, e, require_gold=require_gold, gold=gold) for m, s, e in keys
    ]


def read_uiprmd_trial(
    root: str | Path,
    movement: int | str,
    subject: int | str,
    repetition: int | str,
    *,
    require_gold: bool = True,
    gold: str = "plug-in-gait",
) -> Trial:
    """Read one UI-PRMD repetition: Kinect stream, Vicon gold standard, metadata.

    Parameters
    ----------
    root : path
        The dataset folder (holding ``Segmented Movements``) or that folder itself.
    movement, subject, repetition : int or str
        ``2`` or ``"m02"``; ``1`` or ``"s01"``; ``3`` or ``"e03"``.
    require_gold : bool
        If False, a missing Vicon angle file gives ``gold=None`` instead of an error.
    gold : {"plug-in-gait", "markers"}
        ``"markers"``: also the model's joint rotations from the markers (hips, knees,
        shoulders, elbows), which scoring then uses; the Vicon position file is required.

    Returns
    -------
    Trial
        ``sensor``: positions (T, 22, 3) m, orientations (T, 22, 3, 3), 30 Hz;
        ``gold``: angles of ``l_hip``, ``r_hip``, ``l_knee``, ``r_knee`` (Tg, 3) rad and
        the 39 markers (Tg, 3) m when the Vicon position file exists, 100 Hz.
    """
    if gold not in GOLD_KINDS:
        raise RecordingError(f"unknown UI-PRMD gold standard {gold!r}; known: {GOLD_KINDS}")
    folder = _resolve_root(root)
    m = _parse_id(movement, "m", "movement")
    s = _parse_id(subject, "s", "subject")
    e = _parse_id(repetition, "e", "repetition")
    stem = f"m{m:02d}_s{s:02d}_e{e:02d}"

    pos_path = _find(folder, "Kinect", "Positions", stem, required=True)
    ang_path = _find(folder, "Kinect", "Angles", stem, required=True)
    offsets = _read_table(pos_path, 3 * N_KINECT_JOINTS)
    euler = _read_table(ang_path, 3 * N_KINECT_JOINTS)
    if len(offsets) != len(euler):
        raise RecordingError(
            f"{pos_path} has {len(offsets)} frames but {ang_path} has {len(euler)}"
        )
    n = len(offsets)
    positions, orientations = kinect_forward_kinematics(
        offsets.reshape(n, N_KINECT_JOINTS, 3) / 100.0,
        np.deg2rad(euler.reshape(n, N_KINECT_JOINTS, 3)),
    )
    tracked = np.all(np.isfinite(positions), axis=-1)
    positions[~tracked] = np.nan
    sensor = SensorStream(
        time=np.arange(n) / KINECT_RATE,
        positions=positions,
        tracked=tracked,
        orientations=orientations,
        layout=KINECT_V2,
    )

    gold_standard = None
    vicon_angles = _find(folder, "Vicon", "Angles", stem, required=require_gold)
    if vicon_angles is not None:
        vicon_positions = _find(folder, "Vicon", "Positions", stem, gold == "markers")
        gold_standard = _read_vicon(vicon_angles, vicon_positions, with_rotations=gold == "markers")

    meta = TrialMeta(
        subject=f"s{s:02d}",
        exercise=MOVEMENT_NAMES.get(m, f"m{m:02d}"),
        repetition=e,
        side=_exercise_side(m, sensor, gold_standard),
        source=str(pos_path),
    )
    return Trial(id=f"uiprmd-{stem}", sensor=sensor, gold=gold_standard, meta=meta)


def kinect_forward_kinematics(
    offsets: np.ndarray, euler: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and global rotations of UI-PRMD's hierarchical Kinect data.

    Parameters
    ----------
    offsets : array, shape (T, 22, 3)
        Joint 0's position and every other joint's offset from its parent in the
        parent's frame, metres (``KINECT_V2.joints`` order).
    euler : array, shape (T, 22, 3)
        Per-joint Euler angles (x, y, z columns of the files) relative to the parent,
        radians.

    Returns
    -------
    positions : array, shape (T, 22, 3)
        Metres, the rebuilt Kinect frame (+x subject's left, y up).
    rotations : array, shape (T, 22, 3, 3)
        Global joint rotations ``R_j``.
    """
    t = offsets.shape[0]
    # Rz(z) Rx(x) Ry(y) is the intrinsic Z-X'-Y'' sequence that from_anatomical builds
    # (right side: no mirroring); its angle order is (z, x, y).
    local = rotations.from_anatomical(euler[..., [2, 0, 1]], "right")
    glob = np.empty((t, N_KINECT_JOINTS, 3, 3))
    pos = np.empty((t, N_KINECT_JOINTS, 3))
    for j, parent in enumerate(KINECT_V2_PARENTS):
        if parent < 0:
            glob[:, j] = local[:, j]
            pos[:, j] = offsets[:, j]
        else:
            glob[:, j] = glob[:, parent] @ local[:, j]
            pos[:, j] = pos[:, parent] + np.einsum("tij,tj->ti", glob[:, parent], offsets[:, j])
    return pos, glob


# --- files ----------------------------------------------------------------------


def _resolve_root(root: str | Path) -> Path:
    root = Path(root)
    if (root / _FOLDER).is_dir():
        return root / _FOLDER
    if root.name == _FOLDER and root.is_dir():
        return root
    if not root.exists():
        raise RecordingError(f"{root}: no such UI-PRMD folder")
    raise RecordingError(f"{root}: no '{_FOLDER}' folder inside (not a UI-PRMD copy?)")


def _find(folder: Path, system: str, kind: str, stem: str, required: bool) -> Path | None:
    base = folder / system / kind / f"{stem}_{kind.lower()}.txt"
    for candidate in (base, base.with_name(base.name + ".gz")):
        if candidate.is_file():
            return candidate
    if required:
        raise RecordingError(f"{base}[.gz]: no such file")
    return None


def _read_text(path: Path) -> str:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="ascii") as f:
                return f.read()
        return path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, EOFError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot be read as text ({err})") from None


def _read_table(path: Path, n_cols: int) -> np.ndarray:
    """A comma-separated numeric table without header, shape (rows, n_cols)."""
    rows = []
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        if not line.strip():
            continue  # a blank (usually trailing) line carries no frame
        cells = line.split(",")
        if len(cells) != n_cols:
            raise RecordingError(f"{path}, line {lineno}: {len(cells)} columns, expected {n_cols}")
        try:
            values = np.array(cells, dtype=float)
        except ValueError:
            values = None
        if values is None or np.any(np.isinf(values)):
            col = next(i for i, c in enumerate(cells) if not _is_number(c))
            raise RecordingError(
                f"{path}, line {lineno}, column {col + 1}: {cells[col].strip()!r} is not a "
                "finite number"
            ) from None
        rows.append(values)
    if not rows:
        raise RecordingError(f"{path}: no data rows")
    return np.stack(rows)


def _is_number(cell: str) -> bool:
    try:
        return not np.isinf(float(cell))
    except ValueError:
        return False


def _read_vicon(
    angles_path: Path, positions_path: Path | None, with_rotations: bool = False
) -> GoldStandard:
    table = _read_table(angles_path, 3 * N_VICON_TRIPLETS)
    n = len(table)
    triplets = table.reshape(n, N_VICON_TRIPLETS, 3)
    angles = {}
    for joint, k in PIG_TRIPLETS.items():
        a = np.deg2rad(triplets[:, k])
        # Plug-in-Gait writes exactly (0, 0, 0) for frames it could not compute.
        a[np.all(triplets[:, k] == 0.0, axis=-1)] = np.nan
        angles[joint] = a
    markers = {}
    if positions_path is not None:
        pos = _read_table(positions_path, 3 * len(VICON_MARKERS))
        if len(pos) != n:
            raise RecordingError(
                f"{positions_path} has {len(pos)} frames but {angles_path} has {n}"
            )
        pos = pos.reshape(n, len(VICON_MARKERS), 3) / 1000.0
        pos[np.all(pos == 0.0, axis=-1)] = np.nan  # (0, 0, 0) is a dropout
        markers = {name: pos[:, i] for i, name in enumerate(VICON_MARKERS)}
    joint_rotations = {}
    if with_rotations:
        kin = marker_model.marker_kinematics(markers)
        joint_rotations = {j: kin.rotations[j] for j in marker_model.GOLD_JOINTS}
    return GoldStandard(
        time=np.arange(n) / VICON_RATE,
        rotations=joint_rotations,
        angles=angles,
        convention="plug-in-gait",
        markers=markers,
    )


# --- identifiers and metadata ----------------------------------------------------


def _parse_id(value: int | str, prefix: str, what: str) -> int:
    if isinstance(value, bool):
        raise RecordingError(f"{what} must be a number or '{prefix}NN', got {value!r}")
    if isinstance(value, int | np.integer):
        number = int(value)
    elif isinstance(value, str):
        text = value.strip().lower()
        text = text[1:] if text.startswith(prefix) else text
        if not text.isdigit():
            raise RecordingError(f"{what} must be a number or '{prefix}NN', got {value!r}")
        number = int(text)
    else:
        raise RecordingError(f"{what} must be a number or '{prefix}NN', got {value!r}")
    if number < 1:
        raise RecordingError(f"{what} numbers start at 1, got {value!r}")
    return number


def _id_set(values: Iterable[int | str] | None, prefix: str, what: str) -> set[int] | None:
    if values is None:
        return None
    if isinstance(values, str | int):
        values = [values]
    return {_parse_id(v, prefix, what) for v in values}


def _exercise_side(movement: int, sensor: SensorStream, gold: GoldStandard | None) -> str:
    if movement in _BILATERAL:
        return "both"
    if movement in _ARM_MOVEMENTS:
        # Height of each elbow relative to its shoulder: the exercising arm moves it most.
        p = sensor.positions
        ranges = {
            side: np.nanmax(h) - np.nanmin(h)
            for side in ("l", "r")
            for h in [
                p[:, KINECT_V2.index(side.upper() + "Forearm"), 1]
                - p[:, KINECT_V2.index(side.upper() + "UpperArm"), 1]
            ]
        }
        return "right" if ranges["r"] >= ranges["l"] else "left"
    flexion = None if gold is None else [gold.angles[j][:, 0] for j in ("r_hip", "l_hip")]
    # Vicon when both hips are there almost throughout (a dropout shrinks the range).
    if flexion is not None and all(np.mean(np.isnan(f)) < 0.1 for f in flexion):
        r, ell = (_finite_range(f) for f in flexion)
    else:
        r, ell = (_thigh_inclination_range(sensor, side) for side in ("R", "L"))
    return "right" if r >= ell else "left"


def _finite_range(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.ptp(x)) if len(x) else 0.0


def _thigh_inclination_range(sensor: SensorStream, side: str) -> float:
    p = sensor.positions
    thigh = p[:, KINECT_V2.index(side + "LowerLeg")] - p[:, KINECT_V2.index(side + "UpperLeg")]
    trunk = p[:, KINECT_V2.index("Spine")] - p[:, KINECT_V2.index("Waist")]
    cos = np.sum(thigh * -trunk, axis=-1) / (
        np.linalg.norm(thigh, axis=-1) * np.linalg.norm(trunk, axis=-1)
    )
    return _finite_range(np.arccos(np.clip(cos, -1.0, 1.0)))
