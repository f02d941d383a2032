"""The offline smoothers (issue 15): ``ukf-rts`` and ``pf-ffbsi`` against closed forms.

* The unscented RTS smoother equals filterpy's ``rts_smoother`` on a linear-Gaussian toy
  (where filterpy's Euclidean ``+`` is correct) and a hand-written Kalman/RTS smoother.
* FFBSi's transition density is the random walk's, through the manifold difference.
* FFBSi on a linear-Gaussian random walk (one revolute DOF, where the manifold is the
  real line) gives the exact RTS smoothed means within its Monte Carlo tolerance.
* Both are registered as offline, and the conformance check of the ``online`` flag fails
  on an estimator that lies about it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Observations, run, stream
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import ParticleFilter
from jointbench.estimators.pf.ffbsi import backward_simulation, transition_log_density
from jointbench.estimators.pf.ffbsi_filter import FFBSiParticleFilter
from jointbench.estimators.ukf import filter_step, linear_model, make_filter
from jointbench.estimators.ukf_rts import UnscentedRTS, rts_smooth
from jointbench.evaluation.scoring.score import interval_map
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_POINTS, Skeleton
from jointbench.testing import linear_gaussian
from jointbench.testing.checks import check_online_declaration
from jointbench.testing.recordings import noiseless_recording

# --- the linear-Gaussian toy -----------------------------------------------------


@pytest.fixture(params=[1.0, 0.5], ids=["alpha1", "alpha0.5"])
def linear_toy(request):
    problem = linear_gaussian.random_problem(np.random.default_rng(42), steps=15)
    model = linear_model(problem.a, problem.h, problem.q, problem.r)
    kf = make_filter(model, problem.x0, problem.p0, alpha=request.param, beta=2.0, kappa=0.0)
    xs, ps = [], []
    for z, m in zip(problem.zs, problem.masks, strict=True):
        filter_step(kf, model, z, m)
        xs.append(kf.x.copy())
        ps.append(kf.P.copy())
    kalman = linear_gaussian.kalman_filter(problem)
    smoothed = linear_gaussian.rts_smoother(problem, kalman)
    reference = (kalman.filtered_x, kalman.filtered_p, *smoothed)
    return kf, model, np.array(xs), np.array(ps), reference


def test_rts_equals_filterpys_rts_smoother_on_the_linear_toy(linear_toy) -> None:
    kf, model, xs, ps, _ = linear_toy
    ours = rts_smooth(kf, model, xs, ps)
    theirs_x, theirs_p, theirs_k = kf.rts_smoother(xs, ps)
    np.testing.assert_allclose(ours.states, theirs_x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.covariances, theirs_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.gains, theirs_k, rtol=0, atol=1e-9)
    # Not vacuous: smoothing moved the earlier states away from the filtered ones.
    assert np.max(np.abs(ours.states[:-1] - xs[:-1])) > 1e-2
    assert ours.repaired == 0


def test_rts_equals_a_hand_written_kalman_rts_smoother(linear_toy) -> None:
    kf, model, xs, ps, (kx, kp, sx, sp) = linear_toy
    np.testing.assert_allclose(xs, kx, rtol=0, atol=1e-9)  # the filter first
    ours = rts_smooth(kf, model, xs, ps)
    np.testing.assert_allclose(ours.states, sx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.covariances, sp, rtol=0, atol=1e-9)


def test_filterpys_mean_update_is_not_the_manifold_one() -> None:
    # Why ukf-rts does not call filterpy's rts_smoother on the kinematic model: its
    # ``xs[k] += K @ r`` adds a tangent step to rotation vectors. On a filtered series
    # of a bent (non-zero) posture, the two differ, and ours lands on x_k ⊕ K r exactly.
    obs, cal, _ = noiseless_recording(12)
    est = UnscentedRTS()
    list(stream(est, obs.frames(), cal, NoiseModel.paper(), np.random.default_rng(0)))
    xs = np.array([e.state for e in est.filtered_])
    ps = np.array([e.covariance for e in est.filtered_])
    ours = est.smooth()
    theirs_x, _, gains = est.filter_.rts_smoother(xs, ps)
    np.testing.assert_allclose(gains, ours.gains, atol=1e-9)  # every other line agrees
    assert np.max(np.abs(theirs_x - ours.states)) > 1e-8
    # The smoothed state minus the filtered one, on the manifold, is the gain's step.
    k = 3
    sigmas = est.filter_.points_fn.sigma_points(xs[k], ps[k])
    xb = est.model_.state_mean(est.model_.transition(sigmas), est.filter_.Wm)
    step = gains[k] @ est.model_.state_residual(ours.states[k + 1], xb)
    expected = est.model_.project(est.model_.state_add(xs[k], step))
    np.testing.assert_allclose(ours.states[k], expected, atol=1e-12)


# --- FFBSi -----------------------------------------------------------------------


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_transition_density_is_the_manifold_random_walks(compiled: bool) -> None:
    rng = np.random.default_rng(3)
    sd = np.deg2rad(rng.uniform(1.0, 4.0, N_DOF))
    particles = rng.normal(0.0, 0.6, (7, N_DOF))  # large rotations: the manifold matters
    eps = rng.standard_normal((7, N_DOF)) * sd
    targets = rotations.integrate(particles, eps)  # target j from particle j by step eps_j
    logf = transition_log_density(targets, particles, sd, compiled=compiled)
    assert logf.shape == (7, 7)
    np.testing.assert_allclose(np.diag(logf), -0.5 * np.sum((eps / sd) ** 2, axis=1), atol=1e-9)
    # A Euclidean difference of the attitude vectors would give another number.
    euclid = -0.5 * np.sum(((targets - particles) / sd) ** 2, axis=1)
    assert np.max(np.abs(euclid - np.diag(logf))) > 1e-3


def _bootstrap_pf_1d(ys, q, r, n, rng):
    """A plain bootstrap filter of x_t = x_{t-1} + N(0, q), y_t = x_t + N(0, r), x_{-1} = 0:
    each frame's particles (propagated) and normalised log-weights, before resampling."""
    x = np.zeros(n)
    particles, log_weights = [], []
    for y in ys:
        x = x + rng.normal(0.0, np.sqrt(q), n)
        logw = -0.5 * (y - x) ** 2 / r
        logw -= np.log(np.sum(np.exp(logw - logw.max()))) + logw.max()
        particles.append(x.copy())
        log_weights.append(logw)
        x = x[rng.choice(n, n, p=np.exp(logw))]
    return particles, log_weights


