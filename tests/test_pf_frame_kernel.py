"""The frame kernel (issue 16, round 4): every partitioned stage of a frame in one call.

``FusedStage.frame`` (``kernels.frame.frame_step``) against ``FusedStage.step`` stage by
stage (itself checked against the unfused path in ``test_pf_proposal_kernels.py``): the
same particles, log-weights, increment, ESS, clamp counts and generator state, bit for
bit, over several frames. A frame kernel that ran the stages in another order, drew in
another order or skipped a stage's draws would give other particles and another
generator state.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.motion import ParticleState
from jointbench.estimators.pf.state import Cloud
from jointbench.models.kernels import frame as frame_kernels
from jointbench.models.kernels import stage as stage_kernels
from jointbench.models.skeleton import N_DOF
from jointbench.testing.filters import pf_real_like, reset_components

N = 300


def _components(fit: bool, step_scale: float):
    """A reset pf-real-like filter's components (partitioned, anatomical, fused stages)."""
    return reset_components(pf_real_like(N, fit, step_scale), 4)


def _stage_by_stage(c, stages, cloud, rng, context, y, mask):
    """``FusedStage.step`` of each stage, resampling before the last (``smc_step``'s loop)."""
    increment, clamped, layers, injected, ess_min = 0.0, 0, 0, 0, np.inf
    for k, stage in enumerate(stages):
        done = c.fused_stage.step(stage, cloud, rng, context, y, mask, k < len(stages) - 1)
        assert done is not None
        cloud = done.cloud
        clamped += done.clamped
        injected += done.injected
        increment += done.weighed.increment
        layers += done.weighed.layers
        ess_min = min(ess_min, done.weighed.ess_min)
    return cloud, increment, layers, ess_min, clamped, injected


@pytest.mark.parametrize("tracking", ["all", "no-left-hand"])
@pytest.mark.parametrize("impossible", ["none", "first", "last"])
@pytest.mark.parametrize("start", ["null", "spread"])
@pytest.mark.parametrize("fit", [True, False])
def test_the_frame_kernel_is_the_stages_one_by_one_bit_for_bit(
    fit: bool, start: str, impossible: str, tracking: str, monkeypatch
) -> None:
    """Three frames: the frame call against the stage-by-stage calls, bit for bit.

    The null start with tiny steps leaves the polynomial check undecided and the wide
    steps clamp (the frame call stops after the walk and after the fit, and goes on);
    an observation 1e200 m away on the trunk's points (``first``) or on the last
    limb's (``last``) makes every particle of that stage impossible."""
    statuses: list[int] = []
    kernel = frame_kernels._frame_kernel

    def recorded(*args):
        statuses.append(kernel(*args))
        return statuses[-1]

    monkeypatch.setattr(frame_kernels, "_frame_kernel", recorded)
    c, obs, cal = _components(fit, 1e-7 if start == "null" else 6.0)
    assert c.fused_stage is not None
    stages = c.stages
    mask = np.ones(36, dtype=bool)
    if tracking == "no-left-hand":
        mask[15:18] = False  # point 5, l_hand: its limb stage weighs one point fewer
    thetas = np.zeros((N, N_DOF))
    if start == "spread":
        thetas = cal.theta0 + np.random.default_rng(2).normal(0.0, 0.4, thetas.shape)
    log_w = np.random.default_rng(3).normal(0.0, 1.0, N)
    log_w -= np.log(np.exp(log_w).sum())
    framed = stepped = Cloud(ParticleState(thetas), log_w)
    framed_rng, stepped_rng = np.random.default_rng(40), np.random.default_rng(40)
    for t in range(1, 4):
        y = obs.points[t].reshape(-1).copy()
        y[~mask] = np.nan
        if impossible != "none":
            points = stages[0 if impossible == "first" else -1].partition.points
            for p in points:
                y[3 * p : 3 * p + 3] *= 1e200
        context = cal.theta0 + 0.05 * t if fit else None
        got = c.fused_stage.frame(stages, framed, framed_rng, context, y, mask)
        assert got is not None
        assert c.fused_stage._frame_plan(stages, mask).carry  # the trunk's rotations carried
        cloud, increment, layers, ess_min, clamped, injected = _stage_by_stage(
            c, stages, stepped, stepped_rng, context, y, mask
        )
        assert np.array_equal(got.cloud.particles.thetas, cloud.particles.thetas)
        assert np.array_equal(got.cloud.log_weights, cloud.log_weights)
        assert got.increment == increment or (np.isnan(got.increment) and np.isnan(increment))
        assert got.layers == layers == len(stages)
        assert got.ess_min == ess_min
        assert got.clamped == clamped
        assert got.injected == injected
        assert framed_rng.bit_generator.state == stepped_rng.bit_generator.state
        framed, stepped = got.cloud, cloud
    if impossible != "none":
        assert got.increment == -np.inf
        assert frame_kernels.IMPOSSIBLE in statuses
    if start == "null":
        assert stage_kernels.AFTER_WALK in statuses  # undecided states left the call
    else:
        assert stage_kernels.AFTER_WALK in statuses  # clamps after the redraws
        if fit:
            assert stage_kernels.AFTER_FIT in statuses
    if impossible != "last":  # (an impossible last stage ends in numpy)
        assert frame_kernels.DONE in statuses  # each frame's last call finished in the kernel


