"""Where the exact FFBSi backward pass's time goes, per frame (round 3).

Wraps the two compiled calls of :func:`jointbench.models.kernels.backward.exact_backward_pass`
(``_exact_logits``: the distinct targets' densities and backward log-weights;
``_exact_draws``: the running sums and every path's draw) and the smoother's stages, then
runs ``pf-real-ffbsi`` over the bench's recording (600 frames, seed 2014) with the trained
noise model, three times. Wall clock, µs a frame.

Usage::

    OPENBLAS_NUM_THREADS=1 taskset -c 0 python docs/issue-16/pf-ffbsi-round3-split.py [CONFIG]
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

import jointbench.estimators.pf.ffbsi as ffbsi
import jointbench.models.kernels.backward as backward
from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.benchmark import make_recording

FRAMES = 600
CONFIG = sys.argv[1] if len(sys.argv) > 1 else "configs/estimators/pf-real-ffbsi.toml"
totals: dict[str, float] = {}
counts: dict[str, float] = {}


def timed(owner, attr: str, key: str, count=None) -> None:
    original = getattr(owner, attr)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        result = original(*args, **kwargs)
        totals[key] = totals.get(key, 0.0) + time.perf_counter() - start
        if count is not None:
            for name, value in count(result).items():
                counts[name] = counts.get(name, 0.0) + value
        return result

    setattr(owner, attr, wrapper)


timed(backward, "_exact_logits", "logits", lambda r: {"targets": r[0], "listed": r[1], "calls": 1})
timed(backward, "_exact_draws", "draws")
timed(ffbsi, "backward_simulation", "backward pass")
timed(ffbsi.BackwardSimulationSmoother, "smooth", "output stage (with the pass)")
timed(ffbsi.BackwardSimulationSmoother, "revise", "revise")

recording = make_recording(FRAMES, 2014)
recording = replace(recording, noise_model=NoiseModel.load("configs/noise/uiprmd-s01.toml"))
name, _label, params = registry.load_config(CONFIG)
for round_ in range(3):
    totals.clear()
    counts.clear()
    estimator = registry.build(name, params)
    start = time.perf_counter()
    base.run(
        estimator,
        recording.observations,
        recording.calibration,
        recording.noise_model,
        np.random.default_rng(2014),
    )
    total = time.perf_counter() - start
    calls = counts.get("calls", 1.0)
    parts = ", ".join(f"{key} {value / FRAMES * 1e6:.1f}" for key, value in totals.items())
    print(
        f"round {round_}: total {total / FRAMES * 1e6:.0f} µs a frame; {parts}; "
        f"{counts.get('targets', 0) / calls:.2f} distinct targets and "
        f"{counts.get('listed', 0) / calls:.0f} entries exponentiated a frame",
        flush=True,
    )
