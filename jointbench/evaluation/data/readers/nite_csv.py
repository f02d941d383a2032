"""Plain-text CSV formats for a NITE sensor stream and for a gold standard.

Two formats, specified in ``docs/formats.md`` (read that first; this docstring is the
short version), each with a reader and a writer that round-trip:

``jointbench-nite-stream 1``
    One row per frame: ``time_s``, then per NITE joint (``types.sensors.NITE``)
    ``<JOINT>_x_mm, _y_mm, _z_mm, _pos_conf`` and optionally the orientation
    ``<JOINT>_r11 ... _r33, _ori_conf`` (row-major 3x3, the joint's axes as columns in
    the sensor frame). Missing value: an empty cell or ``nan``. A position whose
    confidence is below ``min_confidence`` (default 0.5) is untracked (NaN, tracked
    False); likewise an orientation.

``jointbench-gold 1``
    One row per sample: ``time_s``, then ``<joint>_<component>_deg`` anatomical angles
    (joint in ``skeleton.JOINT_NAMES``, component flexion / abduction / rotation) and/or
    ``<joint>_rx_deg, _ry_deg, _rz_deg`` rotation vectors of the joint's relative
    rotation (body axes). A ``# convention: <name>`` comment line names the angle
    convention (``recordings.GOLD_CONVENTIONS``; default ``jointbench``).

Every problem with a file raises :class:`~jointbench.types.recordings.RecordingError` with
the file and the line or column: a missing file, a wrong column count, a non-numeric
cell, non-increasing timestamps, an unknown joint or column name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_NAMES
from jointbench.types.recordings import GOLD_CONVENTIONS, GoldStandard, RecordingError, SensorStream
from jointbench.types.sensors import NITE

STREAM_FORMAT = "jointbench-nite-stream 1"
GOLD_FORMAT = "jointbench-gold 1"
TIME_COLUMN = "time_s"
POSITION_FIELDS = ("x_mm", "y_mm", "z_mm", "pos_conf")
ORIENTATION_FIELDS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)) + ("ori_conf",)
ANGLE_COMPONENTS = ("flexion", "abduction", "rotation")
ROTVEC_FIELDS = ("rx_deg", "ry_deg", "rz_deg")
#: Largest deviation from orthonormality (max |R^T R - I|) accepted in an orientation
#: cell group: loggers print a few decimals; anything worse is not a rotation.
ORTHONORMAL_TOLERANCE = 1e-2


# --- the sensor stream ------------------------------------------------------------


def read_nite_csv(
    path: str | Path, *, min_confidence: float = 0.5, checks: bool = True
) -> SensorStream:
    """Read a ``jointbench-nite-stream 1`` file.

    Parameters
    ----------
    path : path
    min_confidence : float
        Positions (orientations) with a confidence below this are untracked (NaN).
        NITE reports 0 (lost), 0.5 (uncertain) and 1 (tracked).
    checks : bool
        Run the sanity checks of :mod:`jointbench.evaluation.data.sanity` (frame rate,
        segment lengths, a mirrored or left/right-swapped camera-space stream).

    Returns
    -------
    SensorStream
        Layout ``NITE``; positions (T, 15, 3) in metres, sensor frame; orientations
        (T, 15, 3, 3) or None when the file has no orientation columns.
    """
    path = Path(path)
    table = read_csv_table(path)
    columns = _index_columns(path, table.header, _stream_columns())
    missing = [
        f"{joint}_{f}"
        for joint in NITE.joints
        for f in POSITION_FIELDS
        if (joint, f) not in columns
    ]
    if missing:
        raise RecordingError(f"{path}: missing column(s) {short_list(missing)}")
    with_orient = [j for j in NITE.joints if any((j, f) in columns for f in ORIENTATION_FIELDS)]
    if with_orient:
        missing = [
            f"{joint}_{f}"
            for joint in NITE.joints
            for f in ORIENTATION_FIELDS
            if (joint, f) not in columns
        ]
        if missing:
            raise RecordingError(
                f"{path}: orientation columns must be given for every joint or none; "
                f"missing {short_list(missing)}"
            )
    data = table.values
    time = check_time(path, table, data[:, columns[(TIME_COLUMN, "")]])
    n, nj = len(time), len(NITE.joints)

    def col(joint: str, field: str) -> np.ndarray:
        return data[:, columns[(joint, field)]]

    positions = np.full((n, nj, 3), np.nan)
    tracked = np.zeros((n, nj), bool)
    orientations = np.full((n, nj, 3, 3), np.nan) if with_orient else None
    for j, joint in enumerate(NITE.joints):
        xyz = np.stack([col(joint, f) for f in POSITION_FIELDS[:3]], axis=-1) / 1000.0
        conf = np.nan_to_num(col(joint, "pos_conf"), nan=0.0)
        ok = (conf >= min_confidence) & np.all(np.isfinite(xyz), axis=-1)
        positions[ok, j] = xyz[ok]
        tracked[:, j] = ok
        if orientations is None:
            continue
        mats = np.stack([col(joint, f) for f in ORIENTATION_FIELDS[:9]], axis=-1)
        mats = mats.reshape(n, 3, 3)
        ori_conf = np.nan_to_num(col(joint, "ori_conf"), nan=0.0)
        ok = (ori_conf >= min_confidence) & np.all(np.isfinite(mats), axis=(-2, -1))
        if np.any(ok):
            _check_rotations(path, table, joint, mats, ok)
            # Project onto SO(3): printed matrices are orthonormal only to a few decimals.
            orientations[ok, j] = rotations.exp(rotations.log(mats[ok]))
    stream = SensorStream(
        time=time, positions=positions, tracked=tracked, orientations=orientations, layout=NITE
    )
    if checks:
        sanity.check_stream(stream, str(path), camera_space=True)
    return stream


def write_nite_csv(path: str | Path, stream: SensorStream) -> None:
    """Write a NITE-layout stream as ``jointbench-nite-stream 1``.

    Untracked positions are written as empty cells with confidence 0; NaN orientations
    likewise. Orientation columns are written only when the stream has orientations.
    """
    if stream.layout.joints != NITE.joints:
        raise RecordingError(
            f"{path}: the NITE CSV format holds the NITE layout's 15 joints, "
            f"not layout {stream.layout.name!r}"
        )
    header = [TIME_COLUMN]
    for joint in NITE.joints:
        header += [f"{joint}_{f}" for f in POSITION_FIELDS]
        if stream.orientations is not None:
            header += [f"{joint}_{f}" for f in ORIENTATION_FIELDS]
    lines = [
        f"# {STREAM_FORMAT}",
        "# positions in mm, sensor frame; orientations row-major, columns = joint axes",
        ",".join(header),
    ]
    for i, t in enumerate(stream.time):
        cells = [f"{t:.9f}"]
        for j in range(len(NITE.joints)):
            p = stream.positions[i, j]
            ok = bool(stream.tracked[i, j]) and bool(np.all(np.isfinite(p)))
            cells += [_num(v * 1000.0, ".6f") if ok else "" for v in p]
            cells.append("1" if ok else "0")
            if stream.orientations is not None:
                r = stream.orientations[i, j]
                ok = bool(np.all(np.isfinite(r)))
                cells += [_num(v, ".12f") if ok else "" for v in r.reshape(9)]
                cells.append("1" if ok else "0")
        lines.append(",".join(cells))
    _write(path, lines)


# --- the gold standard ------------------------------------------------------------


def read_gold_csv(path: str | Path) -> GoldStandard:
    """Read a ``jointbench-gold 1`` file.

    Returns
    -------
    GoldStandard
        ``angles`` (Tg, 3) radians for every joint with an angle column (components not
        in the file are NaN); ``rotations`` (Tg, 3, 3) for every joint with rotation
        vector columns; ``convention`` from the ``# convention:`` line.
    """
    path = Path(path)
    table = read_csv_table(path)
    convention = table.meta.get("convention", "jointbench")
    if convention not in GOLD_CONVENTIONS:
        raise RecordingError(
            f"{path}, line {table.meta_lines.get('convention')}: unknown convention "
            f"{convention!r}; known: {', '.join(GOLD_CONVENTIONS)}"
        )
    columns = _index_columns(path, table.header, _gold_columns())
    time = check_time(path, table, table.values[:, columns[(TIME_COLUMN, "")]])
    sanity.check_frame_rate(time, str(path), "gold")
    n = len(time)
    angles, rots = {}, {}
    for joint in JOINT_NAMES:
        comps = [columns.get((joint, f"{c}_deg")) for c in ANGLE_COMPONENTS]
        if any(c is not None for c in comps):
            a = np.full((n, 3), np.nan)
            for k, c in enumerate(comps):
                if c is not None:
                    a[:, k] = np.deg2rad(table.values[:, c])
            angles[joint] = a
        vec = [columns.get((joint, f)) for f in ROTVEC_FIELDS]
        if any(c is not None for c in vec):
            if any(c is None for c in vec):
                got = [
                    f"{joint}_{f}" for f, c in zip(ROTVEC_FIELDS, vec, strict=True) if c is not None
                ]
                raise RecordingError(
                    f"{path}: rotation vector of {joint} needs all of "
                    f"{', '.join(f'{joint}_{f}' for f in ROTVEC_FIELDS)}; got {got}"
                )
            v = np.deg2rad(table.values[:, vec])
            m = np.full((n, 3, 3), np.nan)
            ok = np.all(np.isfinite(v), axis=-1)
            m[ok] = rotations.exp(v[ok])
            rots[joint] = m
    return GoldStandard(time=time, rotations=rots, angles=angles, convention=convention)


def write_gold_csv(path: str | Path, gold: GoldStandard) -> None:
    """Write a gold standard as ``jointbench-gold 1`` (angles and rotation vectors).

    Markers are not part of the format and are not written. NaN becomes an empty cell.
    """
    for joint in (*gold.angles, *gold.rotations):
        if joint not in JOINT_NAMES:
            raise RecordingError(
                f"{path}: joint {joint!r} cannot be written; known: {', '.join(JOINT_NAMES)}"
            )
    header, blocks = [TIME_COLUMN], [np.asarray(gold.time, float)[:, None]]
    for joint in JOINT_NAMES:
        if joint in gold.angles:
            header += [f"{joint}_{c}_deg" for c in ANGLE_COMPONENTS]
            blocks.append(np.rad2deg(gold.angles[joint]))
    for joint in JOINT_NAMES:
        if joint in gold.rotations:
            m = gold.rotations[joint]
            ok = np.all(np.isfinite(m), axis=(-2, -1))
            v = np.full((len(m), 3), np.nan)
            v[ok] = rotations.log(m[ok])
            header += [f"{joint}_{f}" for f in ROTVEC_FIELDS]
            blocks.append(np.rad2deg(v))
    values = np.concatenate(blocks, axis=1)
    lines = [
        f"# {GOLD_FORMAT}",
        f"# convention: {gold.convention}",
        ",".join(header),
    ]
    for row in values:
        lines.append(",".join([f"{row[0]:.9f}", *(_num(v, ".10f") for v in row[1:])]))
    _write(path, lines)


# --- shared parsing ---------------------------------------------------------------


class CsvTable:
    """A parsed CSV: header, numeric values (NaN for missing), line numbers, metadata."""

    def __init__(
        self,
        header: list[str],
        values: np.ndarray,
        line_numbers: list[int],
        meta: dict[str, str],
        meta_lines: dict[str, int],
    ) -> None:
        self.header = header
        self.values = values
        self.line_numbers = line_numbers
        self.meta = meta
        self.meta_lines = meta_lines


def read_csv_table(path: Path) -> CsvTable:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot be read as text ({err})") from None
    header: list[str] | None = None
    meta: dict[str, str] = {}
    meta_lines: dict[str, int] = {}
    rows: list[np.ndarray] = []
    line_numbers: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip().isidentifier():
                meta[key.strip().lower()] = value.strip()
                meta_lines[key.strip().lower()] = lineno
            continue
        cells = [c.strip() for c in line.split(",")]
        if header is None:
            if _all_numbers(cells):
                # A header-less file: taking its first row for names would blame line 2.
                raise RecordingError(
                    f"{path}, line {lineno}: expected the header line (column names such as "
                    f"{TIME_COLUMN}, ...), found a row of numbers; add the header "
                    "(docs/formats.md)"
                )
            header = cells
            continue
        if len(cells) != len(header):
            raise RecordingError(
                f"{path}, line {lineno}: {len(cells)} columns, the header has {len(header)}"
            )
        rows.append(_parse_row(path, lineno, cells, header))
        line_numbers.append(lineno)
    if header is None:
        raise RecordingError(f"{path}: no header line")
    if not rows:
        raise RecordingError(f"{path}: no data rows after the header")
    return CsvTable(header, np.stack(rows), line_numbers, meta, meta_lines)


def _all_numbers(cells: list[str]) -> bool:
    """Whether every non-empty cell parses as a number (and at least one is non-empty)."""
    filled = [c for c in cells if c]
    if not filled:
        return False
    try:
        [float(c) for c in filled]
    except ValueError:
        return False
    return True


def _parse_row(path: Path, lineno: int, cells: list[str], header: list[str]) -> np.ndarray:
    try:
        values = np.array([c if c else "nan" for c in cells], dtype=float)
    except ValueError:
        values = None
    if values is not None and not np.any(np.isinf(values)):
        return values
    for k, c in enumerate(cells):
        try:
            bad = np.isinf(float(c)) if c else False
        except ValueError:
            bad = True
        if bad:
            raise RecordingError(
                f"{path}, line {lineno}, column {k + 1} ({header[k]}): {c!r} is not a number"
                " (missing values are empty cells or nan)"
            )
    raise AssertionError("unreachable")  # pragma: no cover


def _stream_columns() -> dict[str, tuple[str, str]]:
    known = {TIME_COLUMN: (TIME_COLUMN, "")}
    for joint in NITE.joints:
        for f in POSITION_FIELDS + ORIENTATION_FIELDS:
            known[f"{joint}_{f}"] = (joint, f)
    return known


def _gold_columns() -> dict[str, tuple[str, str]]:
    known = {TIME_COLUMN: (TIME_COLUMN, "")}
    for joint in JOINT_NAMES:
        for c in ANGLE_COMPONENTS:
            known[f"{joint}_{c}_deg"] = (joint, f"{c}_deg")
        for f in ROTVEC_FIELDS:
            known[f"{joint}_{f}"] = (joint, f)
    return known


def _index_columns(
    path: Path, header: list[str], known: dict[str, tuple[str, str]]
) -> dict[tuple[str, str], int]:
    """Map (joint, field) to column index; unknown or duplicate names are errors."""
    joints = sorted({j for j, _ in known.values() if j != TIME_COLUMN})
    out: dict[tuple[str, str], int] = {}
    for k, name in enumerate(header):
        key = known.get(name)
        if key is None:
            by_length = sorted(joints, key=len, reverse=True)  # longest name wins a prefix tie
            joint = next((j for j in by_length if name.startswith(j + "_")), None)
            if joint is None:
                raise RecordingError(
                    f"{path}, header column {k + 1}: unknown joint in {name!r}; "
                    f"known joints: {', '.join(joints)}"
                )
            fields = sorted(f for j, f in known.values() if j == joint)
            raise RecordingError(
                f"{path}, header column {k + 1}: unknown field in {name!r}; "
                f"{joint} has {', '.join(fields)}"
            )
        if key in out:
            raise RecordingError(f"{path}, header column {k + 1}: duplicate column {name!r}")
        out[key] = k
    if (TIME_COLUMN, "") not in out:
        raise RecordingError(f"{path}: no {TIME_COLUMN!r} column in the header")
    return out


def check_time(path: Path, table: CsvTable, time: np.ndarray) -> np.ndarray:
    bad = np.flatnonzero(~np.isfinite(time))
    if len(bad):
        raise RecordingError(f"{path}, line {table.line_numbers[bad[0]]}: time is missing")
    steps = np.flatnonzero(np.diff(time) <= 0)
    if len(steps):
        i = steps[0] + 1
        raise RecordingError(
            f"{path}, line {table.line_numbers[i]}: time {float(time[i]):g} s does not "
            f"increase (previous row {float(time[i - 1]):g} s)"
        )
    return np.array(time, dtype=float)


def _check_rotations(
    path: Path, table: CsvTable, joint: str, mats: np.ndarray, ok: np.ndarray
) -> None:
    rows = np.flatnonzero(ok)
    used = mats[rows]
    gram = np.swapaxes(used, -1, -2) @ used
    dev = np.max(np.abs(gram - np.eye(3)), axis=(-2, -1))
    det = np.linalg.det(used)
    bad = np.flatnonzero((dev > ORTHONORMAL_TOLERANCE) | (det <= 0))
    if len(bad):
        k = bad[0]
        raise RecordingError(
            f"{path}, line {table.line_numbers[rows[k]]}: orientation of {joint} is not a "
            f"rotation matrix (max |R^T R - I| = {dev[k]:.3g}, det = {det[k]:.3g})"
        )


def _num(value: float, spec: str) -> str:
    return format(float(value), spec) if np.isfinite(value) else ""


def short_list(names: list[str], limit: int = 6) -> str:
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def _write(path: str | Path, lines: list[str]) -> None:
    try:
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as err:
        raise RecordingError(f"{path}: cannot be written ({err})") from None
