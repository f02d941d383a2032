"""Peak Python memory of a streaming run against recording length (frames made on the fly).

Run from the repository root::

    python benchmarks/stream_memory.py                       # pf, 1000 4000 16000 frames
    python benchmarks/stream_memory.py --frames 2000 8000 \
        --config jointbench/configs/estimators/pf-real.toml \
        --noise-model jointbench/configs/noise/uiprmd-s01.toml

``tracemalloc``'s peak over each run (after a warm-up that compiles and fills caches):
flat in ``frames`` when the estimator keeps nothing per frame.
"""

import argparse
import sys
import tracemalloc
import warnings

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.testing import noiseless_recording


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", nargs="+", type=int, default=[1000, 4000, 16000])
    parser.add_argument("--config", help="estimator config file (default: pf, 512 particles)")
    parser.add_argument("--noise-model", help="noise-model file (default: Table 1's)")
    args = parser.parse_args(argv)
    obs, cal, _ = noiseless_recording(100)
    frames = list(obs.frames())
    noise = NoiseModel.load(args.noise_model) if args.noise_model else NoiseModel.paper()
    if args.config:
        name, label, params = registry.load_config(args.config)
    else:
        name, label, params = "pf", "pf", {"particles": 512}

    def endless(n):
        for i in range(n):
            yield frames[i % len(frames)]

    warnings.simplefilter("ignore", UserWarning)  # the partitioned configs' note
    for n in args.frames:
        est = registry.build(name, params, where=label)
        for _ in stream(est, endless(5), cal, noise, np.random.default_rng(0)):
            pass  # warm-up: compile and fill the caches
        tracemalloc.start()
        for _ in stream(est, endless(n), cal, noise, np.random.default_rng(0)):
            pass
        _cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"{label}: frames={n} peak_traced_MiB={peak / 2**20:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