def test_the_frame_kernel_runs_its_stages_in_order(monkeypatch) -> None:
    """The frame call's stages in another order give other numbers (the test above can
    fail): the same plan with two limb stages swapped differs from the true order."""
    c, obs, cal = _components(True, 1.0)
    stages = c.stages
    mask = np.ones(36, dtype=bool)
    y = obs.points[1].reshape(-1).copy()
    thetas = cal.theta0 + np.random.default_rng(2).normal(0.0, 0.1, (N, N_DOF))
    cloud = Cloud.uniform(ParticleState(thetas))
    context = cal.theta0 + 0.05
    swapped = (stages[0], stages[2], stages[1], *stages[3:])
    got = c.fused_stage.frame(swapped, cloud, np.random.default_rng(5), context, y, mask)
    want = _stage_by_stage(c, stages, cloud, np.random.default_rng(5), context, y, mask)
    assert got is not None
    assert not np.array_equal(got.cloud.particles.thetas, want[0].particles.thetas)


def test_a_run_takes_one_frame_call_per_observed_frame(monkeypatch) -> None:
    """pf-real's settings: every observed frame is one ``frame_step`` (no stage call),
    and the run's states and diagnostics are those of the stage-by-stage path."""
    from jointbench.estimators.base import run
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf import ParticleFilter, fused_stage
    from jointbench.testing.recordings import noiseless_recording

    params = {
        "particles": 96,
        "resampling": "systematic",
        "rom_space": "anatomical",
        "likelihood": "gaussian-blockdiag",
        "sampling": "partitioned",
        "fit_fraction": 0.2,
        "fit_source": "geometric",
    }
    obs, cal, _truth = noiseless_recording(20)
    calls: list[str] = []
    originals = (frame_kernels.frame_step, stage_kernels.stage_step)

    def counted_frame(*args):
        calls.append("frame")
        return originals[0](*args)

    def counted_stage(*args):
        calls.append("stage")
        return originals[1](*args)

    monkeypatch.setattr(frame_kernels, "frame_step", counted_frame)
    monkeypatch.setattr(stage_kernels, "stage_step", counted_stage)
    noise = NoiseModel.paper()
    framed = run(ParticleFilter(**params), obs, cal, noise, np.random.default_rng(4))
    assert calls.count("frame") == 20
    assert calls.count("stage") == 0
    monkeypatch.setattr(fused_stage.FusedStage, "frame", lambda *args, **kwargs: None)
    stepped = run(ParticleFilter(**params), obs, cal, noise, np.random.default_rng(4))
    assert calls.count("stage") == 20 * 5
    assert np.array_equal(framed.states, stepped.states)
    for key, values in stepped.diagnostics.items():
        assert np.array_equal(framed.diagnostics[key], values), key


@pytest.mark.parametrize("config", ["pf-real", "pf"])
def test_no_in_kernel_draws_falls_back_to_the_numpy_path(config: str, monkeypatch) -> None:
    """``draws.supported()`` false: no fused walk, stage or frame; the numpy-drawn path
    runs, with the numbers of the fused one (every path is the same stream)."""
    from jointbench.estimators.base import run
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf import ParticleFilter
    from jointbench.models.kernels import draws, joint, proposal
    from jointbench.testing.recordings import noiseless_recording

    params: dict = {"particles": 64}
    if config == "pf-real":
        params.update(
            resampling="systematic",
            rom_space="anatomical",
            likelihood="gaussian-blockdiag",
            sampling="partitioned",
            fit_fraction=0.2,
            fit_source="geometric",
        )
    obs, cal, _truth = noiseless_recording(8)
    noise = NoiseModel.paper()
    fused = run(ParticleFilter(**params), obs, cal, noise, np.random.default_rng(9))
    monkeypatch.setattr(draws, "supported", lambda: False)
    calls: list[str] = []

    def refused(*args, **kwargs):
        calls.append("compiled draws")
        raise AssertionError("an in-kernel-draw kernel ran without draws.supported()")

    for module, name in (
        (frame_kernels, "frame_step"),
        (joint, "walk_weigh"),
        (stage_kernels, "stage_step"),
        (proposal, "walk_reject_box"),
        (proposal, "stage_walk_reject"),
        (proposal, "fit_draws"),
    ):
        monkeypatch.setattr(module, name, refused)
    pf = ParticleFilter(**params)
    plain = run(pf, obs, cal, noise, np.random.default_rng(9))
    assert pf.components_.fused_stage is None
    assert pf.components_.fused_joint is None
    assert not pf.components_.proposal.trimming.fused_walk
    assert calls == []
    assert np.array_equal(fused.states, plain.states)


