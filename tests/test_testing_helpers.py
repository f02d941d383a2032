"""The test-support helpers of ``jointbench.testing`` catch what they exist to catch."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import STANDINS, registered
from jointbench.testing.study_outputs import DETERMINISTIC_TABLES, assert_same_study_tables


def _outputs(folder: Path, run_s: float) -> Path:
    folder.mkdir()
    for name in DETERMINISTIC_TABLES:
        Table({"unit": ["a", "b"], "error": [0.5, 1.25]}).to_csv(folder / name)
    Table({"unit": ["a", "b"], "frames": [60, 60], "run_s": [run_s, 2 * run_s]}).to_csv(
        folder / "trials.csv"
    )
    return folder


def test_study_tables_may_differ_only_in_wall_clock_columns(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", run_s=0.1)
    b = _outputs(tmp_path / "b", run_s=0.7)
    assert_same_study_tables(a, b)


def test_a_changed_result_table_is_named(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", run_s=0.1)
    b = tmp_path / "b"
    shutil.copytree(a, b)
    Table({"unit": ["a", "b"], "error": [0.5, np.nan]}).to_csv(b / "summary.csv")
    with pytest.raises(AssertionError, match="summary.csv"):
        assert_same_study_tables(a, b)


def test_a_changed_trials_column_is_named(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", run_s=0.1)
    b = tmp_path / "b"
    shutil.copytree(a, b)
    Table({"unit": ["a", "b"], "frames": [60, 59], "run_s": [0.1, 0.2]}).to_csv(b / "trials.csv")
    with pytest.raises(AssertionError, match="trials.csv: frames"):
        assert_same_study_tables(a, b)


def test_standins_are_unregistered_even_when_the_block_fails() -> None:
    names = {cls.name for cls in STANDINS}
    assert not names & set(registry.names())
    with pytest.raises(RuntimeError, match="inside"), registered():
        assert names <= set(registry.names())
        raise RuntimeError("inside")
    assert not names & set(registry.names())
