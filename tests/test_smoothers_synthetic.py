"""The offline smoothers on the synthetic default (``evaluation/data/synthetic.py``): each
against its own filter, on one forward pass (``stream`` gives the filter's estimates,
``revisions`` the smoothed ones), so the comparison is paired draw for draw.

The margins come from a measurement on the test's data seed (7); the numbers reported in
``docs/smoothers.md`` are from another seed (1), with the command given there.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.scoring import metrics
from jointbench.models.calibration import calibrate_stream, to_observations

pytestmark = pytest.mark.slow

EXERCISES = ("back-knee", "sit-front-knee", "side-hip", "step", "tandem")
JOINTS = ("r_hip", "r_knee", "l_hip", "l_knee")
SEED = 7  # not the reported seed (1)


def flexion_mae_deg(name: str, params: dict, exercises=EXERCISES, seed: int = SEED):
    """Mean over exercises of each joint's flexion MAE (deg): ``{joint: (filter, smoothed)}``,
    and every frame's ``backward_distinct`` diagnostic (NaN-free; empty if none)."""
    errors = {(j, k): [] for j in JOINTS for k in ("filter", "smoothed")}
    distinct = []
    for i, exercise in enumerate(exercises):
        trial = synthetic.make_trial(exercise, seed * 100 + i, duration=8.0)
        cal = calibrate_stream(trial.sensor)
        obs = to_observations(trial.sensor, cal)
        truth = synthetic.true_states(trial)
        est = registry.build(name, params)
        rng = np.random.default_rng(seed)
        filtered = np.array(
            [e.state for e in stream(est, obs.frames(), cal, NoiseModel.paper(), rng)]
        )
        revised = est.revisions()
        assert sorted(revised) == list(range(len(filtered)))
        smoothed = np.array([revised[t].state for t in range(len(filtered))])
        distinct += [r.diagnostics.get("backward_distinct", np.nan) for r in revised.values()]
        for joint in JOINTS:
            gold = metrics.estimated_rotations(truth, joint)
            for kind, states in (("filter", filtered), ("smoothed", smoothed)):
                err = metrics.error_components(
                    joint, metrics.estimated_rotations(states, joint), gold
                )
                errors[(joint, kind)].append(np.nanmean(np.abs(err[:, 0])))
    mae = {
        j: tuple(float(np.rad2deg(np.mean(errors[(j, k)]))) for k in ("filter", "smoothed"))
        for j in JOINTS
    }
    return mae, np.array([d for d in distinct if np.isfinite(d)])


def test_ukf_rts_reduces_hip_and_knee_flexion_error() -> None:
    mae, _ = flexion_mae_deg("ukf-rts", {})
    # Measured on seed 7 (filter -> smoothed, deg): r_hip 2.65 -> 1.84, r_knee 4.79 -> 2.76,
    # l_hip 1.86 -> 1.37, l_knee 2.09 -> 0.99. The margin is half the smallest gain (0.49).
    for joint, (filtered, smoothed) in mae.items():
        assert smoothed < filtered - 0.25, (joint, mae)


@pytest.mark.xfail(
    strict=True,
    reason="FFBSi does not reduce the paper's filter's hip/knee error on the synthetic "
    "default: measured on seed 7 (filter -> smoothed flexion MAE, deg) r_hip 6.13 -> 6.18, "
    "r_knee 15.42 -> 15.37, l_hip 3.71 -> 3.89, l_knee 9.12 -> 9.12. The forward cloud is "
    "degenerate (ESS 1-5 of 512) and in 19 dimensions the backward kernel picks the draw's "
    "own ancestor: the 64 paths go through 1 particle at the median frame "
    "(docs/smoothers.md)",
)
def test_ffbsi_reduces_the_papers_filter_hip_and_knee_flexion_error() -> None:
    mae, _ = flexion_mae_deg("pf-ffbsi", {})
    for joint, (filtered, smoothed) in mae.items():
        assert smoothed < filtered - 0.25, (joint, mae)


def test_the_exact_backward_paths_collapse_and_the_blocked_ones_less() -> None:
    # The mechanism behind the xfail above, on one exercise and one forward pass each
    # (256 particles). Measured on seed 7, back-knee: the exact kernel's 64 paths go
    # through 1 particle at the median frame; the joint-blocked kernel's through 3.6 per
    # joint, still few: it cannot be more diverse than the forward weights (ESS 1-5).
    exact = flexion_mae_deg("pf-ffbsi", {"particles": 256}, ("back-knee",))[1]
    blocked = flexion_mae_deg(
        "pf-ffbsi", {"particles": 256, "backward_blocks": "joints"}, ("back-knee",)
    )[1]
    assert len(exact) == len(blocked) == 240
    assert np.median(exact) <= 2.0, np.median(exact)
    assert np.median(blocked) > np.median(exact) + 1.0, (np.median(blocked), np.median(exact))
