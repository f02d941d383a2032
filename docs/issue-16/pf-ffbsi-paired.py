"""Paired on/off CPU time of the FFBSi smoother's changes, in one process.

"on" is this tree's ``jointbench/estimators/pf/ffbsi.py``; "off" is another tree's copy of
the same file (e.g. main's HEAD, extracted with ``git archive``), loaded as a separate
module and swapped in as the smoother class, so both run the same forward filter in the
same process, alternating (on/off, then off/on) round after round. Each run is
``base.run`` over the bench's recording (``jointbench bench``: synthetic side-hip, seed
2014, 30 Hz) with the trained noise model, and is split into the forward pass
(``stream``) and the smoother (``revisions``), by ``time.process_time``. The plain
filter (``pf`` with the config's forward hyperparameters) is timed in each round too.
Every "on" run's states are compared bit for bit with the paired "off" run's.

Usage::

    python docs/issue-16/pf-ffbsi-paired.py OFF_TREE ROUNDS CONFIG.toml ...

Run it single-threaded and pinned, as ``jointbench bench`` runs (BLAS threads that
spin count as CPU time): prefix ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
MKL_NUM_THREADS=1 taskset -c 0``.
"""

from __future__ import annotations

import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import ffbsi_filter
from jointbench.evaluation.benchmark import make_recording

FRAMES = 600
SEED = 2014
NOISE = "configs/noise/uiprmd-s01.toml"


def _load_off(tree: str):
    path = Path(tree) / "jointbench" / "estimators" / "pf" / "ffbsi.py"
    spec = importlib.util.spec_from_file_location("ffbsi_off", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.BackwardSimulationSmoother


def _timed(name, params, recording, noise, smoother_class):
    """(forward s, smoother s, states) of one run, CPU time."""
    ffbsi_filter.BackwardSimulationSmoother = smoother_class
    est = registry.build(name, params)
    rng = np.random.default_rng(SEED)
    t0 = time.process_time()
    streamed = list(
        base.stream(est, recording.observations.frames(), recording.calibration, noise, rng)
    )
    t1 = time.process_time()
    revised = est.revisions()
    t2 = time.process_time()
    states = np.array([revised.get(t, e).state for t, e in enumerate(streamed)])
    return t1 - t0, t2 - t1, states


def _filter_only(params, recording, noise):
    forward = {k: v for k, v in params.items() if k != "trajectories"}
    est = registry.build("pf", forward)
    t0 = time.process_time()
    base.run(est, recording.observations, recording.calibration, noise, np.random.default_rng(SEED))
    return time.process_time() - t0


def main(off_tree: str, rounds: int, configs: list[str]) -> None:
    on_class = ffbsi_filter.BackwardSimulationSmoother
    off_class = _load_off(off_tree)
    recording = make_recording(FRAMES, SEED)
    noise = NoiseModel.load(NOISE)
    for path in configs:
        name, label, params = registry.load_config(path)
        for cls in (on_class, off_class):  # untimed: numba's first calls
            _timed(name, params, recording, noise, cls)
        per = {"on": [], "off": [], "pf": []}
        for r in range(rounds):
            order = ("on", "off") if r % 2 == 0 else ("off", "on")
            got = {}
            for case in order:
                cls = on_class if case == "on" else off_class
                got[case] = _timed(name, params, recording, noise, cls)
                per[case].append(got[case][:2])
            per["pf"].append((_filter_only(params, recording, noise), 0.0))
            same = np.array_equal(got["on"][2].view(np.uint64), got["off"][2].view(np.uint64))
            print(
                f"{label} round {r}: on {sum(got['on'][:2]):.3f} s, off "
                f"{sum(got['off'][:2]):.3f} s, states bit-identical {same}",
                flush=True,
            )
        for case in ("on", "off", "pf"):
            fwd = statistics.median(f for f, _ in per[case]) / FRAMES * 1e3
            smo = statistics.median(s for _, s in per[case]) / FRAMES * 1e3
            tot = statistics.median(f + s for f, s in per[case]) / FRAMES * 1e3
            print(
                f"{label} {case}: forward {fwd:.3f} ms/frame, smoother {smo:.3f}, total "
                f"{tot:.3f} ({1e3 / tot:.0f} frames/s CPU), median of {rounds}"
            )
        ratios = [sum(off) / sum(on) for on, off in zip(per["on"], per["off"], strict=True)]
        print(
            f"{label} off/on total CPU, paired: median {statistics.median(ratios):.2f} "
            f"(min {min(ratios):.2f}, max {max(ratios):.2f})"
        )
    ffbsi_filter.BackwardSimulationSmoother = on_class


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])
