"""CPU seconds per frame of PF configs against the particle count, rounds interleaved.

``jointbench bench`` times wall clock, case after case: on a shared machine the load
changes between cases, which can hide or fake a departure from linear cost. Here every
round runs each (config, particles) case once, in turn, and the process CPU time of
the fastest round is kept, so each case sees the same mix of load. Linear cost in the
particles means ``cpu_us_per_frame`` grows in proportion to ``particles`` beyond a
fixed per-frame part.

Run from the repository root, e.g.::

    python benchmarks/particle_scaling.py --particles 256 512 1024 2048 --rounds 3
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - after the environment above
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "jointbench" / "configs"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=["pf", "pf-partitioned", "pf-real"])
    parser.add_argument("--particles", nargs="+", type=int, default=[256, 512, 1024, 2048])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2014)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)  # the partitioned configs' note
    recording = make_recording(args.frames, args.seed)
    trained = NoiseModel.load(CONFIGS / "noise" / "uiprmd-s01.toml")
    cases = []
    for config in args.configs:
        name, label, params = registry.load_config(CONFIGS / "estimators" / f"{config}.toml")
        # as jointbench bench --noise-model: the shipped partitioned configs on the trained model
        noise = recording.noise_model if config == "pf" else trained
        for n in args.particles:
            cases.append((config, n, name, {**params, "particles": n}, noise))

    def once(name: str, params: dict, noise: NoiseModel) -> float:
        estimator = registry.build(name, params)
        started = time.process_time()
        base.run(estimator, recording.observations, recording.calibration, noise,
                 np.random.default_rng(args.seed))  # fmt: skip
        return time.process_time() - started

    for _config, _n, name, params, noise in cases:  # warm-up: compile, fill caches
        once(name, {**params, "particles": 16}, noise)
    best = {(c, n): np.inf for c, n, *_ in cases}
    for _ in range(args.rounds):
        for config, n, name, params, noise in cases:
            best[config, n] = min(best[config, n], once(name, params, noise))
    for (config, n), seconds in best.items():
        per_frame = seconds / args.frames * 1e6
        line = {"config": config, "particles": n, "cpu_us_per_frame": round(per_frame, 1)}
        line["cpu_frames_per_s"] = round(1e6 / per_frame, 1)
        print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
