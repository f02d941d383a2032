"""cProfile of one 600-frame run of an FFBSi config (side-hip, 20 s at 30 Hz, seed 3).

One untimed run first (numba's first calls), then the profiled one; prints the top 25 by
cumulative time and the callees of the smoother's stages.

Usage: ``python docs/issue-16/pf-ffbsi-profile.py CONFIG.toml``
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import run
from jointbench.evaluation.data import synthetic
from jointbench.models.calibration import calibrate_stream, to_observations


def main(path: str) -> None:
    name, _label, params = registry.load_config(path)
    trial = synthetic.make_trial("side-hip", 3, duration=20.0)
    cal = calibrate_stream(trial.sensor)
    obs = to_observations(trial.sensor, cal)
    noise = synthetic.default_noise_model()
    run(registry.build(name, params), obs, cal, noise, np.random.default_rng(1))
    est = registry.build(name, params)
    t0 = time.perf_counter()
    profile = cProfile.Profile()
    profile.enable()
    run(est, obs, cal, noise, np.random.default_rng(1))
    profile.disable()
    print("frames", len(obs.time), "wall s (profiled)", round(time.perf_counter() - t0, 3))
    stats = pstats.Stats(profile)
    stats.sort_stats("cumulative").print_stats(25)
    stats.print_callees("backward_simulation|smooth")


if __name__ == "__main__":
    main(sys.argv[1])
