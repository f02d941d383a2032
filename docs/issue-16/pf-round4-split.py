"""Where a partitioned PF frame goes (issue 16, round 4): kernels against the rest.

Runs a shipped config on the bench's recording (``make_recording(frames, 2014)``, the
trained noise model) and times, with ``time.perf_counter``, the whole run and every call
of the compiled frame kernel (``kernels.frame._frame_kernel``), the estimate kernel and
the geometric fit kernel (wrapped for the timed runs only). Prints per frame, in µs,
the best of ``--repeat`` runs. Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round4-split.py [--config ...] [--frames 600]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402
from jointbench.models.kernels import estimate, frame, geometric  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--config",
        nargs="+",
        default=["configs/estimators/pf-real.toml", "configs/estimators/pf-partitioned.toml"],
    )
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(args.frames, 2014)
    trained = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    spent: dict[str, float] = {}
    wrapped = {
        "frame_kernel": (frame, "_frame_kernel"),
        "estimate_kernel": (estimate, "_estimate_kernel"),
        "geometric_kernel": (geometric, "_geometric_kernel"),
    }
    originals = {key: getattr(module, name) for key, (module, name) in wrapped.items()}

    def timed(key):
        kernel = originals[key]

        def call(*a):
            t0 = time.perf_counter()
            out = kernel(*a)
            spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0
            return out

        return call

    for config in args.config:
        name, label, params = registry.load_config(config)

        def once(name=name, params=params) -> float:
            estimator = registry.build(name, params)
            t0 = time.perf_counter()
            base.run(estimator, recording.observations, recording.calibration, trained,
                     np.random.default_rng(0))  # fmt: skip
            return time.perf_counter() - t0

        once()  # compile, fill caches
        for key, (module, attr) in wrapped.items():
            setattr(module, attr, timed(key))
        best = None
        for _ in range(args.repeat):
            spent.clear()
            cpu0 = time.process_time()
            wall = once()
            cpu = time.process_time() - cpu0
            row = {key: value / args.frames * 1e6 for key, value in spent.items()}
            row["frame_wall"] = wall / args.frames * 1e6
            row["frame_cpu"] = cpu / args.frames * 1e6
            if best is None or row["frame_wall"] < best["frame_wall"]:
                best = row
        for key, (module, attr) in wrapped.items():
            setattr(module, attr, originals[key])
        kernels = sum(v for k, v in best.items() if k.endswith("_kernel"))
        best["everything_else"] = best["frame_wall"] - kernels
        out = {"case": label, "load": os.getloadavg()[0]}
        out.update({k: round(v, 1) for k, v in best.items()})
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
