"""Paired CPU timing of issue 16's round-2 changes inside one process, switched on and off.

On the shared machine, separate runs of the before and after trees moved by ±30% from
one minute to the next; switching each change off and on in one process, round after
round, pairs the two under the same load. Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-paired-switch.py [--rounds 7] [--frames 300]

- ``pf-real`` and ``pf-partitioned``: a stage's clamp of its own joints
  (``StageBox.clamp``) on, against the whole-state clamp (the same particles bit for bit).
- ``pf``: the estimate in one call (``kernels.estimate``) and no stage ESS, against the
  two kernels ``manifold.weighted_mean`` + ``tangent_covariance`` and the stage ESS
  (``pf`` reports the covariance by default).

Prints one JSON line per case: CPU frames/s (``time.process_time``) of each round, on
and off, and the median of the rounds' on/off ratios. The off paths are not the tree
before round 2 in one respect: pf-real's fit rows are drawn by the new
``without_replacement`` in both (rng.choice is gone).
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.estimators.pf import backend as backends  # noqa: E402
from jointbench.estimators.pf import facade, weighting  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402
from jointbench.models.kernels import manifold  # noqa: E402


def _two_kernels(thetas, weights, covariance):
    mean = manifold.weighted_mean(thetas, weights)
    return mean, (manifold.tangent_covariance(thetas, mean, weights) if covariance else None)


class _Switch:
    """Turns a case's round-2 change off (``off()``) and back on (``on()``)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._clamp = backends.StageBox.clamp
        self._numba = backends.numba_backend
        self._one_pass = facade.OnePass

    def off(self) -> None:
        if self.kind == "clamp":
            backends.StageBox.clamp = lambda box, thetas, space: box.rom.clamp(thetas, space)
        else:
            numba = self._numba
            facade.numba_backend = lambda: dataclasses.replace(numba(), estimate=_two_kernels)
            facade.OnePass = lambda **k: weighting.OnePass(track_ess=True)

    def on(self) -> None:
        backends.StageBox.clamp = self._clamp
        facade.numba_backend = self._numba
        facade.OnePass = self._one_pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(args.frames, 2014)
    trained = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    cases = [
        ("pf-real", "configs/estimators/pf-real.toml", trained, "clamp", {}),
        ("pf-partitioned", "configs/estimators/pf-partitioned.toml", trained, "clamp", {}),
        ("pf", "configs/estimators/pf.toml", recording.noise_model, "estimate", {}),
    ]  # fmt: skip
    for label, config, noise, kind, extra in cases:
        name, _label, params = registry.load_config(config)
        params = {**params, **extra}
        switch = _Switch(kind)

        def once(name=name, params=params, noise=noise) -> float:
            estimator = registry.build(name, params)
            t0 = time.process_time()
            base.run(estimator, recording.observations, recording.calibration, noise,
                     np.random.default_rng(0))  # fmt: skip
            return args.frames / (time.process_time() - t0)

        once()
        switch.off()
        once()
        switch.on()
        on, off = [], []
        for _ in range(args.rounds):
            on.append(round(once(), 1))
            switch.off()
            off.append(round(once(), 1))
            switch.on()
        ratio = statistics.median(a / b for a, b in zip(on, off, strict=True))
        result = {"case": label, "on": on, "off": off, "median_on_over_off": round(ratio, 3)}
        print(json.dumps(result))


if __name__ == "__main__":
    main()
