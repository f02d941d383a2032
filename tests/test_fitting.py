"""The pose solver (projected Levenberg–Marquardt) and the geometric pose."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.calibration import range_of_motion_projection
from jointbench.models.fitting import (
    FittingError,
    NumpyKinematics,
    Whitener,
    fit_pose,
    geometric_pose,
    swing,
)
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.limits import RangeOfMotion
from jointbench.models.pinocchio_model import PinocchioKinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_OBS, POINTS, Skeleton

SKELETON = Skeleton.default()
ALL = np.ones(N_OBS, bool)


def bent_posture() -> np.ndarray:
    """A posture inside the ranges of motion with every limb clearly bent."""
    theta = np.zeros(N_DOF)
    theta[JOINT_SLICES["trunk"]] = [0.05, 0.2, -0.1]
    theta[JOINT_SLICES["r_shoulder"]] = [0.6, -0.3, 0.4]
    theta[JOINT_SLICES["l_shoulder"]] = [-0.5, 0.2, -0.3]
    theta[JOINT_SLICES["r_elbow"]] = 0.9
    theta[JOINT_SLICES["l_elbow"]] = 0.5
    for side, name in (("r", "right"), ("l", "left")):
        hip = rotations.from_anatomical(np.deg2rad([35.0, -8.0, 12.0]), name)
        theta[JOINT_SLICES[f"{side}_hip"]] = rotations.log(hip)
        theta[JOINT_SLICES[f"{side}_knee"]] = 0.7
    return theta


def observe(theta: np.ndarray) -> np.ndarray:
    return forward_kinematics(SKELETON, theta[None])[0]


def test_noiseless_fit_from_a_poor_start_is_exact() -> None:
    truth = bent_posture()
    assert RangeOfMotion.healthy_adult().within(truth)
    whitener = Whitener(NoiseModel.paper().obs_cov)
    fit = fit_pose(
        NumpyKinematics(SKELETON),
        observe(truth),
        ALL,
        np.zeros(N_DOF),  # the T-posture: every limb tens of degrees away
        whitener,
        max_iterations=200,
        tolerance=1e-12,
        project=range_of_motion_projection(),
    )
    assert fit.converged
    assert fit.n_observed == N_OBS
    np.testing.assert_allclose(rotations.difference(truth, fit.state), 0.0, atol=1e-8)
    assert fit.residual_norm < 1e-8


def test_backends_fit_the_same_posture() -> None:
    rng = np.random.default_rng(3)
    truth = bent_posture()
    y = observe(truth) + rng.normal(0, 0.01, N_OBS)
    whitener = Whitener(NoiseModel.paper().obs_cov)
    start = rotations.integrate(truth, rng.normal(0, 0.1, N_DOF))
    a = fit_pose(NumpyKinematics(SKELETON), y, ALL, start, whitener, tolerance=1e-12)
    b = fit_pose(PinocchioKinematics(SKELETON), y, ALL, start, whitener, tolerance=1e-12)
    np.testing.assert_allclose(rotations.difference(a.state, b.state), 0.0, atol=1e-8)
    assert a.residual_norm == pytest.approx(b.residual_norm, rel=1e-9)


def test_missing_points_are_dropped_and_their_joints_left_alone() -> None:
    truth = bent_posture()
    y = observe(truth)
    observed = ALL.copy()
    left_arm = [POINTS.index(p) for p in ("l_elbow", "l_hand")]
    for i in left_arm:
        observed[3 * i : 3 * i + 3] = False
        y[3 * i : 3 * i + 3] = np.nan
    start = rotations.integrate(truth, np.full(N_DOF, 0.05))
    fit = fit_pose(
        NumpyKinematics(SKELETON), y, observed, start, Whitener(np.eye(N_OBS) * 1e-4),
        tolerance=1e-12,
    )  # fmt: skip
    assert fit.n_observed == N_OBS - 6
    arm = np.r_[JOINT_SLICES["l_shoulder"], JOINT_SLICES["l_elbow"]]
    rest = np.setdiff1d(np.arange(N_DOF), arm)
    # No information on the left arm: its DOF stay where they started, exactly.
    np.testing.assert_allclose(fit.state[arm], start[arm], atol=1e-12)
    np.testing.assert_allclose(rotations.difference(truth, fit.state)[rest], 0.0, atol=1e-8)


def test_whitening_is_the_mahalanobis_norm_of_the_observed_block() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(N_OBS, N_OBS))
    cov = a @ a.T / N_OBS + np.eye(N_OBS) * 1e-3
    mask = rng.random(N_OBS) > 0.3
    r = rng.normal(size=mask.sum())
    w = Whitener(cov).whiten(mask, r)
    expected = r @ np.linalg.solve(cov[np.ix_(mask, mask)], r)
    assert w @ w == pytest.approx(expected, rel=1e-10)


def test_steps_are_projected_onto_the_limits() -> None:
    truth = bent_posture()
    knee = JOINT_SLICES["r_knee"].start

    def project(theta: np.ndarray) -> np.ndarray:
        out = theta.copy()
        out[knee] = min(out[knee], 0.4)  # the truth's knee is at 0.7
        return out

    fit = fit_pose(
        NumpyKinematics(SKELETON), observe(truth), ALL, np.zeros(N_DOF),
        Whitener(np.eye(N_OBS) * 1e-4), max_iterations=200, project=project,
    )  # fmt: skip
    assert fit.state[knee] == pytest.approx(0.4)
    free = fit_pose(
        NumpyKinematics(SKELETON), observe(truth), ALL, np.zeros(N_DOF),
        Whitener(np.eye(N_OBS) * 1e-4), max_iterations=200,
    )  # fmt: skip
    assert free.state[knee] == pytest.approx(0.7, abs=1e-6)


def test_prior_fit_is_stationary_for_the_full_cost() -> None:
    """The prior's Jacobian is approximated; its gradient, hence the optimum, is exact."""
    rng = np.random.default_rng(8)
    truth = bent_posture()
    y = observe(truth) + rng.normal(0, 0.02, N_OBS)
    prior, prior_sd = np.zeros(N_DOF), 0.5
    sd = 0.02
    fit = fit_pose(
        NumpyKinematics(SKELETON), y, ALL, truth, Whitener(np.eye(N_OBS) * sd**2),
        tolerance=1e-13, max_iterations=500, prior=prior, prior_sd=prior_sd,
    )  # fmt: skip

    def cost(theta: np.ndarray) -> float:
        data = (observe(theta) - y) / sd
        return 0.5 * data @ data + 0.5 * np.sum(
            (rotations.difference(prior, theta) / prior_sd) ** 2
        )

    h = 1e-6
    grad = [
        (cost(rotations.integrate(fit.state, h * e)) - cost(rotations.integrate(fit.state, -h * e)))
        / (2 * h)
        for e in np.eye(N_DOF)
    ]
    np.testing.assert_allclose(grad, 0.0, atol=1e-4)
    # The prior moved the fit off the plain least-squares one (it does something).
    plain = fit_pose(
        NumpyKinematics(SKELETON), y, ALL, truth, Whitener(np.eye(N_OBS) * sd**2),
        tolerance=1e-13, max_iterations=500,
    )  # fmt: skip
    assert np.abs(rotations.difference(plain.state, fit.state)).max() > 1e-3