# --- the paper's filter: walk, redraws and weighing in one call ---------------------------


def _joint_components(step_scale: float):
    """A reset ``pf`` (joint sampling, attitude box, full-Σy Gaussian) and a recording."""
    return reset_components({"particles": N, "step_scale": step_scale}, 4)


@pytest.mark.parametrize("tracking", ["all", "no-left-hand"])
@pytest.mark.parametrize("case", ["near", "spread", "impossible"])
def test_the_fused_joint_step_is_propose_then_weigh_bit_for_bit(case: str, tracking: str) -> None:
    """``FusedJoint.step`` against ``Bootstrap.propose`` then ``OnePass.weigh`` over three
    frames: the same particles, log-weights, increment, ESS, clamp count and generator
    state. The wide steps leave rows outside after the redraws (the call stops for the
    clamp); an observation 1e200 m away makes every particle impossible."""
    from jointbench.models.kernels import joint

    calls: list[int] = []
    kernel = joint._walk_reject_box_kernel

    def recorded(*args):
        calls.append(kernel(*args))
        return calls[-1]

    joint._walk_reject_box_kernel = recorded
    try:
        c, obs, cal = _joint_components(8.0 if case == "spread" else 1.0)
        assert c.fused_joint is not None
        stage = c.stages[0]
        mask = np.ones(36, dtype=bool)
        if tracking == "no-left-hand":
            mask[15:18] = False
        thetas = cal.theta0 + np.random.default_rng(2).normal(0.0, 0.05, (N, N_DOF))
        fused = plain = Cloud.uniform(ParticleState(thetas))
        fused_rng, plain_rng = np.random.default_rng(40), np.random.default_rng(40)
        for t in range(1, 4):
            y = obs.points[t].reshape(-1) * (1e200 if case == "impossible" else 1.0)
            y = np.where(mask, y, np.nan)
            got = c.fused_joint.step(fused, fused_rng, y, mask)
            assert got is not None
            proposed = c.proposal.propose(stage, plain.particles, plain_rng, None)
            moved = plain.with_particles(proposed.particles)

            def log_g(st, x, _y=y):
                return c.likelihood.stage_log_g(st.partition, True, x, _y, mask)

            want = c.weighting.weigh(stage, moved, log_g, plain_rng)
            assert np.array_equal(got.weighed.cloud.particles.thetas, want.cloud.particles.thetas)
            assert np.array_equal(got.weighed.cloud.log_weights, want.cloud.log_weights)
            assert got.weighed.increment == want.increment
            assert got.weighed.ess_min == want.ess_min
            assert got.clamped == proposed.clamped
            assert fused_rng.bit_generator.state == plain_rng.bit_generator.state
            fused, plain = got.weighed.cloud, want.cloud
    finally:
        joint._walk_reject_box_kernel = kernel
    if case == "spread":
        assert any(m > 0 for m in calls)  # rows left outside: the clamp between the kernels
    if case == "impossible":
        assert got.weighed.increment == -np.inf
    assert len(calls) == 3  # one walk a frame


@pytest.mark.parametrize("space", ["attitude", "anatomical"])
def test_a_stage_clamp_is_the_whole_clamp_on_its_joints_bit_for_bit(space: str) -> None:
    """``RangeOfMotion.clamp(..., dofs=)`` (its canonical vectors of the stage's joints
    only) against the whole-state clamp: the stage's joints equal bit for bit, the other
    joints as given; and far outside states so that every joint clamps."""
    from jointbench.estimators import motion
    from jointbench.estimators.likelihoods import body_partitions

    rom = motion.load_range_of_motion()
    thetas = np.random.default_rng(6).normal(0.0, 2.5, (200, N_DOF))  # beyond pi, too
    whole = rom.clamp(thetas, space)
    assert not np.array_equal(whole, thetas)
    for partition in body_partitions():
        dofs = np.asarray(partition.dofs)
        got = rom.clamp(thetas, space, dofs=dofs)
        assert np.array_equal(got[:, dofs], whole[:, dofs]), partition.name
        others = np.setdiff1d(np.arange(N_DOF), dofs)
        assert np.array_equal(got[:, others], thetas[:, others]), partition.name


def test_carrying_the_trunk_needs_the_trunk_first_and_alone() -> None:
    """The trunk's rotations are carried only when stage 0 moves the trunk and no later
    stage does (otherwise a later stage's FK would read a stale rotation)."""
    trunk, arm, hip = np.r_[0:3], np.r_[3:7], np.r_[11:15]
    assert frame_kernels.carries_trunk([trunk, arm, hip])
    assert not frame_kernels.carries_trunk([arm, trunk, hip])
    assert not frame_kernels.carries_trunk([trunk, np.r_[0:7]])
    assert not frame_kernels.carries_trunk([np.r_[0:7], hip])
    assert not frame_kernels.carries_trunk([])
