"""First-call (compile) time of issue 16's round-4 calls, each after what it calls.

Run with an empty ``NUMBA_CACHE_DIR`` for the cold figures (again for the cached ones).
In the order a run meets them: ``pf``'s reset (the draws probe), the two kernels
``pf``'s fused call makes (the walk with its redraws in ``pf``'s attitude box, the
full-Σy likelihood), then ``joint.walk_weigh`` itself (round 4: the two in turn, so
nothing new should compile); a ``pf-real``-like reset, a partitioned stage
(``stage.stage_step``, whose kernel took the carried-trunk FK in round 4) and the frame
call (``frame.frame_step``, round 4). Each line's first call compiles what the calls
before it did not.

Usage: ``NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=$PWD python docs/issue-16/pf-round4-cold.py``
"""

from __future__ import annotations

import time
import warnings

import numpy as np


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    t0 = time.perf_counter()
    from jointbench.estimators.motion import ParticleState
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf import ParticleFilter
    from jointbench.estimators.pf.state import Cloud
    from jointbench.models.kernels import proposal
    from jointbench.testing.recordings import noiseless_recording

    print(f"import {time.perf_counter() - t0:.2f} s", flush=True)
    obs, cal, _truth = noiseless_recording(3)
    noise = NoiseModel.paper()
    y = obs.points[1].reshape(-1)
    mask = np.ones(36, dtype=bool)
    thetas = np.tile(cal.theta0, (512, 1)) + 0.01
    cloud = Cloud.uniform(ParticleState(thetas))
    rng = np.random.default_rng(0)
    pf = ParticleFilter(particles=512)
    real = ParticleFilter(
        particles=512, resampling="systematic", rom_space="anatomical",
        likelihood="gaussian-blockdiag", sampling="partitioned", fit_fraction=0.2,
        fit_source="geometric",
    )  # fmt: skip

    def box():
        return pf.components_.proposal.trimming.rom.rom

    calls = {
        "ParticleFilter.reset (pf; the draws probe)": lambda: pf.reset(
            cal.skeleton, cal, noise, np.random.default_rng(0)
        ),
        "proposal.walk_reject_box": lambda: proposal.walk_reject_box(
            thetas, noise.step_sd, box().lower, box().upper, 3, rng
        ),
        "likelihood.Likelihood": lambda: pf.components_.fused_joint.log_likelihood(thetas, y, mask),
        "joint.walk_weigh (FusedJoint.step)": lambda: pf.components_.fused_joint.step(
            cloud, rng, y, mask
        ),
        "ParticleFilter.reset (pf-real settings)": lambda: real.reset(
            cal.skeleton, cal, noise, np.random.default_rng(0)
        ),
        "stage.stage_step (FusedStage.step)": lambda: real.components_.fused_stage.step(
            real.components_.stages[1], cloud, rng, cal.theta0, y, mask, True
        ),
        "frame.frame_step (FusedStage.frame)": lambda: real.components_.fused_stage.frame(
            real.components_.stages, cloud, rng, cal.theta0, y, mask
        ),
    }
    for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        call()
        second = time.perf_counter() - t0
        print(f"{name}: first call {first:.2f} s, second {1e3 * second:.2f} ms", flush=True)


if __name__ == "__main__":
    main()
