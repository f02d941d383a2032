"""Rotation arithmetic: round trips near 0 and pi, wraps, error attitudes, anatomical angles.

The anatomical sign conventions (CONVENTIONS.md) are checked *physically*: a hand-built
joint rotation is put into the skeleton and forward kinematics says where the knee, the
foot or the hand went.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jointbench.models import kinematics, rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, POINTS, REVOLUTE_AXES, Skeleton

DEG = np.pi / 180
SETTINGS = settings(max_examples=150, deadline=None)

# --- strategies -----------------------------------------------------------------------

unit_axes = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3)
    .map(np.array)
    .filter(lambda a: np.linalg.norm(a) > 0.1)
    .map(lambda a: a / np.linalg.norm(a))
)
# Angles spread over [0, pi) with extra weight on both ends, where conversions are fragile.
angles = st.one_of(
    st.floats(0.0, np.pi - 1e-6),
    st.floats(0.0, 1e-6),
    st.floats(np.pi - 1e-3, np.pi - 1e-6),
)
rotvecs = st.builds(lambda axis, angle: axis * angle, unit_axes, angles)
states = st.lists(rotvecs, min_size=5, max_size=5).flatmap(
    lambda sph: st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4).map(
        lambda rev: rotations._join(np.array(sph), np.array(rev))
    )
)


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> None:
    """Assert two rotation-vector arrays denote the same rotations (sign-safe at pi)."""
    np.testing.assert_allclose(rotations.exp(a), rotations.exp(b), atol=atol)


def hand_built_zxy(flexion: float, adduction: float, rotation: float) -> np.ndarray:
    """Rz(flexion) @ Rx(adduction) @ Ry(rotation), written out by hand (no scipy)."""
    cf, sf = np.cos(flexion), np.sin(flexion)
    ca, sa = np.cos(adduction), np.sin(adduction)
    cr, sr = np.cos(rotation), np.sin(rotation)
    rz = np.array([[cf, -sf, 0], [sf, cf, 0], [0, 0, 1.0]])
    rx = np.array([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cr, 0, sr], [0, 1.0, 0], [-sr, 0, cr]])
    return rz @ rx @ ry


# --- SO(3) round trips ------------------------------------------------------------------


@SETTINGS
@given(rotvecs)
def test_exp_log_round_trip(v: np.ndarray) -> None:
    back = rotations.log(rotations.exp(v))
    np.testing.assert_allclose(back, v, atol=1e-9)
    assert np.linalg.norm(back) <= np.pi + 1e-12


@SETTINGS
@given(rotvecs)
def test_quaternion_round_trip(v: np.ndarray) -> None:
    q = rotations.rotvec_to_quaternion(v)
    assert q[3] >= 0
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotations.quaternion_to_rotvec(q), v, atol=1e-9)
    same_rotation(rotations.quaternion_to_rotvec(-q), v)


def test_log_at_exactly_pi_gives_angle_pi() -> None:
    m = rotations.axis_angle([0.0, 0.0, 1.0], np.pi)
    v = rotations.log(m)
    assert np.isclose(np.linalg.norm(v), np.pi)
    np.testing.assert_allclose(np.abs(v), [0.0, 0.0, np.pi], atol=1e-12)


@SETTINGS
@given(rotvecs, rotvecs)
def test_compose_and_relative_invert_each_other(a: np.ndarray, b: np.ndarray) -> None:
    same_rotation(rotations.relative_rotvec(a, rotations.compose_rotvec(a, b)), b)
    same_rotation(rotations.compose_rotvec(a, rotations.relative_rotvec(a, b)), b)
    np.testing.assert_allclose(
        rotations.exp(rotations.compose_rotvec(a, b)),
        rotations.exp(a) @ rotations.exp(b),
        atol=1e-12,
    )


@SETTINGS
@given(states, states)
def test_integrate_difference_round_trip(theta: np.ndarray, other: np.ndarray) -> None:
    # A tangent vector with rotations below pi is recovered exactly.
    delta = rotations.difference(theta, other)
    sph, _ = rotations._split(delta)
    assert np.all(np.linalg.norm(sph, axis=-1) <= np.pi + 1e-12)
    np.testing.assert_allclose(
        rotations.difference(theta, rotations.integrate(theta, delta)), delta, atol=1e-8
    )
    # ...and integrating the difference lands on the same posture.
    back = rotations.integrate(theta, delta)
    s_back, r_back = rotations._split(back)
    s_other, r_other = rotations._split(other)
    same_rotation(s_back, s_other, atol=1e-9)
    np.testing.assert_allclose(r_back, r_other, atol=1e-12)


def test_integrate_is_a_right_perturbation() -> None:
    theta = np.zeros(N_DOF)
    theta[JOINT_SLICES["r_hip"]] = [0.0, 0.0, np.pi / 2]  # hip flexed 90 deg
    delta = np.zeros(N_DOF)
    delta[JOINT_SLICES["r_hip"]] = [0.0, 0.1, 0.0]  # about the thigh's own y axis
    moved = rotations.integrate(theta, delta)[JOINT_SLICES["r_hip"]]
    expected = rotations.exp(theta[JOINT_SLICES["r_hip"]]) @ rotations.exp([0.0, 0.1, 0.0])
    np.testing.assert_allclose(rotations.exp(moved), expected, atol=1e-12)


def test_difference_does_not_jump_at_the_wrap() -> None:
    # +179 deg and -179 deg about z are 2 deg apart, not 358.
    a = np.zeros(N_DOF)
    b = np.zeros(N_DOF)
    a[JOINT_SLICES["trunk"]] = [0, 0, 179 * DEG]
    b[JOINT_SLICES["trunk"]] = [0, 0, -179 * DEG]
    d = rotations.difference(a, b)
    np.testing.assert_allclose(d[JOINT_SLICES["trunk"]], [0, 0, 2 * DEG], atol=1e-12)


@SETTINGS
@given(states)
def test_canonical_keeps_the_posture(theta: np.ndarray) -> None:
    # Push one attitude vector beyond pi, the way a naive sum would.
    big = theta.copy()
    v = big[JOINT_SLICES["r_hip"]]
    n = np.linalg.norm(v)
    if n > 1e-3:
        big[JOINT_SLICES["r_hip"]] = v / n * (n + 2 * np.pi)
    canon = rotations.canonical(big)
    sph, _ = rotations._split(canon)
    assert np.all(np.linalg.norm(sph, axis=-1) <= np.pi + 1e-9)
    same_rotation(rotations._split(canon)[0], rotations._split(big)[0], atol=1e-8)


# --- means --------------------------------------------------------------------------------


def test_mean_rotvec_respects_the_wrap() -> None:
    v = np.array([[0, 0, 179 * DEG], [0, 0, -179 * DEG]])
    mean = rotations.mean_rotvec(v)
    assert np.isclose(np.linalg.norm(mean), np.pi)
    np.testing.assert_allclose(np.abs(mean), [0, 0, np.pi], atol=1e-9)


def test_weighted_mean_of_states_respects_the_wrap_and_the_weights() -> None:
    thetas = np.zeros((2, N_DOF))
    thetas[0, JOINT_SLICES["trunk"]] = [0, 179 * DEG, 0]
    thetas[1, JOINT_SLICES["trunk"]] = [0, -179 * DEG, 0]
    thetas[:, JOINT_SLICES["r_knee"]] = [[0.2], [0.6]]
    mean = rotations.weighted_mean(thetas)
    assert np.isclose(np.linalg.norm(mean[JOINT_SLICES["trunk"]]), np.pi)
    assert np.isclose(mean[JOINT_SLICES["r_knee"]][0], 0.4)
    # Unequal weights pull the mean toward the heavier state, by the weights' ratio.
    weighted = rotations.weighted_mean(thetas, np.array([3.0, 1.0]))
    assert np.isclose(weighted[JOINT_SLICES["r_knee"]][0], 0.3)
    angle_from_first = rotations.rotation_angle(
        rotations.exp(thetas[0, JOINT_SLICES["trunk"]]).T
        @ rotations.exp(weighted[JOINT_SLICES["trunk"]])
    )
    assert angle_from_first < 1.0 * DEG  # a quarter of the 2 deg between them


def test_weighted_mean_of_one_posture_is_that_posture() -> None:
    rng = np.random.default_rng(3)
    theta = rng.normal(size=N_DOF)
    mean = rotations.weighted_mean(np.stack([theta] * 4), np.array([0.1, 0.2, 0.3, 0.4]))
    np.testing.assert_allclose(rotations.difference(theta, mean), 0, atol=1e-9)


# --- error attitude -------------------------------------------------------------------


def test_error_attitude_is_gold_to_estimate_on_the_right() -> None:
    rng = np.random.default_rng(7)
    gold = rotations.exp(rng.normal(size=(20, 3)))
    artefact = rotations.exp(rng.normal(size=(20, 3)) * 0.3)
    estimate = gold @ artefact
    np.testing.assert_allclose(rotations.error_attitude(estimate, gold), artefact, atol=1e-12)
    # A left artefact is a different thing: the function is not symmetric in that sense.
    left = rotations.error_attitude(artefact @ gold, gold)
    assert np.max(np.abs(left - artefact)) > 1e-3
    # Its module is the angle of the artefact.
    np.testing.assert_allclose(
        rotations.rotation_angle(rotations.error_attitude(estimate, gold)),
        rotations.rotation_angle(artefact),
        atol=1e-12,
    )


def test_rotation_angle_near_zero_and_pi() -> None:
    for angle in (1e-9, 1e-4, 1.0, np.pi - 1e-6):
        m = rotations.axis_angle([1.0, 2.0, 2.0] / np.float64(3.0), angle)
        assert np.isclose(rotations.rotation_angle(m), angle, rtol=1e-6, atol=1e-12)


# --- revolute angles ------------------------------------------------------------------


@pytest.mark.parametrize("joint", sorted(REVOLUTE_AXES))
def test_revolute_angle_of_pure_axis_rotations(joint: str) -> None:
    alpha = np.linspace(-np.pi + 1e-6, np.pi - 1e-6, 41)
    m = rotations.axis_angle(REVOLUTE_AXES[joint], alpha)
    np.testing.assert_allclose(rotations.revolute_angle(joint, m), alpha, atol=1e-9)


@pytest.mark.parametrize("joint", sorted(REVOLUTE_AXES))
def test_revolute_angle_projects_off_perpendicular_swing(joint: str) -> None:
    axis = REVOLUTE_AXES[joint]
    perpendicular = np.cross(axis, [1.0, 1.0, 1.0])
    perpendicular /= np.linalg.norm(perpendicular)
    twist = rotations.axis_angle(axis, 0.7)
    swing = rotations.axis_angle(perpendicular, 0.4)
    # Swing on either side of the twist leaves the twist angle.
    assert np.isclose(rotations.revolute_angle(joint, swing @ twist), 0.7)
    assert np.isclose(rotations.revolute_angle(joint, twist @ swing), 0.7)


def test_revolute_angle_is_the_closest_one_dof_rotation() -> None:
    rng = np.random.default_rng(11)
    for m in rotations.exp(rng.normal(size=(10, 3))):
        best = rotations.revolute_angle("r_knee", m)
        grid = np.linspace(-np.pi, np.pi, 2001)
        axis = REVOLUTE_AXES["r_knee"]
        dist = rotations.rotation_angle(np.swapaxes(rotations.axis_angle(axis, grid), -1, -2) @ m)
        at_best = rotations.rotation_angle(rotations.axis_angle(axis, best).T @ m)
        assert at_best <= dist.min() + 1e-9


# --- anatomical angles: algebra --------------------------------------------------------

# Away from gimbal lock (adduction +-90 deg).
anatomical_triples = st.tuples(
    st.floats(-np.pi + 1e-6, np.pi - 1e-6),
    st.floats(-80 * DEG, 80 * DEG),
    st.floats(-np.pi + 1e-6, np.pi - 1e-6),
).map(np.array)


@SETTINGS
@given(anatomical_triples, st.sampled_from(["right", "left"]))
def test_anatomical_round_trip(angles: np.ndarray, side: str) -> None:
    m = rotations.from_anatomical(angles, side)
    np.testing.assert_allclose(rotations.anatomical_angles(m, side), angles, atol=1e-9)
    np.testing.assert_allclose(
        rotations.from_anatomical(rotations.anatomical_angles(m, side), side), m, atol=1e-12
    )


@SETTINGS
@given(anatomical_triples)
def test_anatomical_angles_of_hand_built_rotations(angles: np.ndarray) -> None:
    flexion, adduction, rotation = angles
    right = hand_built_zxy(flexion, adduction, rotation)
    np.testing.assert_allclose(rotations.anatomical_angles(right, "right"), angles, atol=1e-9)
    # The left joint with the same anatomical angles is the sagittal mirror image.
    mirror = np.diag([1.0, 1.0, -1.0])
    left = mirror @ right @ mirror
    np.testing.assert_allclose(rotations.anatomical_angles(left, "left"), angles, atol=1e-9)
    np.testing.assert_allclose(rotations.from_anatomical(angles, "left"), left, atol=1e-12)


def test_anatomical_angles_reject_an_unknown_side() -> None:
    with pytest.raises(ValueError, match="side"):
        rotations.anatomical_angles(np.eye(3), "middle")


# --- anatomical angles: physically, through forward kinematics --------------------------

SKELETON = Skeleton.default()


def posture(**joints: np.ndarray | float) -> np.ndarray:
    """A state from anatomical angles (3-DOF joints, radians) or flexion (1-DOF joints)."""
    theta = np.zeros(N_DOF)
    for name, value in joints.items():
        if name in REVOLUTE_AXES:
            theta[JOINT_SLICES[name]] = value
        else:
            side = "left" if name.startswith("l_") else "right"
            theta[JOINT_SLICES[name]] = rotations.log(
                rotations.from_anatomical(np.asarray(value), side)
            )
    return theta


def points(theta: np.ndarray) -> dict[str, np.ndarray]:
    y = kinematics.forward_kinematics(SKELETON, theta[None])[0].reshape(-1, 3)
    return dict(zip(POINTS, y, strict=True))


def moved(point: str, theta: np.ndarray) -> np.ndarray:
    """Displacement of a point from the T-posture (body axes: x fwd, y up, z right)."""
    return points(theta)[point] - points(np.zeros(N_DOF))[point]


X, Y, Z = 0, 1, 2
#: Which way is medial (toward the midline) along z for each side.
MEDIAL = {"r": -1.0, "l": +1.0}


@pytest.mark.parametrize("side", ["r", "l"])
def test_hip_flexion_moves_the_knee_forward(side: str) -> None:
    d = moved(f"{side}_knee", posture(**{f"{side}_hip": [30 * DEG, 0, 0]}))
    thigh = SKELETON.segment_lengths[f"{side}_thigh"]
    np.testing.assert_allclose(d, [thigh * np.sin(30 * DEG), thigh * (1 - np.cos(30 * DEG)), 0])
    assert d[X] > 0.1


@pytest.mark.parametrize("side", ["r", "l"])
def test_hip_adduction_moves_the_knee_toward_the_midline(side: str) -> None:
    d = moved(f"{side}_knee", posture(**{f"{side}_hip": [0, 20 * DEG, 0]}))
    assert MEDIAL[side] * d[Z] > 0.1
    assert abs(d[X]) < 1e-12
    # And abduction (negative) moves it away.
    d = moved(f"{side}_knee", posture(**{f"{side}_hip": [0, -20 * DEG, 0]}))
    assert MEDIAL[side] * d[Z] < -0.1


@pytest.mark.parametrize("side", ["r", "l"])
def test_hip_internal_rotation_turns_the_knee_front_medially(side: str) -> None:
    # Internal rotation (positive) turns the thigh's anterior face toward the midline.
    theta = posture(**{f"{side}_hip": [0, 0, 30 * DEG]})
    thigh = kinematics.segment_rotations(SKELETON, theta[None])[0, 5 if side == "r" else 7]
    front = thigh @ np.array([1.0, 0, 0])
    assert MEDIAL[side] * front[Z] > 0.4


@pytest.mark.parametrize("side", ["r", "l"])
def test_hip_internal_rotation_with_the_knee_flexed_moves_the_foot_laterally(side: str) -> None:
    # Knee flexed 90 deg (shank pointing backward) then internal rotation: the knee's
    # front turns medially, so the foot behind it swings *laterally*. (The textbook
    # goniometry: in sitting or prone with the knee at 90 deg, hip internal rotation
    # moves the foot outward.)
    flexed = posture(**{f"{side}_knee": 90 * DEG})
    rotated = posture(**{f"{side}_knee": 90 * DEG, f"{side}_hip": [0, 0, 30 * DEG]})
    d = points(rotated)[f"{side}_foot"] - points(flexed)[f"{side}_foot"]
    assert MEDIAL[side] * d[Z] < -0.1
    # Sitting (hip flexed 90 deg, shank hanging down): the same holds.
    sitting = posture(**{f"{side}_hip": [90 * DEG, 0, 0], f"{side}_knee": 90 * DEG})
    sitting_rot = posture(**{f"{side}_hip": [90 * DEG, 0, 30 * DEG], f"{side}_knee": 90 * DEG})
    d = points(sitting_rot)[f"{side}_foot"] - points(sitting)[f"{side}_foot"]
    assert MEDIAL[side] * d[Z] < -0.1


@pytest.mark.parametrize("side", ["r", "l"])
def test_knee_flexion_moves_the_foot_backward(side: str) -> None:
    d = moved(f"{side}_foot", posture(**{f"{side}_knee": 60 * DEG}))
    shank = SKELETON.segment_lengths[f"{side}_shank"]
    np.testing.assert_allclose(d, [-shank * np.sin(60 * DEG), shank * 0.5, 0], atol=1e-12)
    # The Z-X'-Y'' decomposition reads flexion in the hip's sense (about +z, distal end
    # forward); the knee flexes about -z, so its z angle is *minus* the knee flexion, with
    # no abduction or rotation. Callers negate it (jointbench.evaluation.scoring.metrics does).
    knee = rotations.axis_angle(REVOLUTE_AXES[f"{side}_knee"], 60 * DEG)
    full = "right" if side == "r" else "left"
    np.testing.assert_allclose(
        rotations.anatomical_angles(knee, full), [-60 * DEG, 0, 0], atol=1e-12
    )


@pytest.mark.parametrize("side", ["r", "l"])
def test_elbow_flexion_moves_the_hand_forward(side: str) -> None:
    d = moved(f"{side}_hand", posture(**{f"{side}_elbow": 90 * DEG}))
    assert d[X] > 0.2


def test_hip_anatomical_angles_of_a_known_posture() -> None:
    # Flex 40 deg, then adduct 10 deg about the floating axis, then rotate 15 deg: the
    # decomposition of the joint rotation gives back exactly those on both sides.
    for side, name in (("right", "r_hip"), ("left", "l_hip")):
        angles = np.array([40, 10, 15]) * DEG
        theta = posture(**{name: angles})
        m = rotations.exp(theta[JOINT_SLICES[name]])
        np.testing.assert_allclose(rotations.anatomical_angles(m, side), angles, atol=1e-12)
