"""Long-form columnar tables: the data type every stage of a study hands to the next.

A :class:`Table` is an ordered mapping of column name to a 1-D numpy array, all of one
length. Text columns are object arrays of ``str``; numeric columns are float (NaN for
missing) or int. That is all the harness needs from a data-frame library, so none is a
dependency: grouping, pairing and CSV I/O are here, on numpy.

CSV files are comma-separated with one header row; a missing number is an empty cell.
"""

from __future__ import annotations

import contextlib
import csv
import gc
import gzip
import importlib
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TextIO

import numpy as np


class Table:
    """Columns of equal length, in order.

    Parameters
    ----------
    columns : Mapping[str, array-like]
        Column name to values; every column is converted to a 1-D numpy array.
    """

    def __init__(self, columns: Mapping[str, Sequence | np.ndarray] | None = None) -> None:
        self._cols: dict[str, np.ndarray] = {}
        n = None
        for name, values in (columns or {}).items():
            arr = _as_column(values)
            if n is not None and len(arr) != n:
                raise ValueError(f"column {name!r} has {len(arr)} rows, expected {n}")
            n = len(arr)
            self._cols[name] = arr

    # --- access -----------------------------------------------------------------

    def __len__(self) -> int:
        return len(next(iter(self._cols.values()))) if self._cols else 0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._cols[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self._cols)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._cols

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    def rows(self) -> Iterator[dict[str, object]]:
        """Each row as a dict (slow; for small tables such as summaries)."""
        for i in range(len(self)):
            yield {k: v[i] for k, v in self._cols.items()}

    # --- transformation -----------------------------------------------------------

    def take(self, index: np.ndarray) -> Table:
        """Rows selected by an integer index or a boolean mask."""
        return Table({k: v[index] for k, v in self._cols.items()})

    def where(self, **equals: object) -> Table:
        """Rows whose columns equal the given values."""
        mask = np.ones(len(self), bool)
        for k, v in equals.items():
            mask &= self[k] == v
        return self.take(mask)

    def with_column(self, name: str, values: Sequence | np.ndarray) -> Table:
        cols = dict(self._cols)
        cols[name] = _as_column(values)
        return Table(cols)

    def unique(self, name: str) -> list:
        """Distinct values of a column, in order of first appearance."""
        values = self[name]
        text = _text_factorized(values, sort=False)
        if text is not None:
            return list(text[1])
        _, first = np.unique(values, return_index=True)
        return [values[i] for i in np.sort(first)]

    def codes(self, names: Sequence[str]) -> np.ndarray:
        """One integer per row, equal exactly where the rows agree on ``names``, shape (N,)."""
        code = np.zeros(len(self), np.int64)
        for name in names:
            text = _text_factorized(self[name], sort=True)
            if text is not None:
                inverse = text[0]
            else:
                _, inverse = np.unique(self[name], return_inverse=True)
            code = code * (int(inverse.max(initial=0)) + 1) + inverse
        return code

    def groups(self, names: Sequence[str]) -> Iterator[tuple[tuple, np.ndarray]]:
        """(key, row indices) for each distinct combination of ``names``, in sorted key order."""
        if len(self) == 0:
            return
        code = self.codes(names)
        order = np.argsort(code, kind="stable")
        bounds = np.flatnonzero(np.diff(code[order])) + 1
        for idx in np.split(order, bounds):
            yield tuple(self[n][idx[0]] for n in names), idx

    @staticmethod
    def concat(tables: Sequence[Table]) -> Table:
        """Rows of every table, stacked; columns missing from a table are filled as missing."""
        tables = [t for t in tables if len(t.columns)]
        if not tables:
            return Table()
        names: list[str] = []
        for t in tables:
            names += [c for c in t.columns if c not in names]
        cols = {}
        for name in names:
            parts = []
            kind = next(t[name] for t in tables if name in t)
            for t in tables:
                parts.append(t[name] if name in t else _missing(kind, len(t)))
            cols[name] = np.concatenate(parts) if parts else kind[:0]
        return Table(cols)

    # --- files --------------------------------------------------------------------

    def to_csv(self, path: str | Path, float_format: str = ".6g") -> None:
        """Write the table to ``path`` atomically (a temporary file, then a rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            self.write_csv(f, float_format)
        os.replace(tmp, path)

    def write_csv(self, stream: TextIO, float_format: str = ".6g") -> None:
        """Write the table as CSV to an open text stream (opened with ``newline=""``).

        What :meth:`to_csv` writes, for callers that choose the stream (a compressed file).
        """
        cells = [format_column(self._cols[k], float_format) for k in self._cols]
        w = csv.writer(stream)
        w.writerow(self.columns)
        w.writerows(zip(*cells, strict=True))

    @classmethod
    def read_csv(
        cls, path: str | Path, text: Sequence[str] = (), compression: str | None = None
    ) -> Table:
        """Read a table written by :meth:`to_csv` (or by :meth:`write_csv`, gzip-compressed).

        Numeric-looking columns become int or float (empty cells NaN), ``true``/``false``
        columns bool, the rest and every column named in ``text`` stay strings.

        With pyarrow installed (the optional ``parquet`` extra), its C++ CSV parser reads
        the cells; the typing rules are this reader's own either way, so the same file
        gives the same table with or without it (:func:`_read_csv_arrow`).

        Parameters
        ----------
        path : path
        text : sequence of str
            Columns that stay text.
        compression : {None, "gzip"}
            ``"gzip"``: the file is a gzip-compressed CSV.

        Raises
        ------
        ValueError
            A line with a different number of cells than the header.
        """
        path = Path(path)
        if compression not in (None, "gzip"):
            raise ValueError(f"unknown compression {compression!r}; allowed: gzip")
        fast = _read_csv_arrow(path, text, compression)
        if fast is not None:
            return fast
        # No pyarrow, or a file it does not read as this reader would: the exact reader,
        # which also gives a malformed file's message.
        if compression == "gzip":
            with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
                return cls.read_csv_stream(f, text, name=str(path))
        with path.open(newline="") as f:
            return cls.read_csv_stream(f, text, name=str(path))

    @classmethod
    def read_csv_stream(cls, stream: TextIO, text: Sequence[str] = (), name: str = "") -> Table:
        """Read CSV from an open text stream (opened with ``newline=""``), as :meth:`read_csv`.

        ``name`` (the file's) starts the message of a malformed line.
        """
        reader = csv.reader(stream)
        try:
            header = next(reader)
        except StopIteration:
            return cls()
        rows = list(reader)
        bad = [i + 2 for i, r in enumerate(rows) if len(r) != len(header)]
        if bad:
            raise ValueError(
                f"{name}: line {bad[0]} has a different number of cells than the header"
            )
        raw = list(zip(*rows, strict=True)) if rows else [() for _ in header]
        return cls(
            {
                col: np.array(values, dtype=object) if col in text else parse_column(values)
                for col, values in zip(header, raw, strict=True)
            }
        )


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Within, the cyclic garbage collector leaves alone every object that existed before.

    A table's text columns are object arrays, which a full collection visits cell by
    cell: with a study's per-frame table in memory (millions of cells), each one took
    0.1-0.3 s, and the analysis and figures of a report triggered a dozen. Objects made
    within are collected as usual; on exit the others are tracked again
    (``gc.freeze`` / ``gc.unfreeze``). Nothing is kept alive that would be freed.

    Nested, only the outermost exit unfreezes: ``gc.unfreeze`` releases every frozen
    object, so an inner exit (a figure drawn within the analysis) would otherwise hand
    the tables back to the collector while the outer context still runs.
    """
    global _FREEZE_DEPTH
    gc.freeze()
    _FREEZE_DEPTH += 1
    try:
        yield
    finally:
        _FREEZE_DEPTH -= 1
        if _FREEZE_DEPTH == 0:
            gc.unfreeze()


#: How many :func:`frozen_heap` contexts are open in this process (a forked helper
#: inherits its parent's, as it inherits the frozen objects).
_FREEZE_DEPTH = 0


def _as_column(values: Sequence | np.ndarray) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        arr = np.asarray(list(values), dtype=object)
        if arr.ndim != 1:
            raise ValueError(f"a column must be one-dimensional, got shape {arr.shape}")
    if arr.dtype.kind in "US":
        arr = arr.astype(object)
    return arr


#: Rows from which a text column is factorized by hashing (pandas) rather than by
#: ``np.unique``, which sorts the Python strings themselves: on a study's per-frame
#: table (millions of rows) that sorting was most of the report's analysis time.
_HASH_ROWS = 2048


def _text_factorized(values: np.ndarray, sort: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """``(inverse, uniques)`` of a text column by hashing, None where ``np.unique`` must do.

    With ``sort`` the uniques are sorted and ``inverse`` is what ``np.unique(values,
    return_inverse=True)`` gives; without, the uniques are in order of first appearance.
    Only for object columns of ``str`` alone (anything else keeps numpy's behaviour,
    errors included) and of at least :data:`_HASH_ROWS` rows (below, numpy is as fast).
    """
    if values.dtype != object or len(values) < _HASH_ROWS:
        return None
    import pandas as pd  # a core dependency; imported here, where it pays off

    inverse, uniques = pd.factorize(values, sort=sort)
    # A missing value (None, NaN) is -1 here; numpy sorts str by code point, as sorted().
    if (inverse < 0).any() or not all(type(u) is str for u in uniques):
        return None
    return inverse.astype(np.int64, copy=False), np.asarray(uniques, dtype=object)


def _missing(like: np.ndarray, n: int) -> np.ndarray:
    if like.dtype.kind == "f":
        return np.full(n, np.nan)
    if like.dtype.kind in "iub":
        return np.full(n, np.nan)  # ints with a hole become floats
    return np.full(n, "", dtype=object)


def format_column(values: np.ndarray, float_format: str) -> list[str]:
    """The CSV cells of a column (how :meth:`Table.to_csv` writes one).

    Floats in ``float_format`` (``""``: the shortest repr that reads back exactly), NaN
    as an empty cell; bools as ``true``/``false``; anything else as ``str``.
    """
    if values.dtype.kind == "f":
        return ["" if v != v else format(v, float_format) for v in values.tolist()]
    if values.dtype.kind == "b":
        return ["true" if v else "false" for v in values.tolist()]
    return [str(v) for v in values.tolist()]


def parse_column(values: Sequence[str]) -> np.ndarray:
    """The typed column of a CSV column's cells (how :meth:`Table.read_csv` reads one).

    All ``true``/``false``: bool; all integers: int64; numbers and empty cells: float
    (empty = NaN); anything else: the strings (object). A reader of another file format
    that stores text calls it to type the columns as CSV would.

    Parameters
    ----------
    values : sequence of str
        The cells, shape (N,).

    Returns
    -------
    numpy.ndarray, shape (N,)
    """
    if values and all(v in ("true", "false") for v in values):
        return np.array([v == "true" for v in values], dtype=bool)
    try:
        ints = [int(v) for v in values]
        return np.array(ints, dtype=np.int64)
    except (ValueError, OverflowError):  # beyond int64: read as floats, as numbers go
        pass
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=float)
    except ValueError:
        return np.array(list(values), dtype=object)


# --- the CSV reader on pyarrow ---------------------------------------------------------------

#: Cells that Python's ``int`` reads, for which pyarrow's cast gives the same value: ASCII
#: digits with an optional sign (pyarrow also takes ``0x10``, which ``int`` refuses).
_INT_CELL = r"^[+-]?[0-9]+$"
#: Cells that Python's ``float`` reads and pyarrow's cast reads alike (both round
#: correctly): decimal and exponent notation, ``inf``/``infinity``/``nan`` in any case.
#: pyarrow alone takes ``nan(123)``; ``float`` alone takes ``" 1.5"`` or ``"1_0.5"``:
#: those leave the fast path (:func:`_typed_from_arrow`).
_FLOAT_CELL = (
    r"^[+-]?(([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?"
    r"|(?i:inf|infinity|nan))$"
)


def _arrow_modules() -> tuple[ModuleType, ModuleType, ModuleType] | None:
    """``pyarrow``, ``pyarrow.compute`` and ``pyarrow.csv``, or None without pyarrow."""
    try:
        return tuple(
            importlib.import_module(m) for m in ("pyarrow", "pyarrow.compute", "pyarrow.csv")
        )
    except ImportError:
        return None


def _read_csv_arrow(path: Path, text: Sequence[str], compression: str | None) -> Table | None:
    """:meth:`Table.read_csv` through pyarrow's parser; None where the exact reader must do.

    pyarrow reads every cell as text (no type inference of its own: it would make dates
    of some cells); each column is then typed by :func:`_typed_from_arrow` as
    :func:`parse_column` types it. None (the caller then reads with the ``csv`` module)
    without pyarrow, for a file pyarrow cannot parse (a malformed line, whose message the
    exact reader gives; bad UTF-8; a truncated gzip), when its header differs from the
    ``csv`` module's, and for fewer than two columns (where a blank line is a row to
    pyarrow and a malformed line to the ``csv`` module).
    """
    modules = _arrow_modules()
    if modules is None:
        return None
    pa, pc, pacsv = modules
    try:
        opener = gzip.open(path, "rt", encoding="utf-8", newline="") if compression else None
        with opener or path.open(newline="") as f:
            if f.encoding.lower().replace("-", "") != "utf8":
                return None  # pyarrow reads UTF-8 only; open() would decode otherwise
            header = next(csv.reader(f), None)
    except (OSError, EOFError, UnicodeDecodeError, csv.Error):
        return None
    if header is None or len(header) < 2 or len(set(header)) != len(header):
        return None
    options = {
        "parse_options": pacsv.ParseOptions(newlines_in_values=True, ignore_empty_lines=False),
        "convert_options": pacsv.ConvertOptions(
            column_types={name: pa.string() for name in header},
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
    }
    with _system_allocator(pa):
        try:
            if compression:
                with pa.input_stream(str(path), compression="gzip") as source:
                    data = pacsv.read_csv(source, **options)
            else:
                data = pacsv.read_csv(str(path), **options)
        except (pa.ArrowException, OSError, EOFError, ValueError):
            return None
        if data.column_names != header:
            return None
        return Table(
            {
                name: _text_from_arrow(column)
                if name in text
                else _typed_from_arrow(pa, pc, column)
                for name, column in zip(header, data.columns, strict=True)
            }
        )


@contextlib.contextmanager
def _system_allocator(pa: ModuleType) -> Iterator[None]:
    """Within, pyarrow allocates with the C library's allocator, then its default again.

    With pyarrow's default (mimalloc), a process's first large read spent more CPU in the
    allocator than in parsing: frames.csv (88 MB) took 3.9-4.4 s to read and type,
    1.7-2.4 s with the system allocator. A buffer that outlives the switch (a numpy
    array may view one) is freed by the pool that allocated it, as pyarrow's buffers
    remember theirs.
    """
    previous = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        yield
    finally:
        pa.set_memory_pool(previous)


def _text_from_arrow(column) -> np.ndarray:
    """A pyarrow text column as an object array of ``str``, one object per distinct value.

    Dictionary-encoded first: repeated labels share one ``str`` (hashed once when grouped).
    """
    if len(column) == 0:
        return np.array([], dtype=object)
    encoded = column.combine_chunks().dictionary_encode()
    values = np.asarray(encoded.dictionary.to_pylist(), dtype=object)
    return values[encoded.indices.to_numpy(zero_copy_only=False)]


def _typed_from_arrow(pa: ModuleType, pc: ModuleType, column) -> np.ndarray:
    """A pyarrow text column typed as :func:`parse_column` types the same cells.

    Each rule is decided on the cells as text (vectorised), then converted by pyarrow
    only where its conversion is known to equal Python's; anything else (say, an
    integer written ``" 1"``) goes through :func:`parse_column` itself.
    """
    if len(column) == 0:
        return parse_column([])
    # Each rule needs every cell; the first cell alone rules most columns out.
    first = column[0].as_py()
    if (
        first in ("true", "false")
        and pc.all(pc.is_in(column, value_set=pa.array(["true", "false"]))).as_py()
    ):
        return pc.equal(column, "true").to_numpy(zero_copy_only=False)
    if re.match(_INT_CELL, first) and pc.all(pc.match_substring_regex(column, _INT_CELL)).as_py():
        try:  # pyarrow refuses a leading "+", which int() accepts
            return pc.cast(pc.replace_substring_regex(column, r"^\+", ""), pa.int64()).to_numpy()
        except pa.ArrowInvalid:  # beyond int64: as parse_column fails on it
            return parse_column(column.to_pylist())
    empty = pc.equal(column, "")
    numeric = pc.or_(empty, pc.match_substring_regex(column, _FLOAT_CELL))
    if pc.all(numeric).as_py():
        cells = pc.if_else(empty, pa.scalar(None, pa.string()), column)
        try:
            return pc.cast(cells, pa.float64()).fill_null(np.nan).to_numpy()
        except pa.ArrowInvalid:  # a spelling of inf or nan pyarrow does not take
            return parse_column(column.to_pylist())
    # Some cell is no number pyarrow reads as Python does: text if one of them is no
    # number to Python either (the common case: a label), else Python decides.
    for cell in pc.unique(pc.filter(column, pc.invert(numeric))).to_pylist():
        try:
            float(cell)
        except ValueError:
            return _text_from_arrow(column)
    return parse_column(column.to_pylist())
