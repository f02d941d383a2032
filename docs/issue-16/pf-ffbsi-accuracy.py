"""Exact FFBSi against the MCMC backward kernel: hip and knee flexion error, paired.

For each shipped FFBSi config (``pf-ffbsi``, ``pf-real-ffbsi``: 512 particles, 64
trajectories) and seed, one forward pass per synthetic exercise (the five of
``tests/test_smoothers_synthetic.py``, 8 s at 30 Hz, the synthetic generator's noise
model), then four backward passes from the same stored clouds: exact, and MCMC with
K = 1, 2, 5. The unit is the seed: its value is the mean over exercises and the four
joints (r/l hip, r/l knee) of the flexion MAE (deg). Prints per variant the mean and SD
over seeds, the paired difference to exact (mean, 95% CI), Welch's p and the backward
pass's CPU time per frame.

Usage: ``python docs/issue-16/pf-ffbsi-accuracy.py [--seeds 6]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import stats

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.pf.ffbsi import backward_simulation
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.scoring import metrics
from jointbench.models.calibration import calibrate_stream, to_observations

CONFIGS = Path(__file__).resolve().parents[2] / "jointbench" / "configs" / "estimators"
EXERCISES = ("back-knee", "sit-front-knee", "side-hip", "step", "tandem")
JOINTS = ("r_hip", "r_knee", "l_hip", "l_knee")
VARIANTS = {"exact": 0, "mcmc K=1": 1, "mcmc K=2": 2, "mcmc K=5": 5}


def flexion_mae(states: np.ndarray, truth: np.ndarray) -> float:
    """Mean over JOINTS of the flexion MAE (deg)."""
    out = []
    for joint in JOINTS:
        gold = metrics.estimated_rotations(truth, joint)
        err = metrics.error_components(joint, metrics.estimated_rotations(states, joint), gold)
        out.append(np.nanmean(np.abs(err[:, 0])))
    return float(np.rad2deg(np.mean(out)))


def one_seed(config: str, seed: int) -> tuple[dict[str, float], dict[str, float]]:
    """Per variant: the seed's error (deg) and backward CPU time per frame (ms)."""
    name, _label, params = registry.load_config(CONFIGS / f"{config}.toml")
    # The MCMC setting only makes the forward pass keep its ancestors (tested: the same
    # forward draws as exact); every variant below draws from the same stored clouds.
    params = {**params, "backward": "mcmc", "mcmc_steps": 1}
    noise = synthetic.default_noise_model()
    errors = {v: [] for v in VARIANTS}
    cpu = {v: 0.0 for v in VARIANTS}
    frames = 0
    for i, exercise in enumerate(EXERCISES):
        trial = synthetic.make_trial(exercise, seed * 100 + i, duration=8.0)
        cal = calibrate_stream(trial.sensor)
        obs = to_observations(trial.sensor, cal)
        truth = synthetic.true_states(trial)
        est = registry.build(name, params)
        for _ in stream(est, obs.frames(), cal, noise, np.random.default_rng(seed)):
            pass
        smoother = est.components_.smoother
        particles, log_weights, ancestors = smoother.forward_record
        frames += len(particles)
        m = smoother.n_trajectories
        equal = np.full(m, 1.0 / m)
        for k, (variant, steps) in enumerate(VARIANTS.items()):
            rng = np.random.default_rng([seed, i, k])
            t0 = time.process_time()
            paths = backward_simulation(
                particles,
                log_weights,
                smoother.step_sd,
                m,
                rng,
                smoother.compiled,
                ancestors=ancestors if steps else None,
                mcmc_steps=steps,
            ).paths
            cpu[variant] += time.process_time() - t0
            states = np.array([smoother.weighted_mean(p, equal) for p in paths])
            errors[variant].append(flexion_mae(states, truth))
    return (
        {v: float(np.mean(e)) for v, e in errors.items()},
        {v: 1e3 * c / frames for v, c in cpu.items()},
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--configs", nargs="+", default=["pf-ffbsi", "pf-real-ffbsi"])
    args = parser.parse_args()
    for config in args.configs:
        per_seed = [one_seed(config, seed) for seed in range(1, args.seeds + 1)]
        exact = np.array([e["exact"] for e, _ in per_seed])
        print(f"\n{config}: {args.seeds} seeds x {len(EXERCISES)} exercises, hip+knee flexion MAE")
        print(
            "variant    | mean deg | SD    | paired diff vs exact [95% CI] | Welch p "
            "| backward ms/frame"
        )
        for variant in VARIANTS:
            e = np.array([s[variant] for s, _ in per_seed])
            ms = np.mean([c[variant] for _, c in per_seed])
            d = e - exact
            half = (
                stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
                if len(d) > 1
                else np.nan
            )
            p = stats.ttest_ind(e, exact, equal_var=False).pvalue if variant != "exact" else np.nan
            print(
                f"{variant:10s} | {e.mean():8.3f} | {e.std(ddof=1):5.3f} | "
                f"{d.mean():+.3f} [{d.mean() - half:+.3f}, {d.mean() + half:+.3f}] | "
                f"{p:7.3f} | {ms:6.3f}"
            )
        print("per seed:", {v: [round(s[v], 3) for s, _ in per_seed] for v in VARIANTS})


if __name__ == "__main__":
    main()
