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

# --- UKF core == Kalman filter on a linear toy ---------------------------------


def _random_spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    a = rng.standard_normal((n, n))
    return scale * (a @ a.T / n + 0.5 * np.eye(n))


def _kalman_filter(a, h, q, r, x0, p0, zs, masks):
    """Textbook Kalman filter, updating with the observed rows only."""
    x, p = x0.copy(), p0.copy()
    out = []
    for z, m in zip(zs, masks, strict=True):
        x = a @ x
        p = a @ p @ a.T + q
        loglik = 0.0
        if m.any():
            hm, rm = h[m], r[np.ix_(m, m)]
            s = hm @ p @ hm.T + rm
            k = p @ hm.T @ np.linalg.inv(s)
            nu = z[m] - hm @ x
            x = x + k @ nu
            p = p - k @ s @ k.T
            _, logdet = np.linalg.slogdet(2 * np.pi * s)
            loglik = -0.5 * (nu @ np.linalg.solve(s, nu) + logdet)
        out.append((x.copy(), p.copy(), loglik))
    return out


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_ukf_core_equals_kalman_filter_on_linear_model(alpha: float) -> None:
    rng = np.random.default_rng(42)
    dx, dz, steps = 4, 5, 12
    a = np.eye(dx) + 0.1 * rng.standard_normal((dx, dx))
    h = rng.standard_normal((dz, dx))
    q = _random_spd(rng, dx, 0.05)
    r = _random_spd(rng, dz, 0.2)
    x0 = rng.standard_normal(dx)
    p0 = _random_spd(rng, dx, 1.0)
    zs = rng.standard_normal((steps, dz))
    masks = np.ones((steps, dz), bool)
    masks[3, [1, 4]] = False  # partial
    masks[6] = False  # nothing observed: predict only
    masks[9, 0] = False

    model = linear_model(a, h, q, r)
    kf = make_filter(model, x0, p0, alpha=alpha, beta=2.0, kappa=0.0)
    expected = _kalman_filter(a, h, q, r, x0, p0, zs, masks)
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
