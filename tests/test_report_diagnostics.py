"""Per-frame diagnostics, the ESS figure and per-repetition errors of a study report."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import scipy.stats

from jointbench.evaluation import pipeline
from jointbench.evaluation.reporting import report
from jointbench.evaluation.scoring import stats
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import tiny_study_doc as tiny_doc

pytestmark = pytest.mark.usefixtures("standin_estimators")


@pytest.fixture(scope="module")
def pf_study(tmp_path_factory):
    """A tiny study: still stand-in, passthrough and a 32-particle pf on 2 short trials."""
    out = tmp_path_factory.mktemp("diag")
    doc = tiny_doc(
        out,
        estimators=[
            {"name": "test-still"},
            {"name": "passthrough"},
            {"name": "pf", "params": {"particles": 32}},
        ],
        comparisons={"baselines": ["passthrough"]},
        output={"dir": str(out), "timeseries": 0, "figures": True},
    )
    doc["study"]["seeds"] = [0]
    outcome = pipeline.run_study(parse_study(doc, "tiny.toml"))
    assert outcome.failed == 0
    return out, outcome


def _labels(out):
    trials = Table.read_csv(out / "trials.csv")
    return {str(e) for e in trials["estimator"]}


def test_diagnostics_has_pf_ess_and_nothing_for_passthrough(pf_study):
    out, outcome = pf_study
    diag = Table.read_csv(out / "diagnostics.csv", text=report.DIAGNOSTICS_TEXT)
    pf_label = next(e for e in _labels(out) if e.startswith("pf"))
    ess = diag.take((diag["estimator"] == pf_label) & (diag["key"] == "ess"))
    trials = Table.read_csv(out / "trials.csv", text=report.TEXT_COLUMNS["trials"])
    pf_units = trials.take(trials["estimator"] == pf_label)
    # One ESS row per frame of every pf unit, each within [1, particles].
    assert len(ess) == int(pf_units["n_frames"].sum()) > 0
    assert np.all((ess["value"] >= 1.0 - 1e-9) & (ess["value"] <= 32 + 1e-9))
    assert not np.any(diag["key"][diag["estimator"] == "passthrough"] == "ess")
    # The unit's own per-frame array, unchanged.
    assert len(diag.take(diag["estimator"] == "test-still")) > 0  # "calls" diagnostic
    assert outcome.tables.diagnostics is not None
    assert len(outcome.tables.diagnostics) == len(diag)


def test_ess_figure_and_section_are_written(pf_study):
    out, _ = pf_study
    assert (out / "figures" / "ess_over_time.png").is_file()
    text = (out / "report.md").read_text()
    assert "## Particle filter diagnostics" in text
    section = text.split("## Particle filter diagnostics")[1].split("\n## ")[0]
    pf_label = next(e for e in _labels(out) if e.startswith("pf"))
    assert f"| {pf_label} |" in section
    assert "| passthrough |" not in section


def test_repetitions_are_the_trial_means_of_abs_error(pf_study):
    out, _ = pf_study
    frames = Table.read_csv(out / "frames.csv", text=report.TEXT_COLUMNS["frames"])
    reps = Table.read_csv(out / "repetitions.csv", text=report.REPETITIONS_TEXT)
    assert set(reps["component"].tolist()) == set(frames["component"].tolist())
    checked = 0
    for r in reps.rows():
        sel = (
            (frames["trial"] == r["trial"])
            & (frames["estimator"] == r["estimator"])
            & (frames["seed"] == r["seed"])
            & (frames["side"] == r["side"])
            & (frames["joint"] == r["joint"])
            & (frames["component"] == r["component"])
        )
        e = np.abs(frames["error"][sel].astype(float))
        e = e[np.isfinite(e)]
        assert r["n"] == len(e)
        if len(e):
            assert r["mae"] == pytest.approx(e.mean(), rel=1e-5)
            checked += 1
    assert checked > 0


def test_repetition_wilcoxon_is_scipys_on_the_per_trial_values(pf_study):
    out, _ = pf_study
    reps = Table.read_csv(out / "repetitions.csv", text=report.REPETITIONS_TEXT)
    pf_label = next(e for e in _labels(out) if e.startswith("pf"))
    for joint in ("hip", "knee"):
        stat, p, n, xb, xe = stats.repetition_wilcoxon(reps, "passthrough", pf_label, joint)
        # Recompute the per-trial pooled values independently of the function.
        expect_b, expect_e = [], []
        for trial in reps.unique("trial"):
            for who, dest in (("passthrough", expect_b), (pf_label, expect_e)):
                sel = (
                    (reps["trial"] == trial)
                    & (reps["estimator"] == who)
                    & (reps["joint"] == joint)
                    & (reps["component"] == "flexion")
                )
                dest.append(float(np.mean(reps["mae"][sel].astype(float))))
        assert n == 2
        np.testing.assert_allclose(xb, expect_b)
        np.testing.assert_allclose(xe, expect_e)
        ref = scipy.stats.wilcoxon(expect_b, expect_e)
        assert stat == pytest.approx(ref.statistic)
        assert p == pytest.approx(ref.pvalue)
    text = (out / "report.md").read_text()
    assert "## Per-repetition errors" in text
    assert f"| passthrough | {pf_label} | hip flexion |" in text


def test_old_folder_without_diagnostics_is_rebuilt_from_units(pf_study, tmp_path):
    out, _ = pf_study
    old = tmp_path / "old"
    shutil.copytree(out, old)
    reference = (out / "diagnostics.csv").read_text()
    (old / "diagnostics.csv").unlink()
    pipeline.report_folder(old)
    assert (old / "diagnostics.csv").read_text() == reference
    assert "## Particle filter diagnostics" in (old / "report.md").read_text()


def test_old_folder_without_diagnostics_or_units_still_renders(pf_study, tmp_path):
    out, _ = pf_study
    old = tmp_path / "bare"
    shutil.copytree(out, old)
    (old / "diagnostics.csv").unlink()
    shutil.rmtree(old / "units")
    shutil.rmtree(old / "figures")
    pipeline.report_folder(old)
    text = (old / "report.md").read_text()
    assert "No diagnostics.csv and no unit files" in text
    assert not (old / "figures" / "ess_over_time.png").exists()
    assert "## Per-repetition errors" in text


def test_render_only_reads_the_saved_tables(pf_study, tmp_path):
    """A changed number in a derived table shows in the report: render computes nothing."""
    out, _ = pf_study
    copy = tmp_path / "edited"
    shutil.copytree(out, copy)
    tests = Table.read_csv(
        copy / "repetition_tests.csv", text=("baseline", "estimator", "joint", "component")
    )
    tests = tests.with_column("mae_baseline", np.full(len(tests), 123.4))
    tests.to_csv(copy / "repetition_tests.csv")
    report.render(copy)
    section = (copy / "report.md").read_text().split("## Per-repetition errors")[1]
    assert "| 123.4 |" in section


def test_ess_against_the_particle_count(pf_study):
    out, _ = pf_study
    ess = Table.read_csv(out / "ess.csv", text=("estimator", "params"))
    pf = ess.take(np.char.startswith(ess["estimator"].astype(str), "pf"))
    assert len(pf) == 1 and pf["particles"][0] == 32
    assert pf["ess_fraction"][0] == pytest.approx(pf["mean"][0] / 32, rel=1e-5)  # 6-digit CSV
    section = (out / "report.md").read_text().split("## Particle filter diagnostics")[1]
    assert "ESS % of particles" in section
    assert ("below 10% of the particle count" in section) == (pf["ess_fraction"][0] < 0.1)


def test_particle_count_from_the_config_when_params_do_not_name_it():
    from jointbench.evaluation.studies import analysis, results

    resolved = {"estimators": [{"label": "pf-real", "params": {"particles": 512}}]}
    assert analysis.settings(resolved)[2] == {"pf-real": 512.0}
    diagnostics = Table(
        {
            "trial": np.array(["t"] * 4, dtype=object),
            "estimator": np.array(["pf-real"] * 4, dtype=object),
            "params": np.array([""] * 4, dtype=object),
            "seed": np.zeros(4, np.int64),
            "frame": np.arange(4),
            "time": np.arange(4.0),
            "key": np.array(["ess"] * 4, dtype=object),
            "value": np.array([10.0, 20.0, 30.0, 40.0]),
        }
    )
    trials = Table(
        {
            "estimator": np.array(["pf-real"], dtype=object),
            "status": np.array(["ok"], dtype=object),
            "params": np.array([""], dtype=object),
            "frames_per_s": np.array([100.0]),
        }
    )
    # Two labels: the second one's count must come from the mapping too.
    both = Table.concat([diagnostics, diagnostics.with_column("estimator", ["pf"] * 4)])
    trials = Table.concat([trials, trials.with_column("estimator", ["pf"])])
    counts = {"pf-real": 512.0, "pf": 256.0}
    table = results.ess_table(both, trials, bins=2, particles=counts)
    assert table["estimator"].tolist() == ["pf-real", "pf"]
    np.testing.assert_allclose(table["particles"], [512, 256])
    np.testing.assert_allclose(table["ess_fraction"], [25.0 / 512, 25.0 / 256])
    assert np.isnan(results.ess_table(diagnostics, trials, bins=2)["particles"][0])


def test_a_re_render_writes_the_studys_own_derived_tables(pf_study, tmp_path):
    # The study analyses its small tables as saved (6 digits), as `jointbench report`
    # reads them; from memory, a mean diagnostic in estimators.csv differed in its last
    # digit between the two.
    out, _ = pf_study
    again = tmp_path / "again"
    shutil.copytree(out, again)
    pipeline.report_folder(again)
    written = sorted(p.name for p in out.glob("*.csv"))
    assert "estimators.csv" in written and "diagnostics.csv" in written
    for name in written:
        assert (again / name).read_text() == (out / name).read_text(), name
