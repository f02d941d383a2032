"""The per-frame table in its three file formats (``output.frames_format``).

One study written as ``csv``, ``csv.gz`` and ``parquet`` must read back as the same table
(columns, dtypes, values, NaN positions) and give the same derived tables and report; a
folder in any format renders; a resumed study switches format; bad input is one line.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from jointbench import cli
from jointbench.evaluation import pipeline
from jointbench.evaluation.studies import analysis, frames_io, outdir
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import tiny_study_doc
from jointbench.testing.study_outputs import assert_same_study_tables, assert_same_table

pytestmark = pytest.mark.usefixtures("standin_estimators")

FORMATS = frames_io.FRAMES_FORMATS
TEXT = analysis.TEXT_COLUMNS["frames"]


def _doc(out: Path, fmt: str) -> dict:
    doc = tiny_study_doc(out)
    doc["study"]["seeds"] = [0]
    doc["output"]["frames_format"] = fmt
    return doc


def _cli(argv: list[str]) -> tuple[int, str]:
    """Exit code and stderr of ``jointbench ARGV`` run in this process."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, err.getvalue()


def _one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _no_pyarrow(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import pyarrow`` fail here, as on an installation without the extra."""
    for name in [m for m in sys.modules if m == "pyarrow" or m.startswith("pyarrow.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)


@pytest.fixture(scope="module")
def studies(tmp_path_factory) -> dict[str, Path]:
    """The tiny study, once per format."""
    out = {}
    for fmt in FORMATS:
        folder = tmp_path_factory.mktemp(fmt.replace(".", "-"))
        pipeline.run_study(parse_study(_doc(folder, fmt), "tiny.toml"))
        out[fmt] = folder
    return out


# --- the reader and writer on their own -----------------------------------------------


def _awkward_table() -> Table:
    """Every kind of column the per-frame table has or may get, with awkward values."""
    return Table(
        {
            "trial": ["s01 m02", 'a,"quoted"', "two\nlines", "", "é"],
            "subject": [1, 2, 3, 4, 5],  # an int read back as text (in ``text``)
            "frame": np.arange(5),
            "error": [1.5, np.nan, -0.0, np.inf, 1e-300],
            "time": [0.1, 0.2, 0.30000000000000004, 1 / 3, -2.5],
            "scored": [True, False, True, True, False],
            "note": ["1", "2", "x", "", "y"],  # text in a typed column: stays text
            "all_nan": [np.nan] * 5,
        }
    )


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_reads_back_what_csv_reads_back(tmp_path, fmt):
    table = _awkward_table()
    ref_dir, dir_ = tmp_path / "csv", tmp_path / "x"
    ref_dir.mkdir(), dir_.mkdir()
    text = ("trial", "subject")
    reference = frames_io.read_frames(frames_io.write_frames(table, ref_dir, "csv"), text)
    got = frames_io.read_frames(frames_io.write_frames(table, dir_, fmt), text)
    assert_same_table(reference, got, fmt)
    assert got["scored"].dtype == bool and got["frame"].dtype == np.int64
    assert got["subject"].tolist() == ["1", "2", "3", "4", "5"]
    np.testing.assert_array_equal(got["error"][[0, 2, 3, 4]], [1.5, 0.0, np.inf, 1e-300])
    assert np.isnan(got["error"][1]) and np.signbit(got["error"][2])


@pytest.mark.parametrize("fmt", FORMATS)
def test_an_empty_table_reads_back_as_csv_types_it(tmp_path, fmt):
    table = Table({"trial": np.array([], object), "error": np.array([], float)})
    ref_dir, dir_ = tmp_path / "csv", tmp_path / "x"
    ref_dir.mkdir(), dir_.mkdir()
    reference = frames_io.read_frames(frames_io.write_frames(table, ref_dir, "csv"), ("trial",))
    got = frames_io.read_frames(frames_io.write_frames(table, dir_, fmt), ("trial",))
    assert_same_table(reference, got, fmt)


def test_writing_one_format_removes_the_others(tmp_path):
    table = _awkward_table()
    for fmt in FORMATS:
        frames_io.write_frames(table, tmp_path, fmt)
        assert frames_io.find_frames(tmp_path) == tmp_path / frames_io.FRAMES_FILES[fmt]
        present = {p.name for p in tmp_path.iterdir()}
        assert present == {frames_io.FRAMES_FILES[fmt]}, present


def test_a_folder_with_two_per_frame_files_is_refused_not_guessed(tmp_path):
    frames_io.write_frames(_awkward_table(), tmp_path, "csv")
    shutil.copy(tmp_path / "frames.csv", tmp_path / "other.csv")
    frames_io.write_frames(_awkward_table(), tmp_path, "parquet")
    shutil.move(tmp_path / "other.csv", tmp_path / "frames.csv")
    with pytest.raises(frames_io.FramesFileError, match="several per-frame files"):
        frames_io.find_frames(tmp_path)


@pytest.mark.parametrize("fmt", ["csv.gz", "parquet"])
def test_a_truncated_compressed_file_is_an_error_naming_it(tmp_path, fmt):
    path = frames_io.write_frames(_awkward_table(), tmp_path, fmt)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(frames_io.FramesFileError, match=f"{path}: truncated"):
        frames_io.read_frames(path)
    with pytest.raises(frames_io.FramesFileError, match=f"{path}: truncated"):
        frames_io.frames_info(path)


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_same_table_gives_the_same_bytes(tmp_path, fmt):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    pa = frames_io.write_frames(_awkward_table(), a, fmt)
    pb = frames_io.write_frames(_awkward_table(), b, fmt)
    assert pa.read_bytes() == pb.read_bytes()


def test_assert_same_table_catches_a_dtype_a_value_and_a_nan(tmp_path):
    table = _awkward_table()
    assert_same_table(table, table)
    with pytest.raises(AssertionError, match="'frame' dtype"):
        assert_same_table(table, table.with_column("frame", np.arange(5.0)))
    moved = table["time"].copy()
    moved[0] = np.nan
    with pytest.raises(AssertionError, match="'time' NaN positions"):
        assert_same_table(table, table.with_column("time", moved))
    with pytest.raises(AssertionError, match="'trial' values"):
        assert_same_table(table, table.with_column("trial", ["x"] * 5))


# --- a study in each format -------------------------------------------------------------


def test_each_study_folder_holds_one_per_frame_file_of_its_format(studies):
    for fmt, folder in studies.items():
        names = {p.name for p in folder.iterdir()}
        assert names & set(frames_io.FRAMES_FILES.values()) == {frames_io.FRAMES_FILES[fmt]}


def test_the_three_formats_give_identical_tables_and_results(studies):
    tables = {
        fmt: frames_io.read_frames(frames_io.find_frames(folder), TEXT)
        for fmt, folder in studies.items()
    }
    assert len(tables["csv"]) > 0
    floats = [c for c in tables["csv"].columns if tables["csv"][c].dtype.kind == "f"]
    assert any(np.isnan(tables["csv"][c]).any() for c in floats)  # NaN positions compared
    for fmt in FORMATS[1:]:
        assert_same_table(tables["csv"], tables[fmt], fmt)
        for name in ("summary.csv", "comparisons.csv", "verdict.csv", "repetitions.csv"):
            a, b = studies["csv"] / name, studies[fmt] / name
            assert a.read_bytes() == b.read_bytes(), f"{fmt}: {name}"


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_folder_in_any_format_renders_its_report(studies, tmp_path, fmt):
    folder = tmp_path / "copy"
    shutil.copytree(studies[fmt], folder)
    (folder / "report.md").unlink()
    (folder / "repetitions.csv").unlink()  # the analysis must rebuild it from the frames
    code, err = _cli(["report", str(folder)])
    assert code == 0, err
    assert (folder / "repetitions.csv").read_bytes() == (
        studies["csv"] / "repetitions.csv"
    ).read_bytes()
    report = (folder / "report.md").read_text()
    assert "no per-repetition errors" not in report
    # Every result the same whatever the format: the report up to its run-specific part
    # (the trials' speed, the provenance: times, folder, the config as run).
    reference = (studies["csv"] / "report.md").read_text()
    assert "\n## Trials\n" in reference
    assert report.split("\n## Trials\n")[0] == reference.split("\n## Trials\n")[0]


def test_resume_in_another_format_rewrites_the_tables_in_it(studies, tmp_path):
    folder = tmp_path / "switch"
    shutil.copytree(studies["csv"], folder)
    outcome = pipeline.run_study(parse_study(_doc(folder, "parquet"), "tiny.toml"), resume=True)
    # The format is not part of the plan: every unit is reused, only the tables rewritten.
    assert outcome.failed == 0 and outcome.ran == 0 and outcome.skipped == outcome.total > 0
    assert frames_io.find_frames(folder) == folder / "frames.parquet"
    assert not (folder / "frames.csv").exists()
    assert_same_study_tables(studies["parquet"], folder)
    code, err = _cli(["report", str(folder)])
    assert code == 0, err


def test_force_removes_every_per_frame_format(studies, tmp_path):
    folder = tmp_path / "forced"
    shutil.copytree(studies["parquet"], folder)
    with outdir.locked(folder):
        outdir.claim(folder, "another plan", "tiny", force=True)
    assert frames_io.find_frames(folder) is None


def test_study_tables_differing_in_frames_format_are_told_apart(studies):
    with pytest.raises(AssertionError, match="per-frame files differ"):
        assert_same_study_tables(studies["csv"], studies["parquet"])


@pytest.mark.parametrize("fmt", ["csv.gz", "parquet"])
def test_report_refuses_a_truncated_compressed_frames_file(studies, tmp_path, fmt):
    folder = tmp_path / "cut"
    shutil.copytree(studies[fmt], folder)
    path = folder / frames_io.FRAMES_FILES[fmt]
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    code, err = _cli(["report", str(folder)])
    assert code == 2
    assert f"{path}: truncated" in _one_line(err)


# --- bad input --------------------------------------------------------------------------


def _config_file(tmp_path: Path, fmt: str) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(tomli_w.dumps(_doc(tmp_path / "out", fmt)))
    return path


def test_an_unknown_format_is_one_line_naming_file_key_and_allowed(tmp_path):
    config = _config_file(tmp_path, "feather")
    code, err = _cli(["study", str(config), "--quiet"])
    line = _one_line(err)
    assert code == 2
    assert str(config) in line and "output.frames_format" in line and "feather" in line
    assert "csv, csv.gz, parquet" in line
    assert not (tmp_path / "out").exists()


def test_parquet_without_pyarrow_fails_before_any_unit_runs(tmp_path, monkeypatch):
    _no_pyarrow(monkeypatch)
    assert not frames_io.parquet_available()
    config = _config_file(tmp_path, "parquet")
    code, err = _cli(["study", str(config), "--quiet"])
    line = _one_line(err)
    assert code == 2
    assert "output.frames_format" in line and "pip install 'jointbench[parquet]'" in line
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


def test_csv_gz_needs_no_pyarrow(tmp_path, monkeypatch):
    _no_pyarrow(monkeypatch)
    config = _config_file(tmp_path, "csv.gz")
    code, err = _cli(["study", str(config), "--quiet"])
    assert code == 0, err
    assert frames_io.find_frames(tmp_path / "out") == tmp_path / "out" / "frames.csv.gz"


def test_report_of_a_parquet_folder_without_pyarrow_says_what_to_install(
    studies, tmp_path, monkeypatch
):
    folder = tmp_path / "pq"
    shutil.copytree(studies["parquet"], folder)
    _no_pyarrow(monkeypatch)
    code, err = _cli(["report", str(folder)])
    assert code == 2
    assert "pip install 'jointbench[parquet]'" in _one_line(err)
