"""The per-frame table's file: one writer, one reader, whichever of three formats it is in.

A study writes its per-frame long form (:func:`.results.frames_table`) in the format of
``output.frames_format``:

``csv`` (default)
    ``frames.csv``: plain CSV, every float at full precision (the shortest repr that
    reads back to the same double), as every other table of the folder.
``csv.gz``
    ``frames.csv.gz``: the same CSV bytes, gzip-compressed (standard library only). The
    gzip header carries no time stamp or file name, so two runs write the same bytes.
``parquet``
    ``frames.parquet``: columnar, zstd-compressed, through pyarrow (the optional extra
    ``pip install 'jointbench[parquet]'``). Floats are stored as float64 (NaN as NaN, not
    as a null), integers as int64, booleans as bool, every other column as text.

Whatever the format, :func:`read_frames` returns the same :class:`~jointbench.evaluation.
tables.Table`: the same columns in the same order, dtypes, values and NaN positions. For
that, a Parquet text column not named in ``text`` is typed from its text exactly as the
CSV reader types a column (:func:`~jointbench.evaluation.tables.parse_column`). The
module knows no column by name, so a column added to the table needs no change here.

A folder holds one per-frame file: :func:`write_frames` removes the other formats' files
once the new one is in place, so a study resumed with another ``frames_format`` ends with
its tables in the new format only (the units hold the results; the tables are rewritten
from them). :func:`find_frames` says which file a folder has, and refuses a folder with
several rather than guess.
"""

from __future__ import annotations

import contextlib
import csv
import gzip
import importlib
import io
import os
from pathlib import Path
from types import ModuleType
from typing import NamedTuple

import numpy as np

from jointbench.evaluation.tables import Table, format_column, parse_column
from jointbench.types.errors import ReportError

#: Format of ``output.frames_format`` -> the file it writes in the output folder.
FRAMES_FILES: dict[str, str] = {
    "csv": "frames.csv",
    "csv.gz": "frames.csv.gz",
    "parquet": "frames.parquet",
}
#: The formats, the default first.
FRAMES_FORMATS: tuple[str, ...] = tuple(FRAMES_FILES)
DEFAULT_FORMAT = FRAMES_FORMATS[0]
#: The temporary files :func:`write_frames` writes before renaming (a study's outputs too).
TEMP_FILES: tuple[str, ...] = tuple(f"{name}.tmp" for name in FRAMES_FILES.values())
#: What to install for ``parquet``.
PARQUET_INSTALL = "pip install 'jointbench[parquet]'"
#: zstd level of the Parquet file: level 3 (zstd's default) compresses a study's frames
#: about as well as gzip -9 at a fraction of the time.
PARQUET_COMPRESSION = "zstd"
#: gzip level of ``frames.csv.gz``: 6 (gzip's default) is within a few per cent of 9 in
#: size and several times faster on these tables.
GZIP_LEVEL = 6


class FramesFileError(ReportError):
    """A per-frame file cannot be read (truncated, not that format, its reader missing)."""


class FramesFileInfo(NamedTuple):
    """What the completeness check of an output folder needs from a per-frame file."""

    columns: list[str]  # in file order
    rows: int  # data rows (records after the header)
    size: int  # bytes on disk


# --- formats ----------------------------------------------------------------------------


def frames_format(name: str) -> str | None:
    """The format of a per-frame file name (``"frames.csv.gz"`` -> ``"csv.gz"``), else None."""
    for fmt, file in FRAMES_FILES.items():
        if name == file:
            return fmt
    return None


def parquet_available() -> bool:
    """Whether pyarrow (the ``parquet`` extra) can be imported here."""
    try:
        _pyarrow()
    except ImportError:
        return False
    return True


def _pyarrow() -> tuple[ModuleType, ModuleType]:
    """``pyarrow`` and ``pyarrow.parquet``, imported on first use (an optional extra)."""
    pa = importlib.import_module("pyarrow")
    pq = importlib.import_module("pyarrow.parquet")
    return pa, pq


def _require_pyarrow(path: Path) -> tuple[ModuleType, ModuleType]:
    try:
        return _pyarrow()
    except ImportError:
        raise FramesFileError(
            f"{path}: reading or writing Parquet needs pyarrow: {PARQUET_INSTALL}"
        ) from None


