"""``kernels.proposal``: the proposal's walk, check, redraws and fit draws with in-kernel
draws, each against the numpy-drawn path it replaces, bit for bit.

- numba's draws from a passed ``numpy.random.Generator`` are numpy's (values and the
  generator's state after), element by element in C order, and a different order fails;
- ``walk_reject_box`` (``pf``'s proposal) and ``stage_walk_reject`` (a partitioned
  stage's) against ``motion.trim_reject`` of the compiled walk: the same particles,
  clamp count and generator state, the redraw rounds, the final clamp and (at the null
  posture, where the polynomial check leaves every state undecided) the reference's
  decisions exercised;
- ``fit_draws`` against ``FitMixture.propose``'s numpy-drawn path;
- whole runs of ``pf``'s and ``pf-real``'s settings with and without the fused calls.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from jointbench.estimators import motion
from jointbench.estimators.likelihoods import body_partitions
from jointbench.estimators.motion import ParticleState
from jointbench.estimators.pf.backend import CompiledBox
from jointbench.estimators.pf.proposals import RomTrimming
from jointbench.models import limits
from jointbench.models.kernels import draws, manifold, proposal
from jointbench.models.kernels import frame as frame_kernels
from jointbench.models.kernels import joint as joint_kernels
from jointbench.models.kernels import resampling as resampling_kernels
from jointbench.models.kernels import stage as stage_kernels
from jointbench.models.skeleton import N_DOF
from jointbench.testing.filters import pf_real_like, reset_components


@njit(cache=True)
def _draw_c_order(h, n_uniform, normals):
    """``rng.random(n_uniform)`` then ``rng.standard_normal(normals.shape)``, in-kernel,
    from the Generator rebuilt from its handle (as the proposal kernels draw)."""
    rng = draws.generator(h)
    uniforms = np.empty(n_uniform)
    for i in range(n_uniform):
        uniforms[i] = rng.random()
    proposal._fill_normals(rng, normals)
    return uniforms


@njit(cache=True)
def _draw_f_order(rng, normals):
    """The same normals filled column by column (the wrong order)."""
    for j in range(normals.shape[1]):
        for i in range(normals.shape[0]):
            normals[i, j] = rng.standard_normal()


@pytest.mark.parametrize("shape", [(512, 19), (37, 4), (1, 3)])
def test_in_kernel_draws_are_numpys_in_c_order(shape: tuple[int, int]) -> None:
    kernel_rng, numpy_rng = np.random.default_rng(21), np.random.default_rng(21)
    normals = np.empty(shape)
    uniforms = _draw_c_order(draws.handle(kernel_rng), 103, normals)
    assert np.array_equal(uniforms, numpy_rng.random(103))
    assert np.array_equal(normals, numpy_rng.standard_normal(shape))
    # the generator is left where numpy leaves it: the next draws agree too
    assert np.array_equal(kernel_rng.standard_normal(5), numpy_rng.standard_normal(5))
    assert kernel_rng.random() == numpy_rng.random()
    # the test can tell the order: column by column gives other numbers
    if shape[0] > 1:
        wrong = np.empty(shape)
        _draw_f_order(np.random.default_rng(21), wrong)
        assert not np.array_equal(wrong, np.random.default_rng(21).standard_normal(shape))


@njit(cache=True)
def _generator_normals(rng, out):
    proposal._fill_normals(rng, out)


def test_the_handle_draws_as_the_generator_passed_itself() -> None:
    """The Generator passed to numba as it is (numba's own unboxing) and rebuilt from its
    handle draw the same numbers; the handle is cached for the same Generator only."""
    a, b = np.empty((9, 5)), np.empty((9, 5))
    _generator_normals(np.random.default_rng(4), a)
    _draw_c_order(draws.handle(np.random.default_rng(4)), 0, b)
    assert np.array_equal(a, b)
    rng = np.random.default_rng(1)
    assert draws.handle(rng) is draws.handle(rng)
    other = np.random.default_rng(1)
    assert draws.handle(other) is not draws.handle(rng)
    assert draws.supported()


def test_an_unknown_generator_layout_is_refused():
    """The intrinsic refuses to build a Generator whose structs it would not fill whole."""
    from numba.core import types
    from numba.core.registry import cpu_target

    models = cpu_target.target_context.data_model_manager
    draws.supported()  # numba registers the Generator's data models on first use
    bits = models[types.NumPyRandomBitGeneratorType("b")]._fields
    rng = models[types.NumPyRandomGeneratorType("g")]._fields
    assert draws.layout_is_known(bits, rng)
    assert not draws.layout_is_known((*bits, "new_member"), rng)
    assert not draws.layout_is_known(bits, (*rng, "new_member"))
    assert not draws.layout_is_known(tuple(b for b in bits if b != "state"), rng)


def _trimmed_both_ways(space, dofs, walk, start, spread, redraws=3):
    box = CompiledBox(limits.RangeOfMotion.healthy_adult())
    noise = SimpleNamespace(step_sd=np.full(N_DOF, spread))
    params = motion.MotionParams(compiled=True)
    results = []
    for fused in (False, True):
        trimming = RomTrimming(motion.trim_reject, box, space, redraws, fused_walk=fused)
        rng = np.random.default_rng(100)
        trimmed = trimming.propagate(start, walk, rng, noise, params, dofs)
        results.append((trimmed, rng.random()))
    return results


@pytest.mark.parametrize("spread", [0.05, 0.6])
def test_walk_reject_box_is_trim_reject_bit_for_bit(spread: float, monkeypatch) -> None:
    """``pf``'s proposal (whole state, attitude box): the same particles, clamp count
    and generator state; the wide spread runs the redraws and the clamp."""
    calls = []
    fused = proposal.walk_reject_box

    def counted(*args):
        calls.append(1)
        return fused(*args)

    monkeypatch.setattr(proposal, "walk_reject_box", counted)
    start = ParticleState(np.random.default_rng(3).normal(0.0, 0.1, (700, N_DOF)))
    walk = motion.get_motion_model("random-walk")
    (want, want_next), (got, got_next) = _trimmed_both_ways(
        "attitude", np.arange(N_DOF), walk, start, spread
    )
    assert len(calls) == 1  # the fused call ran (once: the whole proposal)
    assert np.array_equal(got.state.thetas, want.state.thetas)
    assert got.clamped == want.clamped
    assert got_next == want_next
    if spread > 0.5:
        assert want.clamped > 0


@pytest.mark.parametrize("at_null", [False, True])
@pytest.mark.parametrize("spread", [0.05, 0.6])
@pytest.mark.parametrize("partition", range(5))
def test_stage_walk_reject_is_trim_reject_bit_for_bit(
    partition: int, spread: float, at_null: bool, monkeypatch
) -> None:
    """A partitioned stage's proposal: the same particles, clamp count and generator
    state. At the null posture the compiled check leaves states undecided, so the
    reference's decisions and the call after them run."""
    decided = []
    decide = CompiledBox.restricted

    def counting_restricted(self, dofs):
        box = decide(self, dofs)
        plain = type(box).decide

        def counted(thetas):
            decided.append(len(thetas))
            return plain(box, thetas)

        box.decide = counted
        return box

    monkeypatch.setattr(CompiledBox, "restricted", counting_restricted)
    part = body_partitions()[partition]
    walk = motion.restricted(motion.get_motion_model("random-walk"), part.dofs)
    rng = np.random.default_rng(partition)
    thetas = np.zeros((700, N_DOF)) if at_null else rng.normal(0.0, 0.15, (700, N_DOF))
    if at_null:  # steps too small to leave the null posture's undecided zone (1e-5 rad)
        spread *= 1e-6
    (want, want_next), (got, got_next) = _trimmed_both_ways(
        "anatomical", part.dofs, walk, ParticleState(thetas), spread
    )
    assert np.array_equal(got.state.thetas, want.state.thetas)
    assert got.clamped == want.clamped
    assert got_next == want_next
    if spread > 0.5 and not at_null:
        assert want.clamped > 0
    if at_null and part.name in ("trunk", "r_hip", "l_hip"):
        assert decided  # the undecided path ran (Z-X'-Y'' joints near the null posture)


def test_fit_draws_are_the_numpy_drawn_fit_bit_for_bit() -> None:
    """``fit_draws`` against the steps of ``FitMixture.propose`` it replaces: rows from
    ``rng.random(M)``, normals ``(M, len(dofs))``, ``draws_around``, the stage check."""
    box = CompiledBox(limits.RangeOfMotion.healthy_adult())
    rom = box.rom
    for part in body_partitions():
        stage_box = box.restricted(part.dofs)
        rng0 = np.random.default_rng(7)
        thetas = rng0.normal(0.0, 0.2, (300, N_DOF))
        centre = rng0.normal(0.0, 0.4, N_DOF)
        scale = np.full(N_DOF, 0.3)
        want_rng = np.random.default_rng(8)
        index = resampling_kernels.without_replacement(300, want_rng.random(60))
        normals = want_rng.standard_normal((60, len(part.dofs)))
        drawn = manifold.draws_around(thetas, index, centre, normals, part.dofs, scale)
        inside = stage_box.within(drawn, "anatomical")
        want = thetas.copy()
        want[index] = drawn
        got_rng = np.random.default_rng(8)
        out, got_index, outside = proposal.fit_draws(
            thetas, 60, centre, part.dofs, scale, rom.anatomical_lower, rom.anatomical_upper,
            stage_box.joints, got_rng, stage_box.decide,
        )  # fmt: skip
        assert np.array_equal(got_index, index)
        assert np.array_equal(out, want)
        assert np.array_equal(outside, index[~inside])
        assert got_rng.random() == want_rng.random()
    assert len(outside) > 0  # the check found some outside


def test_fit_draws_refuses_more_rows_than_particles() -> None:
    rom = limits.RangeOfMotion.healthy_adult()
    with pytest.raises(ValueError, match="n_fit"):
        proposal.fit_draws(
            np.zeros((3, N_DOF)), 4, np.zeros(N_DOF), np.arange(3), np.ones(N_DOF),
            rom.anatomical_lower, rom.anatomical_upper, np.ones(9, dtype=np.int64),
            np.random.default_rng(0), lambda x: np.ones(len(x), bool),
        )  # fmt: skip


@pytest.mark.parametrize(
    "params",
    [
        {"particles": 96},  # pf: joint sampling, attitude box
        {  # pf-real's settings: partitioned, anatomical, a fit share
            "particles": 96,
            "resampling": "systematic",
            "rom_space": "anatomical",
            "likelihood": "gaussian-blockdiag",
            "sampling": "partitioned",
            "fit_fraction": 0.2,
            "fit_source": "geometric",
        },
        {  # the same with multinomial resampling: no fused stage, the fused proposal
            "particles": 96,
            "resampling": "multinomial",
            "rom_space": "anatomical",
            "likelihood": "gaussian-blockdiag",
            "sampling": "partitioned",
            "fit_fraction": 0.2,
            "fit_source": "geometric",
        },
    ],
    ids=["pf", "pf-real", "partitioned-fit-multinomial"],
)
def test_a_run_is_the_same_with_and_without_the_fused_proposal(params, monkeypatch) -> None:
    """Whole runs with and without the fused calls: the same states and diagnostics bit
    for bit, and the fused calls did run."""
    from jointbench.estimators.base import run
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf import ParticleFilter, facade
    from jointbench.testing.recordings import noiseless_recording

    obs, cal, _truth = noiseless_recording(20)
    calls = []
    names = ("walk_reject_box", "stage_walk_reject", "fit_draws")
    originals = {name: getattr(proposal, name) for name in names}
    for name in names:

        def counted(*args, _name=name):
            calls.append(_name)
            return originals[_name](*args)

        monkeypatch.setattr(proposal, name, counted)
    fused_stage = stage_kernels.stage_step

    def counted_stage(*args):
        calls.append("stage_step")
        return fused_stage(*args)

    monkeypatch.setattr(stage_kernels, "stage_step", counted_stage)
    fused_frame = frame_kernels.frame_step

    def counted_frame(*args):
        calls.extend(["frame_step"] * stages)  # a frame call runs every stage
        return fused_frame(*args)

    monkeypatch.setattr(frame_kernels, "frame_step", counted_frame)
    fused_joint = joint_kernels.walk_weigh

    def counted_joint(*args):
        calls.append("walk_weigh")  # pf's observed frame: the walk kernel, then its weighing
        return fused_joint(*args)

    monkeypatch.setattr(joint_kernels, "walk_weigh", counted_joint)
    stages = 1 if "sampling" not in params else 5
    noise = NoiseModel.paper()
    fused = run(ParticleFilter(**params), obs, cal, noise, np.random.default_rng(4))
    assert len(calls) >= 20 * stages
    if params.get("resampling") == "systematic":  # every observed frame's stages, fused
        assert calls.count("stage_step") + calls.count("frame_step") >= 19 * stages
    elif "sampling" not in params:  # pf: every observed frame's walk and weighing in one
        assert calls.count("walk_weigh") >= 19
    elif "sampling" in params:  # no fused stage: the walk and the fit draws fused
        assert calls.count("stage_walk_reject") == 20 * stages
        assert calls.count("fit_draws") >= 19 * stages
    n_calls = len(calls)

    def unfused(*args, **kwargs):
        return RomTrimming(*args, **{**kwargs, "fused_walk": False})

    monkeypatch.setattr(facade, "RomTrimming", unfused)
    plain = run(ParticleFilter(**params), obs, cal, noise, np.random.default_rng(4))
    assert len(calls) == n_calls  # not called again
    assert np.array_equal(fused.states, plain.states)
    for key, values in plain.diagnostics.items():
        assert np.array_equal(fused.diagnostics[key], values), key


# --- a whole partitioned stage in one call -----------------------------------------------


def _stage_components(fit: bool, step_scale: float):
    """A reset pf-real-like filter's components (partitioned, anatomical, fused stages)."""
    return reset_components(pf_real_like(300, fit, step_scale), 3)


@pytest.mark.parametrize("impossible", [False, True])
@pytest.mark.parametrize("resample", [True, False])
@pytest.mark.parametrize("start", ["null", "spread"])
@pytest.mark.parametrize("fit", [True, False])
def test_a_fused_stage_is_the_unfused_stage_bit_for_bit(
    fit: bool, start: str, resample: bool, impossible: bool, monkeypatch
) -> None:
    """``FusedStage.step`` against ``propose`` then ``CompiledOnePass.weigh_resample`` (or
    ``weigh``) on every partition: the same particles, log-weights, increment, ESS,
    clamp count and generator state. The null start leaves the polynomial check
    undecided and the wide steps clamp (the kernel's stops after the walk and after the
    fit run); an observation 1e200 m away makes every particle impossible."""
    from jointbench.estimators.pf.state import Cloud

    statuses = []
    kernel = stage_kernels._stage_kernel

    def recorded(*args):
        statuses.append(kernel(*args))
        return statuses[-1]

    monkeypatch.setattr(stage_kernels, "_stage_kernel", recorded)
    # null: the null posture and steps too small to leave the check's undecided zone
    c, obs, cal = _stage_components(fit, 1e-7 if start == "null" else 6.0)
    assert c.fused_stage is not None
    y = obs.points[1].reshape(-1) * (1e200 if impossible else 1.0)
    mask = np.ones(36, dtype=bool)
    thetas = np.zeros((300, N_DOF))
    if start == "spread":
        thetas = cal.theta0 + np.random.default_rng(2).normal(0.0, 0.4, thetas.shape)
    context = cal.theta0 + 0.05 if fit else None
    log_w = np.random.default_rng(3).normal(0.0, 1.0, 300)
    log_w -= np.log(np.exp(log_w).sum())
    cloud = Cloud(ParticleState(thetas), log_w)
    for stage in c.stages:
        fused_rng, plain_rng = np.random.default_rng(40), np.random.default_rng(40)
        got = c.fused_stage.step(stage, cloud, fused_rng, context, y, mask, resample)
        assert got is not None
        proposed = c.proposal.propose(stage, cloud.particles, plain_rng, context)
        moved = cloud.with_particles(proposed.particles)

        def log_g(st, x, _stage=stage):
            return c.likelihood.stage_log_g(_stage.partition, False, x, y, mask)

        if resample:
            weighed, after = c.weighting.weigh_resample(stage, moved, log_g, plain_rng)
        else:
            weighed = c.weighting.weigh(stage, moved, log_g, plain_rng)
            after = weighed.cloud
        assert np.array_equal(got.weighed.cloud.particles.thetas, weighed.cloud.particles.thetas)
        assert np.array_equal(got.weighed.cloud.log_weights, weighed.cloud.log_weights)
        assert got.weighed.increment == weighed.increment
        assert got.weighed.ess_min == weighed.ess_min
        assert np.array_equal(got.cloud.particles.thetas, after.particles.thetas)
        assert np.array_equal(got.cloud.log_weights, after.log_weights)
        assert got.clamped == proposed.clamped
        assert got.injected == proposed.injected
        assert fused_rng.random() == plain_rng.random()
        cloud = after if resample else cloud
    if impossible:
        assert got.weighed.increment == -np.inf
    if start == "null":
        assert stage_kernels.AFTER_WALK in statuses  # undecided states left the call
    else:
        assert stage_kernels.AFTER_WALK in statuses  # clamps after the redraws
        if fit:
            assert stage_kernels.AFTER_FIT in statuses
