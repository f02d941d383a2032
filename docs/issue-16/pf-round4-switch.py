"""Paired CPU timing of issue 16's round-4 changes inside one process, switched on and off.

Round 4 runs every partitioned stage of a frame in one compiled call
(``FusedStage.frame``, ``kernels/frame.py``, with the trunk's rotations carried) and,
for the paper's ``pf``, the walk, its redraws and the full-Σy weighing in one call
without the Python layers between them (``pf/fused_joint.py``). "off" is round 3's
paths: ``FusedStage.frame`` returning None (one call per stage) and no ``FusedJoint``.
(The stage clamp's restriction to its own joints,
``limits.canonical_attitude(joints=)``, is not switched: it is on in both.) Every path
gives the same numbers, so only the time differs. Each round also times the fused
reference kernel (``jointbench bench --reference``'s) on the same recording, so ``pf``'s
ratio to it is paired too. Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round4-switch.py [--rounds 7] [--frames 600]

Prints one JSON line per case: CPU frames/s (``time.process_time``) of each round, on and
off, the median of the rounds' on/off ratios and, for ``pf``, of on / reference and
off / reference.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.estimators.pf import facade, fused_stage  # noqa: E402
from jointbench.evaluation import reference_kernel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402


@contextlib.contextmanager
def round_three():
    """Round 3's paths: one compiled call per stage and no fused joint step (the
    components are built at ``reset``, inside the block)."""
    saved = (fused_stage.FusedStage.frame, facade.FusedJoint)
    fused_stage.FusedStage.frame = lambda *args, **kwargs: None
    facade.FusedJoint = lambda *args, **kwargs: None
    try:
        yield
    finally:
        fused_stage.FusedStage.frame, facade.FusedJoint = saved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--frames", type=int, default=600)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(args.frames, 2014)
    trained = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    o = recording.observations
    complete = np.all(o.tracked, axis=1)
    y = o.points[complete].reshape(int(complete.sum()), -1)

    def reference() -> float:
        rng = np.random.default_rng(0)
        t0 = time.process_time()
        reference_kernel.run_reference(
            recording.calibration.skeleton, recording.calibration.theta0, y,
            recording.noise_model.step_sd, recording.noise_model.obs_cov, 512, rng,
        )  # fmt: skip
        return len(y) / (time.process_time() - t0)

    reference()  # compile
    cases = [
        ("pf", "configs/estimators/pf.toml", recording.noise_model),
        ("pf-real", "configs/estimators/pf-real.toml", trained),
        ("pf-partitioned", "configs/estimators/pf-partitioned.toml", trained),
    ]
    for label, config, noise in cases:
        name, _label, params = registry.load_config(config)

        def once(name=name, params=params, noise=noise) -> tuple[float, np.ndarray]:
            estimator = registry.build(name, params)
            t0 = time.process_time()
            trajectory = base.run(estimator, recording.observations, recording.calibration,
                                  noise, np.random.default_rng(0))  # fmt: skip
            return args.frames / (time.process_time() - t0), trajectory.states

        _, states_on = once()  # compile, fill caches
        with round_three():
            _, states_off = once()
        if not np.array_equal(states_on, states_off):
            raise SystemExit(f"{label}: on and off differ (the paths must be the same stream)")
        on, off, ref = [], [], []
        for _ in range(args.rounds):
            if label == "pf":
                ref.append(round(reference(), 1))
            on.append(round(once()[0], 1))
            with round_three():
                off.append(round(once()[0], 1))
        result = {
            "case": label,
            "load": os.getloadavg()[0],
            "on": on,
            "off": off,
            "median_on_over_off": round(
                statistics.median(a / b for a, b in zip(on, off, strict=True)), 3
            ),
        }
        if ref:
            result["reference"] = ref
            result["median_on_over_reference"] = round(
                statistics.median(a / r for a, r in zip(on, ref, strict=True)), 3
            )
            result["median_off_over_reference"] = round(
                statistics.median(b / r for b, r in zip(off, ref, strict=True)), 3
            )
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
