"""The damped least-squares IK estimator: oracles and behaviour on missing data."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import Observations, run
from jointbench.estimators.dls_ik import DampedLeastSquaresIK
from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.limits import RangeOfMotion
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_POINTS, Skeleton

SKELETON = Skeleton.default()
RATE = 30.0


def motion(n: int) -> np.ndarray:
    """Smooth motion (n, 19) inside the ranges of motion, every limb bent >= 20 deg."""
    t = np.arange(n) / RATE
    s, c = np.sin(2 * np.pi * t / 3.0), 1 - np.cos(2 * np.pi * t / 3.0)
    theta = np.zeros((n, N_DOF))
    theta[:, JOINT_SLICES["trunk"]] = np.stack([0.04 * s, 0.1 * s, 0.05 * c], -1)
    for side, sign, name in (("r", 1.0, "right"), ("l", -1.0, "left")):
        theta[:, JOINT_SLICES[f"{side}_shoulder"]] = np.stack(
            [sign * (0.9 + 0.2 * s), 0.3 * s, sign * 0.2 * c], -1
        )
        theta[:, JOINT_SLICES[f"{side}_elbow"]] = (0.6 + 0.4 * c)[:, None]
        hip = np.deg2rad(np.stack([25 + 20 * c, -5 + 4 * s, 8 * s], -1))
        theta[:, JOINT_SLICES[f"{side}_hip"]] = rotations.log(rotations.from_anatomical(hip, name))
        theta[:, JOINT_SLICES[f"{side}_knee"]] = (0.5 + 0.4 * c)[:, None]
    return theta


def observations(theta: np.ndarray, noise_m: float = 0.0, seed: int = 0) -> Observations:
    n = len(theta)
    points = forward_kinematics(SKELETON, theta).reshape(n, N_POINTS, 3)
    points = points + np.random.default_rng(seed).normal(0.0, noise_m, points.shape)
    return Observations(np.arange(n) / RATE, points, np.ones((n, N_POINTS), bool))


def calibration(theta0: np.ndarray) -> Calibration:
    return Calibration(skeleton=SKELETON, theta0=theta0, body_R_sensor=np.eye(3))


def run_ik(obs: Observations, theta0: np.ndarray, **params):
    est = registry.build("dls-ik", params)
    return run(est, obs, calibration(theta0), NoiseModel.paper(), np.random.default_rng(0))


def test_noiseless_motion_is_recovered_exactly_from_a_poor_start() -> None:
    truth = motion(30)
    assert RangeOfMotion.healthy_adult().within(truth).all()
    # θ0 is the T-posture: the first frame starts tens of degrees from the truth.
    traj = run_ik(observations(truth), np.zeros(N_DOF), tolerance=1e-10, max_iterations=200)
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-7)
    assert traj.diagnostics["converged"].all()
    assert traj.diagnostics["residual"].max() < 1e-6
    assert traj.valid.all() and not traj.partial.any()
    # Warm starts make the later frames cheap.
    assert traj.diagnostics["iterations"][1:].mean() < traj.diagnostics["iterations"][0]


def test_backends_give_the_same_estimates() -> None:
    truth = motion(12)
    obs = observations(truth, noise_m=0.01, seed=3)
    a = run_ik(obs, truth[0], backend="numpy", tolerance=1e-10)
    b = run_ik(obs, truth[0], backend="pinocchio", tolerance=1e-10)
    np.testing.assert_allclose(rotations.difference(a.states, b.states), 0.0, atol=1e-7)
    np.testing.assert_allclose(a.diagnostics["residual"], b.diagnostics["residual"], rtol=1e-7)


def test_missing_points_fit_what_is_there_and_nothing_holds() -> None:
    truth = motion(20)
    obs = observations(truth)
    points, tracked = obs.points.copy(), obs.tracked.copy()
    points[5:8, 6:9] = np.nan  # the right leg's points
    tracked[5:8, 6:9] = False
    points[12:15] = np.nan  # everything
    tracked[12:15] = False
    holed = Observations(obs.time, points, tracked)
    traj = run_ik(holed, truth[0])
    leg = np.r_[JOINT_SLICES["r_hip"], JOINT_SLICES["r_knee"]]
    rest = np.setdiff1d(np.arange(N_DOF), leg)
    err = np.abs(rotations.difference(truth, traj.states))
    assert err[5:8][:, rest].max() < 1e-5  # the rest of the body is still fitted
    assert traj.partial[5:8].all() and traj.valid[5:8].all()
    assert (traj.diagnostics["observed"][5:8] == N_POINTS - 3).all()
    np.testing.assert_array_equal(traj.states[12:15], np.repeat(traj.states[11:12], 3, 0))
    assert traj.partial[12:15].all() and traj.valid[12:15].all()
    assert (traj.diagnostics["iterations"][12:15] == 0).all()
    assert np.isnan(traj.diagnostics["residual"][12:15]).all()
    assert err[16:].max() < 1e-5  # and it finds the motion again


def test_joint_limits_are_respected() -> None:
    truth = motion(3)
    truth[:, JOINT_SLICES["r_knee"]] = np.deg2rad(-40.0)  # hyperextended far past the ROM
    obs = observations(truth)
    limited = run_ik(obs, truth[0] * 0)
    free = run_ik(obs, truth[0] * 0, joint_limits=False)
    rom = RangeOfMotion.healthy_adult()
    assert rom.within(limited.states).all()
    knee = JOINT_SLICES["r_knee"].start
    assert limited.states[:, knee].min() >= rom.lower[knee] - 1e-12
    assert not rom.within(free.states).all()


def test_diagnostics_have_the_same_keys_every_frame() -> None:
    truth = motion(4)
    obs = observations(truth)
    est = DampedLeastSquaresIK()
    est.reset(SKELETON, calibration(truth[0]), NoiseModel.paper(), np.random.default_rng(0))
    keys = {tuple(sorted(est.step(f).diagnostics)) for f in obs.frames()}
    assert keys == {("converged", "iterations", "observed", "residual")}


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"damping": 0.0}, "damping"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"tolerance": -1e-3}, "tolerance"),
        ({"rom_space": "cartesian"}, "rom_space"),
        ({"backend": "jax"}, "backend"),
    ],
)
def test_bad_hyperparameters_are_named(params: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        registry.build("dls-ik", params)


@pytest.mark.parametrize("noise_m", [0.0, 0.01, 0.03])
def test_compiled_backend_equals_the_pinocchio_reference(noise_m: float) -> None:
    truth = motion(20)
    obs = observations(truth, noise_m=noise_m, seed=5)
    # A poor start (the T-posture) on the noiseless run; warm starts after.
    start = np.zeros(N_DOF) if noise_m == 0 else truth[0]
    ref = run_ik(obs, start, backend="pinocchio")
    fast = run_ik(obs, start, backend="compiled")
    np.testing.assert_allclose(rotations.difference(ref.states, fast.states), 0.0, atol=1e-6)
    np.testing.assert_array_equal(ref.diagnostics["iterations"], fast.diagnostics["iterations"])
    np.testing.assert_array_equal(ref.diagnostics["converged"], fast.diagnostics["converged"])
    np.testing.assert_allclose(ref.diagnostics["residual"], fast.diagnostics["residual"], rtol=1e-6)


def test_compiled_backend_is_the_default_and_handles_every_rom_space() -> None:
    assert DampedLeastSquaresIK().backend == "compiled"
    truth = motion(10)
    obs = observations(truth, noise_m=0.02, seed=1)
    for params in ({"rom_space": "anatomical"}, {"joint_limits": False}):
        ref = run_ik(obs, truth[0], backend="numpy", **params)
        fast = run_ik(obs, truth[0], backend="compiled", **params)
        np.testing.assert_allclose(rotations.difference(ref.states, fast.states), 0.0, atol=1e-6)


def test_compiled_backend_fits_only_what_is_tracked() -> None:
    truth = motion(10)
    obs = observations(truth, noise_m=0.01, seed=2)
    tracked = obs.tracked.copy()
    tracked[3:6, 2] = False  # a hand lost for three frames
    tracked[7] = False  # nothing at all on one frame: the estimate holds
    obs = Observations(obs.time, obs.points, tracked)
    ref = run_ik(obs, truth[0], backend="pinocchio")
    fast = run_ik(obs, truth[0], backend="compiled")
    np.testing.assert_allclose(rotations.difference(ref.states, fast.states), 0.0, atol=1e-6)
    np.testing.assert_array_equal(ref.partial, fast.partial)
    np.testing.assert_array_equal(fast.states[7], fast.states[6])
    assert fast.diagnostics["iterations"][7] == 0
