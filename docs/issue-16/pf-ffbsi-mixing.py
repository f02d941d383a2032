"""How far the MCMC backward kernel is from the exact one as K grows (one forward pass).

For each config and the first two exercises of ``pf-ffbsi-accuracy.py`` (seed 1), one
forward pass, then the exact backward pass and MCMC ones with K = 1, 5, 50, 400; prints
the hip+knee flexion MAE (deg), the accepted fraction of MH moves and the distinct
particles per frame among the 64 paths.

Usage: ``python docs/issue-16/pf-ffbsi-mixing.py pf-real-ffbsi pf-ffbsi``
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.pf.ffbsi import backward_simulation
from jointbench.evaluation.data import synthetic
from jointbench.models.calibration import calibrate_stream, to_observations

_spec = importlib.util.spec_from_file_location(
    "accuracy", Path(__file__).with_name("pf-ffbsi-accuracy.py")
)
accuracy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(accuracy)


def main(configs: list[str]) -> None:
    for config in configs:
        name, _label, params = registry.load_config(accuracy.CONFIGS / f"{config}.toml")
        params = {**params, "backward": "mcmc", "mcmc_steps": 1}
        for i, exercise in enumerate(accuracy.EXERCISES[:2]):
            trial = synthetic.make_trial(exercise, 100 + i, duration=8.0)
            cal = calibrate_stream(trial.sensor)
            obs = to_observations(trial.sensor, cal)
            truth = synthetic.true_states(trial)
            est = registry.build(name, params)
            noise = synthetic.default_noise_model()
            rng = np.random.default_rng(1)
            filtered = np.array([e.state for e in stream(est, obs.frames(), cal, noise, rng)])
            smoother = est.components_.smoother
            particles, log_weights, ancestors = smoother.forward_record
            m = smoother.n_trajectories
            equal = np.full(m, 1.0 / m)
            ess = np.mean([1.0 / np.sum(np.exp(2 * lw)) for lw in log_weights])
            print(
                f"{config} {exercise}: filter {accuracy.flexion_mae(filtered, truth):.3f} deg,"
                f" mean ESS {ess:.1f}"
            )
            for k in (0, 1, 5, 50, 400):
                drawn = backward_simulation(
                    particles,
                    log_weights,
                    smoother.step_sd,
                    m,
                    np.random.default_rng(k),
                    smoother.compiled,
                    ancestors=ancestors if k else None,
                    mcmc_steps=k,
                )
                states = np.array([smoother.weighted_mean(p, equal) for p in drawn.paths])
                print(
                    f"  K={k:3d} ({'exact' if k == 0 else 'mcmc'}): "
                    f"{accuracy.flexion_mae(states, truth):.3f} deg, accepted "
                    f"{np.nanmean(drawn.accepted):.4f}, distinct {np.mean(drawn.distinct):.2f}"
                )


if __name__ == "__main__":
    main(sys.argv[1:])
