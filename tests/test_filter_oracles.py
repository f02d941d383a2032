"""Oracle tests of the filters against closed forms and against each other.

* The UKF's inference core on a linear-Gaussian toy model equals a hand-written Kalman
  filter (the unscented transform is exact for linear maps), with complete, partial and
  empty observations.
* A particle filter with many particles approaches the UKF on a mildly nonlinear case
  (small motion around a bent posture, low noise), in mean and in marginal likelihood.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.base import Observations, run
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import ParticleFilter
from jointbench.estimators.ukf import UnscentedKalman, filter_step, linear_model, make_filter
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_OBS, N_POINTS, Skeleton
from jointbench.testing import linear_gaussian

# --- UKF core == Kalman filter on a linear toy ---------------------------------


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_ukf_core_equals_kalman_filter_on_linear_model(alpha: float) -> None:
    problem = linear_gaussian.random_problem(np.random.default_rng(42), steps=12)
    problem.masks[9, 0] = False

    model = linear_model(problem.a, problem.h, problem.q, problem.r)
    kf = make_filter(model, problem.x0, problem.p0, alpha=alpha, beta=2.0, kappa=0.0)
    kalman = linear_gaussian.kalman_filter(problem)
    expected = zip(kalman.filtered_x, kalman.filtered_p, kalman.log_likelihood, strict=True)
    zs, masks = problem.zs, problem.masks
    for z, m, (x_ref, p_ref, ll_ref) in zip(zs, masks, expected, strict=True):
        result = filter_step(kf, model, z, m)
        np.testing.assert_allclose(kf.x, x_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(kf.P, p_ref, rtol=0, atol=1e-9)
        assert result.log_likelihood == pytest.approx(ll_ref, abs=1e-9)
        assert result.observed == m.sum()
        assert result.repaired == 0


# --- PF with many particles -> UKF on a mildly nonlinear case -------------------


def _bent_posture() -> np.ndarray:
    d = np.deg2rad
    theta = np.zeros(N_DOF)
    for side, sign in (("r", 1.0), ("l", -1.0)):
        theta[JOINT_SLICES[f"{side}_shoulder"]] = [d(10), sign * d(10), d(-30)]
        theta[JOINT_SLICES[f"{side}_elbow"]] = d(60)
        theta[JOINT_SLICES[f"{side}_hip"]] = [d(5), sign * d(5), d(30)]
        theta[JOINT_SLICES[f"{side}_knee"]] = d(40)
    return theta


@pytest.fixture(scope="module")
def mildly_nonlinear():
    """Small random-walk motion around a bent posture, observed with low noise.

    Steps of 0.5 deg per frame and 30 mm observation noise: the posterior stays within
    a degree or so, where FK is close to linear, and the likelihood is broad enough
    against the one-frame prior for the PF's weights to stay healthy.
    """
    rng = np.random.default_rng(5)
    skeleton = Skeleton.default()
    step, obs_sd, n = np.deg2rad(0.5), 0.03, 8
    start = _bent_posture()
    truth = np.empty((n, N_DOF))
    theta = start
    for t in range(n):
        theta = rotations.integrate(theta, step * rng.standard_normal(N_DOF))
        truth[t] = theta
    y = forward_kinematics(skeleton, truth) + obs_sd * rng.standard_normal((n, N_OBS))
    obs = Observations(np.arange(n) / 30.0, y.reshape(n, N_POINTS, 3), np.ones((n, N_POINTS), bool))
    cal = Calibration(skeleton=skeleton, theta0=start, body_R_sensor=np.eye(3))
    noise = NoiseModel(np.full(N_DOF, step), np.eye(N_OBS) * obs_sd**2)
    ukf = run(UnscentedKalman(enforce_rom=False), obs, cal, noise, np.random.default_rng(0))
    return obs, cal, noise, ukf


def _pf(setup, particles: int, seed: int = 0):
    obs, cal, noise, _ = setup
    est = ParticleFilter(particles=particles, rom_trimming="none")
    return run(est, obs, cal, noise, np.random.default_rng(seed))


def test_pf_with_many_particles_approaches_the_ukf(mildly_nonlinear) -> None:
    ukf = mildly_nonlinear[3]
    sd = np.sqrt(np.diagonal(ukf.covariances, axis1=1, axis2=2))  # (T, 19)

    def distance(pf):
        return np.abs(rotations.difference(ukf.states, pf.states)) / sd

    many = _pf(mildly_nonlinear, 16384)
    few = _pf(mildly_nonlinear, 256)
    # Within a fifth of a posterior SD on average and a third at worst (measured
    # 0.05 and 0.2); the Monte Carlo error shrinks with the number of particles.
    assert distance(many).mean() < 0.2
    assert distance(many).max() < 0.35
    assert distance(few).mean() > 2 * distance(many).mean()
    # Covariances and marginal likelihood increments agree too.
    ratio = np.diagonal(many.covariances, axis1=1, axis2=2) / sd**2
    assert 0.85 < np.median(ratio) < 1.15
    np.testing.assert_allclose(
        many.diagnostics["log_likelihood"], ukf.diagnostics["log_likelihood"], atol=0.3
    )