def test_nothing_observed_returns_the_start() -> None:
    start = bent_posture()
    fit = fit_pose(
        NumpyKinematics(SKELETON), np.full(N_OBS, np.nan), ALL, start, Whitener(np.eye(N_OBS))
    )
    np.testing.assert_array_equal(fit.state, start)
    assert (fit.iterations, fit.converged, fit.n_observed) == (0, False, 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"damping": 0.0}, "damping"),
        ({"tolerance": -1.0}, "tolerance"),
        ({"max_iterations": -1}, "max_iterations"),
    ],
)
def test_bad_solver_arguments_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(FittingError, match=match):
        fit_pose(
            NumpyKinematics(SKELETON), observe(np.zeros(N_DOF)), ALL, np.zeros(N_DOF),
            Whitener(np.eye(N_OBS)), **kwargs,
        )  # fmt: skip


def test_whitener_rejects_a_wrong_shape() -> None:
    with pytest.raises(FittingError, match="obs_cov"):
        Whitener(np.eye(12))


def test_geometric_pose_of_bent_limbs_is_exact() -> None:
    truth = bent_posture()
    pose = geometric_pose(SKELETON, observe(truth).reshape(12, 3), np.ones(12, bool))
    np.testing.assert_allclose(rotations.difference(truth, pose.state), 0.0, atol=1e-9)
    assert pose.straight == ()


def test_swing_is_the_smallest_rotation() -> None:
    u = np.array([0.0, -1.0, 0.0])
    v = np.array([0.6, -0.8, 0.0])
    r = swing(u, v)
    np.testing.assert_allclose(r @ u, v, atol=1e-12)
    assert rotations.rotation_angle(r) == pytest.approx(np.arccos(u @ v))
    np.testing.assert_allclose(swing(u, -u) @ u, -u, atol=1e-12)
