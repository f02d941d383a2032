"""CPU time of the exact backward pass per frame, deduplicated or not, on one forward pass.

For each config: one forward pass (``stream``) over the bench's recording (synthetic
side-hip, seed 2014, 600 frames at 30 Hz, the trained noise model), then
``backward_simulation`` from the stored clouds with ``deduplicate`` True and False,
alternating, ROUNDS times each (same seed: the paths are compared bit for bit), exact and
blocked by joints. Prints the median CPU ms per frame and the distinct targets a frame.

Usage: ``python docs/issue-16/pf-ffbsi-dedup-cost.py ROUNDS CONFIG.toml ...``
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf.ffbsi import backward_simulation, joint_block_starts
from jointbench.evaluation.benchmark import make_recording


def main(rounds: int, configs: list[str]) -> None:
    recording = make_recording(600, 2014)
    noise = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    for path in configs:
        name, label, params = registry.load_config(path)
        est = registry.build(name, params)
        frames = recording.observations.frames()
        for _ in base.stream(est, frames, recording.calibration, noise, np.random.default_rng(1)):
            pass
        smoother = est.components_.smoother
        particles, log_weights, _ = smoother.forward_record
        n = len(particles)
        for blocks, kind in ((None, "exact"), (joint_block_starts(), "blocked")):
            spent: dict[bool, list[float]] = {True: [], False: []}
            paths = {}
            for r in range(rounds + 1):  # round 0 untimed (first calls)
                for dedup in (True, False) if r % 2 else (False, True):
                    rng = np.random.default_rng(5)
                    t0 = time.process_time()
                    got = backward_simulation(
                        particles, log_weights, smoother.step_sd, 64, rng, True, blocks,
                        deduplicate=dedup,
                    )  # fmt: skip
                    if r:
                        spent[dedup].append((time.process_time() - t0) / n * 1e3)
                    paths[dedup] = got
            same = np.array_equal(
                paths[True].paths.view(np.uint64), paths[False].paths.view(np.uint64)
            )
            print(
                f"{label} {kind}: deduplicated {statistics.median(spent[True]):.3f} ms/frame, "
                f"per path {statistics.median(spent[False]):.3f} (median of {rounds}); "
                f"distinct a frame {paths[True].distinct[:-1].mean():.2f}; bit-identical {same}",
                flush=True,
            )


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
