"""Ranges of motion: the data, the postures of the paper's exercises, within and clamp."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jointbench.models import kinematics, rotations
from jointbench.models.limits import (
    ANATOMICAL_DOF_NAMES,
    HEALTHY_ADULT_ROM_DEG,
    SPACES,
    RangeOfMotion,
    RangeOfMotionError,
    canonical_attitude,
    zxy_angles,
)
from jointbench.models.skeleton import DOF_NAMES, JOINT_SLICES, JOINTS, N_DOF, POINTS, Skeleton

DEG = np.pi / 180
ROM = RangeOfMotion.healthy_adult()


_MIRROR = np.diag([1.0, 1.0, -1.0])


def posture(**joints) -> np.ndarray:
    """A state from anatomical angles in degrees (3-DOF joints), flexion in degrees (1-DOF),
    or a (3, 3) rotation matrix of the right joint (the left one gets its mirror image)."""
    theta = np.zeros(N_DOF)
    for name, value in joints.items():
        value = np.asarray(value, float)
        side = "left" if name.startswith("l_") else "right"
        if value.shape == (3, 3):
            m = _MIRROR @ value @ _MIRROR if side == "left" else value
            theta[JOINT_SLICES[name]] = rotations.log(m)
        elif value.ndim == 0:
            theta[JOINT_SLICES[name]] = value * DEG
        else:
            theta[JOINT_SLICES[name]] = rotations.log(rotations.from_anatomical(value * DEG, side))
    return theta


def about(axis: str, angle_deg: float) -> np.ndarray:
    return rotations.axis_angle(np.eye(3)["xyz".index(axis)], angle_deg * DEG)


# Shoulder postures relative to the T-posture, right side (x forward, y up, z right).
ARM_HANGING = about("x", 90)  # lowered 90 deg in the frontal plane
HANGING = {"r_shoulder": ARM_HANGING, "l_shoulder": ARM_HANGING}

#: The paper's exercises (all done with the right side) and everyday postures.
EXERCISES = {
    "t_posture": {},
    "standing_arms_down": HANGING,
    "back_knee": {**HANGING, "r_hip": [-10, 0, 0], "r_knee": 120},
    "sitting": {**HANGING, "r_hip": [90, 0, 0], "l_hip": [90, 0, 0], "r_knee": 90, "l_knee": 90},
    "sit_front_knee": {
        **HANGING,
        "trunk": [10, 0, 0],  # leaning back a little
        "r_hip": [95, -5, 5],
        "l_hip": [90, -5, 0],
        "r_knee": 5,
        "l_knee": 90,
    },
    "side_hip": {**HANGING, "trunk": [0, -10, 0], "r_hip": [0, -40, 0], "l_hip": [0, 10, 0]},
    "step_up": {**HANGING, "r_hip": [60, 0, 10], "r_knee": 90, "l_hip": [-5, 0, 0]},
    "near_tandem": {
        **HANGING,
        "r_hip": [15, 5, 0],
        "l_hip": [-15, 5, 0],
        "r_knee": 5,
        "l_knee": 10,
    },
    "squat": {
        **HANGING,
        "trunk": [-40, 0, 0],  # bent forward 40 deg
        "r_hip": [120, -15, -20],
        "l_hip": [120, -15, -20],
        "r_knee": 130,
        "l_knee": 130,
    },
    # Arms hanging, turned 60 deg about their long axis (internally / externally).
    "arms_rotated": {
        "r_shoulder": ARM_HANGING @ about("z", -60),
        "l_shoulder": ARM_HANGING @ about("z", 60),
    },
    "hands_on_hips": {
        "r_shoulder": about("x", 50) @ about("z", -30),
        "l_shoulder": about("x", 50) @ about("z", -30),
        "r_elbow": 100,
        "l_elbow": 100,
    },
    # Reaching forward (flexion 90 from hanging) and up (abduction 170).
    "arms_forward_and_up": {
        "r_shoulder": about("z", 90) @ ARM_HANGING,
        "l_shoulder": about("x", -80),
    },
}

IMPOSSIBLE = {
    "knee_hyperextension": {"r_knee": -60},
    "hip_flexion_200": {"r_hip": [200, 0, 0]},
    "elbow_backward": {"l_elbow": -90},
    "hip_abduction_80": {"l_hip": [0, -80, 0]},
    "hip_internal_rotation_90": {"r_hip": [0, 0, 90]},
    "trunk_bent_back_70": {"trunk": [70, 0, 0]},
}


# --- the data ------------------------------------------------------------------------


def test_every_bound_has_a_source_and_the_margin_is_applied() -> None:
    for kind, row in HEALTHY_ADULT_ROM_DEG.items():
        for column, bound in row.items():
            assert bound.lower_source and bound.upper_source, (kind, column)
            assert bound.lower_deg <= 0 <= bound.upper_deg
    lo = dict(zip(ANATOMICAL_DOF_NAMES, np.rad2deg(ROM.anatomical_lower), strict=True))
    hi = dict(zip(ANATOMICAL_DOF_NAMES, np.rad2deg(ROM.anatomical_upper), strict=True))
    assert hi["r_knee"] == pytest.approx(150 + 10)
    assert lo["l_knee"] == pytest.approx(0 - 10)
    assert hi["r_hip.abduction"] == pytest.approx(20 + 10)  # DSHS adduction 20
    assert lo["l_hip.abduction"] == pytest.approx(-40 - 10)  # DSHS abduction 40
    assert lo["r_hip.flexion"] == pytest.approx(-30 - 10)  # DSHS extension 30
    tight = RangeOfMotion.healthy_adult(margin_deg=0.0)
    assert np.rad2deg(tight.upper[JOINT_SLICES["r_knee"]][0]) == pytest.approx(150)


def test_attitude_bounds_map_components_to_anatomical_axes() -> None:
    lo = dict(zip(DOF_NAMES, np.rad2deg(ROM.lower), strict=True))
    hi = dict(zip(DOF_NAMES, np.rad2deg(ROM.upper), strict=True))
    # Right: z <-> flexion, x <-> adduction, y <-> internal rotation.
    assert (lo["r_hip.z"], hi["r_hip.z"]) == pytest.approx((-40, 140))
    assert (lo["r_hip.x"], hi["r_hip.x"]) == pytest.approx((-50, 30))
    assert (lo["r_hip.y"], hi["r_hip.y"]) == pytest.approx((-55, 45))
    # Left: x and y mirrored.
    assert (lo["l_hip.z"], hi["l_hip.z"]) == pytest.approx((-40, 140))
    assert (lo["l_hip.x"], hi["l_hip.x"]) == pytest.approx((-30, 50))
    assert (lo["l_hip.y"], hi["l_hip.y"]) == pytest.approx((-45, 55))


def test_range_of_motion_is_immutable() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        ROM.margin_deg = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        ROM.lower[0] = 1.0
    with pytest.raises(TypeError):
        ROM.table["hip"] = {}  # type: ignore[index]


def test_invalid_requests_name_the_problem() -> None:
    with pytest.raises(RangeOfMotionError, match="space"):
        ROM.within(np.zeros(N_DOF), space="euler")
    with pytest.raises(RangeOfMotionError, match="shape"):
        ROM.within(np.zeros((3, 18)))
    with pytest.raises(RangeOfMotionError, match="margin_deg"):
        RangeOfMotion.healthy_adult(margin_deg=-1.0)
    bad = {k: dict(v) for k, v in HEALTHY_ADULT_ROM_DEG.items()}
    del bad["knee"]
    with pytest.raises(RangeOfMotionError, match="knee"):
        RangeOfMotion(table=bad)
    bad = {k: dict(v) for k, v in HEALTHY_ADULT_ROM_DEG.items()}
    bad["hip"]["flexion"] = dataclasses.replace(bad["hip"]["flexion"], lower_deg=20.0)
    with pytest.raises(RangeOfMotionError, match="null"):
        RangeOfMotion(table=bad, margin_deg=0.0)


# --- postures inside and outside ------------------------------------------------------


@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("name", sorted(EXERCISES))
def test_exercise_postures_are_inside(name: str, space: str) -> None:
    theta = posture(**EXERCISES[name])
    inside = ROM.inside_dof(theta, space)
    assert inside.all(), [n for n, ok in zip(DOF_NAMES, inside, strict=True) if not ok]
    assert ROM.within(theta[None], space).shape == (1,)


@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("name", sorted(IMPOSSIBLE))
def test_impossible_postures_are_outside(name: str, space: str) -> None:
    assert not ROM.within(posture(**IMPOSSIBLE[name]), space)


def test_the_knee_range_is_physical_flexion() -> None:
    # Inside: the foot goes backward; outside at -60: the knee bends forward.
    sk = Skeleton.default()
    y = kinematics.forward_kinematics(sk, np.stack([posture(r_knee=120), posture(r_knee=-60)]))
    foot = POINTS.index("r_foot")
    knee = POINTS.index("r_knee")
    forward = y.reshape(2, 12, 3)[:, foot, 0] - y.reshape(2, 12, 3)[:, knee, 0]
    assert forward[0] < 0 < forward[1]


def test_trunk_flexion_column_is_backward_tilt_in_model_terms() -> None:
    # Documented model terms: +flexion column tilts the trunk backward (shoulders go -x).
    sk = Skeleton.default()
    y = kinematics.forward_kinematics(sk, posture(trunk=[20, 0, 0])[None]).reshape(12, 3)
    assert y[POINTS.index("r_shoulder"), 0] < -0.05
    assert ROM.within(posture(trunk=[-85, 0, 0]))  # bending forward 85 deg: inside
    assert not ROM.within(posture(trunk=[45, 0, 0]))  # bending back 45 deg: outside


@pytest.mark.parametrize("space", SPACES)
def test_shoulder_box_contains_the_aaos_range(space: str) -> None:
    # The derivation of the shoulder box: postures from the arm hanging, elevated in
    # planes from 45 deg behind the frontal plane to 135 deg across it, with axial
    # rotation from 70 internal to 90 external, all inside (both sides, by mirroring).
    # Elevation stops at 175 deg: at 180 some of these are rotations by exactly pi,
    # whose rotation vector's sign is arbitrary.
    hanging = rotations.axis_angle([1.0, 0, 0], 90 * DEG)
    plane, elevation, axial = np.meshgrid(
        np.linspace(-45, 135, 13) * DEG,
        np.linspace(0, 175, 15) * DEG,
        np.linspace(-70, 90, 9) * DEG,
        indexing="ij",
    )
    axis = np.stack([-np.cos(plane), np.zeros_like(plane), np.sin(plane)], -1)
    m = (
        rotations.exp(elevation[..., None] * axis)
        @ hanging
        @ rotations.exp(axial[..., None] * np.array([0, 0, 1.0]))
    ).reshape(-1, 3, 3)
    thetas = np.zeros((len(m), N_DOF))
    thetas[:, JOINT_SLICES["r_shoulder"]] = rotations.log(m)
    mirror = np.diag([1.0, 1.0, -1.0])
    thetas[:, JOINT_SLICES["l_shoulder"]] = rotations.log(mirror @ m @ mirror)
    assert ROM.within(thetas, space).all()
    # ...while an arm rotated 170 deg about the vertical, through the trunk, is outside.
    assert not ROM.within(posture(r_shoulder=[0, 0, 170]), space)


# --- the two spaces --------------------------------------------------------------------


@pytest.mark.parametrize("joint", ["trunk", "r_hip", "l_hip", "r_shoulder", "l_shoulder"])
def test_spaces_agree_on_single_axis_rotations(joint: str) -> None:
    angles = np.linspace(-85, 85, 69) * DEG
    for component in range(3):
        thetas = np.zeros((len(angles), N_DOF))
        thetas[:, JOINT_SLICES[joint].start + component] = angles
        att = ROM.within(thetas, "attitude")
        anat = ROM.within(thetas, "anatomical")
        np.testing.assert_array_equal(att, anat)
        if joint.endswith("hip"):
            assert 0 < att.sum() < len(angles)  # the range is actually crossed


@pytest.mark.parametrize("side", ["right", "left"])
def test_closed_form_angles_equal_rotations(side: str) -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(3000, 3))
    v *= rng.uniform(0, np.pi, size=(3000, 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    tiny = rng.normal(size=(50, 3)) * 1e-9
    near_pi = v[:50] / np.linalg.norm(v[:50], axis=1, keepdims=True) * (np.pi - 1e-7)
    v = np.concatenate([v, tiny, near_pi, np.zeros((1, 3))])
    expected = rotations.anatomical_angles(rotations.exp(v), side)
    ok = np.abs(expected[:, 1]) < 89 * DEG  # away from gimbal lock
    np.testing.assert_allclose(zxy_angles(v, side)[ok], expected[ok], atol=1e-9)


def test_canonical_attitude_equals_rotations_canonical() -> None:
    rng = np.random.default_rng(1)
    thetas = rng.normal(size=(200, N_DOF)) * 3.0
    ours = canonical_attitude(thetas)
    np.testing.assert_allclose(rotations.difference(ours, thetas), 0, atol=1e-9)
    for name, k in JOINTS:
        if k == 3:
            assert np.all(np.linalg.norm(ours[:, JOINT_SLICES[name]], axis=1) <= np.pi + 1e-12)
    np.testing.assert_array_equal(
        ours[:, JOINT_SLICES["r_knee"]], thetas[:, JOINT_SLICES["r_knee"]]
    )


def test_anatomical_layout() -> None:
    theta = posture(r_hip=[30, -10, 5], l_hip=[-20, 15, -25], r_knee=40, trunk=[-5, 3, 7])
    anat = dict(zip(ANATOMICAL_DOF_NAMES, np.rad2deg(ROM.anatomical(theta)), strict=True))
    assert anat["r_hip.flexion"] == pytest.approx(30)
    assert anat["r_hip.abduction"] == pytest.approx(-10)
    assert anat["l_hip.rotation"] == pytest.approx(-25)
    assert anat["l_hip.abduction"] == pytest.approx(15)
    assert anat["r_knee"] == pytest.approx(40)
    assert anat["trunk.rotation"] == pytest.approx(7)


# --- clamp --------------------------------------------------------------------------------


@pytest.mark.parametrize("space", SPACES)
def test_clamp_lands_inside_and_keeps_inside_points(space: str) -> None:
    rng = np.random.default_rng(2)
    thetas = rng.normal(size=(2000, N_DOF)) * 1.2
    assert not ROM.within(thetas, space).all()  # there is something to clamp
    clamped = ROM.clamp(thetas, space)
    assert clamped.shape == thetas.shape
    assert ROM.within(clamped, space).all()
    # Idempotent, and joints already inside come back bit for bit.
    np.testing.assert_array_equal(ROM.clamp(clamped, space), clamped)
    ok = ROM.inside_dof(thetas, space)
    for name, _k in JOINTS:
        s = JOINT_SLICES[name]
        joint_ok = ok[:, s].all(axis=1)
        np.testing.assert_array_equal(clamped[joint_ok, s], thetas[joint_ok, s])
        assert np.any(clamped[~joint_ok, s] != thetas[~joint_ok, s], axis=1).all()
    # Inside postures are left alone, also in small batches and single states.
    inside_postures = np.stack([posture(**p) for p in EXERCISES.values()])
    np.testing.assert_array_equal(ROM.clamp(inside_postures, space), inside_postures)
    np.testing.assert_array_equal(ROM.clamp(inside_postures[3], space), inside_postures[3])


@pytest.mark.parametrize("space", SPACES)
def test_clamp_goes_to_the_nearest_bound(space: str) -> None:
    clamped = ROM.clamp(posture(r_knee=-60, l_knee=175), space)
    assert np.rad2deg(clamped[JOINT_SLICES["r_knee"]][0]) == pytest.approx(-10)
    assert np.rad2deg(clamped[JOINT_SLICES["l_knee"]][0]) == pytest.approx(160)
    # Hip abduction 70: back to abduction 50, flexion and rotation untouched.
    clamped = ROM.clamp(posture(r_hip=[0, -70, 0]), space)
    angles = np.rad2deg(ROM.anatomical(clamped)[JOINT_SLICES["r_hip"]])
    np.testing.assert_allclose(angles, [0, -50, 0], atol=1e-6)


def test_anatomical_clamp_wraps_flexion_around_the_circle() -> None:
    # Hip flexion 200 deg reads as -160: the nearer bound around the circle is +140
    # (60 deg away), not -40 (120 deg away).
    clamped = ROM.clamp(posture(r_hip=[200, 0, 0]), "anatomical")
    angles = np.rad2deg(ROM.anatomical(clamped)[JOINT_SLICES["r_hip"]])
    np.testing.assert_allclose(angles, [140, 0, 0], atol=1e-6)


def test_clamp_moves_only_the_offending_joint() -> None:
    theta = posture(**EXERCISES["step_up"])
    theta[JOINT_SLICES["l_knee"]] = -1.0
    for space in SPACES:
        clamped = ROM.clamp(theta, space)
        changed = [n for n, a, b in zip(DOF_NAMES, theta, clamped, strict=True) if a != b]
        assert changed == ["l_knee"]


@pytest.mark.parametrize("side", ["r", "l"])
def test_shoulder_columns_in_model_terms(side: str) -> None:
    # The module's documented meaning of the shoulder columns, checked through FK.
    sk = Skeleton.default()

    def point(name: str, **joints) -> np.ndarray:
        y = kinematics.forward_kinematics(sk, posture(**joints)[None]).reshape(12, 3)
        return y[POINTS.index(f"{side}_{name}")] - y[POINTS.index(f"{side}_shoulder")]

    lateral = 1.0 if side == "r" else -1.0
    # abduction column +90: the arm hangs.
    np.testing.assert_allclose(
        point("elbow", **{f"{side}_shoulder": [0, 90, 0]}), [0, -0.29, 0], atol=1e-12
    )
    # rotation column +90: the arm points forward.
    np.testing.assert_allclose(
        point("elbow", **{f"{side}_shoulder": [0, 0, 90]}), [0.29, 0, 0], atol=1e-12
    )
    # flexion column +30 with the elbow flexed 90 (forearm forward): the hand goes up,
    # external rotation of the abducted arm; the elbow stays where it was.
    joints = {f"{side}_shoulder": [30, 0, 0], f"{side}_elbow": 90}
    np.testing.assert_allclose(point("elbow", **joints), [0, 0, lateral * 0.29], atol=1e-12)
    assert point("hand", **joints)[1] > 0.1
