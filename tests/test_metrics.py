"""Error attitude components and angle-by-angle comparison on hand-built rotations."""

import numpy as np
import pytest

from jointbench.evaluation.scoring import metrics
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF

DEG = np.pi / 180
MIRROR = np.diag([1.0, 1.0, -1.0])


def rz(a):
    return rotations.axis_angle([0, 0, 1.0], a)


def rx(a):
    return rotations.axis_angle([1.0, 0, 0], a)


def ry(a):
    return rotations.axis_angle([0, 1.0, 0], a)


def test_pure_flexion_error_of_the_right_hip():
    gold = rz(np.array([30 * DEG, 0.0]))
    estimate = gold @ rz(10 * DEG)
    err = metrics.error_components("r_hip", estimate, gold)
    np.testing.assert_allclose(err, [[10 * DEG, 0, 0, 10 * DEG]] * 2, atol=1e-12)


def test_each_component_on_its_own_axis():
    gold = np.stack([rz(0.4) @ rx(0.1)] * 3)
    e = np.stack([rx(5 * DEG), ry(-7 * DEG), rz(-3 * DEG)])
    err = metrics.error_components("r_hip", gold @ e, gold)
    expected = np.array(
        [[0, 5 * DEG, 0, 5 * DEG], [0, 0, -7 * DEG, 7 * DEG], [-3 * DEG, 0, 0, 3 * DEG]]
    )
    np.testing.assert_allclose(err, expected, atol=1e-12)


def test_left_side_is_mirrored_so_signs_read_the_same():
    # A left hip error that adducts the thigh (moves it toward the midline, +z for the
    # left leg) reads as positive adduction, as the same error does on the right.
    gold = np.eye(3)[None]
    right = metrics.error_components("r_hip", gold @ rx(5 * DEG), gold)
    left = metrics.error_components("l_hip", gold @ (MIRROR @ rx(5 * DEG) @ MIRROR), gold)
    np.testing.assert_allclose(right, left, atol=1e-12)
    np.testing.assert_allclose(left[0, 1], 5 * DEG, atol=1e-12)


def test_module_is_the_error_angle():
    rng = np.random.default_rng(0)
    v = rng.normal(0, 0.6, (20, 3))
    gold = rotations.exp(rng.normal(0, 0.6, (20, 3)))
    err = metrics.error_components("l_knee", gold @ rotations.exp(v), gold)
    np.testing.assert_allclose(err[:, 3], np.linalg.norm(v, axis=1), atol=1e-10)


def test_knee_flexion_is_positive_with_the_foot_backward():
    states = np.zeros((2, N_DOF))
    states[0, JOINT_SLICES["r_knee"]] = 0.5
    states[1, JOINT_SLICES["l_knee"]] = 0.8
    r = metrics.joint_angles("r_knee", metrics.estimated_rotations(states, "r_knee"))
    left = metrics.joint_angles("l_knee", metrics.estimated_rotations(states, "l_knee"))
    np.testing.assert_allclose(r[:, 0], [0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(left[:, 0], [0.0, 0.8], atol=1e-12)
    # Knee error of a 10-degree under-flexion is -10 degrees of flexion.
    gold = metrics.estimated_rotations(states, "r_knee")
    states[0, JOINT_SLICES["r_knee"]] = 0.5 - 10 * DEG
    err = metrics.error_components("r_knee", metrics.estimated_rotations(states, "r_knee"), gold)
    np.testing.assert_allclose(err[0], [-10 * DEG, 0, 0, 10 * DEG], atol=1e-12)


@pytest.mark.parametrize("joint", ["r_hip", "l_hip", "r_knee", "l_knee", "r_shoulder"])
def test_angles_round_trip(joint):
    angles = np.array([[0.4, -0.2, 0.3], [-0.1, 0.05, -0.6]])
    mats = metrics.rotations_from_angles(joint, angles)
    np.testing.assert_allclose(metrics.joint_angles(joint, mats), angles, atol=1e-12)


def test_missing_rows_give_nan_not_zero():
    gold = np.stack([np.eye(3), np.full((3, 3), np.nan)])
    estimate = np.stack([rz(0.1), rz(0.1)])
    err = metrics.error_components("r_hip", estimate, gold)
    assert np.isfinite(err[0]).all() and np.isnan(err[1]).all()
    states = np.full((1, N_DOF), np.nan)
    assert np.isnan(metrics.estimated_rotations(states, "r_hip")).all()


def test_angle_by_angle_errors_and_module():
    est_angles = np.array([[0.5, 0.1, -0.2], [3.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    gold = np.array([[0.3, 0.1, 0.1], [-3.1, 0.0, 0.0], [0.1, np.nan, np.nan]])
    estimate = metrics.rotations_from_angles("r_hip", est_angles)
    err = metrics.angle_errors("r_hip", estimate, gold)
    np.testing.assert_allclose(err[0, :3], [0.2, 0.0, -0.3], atol=1e-12)
    np.testing.assert_allclose(err[1, 0], 6.2 - 2 * np.pi, atol=1e-12)  # wrapped, not 6.2
    np.testing.assert_allclose(err[2, 0], 0.1, atol=1e-12)
    assert np.isnan(err[2, 1:]).all()  # no module without all three gold angles
    gold_r = metrics.rotations_from_angles("r_hip", gold[:1])
    module = rotations.rotation_angle(rotations.error_attitude(estimate[:1], gold_r))
    np.testing.assert_allclose(err[0, 3], module[0])


def test_gold_conventions_are_mapped_in_one_place():
    angles = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(metrics.map_gold_angles("l_hip", angles, "plug-in-gait"), angles)
    knee = metrics.map_gold_angles("l_knee", angles, "plug-in-gait")
    np.testing.assert_array_equal(knee, [[0.1, np.nan, np.nan]])  # unverified: not compared
    knee = metrics.map_gold_angles("l_knee", angles, "plug-in-gait", unverified=True)
    np.testing.assert_array_equal(knee, angles)
    assert np.isnan(metrics.map_gold_angles("r_shoulder", angles, "plug-in-gait")).all()
    with pytest.raises(ValueError, match="unknown gold-standard convention"):
        metrics.map_gold_angles("r_hip", angles, "kinescan")
    assert metrics.GOLD_CONVENTIONS["plug-in-gait"].verified["knee"] == (True, False, False)
    with pytest.raises(ValueError, match="cannot score joint 'trunk'"):
        metrics.joint_kind("trunk")  # elbows are scorable since issue 14
