"""Comparing two study output folders: what must be identical between two runs.

Resume, executors (serial, local pool, Dask) and interruptions must not change a
study's results; the tests compare the output folders with :func:`assert_same_study_tables`.
Output formats (``output.frames_format``) must not change the per-frame table read back;
:func:`assert_same_table` compares two tables column by column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.studies import frames_io
from jointbench.evaluation.tables import Table

#: Tables a study writes whose every byte follows from the config and the seeds; the
#: per-frame file, in whichever format the folders have it, is compared too.
DETERMINISTIC_TABLES: tuple[str, ...] = ("summary.csv", "comparisons.csv")

#: Columns of ``trials.csv`` that hold wall-clock times, different on every run.
TIMING_COLUMNS: tuple[str, ...] = ("run_s", "frames_per_s")


def assert_same_study_tables(a: Path, b: Path) -> None:
    """Assert that two study output folders hold the same results.

    Parameters
    ----------
    a, b : Path
        Output folders of two runs of one study.

    Raises
    ------
    AssertionError
        Naming the first table (and, for ``trials.csv``, the column) that differs:
        the per-frame file (same format, :func:`.frames_io.find_frames`) and
        :data:`DETERMINISTIC_TABLES` must match byte for byte, ``trials.csv`` in every
        column but :data:`TIMING_COLUMNS`.
    """
    fa, fb = frames_io.find_frames(a), frames_io.find_frames(b)
    assert (fa and fa.name) == (fb and fb.name), f"per-frame files differ: {fa} vs {fb}"
    if fa is not None and fb is not None:  # every format is written deterministically
        assert fa.read_bytes() == fb.read_bytes(), fa.name
    for name in DETERMINISTIC_TABLES:
        assert (a / name).read_text() == (b / name).read_text(), name
    ta, tb = Table.read_csv(a / "trials.csv"), Table.read_csv(b / "trials.csv")
    assert ta.columns == tb.columns, "trials.csv columns differ"
    for k in ta.columns:
        if k not in TIMING_COLUMNS:
            assert list(ta[k].astype(str)) == list(tb[k].astype(str)), f"trials.csv: {k}"


def assert_same_table(a: Table, b: Table, what: str = "table") -> None:
    """Assert that two tables are identical: columns and order, dtypes, values, NaN positions.

    Floats must be equal bit for bit in value (``-0.0 == 0.0`` aside) with NaN where the
    other has NaN; text and int columns equal element by element.

    Parameters
    ----------
    a, b : Table
    what : str
        Named in the message.

    Raises
    ------
    AssertionError
        Naming the first column that differs and how.
    """
    assert a.columns == b.columns, f"{what}: columns {a.columns} != {b.columns}"
    assert len(a) == len(b), f"{what}: {len(a)} rows != {len(b)}"
    for name in a.columns:
        x, y = a[name], b[name]
        assert x.dtype == y.dtype, f"{what}: column {name!r} dtype {x.dtype} != {y.dtype}"
        if x.dtype.kind == "f":
            nan_x, nan_y = np.isnan(x), np.isnan(y)
            assert np.array_equal(nan_x, nan_y), f"{what}: column {name!r} NaN positions differ"
            assert np.array_equal(x[~nan_x], y[~nan_y]), f"{what}: column {name!r} values differ"
        else:
            assert np.array_equal(x, y), f"{what}: column {name!r} values differ"
