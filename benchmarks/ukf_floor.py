"""filterpy's own per-step cost at the UKF's sizes, beside the jointbench UKF's.

The jointbench UKF (:class:`jointbench.estimators.ukf.UnscentedKalman`) runs filterpy's
predict and update with our callbacks (sigma points on the manifold, forward
kinematics, tangent means and residuals, the range check). Its floor is filterpy with
the cheapest callbacks of the same sizes: :func:`jointbench.estimators.ukf.linear_model`
(19 states, 36 observations, 39 sigma points, matrix products for ``f`` and ``h``)
through the same :func:`make_filter` / :func:`filter_step`. Both run on the benchmark's
synthetic recording, one after the other, ``--repeat`` times; the best is printed.
``filterpy-bare-linear`` is filterpy's own filter and sigma points with no jointbench
code at all (every coordinate observed).

Run from the repository root: ``python benchmarks/ukf_floor.py [--frames 600]``.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - after the environment above
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.ukf import filter_step, linear_model, make_filter  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402
from jointbench.models.skeleton import N_DOF, N_OBS  # noqa: E402


def time_linear(points: np.ndarray, tracked: np.ndarray, repeat: int) -> float:
    """Best seconds of filterpy's UKF on the linear model over the frames (T, 36)."""
    rng = np.random.default_rng(0)
    h = rng.standard_normal((N_OBS, N_DOF)) * 0.1  # any full-rank H: the cost is the same
    model = linear_model(np.eye(N_DOF), h, np.eye(N_DOF) * 1e-4, np.eye(N_OBS) * 1e-4)
    best = np.inf
    for _ in range(repeat):
        kf = make_filter(model, np.zeros(N_DOF), np.eye(N_DOF) * 1e-6, 1.0, 2.0, 0.0)
        started = time.perf_counter()
        for z, mask in zip(points, tracked, strict=True):
            filter_step(kf, model, z, mask)
        best = min(best, time.perf_counter() - started)
    return best


def time_bare(points: np.ndarray, repeat: int) -> float:
    """Best seconds of filterpy's own ``UnscentedKalmanFilter`` (its ``predict`` and
    ``update``, its per-sigma-point loops, Van der Merwe points) on the linear model,
    with every coordinate observed: no jointbench code in the loop."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    rng = np.random.default_rng(0)
    h = rng.standard_normal((N_OBS, N_DOF)) * 0.1
    z_all = np.nan_to_num(points)
    best = np.inf
    for _ in range(repeat):
        sigma = MerweScaledSigmaPoints(N_DOF, alpha=1.0, beta=2.0, kappa=0.0)
        kf = UnscentedKalmanFilter(
            dim_x=N_DOF, dim_z=N_OBS, dt=1.0, hx=lambda x: h @ x, fx=lambda x, dt: x, points=sigma
        )
        kf.P = np.eye(N_DOF) * 1e-6
        kf.Q = np.eye(N_DOF) * 1e-4
        kf.R = np.eye(N_OBS) * 1e-4
        started = time.perf_counter()
        for z in z_all:
            kf.predict()
            kf.update(z)
        best = min(best, time.perf_counter() - started)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2014)
    args = parser.parse_args(argv)
    recording = make_recording(args.frames, args.seed)
    o = recording.observations
    points = o.points.reshape(len(o), N_OBS)
    tracked = np.repeat(o.tracked, 3, axis=1) & np.isfinite(points)
    time_linear(points[:5], tracked[:5], 1)  # warm-up
    best_ukf = np.inf
    for _ in range(args.repeat):
        estimator = registry.build("ukf", {})
        started = time.perf_counter()
        base.run(estimator, o, recording.calibration, recording.noise_model,
                 np.random.default_rng(0))  # fmt: skip
        best_ukf = min(best_ukf, time.perf_counter() - started)
    best_linear = time_linear(points, tracked, args.repeat)
    best_bare = time_bare(points, args.repeat)
    cases = (
        ("ukf", best_ukf),
        ("filter_step-linear", best_linear),  # our filter_step, trivial callbacks
        ("filterpy-bare-linear", best_bare),  # filterpy alone
    )
    for case, seconds in cases:
        result = {"case": case, "frames": len(o), "seconds": round(seconds, 4)}
        result["frames_per_s"] = round(len(o) / seconds, 1)
        print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
