"""Σy from motion residuals against the marker joint centres (issue 15), on the sample."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.studies import crossval, sources
from jointbench.evaluation.studies.config import UIPRMDData, parse_study
from jointbench.evaluation.training import motion_noise
from jointbench.types.errors import TrainingError

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO.parent / "shared" / "data" / "ui-prmd"

pytestmark = pytest.mark.skipif(
    not (SAMPLE / "Segmented Movements").is_dir(),
    reason=f"UI-PRMD sample not found at {SAMPLE} (expected next to the repository)",
)


def _trials(n: int = 3):
    data = UIPRMDData(root=SAMPLE.resolve(), movements=(2,), subjects=(2,), gold="markers")
    return [sources.load_trial(data, k) for k in sources.trial_keys(data)[:n]]


def test_the_lag_follows_a_known_shift_of_the_marker_clock() -> None:
    trial = _trials(1)[0]
    base = motion_noise.trial_residuals(trial)
    shifted_gold = dataclasses.replace(trial.gold, time=trial.gold.time + 0.3)
    shifted = motion_noise.trial_residuals(dataclasses.replace(trial, gold=shifted_gold))
    # Times are relative to each clock's start, so shift the *content* instead:
    # drop the first 0.3 s of markers and the lag must move by -0.3 s.
    k = int(round(0.3 * 100))
    cut = dataclasses.replace(
        trial.gold,
        time=trial.gold.time[k:],
        markers={m: v[k:] for m, v in trial.gold.markers.items()},
        rotations={j: v[k:] for j, v in trial.gold.rotations.items()},
        angles={j: v[k:] for j, v in trial.gold.angles.items()},
    )
    moved = motion_noise.trial_residuals(dataclasses.replace(trial, gold=cut))
    assert shifted.lag_s == pytest.approx(base.lag_s, abs=1e-9)
    assert moved.lag_s == pytest.approx(base.lag_s - 0.3, abs=1.5 / 30)
    assert abs(base.lag_s) < 0.5
    # Misaligned residuals are larger than aligned ones.
    assert np.var(base.residuals, 0).sum() < 0.8 * _var_at_lag(trial, base.lag_s + 0.5)


def _var_at_lag(trial, lag: float) -> float:
    """Residual variance with the markers advanced by ``lag`` s and no lag search."""
    k = int(round(lag * 100))
    g = trial.gold
    cut = dataclasses.replace(
        g,
        time=g.time[k:],
        markers={m: v[k:] for m, v in g.markers.items()},
        rotations={j: v[k:] for j, v in g.rotations.items()},
        angles={j: v[k:] for j, v in g.angles.items()},
    )
    r = motion_noise.trial_residuals(dataclasses.replace(trial, gold=cut), max_lag_s=1e-6)
    return float(np.var(r.residuals, 0).sum())


def test_motion_sigma_y_replaces_the_static_one_and_says_so() -> None:
    trials = _trials(3)
    est = motion_noise.estimate_motion_obs_cov(trials)
    assert est.n_trials == 3 and est.cov.shape == (36, 36)
    assert np.all(np.linalg.eigvalsh(est.cov) > 0)
    model = motion_noise.with_motion_obs_cov(NoiseModel.paper(), trials)
    np.testing.assert_allclose(model.obs_cov, est.cov)
    np.testing.assert_allclose(model.step_sd, NoiseModel.paper().step_sd)
    assert "motion frames of 3 trial(s)" in model.source
    no_markers = dataclasses.replace(
        trials[0], gold=dataclasses.replace(trials[0].gold, markers={})
    )
    with pytest.raises(TrainingError, match="raw markers"):
        motion_noise.trial_residuals(no_markers)


def test_a_study_trains_its_folds_on_motion_residuals() -> None:
    doc = {
        "data": {"source": "ui-prmd", "root": str(SAMPLE), "movements": [2], "gold": "markers"},
        "training": {"scheme": "leave-subject-out", "obs_source": "motion-markers"},
        "estimators": [{"name": "geometric", "noise": "trained"}],
    }
    models = crossval.train_folds(parse_study(doc, "m.toml"))
    for subject, m in models.items():
        assert "motion frames" in m.noise.model.source
        assert m.static_ids == ()  # motion Σy reads no static trial
        assert all(f"_{subject}_" not in t for t in m.cyclic_ids)
