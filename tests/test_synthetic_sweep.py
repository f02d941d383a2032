"""Speed and amplitude scales of the synthetic exercises (issue 15's sweep)."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.evaluation.data import synthetic
from jointbench.evaluation.studies import sources
from jointbench.evaluation.studies.config import parse_study
from jointbench.types.errors import ConfigError, SyntheticError


def _knee(trial) -> np.ndarray:
    return np.rad2deg(trial.gold.angles["r_knee"][:, 0])


def test_amplitude_scales_the_excursion_and_speed_stretches_the_cycle() -> None:
    kw = {"duration": 12.0, "sway": 0.0}
    base = synthetic.make_trial("back-knee", 7, **kw)
    half = synthetic.make_trial("back-knee", 7, amplitude_scale=0.5, **kw)
    slow = synthetic.make_trial("back-knee", 7, speed_scale=0.5, **kw)
    standing = synthetic._STANDING["r_knee"]
    # Same draws (seed), half the excursion from the base posture.
    assert _knee(half).max() - standing == pytest.approx(0.5 * (_knee(base).max() - standing))
    # Half speed: the first peak comes later, by the cycle's rise time, at the same height.
    t = base.gold.time
    first_peak = lambda k: t[np.argmax(k > standing + 0.95 * (k.max() - standing))]  # noqa: E731
    assert first_peak(_knee(slow)) - first_peak(_knee(base)) > 0.7
    assert _knee(slow).max() == pytest.approx(_knee(base).max(), rel=0.1)

    # Fewer cycles fit in the same duration.
    def crossings(k):
        return int(np.sum(np.diff((k > 45.0).astype(int)) == 1))

    assert crossings(_knee(slow)) < crossings(_knee(base))
    with pytest.raises(SyntheticError, match="amplitude_scale"):
        synthetic.make_trial("back-knee", 7, amplitude_scale=1.5)
    with pytest.raises(SyntheticError, match="speed_scale"):
        synthetic.make_trial("back-knee", 7, speed_scale=0.0)


def _doc(**data) -> dict:
    return {
        "data": {"source": "synthetic", "exercises": ["back-knee"], **data},
        "estimators": ["passthrough"],
    }


def test_a_sweep_makes_one_trial_per_condition_and_keeps_default_ids() -> None:
    plain = parse_study(_doc(), "s.toml")
    assert [k.id for k in sources.trial_keys(plain.data)] == ["synthetic-back-knee-01"]
    swept = parse_study(_doc(speed_scale=[0.5, 2.0], amplitude_scale=0.5), "s.toml")
    keys = sources.trial_keys(swept.data)
    assert [k.id for k in keys] == [
        "synthetic-back-knee@v0.5a0.5-01",
        "synthetic-back-knee@v2a0.5-01",
    ]
    trial = sources.load_trial(swept.data, keys[0])
    assert trial.id == keys[0].id and trial.meta.exercise == "back-knee@v0.5a0.5"
    # Conditions hash differently (the locator holds the scales).
    assert sources.identity(swept.data, keys[0]) != sources.identity(swept.data, keys[1])
    with pytest.raises(ConfigError, match="amplitude_scale"):
        parse_study(_doc(amplitude_scale=[1.0, 2.0]), "s.toml")
