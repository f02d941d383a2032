"""CPU time of the backward pass per frame, deduplicated or not, on one forward pass.

For each config: one forward pass (``stream``) over the bench's recording (synthetic
side-hip, seed 2014, 600 frames at 30 Hz, the trained noise model), run with
``backward = "mcmc"`` so that the ancestors are stored too (its filter draws exactly what
the exact config's does: ``tests/test_ffbsi_mcmc.py``). Then, from the stored clouds,
ROUNDS times each, in turn: the exact ``backward_simulation`` with ``deduplicate`` True
and False (same seed: the paths are compared bit for bit), the blocked one likewise,
and the MCMC kernel with K = 2. Prints the median CPU ms per frame and the distinct
targets a frame.

Usage: ``python docs/issue-16/pf-ffbsi-dedup-cost.py ROUNDS CONFIG.toml ...``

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
from jointbench.estimators.pf.ffbsi import backward_simulation, joint_block_starts
from jointbench.evaluation.benchmark import make_recording


def main(rounds: int, configs: list[str]) -> None:
    recording = make_recording(600, 2014)
    noise = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    for path in configs:
        name, label, params = registry.load_config(path)
        est = registry.build(name, {**params, "backward": "mcmc", "mcmc_steps": 2})
        frames = recording.observations.frames()
        for _ in base.stream(est, frames, recording.calibration, noise, np.random.default_rng(1)):
            pass
        smoother = est.components_.smoother
        particles, log_weights, ancestors = smoother.forward_record
        n = len(particles)
        variants = {
            "exact, deduplicated": {"deduplicate": True},
            "exact, per path": {"deduplicate": False},
            "blocked, deduplicated": {"block_starts": joint_block_starts()},
            "blocked, per path": {"block_starts": joint_block_starts(), "deduplicate": False},
            "mcmc K=2": {"ancestors": ancestors, "mcmc_steps": 2},
        }
        spent: dict[str, list[float]] = {v: [] for v in variants}
        paths = {}
        for r in range(rounds + 1):  # round 0 untimed (first calls)
            for variant, options in variants.items():
                rng = np.random.default_rng(5)
                t0 = time.process_time()
                got = backward_simulation(
                    particles, log_weights, smoother.step_sd, 64, rng, True, **options
                )
                if r:
                    spent[variant].append((time.process_time() - t0) / n * 1e3)
                paths[variant] = got
        for variant in variants:
            print(
                f"{label} {variant}: {statistics.median(spent[variant]):.3f} ms/frame "
                f"(median of {rounds}); distinct a frame {paths[variant].distinct[:-1].mean():.2f}",
                flush=True,
            )
        for kind in ("exact", "blocked"):
            a, b = paths[f"{kind}, deduplicated"].paths, paths[f"{kind}, per path"].paths
            same = np.array_equal(a.view(np.uint64), b.view(np.uint64))
            print(f"{label} {kind}: deduplicated and per path bit-identical {same}")


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
