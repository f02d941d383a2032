"""The verdict in a study folder: tables, the report's opening, seeds, precision, config."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from jointbench.estimators.registry import ConfigError
from jointbench.evaluation import pipeline
from jointbench.evaluation.scoring import verdict
from jointbench.evaluation.studies import analysis, results
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import tiny_study_doc as tiny_doc

pytestmark = pytest.mark.usefixtures("standin_estimators")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Two synthetic trials of one subject, seeds 0 and 1, Benjamini–Hochberg."""
    out = tmp_path_factory.mktemp("verdict")
    doc = tiny_doc(out, comparisons={"baselines": ["test-still"], "correction": "fdr_bh"})
    outcome = pipeline.run_study(parse_study(doc, "tiny.toml"))
    assert outcome.failed == 0
    return out


def _read(out, name):
    return Table.read_csv(out / analysis.DERIVED_FILES[name], text=analysis.DERIVED_TEXT[name])


def test_verdict_csv_has_exactly_the_issue_columns(study):
    with (study / "verdict.csv").open() as f:
        header = next(csv.reader(f))
    assert header == [
        "baseline", "estimator", "joint", "component", "mean_delta", "ci_low", "ci_high",
        "statistic", "p", "p_adjusted", "unit", "n_subjects", "n_repetitions", "method",
    ]  # fmt: skip
    table = _read(study, "verdict")
    assert set(table["baseline"].tolist()) == {"test-still"}
    # One subject: no subject-level p; the repetition-level rows carry the test.
    assert set(table["n_subjects"].tolist()) == {1}
    assert np.all(np.isnan(table["p"][table["unit"] == "subject"].astype(float)))
    assert np.any(table["unit"] == "repetition")


def test_report_opens_with_the_verdict_and_states_the_design(study):
    text = (study / "report.md").read_text()
    first_section = text.split("\n## ")[1]
    assert first_section.startswith("Verdict")
    assert "1 subject, 2 exercises, 2 repetitions (trials)" in first_section
    assert "Each repetition is a different exercise" in first_section
    assert "frames" in first_section and "Fewer than 5 subjects" in first_section
    assert "p (Benjamini–Hochberg)" in first_section and "In words:" in first_section
    assert text.index("## Verdict") < text.index("## Per-frame comparisons, as in the paper")


def test_deterministic_estimator_counted_once_stochastic_over_seeds(study):
    subjects = _read(study, "subjects")
    still = subjects.take(subjects["estimator"] == "test-still")
    jitter = subjects.take(subjects["estimator"] != "test-still")
    passthrough = subjects.take(subjects["estimator"] == "passthrough")
    assert set(still["n_seeds"].tolist()) == {1}
    assert set(passthrough["n_seeds"].tolist()) == {1}  # deterministic too
    noisy = jitter.take(np.char.startswith(jitter["estimator"].astype(str), "test-jitter"))
    assert set(noisy["n_seeds"].tolist()) == {2}
    assert np.all(np.isfinite(noisy["mc_se_mae"][noisy["component"] == "flexion"].astype(float)))


def test_frames_csv_keeps_full_precision(study):
    frames = Table.read_csv(study / "frames.csv", text=analysis.TEXT_COLUMNS["frames"])
    # The scored rows, as every statistic reads them (estimate-only rows have no error).
    per_seed = verdict.repetition_metrics(results.scored_frames(frames))
    saved = _read(study, "repetition_metrics")
    # Recomputed from the file, the metrics are those computed in memory (to 6 digits
    # only because repetition_metrics.csv itself is written with 6).
    np.testing.assert_allclose(per_seed["mae"].astype(float), saved["mae"], rtol=1e-5)
    with (study / "frames.csv").open() as f:
        reader = csv.DictReader(f)
        digits = max(
            len(r["error"].replace("-", "").replace(".", ""))
            for _, r in zip(range(200), reader, strict=False)
        )
    assert digits > 7


def test_correction_key_is_declared(tmp_path):
    doc = tiny_doc(tmp_path, comparisons={"baselines": ["test-still"], "correction": "bonf"})
    with pytest.raises(ConfigError, match="correction"):
        parse_study(doc, "tiny.toml")
    ok = parse_study(tiny_doc(tmp_path), "tiny.toml")
    assert ok.resolved["comparisons"]["correction"] == "holm"
