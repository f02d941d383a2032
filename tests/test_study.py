"""The study runner: plan, pure units, seeds, failures, executors and resume.

Small stand-in estimators (``jointbench.testing.standins``) keep these tests fast and independent of
the real estimators' speed; one real estimator (passthrough) runs through the same path.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from jointbench.evaluation import pipeline
from jointbench.evaluation.studies import runner as study
from jointbench.evaluation.studies.config import load_study, parse_study
from jointbench.evaluation.studies.executors import ExecutorSettings
from jointbench.evaluation.studies.units import load_unit, unit_path
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import tiny_study_doc
from jointbench.testing.study_outputs import assert_same_study_tables

pytestmark = pytest.mark.usefixtures("standin_estimators")
tiny_doc = tiny_study_doc


def tiny_config(out: Path, **changes):
    return parse_study(tiny_doc(out, **changes), "tiny.toml")


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """The tiny study run once, uninterrupted, serially."""
    out = tmp_path_factory.mktemp("reference")
    outcome = pipeline.run_study(tiny_config(out))
    return out, outcome


def test_plan_is_the_grid_with_stable_unique_ids(tmp_path):
    config = tiny_config(tmp_path)
    specs = study.plan(config)
    assert len(specs) == 2 * 4 * 2  # trials x estimators (sweep expanded) x seeds
    ids = [s.unit_id for s in specs]
    assert len(set(ids)) == len(ids)
    assert ids == [s.unit_id for s in study.plan(tiny_config(tmp_path))]
    labels = {s.estimator.label for s in specs}
    assert labels == {"test-still", "test-jitter[sd=0.02]", "test-jitter[sd=0.1]", "passthrough"}
    # Changing one estimator's parameter changes only its units' ids.
    doc = tiny_doc(tmp_path)
    doc["estimators"][0] = {"name": "test-jitter", "label": "test-still", "params": {"sd": 0.0}}
    other = [s.unit_id for s in study.plan(parse_study(doc, "tiny.toml"))]
    changed = [a != b for a, b in zip(ids, other, strict=True)]
    assert changed == [s.estimator.label == "test-still" for s in specs]


def test_run_unit_is_pure_and_seeded(tmp_path):
    specs = study.plan(tiny_config(tmp_path))
    jitter = [s for s in specs if s.estimator.label == "test-jitter[sd=0.1]"]
    a = study.run_unit(jitter[0])
    b = study.run_unit(jitter[0])
    assert a.ok, a.meta.get("error")
    np.testing.assert_array_equal(a.states, b.states)
    c = study.run_unit(jitter[1])  # same trial, the other seed
    assert jitter[1].trial == jitter[0].trial and jitter[1].seed != jitter[0].seed
    assert not np.allclose(a.states, c.states)
    assert set(a.scores) == {"r_hip", "l_hip", "r_knee", "l_knee"}
    t = len(a.time)
    assert a.scores["r_hip"].error.shape == (t, 4)
    assert np.isfinite(a.scores["r_knee"].error[:, 0]).all()


def test_failed_unit_is_recorded_and_the_study_completes(tmp_path):
    doc = tiny_doc(tmp_path)
    doc["estimators"].append({"name": "test-broken"})
    doc["study"]["seeds"] = [0]
    outcome = pipeline.run_study(parse_study(doc, "tiny.toml"))
    trials = Table.read_csv(tmp_path / "trials.csv")
    broken = trials.take(trials["estimator"] == "test-broken")
    assert outcome.failed == 2 and len(broken) == 2
    assert set(broken["status"]) == {"failed"}
    assert all("deliberately broken" in e for e in broken["error"])
    assert set(trials.take(trials["estimator"] != "test-broken")["status"]) == {"ok"}
    report = (tmp_path / "report.md").read_text()
    assert "## Failures" in report and "deliberately broken" in report


def test_tables_have_the_issue_columns(reference_run):
    out, outcome = reference_run
    assert outcome.total == 16 and outcome.failed == 0 and outcome.ran == 16
    frames = Table.read_csv(out / "frames.csv")
    for col in (
        "trial",
        "estimator",
        "params",
        "seed",
        "joint",
        "component",
        "time",
        "estimate",
        "gold",
        "error",
    ):
        assert col in frames.columns
    summary = Table.read_csv(out / "summary.csv")
    for col in ("estimator", "exercise", "side", "joint", "component", "mean", "p25", "p75", "n"):
        assert col in summary.columns
    assert set(summary["exercise"]) == {"back-knee", "side-hip", "all"}
    assert set(summary["side"]) == {"right", "left"}
    assert set(summary["component"]) == {"flexion", "abduction", "rotation", "module"}
    comps = Table.read_csv(out / "comparisons.csv")
    for col in (
        "baseline",
        "estimator",
        "exercise",
        "side",
        "joint",
        "mean_delta",
        "p25",
        "p75",
        "statistic",
        "p_value",
        "n",
    ):
        assert col in comps.columns
    assert "test-jitter[sd=0.1]" in set(comps["estimator"])
    assert "sd=0.1" in set(comps["params"].astype(str))
    trials = Table.read_csv(out / "trials.csv")
    for col in ("trial", "estimator", "status", "lag_s", "error"):
        assert col in trials.columns
    assert any(c.startswith("offset_") for c in trials.columns)
    assert (out / "report.md").is_file() and (out / "provenance.json").is_file()


def test_frame_rows_match_the_units(reference_run):
    out, _ = reference_run
    frames = Table.read_csv(out / "frames.csv")
    config = tiny_config(out)
    spec = study.plan(config)[0]
    unit = load_unit(unit_path(out / "units", spec.unit_id))
    rows = frames.take(
        (frames["trial"] == spec.trial.id)
        & (frames["estimator"] == spec.estimator.label)
        & (frames["seed"] == spec.seed)
        & (frames["side"] == "right")
        & (frames["joint"] == "knee")
        & (frames["component"] == "flexion")
    )
    np.testing.assert_allclose(
        rows["error"], np.rad2deg(unit.scores["r_knee"].error[:, 0]), rtol=1e-5, atol=1e-6
    )
    assert len(rows) == len(unit.time)


def test_local_executor_gives_identical_tables(reference_run, tmp_path):
    out, _ = reference_run
    config = tiny_config(tmp_path)
    pipeline.run_study(config, executor=ExecutorSettings(name="local", workers=2))
    assert_same_study_tables(out, tmp_path)


def test_resume_after_an_interruption_gives_identical_tables(reference_run, tmp_path):
    out, _ = reference_run
    config = tiny_config(tmp_path)

    def stop_after_five(p: study.Progress) -> None:
        if p.done >= 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipeline.run_study(config, progress=stop_after_five)
    saved = sorted((tmp_path / "units").glob("*.npz"))
    assert len(saved) == 5
    # A half-written file left by a killed process is never mistaken for a result.
    (tmp_path / "units" / ".dead.npz.123.tmp").write_bytes(b"partial")
    outcome = pipeline.run_study(config, resume=True)
    assert outcome.skipped == 5 and outcome.ran == 11 and outcome.failed == 0
    assert_same_study_tables(out, tmp_path)


def test_resume_redoes_corrupt_and_failed_units(reference_run, tmp_path):
    out, _ = reference_run
    shutil.copytree(out / "units", tmp_path / "units")
    config = tiny_config(tmp_path)
    specs = study.plan(config)
    unit_path(tmp_path / "units", specs[0].unit_id).write_bytes(b"not a unit file")
    unit_path(tmp_path / "units", specs[1].unit_id).unlink()
    outcome = pipeline.run_study(config, resume=True)
    assert (outcome.ran, outcome.skipped) == (2, 14)
    assert_same_study_tables(out, tmp_path)


def test_missing_units_are_reported_not_dropped(tmp_path):
    config = tiny_config(tmp_path)
    specs = study.plan(config)
    tables = study.build_tables(specs, tmp_path, config)
    assert len(tables.trials) == len(specs)
    assert set(tables.trials["status"]) == {"missing"}
    assert all("--resume" in e for e in tables.trials["error"])


def test_a_changed_config_does_not_reuse_stale_units(reference_run, tmp_path):
    out, _ = reference_run
    shutil.copytree(out / "units", tmp_path / "units")
    doc = tiny_doc(tmp_path)
    doc["data"]["duration_s"] = 2.5
    outcome = pipeline.run_study(parse_study(doc, "tiny.toml"), resume=True)
    assert outcome.skipped == 0 and outcome.ran == 16


def test_units_carry_trial_metadata_and_lag(tmp_path):
    doc = tiny_doc(tmp_path)
    doc["data"]["gold_lag_s"] = 0.25
    doc["data"]["duration_s"] = 6.0  # the knee bends after about 3 s
    doc["data"]["exercises"] = ["back-knee"]
    doc["estimators"] = [{"name": "passthrough"}]
    doc["study"]["seeds"] = [0]
    doc["comparisons"] = {"baselines": []}
    doc["alignment"] = {"lag": "xcorr", "angle": "knee.flexion", "max_lag_s": 0.5}
    config = parse_study(doc, "tiny.toml")
    result = study.run_unit(study.plan(config)[0])
    assert result.ok, result.meta.get("error")
    assert result.meta["exercise"] == "back-knee" and result.meta["exercise_side"] == "right"
    assert abs(result.meta["lag_s"] - 0.25) < 0.02
    assert result.meta["lag_corr"] > 0.9


def test_shipped_paper_synthetic_runs_on_a_tiny_case(tmp_path):
    config = load_study(
        "paper-synthetic",
        [
            "data.duration_s=1.5",
            'data.exercises=["tandem"]',
            "estimators.2.sweep.particles=[16,32]",
            "executor.name=serial",
            "output.figures=false",
        ],
        out=tmp_path,
    )
    assert [e.family for e in config.estimators] == [
        "passthrough",
        "geometric",
        "pf",
        "pf",
        "ukf",
        "dls-ik",
    ]
    outcome = pipeline.run_study(config)
    assert outcome.total == 6
    trials = Table.read_csv(tmp_path / "trials.csv")
    assert list(trials["status"]) == ["ok"] * 6, list(trials["error"])


def test_shipped_ui_prmd_runs_on_a_tiny_case(tmp_path):
    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "ui-prmd"
    if not root.is_dir():
        pytest.skip(f"the UI-PRMD sample is not at {root}")
    config = load_study(
        "ui-prmd",
        [
            f"data.root={root}",
            "data.movements=[6]",
            "data.subjects=[1]",
            "data.repetitions=[1]",
            "executor.name=serial",
            "output.figures=false",
        ],
        out=tmp_path,
    )
    assert config.comparisons[0][0] == "passthrough"
    assert {b for b, _ in config.comparisons} == {"passthrough", "geometric"}
    outcome = pipeline.run_study(config)
    trials = Table.read_csv(tmp_path / "trials.csv")
    n_estimators = len(config.estimators)  # one trial: one unit per estimator
    assert n_estimators == 6
    assert outcome.total == n_estimators
    assert list(trials["status"]) == ["ok"] * n_estimators, list(trials["error"])
    assert np.all(np.abs(trials["lag_s"]) <= 1.5)


def test_executors_are_chosen_by_name_and_pluggable(reference_run, tmp_path):
    from jointbench.estimators.registry import ConfigError
    from jointbench.evaluation.studies import executors

    assert {"serial", "local", "dask"} <= set(executors.names())
    with pytest.raises(ConfigError, match="unknown executor 'cloud'; available: "):
        executors.make_executor(ExecutorSettings(name="cloud"))
    calls = []

    class Reversed(executors.SerialExecutor):
        """Runs units last first: results must not depend on the order."""

        def imap_unordered(self, fn, items):
            for i in reversed(range(len(items))):
                calls.append(i)
                yield i, fn(items[i])

    executors.register_executor("test-reversed", lambda settings: Reversed())
    out, _ = reference_run
    pipeline.run_study(tiny_config(tmp_path), executor=ExecutorSettings(name="test-reversed"))
    assert calls == list(range(15, -1, -1))
    assert_same_study_tables(out, tmp_path)