def _exact_rts_1d(ys, q, r):
    xf, pf, xp, pp = [], [], [], []
    x, p = 0.0, 0.0
    for y in ys:
        x, p = x, p + q
        xp.append(x)
        pp.append(p)
        k = p / (p + r)
        x, p = x + k * (y - x), (1 - k) * p
        xf.append(x)
        pf.append(p)
    sx, sp = [xf[-1]], [pf[-1]]
    for t in range(len(ys) - 2, -1, -1):
        g = pf[t] / pp[t + 1]
        sx.insert(0, xf[t] + g * (sx[0] - xp[t + 1]))
        sp.insert(0, pf[t] + g**2 * (sp[0] - pp[t + 1]))
    return np.array(xf), np.array(sx), np.array(sp)


def test_ffbsi_gives_the_exact_rts_smoother_on_a_linear_gaussian_random_walk() -> None:
    """One revolute DOF (the right elbow: the manifold is the real line there)."""
    rng = np.random.default_rng(11)
    q, r, steps, n, m = 0.04, 0.25, 25, 1000, 300
    truth = np.cumsum(rng.normal(0.0, np.sqrt(q), steps))
    ys = truth + rng.normal(0.0, np.sqrt(r), steps)
    xs, logws = _bootstrap_pf_1d(ys, q, r, n, rng)
    dof = JOINT_SLICES["r_elbow"].start
    particles = []
    for x in xs:  # every other DOF still: it adds nothing to the transition density
        state = np.zeros((n, N_DOF))
        state[:, dof] = x
        particles.append(state)
    sd = np.ones(N_DOF)
    sd[dof] = np.sqrt(q)
    drawn = backward_simulation(particles, logws, sd, m, np.random.default_rng(0))
    paths = drawn.paths[:, :, dof]
    filtered, mean, var = _exact_rts_1d(ys, q, r)
    # Monte Carlo tolerance: the mean of M backward draws has SD sqrt(var / M) if they
    # were independent; they share the filter's N particles, whose own error is about
    # var / ESS per frame, inflated by the resamplings before it. The weights' ESS is
    # 0.5-0.9 N here (measured: median 874 of 1000); var / (N/4) bounds that error with
    # room for the inflation. 4 SDs of the sum per frame; the frames' z-scores also
    # must not all lean one way (mean |z| is 0.8 for a calibrated estimate).
    tolerance_sd = np.sqrt(var / m + var / (n / 4))
    z = (paths.mean(axis=1) - mean) / tolerance_sd
    assert np.max(np.abs(z)) < 4.0, z
    assert np.mean(np.abs(z)) < 1.5, z
    # Their spread is the smoothing variance. Relative SD of a variance from M draws and
    # from the particles (bounded as above): sqrt(2/M + 2/(N/4)) (0.12 here) per frame; the paths
    # share particles, so allow 4.5 of those at the worst frame and 1.7 on average.
    rel = np.abs(paths.var(axis=1) / var - 1.0)
    sd_rel = np.sqrt(2 / m + 2 / (n / 4))
    assert rel.max() < 4.5 * sd_rel and rel.mean() < 1.7 * sd_rel, (rel, sd_rel)
    # Not the filter: the filtered means are many tolerances away from the smoothed ones.
    assert np.mean(np.abs((filtered - mean) / tolerance_sd)) > 3.0


