"""CPU time (``time.process_time``) of pf, pf-real, pf-partitioned and the fused reference.

How issue 16's round-2 CPU figures were taken (``docs/issue-16/pf-speed-round2.md``).
Run with the tree to time first on ``PYTHONPATH``, from that tree's root::

    PYTHONPATH=$PWD python docs/issue-16/pf-cpu-rounds.py

Prints one JSON line: frames/s by CPU time, the best of 3 runs of each case on the
bench's recording (``make_recording(600, 2014)``), after one warm-up run (numba
compiles). ``pf-real`` and ``pf-partitioned`` run on the trained noise model
``configs/noise/uiprmd-s01.toml``, ``pf`` and the reference on the recording's. CPU time
is less moved by the other engineers' jobs than wall clock, though not immune (shared
caches).
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation import reference_kernel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402

CASES = {
    "pf": ("configs/estimators/pf.toml", None),
    "pf-real": ("configs/estimators/pf-real.toml", "configs/noise/uiprmd-s01.toml"),
    "pf-partitioned": ("configs/estimators/pf-partitioned.toml", "configs/noise/uiprmd-s01.toml"),
}


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(600, 2014)
    out = {}
    for label, (config, noise_file) in CASES.items():
        name, _label, params = registry.load_config(config)
        noise = NoiseModel.load(noise_file) if noise_file else recording.noise_model

        def once(name=name, params=params, noise=noise) -> None:
            estimator = registry.build(name, params)
            base.run(estimator, recording.observations, recording.calibration, noise,
                     np.random.default_rng(0))  # fmt: skip

        once()
        best = np.inf
        for _ in range(3):
            t0 = time.process_time()
            once()
            best = min(best, time.process_time() - t0)
        out[label] = round(600 / best, 1)
    o = recording.observations
    complete = np.all(o.tracked, axis=1)
    y = o.points[complete].reshape(int(complete.sum()), -1)
    args = (recording.calibration.skeleton, recording.calibration.theta0)
    noise = recording.noise_model
    rng = np.random.default_rng(0)
    reference_kernel.run_reference(*args, y[:2], noise.step_sd, noise.obs_cov, 512, rng)
    best = np.inf
    for _ in range(3):
        t0 = time.process_time()
        reference_kernel.run_reference(*args, y, noise.step_sd, noise.obs_cov, 512, rng)
        best = min(best, time.process_time() - t0)
    out["reference"] = round(len(y) / best, 1)
    out["pf/reference"] = round(out["pf"] / out["reference"], 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
