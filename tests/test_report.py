"""Report, figures, table files and OpenSim export."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
import test_study

from jointbench.evaluation import pipeline
from jointbench.evaluation.reporting import export, report
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.studies import runner as study
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.tables import Table
from jointbench.models.skeleton import JOINT_SLICES, N_DOF

pytestmark = pytest.mark.usefixtures("standin_estimators")


def test_table_csv_round_trip(tmp_path):
    table = Table(
        {
            "name": ["a", "b", ""],
            "n": [1, 2, 3],
            "x": [0.5, np.nan, -1.25],
            "ok": [True, False, True],
            "params": ["", "", ""],
        }
    )
    table.to_csv(tmp_path / "t.csv")
    back = Table.read_csv(tmp_path / "t.csv", text=["params"])
    assert back.columns == table.columns
    assert list(back["name"]) == ["a", "b", ""]
    assert back["n"].dtype.kind == "i" and list(back["n"]) == [1, 2, 3]
    np.testing.assert_array_equal(back["x"], table["x"])
    assert list(back["ok"]) == [True, False, True]
    assert list(back["params"]) == ["", "", ""]  # stays text though every cell is empty
    both = Table.concat([table, Table({"name": ["c"], "extra": [9.0]})])
    assert len(both) == 4 and np.isnan(both["x"][3]) and np.isnan(both["extra"][0])


def test_groups_cover_every_row_once():
    t = Table({"a": ["x", "y", "x", "y", "x"], "b": [1, 1, 2, 1, 1]})
    groups = dict(t.groups(["a", "b"]))
    assert {k: list(v) for k, v in groups.items()} == {
        ("x", 1): [0, 4],
        ("x", 2): [2],
        ("y", 1): [1, 3],
    }


def _summary_and_comparisons():
    rows = []
    for est, base in (("nite", 10.0), ("pf", 2.0)):
        for exercise in ("squat", "all"):
            for side in ("right", "left"):
                for joint, comps in (("hip", metrics.ERROR_COMPONENTS), ("knee", ("flexion",))):
                    for k, comp in enumerate(comps):
                        v = base + k + (0.5 if side == "left" else 0.0)
                        rows.append((est, exercise, side, joint, comp, v, v - 1, v + 1, 10))
    cols = list(zip(*rows, strict=True))
    summary = Table(
        {
            "estimator": cols[0],
            "family": cols[0],
            "params": [""] * len(rows),
            "exercise": cols[1],
            "side": cols[2],
            "joint": cols[3],
            "component": cols[4],
            "mean": cols[5],
            "p25": cols[6],
            "p75": cols[7],
            "n": cols[8],
        }
    )
    comparisons = Table(
        {
            "baseline": ["nite"] * 2,
            "estimator": ["pf"] * 2,
            "family": ["pf"] * 2,
            "params": ["", ""],
            "exercise": ["all", "all"],
            "side": ["right"] * 2,
            "joint": ["hip", "knee"],
            "component": ["module", "module"],
            "mean_delta": [13.1, 13.7],
            "p25": [-3.9, -0.1],
            "p75": [18.3, 21.8],
            "se": [0.5, 0.5],
            "statistic": [10.2, 12.0],
            "p_value": [1e-20, 0.176],
            "n": [100, 100],
        }
    )
    return summary, comparisons


def test_table2_layout():
    summary, comparisons = _summary_and_comparisons()
    lines = report.table2(summary, comparisons, "nite", "pf")
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[:5] == ["", "Hip flex. nite", "Hip flex. pf", "Hip abd. nite", "Hip abd. pf"]
    assert header[7] == "Δε hip" and header[-1] == "Δε knee"
    body = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    labels = [row[0] for row in body]
    assert labels[:3] == ["**Right-hand side**", "*squat*", "mean"]
    i = labels.index("*All measures*")
    mean, p25 = body[i + 1], body[i + 2]
    # hip flexion nite 10.0 / pf 2.0; hip rotation 12.0 / 4.0; Δε from comparisons.
    assert mean[1:7] == ["10.0", "2.0", "11.0", "3.0", "12.0", "4.0"]
    assert mean[7] == "13.1" and p25[7] == "-3.9" and mean[-1] == "13.7"
    assert mean[8:10] == ["10.0", "2.0"]  # knee flexion
    assert "**Left-hand side**" in labels
    left = body[labels.index("**Left-hand side**") + 2]
    assert left[1] == "10.5" and left[7] == "—"  # no left comparison given


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    doc = test_study.tiny_doc(out)
    doc["study"]["seeds"] = [0]
    doc["output"] = {"dir": str(out), "timeseries": 1, "mot": True}
    config = parse_study(doc, "tiny.toml")
    pipeline.run_study(config)
    return out, config


def test_report_sections_and_provenance(rendered):
    out, _config = rendered
    text = (out / "report.md").read_text()
    for section in (
        "## Table 2 layout",
        "### passthrough against test-still",
        "## All estimators, all measures",
        "## Per-frame comparisons, as in the paper (frames are not independent)",
        "## Figures",
        "## Trials",
        "## Method",
        "## Provenance",
        "```toml",
    ):
        assert section in text, section
    assert "W (z)" in text and 'method="approx"' in text
    assert "git commit:" in text and "numpy" in text and "seeds: [0]" in text
    for figure in (out / "figures").rglob("*.png"):
        assert f"]({figure.relative_to(out)})" in text
    assert len(list((out / "figures" / "timeseries").glob("*.png"))) == 1
    for figure in (
        "figure2_test-jitter-sd=0.1_vs_test-still.png",
        "figure2_passthrough_vs_test-still.png",
        "figure3_test-jitter_sd_vs_test-still.png",
    ):
        assert (out / "figures" / figure).is_file(), figure


def test_report_re_renders_from_the_saved_tables(rendered, tmp_path):
    out, _ = rendered
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "units")  # nothing is re-run: the tables are enough
    shutil.rmtree(copy / "figures")
    (copy / "report.md").unlink()
    report.render(copy)
    assert (copy / "report.md").read_text() == (out / "report.md").read_text()
    assert sorted(p.name for p in (copy / "figures").rglob("*.png")) == sorted(
        p.name for p in (out / "figures").rglob("*.png")
    )


def _console_report(folder) -> subprocess.CompletedProcess:
    """``jointbench report FOLDER`` through the console script, with an exit hook that
    prints "teardown" if the interpreter's exit runs."""
    script = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('teardown'))\n"
        "from jointbench.cli import console_main\n"
        f"sys.argv = ['jointbench', 'report', {str(folder)!r}]\n"
        "sys.exit(console_main())\n"
    )
    return subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )


