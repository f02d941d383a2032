"""The particle filter, its likelihood, motion models and range-of-motion trimming."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from jointbench.estimators import motion, registry, resampling
from jointbench.estimators.base import Frame, Observations, run
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import GaussianLikelihood, ParticleFilter
from jointbench.models import rotations
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.limits import RangeOfMotion
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_OBS, N_POINTS, Skeleton
from jointbench.testing.recordings import (
    LEG_DOFS,
    rms_deg,
    smooth_states,
)
from jointbench.testing.recordings import bent_recording as recording
from jointbench.testing.recordings import with_missing as holed


@pytest.fixture(scope="module")
def slow():
    truth = smooth_states(40)
    obs, cal = recording(truth)
    return obs, cal, truth


def _run(est, obs, cal, seed=0, noise=None):
    return run(est, obs, cal, noise or NoiseModel.paper(), np.random.default_rng(seed))


# --- hyperparameters ------------------------------------------------------------


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"particles": 0}, "particles"),
        ({"particles": -3}, "particles"),
        ({"resampling": "roulette"}, "resampling"),
        ({"trigger": "sometimes"}, "trigger"),
        ({"ess_threshold": 0.0}, "ess_threshold"),
        ({"ess_threshold": 1.5}, "ess_threshold"),
        ({"rom_trimming": "cut"}, "rom_trimming"),
        ({"rom_space": "euler"}, "rom_space"),
        ({"rom_redraws": -1}, "rom_redraws"),
        ({"motion": "teleport"}, "motion"),
        ({"damping": 1.0}, "damping"),
        ({"likelihood": "cauchy"}, "likelihood"),
    ],
)
def test_check_params_names_the_parameter(params, named) -> None:
    with pytest.raises(ValueError, match=named):
        ParticleFilter(**params).check_params()
    with pytest.raises(registry.ConfigError, match=named):
        registry.build("pf", params)


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(ValueError) as e:
        ParticleFilter(resampling="roulette").check_params()
    for name in resampling.SCHEMES:
        assert repr(name) in str(e.value)
    with pytest.raises(ValueError) as e:
        ParticleFilter(motion="teleport").check_params()
    assert "'random-walk'" in str(e.value) and "'constant-velocity'" in str(e.value)


def test_defaults_are_the_papers() -> None:
    est = registry.build("pf")
    assert isinstance(est, ParticleFilter)
    assert (est.particles, est.resampling, est.trigger, est.motion) == (
        512,
        "multinomial",
        "always",
        "random-walk",
    )
    assert (est.ess_threshold, est.rom_trimming, est.rom_space) == (0.5, "reject", "attitude")
    assert not [k for k in vars(est) if k.endswith("_")]


# --- likelihood -----------------------------------------------------------------


def _correlated_cov(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sd = rng.uniform(0.005, 0.05, N_OBS)
    a = rng.standard_normal((N_OBS, 8))
    corr = a @ a.T + np.diag(rng.uniform(1, 3, N_OBS))
    corr /= np.sqrt(np.outer(np.diag(corr), np.diag(corr)))
    return corr * np.outer(sd, sd)


@pytest.mark.parametrize("missing", [[], [2, 5], [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]])
def test_gaussian_likelihood_is_the_marginal_density_of_the_observed_points(missing) -> None:
    skeleton = Skeleton.default()
    cov = _correlated_cov()
    rng = np.random.default_rng(1)
    particles = rotations.integrate(np.zeros((7, N_DOF)), 0.2 * rng.standard_normal((7, N_DOF)))
    y = forward_kinematics(skeleton, particles[:1])[0] + 0.02 * rng.standard_normal(N_OBS)
    tracked = np.ones(N_POINTS, bool)
    tracked[missing] = False
    mask = np.repeat(tracked, 3)
    y[~mask] = np.nan  # never read
    got = GaussianLikelihood(skeleton, cov)(particles, y, mask)
    pred = forward_kinematics(skeleton, particles)[:, mask]
    block = cov[np.ix_(mask, mask)]
    expected = [multivariate_normal(p, block).logpdf(y[mask]) for p in pred]
    np.testing.assert_allclose(got, expected, rtol=1e-10)


def test_gaussian_likelihood_caches_one_factor_per_mask_and_is_zero_without_data() -> None:
    lik = GaussianLikelihood(Skeleton.default(), NoiseModel.paper().obs_cov)
    particles = np.zeros((3, N_DOF))
    y = forward_kinematics(Skeleton.default(), particles[:1])[0]
    full = np.ones(N_OBS, bool)
    part = full.copy()
    part[:9] = False
    for mask in (full, part, full, part):
        lik(particles, y, mask)
    assert len(lik.factors) == 2
    np.testing.assert_array_equal(lik(particles, y, np.zeros(N_OBS, bool)), np.zeros(3))


# --- whole runs -----------------------------------------------------------------


def test_recovers_noiseless_smooth_motion(slow) -> None:
    obs, cal, truth = slow
    traj = _run(ParticleFilter(), obs, cal)
    assert rms_deg(traj.states, truth) <= np.rad2deg(ParticleFilter.recovery_tolerance)
    # The hips and knees (the paper's joints) are well observed: tighter.
    assert rms_deg(traj.states, truth, LEG_DOFS) < 6.0
    assert traj.valid.all() and not traj.partial.any()
    assert traj.diagnostics["resampled"].all()
    assert np.all(traj.diagnostics["ess"] >= 1 - 1e-9)
    assert np.all(traj.diagnostics["ess"] <= 512 + 1e-9)
    assert np.all(np.isfinite(traj.diagnostics["log_likelihood"]))


def test_covariance_is_the_weighted_tangent_covariance_and_optional(slow) -> None:
    obs, cal, _ = slow
    frames = list(obs.frames())[:3]
    est = ParticleFilter(particles=300, trigger="ess", ess_threshold=0.01)
    est.reset(cal.skeleton, cal, NoiseModel.paper().scaled(obs=5.0), np.random.default_rng(0))
    for frame in frames:
        e = est.step(frame)
    weights = np.exp(est.cloud_.log_weights)
    thetas = est.cloud_.particles.thetas
    # No resampling happened (threshold 1%), so the stored cloud is the estimated one.
    assert not e.diagnostics["resampled"]
    np.testing.assert_allclose(e.state, rotations.weighted_mean(thetas, weights), atol=1e-12)
    np.testing.assert_allclose(
        e.covariance, rotations.tangent_covariance(thetas, e.state, weights), atol=1e-14
    )
    assert np.all(np.linalg.eigvalsh(e.covariance) > -1e-15)
    traj = _run(ParticleFilter(particles=64, covariance=False), obs, cal)
    assert traj.covariances is None


def test_same_seed_same_result_different_seed_different_particles(slow) -> None:
    obs, cal, _ = slow
    a = _run(ParticleFilter(particles=128), obs, cal, seed=5)
    b = _run(ParticleFilter(particles=128), obs, cal, seed=5)
    c = _run(ParticleFilter(particles=128), obs, cal, seed=6)
    np.testing.assert_array_equal(a.states, b.states)
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k])
    assert not np.array_equal(a.states, c.states)

    def cloud(seed):
        est = ParticleFilter(particles=128)
        est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(seed))
        for frame in list(obs.frames())[:4]:
            est.step(frame)
        return est.cloud_.particles.thetas

    np.testing.assert_array_equal(cloud(1), cloud(1))
    assert not np.array_equal(cloud(1), cloud(2))


def test_thousands_of_particles_and_a_far_off_observation_do_not_underflow(slow) -> None:
    obs, cal, _ = slow
    far = Observations(obs.time[:3], obs.points[:3] + 1.0, obs.tracked[:3])  # 1 m off
    traj = _run(ParticleFilter(particles=4096), far, cal)
    ll = traj.diagnostics["log_likelihood"]
    # exp(ll) underflows to 0 in double precision; the log-weights do not.
    assert np.all(np.isfinite(ll)) and np.all(ll < -1e4)
    assert np.all(np.exp(ll) == 0.0)
    assert np.all(np.isfinite(traj.states))
    assert np.all(traj.diagnostics["ess"] >= 1 - 1e-9)


def test_some_points_missing_keep_running(slow) -> None:
    obs, cal, truth = slow
    gap = slice(10, 25)
    traj = _run(ParticleFilter(particles=256), holed(obs, gap, [3, 4, 5, 8]), cal)
    assert traj.partial[gap].all() and not traj.partial[:10].any()
    assert traj.valid.all() and np.all(np.isfinite(traj.states))
    assert np.all(np.isfinite(traj.diagnostics["log_likelihood"]))


def test_no_point_tracked_predicts_only(slow) -> None:
    obs, cal, truth = slow
    gap = slice(10, 18)
    traj = _run(ParticleFilter(particles=256), holed(obs, gap, None), cal)
    assert traj.partial[gap].all() and not traj.partial[18:].any()
    assert not traj.diagnostics["resampled"][gap].any()
    np.testing.assert_array_equal(traj.diagnostics["log_likelihood"][gap], 0.0)
    # Resampled just before the gap: uniform weights stay uniform while predicting.
    np.testing.assert_allclose(traj.diagnostics["ess"][gap], 256)
    assert np.all(np.isfinite(traj.states))
    assert rms_deg(traj.states[-5:], truth[-5:], LEG_DOFS) < 8.0


def test_nan_coordinates_of_a_tracked_point_are_treated_as_missing(slow) -> None:
    obs, cal, _ = slow
    est = ParticleFilter(particles=64)
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    points = obs.points[1].copy()
    points[4] = np.nan
    e = est.step(Frame(time=obs.time[1], points=points, tracked=np.ones(N_POINTS, bool)))
    assert e.partial and e.valid
    assert np.all(np.isfinite(e.state)) and np.isfinite(e.diagnostics["log_likelihood"])


def test_diagnostics_keys_are_the_same_every_frame(slow) -> None:
    obs, cal, _ = slow
    est = ParticleFilter(particles=32)
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    keys = []
    for frame in holed(obs, slice(2, 4), None).frames():
        keys.append(tuple(sorted(est.step(frame).diagnostics)))
    assert set(keys) == {("clamped", "ess", "log_likelihood", "resampled")}


@pytest.mark.parametrize("scheme", sorted(resampling.SCHEMES))
@pytest.mark.parametrize("trigger", sorted(resampling.TRIGGERS))
def test_every_scheme_and_trigger_runs(slow, scheme, trigger) -> None:
    obs, cal, truth = slow
    # The threshold applies to the ESS trigger only (a non-default one is refused otherwise).
    threshold = {"ess_threshold": 0.3} if trigger == "ess" else {}
    est = ParticleFilter(particles=256, resampling=scheme, trigger=trigger, **threshold)
    # Wider observation noise keeps the ESS high enough for the trigger to matter.
    traj = _run(est, obs, cal, noise=NoiseModel.paper().scaled(obs=4.0))
    resampled = traj.diagnostics["resampled"].astype(bool)
    ess = traj.diagnostics["ess"]
    if trigger == "always":
        assert resampled.all()
    else:
        np.testing.assert_array_equal(resampled, ess < 0.3 * 256)
        assert 0 < resampled.sum() < len(resampled)
    assert rms_deg(traj.states, truth, LEG_DOFS) < 8.0


def test_ess_trigger_carries_weights_into_the_marginal_likelihood(slow) -> None:
    obs, cal, _ = slow
    frames = list(obs.frames())[:2]
    noise = NoiseModel.paper().scaled(obs=4.0)
    est = ParticleFilter(particles=200, trigger="ess", ess_threshold=0.01, rom_trimming="none")
    est.reset(cal.skeleton, cal, noise, np.random.default_rng(3))
    est.step(frames[0])
    prior_log_w = est.cloud_.log_weights.copy()
    rng_copy = np.random.default_rng(3)
    rng_copy.bit_generator.state = est.rng_.bit_generator.state
    state_before = est.cloud_.particles
    e = est.step(frames[1])
    # Same draws by hand: the increment is log sum_i W_{t-1,i} g(y | θ_i).
    moved = motion.random_walk(state_before, rng_copy, noise, motion.MotionParams())
    log_g = GaussianLikelihood(cal.skeleton, noise.obs_cov)(
        moved.thetas, frames[1].observation, frames[1].observed_mask
    )
    expected = np.log(np.sum(np.exp(prior_log_w + log_g - log_g.max()))) + log_g.max()
    assert not np.allclose(prior_log_w, prior_log_w[0])  # weights were carried over
    assert e.diagnostics["log_likelihood"] == pytest.approx(expected, rel=1e-12)


# --- motion models --------------------------------------------------------------


def test_random_walk_is_integrate_with_step_sd_noise() -> None:
    noise = NoiseModel.paper()
    theta0 = smooth_states(1)[0]
    state = motion.random_walk_initial(theta0, 5000)
    moved = motion.random_walk(state, np.random.default_rng(0), noise, motion.MotionParams())
    steps = rotations.difference(state.thetas, moved.thetas)
    np.testing.assert_allclose(steps.std(axis=0) / noise.step_sd, 1.0, atol=0.05)
    np.testing.assert_allclose(steps.mean(axis=0) / noise.step_sd, 0.0, atol=0.05)
    expected = rotations.integrate(
        state.thetas, np.random.default_rng(0).standard_normal((5000, N_DOF)) * noise.step_sd
    )
    np.testing.assert_array_equal(moved.thetas, expected)


def test_constant_velocity_without_damping_is_the_random_walk_draw_for_draw() -> None:
    noise = NoiseModel.paper()
    theta0 = smooth_states(1)[0]
    rw = motion.random_walk_initial(theta0, 50)
    cv = motion.constant_velocity_initial(theta0, 50)
    params = motion.MotionParams(damping=0.0)
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    for _ in range(3):
        rw = motion.random_walk(rw, rng_a, noise, params)
        cv = motion.constant_velocity(cv, rng_b, noise, params)
    np.testing.assert_allclose(cv.thetas, rw.thetas, atol=1e-15)


def test_constant_velocity_keeps_moving_at_its_velocity() -> None:
    quiet = NoiseModel(np.zeros(N_DOF), NoiseModel.paper().obs_cov)
    v = np.zeros((1, N_DOF))
    v[0, JOINT_SLICES["r_knee"]] = 0.01
    v[0, JOINT_SLICES["r_hip"]] = [0.0, 0.0, 0.02]
    state = motion.ParticleState(smooth_states(1), v)
    params = motion.MotionParams(damping=0.5)
    nxt = motion.constant_velocity(state, np.random.default_rng(0), quiet, params)
    np.testing.assert_allclose(rotations.difference(state.thetas, nxt.thetas), 0.5 * v, atol=1e-14)
    np.testing.assert_allclose(nxt.velocities, 0.5 * v)


def test_constant_velocity_steps_are_as_large_as_the_random_walks_once_stationary() -> None:
    noise = NoiseModel.paper()
    params = motion.MotionParams(damping=0.8)
    state = motion.constant_velocity_initial(np.zeros(N_DOF), 4000)
    rng = np.random.default_rng(0)
    for _ in range(25):  # 0.8**50 ~ 1e-5: the start at rest is forgotten
        state = motion.constant_velocity(state, rng, noise, params)
    np.testing.assert_allclose(state.velocities.std(axis=0) / noise.step_sd, 1.0, atol=0.06)


def test_pf_runs_with_constant_velocity_and_resamples_velocities(slow) -> None:
    obs, cal, truth = slow
    est = ParticleFilter(particles=256, motion="constant-velocity", damping=0.8)
    traj = _run(est, obs, cal)
    assert np.all(np.isfinite(traj.states))
    assert est.cloud_.particles.velocities.shape == (256, N_DOF)
    assert np.all(np.isfinite(est.cloud_.particles.velocities))
    assert np.any(est.cloud_.particles.velocities != 0)
    assert rms_deg(traj.states, truth, LEG_DOFS) < 8.0


def test_particle_state_take_and_put_keep_velocities_with_their_particles() -> None:
    thetas = np.arange(5 * N_DOF, dtype=float).reshape(5, N_DOF)
    state = motion.ParticleState(thetas, -thetas)
    taken = state.take(np.array([4, 4, 0]))
    np.testing.assert_array_equal(taken.thetas, thetas[[4, 4, 0]])
    np.testing.assert_array_equal(taken.velocities, -thetas[[4, 4, 0]])
    put = state.put(np.array([1]), motion.ParticleState(thetas[:1] + 0.5, thetas[:1]))
    np.testing.assert_array_equal(put.thetas[1], thetas[0] + 0.5)
    np.testing.assert_array_equal(put.velocities[1], thetas[0])
    np.testing.assert_array_equal(state.thetas, thetas)  # the original is unchanged


def test_unknown_motion_and_trimming_names() -> None:
    with pytest.raises(ValueError, match="motion model 'x'; valid: 'random-walk'"):
        motion.get_motion_model("x")
    with pytest.raises(ValueError, match="'reject', 'clamp', 'none'"):
        motion.get_trimming("x")


# --- range-of-motion trimming ---------------------------------------------------


@dataclasses.dataclass
class BoxROM:
    """A test range: |component| <= half_width on every DOF, in both spaces."""

    half_width: float
    clamps: int = 0

    def within(self, thetas, space):
        return np.all(np.abs(thetas) <= self.half_width, axis=-1)

    def clamp(self, thetas, space):
        self.clamps += 1
        return np.clip(thetas, -self.half_width, self.half_width)


def _trim(mode: str, rom, n: int = 2000, seed: int = 0, start: float = 0.0):
    noise = NoiseModel(np.full(N_DOF, 0.05), NoiseModel.paper().obs_cov)
    previous = motion.random_walk_initial(np.full(N_DOF, start), n)
    return motion.propagate_trimmed(
        previous,
        motion.get_motion_model("random-walk"),
        motion.get_trimming(mode),
        np.random.default_rng(seed),
        noise,
        motion.MotionParams(),
        rom,
        "attitude",
        attempts=5,
    )


def test_trimming_none_leaves_particles_outside() -> None:
    out = _trim("none", BoxROM(0.06))
    assert out.clamped == 0
    assert not BoxROM(0.06).within(out.state.thetas, "attitude").all()


def test_trimming_clamp_clamps_every_outside_particle_onto_the_box() -> None:
    raw = _trim("none", BoxROM(0.06)).state.thetas
    outside = ~BoxROM(0.06).within(raw, "attitude")
    out = _trim("clamp", BoxROM(0.06))
    assert out.clamped == outside.sum() > 0
    assert BoxROM(0.06).within(out.state.thetas, "attitude").all()
    # Particles already inside are untouched.
    np.testing.assert_array_equal(out.state.thetas[~outside], raw[~outside])


def test_trimming_reject_redraws_before_it_clamps() -> None:
    # A box 3 SDs wide: about 5% of the 19-D draws fall outside it.
    out = _trim("reject", BoxROM(0.15))
    assert BoxROM(0.15).within(out.state.thetas, "attitude").all()
    clamp_only = _trim("clamp", BoxROM(0.15))
    assert clamp_only.clamped > 50
    # Redraws get (nearly) all of them back inside without touching the bound.
    assert out.clamped < clamp_only.clamped / 10
    on_bound = np.isclose(np.abs(out.state.thetas), 0.15).any(axis=1).sum()
    assert on_bound == out.clamped
    # Redrawn particles are new draws, not the clamped ones.
    assert not np.array_equal(out.state.thetas, clamp_only.state.thetas)
    # Starting at the bound, half the draws fall outside every time: some get clamped.
    at_limit = _trim("reject", BoxROM(0.15), start=0.15)
    assert at_limit.clamped > 0
    assert BoxROM(0.15).within(at_limit.state.thetas, "attitude").all()


def test_constant_velocity_of_a_clamped_particle_is_the_step_it_took() -> None:
    noise = NoiseModel(np.full(N_DOF, 0.05), NoiseModel.paper().obs_cov)
    cv = motion.get_motion_model("constant-velocity")
    rom = BoxROM(0.02)  # the first step from rest has SD sqrt(1 - 0.9²) 0.05 = 0.022
    previous = cv.initial(np.zeros(N_DOF), 500)
    out = motion.propagate_trimmed(
        previous,
        cv,
        motion.get_trimming("clamp"),
        np.random.default_rng(1),
        noise,
        motion.MotionParams(),
        rom,
        "attitude",
        0,
    )
    assert out.clamped > 0
    np.testing.assert_allclose(
        out.state.velocities, rotations.difference(previous.thetas, out.state.thetas), atol=1e-12
    )


def at_knee_limit(n_frames: int = 12) -> np.ndarray:
    """Knees held at the hyperextension bound: about half of each draw falls beyond it."""
    rom = RangeOfMotion.healthy_adult()
    truth = np.zeros((n_frames, N_DOF))
    for knee in ("r_knee", "l_knee"):
        i = JOINT_SLICES[knee].start
        truth[:, i] = rom.lower[i] + 1e-3
    return truth


@pytest.mark.parametrize("mode", ["reject", "clamp"])
@pytest.mark.parametrize("space", ["attitude", "anatomical"])
def test_pf_keeps_particles_in_the_ranges_of_motion(mode, space) -> None:
    obs, cal = recording(at_knee_limit())
    est = ParticleFilter(particles=256, rom_trimming=mode, rom_space=space)
    traj = _run(est, obs, cal)
    rom = RangeOfMotion.healthy_adult()
    assert rom.within(est.cloud_.particles.thetas, space).all()
    assert traj.diagnostics["clamped"].sum() > 0
    assert np.all(np.isfinite(traj.states))


def test_pf_without_trimming_lets_the_knees_hyperextend() -> None:
    obs, cal = recording(at_knee_limit())
    est = ParticleFilter(particles=256, rom_trimming="none")
    traj = _run(est, obs, cal)
    assert not RangeOfMotion.healthy_adult().within(est.cloud_.particles.thetas, "attitude").all()
    assert traj.diagnostics["clamped"].sum() == 0
