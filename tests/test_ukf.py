"""The unscented Kalman filter: manifold hooks, batching equal to filterpy's loops, repairs."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from jointbench.estimators import motion, registry
from jointbench.estimators.base import Frame, run
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.ukf import (
    EIGENVALUE_FLOOR,
    BatchedMerweSigmaPoints,
    UnscentedKalman,
    filter_step,
    kinematic_model,
    make_filter,
    manifold_mean,
    repair_covariance,
    state_residual,
)
from jointbench.models import rotations
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.limits import RangeOfMotion
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_OBS, N_POINTS, Skeleton
from jointbench.testing.recordings import (
    LEG_DOFS,
    noiseless_recording,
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


def _run(est, obs, cal, noise=None, seed=0):
    return run(est, obs, cal, noise or NoiseModel.paper(), np.random.default_rng(seed))


def _cloud(n: int, spread: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centre = smooth_states(1)[0]
    return rotations.integrate(np.tile(centre, (n, 1)), spread * rng.standard_normal((n, N_DOF)))


# --- hyperparameters ------------------------------------------------------------


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": 1.5}, "alpha"),
        ({"beta": -1.0}, "beta"),
        ({"kappa": -19.0}, "kappa"),
        ({"rom_space": "euler"}, "rom_space"),
    ],
)
def test_check_params_names_the_parameter(params, named) -> None:
    with pytest.raises(ValueError, match=named):
        UnscentedKalman(**params).check_params()
    with pytest.raises(registry.ConfigError, match=named):
        registry.build("ukf", params)


# --- manifold hooks -------------------------------------------------------------


def test_residual_is_filterpys_a_minus_b() -> None:
    a, b = _cloud(2, 0.3)
    np.testing.assert_allclose(rotations.integrate(b, state_residual(a, b)), a, atol=1e-12)
    # Broadcasting over sigma points, as the batched transform uses it.
    many = _cloud(5, 0.3, seed=1)
    np.testing.assert_allclose(
        state_residual(many, b[None]), [state_residual(m, b) for m in many], atol=1e-15
    )


@pytest.mark.parametrize("spread_deg", [0.2, 2.0])
def test_manifold_mean_equals_weighted_mean_on_a_concentrated_cloud(spread_deg) -> None:
    spread = np.deg2rad(spread_deg)
    cloud = _cloud(200, spread)
    weights = np.random.default_rng(3).uniform(0.1, 1.0, 200)
    got = manifold_mean(cloud, weights)
    expected = rotations.weighted_mean(cloud, weights)
    # Karcher (tangent) and chordal means differ by far less than the spread squared.
    np.testing.assert_allclose(rotations.difference(expected, got), 0.0, atol=1e-2 * spread**2)
    # Its defining property: the weighted residuals sum to zero at the mean.
    w = weights / weights.sum()
    np.testing.assert_allclose(w @ rotations.difference(got, cloud), 0.0, atol=1e-11)


def test_manifold_mean_takes_merwe_negative_weights() -> None:
    points = BatchedMerweSigmaPoints(N_DOF, 0.1, 2.0, 0.0, state_add=rotations.integrate)
    assert points.Wm[0] < -50  # strongly negative centre weight
    x = smooth_states(1)[0]
    x[JOINT_SLICES["r_hip"]] = [0.0, 0.0, np.pi - 0.01]  # near the wrap at pi
    cov = np.diag(np.full(N_DOF, np.deg2rad(3.0) ** 2))
    sigmas = points.sigma_points(x, cov)
    mean = manifold_mean(sigmas, points.Wm)
    np.testing.assert_allclose(rotations.difference(x, mean), 0.0, atol=1e-10)
    # Off-centre reference: the iteration still finds the zero of the weighted residuals.
    shifted = manifold_mean(sigmas[::-1].copy(), points.Wm[::-1].copy())
    np.testing.assert_allclose(
        points.Wm[::-1] @ rotations.difference(shifted, sigmas[::-1]), 0.0, atol=1e-9
    )


def test_batched_sigma_points_equal_filterpys() -> None:
    x = smooth_states(1)[0]
    a = np.random.default_rng(0).standard_normal((N_DOF, N_DOF))
    cov = 0.01 * (a @ a.T / N_DOF + np.eye(N_DOF))
    for alpha, kappa in ((1.0, 0.0), (0.3, 3.0 - N_DOF + 1.0)):
        ours = BatchedMerweSigmaPoints(N_DOF, alpha, 2.0, kappa, state_add=rotations.integrate)
        theirs = MerweScaledSigmaPoints(
            N_DOF, alpha, 2.0, kappa, subtract=lambda x, d: rotations.integrate(x, -d)
        )
        np.testing.assert_allclose(
            ours.sigma_points(x, cov), theirs.sigma_points(x, cov), atol=1e-14
        )
        np.testing.assert_array_equal(ours.Wm, theirs.Wm)
        np.testing.assert_array_equal(ours.Wc, theirs.Wc)


def test_batched_filter_step_equals_plain_filterpy_with_the_same_hooks(slow) -> None:
    obs, cal, _ = slow
    noise = NoiseModel.paper()
    model = kinematic_model(cal.skeleton, noise, rom=None, rom_space="attitude")
    x0 = smooth_states(1)[0]
    p0 = np.diag(np.full(N_DOF, np.deg2rad(4.0) ** 2))
    ours = make_filter(model, x0, p0, alpha=0.5, beta=2.0, kappa=0.0)

    mask = np.ones(N_OBS, bool)
    mask[9:15] = False  # left elbow and hand missing

    def hx(x):
        return forward_kinematics(cal.skeleton, x[None])[0][mask]

    theirs = UnscentedKalmanFilter(
        dim_x=N_DOF,
        dim_z=N_OBS,
        dt=1.0,
        hx=hx,
        fx=lambda x, dt: x,
        points=MerweScaledSigmaPoints(
            N_DOF, 0.5, 2.0, 0.0, subtract=lambda x, d: rotations.integrate(x, -d)
        ),
        x_mean_fn=manifold_mean,
        z_mean_fn=lambda s, w: w @ s,
        residual_x=state_residual,
        state_add=rotations.integrate,
    )
    theirs.x, theirs.P = x0.copy(), p0.copy()
    theirs.Q = np.diag(noise.step_sd**2)
    z = obs.points[5].reshape(N_OBS) + 0.01
    for _ in range(2):
        filter_step(ours, model, z, mask)
        theirs.predict()
        theirs.update(z[mask], R=noise.obs_cov[np.ix_(mask, mask)])
        np.testing.assert_allclose(ours.x, theirs.x, atol=1e-12)
        np.testing.assert_allclose(ours.P, theirs.P, atol=1e-12)


# --- covariance repair ----------------------------------------------------------


def test_repair_covariance() -> None:
    good = np.diag([1.0, 2.0, 3.0])
    same, repaired = repair_covariance(good)
    assert not repaired
    np.testing.assert_array_equal(same, good)
    bad = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # eigenvalue -1
    bad[0, 2] = 1e-3  # and not symmetric
    fixed, repaired = repair_covariance(bad)
    assert repaired
    np.testing.assert_array_equal(fixed, fixed.T)
    assert np.linalg.eigvalsh(fixed).min() >= EIGENVALUE_FLOOR * 0.99
    np.linalg.cholesky(fixed)
    nan, repaired = repair_covariance(np.full((3, 3), np.nan))
    assert repaired and np.all(np.isfinite(nan))


def test_a_covariance_that_is_not_positive_definite_is_repaired_and_counted(slow) -> None:
    obs, cal, _ = slow
    est = UnscentedKalman()
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    frames = list(obs.frames())
    est.step(frames[0])
    # Break the covariance: a large negative eigenvalue (e.g. after round-off in P - K S K').
    broken = est.filter_.P.copy()
    broken[6, 6] = -1.0
    est.filter_.P = broken
    e = est.step(frames[1])
    assert e.diagnostics["repaired"] >= 1
    assert e.valid and np.all(np.isfinite(e.state))
    np.linalg.cholesky(e.covariance)
    later = [est.step(f) for f in frames[2:6]]
    assert all(x.diagnostics["repaired"] == 0 for x in later)


# --- whole runs -----------------------------------------------------------------


def test_recovers_noiseless_smooth_motion(slow) -> None:
    obs, cal, truth = slow
    traj = _run(UnscentedKalman(), obs, cal)
    assert rms_deg(traj.states, truth) <= np.rad2deg(UnscentedKalman.recovery_tolerance)
    assert rms_deg(traj.states, truth, LEG_DOFS) < 1.5
    assert traj.valid.all() and not traj.partial.any()
    assert np.all(traj.diagnostics["repaired"] == 0)
    assert np.all(traj.diagnostics["observed"] == N_OBS)
    for cov in traj.covariances:
        np.linalg.cholesky(cov)


def test_deterministic_and_independent_of_the_rng(slow) -> None:
    obs, cal, _ = slow
    a = _run(UnscentedKalman(), obs, cal, seed=1)
    b = _run(UnscentedKalman(), obs, cal, seed=2)
    np.testing.assert_array_equal(a.states, b.states)


def test_some_points_missing_update_with_the_observed_rows(slow) -> None:
    obs, cal, truth = slow
    gap = slice(10, 25)
    traj = _run(UnscentedKalman(), holed(obs, gap, [3, 4, 5, 8]), cal)
    assert traj.partial[gap].all() and not traj.partial[:10].any()
    np.testing.assert_array_equal(traj.diagnostics["observed"][gap], N_OBS - 12)
    assert np.all(np.isfinite(traj.states))
    assert rms_deg(traj.states, truth, LEG_DOFS) < 3.0


def test_no_point_tracked_predicts_only(slow) -> None:
    obs, cal, truth = slow
    est = UnscentedKalman()
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    frames = list(holed(obs, slice(5, 8), None).frames())
    for f in frames[:5]:
        before = est.step(f)
    e = est.step(frames[5])
    assert e.partial and e.valid
    np.testing.assert_allclose(e.state, before.state, atol=1e-14)  # random walk: mean stays
    q = np.diag(NoiseModel.paper().step_sd ** 2)
    np.testing.assert_allclose(e.covariance, before.covariance + q, atol=1e-15)
    assert e.diagnostics["observed"] == 0
    assert e.diagnostics["log_likelihood"] == 0.0 and e.diagnostics["nis"] == 0.0
    rest = [est.step(f) for f in frames[6:]]
    assert not rest[-1].partial
    assert rms_deg(np.array([r.state for r in rest[-5:]]), truth[-5:], LEG_DOFS) < 3.0


def test_nan_coordinates_of_a_tracked_point_are_treated_as_missing(slow) -> None:
    obs, cal, _ = slow
    est = UnscentedKalman()
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    points = obs.points[1].copy()
    points[7, 1] = np.nan
    e = est.step(Frame(time=obs.time[1], points=points, tracked=np.ones(N_POINTS, bool)))
    assert e.partial and e.diagnostics["observed"] == N_OBS - 1
    assert np.all(np.isfinite(e.state))


def test_state_is_clamped_onto_the_ranges_of_motion_after_each_update() -> None:
    # Observations of hyperextended knees (20 deg beyond the healthy range's bound).
    rom = RangeOfMotion.healthy_adult()
    truth = np.zeros((15, N_DOF))
    for knee in ("r_knee", "l_knee"):
        i = JOINT_SLICES[knee].start
        truth[:, i] = np.linspace(0.0, rom.lower[i] - np.deg2rad(20), 15)
    obs, cal = recording(truth)
    for space in ("attitude", "anatomical"):
        traj = _run(UnscentedKalman(rom_space=space), obs, cal)
        assert rom.within(traj.states, space).all()
        knee = JOINT_SLICES["r_knee"].start
        assert traj.states[-1, knee] == pytest.approx(rom.lower[knee], abs=1e-9)
    free = _run(UnscentedKalman(enforce_rom=False), obs, cal)
    assert not rom.within(free.states[-1:], "attitude").all()


def test_nis_is_consistent_on_data_drawn_from_the_model() -> None:
    # A random walk observed with Σy noise, filtered with the same model: the normalised
    # innovations are chi-square with 36 DOF on average (mildly nonlinear FK).
    rng = np.random.default_rng(7)
    skeleton = Skeleton.default()
    noise = NoiseModel.paper()
    n = 120
    theta = smooth_states(1)[0]
    truth = np.empty((n, N_DOF))
    for t in range(n):
        theta = rotations.integrate(theta, noise.step_sd * rng.standard_normal(N_DOF))
        truth[t] = theta
    y = forward_kinematics(skeleton, truth) + rng.standard_normal((n, N_OBS)) @ noise.obs_chol.T
    obs, cal = recording(truth, skeleton)
    obs = type(obs)(obs.time, y.reshape(n, N_POINTS, 3), obs.tracked)
    cal = type(cal)(skeleton=skeleton, theta0=smooth_states(1)[0], body_R_sensor=np.eye(3))
    traj = _run(UnscentedKalman(enforce_rom=False), obs, cal, noise=noise)
    nis = traj.diagnostics["nis"][10:]
    # The mean of 110 chi-square(36) values has SD 0.8; leave room for the linearisation.
    assert 32.0 < nis.mean() < 40.0
    assert np.all(np.isfinite(traj.diagnostics["log_likelihood"]))


def test_diagnostics_keys_are_the_same_every_frame(slow) -> None:
    obs, cal, _ = slow
    est = UnscentedKalman()
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    keys = {tuple(sorted(est.step(f).diagnostics)) for f in holed(obs, slice(2, 4), None).frames()}
    assert keys == {("log_likelihood", "nis", "observed", "repaired")}


def test_load_range_of_motion_is_the_healthy_adult_one() -> None:
    rom = motion.load_range_of_motion()
    ref = RangeOfMotion.healthy_adult()
    np.testing.assert_array_equal(rom.lower, ref.lower)
    np.testing.assert_array_equal(rom.upper, ref.upper)


def test_compiled_and_reference_kinematic_models_agree() -> None:
    """The compiled kernels change the speed of the UKF, not its numbers."""

    from jointbench.estimators.base import run as run_estimator

    obs, cal, _truth = noiseless_recording(40)
    runs = [
        run_estimator(
            UnscentedKalman(compiled=c), obs, cal, NoiseModel.paper(), np.random.default_rng(0)
        )
        for c in (True, False)
    ]
    np.testing.assert_allclose(runs[0].states, runs[1].states, atol=1e-9)
    np.testing.assert_allclose(runs[0].covariances, runs[1].covariances, atol=1e-12)