# --- where -----------------------------------------------------------------------------


def find_frames(out_dir: str | Path) -> Path | None:
    """The per-frame file of an output folder, None when it has none.

    Raises
    ------
    FramesFileError
        The folder holds more than one (say, a copy, or a study interrupted while it
        replaced one format by another): which to read is not guessed.
    """
    out_dir = Path(out_dir)
    found = [out_dir / f for f in FRAMES_FILES.values() if (out_dir / f).is_file()]
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise FramesFileError(
            f"{out_dir}: holds several per-frame files ({names}); remove the stale one(s), "
            f"or re-run the study with --resume to write one in output.frames_format"
        )
    return found[0] if found else None


# --- writing ----------------------------------------------------------------------------


def write_frames(table: Table, out_dir: str | Path, fmt: str = DEFAULT_FORMAT) -> Path:
    """Write the per-frame table in ``fmt``, atomically, and remove other formats' files.

    Parameters
    ----------
    table : Table
        Any columns: float (NaN for missing), int, bool and text (object) columns.
    out_dir : path
        The output folder.
    fmt : {"csv", "csv.gz", "parquet"}

    Returns
    -------
    Path
        The file written (``out_dir / FRAMES_FILES[fmt]``).

    Raises
    ------
    ValueError
        An unknown format.
    FramesFileError
        ``parquet`` without pyarrow.
    """
    if fmt not in FRAMES_FILES:
        raise ValueError(f"unknown frames format {fmt!r}; allowed: {', '.join(FRAMES_FORMATS)}")
    out_dir = Path(out_dir)
    path = out_dir / FRAMES_FILES[fmt]
    tmp = path.with_name(path.name + ".tmp")
    if fmt == "csv":
        # Full precision (shortest round-trip repr): six digits shift a recomputed test.
        table.to_csv(path, float_format="")
    elif fmt == "csv.gz":
        with tmp.open("wb") as raw:
            # mtime=0 and no file name in the header: the same table gives the same bytes.
            with gzip.GzipFile(
                filename="", mode="wb", fileobj=raw, compresslevel=GZIP_LEVEL, mtime=0
            ) as gz:
                with io.TextIOWrapper(gz, encoding="utf-8", newline="") as text:
                    table.write_csv(text, float_format="")
        os.replace(tmp, path)
    else:
        _write_parquet(table, tmp)
        os.replace(tmp, path)
    for other in FRAMES_FILES.values():
        if other != path.name:
            with contextlib.suppress(FileNotFoundError):
                (out_dir / other).unlink()
    return path


def _write_parquet(table: Table, path: Path) -> None:
    pa, pq = _require_pyarrow(path)
    arrays = []
    for name in table.columns:
        col = table[name]
        kind = col.dtype.kind
        if kind == "f":
            # NaN stays a float NaN (not a null): it reads back as the CSV's empty cell does.
            arrays.append(pa.array(col.astype(np.float64, copy=False), type=pa.float64()))
        elif kind in "iu":
            arrays.append(pa.array(col.astype(np.int64, copy=False), type=pa.int64()))
        elif kind == "b":
            arrays.append(pa.array(col, type=pa.bool_()))
        else:
            # What the CSV writes for such a cell (str), so both read back alike.
            arrays.append(pa.array([str(v) for v in col.tolist()], type=pa.string()))
    pq.write_table(
        pa.Table.from_arrays(arrays, names=table.columns),
        path,
        compression=PARQUET_COMPRESSION,
    )


# --- reading ----------------------------------------------------------------------------


