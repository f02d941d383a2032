"""Issue 16's kernels for the particle filter, each against the numpy/scipy path it replaces.

- ``kernels.weighing.weigh`` (a stage's weighing and systematic resampling in one call):
  equal to ``OnePass.weigh`` + the systematic scheme to rounding (rtol 1e-13) and the
  same ancestors;
- ``kernels.geometric`` (``fitting.geometric_state``): ``geometric_pose(...).state`` to
  1e-12 rad, with the same missing joints;
- ``kernels.rom.within_anatomical_joints``: the reference's per-DOF check on the judged
  joints, decision for decision;
- ``kernels.manifold.transition_log_density`` (FFBSi's backward kernel): the numpy
  steps bit for bit;
- ``kernels.estimate.weighted_mean_covariance`` (the filter's estimate): the numpy
  ``rotations.weighted_mean`` / ``tangent_covariance`` to 1e-12 (rad, rad²), and the two
  compiled kernels it replaces bit for bit;
- ``kernels.resampling.without_replacement`` (the fit proposal's ``rng.choice``): its
  numpy reference index for index, distinct indices, uniform over the particles.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import resampling
from jointbench.estimators.likelihoods import body_partitions
from jointbench.estimators.motion import ParticleState
from jointbench.estimators.pf import ffbsi
from jointbench.estimators.pf.resampler import Resampler
from jointbench.estimators.pf.state import Cloud, logsumexp
from jointbench.estimators.pf.weighting import CompiledOnePass, OnePass
from jointbench.models import limits, rotations
from jointbench.models.fitting import geometric_pose, geometric_state
from jointbench.models.kernels import estimate, manifold, weighing
from jointbench.models.kernels import resampling as resampling_kernels
from jointbench.models.kernels import rom as rom_kernels
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_POINTS, Skeleton

# --- weighing + systematic resampling --------------------------------------------------


def _cloud(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised log-weights with some zero weights, and a stage's log-likelihoods."""
    log_w = rng.normal(0.0, 2.0, n)
    log_w[rng.random(n) < 0.1] = -np.inf
    log_w[0] = 0.0  # at least one possible particle
    log_w -= logsumexp(log_w)
    log_g = rng.normal(-40.0, 15.0, n)
    log_g[rng.random(n) < 0.05] = -np.inf
    log_g[rng.random(n) < 0.01] = np.nan  # a numerical accident weighs nothing
    return log_w, log_g