def test_ffbsi_filter_streams_the_filter_and_runs_the_smoother() -> None:
    obs, cal, _ = noiseless_recording(20)
    noise = NoiseModel.paper()
    plain = run(ParticleFilter(particles=64), obs, cal, noise, np.random.default_rng(4))
    smoother = FFBSiParticleFilter(particles=64, trajectories=16)
    streamed = list(stream(smoother, obs.frames(), cal, noise, np.random.default_rng(4)))
    # The forward pass draws exactly what the filter alone draws (its own generator is
    # spawned, not drawn from the run's).
    np.testing.assert_array_equal(np.array([e.state for e in streamed]), plain.states)
    traj = run(
        FFBSiParticleFilter(particles=64, trajectories=16),
        obs,
        cal,
        noise,
        np.random.default_rng(4),
        interval_map(("r_knee",)),
    )
    assert not np.array_equal(traj.states, plain.states)
    assert traj.intervals is not None and traj.intervals.shape == (20, 1, 3, 2)
    assert np.isfinite(traj.intervals[:, 0, 0]).all()
    # The smoothed state of a frame is the manifold mean of its backward paths.
    revised = smoother.revisions()
    paths = smoother.components_.smoother.trajectories_
    assert paths.shape == (20, 16, N_DOF)
    np.testing.assert_allclose(revised[5].state, rotations.weighted_mean(paths[5]), atol=1e-9)


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"trajectories": 0}, "trajectories"),
        ({"motion": "constant-velocity"}, "motion"),
        ({"smoothing_lag": 2}, "smoothing_lag"),
    ],
)
def test_ffbsi_refuses_what_it_cannot_smooth(params, named) -> None:
    with pytest.raises(ValueError, match=named):
        FFBSiParticleFilter(**params).check_params()


# --- the registry and the online flag --------------------------------------------


def test_the_registry_names_the_smoothers_offline() -> None:
    assert not registry.is_online("pf-ffbsi") and not registry.is_online("ukf-rts")
    assert registry.is_online("pf") and registry.is_online("ukf")
    rows = {name: mode for name, mode, _ in registry.describe()}
    assert rows["pf-ffbsi"] == rows["ukf-rts"] == "offline"
    assert {rows[n] for n in ("pf", "ukf", "dls-ik", "passthrough", "geometric")} == {"online"}


