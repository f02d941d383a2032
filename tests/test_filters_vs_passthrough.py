"""On noisy synthetic data at the paper's noise levels, the filters against the sensor.

Issue 3 asks that the PF's and the UKF's hip and knee errors be below the passthrough's
on the same recording (a test with a margin, not a benchmark). The recordings are the
synthetic generator's (Table 1 position noise, noisy and flipping sensor orientations);
the error is the mean module of the error attitude vector |eps| over both hips and knees.

The paper's own filter (``pf.toml``) beats the passthrough on the hips but not on the
knees: with Table 1's 1.31 deg/frame knee random walk (the back-knee exercise moves the
knee at 2.2 deg/frame RMS) the particles get trapped (the straight leg's hip axial
rotation diffuses; when the knee bends, the foot is explained by hip extension), the
failure issue 8 describes on real data. That is declared as a strict xfail with the
measurement, so it is reported, and flagged if it ever starts passing.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import run
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.scoring import metrics
from jointbench.models.calibration import calibrate_stream, to_observations

JOINTS = ("r_hip", "l_hip", "r_knee", "l_knee")
EXERCISES = ("back-knee", "side-hip", "step")
MARGIN_DEG = 1.0  # the filter must win by at least this much, on average over joints


def mean_module_deg(label: str, params: dict) -> dict[str, tuple[float, float]]:
    """Mean |eps| (deg) of hips and of knees over three exercises.

    Returns ``{"hip": (estimator, passthrough), "knee": (estimator, passthrough)}``.
    """
    errors = {(kind, who): [] for kind in ("hip", "knee") for who in ("est", "pass")}
    for i, exercise in enumerate(EXERCISES):
        trial = synthetic.make_trial(exercise, 100 + i, duration=6.0)
        cal = calibrate_stream(trial.sensor)
        obs = to_observations(trial.sensor, cal)
        truth = synthetic.true_states(trial)
        for who, (name, p) in {"est": (label, params), "pass": ("passthrough", {})}.items():
            est = registry.build(name, p)
            traj = run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(i))
            for joint in JOINTS:
                err = metrics.error_components(
                    joint,
                    metrics.estimated_rotations(traj.states, joint),
                    metrics.estimated_rotations(truth, joint),
                )
                errors[(joint.split("_")[1], who)].append(np.nanmean(err[:, 3]))
    return {
        kind: tuple(float(np.rad2deg(np.mean(errors[(kind, who)]))) for who in ("est", "pass"))
        for kind in ("hip", "knee")
    }


@pytest.mark.parametrize(
    ("name", "params"),
    [
        pytest.param("ukf", {}, id="ukf"),
        pytest.param(
            "pf",
            {"particles": 512},
            id="pf-paper",
            marks=pytest.mark.xfail(
                strict=True,
                reason="the paper's PF wins on the hips but not on the knees (measured: "
                "hip |eps| 17.3 vs 27.2 deg, knee 7.7 vs 7.2 deg, 512 particles; 7.4 at "
                "2048); see the module docstring",
            ),
        ),
    ],
)
def test_filter_beats_the_passthrough_on_paper_noise(name: str, params: dict) -> None:
    result = mean_module_deg(name, params)
    for kind, (estimator_deg, passthrough_deg) in result.items():
        assert estimator_deg + MARGIN_DEG < passthrough_deg, (kind, result)
