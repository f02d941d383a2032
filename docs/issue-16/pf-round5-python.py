"""Where pf-real's Python goes (issue 16, round 5): the calls around the kernels timed.

Runs a config (default pf-real, 512 particles, the trained noise model) on the bench's
recording (``make_recording(frames, 2014)``), twice for the warm-up, then once with
``time.perf_counter`` accumulators wrapped around the pieces of a frame: the facade's
step, ``smc_step``, the fit's ``prepare``, ``FusedStage.frame``, ``frame_step``, the
frame kernel, ``Cloud.weights``, the estimate (and its kernel), the end-of-frame
``Resampler.resample``, and the rare numpy of a frame: the stages' clamps and
decisions. Prints µs a frame (the wrappers add about 0.2 µs a call).
Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round5-python.py [--config ...] [--frames 600]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.estimators.pf import backend, facade, fused_stage, proposals, resampler, state  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402
from jointbench.models.kernels import estimate, frame  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/estimators/pf-real.toml")
    parser.add_argument("--frames", type=int, default=600)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(args.frames, 2014)
    trained = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    name, _label, params = registry.load_config(args.config)
    spent: dict[str, float] = {}

    def once() -> float:
        estimator = registry.build(name, params)
        t0 = time.perf_counter()
        base.run(estimator, recording.observations, recording.calibration, trained,
                 np.random.default_rng(0))  # fmt: skip
        return time.perf_counter() - t0

    once()
    plain = once()
    targets = [
        ("facade.step", facade.ParticleFilter, "step"),
        ("smc_step", facade, "smc_step"),
        ("FitMixture.prepare", proposals.FitMixture, "prepare"),
        ("FusedStage.frame", fused_stage.FusedStage, "frame"),
        ("frame_step", frame, "frame_step"),
        ("_frame_kernel", frame, "_frame_kernel"),
        ("frame.finish_walk", frame, "finish_walk"),
        ("frame.finish_fit", frame, "finish_fit"),
        ("StageBox.clamp", backend.StageBox, "clamp"),
        ("StageBox.decide", backend.StageBox, "decide"),
        ("frame.handle", frame, "handle"),
        ("Cloud.weights", state.Cloud, "weights"),
        ("weighted_mean_covariance", estimate, "weighted_mean_covariance"),
        ("_estimate_kernel", estimate, "_estimate_kernel"),
        ("Resampler.resample", resampler.Resampler, "resample"),
    ]

    def wrap(key, fn):
        def call(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0

        return call

    originals = [(owner, attr, getattr(owner, attr)) for _k, owner, attr in targets]
    for key, owner, attr in targets:
        setattr(owner, attr, wrap(key, getattr(owner, attr)))
    wrapped = once()
    for owner, attr, fn in originals:
        setattr(owner, attr, fn)
    print(f"load {os.getloadavg()[0]:.2f}; unwrapped {plain / args.frames * 1e6:.1f} µs a frame, "
          f"wrapped {wrapped / args.frames * 1e6:.1f}")  # fmt: skip
    for key, _owner, _attr in targets:
        print(f"{key:28s} {spent.get(key, 0.0) / args.frames * 1e6:8.1f} µs a frame")


if __name__ == "__main__":
    main()
