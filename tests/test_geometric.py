"""Geometric angles from raw positions: closed-form oracles and the straight-limb rule."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import Observations, run
from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_POINTS, POINTS, Skeleton

SKELETON = Skeleton.default()


def posture(hip_deg, knee_deg: float, side_angles: bool = True) -> np.ndarray:
    """Both hips at anatomical angles ``hip_deg`` (flexion, adduction, internal rotation)."""
    theta = np.zeros(N_DOF)
    theta[JOINT_SLICES["trunk"]] = [0.05, -0.15, 0.08]
    theta[JOINT_SLICES["r_shoulder"]] = [1.0, 0.2, 0.3]
    theta[JOINT_SLICES["l_shoulder"]] = [-0.9, -0.1, -0.4]
    theta[JOINT_SLICES["r_elbow"]] = 0.8
    theta[JOINT_SLICES["l_elbow"]] = 1.1
    for side, name in (("r", "right"), ("l", "left")):
        hip = rotations.from_anatomical(np.deg2rad(hip_deg), name)
        theta[JOINT_SLICES[f"{side}_hip"]] = rotations.log(hip)
        theta[JOINT_SLICES[f"{side}_knee"]] = np.deg2rad(knee_deg)
    return theta


def observations(theta: np.ndarray) -> Observations:
    theta = np.atleast_2d(theta)
    n = len(theta)
    return Observations(
        np.arange(n) / 30.0,
        forward_kinematics(SKELETON, theta).reshape(n, N_POINTS, 3),
        np.ones((n, N_POINTS), bool),
    )


def run_geometric(obs: Observations, **params):
    cal = Calibration(skeleton=SKELETON, theta0=np.zeros(N_DOF), body_R_sensor=np.eye(3))
    est = registry.build("geometric", params)
    return run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(0))


@pytest.mark.parametrize(
    ("hip_deg", "knee_deg"),
    [((30.0, -15.0, 10.0), 45.0), ((-10.0, 8.0, -20.0), 20.0), ((85.0, -30.0, 25.0), 100.0)],
)
def test_hip_and_knee_angles_of_bent_legs_are_recovered(hip_deg, knee_deg) -> None:
    truth = posture(hip_deg, knee_deg)
    traj = run_geometric(observations(truth))
    state = traj.states[0]
    for side, name in (("r", "right"), ("l", "left")):
        hip = rotations.anatomical_angles(rotations.exp(state[JOINT_SLICES[f"{side}_hip"]]), name)
        np.testing.assert_allclose(np.rad2deg(hip), hip_deg, atol=1e-8)
        assert np.rad2deg(state[JOINT_SLICES[f"{side}_knee"]][0]) == pytest.approx(knee_deg)
    # Bent limbs determine every DOF, the axial rotations included.
    np.testing.assert_allclose(rotations.difference(truth, state), 0.0, atol=1e-9)


@pytest.mark.parametrize("straight_axial", ["previous", "zero"])
def test_straight_legs_keep_flexion_and_abduction(straight_axial: str) -> None:
    hip_deg = (40.0, -20.0, 0.0)
    truth = posture(hip_deg, 0.0)
    state = run_geometric(observations(truth), straight_axial=straight_axial).states[0]
    for side, name in (("r", "right"), ("l", "left")):
        hip = rotations.anatomical_angles(rotations.exp(state[JOINT_SLICES[f"{side}_hip"]]), name)
        np.testing.assert_allclose(np.rad2deg(hip[:2]), hip_deg[:2], atol=1e-8)
        assert state[JOINT_SLICES[f"{side}_knee"]][0] == pytest.approx(0.0, abs=1e-7)


def test_a_straight_limb_keeps_the_previous_axial_rotation_or_none() -> None:
    """Bent then straight: "previous" carries the hip's internal rotation, "zero" drops it."""
    bent = posture((30.0, -10.0, 25.0), 40.0)
    straight = posture((30.0, -10.0, 25.0), 0.0)
    obs = observations(np.stack([bent, straight]))
    previous = run_geometric(obs, straight_axial="previous")
    zero = run_geometric(obs, straight_axial="zero")
    assert previous.diagnostics["straight_limbs"].tolist() == [0, 2]
    for side, name in (("r", "right"), ("l", "left")):
        hip = JOINT_SLICES[f"{side}_hip"]
        kept = rotations.anatomical_angles(rotations.exp(previous.states[1, hip]), name)
        np.testing.assert_allclose(np.rad2deg(kept), [30.0, -10.0, 25.0], atol=1e-8)
        # "zero": the smallest rotation from the reference posture onto the thigh's axis.
        r = rotations.exp(zero.states[1, hip])
        axis = r @ np.array([0.0, -1.0, 0.0])
        assert rotations.log(r) @ np.array([0.0, -1.0, 0.0]) == pytest.approx(0.0, abs=1e-9)
        thigh = straight[hip]
        np.testing.assert_allclose(
            axis, rotations.exp(thigh) @ np.array([0.0, -1.0, 0.0]), atol=1e-9
        )


def test_missing_points_hold_their_joints() -> None:
    truth = np.stack([posture((20.0, 0.0, 5.0), 30.0), posture((50.0, -5.0, 10.0), 60.0)])
    obs = observations(truth)
    points, tracked = obs.points.copy(), obs.tracked.copy()
    knee = POINTS.index("r_knee")
    points[1, knee], tracked[1, knee] = np.nan, False
    traj = run_geometric(Observations(obs.time, points, tracked))
    held = np.r_[JOINT_SLICES["r_hip"], JOINT_SLICES["r_knee"]]
    np.testing.assert_array_equal(traj.states[1, held], traj.states[0, held])
    rest = np.setdiff1d(np.arange(N_DOF), held)
    np.testing.assert_allclose(rotations.difference(truth[1], traj.states[1])[rest], 0.0, atol=1e-9)
    assert traj.partial.tolist() == [False, True]
    assert traj.diagnostics["held_joints"].tolist() == [0, 2]


def test_never_seen_joints_make_the_estimate_invalid() -> None:
    truth = np.stack([posture((20.0, 0.0, 5.0), 30.0)] * 3)
    obs = observations(truth)
    points, tracked = obs.points.copy(), obs.tracked.copy()
    points[:2, POINTS.index("l_hip")], tracked[:2, POINTS.index("l_hip")] = np.nan, False
    traj = run_geometric(Observations(obs.time, points, tracked))
    assert traj.valid.tolist() == [False, False, True]
    assert np.isnan(traj.states[:2]).all() and traj.partial[:2].all()
    np.testing.assert_allclose(rotations.difference(truth[2], traj.states[2]), 0.0, atol=1e-9)


def test_a_hyperextended_knee_reads_as_flexed() -> None:
    """Documented: the angle between two segments has no sign."""
    truth = posture((10.0, 0.0, 0.0), -15.0)
    state = run_geometric(observations(truth)).states[0]
    assert np.rad2deg(state[JOINT_SLICES["r_knee"]][0]) == pytest.approx(15.0)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"straight_threshold_deg": 90.0}, "straight_threshold_deg"),
        ({"straight_axial": "keep"}, "straight_axial"),
    ],
)
def test_bad_hyperparameters_are_named(params: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        registry.build("geometric", params)
