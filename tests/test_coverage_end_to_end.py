"""End to end (issue 15): a tiny synthetic study whose filters report intervals writes
``coverage.csv``, and its cells are the fractions the per-frame intervals in
``frames.csv`` give, recomputed here independently of :mod:`jointbench.evaluation.scoring.coverage`.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.evaluation import pipeline
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.tables import Table

pytestmark = pytest.mark.slow  # the study fixture: about 11 s

COVERAGE_COLUMNS = [
    "estimator",
    "joint",
    "component",
    "subject",
    "n_frames",
    "coverage",
    "coverage_frames",
    "width_deg",
    "nominal",
]


@pytest.fixture(scope="module")
def tiny_interval_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("coverage-e2e")
    doc = {
        "study": {"name": "coverage-e2e", "seeds": [0]},
        "data": {
            "source": "synthetic",
            "seed": 3,
            "exercises": ["back-knee", "side-hip"],
            "duration_s": 3.0,
        },
        "estimators": [
            {"name": "passthrough"},  # reports no interval: no coverage row
            {"name": "ukf"},
            {"name": "ukf-rts"},  # offline: its intervals come from the revisions
            {"name": "pf-ffbsi", "params": {"particles": 64, "trajectories": 16}},
        ],
        "comparisons": {"baselines": ["passthrough"]},
        "alignment": {"lag": "none", "offset": "none"},
        "scoring": {"joints": ["r_hip", "r_knee"]},
        "executor": {"name": "serial"},
        "output": {"dir": str(out), "timeseries": 0, "figures": False},
    }
    pipeline.run_study(parse_study(doc, "coverage-e2e.toml"))
    return out


def _inside_deg(gold: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each gold angle (deg) is in [lower, upper], the interval read on the circle."""
    return np.mod(gold - lower, 360.0) <= (upper - lower)


def test_coverage_csv_has_its_columns_and_fractions(tiny_interval_study) -> None:
    cov = Table.read_csv(tiny_interval_study / "coverage.csv")
    assert list(cov.columns) == COVERAGE_COLUMNS
    assert set(cov["estimator"]) == {"ukf", "ukf-rts", "pf-ffbsi"}  # not the passthrough
    frac = np.asarray(cov["coverage"], float)
    assert np.all((frac >= 0) & (frac <= 1)), frac
    assert np.all(np.asarray(cov["nominal"], float) == 0.9)
    assert np.all(np.asarray(cov["n_frames"], int) > 0)
    assert np.all(np.asarray(cov["width_deg"], float) > 0)
    # Every filter gets hip and knee flexion rows, per subject and pooled ("all").
    keys = set(zip(cov["estimator"], cov["joint"], cov["component"], cov["subject"], strict=True))
    for est in ("ukf", "ukf-rts", "pf-ffbsi"):
        for joint in ("hip", "knee"):
            assert (est, joint, "flexion", "all") in keys, (est, joint)


@pytest.mark.parametrize("estimator", ["ukf", "ukf-rts", "pf-ffbsi"])
def test_one_coverage_cell_is_recomputed_from_frames_csv(tiny_interval_study, estimator) -> None:
    frames = Table.read_csv(tiny_interval_study / "frames.csv")
    cov = Table.read_csv(tiny_interval_study / "coverage.csv")
    est = np.asarray(frames["estimator"], object)
    comp = np.asarray(frames["component"], object)
    joint = np.asarray(frames["joint"], object)
    rows = (est == estimator) & (comp == "flexion") & np.char.endswith(joint.astype(str), "knee")
    gold = np.asarray(frames["gold"], float)[rows]
    lower = np.asarray(frames["lower"], float)[rows]
    upper = np.asarray(frames["upper"], float)[rows]
    ok = np.isfinite(gold) & np.isfinite(lower) & np.isfinite(upper)
    assert ok.sum() > 50  # two 3 s trials at 30 Hz, the calibration frames aside
    expected = float(np.mean(_inside_deg(gold[ok], lower[ok], upper[ok])))
    cell = (
        (np.asarray(cov["estimator"], object) == estimator)
        & (np.asarray(cov["joint"], object) == "knee")
        & (np.asarray(cov["component"], object) == "flexion")
        & (np.asarray(cov["subject"], object) == "all")
    )
    assert cell.sum() == 1
    assert int(np.asarray(cov["n_frames"], int)[cell][0]) == int(ok.sum())
    assert float(np.asarray(cov["coverage_frames"], float)[cell][0]) == pytest.approx(expected)
    # The mean width is the per-frame intervals' too (coverage.csv keeps 4 decimals).
    width = float(np.mean(upper[ok] - lower[ok]))
    assert float(np.asarray(cov["width_deg"], float)[cell][0]) == pytest.approx(width, abs=1e-4)
