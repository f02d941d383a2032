"""Comparing two study output folders: what must be identical between two runs.

Resume, executors (serial, local pool, Dask) and interruptions must not change a
study's results; the tests compare the output folders with :func:`assert_same_study_tables`.
"""

from __future__ import annotations

from pathlib import Path

from jointbench.evaluation.tables import Table

#: Tables a study writes whose every byte follows from the config and the seeds.
DETERMINISTIC_TABLES: tuple[str, ...] = ("frames.csv", "summary.csv", "comparisons.csv")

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
        :data:`DETERMINISTIC_TABLES` must match byte for byte, ``trials.csv`` in every
        column but :data:`TIMING_COLUMNS`.
    """
    for name in DETERMINISTIC_TABLES:
        assert (a / name).read_text() == (b / name).read_text(), name
    ta, tb = Table.read_csv(a / "trials.csv"), Table.read_csv(b / "trials.csv")
    assert ta.columns == tb.columns, "trials.csv columns differ"
    for k in ta.columns:
        if k not in TIMING_COLUMNS:
            assert list(ta[k].astype(str)) == list(tb[k].astype(str)), f"trials.csv: {k}"
