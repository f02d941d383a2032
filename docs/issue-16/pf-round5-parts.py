"""Where pf-real's frame kernel goes (issue 16, round 5): its sub-kernels timed apart.

Runs pf-real (512 particles, the trained noise model) on the bench's recording
(``make_recording(frames, 2014)``), captures the inputs of one observed frame's
``frame_step`` (``--at``), then times, by ``time.process_time`` over ``--calls`` calls
each with the generator's state restored: the whole ``_frame_kernel`` and, stage by
stage, the sub-kernels it runs (walk rounds, fit draws, FK + likelihood, weighing).
Sub-kernels are called from Python, so each includes numba's dispatch (a few µs; the
``dispatch only`` line times the frame kernel's with no stage to run).
Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round5-parts.py [--at 200] [--calls 300]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import base, registry  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation.benchmark import make_recording  # noqa: E402
from jointbench.models.kernels import frame, points, proposal, weighing  # noqa: E402
from jointbench.models.kernels.draws import handle  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/estimators/pf-real.toml")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--at", type=int, default=200)
    parser.add_argument("--calls", type=int, default=300)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(args.frames, 2014)
    trained = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    name, _label, params = registry.load_config(args.config)
    captured = []
    original = frame.frame_step

    def capture(plan, buffers, thetas, log_weights, centre, y, rng):
        if len(captured) == args.at:
            captured.append((plan, buffers, thetas.copy(), log_weights.copy(), centre.copy(),
                             y.copy(), copy.deepcopy(rng)))  # fmt: skip
        elif len(captured) < args.at:
            captured.append(None)
        return original(plan, buffers, thetas, log_weights, centre, y, rng)

    frame.frame_step = capture
    estimator = registry.build(name, params)
    base.run(estimator, recording.observations, recording.calibration, trained,
             np.random.default_rng(0))  # fmt: skip
    frame.frame_step = original
    plan, b, thetas, log_weights, centre, y, rng0 = captured[args.at]
    rng = copy.deepcopy(rng0)
    h = handle(rng)
    state = copy.deepcopy(rng0.bit_generator.state)

    def restore():
        rng.bit_generator.state = state

    def timed(label, fn):
        fn()
        restore()
        t0 = time.process_time()
        for _ in range(args.calls):
            fn()
            restore()
        dt = (time.process_time() - t0) / args.calls * 1e6
        print(f"{label:40s} {dt:8.1f} µs")
        return dt

    n = thetas.shape[0]
    final = np.empty((n, 19))
    final_lw = np.empty(n)

    def whole():
        return frame._frame_kernel(
            0, 0, thetas, log_weights, b.uniform, plan.dofs, plan.dof_offsets, plan.moved,
            plan.joints, plan.limbs, plan.points, plan.point_offsets, plan.step_sd,
            plan.lower, plan.upper, plan.redraws, centre, plan.fit_scale, plan.chain, y,
            plan.whitening, plan.log_norm, plan.density, plan.nu, h, b.ping, b.walked, final,
            b.rows, b.codes, b.fit_index, b.fit_codes, b.log_g, b.log_weights, final_lw,
            b.index, b.counts, b.values, b.totals, b.esses, plan.carry, b.trunk, b.trunk_ping,
        )  # fmt: skip

    def empty():  # the dispatch alone: start past the last stage, nothing runs
        return frame._frame_kernel(
            plan.stages, 0, thetas, log_weights, b.uniform, plan.dofs, plan.dof_offsets,
            plan.moved, plan.joints, plan.limbs, plan.points, plan.point_offsets, plan.step_sd,
            plan.lower, plan.upper, plan.redraws, centre, plan.fit_scale, plan.chain, y,
            plan.whitening, plan.log_norm, plan.density, plan.nu, h, b.ping, b.walked, final,
            b.rows, b.codes, b.fit_index, b.fit_codes, b.log_g, b.log_weights, final_lw,
            b.index, b.counts, b.values, b.totals, b.esses, plan.carry, b.trunk, b.trunk_ping,
        )  # fmt: skip

    timed("_frame_kernel dispatch only (no stage)", empty)
    restore()
    status = whole()
    print(f"frame {args.at}: status {status} (0 = done in one call)")
    timed("_frame_kernel (whole frame)", whole)
    # stage by stage, each on the particles the previous one resampled (offset 0.5)
    fit_rows = b.fit_index.shape[0]
    sums: dict[str, float] = {}
    previous = thetas
    for k in range(plan.stages):
        previous = _stage_parts(k, previous, plan, b, log_weights, centre, y, h, n, fit_rows,
                                timed, restore, sums)  # fmt: skip
    print("sums over stages (µs, dispatch included):", {k: round(v, 1) for k, v in sums.items()})


def _stage_parts(k, previous, plan, b, log_weights, centre, y, h, n, fit_rows, timed, restore,
                 sums):  # fmt: skip
    """Time stage ``k``'s sub-kernels; returns its resampled particles (the next start)."""
    dofs = plan.stage_dofs(k)
    walked = np.empty((n, 19))
    rows = np.empty(n, dtype=np.int64)
    codes = np.empty(n, dtype=np.int8)

    def walk():
        return proposal._stage_rounds_kernel(
            previous, dofs, plan.step_sd, plan.moved[k], plan.lower, plan.upper,
            plan.joints[k], True, plan.redraws + 1, h, walked, rows, n, codes,
        )  # fmt: skip

    sums["walk"] = sums.get("walk", 0.0) + timed(f"stage {k} walk ({len(dofs)} dofs)", walk)
    restore()
    walk()
    fit_index = np.empty(fit_rows, dtype=np.int64)
    fit_codes = np.empty(fit_rows, dtype=np.int8)
    drawn = walked.copy()

    def fit():
        return proposal._fit_draws_kernel(
            drawn, centre, dofs, plan.fit_scale, plan.moved[k], plan.lower, plan.upper,
            plan.joints[k], h, drawn, fit_index, fit_codes,
        )  # fmt: skip

    sums["fit"] = sums.get("fit", 0.0) + timed(f"stage {k} fit draws", fit)
    pts = plan.points[plan.point_offsets[k] : plan.point_offsets[k + 1]]
    log_g = np.empty(n)

    def fk():
        return points._fk_log_g_kernel(
            drawn, points.NO_TRUNK, points.COMPUTE_TRUNK, plan.chain, plan.limbs[k], y, pts,
            plan.whitening, plan.log_norm, plan.density, plan.nu, log_g,
        )  # fmt: skip

    sums["fk"] = sums.get("fk", 0.0) + timed(f"stage {k} FK + likelihood ({len(pts)} pts)", fk)
    fk()
    weights_in = log_weights if k == 0 else b.uniform
    out_log_weights = np.empty(n)
    index = np.empty(n, dtype=np.int64)

    def weigh():
        return weighing._weigh_kernel(weights_in, log_g, 0.5, True, out_log_weights, index)

    sums["weigh"] = sums.get("weigh", 0.0) + timed(f"stage {k} weighing", weigh)
    weigh()
    return np.ascontiguousarray(drawn[index])


if __name__ == "__main__":
    main()
