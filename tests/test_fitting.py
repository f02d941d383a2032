"""The pose solver (projected Levenberg–Marquardt) and the geometric pose."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.calibration import range_of_motion_projection
from jointbench.models.fitting import (
    CompiledKinematics,
    FittingError,
    NumpyKinematics,
    Whitener,
    fit_pose,
    fit_pose_box,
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


# --- the compiled solver (fit_pose_box) against the reference fit_pose --------------------

ROM = RangeOfMotion.healthy_adult()


def _random_covariance(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(0.0, 0.01, (N_OBS, N_OBS))
    return a @ a.T / N_OBS + np.eye(N_OBS) * 1e-4


def _same_fit(kwargs: dict, bounds: bool = True, same_path: bool = True) -> None:
    """fit_pose_box and fit_pose (numpy kinematics, the ROM projection) agree.

    ``same_path``: also the same iterations. At tolerances near rounding (1e-10 on noisy
    data, where the last cost decreases are ~1e-15) the two may accept or reject a last
    negligible step differently: only the states are compared there.
    """
    project = range_of_motion_projection("attitude") if bounds else None
    reference = fit_pose(NumpyKinematics(SKELETON), project=project, **kwargs)
    compiled = fit_pose_box(
        CompiledKinematics(SKELETON), bounds=(ROM.lower, ROM.upper) if bounds else None, **kwargs
    )
    np.testing.assert_allclose(
        rotations.difference(reference.state, compiled.state), 0.0, atol=1e-6
    )
    if same_path:
        assert compiled.iterations == reference.iterations
    assert compiled.converged == reference.converged
    assert compiled.n_observed == reference.n_observed
    assert compiled.residual_norm == pytest.approx(reference.residual_norm, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("bounds", [True, False])
def test_compiled_fit_equals_the_reference_on_noiseless_frames(bounds: bool) -> None:
    truth = bent_posture()
    whitener = Whitener(NoiseModel.paper().obs_cov)
    for start in (np.zeros(N_DOF), truth + 0.2):
        _same_fit(
            dict(
                observation=observe(truth), observed=ALL, initial=start, whitener=whitener,
                tolerance=1e-10, max_iterations=200,
            ),
            bounds,
        )  # fmt: skip


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_fit_equals_the_reference_on_noisy_frames_full_covariance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = bent_posture() + rng.normal(0.0, 0.1, N_DOF)
    cov = _random_covariance(rng)
    observed = ALL.copy()
    if seed == 2:  # a missing point (its three coordinates) and a NaN coordinate
        observed[6:9] = False
    y = observe(truth) + rng.multivariate_normal(np.zeros(N_OBS), cov)
    if seed == 2:
        y[30] = np.nan
    for tolerance in (1e-6, 1e-8, 1e-10):
        _same_fit(
            dict(
                observation=y, observed=observed, initial=truth, whitener=Whitener(cov),
                tolerance=tolerance, max_iterations=50,
            ),
            same_path=tolerance >= 1e-8,
        )  # fmt: skip


def test_compiled_fit_clamps_like_the_reference_outside_the_ranges() -> None:
    # A hyperextended knee and an elbow bent past its range: the box is active.
    truth = bent_posture()
    truth[JOINT_SLICES["r_knee"]] = -0.5
    truth[JOINT_SLICES["l_elbow"]] = 3.0
    assert not ROM.within(truth)
    kwargs = dict(
        observation=observe(truth), observed=ALL, initial=np.zeros(N_DOF),
        whitener=Whitener(NoiseModel.paper().obs_cov), tolerance=1e-8, max_iterations=100,
    )  # fmt: skip
    _same_fit(kwargs)
    fit = fit_pose_box(CompiledKinematics(SKELETON), bounds=(ROM.lower, ROM.upper), **kwargs)
    assert ROM.within(fit.state)


def test_compiled_fit_with_nothing_observed_returns_the_clamped_start() -> None:
    start = np.zeros(N_DOF)
    start[JOINT_SLICES["r_knee"]] = -1.0
    fit = fit_pose_box(
        CompiledKinematics(SKELETON), np.full(N_OBS, np.nan), ALL, start,
        Whitener(np.eye(N_OBS)), bounds=(ROM.lower, ROM.upper),
    )  # fmt: skip
    assert fit.iterations == 0 and not fit.converged and fit.n_observed == 0
    np.testing.assert_array_equal(fit.state, range_of_motion_projection("attitude")(start))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"damping": 0.0}, "damping"), ({"initial": np.full(N_DOF, np.nan)}, "initial")],
)
def test_compiled_fit_names_bad_arguments(kwargs: dict, match: str) -> None:
    args = dict(
        observation=observe(bent_posture()), observed=ALL, initial=np.zeros(N_DOF),
        whitener=Whitener(np.eye(N_OBS)),
    )  # fmt: skip
    args.update(kwargs)
    with pytest.raises(FittingError, match=match):
        fit_pose_box(CompiledKinematics(SKELETON), **args)


def test_compiled_kinematics_equals_the_numpy_kinematics() -> None:
    rng = np.random.default_rng(7)
    compiled, reference = CompiledKinematics(SKELETON), NumpyKinematics(SKELETON)
    for _ in range(20):
        theta, delta = rng.normal(0.0, 1.5, N_DOF), rng.normal(0.0, 0.5, N_DOF)
        np.testing.assert_allclose(compiled.forward(theta), reference.forward(theta), atol=1e-12)
        np.testing.assert_allclose(compiled.jacobian(theta), reference.jacobian(theta), atol=1e-12)
        np.testing.assert_allclose(
            rotations.difference(
                reference.integrate(theta, delta), compiled.integrate(theta, delta)
            ),
            0.0,
            atol=1e-12,
        )


def test_geometric_pose_fast_path_equals_the_scipy_reference(monkeypatch) -> None:
    """The compiled log and the scalar cross product change no result (noisy, missing, straight)."""
    from jointbench.models import fitting

    rng = np.random.default_rng(11)
    frames = []
    for k in range(40):
        theta = bent_posture() + rng.normal(0.0, 0.3, N_DOF)
        if k % 5 == 0:  # straight limbs: the axial rotation comes from the previous frame
            theta[JOINT_SLICES["r_knee"]] = 0.01
            theta[JOINT_SLICES["l_elbow"]] = 0.0
        points = observe(theta).reshape(len(POINTS), 3) + rng.normal(0.0, 0.01, (len(POINTS), 3))
        tracked = rng.random(len(POINTS)) > 0.1
        frames.append((points, tracked))

    def poses() -> list:
        out, previous = [], {}
        for points, tracked in frames:
            pose = geometric_pose(SKELETON, points, tracked, previous=previous)
            previous = {**previous, **pose.limb_rotations}
            out.append(pose)
        return out

    fast_poses = poses()
    monkeypatch.setattr(fitting, "_log_rows", rotations.log)
    monkeypatch.setattr(fitting, "_cross", np.cross)
    reference = poses()
    straight = 0
    for a, b in zip(fast_poses, reference, strict=True):
        np.testing.assert_array_equal(np.isnan(a.state), np.isnan(b.state))
        np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-12)
        assert a.straight == b.straight and a.limb_rotations.keys() == b.limb_rotations.keys()
        straight += len(a.straight)
    assert straight > 0