def test_a_fixed_lag_pf_is_offline_and_passes_the_check() -> None:
    assert ParticleFilter(smoothing_lag=0).is_online
    est = ParticleFilter(particles=32, smoothing_lag=3)
    assert not est.is_online
    check_online_declaration(est)


def test_the_online_check_fails_on_an_estimator_that_lies() -> None:
    # A fixed-lag PF that claims to be online although it revises frames: the check says so.
    @dataclass(kw_only=True)
    class ClaimsOnline(ParticleFilter):
        name: ClassVar[str] = "claims-online"

        @property
        def is_online(self) -> bool:
            return True

    with pytest.raises(AssertionError, match="is online .is_online. but revises"):
        check_online_declaration(ClaimsOnline(particles=32, smoothing_lag=3))

    @dataclass(kw_only=True)
    class ClaimsOffline(ParticleFilter):
        name: ClassVar[str] = "claims-offline"
        online: ClassVar[bool] = False

    with pytest.raises(AssertionError, match="revises no frame"):
        check_online_declaration(ClaimsOffline(particles=32))

    @dataclass(kw_only=True)
    class Mutates(UnscentedRTS):
        name: ClassVar[str] = "mutates"

        def revisions(self) -> dict[int, Estimate]:
            revised = dict(super().revisions())
            self.filtered_[0].state[:] += 1.0  # rewrites an estimate it has returned
            return revised

    with pytest.raises(AssertionError, match="changed later"):
        check_online_declaration(Mutates())


def _shipped(name: str) -> str:
    from jointbench.evaluation.studies.config import CONFIGS_DIR

    return str(CONFIGS_DIR / "estimators" / f"{name}.toml")


@pytest.mark.parametrize("config", ["pf-ffbsi", "pf-real-ffbsi", "ukf-rts"])
def test_shipped_smoother_configs_build_offline_estimators(config: str) -> None:
    est = registry.from_config(_shipped(config))
    assert type(est).online is False
    base = {"pf-ffbsi": "pf", "pf-real-ffbsi": "pf-real", "ukf-rts": "ukf"}[config]
    # The forward pass is the shipped filter's, hyperparameter for hyperparameter.
    filt = registry.from_config(_shipped(base)).get_params()
    assert {k: v for k, v in est.get_params().items() if k in filt} == filt


def test_ukf_rts_reduces_the_error_of_a_noisy_recording() -> None:
    rng = np.random.default_rng(8)
    skeleton = Skeleton.default()
    obs0, cal, truth = noiseless_recording(40)
    y = forward_kinematics(skeleton, truth).reshape(40, N_POINTS, 3)
    y = y + rng.normal(0.0, 0.03, y.shape)
    obs = Observations(obs0.time, y, np.ones((40, N_POINTS), bool))
    cal = Calibration(skeleton=skeleton, theta0=truth[0], body_R_sensor=np.eye(3))
    noise = NoiseModel(np.full(N_DOF, np.deg2rad(1.5)), np.eye(36) * 0.03**2)
    est = UnscentedRTS()
    filtered = np.array([e.state for e in stream(est, obs.frames(), cal, noise, rng)])
    smoothed = run(UnscentedRTS(), obs, cal, noise, np.random.default_rng(0)).states
    err_f = np.sqrt(np.mean(rotations.difference(truth, filtered) ** 2))
    err_s = np.sqrt(np.mean(rotations.difference(truth, smoothed) ** 2))
    # Measured 2.31 deg filtered, 1.55 smoothed (seed 8); a smoother must not be worse.
    assert err_s < 0.85 * err_f, (np.rad2deg(err_f), np.rad2deg(err_s))


def test_the_cli_lists_the_estimators_online_or_offline(capsys) -> None:
    from jointbench import cli

    assert cli.main(["estimators"]) == 0
    lines = {line.split()[0]: line.split()[1] for line in capsys.readouterr().out.splitlines()}
    assert lines == {name: mode for name, mode, _ in registry.describe()}
    assert lines["pf-ffbsi"] == lines["ukf-rts"] == "offline" and lines["pf"] == "online"
