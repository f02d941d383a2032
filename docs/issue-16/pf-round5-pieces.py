"""pf-real's per-frame Python, piece by piece, on one frame (issue 16, round 5).

Runs pf-real (512 particles, the trained noise model) through ``--at`` frames of the
bench's recording (``make_recording(300, 2014)``), then times, by ``time.process_time``
over repeated calls on that state: the facade's observation and mask, the fit's
``prepare``, ``Cloud.weights``, the ESS, the estimate, the end-of-frame resampling and
its pieces, building the ``Estimate``, and three alternations of the frame kernel called
directly, ``frame_step`` and ``FusedStage.frame`` (the generator's state restored before
each call, so each is the same clamp-free frame). Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round5-pieces.py [--at 200]
"""

import argparse
import copy
import time
import warnings

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf.state import logsumexp
from jointbench.estimators.resampling import effective_sample_size
from jointbench.evaluation.benchmark import make_recording
from jointbench.models.kernels import frame as frames
from jointbench.models.kernels.draws import handle
from jointbench.models.kernels.resampling import systematic_index


def timed(label: str, fn, reps: int = 3000) -> None:
    fn()
    t0 = time.process_time()
    for _ in range(reps):
        fn()
    print(f"{label:40s} {(time.process_time() - t0) / reps * 1e6:8.2f} µs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at", type=int, default=200)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(300, 2014)
    noise = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    name, _label, params = registry.load_config("configs/estimators/pf-real.toml")
    est = registry.build(name, params)
    observed = list(recording.observations.frames())
    est.check_params()
    est.reset(recording.calibration.skeleton, recording.calibration, noise,
              np.random.default_rng(0))  # fmt: skip
    for f in observed[: args.at]:
        est.step(f)
    c, cloud, rng = est.components_, est.cloud_, copy.deepcopy(est.rng_)
    f = observed[args.at]
    y = np.asarray(f.observation, dtype=float).reshape(36)
    mask = np.repeat(np.asarray(f.tracked, bool), 3) & np.isfinite(y)
    timed("facade: y and mask", lambda: (np.asarray(f.observation, dtype=float).reshape(36),
                                         np.repeat(np.asarray(f.tracked, bool), 3)
                                         & np.isfinite(y)))  # fmt: skip
    timed("proposal.prepare", lambda: c.proposal.prepare(y, mask, est.last_estimate_))
    context = c.proposal.prepare(y, mask, est.last_estimate_)
    weights = cloud.weights()
    timed("Cloud.weights", cloud.weights)
    timed("effective_sample_size", lambda: effective_sample_size(weights))
    timed("backend.estimate", lambda: c.backend.estimate(cloud.particles.thetas, weights,
                                                         c.covariance))  # fmt: skip
    timed("Resampler.resample", lambda: c.resampler.resample(cloud, rng))
    lw = cloud.log_weights
    timed("  logsumexp", lambda: logsumexp(lw))
    w = np.exp(lw - logsumexp(lw))
    w = w / w.sum()
    timed("  systematic_index", lambda: systematic_index(w, 0.3))
    index = systematic_index(w, 0.3)
    timed("  Cloud.resampled", lambda: cloud.resampled(index))
    mean, cov = c.backend.estimate(cloud.particles.thetas, weights, c.covariance)
    diagnostics = {"ess": 1.0, "log_likelihood": 2.0, "resampled": True, "clamped": 0}
    timed("Estimate(...)", lambda: Estimate(
        state=np.array(mean, dtype=float), covariance=cov, valid=True,
        partial=not bool(mask.all()), diagnostics=diagnostics, intervals=None,
        interval_joints=()))  # fmt: skip
    fused = c.fused_stage
    plan = fused._frame_plan(c.stages, mask)
    b = fused._buffers[int(round(c.proposal.fraction * len(cloud)))]
    thetas = np.ascontiguousarray(cloud.particles.thetas)
    log_weights = np.ascontiguousarray(cloud.log_weights)
    final, final_lw = np.empty(thetas.shape), np.empty(len(thetas))
    h = handle(rng)
    state = copy.deepcopy(rng.bit_generator.state)

    def reset(fn):
        def call():
            rng.bit_generator.state = state
            return fn()

        return call

    def direct():
        return frames._frame_kernel(
            0, 0, thetas, log_weights, b.uniform, plan.dofs, plan.dof_offsets, plan.moved,
            plan.joints, plan.limbs, plan.points, plan.point_offsets, plan.step_sd,
            plan.lower, plan.upper, plan.redraws, context, plan.fit_scale, plan.chain, y,
            plan.whitening, plan.log_norm, plan.density, plan.nu, h, b.ping, b.walked, final,
            b.rows, b.codes, b.fit_index, b.fit_codes, b.log_g, b.log_weights, final_lw,
            b.index, b.counts, b.values, b.totals, b.esses, plan.carry, b.trunk, b.trunk_ping,
        )  # fmt: skip

    for _ in range(3):
        timed("frame kernel, called directly", reset(direct), 500)
        timed("frame_step", reset(lambda: frames.frame_step(plan, b, thetas, log_weights,
                                                            context, y, rng)), 500)  # fmt: skip
        timed("FusedStage.frame", reset(lambda: fused.frame(c.stages, cloud, rng, context, y,
                                                            mask)), 500)  # fmt: skip


if __name__ == "__main__":
    main()
