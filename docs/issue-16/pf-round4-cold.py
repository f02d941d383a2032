"""First-call (compile) time of issue 16's round-4 kernels, each after what it calls.

Run with an empty ``NUMBA_CACHE_DIR`` for the cold figures (again for the cached ones).
In order: the draws probe, the two kernels ``pf``'s fused call wraps (the walk with its
redraws, the full-Σy likelihood), then ``joint.walk_weigh`` (round 4: the two in turn,
nothing new to compile), a partitioned stage (``stage.stage_step``, whose kernel took the
carried-trunk FK in round 4) and the frame call (``frame.frame_step``, round 4). Each
line's first call compiles what the calls before it did not.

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
    from jointbench.models.kernels import draws, proposal
    from jointbench.models.kernels.likelihood import Likelihood
    from jointbench.testing.recordings import noiseless_recording

    print(f"import {time.perf_counter() - t0:.2f} s", flush=True)
    obs, cal, _truth = noiseless_recording(3)
    noise = NoiseModel.paper()
    y = obs.points[1].reshape(-1)
    mask = np.ones(36, dtype=bool)
    thetas = np.tile(cal.theta0, (512, 1)) + 0.01
    pf = ParticleFilter(particles=512)
    real = ParticleFilter(
        particles=512, resampling="systematic", rom_space="anatomical",
        likelihood="gaussian-blockdiag", sampling="partitioned", fit_fraction=0.2,
        fit_source="geometric",
    )  # fmt: skip
    lik = Likelihood(cal.skeleton, noise.obs_cov)
    rng = np.random.default_rng(0)
    cloud = Cloud.uniform(ParticleState(thetas))

    def joint_step():
        pf.reset(cal.skeleton, cal, noise, np.random.default_rng(0))
        return pf.components_.fused_joint.step(cloud, rng, y, mask)

    def stage_step():
        real.reset(cal.skeleton, cal, noise, np.random.default_rng(0))
        c = real.components_
        return c.fused_stage.step(c.stages[1], cloud, rng, cal.theta0, y, mask, True)

    def frame_step():
        real.reset(cal.skeleton, cal, noise, np.random.default_rng(0))
        c = real.components_
        return c.fused_stage.frame(c.stages, cloud, rng, cal.theta0, y, mask)

    box = np.full(19, np.pi)
    calls = {
        "draws.supported": draws.supported,
        "proposal.walk_reject_box": lambda: proposal.walk_reject_box(
            thetas, noise.step_sd, -box, box, 3, rng
        ),
        "likelihood.Likelihood": lambda: lik(thetas, y, mask),
        "joint.walk_weigh (FusedJoint.step)": joint_step,
        "stage.stage_step (FusedStage.step)": stage_step,
        "frame.frame_step (FusedStage.frame)": frame_step,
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
