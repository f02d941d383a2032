"""cProfile of one estimator config over the benchmark's synthetic recording.

Run from the repository root, e.g.::

    python benchmarks/profile_estimator.py jointbench/configs/estimators/pf-real.toml \
        --noise-model jointbench/configs/noise/uiprmd-s01.toml --frames 300

The recording is ``jointbench bench``'s (:func:`jointbench.evaluation.benchmark.make_recording`);
a warm-up run (numba compiles, caches fill) precedes the profiled one, so the profile is
of the steady state. BLAS runs on one thread, as in the benchmark.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - after the environment above
import cProfile  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="estimator config file (TOML)")
    parser.add_argument("--noise-model", help="noise-model file (default: the recording's)")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--top", type=int, default=25, help="rows of the profile to print")
    parser.add_argument("--sort", default="tottime", help="pstats sort key")
    args = parser.parse_args(argv)
    name, label, params = registry.load_config(args.config)
    recording = make_recording(args.frames, args.seed)
    noise = recording.noise_model
    if args.noise_model:
        noise = NoiseModel.load(args.noise_model)

    def once() -> None:
        estimator = registry.build(name, params, where=label)
        base.run(estimator, recording.observations, recording.calibration, noise,
                 np.random.default_rng(args.seed))  # fmt: skip

    once()  # warm-up: compile, fill caches
    started = time.perf_counter()
    once()
    plain = time.perf_counter() - started
    profiler = cProfile.Profile()
    profiler.enable()
    once()
    profiler.disable()
    print(f"# {label}: {args.frames} frames, {plain:.3f} s unprofiled "
          f"({args.frames / plain:.0f} frames/s)")  # fmt: skip
    pstats.Stats(profiler, stream=sys.stdout).sort_stats(args.sort).print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