def test_a_successful_report_exits_without_the_interpreter_teardown(rendered, tmp_path):
    out, _ = rendered
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.md").unlink()
    done = _console_report(copy)
    assert done.returncode == 0, done.stderr
    # Everything printed is flushed, the report is whole, and the teardown was skipped.
    assert done.stdout.splitlines() == [f"wrote {copy / 'report.md'}"]
    assert (copy / "report.md").read_text() == (out / "report.md").read_text()
    # A failing report exits the usual way (its hooks run).
    failed = _console_report(tmp_path / "missing")
    assert failed.returncode == 2 and "no such folder" in failed.stderr
    assert failed.stdout.strip() == "teardown"


def test_mot_files_of_every_unit(rendered):
    out, config = rendered
    specs = study.plan(config)
    mots = sorted((out / "mot").glob("*.mot"))
    assert len(mots) == len(specs)
    names, data = export.read_mot(mots[0])
    assert names == ["time", *export.MOT_COORDINATES.values()]
    header = mots[0].read_text().split("endheader")[0]
    assert f"nRows={len(data)}" in header and "inDegrees=yes" in header


def test_mot_holds_the_anatomical_angles_in_degrees(tmp_path):
    states = np.zeros((3, N_DOF))
    states[:, JOINT_SLICES["r_knee"]] = np.array([[0.1], [0.5], [1.0]])
    states[:, JOINT_SLICES["l_hip"].start + 2] = [0.2, 0.3, 0.4]  # left hip flexion about z
    states[1] = np.nan  # no estimate: the frame is left out
    path = export.write_mot(tmp_path / "a.mot", np.array([0.0, 0.1, 0.2]), states)
    names, data = export.read_mot(path)
    np.testing.assert_allclose(data[:, 0], [0.0, 0.2])
    np.testing.assert_allclose(
        data[:, names.index("knee_angle_r")], np.rad2deg([0.1, 1.0]), atol=1e-5
    )
    np.testing.assert_allclose(
        data[:, names.index("hip_flexion_l")], np.rad2deg([0.2, 0.4]), atol=1e-5
    )
    np.testing.assert_allclose(data[:, names.index("hip_adduction_r")], 0.0, atol=1e-9)


def test_angles_csv(tmp_path):
    states = np.zeros((2, N_DOF))
    states[0, JOINT_SLICES["l_knee"]] = 0.3
    states[1] = np.nan
    path = export.write_angles_csv(
        tmp_path / "a.csv",
        np.array([0.0, 1 / 30]),
        states,
        np.array([True, False]),
        np.array([False, True]),
        extra={"diag_ess": np.array([3.0, np.nan])},
    )
    table = Table.read_csv(path)
    assert math.isclose(table["l_knee_flexion_deg"][0], np.rad2deg(0.3), rel_tol=1e-5)
    assert np.isnan(table["l_knee_flexion_deg"][1])
    assert list(table["valid"]) == [True, False]
    assert "r_knee_abduction_deg" not in table.columns  # the model's knee is a hinge
    assert "diag_ess" in table.columns and "l_knee_rad" in table.columns


def test_saved_tables_read_back_with_their_types(rendered):
    out, _ = rendered
    tables = report.read_tables(out)
    frames, trials = tables["frames"], tables["trials"]
    assert frames["error"].dtype.kind == "f" and frames["seed"].dtype.kind == "i"
    assert frames["params"].dtype == object and frames["estimator"].dtype == object
    assert trials["error"].dtype == object  # messages, even when every unit succeeded
    assert set(trials["error"]) == {""}
    module = frames.take(frames["component"] == "module")
    assert np.isnan(module["estimate"]).all() and np.isfinite(module["error"]).all()


def test_report_error_on_a_folder_without_tables(tmp_path):
    with pytest.raises(report.ReportError, match="summary.csv"):
        report.render(tmp_path)