def read_frames(path: str | Path, text: tuple[str, ...] | list[str] = ()) -> Table:
    """Read a per-frame file, whichever its format (told by its name).

    Parameters
    ----------
    path : path
        ``frames.csv``, ``frames.csv.gz`` or ``frames.parquet`` (:data:`FRAMES_FILES`).
    text : sequence of str
        Columns that stay text (as :meth:`Table.read_csv`); the others are typed.

    Returns
    -------
    Table
        The same table from any of the three formats.

    Raises
    ------
    FramesFileError
        Not a per-frame file name, truncated, not in its format, pyarrow missing for
        Parquet; or a malformed CSV line.
    """
    path = Path(path)
    fmt = frames_format(path.name)
    try:
        if fmt == "csv":
            return Table.read_csv(path, text=text)
        if fmt == "csv.gz":
            return Table.read_csv(path, text=text, compression="gzip")
        if fmt == "parquet":
            return _read_parquet(path, tuple(text))
    except (EOFError, gzip.BadGzipFile, UnicodeDecodeError) as e:
        raise FramesFileError(f"{path}: truncated or not a gzip CSV file ({e})") from None
    except FramesFileError:
        raise
    except ValueError as e:  # a malformed CSV line; pyarrow's ArrowInvalid is one too
        raise FramesFileError(str(e) if fmt != "parquet" else f"{path}: {e}") from None
    except OSError as e:
        raise FramesFileError(f"{path}: cannot be read ({e})") from None
    raise FramesFileError(
        f"{path}: not a per-frame file name (expected one of {', '.join(FRAMES_FILES.values())})"
    )


def _read_parquet(path: Path, text: tuple[str, ...]) -> Table:
    pa, pq = _require_pyarrow(path)
    try:
        data = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise FramesFileError(f"{path}: truncated or not a Parquet file ({e})") from None
    columns = {}
    for name, chunked in zip(data.column_names, data.columns, strict=True):
        columns[name] = _column(pa, chunked, name in text, data.num_rows)
    return Table(columns)


def _column(pa: ModuleType, chunked, is_text: bool, n: int) -> np.ndarray:
    """A Parquet column as the CSV reader would type the same cells."""
    kind = chunked.type
    if pa.types.is_dictionary(kind):
        chunked = chunked.cast(kind.value_type)
        kind = chunked.type
    if n == 0:  # no cells: typed as the CSV reader types an empty column
        return np.array([], dtype=object) if is_text else parse_column([])
    textual = pa.types.is_string(kind) or pa.types.is_large_string(kind)
    if textual and is_text:
        return chunked.fill_null("").to_numpy(zero_copy_only=False).astype(object, copy=False)
    if textual:  # text in a column to type: typed from its cells as the CSV reader does
        return parse_column(chunked.fill_null("").to_pylist())
    if chunked.null_count:
        # A null (not written by jointbench) is a missing number: NaN, as an empty cell.
        values = chunked.cast(pa.float64()).fill_null(np.nan).to_numpy()
    else:
        values = chunked.to_numpy()
    if is_text:  # a number read as text: the CSV's cell for it
        return np.array(format_column(values, ""), dtype=object)
    if values.dtype.kind in "iu":
        return values.astype(np.int64, copy=False)
    if values.dtype.kind == "f":
        return values.astype(np.float64, copy=False)
    return values


# --- completeness ------------------------------------------------------------------------


def frames_info(path: str | Path) -> FramesFileInfo:
    """Columns, data rows and bytes of a compressed per-frame file (``csv.gz``, ``parquet``).

    Plain CSV is checked by the folder's CSV check (:func:`.outdir.check_tables`).

    Raises
    ------
    FramesFileError
        Truncated, or not in its format.
    """
    path = Path(path)
    fmt = frames_format(path.name)
    size = path.stat().st_size
    if fmt == "parquet":
        pa, pq = _require_pyarrow(path)
        try:
            meta = pq.ParquetFile(path).metadata
        except (pa.ArrowInvalid, OSError) as e:
            raise FramesFileError(f"{path}: truncated or not a Parquet file ({e})") from None
        return FramesFileInfo(list(meta.schema.names), int(meta.num_rows), size)
    if fmt == "csv.gz":
        try:
            with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
                reader = csv.reader(f)
                header = next(reader, [])
                rows = sum(1 for _ in reader)
        except (EOFError, gzip.BadGzipFile, UnicodeDecodeError, OSError) as e:
            raise FramesFileError(f"{path}: truncated or not a gzip CSV file ({e})") from None
        return FramesFileInfo(header, rows, size)
    raise ValueError(f"{path}: not a compressed per-frame file")