@pytest.mark.parametrize("n", [1, 7, 512, 2048])
def test_weigh_equals_one_pass_and_systematic_resampling(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(20):
        log_w, log_g = _cloud(rng, n)
        log_g[0] = -3.0  # and one the stage finds possible
        u = rng.random()
        unnormalised = log_w + np.where(np.isnan(log_g), -np.inf, log_g)
        total_ref = logsumexp(unnormalised)
        lw_ref = unnormalised - total_ref
        w_ref = np.exp(lw_ref)
        w_ref /= w_ref.sum()
        positions = (u + np.arange(n)) / n
        cumulative = np.cumsum(w_ref)
        cumulative[-1] = 1.0
        index_ref = np.minimum(np.searchsorted(cumulative, positions, side="right"), n - 1)
        total, lw, ess, index = weighing.weigh(log_w, log_g, u)
        np.testing.assert_allclose(total, total_ref, rtol=1e-13)
        finite = np.isfinite(lw_ref)
        np.testing.assert_array_equal(np.isfinite(lw), finite)
        np.testing.assert_allclose(lw[finite], lw_ref[finite], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(ess, resampling.effective_sample_size(w_ref), rtol=1e-12)
        np.testing.assert_array_equal(index, index_ref)
        assert weighing.weigh(log_w, log_g)[3] is None  # no offset: no resampling


def test_weigh_keeps_the_prior_when_every_particle_is_impossible() -> None:
    log_w = np.log(np.full(5, 0.2))
    total, lw, ess, index = weighing.weigh(log_w, np.full(5, -np.inf), 0.5)
    assert total == -np.inf and lw is log_w and ess == 1.0 and index is None
    with pytest.raises(ValueError, match="same"):
        weighing.weigh(log_w, np.zeros(4), 0.5)


def test_compiled_one_pass_resamples_as_one_pass_then_the_systematic_scheme() -> None:
    # The same ancestors from the same one rng.random(), and the generator left in the
    # same state (the draws after it are the same too).
    rng = np.random.default_rng(5)
    n = 512
    thetas = rng.normal(0.0, 0.3, (n, N_DOF))
    log_w, log_g = _cloud(rng, n)
    log_g[0] = -3.0
    # the likelihood components hand over -inf, never NaN (``pf.likelihood``)
    log_g = np.where(np.isnan(log_g), -np.inf, log_g)
    cloud = Cloud(ParticleState(thetas), log_w)
    stage = None  # the log-likelihood below ignores it

    def log_g_of(_stage, x):
        assert x is thetas
        return log_g

    ref_rng, got_rng = np.random.default_rng(9), np.random.default_rng(9)
    weighed_ref = OnePass().weigh(stage, cloud, log_g_of, ref_rng)
    resampler = Resampler(resampling.compiled_systematic, resampling.always, 0.5)
    resampled_ref = resampler.resample(weighed_ref.cloud, ref_rng)
    weighed, resampled = CompiledOnePass().weigh_resample(stage, cloud, log_g_of, got_rng)
    np.testing.assert_array_equal(resampled.particles.thetas, resampled_ref.particles.thetas)
    np.testing.assert_array_equal(resampled.log_weights, resampled_ref.log_weights)
    np.testing.assert_allclose(weighed.increment, weighed_ref.increment, rtol=1e-13)
    np.testing.assert_allclose(weighed.ess_min, weighed_ref.ess_min, rtol=1e-12)
    assert got_rng.random() == ref_rng.random()
    # every particle impossible: the prior weights are resampled, the increment is -inf
    dead = CompiledOnePass().weigh_resample(
        stage, cloud, lambda _s, _x: np.full(n, -np.inf), np.random.default_rng(9)
    )
    assert dead[0].increment == -np.inf and dead[0].cloud is cloud
    expected = resampling.systematic_index(cloud.weights(), np.random.default_rng(9).random())
    np.testing.assert_array_equal(dead[1].particles.thetas, thetas[expected])


# --- the geometric posture ---------------------------------------------------------------


def _frames(rng: np.random.Generator, skeleton: Skeleton, n: int):
    """Points of random postures (some limbs straight), noisy, with missing points."""
    states = rng.normal(0.0, 0.5, (n, N_DOF))
    for r in (6, 10, 14, 18):  # a third of the limbs straight or nearly (the swing path)
        straight = rng.random(n) < 0.33
        states[straight, r] = rng.normal(0.0, 0.05, straight.sum())
    points = forward_kinematics(skeleton, states).reshape(n, N_POINTS, 3)
    points += rng.normal(0.0, 0.01, points.shape) * (rng.random((n, 1, 1)) < 0.5)
    tracked = rng.random((n, N_POINTS)) > 0.08
    points[rng.random((n, N_POINTS)) < 0.02] = np.nan
    return points, tracked


def test_geometric_state_equals_geometric_pose() -> None:
    rng = np.random.default_rng(21)
    skeleton = Skeleton.default()
    points, tracked = _frames(rng, skeleton, 600)
    n_missing = 0
    for p, t in zip(points, tracked, strict=True):
        want = geometric_pose(skeleton, p, t, compiled=False).state
        got = geometric_state(skeleton, p, t)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
        n_missing += np.isnan(want).any()
    assert 50 < n_missing < 550  # both complete and partial frames are exercised


def test_geometric_state_swing_of_a_limb_pointing_opposite_its_bone() -> None:
    # A thigh straight up (bone straight down): the half-turn branch of swing.
    skeleton = Skeleton.default()
    points = forward_kinematics(skeleton, np.zeros((1, N_DOF))).reshape(N_POINTS, 3)
    hip, knee, foot = 6, 7, 8  # r_hip, r_knee, r_foot in skeleton.POINTS
    points[knee] = points[hip] + (points[hip] - points[knee])
    points[foot] = points[knee] + (points[knee] - points[hip])
    tracked = np.ones(N_POINTS, bool)
    want = geometric_pose(skeleton, points, tracked, compiled=False).state
    got = geometric_state(skeleton, points, tracked)
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    assert np.linalg.norm(got[JOINT_SLICES["r_hip"]]) == pytest.approx(np.pi)
    # no trunk: nothing
    tracked[0] = False
    assert np.isnan(geometric_state(skeleton, points, tracked)).all()


# --- the range-of-motion check on some joints ---------------------------------------------


@pytest.mark.parametrize("partition", body_partitions(), ids=lambda p: p.name)
def test_within_anatomical_joints_judges_exactly_the_partitions_joints(partition) -> None:
    rng = np.random.default_rng(31)
    rom = limits.RangeOfMotion.healthy_adult()
    thetas = rng.normal(0.0, 0.9, (6000, N_DOF))
    thetas[:10, partition.dofs] = np.nan
    flags = rom_kernels.joint_flags(partition.dofs)
    judged = np.zeros(N_DOF, bool)
    judged[partition.dofs] = True
    got = rom_kernels.within_anatomical_joints(thetas, rom, flags)
    want = rom.inside_dof(thetas, "anatomical")[:, judged].all(axis=1)
    whole = rom.within(thetas, "anatomical")
    assert want.sum() > 100 and (~want[10:]).sum() > 100  # both outcomes exercised
    assert (want & ~whole).sum() > 100  # the other joints are not looked at
    np.testing.assert_array_equal(got, want)
    # every joint flagged: the whole-state check
    all_flags = rom_kernels.joint_flags(np.arange(N_DOF))
    np.testing.assert_array_equal(
        rom_kernels.within_anatomical_joints(thetas, rom, all_flags), whole
    )


def test_within_anatomical_joints_near_the_bounds_as_the_reference() -> None:
    # States on and a hair either side of every bound: the undecided ones go to the
    # reference, which must still judge only the flagged joints.
    rng = np.random.default_rng(32)
    rom = limits.RangeOfMotion.healthy_adult()
    thetas = rng.normal(0.0, 0.05, (3000, N_DOF))
    knee = JOINT_SLICES["r_knee"].start
    r_leg = next(p for p in body_partitions() if knee in p.dofs)
    thetas[:, knee] = rom.anatomical_upper[knee] + rng.choice([-1e-12, 0.0, 1e-12], 3000)
    thetas[:100, 0] = 3.0  # the trunk far outside: not this stage's business
    flags = rom_kernels.joint_flags(r_leg.dofs)
    judged = np.zeros(N_DOF, bool)
    judged[r_leg.dofs] = True
    got = rom_kernels.within_anatomical_joints(thetas, rom, flags)
    want = rom.inside_dof(thetas, "anatomical")[:, judged].all(axis=1)
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < len(want)


# --- FFBSi's transition density -------------------------------------------------------------


def _numpy_steps(targets, particles, step_sd, block_starts=None):
    """``ffbsi.transition_log_density``'s compiled path before issue 16's kernel."""
    inv_sd = 1.0 / np.maximum(step_sd, ffbsi.MIN_STEP_SD)
    squares = np.empty((len(targets), *particles.shape))
    for j, target in enumerate(targets):
        squares[j] = (manifold.difference(target, particles) * inv_sd) ** 2
    if block_starts is None:
        return -0.5 * squares.sum(axis=2)
    return -0.5 * np.add.reduceat(squares, np.asarray(block_starts, np.intp), axis=2)


@pytest.mark.parametrize("blocks", [None, "joints", "uneven"])
@pytest.mark.parametrize("n", [1, 63, 64, 130])
def test_transition_log_density_is_the_numpy_steps_bit_for_bit(blocks, n: int) -> None:
    rng = np.random.default_rng(n)
    particles = rng.normal(0.0, 0.6, (n, N_DOF))
    targets = particles[rng.integers(0, n, 17)] + rng.normal(0.0, 0.05, (17, N_DOF))
    step_sd = rng.uniform(0.005, 0.1, N_DOF)
    step_sd[2] = 0.0  # a DOF kept still: MIN_STEP_SD
    starts = {
        None: None,
        "joints": ffbsi.joint_block_starts(),
        "uneven": np.array([0, 3, 6, 7, 9, 10, 11, 14, 15, 18]),
    }[blocks]
    want = _numpy_steps(targets, particles, step_sd, starts)
    got = ffbsi.transition_log_density(targets, particles, step_sd, True, starts)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    # and the numpy reference (scipy rotations) to rounding
    ref = ffbsi.transition_log_density(targets, particles, step_sd, False, starts)
    np.testing.assert_allclose(got, ref, rtol=1e-9)


def test_transition_log_density_long_blocks_take_the_numpy_path() -> None:
    rng = np.random.default_rng(3)
    particles = rng.normal(0.0, 0.6, (40, N_DOF))
    targets = particles[:5] + 0.01
    step_sd = np.full(N_DOF, 0.05)
    starts = np.array([0, 11])  # an 11-DOF block: numpy's pairwise sum, not a running one
    with pytest.raises(ValueError, match="shorter than 8"):
        manifold.transition_log_density(targets, particles, 1 / step_sd, starts)
    got = ffbsi.transition_log_density(targets, particles, step_sd, True, starts)
    np.testing.assert_array_equal(got, _numpy_steps(targets, particles, step_sd, starts))


# --- a stage's FK fused with its point likelihood ------------------------------------------


@pytest.mark.parametrize("density", ["gaussian", "student-t"])
def test_fk_point_log_g_is_the_fk_then_the_sum_bit_for_bit(density: str) -> None:
    from jointbench.estimators.likelihoods import PointLikelihood
    from jointbench.models.kernels import kinematics, points

    rng = np.random.default_rng(41)
    skeleton = Skeleton.default()
    cov = np.diag(rng.uniform(1e-4, 4e-4, 3 * N_POINTS))
    pl = PointLikelihood(skeleton, cov, density, 4.0)
    code = points.GAUSSIAN if density == "gaussian" else points.STUDENT_T
    chain = kinematics.chain_constants(skeleton)
    thetas = rng.normal(0.0, 0.4, (200, N_DOF))  # not a multiple of the block of 64
    thetas[3, 12] = np.nan  # a NaN posture weighs nothing
    y = forward_kinematics(skeleton, rng.normal(0.0, 0.4, (1, N_DOF)))[0]
    y += rng.normal(0.0, 0.02, y.shape)
    cases = [p.points for p in body_partitions()] + [np.arange(N_POINTS), np.array([7, 2])]
    for summed in cases:
        summed = np.asarray(summed, dtype=np.int64)
        levels = kinematics.limb_levels(summed)
        fk = kinematics.forward_kinematics_some(skeleton, thetas, levels, chain=chain)
        want = points.point_log_g(fk, y, summed, pl.whitening, pl.log_norm, code, pl.dof)
        got = points.fk_point_log_g(
            thetas, chain, levels, y, summed, pl.whitening, pl.log_norm, code, pl.dof
        )
        np.testing.assert_array_equal(got, want)
        assert np.isfinite(got).sum() > 150


# --- the estimate: weighted mean and tangent covariance in one call ---------------------


def _spread_cloud(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """``n`` states around a random posture, some joints near pi (the wrap)."""
    center = rng.normal(0.0, 0.6, N_DOF)
    center[3:6] *= 2.9 / np.linalg.norm(center[3:6])  # r_shoulder 166 deg from null
    return rotations.integrate(center, rng.normal(0.0, spread, (n, N_DOF)))


@pytest.mark.parametrize("n", [1, 5, 64, 100, 512, 1500])
def test_weighted_mean_covariance_equals_the_numpy_path(n: int) -> None:
    rng = np.random.default_rng(160 + n)
    thetas = _spread_cloud(rng, n, 0.3)
    weights = rng.random(n) * 2.0  # not normalised: normalised inside, as the references
    mean, cov = estimate.weighted_mean_covariance(thetas, weights)
    want_mean = rotations.weighted_mean(thetas, weights)
    want_cov = rotations.tangent_covariance(thetas, want_mean, weights)
    np.testing.assert_allclose(mean, want_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, want_cov, rtol=0, atol=1e-12)
    # the two compiled kernels it replaces, bit for bit (the estimator's arrays unchanged)
    compiled_mean = manifold.weighted_mean(thetas, weights)
    assert np.array_equal(mean, compiled_mean)
    assert np.array_equal(cov, manifold.tangent_covariance(thetas, compiled_mean, weights))


def test_weighted_mean_covariance_without_the_covariance_and_with_zero_weights() -> None:
    rng = np.random.default_rng(7)
    thetas = _spread_cloud(rng, 300, 0.5)
    weights = rng.random(300)
    weights[rng.random(300) < 0.5] = 0.0  # resampled-away particles weigh nothing
    mean, cov = estimate.weighted_mean_covariance(thetas, weights, covariance=False)
    assert cov is None
    assert np.array_equal(mean, manifold.weighted_mean(thetas, weights))
    kept = weights > 0
    np.testing.assert_allclose(
        mean, rotations.weighted_mean(thetas[kept], weights[kept]), rtol=0, atol=1e-12
    )


def test_weighted_mean_covariance_of_a_sharp_likelihood_keeps_its_bits() -> None:
    """Weights as a sharp likelihood leaves them (most below 1e-200, many subnormal,
    some exactly 0): counting the negligible ones as 0 (the kernel's speed, issue 16)
    leaves the estimate the unflushed compiled kernels' bit for bit."""
    rng = np.random.default_rng(11)
    thetas = _spread_cloud(rng, 512, 0.4)
    log_w = rng.normal(0.0, 300.0, 512)
    weights = np.exp(log_w - log_w.max())
    tiny = weights < estimate.NEGLIGIBLE_WEIGHT
    assert np.count_nonzero(tiny & (weights > 0)) >= 20  # the premise: there are some
    mean, cov = estimate.weighted_mean_covariance(thetas, weights)
    compiled_mean = manifold.weighted_mean(thetas, weights)
    assert np.array_equal(mean, compiled_mean)
    assert np.array_equal(cov, manifold.tangent_covariance(thetas, compiled_mean, weights))


def test_a_negligible_weight_counts_as_zero(monkeypatch) -> None:
    """A particle weighing under NEGLIGIBLE_WEIGHT of the total moves nothing, even an
    entry that is exactly 0 without it (which a weight of 1e-250 would otherwise make
    about 1e-250)."""
    thetas = np.zeros((2, N_DOF))
    thetas[1] = 0.7  # every joint rotated: the null posture's zero moments would move
    weights = np.array([1.0, 1e-250])
    alone = estimate.weighted_mean_covariance(thetas[:1], weights[:1])
    both = estimate.weighted_mean_covariance(thetas, weights)
    assert np.array_equal(both[0], alone[0]) and np.array_equal(both[1], alone[1])
    monkeypatch.setattr(estimate, "NEGLIGIBLE_WEIGHT", 0.0)  # the premise: it would move
    assert not np.array_equal(estimate.weighted_mean_covariance(thetas, weights)[0], alone[0])


def test_weighted_mean_covariance_refuses_mismatched_weights() -> None:
    with pytest.raises(ValueError, match="weights must have shape"):
        estimate.weighted_mean_covariance(np.zeros((4, N_DOF)), np.ones(3))


# --- the fit proposal's draw without replacement ----------------------------------------


@pytest.mark.parametrize(("n", "k"), [(512, 102), (7, 7), (1, 1), (5, 0), (2000, 3)])
def test_without_replacement_equals_its_numpy_reference(n: int, k: int) -> None:
    uniforms = np.random.default_rng(n + k).random(k)
    got = resampling_kernels.without_replacement(n, uniforms)
    assert np.array_equal(got, resampling.without_replacement(n, uniforms))
    assert len(np.unique(got)) == k and np.all((got >= 0) & (got < n))


def test_without_replacement_at_the_top_of_the_unit_interval() -> None:
    # u just below 1 with n - i a power of two: the product may round up to n - i
    top = np.nextafter(1.0, 0.0)
    got = resampling_kernels.without_replacement(8, np.full(8, top))
    assert sorted(got.tolist()) == list(range(8))
    assert np.array_equal(got, resampling.without_replacement(8, np.full(8, top)))


def test_without_replacement_is_uniform_over_the_particles() -> None:
    """Each of 16 particles chosen 4 times in 16 per draw of 4, over 20,000 draws: a
    chi-square (15 DOF) far below its 0.1% point (37.7) for a uniform choice; the first
    pick alone uniform too (the order is random, not only the set)."""
    rng = np.random.default_rng(3)
    n, k, draws = 16, 4, 20_000
    counts = np.zeros(n)
    first = np.zeros(n)
    for _ in range(draws):
        index = resampling_kernels.without_replacement(n, rng.random(k))
        counts[index] += 1
        first[index[0]] += 1
    expected = draws * k / n
    assert np.sum((counts - expected) ** 2 / expected) < 37.7
    assert np.sum((first - draws / n) ** 2 / (draws / n)) < 37.7


def test_without_replacement_refuses_more_than_the_population() -> None:
    with pytest.raises(ValueError, match="k <= n"):
        resampling_kernels.without_replacement(3, np.zeros(4))


# --- the clamp of a stage's joints ------------------------------------------------------


@pytest.mark.parametrize("space", ["anatomical", "attitude"])
def test_clamp_of_some_joints_is_the_whole_clamp_on_them(space: str) -> None:
    rom = limits.RangeOfMotion.healthy_adult()
    thetas = np.random.default_rng(5).normal(0.0, 1.2, (200, N_DOF))  # most joints out
    whole = rom.clamp(thetas, space)
    for part in body_partitions():
        got = rom.clamp(thetas, space, dofs=part.dofs)
        assert np.array_equal(got[:, part.dofs], whole[:, part.dofs])
        others = np.setdiff1d(np.arange(N_DOF), part.dofs)
        assert np.array_equal(got[:, others], thetas[:, others])
        assert not np.array_equal(got[:, part.dofs], thetas[:, part.dofs])  # it clamped


def test_a_stage_box_clamps_its_joints_as_the_whole_clamp() -> None:
    """``StageBox.clamp``: the whole clamp's values on the stage's DOFs (all that the
    restricted motion keeps), the other DOFs as given."""
    from jointbench.estimators.pf.backend import CompiledBox

    box = CompiledBox(limits.RangeOfMotion.healthy_adult())
    thetas = np.random.default_rng(8).normal(0.0, 1.2, (50, N_DOF))
    whole = box.rom.clamp(thetas, "anatomical")
    for part in body_partitions():
        got = box.restricted(part.dofs).clamp(thetas, "anatomical")
        assert np.array_equal(got[:, part.dofs], whole[:, part.dofs])
        others = np.setdiff1d(np.arange(N_DOF), part.dofs)
        assert np.array_equal(got[:, others], thetas[:, others])
