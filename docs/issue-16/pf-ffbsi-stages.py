"""CPU time per frame of what the FFBSi smoother adds around the forward filter.

On the bench's recording (synthetic side-hip, seed 2014, 600 frames at 30 Hz) with the
trained noise model, per config, ROUNDS rounds (the first untimed), each case in turn:

* ``pf``: the plain filter with the config's forward hyperparameters, ``stream`` only;
* ``ffbsi``: the smoother's forward pass (``stream``: the filter plus ``revise``'s copies
  of the clouds and the streamed estimates' extra diagnostics);
* ``ffbsi-no-revise``: the same with ``revise`` storing nothing (to attribute its cost);
* the output stage: ``smooth`` again once the backward paths are drawn (the per-frame
  manifold means, covariances and ``Estimate`` objects), without intervals and with the
  90% intervals of four joints.

Usage: ``python docs/issue-16/pf-ffbsi-stages.py ROUNDS CONFIG.toml ...``

Run it single-threaded and pinned, as ``jointbench bench`` runs (BLAS threads that
spin count as CPU time): prefix ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
MKL_NUM_THREADS=1 taskset -c 0``.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf.ffbsi import BackwardSimulationSmoother
from jointbench.evaluation.benchmark import make_recording
from jointbench.evaluation.scoring.score import interval_map

FRAMES = 600


def _no_revise(self, frame, cloud, weights) -> None:
    self._particles.append(None)  # keeps the frame count only


def main(rounds: int, configs: list[str]) -> None:
    recording = make_recording(FRAMES, 2014)
    noise = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    imap = interval_map(("r_hip", "l_hip", "r_knee", "l_knee"))
    revise = BackwardSimulationSmoother.revise
    for path in configs:
        name, label, params = registry.load_config(path)
        forward = {k: v for k, v in params.items() if k != "trajectories"}
        cases = ("pf", "ffbsi", "ffbsi-no-revise", "output", "output+intervals")
        spent: dict[str, list[float]] = {case: [] for case in cases}
        for r in range(rounds + 1):
            for case in cases[:3]:
                BackwardSimulationSmoother.revise = (
                    _no_revise if case == "ffbsi-no-revise" else revise
                )
                est = (
                    registry.build("pf", forward) if case == "pf" else registry.build(name, params)
                )
                frames = recording.observations.frames()
                t0 = time.process_time()
                for _ in base.stream(
                    est, frames, recording.calibration, noise, np.random.default_rng(1)
                ):
                    pass
                if r:
                    spent[case].append((time.process_time() - t0) / FRAMES * 1e3)
                if case == "ffbsi":
                    smoother = est.components_.smoother
                    smoother.smooth(imap)  # the backward pass, kept in backward_
                    for key, chosen in (("output", None), ("output+intervals", imap)):
                        t0 = time.process_time()
                        smoother.smooth(chosen)
                        if r:
                            spent[key].append((time.process_time() - t0) / FRAMES * 1e3)
        BackwardSimulationSmoother.revise = revise
        medians = {case: round(statistics.median(v), 3) for case, v in spent.items()}
        print(f"{label} CPU ms/frame, median of {rounds}: {medians}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
