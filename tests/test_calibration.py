"""Calibration: body frame, segment lengths, attachments, θ0 and segment alignment."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.models import rotations
from jointbench.models.calibration import (
    CalibrationError,
    calibrate,
    calibrate_stream,
    standing_postures,
)
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.sensors import model_points, sensor_segment_rotations
from jointbench.models.skeleton import (
    BONE_DIRECTIONS,
    JOINT_SLICES,
    LIMB_SEGMENTS,
    LIMBS,
    MODEL_POINTS,
    N_DOF,
    N_POINTS,
    REVOLUTE_INDEX,
    SEGMENT_NAMES,
    TRUNK_ATTACHMENTS,
    Skeleton,
)
from jointbench.types.recordings import SensorStream
from jointbench.types.sensors import KINECT_V2

SENSOR_R_BODY = rotations.exp(np.array([0.08, 2.8, -0.04]))
SENSOR_ORIGIN = np.array([-0.2, 0.95, 2.6])
#: A subject unlike the default one, with an asymmetric trunk. Its attachments obey the
#: body-frame rule (mid-shoulders straight above mid-hips, hips level front to back), so
#: the frame calibration finds is the one its states are written in.
SUBJECT = Skeleton(
    segment_lengths={
        "r_upper_arm": 0.31, "r_forearm": 0.26, "l_upper_arm": 0.30, "l_forearm": 0.27,
        "r_thigh": 0.45, "r_shank": 0.43, "l_thigh": 0.44, "l_shank": 0.42,
    },
    attachments={
        "r_shoulder": [0.03, 0.24, 0.19], "l_shoulder": [-0.01, 0.25, -0.17],
        "r_hip": [0.01, -0.22, 0.11], "l_hip": [0.01, -0.23, -0.09],
    },
)  # fmt: skip


def standing(kind: str) -> np.ndarray:
    """T-posture or arms-down standing, with knees and elbows slightly bent."""
    theta = standing_postures()[kind].copy()
    for joint, angle in (("r_knee", 4.0), ("l_knee", 6.0), ("r_elbow", 8.0), ("l_elbow", 5.0)):
        theta[JOINT_SLICES[joint]] = np.deg2rad(angle)
    return theta


def static_frames(
    theta: np.ndarray, n: int, noise_m: float = 0.0, seed: int = 0, skeleton: Skeleton = SUBJECT
) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 13, 3) sensor frame, tracked) of a subject holding ``theta``."""
    rng = np.random.default_rng(seed)
    body = forward_kinematics(skeleton, theta[None]).reshape(1, N_POINTS, 3)
    body = np.concatenate([np.zeros((1, 1, 3)), body], 1).repeat(n, 0)
    body = body + rng.normal(0.0, noise_m, body.shape)
    return body @ SENSOR_R_BODY.T + SENSOR_ORIGIN, np.ones((n, len(MODEL_POINTS)), bool)


def bone_direction_errors(skeleton: Skeleton, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (radians) between each limb segment's long axis in postures a and b."""
    ra, rb = (segment_rotations(skeleton, t[None])[0] for t in (a, b))
    out = []
    for s, name in enumerate(SEGMENT_NAMES[1:], start=1):
        da, db = ra[s] @ BONE_DIRECTIONS[name], rb[s] @ BONE_DIRECTIONS[name]
        out.append(np.arccos(np.clip(da @ db, -1.0, 1.0)))
    return np.array(out)


def test_noiseless_frames_calibrate_exactly() -> None:
    theta = standing("t-pose")
    theta[JOINT_SLICES["r_knee"]] = 0.5  # a bent limb: its axial rotation is observable
    theta[JOINT_SLICES["r_hip"]] = rotations.log(
        rotations.from_anatomical(np.deg2rad([20.0, 5.0, 10.0]), "right")
    )
    points, tracked = static_frames(theta, 5)
    # Without the prior, noiseless points determine every DOF of these bent limbs.
    cal = calibrate(points, tracked, n_static=5, prior_sd=np.inf)
    for name in LIMB_SEGMENTS:
        assert cal.skeleton.segment_lengths[name] == pytest.approx(
            SUBJECT.segment_lengths[name], abs=1e-12
        )
    np.testing.assert_allclose(cal.body_R_sensor @ SENSOR_R_BODY, np.eye(3), atol=1e-12)
    for name in TRUNK_ATTACHMENTS:
        np.testing.assert_allclose(
            cal.skeleton.attachments[name], SUBJECT.attachments[name], atol=1e-12
        )
    np.testing.assert_allclose(rotations.difference(theta, cal.theta0), 0.0, atol=1e-6)
    assert cal.theta0_residual < 1e-8
    assert cal.n_static == 5
    assert cal.segment_alignment is None


@pytest.mark.parametrize("kind", ["t-pose", "arms-down"])
def test_noisy_frames_with_outliers_recover_lengths_and_theta0(kind: str) -> None:
    """5 mm noise per coordinate; 4 of 20 frames with five points tens of cm off.

    The bounds hold with margin over 30 seeds (worst: 8.8 mm, 1.6 deg body frame, 2.6
    deg bone direction, 2.5 deg flexion, 7 deg swing... 15 deg axial rotation).
    """
    theta = standing(kind)
    points, tracked = static_frames(theta, 20, noise_m=0.005, seed=1)
    rng = np.random.default_rng(2)
    for frame in (2, 7, 11, 16):  # tracking failures
        points[frame, [2, 3, 8, 9, 12]] += rng.normal(0.0, 0.3, (5, 3))
    cal = calibrate(points, tracked, n_static=20)
    for name in LIMB_SEGMENTS:
        assert cal.skeleton.segment_lengths[name] == pytest.approx(
            SUBJECT.segment_lengths[name], abs=0.012
        ), name
    assert rotations.rotation_angle(cal.body_R_sensor @ SENSOR_R_BODY) < np.deg2rad(2.5)
    # Every segment points where it does in the true posture.
    assert bone_direction_errors(cal.skeleton, cal.theta0, theta).max() < np.deg2rad(4.0)
    err = rotations.difference(theta, cal.theta0)  # in each joint's child frame
    assert np.abs(err[REVOLUTE_INDEX]).max() < np.deg2rad(4.0)
    assert np.abs(err[JOINT_SLICES["trunk"]]).max() < np.deg2rad(2.0)
    for prox, _rev, upper, _lower in LIMBS:
        local = err[JOINT_SLICES[prox]]
        axial = local @ BONE_DIRECTIONS[upper]
        # The axial rotation of a nearly straight limb is barely observable.
        assert abs(axial) < np.deg2rad(20.0), prox
        assert np.linalg.norm(local - axial * BONE_DIRECTIONS[upper]) < np.deg2rad(4.0), prox
    assert cal.theta0_residual < 0.01


def test_outlier_frames_do_not_move_the_calibration() -> None:
    theta = standing("arms-down")
    clean, tracked = static_frames(theta, 9, noise_m=0.005, seed=4)
    dirty = clean.copy()
    dirty[[1, 5, 6]] += 0.5  # a third of the frames, every point half a metre off
    dirty[[1, 5, 6], 4] -= 1.0
    a = calibrate(clean, tracked, n_static=9)
    b = calibrate(dirty, tracked, n_static=9)
    for name in LIMB_SEGMENTS:
        assert b.skeleton.segment_lengths[name] == pytest.approx(
            a.skeleton.segment_lengths[name], abs=0.006
        )
    assert rotations.rotation_angle(a.body_R_sensor.T @ b.body_R_sensor) < np.deg2rad(2.0)


def test_arms_down_is_fitted_not_taken_for_a_t_pose() -> None:
    theta = standing("arms-down")
    points, tracked = static_frames(theta, 4)
    fitted = calibrate(points, tracked, n_static=4)
    null = calibrate(points, tracked, n_static=4, theta0="null")
    np.testing.assert_array_equal(null.theta0, np.zeros(N_DOF))
    assert np.isnan(null.theta0_residual)
    assert bone_direction_errors(SUBJECT, fitted.theta0, theta).max() < 1e-5
    assert bone_direction_errors(SUBJECT, null.theta0, theta).max() > np.deg2rad(80)


def test_segment_alignment_maps_sensor_orientations_onto_the_model() -> None:
    theta = standing("arms-down")
    n = 6
    points, tracked = static_frames(theta, n)
    conventions = rotations.exp(np.random.default_rng(9).normal(0, 1.5, (9, 3)))
    model = segment_rotations(SUBJECT, theta[None])[0]
    sensor = np.broadcast_to(SENSOR_R_BODY @ model @ conventions, (n, 9, 3, 3)).copy()
    # One static frame with the right shank flipped about its long axis, one missing.
    half_turn = rotations.axis_angle(BONE_DIRECTIONS["r_shank"], np.array(np.pi))
    sensor[2, SEGMENT_NAMES.index("r_shank")] = (
        sensor[2, 6] @ conventions[6].T @ half_turn @ conventions[6]
    )
    sensor[4, 1] = np.nan
    cal = calibrate(points, tracked, sensor, n_static=n)
    aligned = cal.body_R_sensor @ sensor[0] @ cal.segment_alignment
    expected = segment_rotations(cal.skeleton, cal.theta0[None])[0]
    np.testing.assert_allclose(aligned, expected, atol=1e-9)


def test_calibrate_stream_reads_the_layout() -> None:
    theta = standing("arms-down")
    points, tracked = static_frames(theta, 8, noise_m=0.003, seed=6)
    n = len(points)
    positions = np.full((n, len(KINECT_V2.joints), 3), np.nan)
    ok = np.zeros((n, len(KINECT_V2.joints)), bool)
    for i, p in enumerate(MODEL_POINTS):
        positions[:, KINECT_V2.index(KINECT_V2.model_points[p])] = points[:, i]
        ok[:, KINECT_V2.index(KINECT_V2.model_points[p])] = True
    stream = SensorStream(np.arange(n) / 30.0, positions, ok, None, KINECT_V2)
    got = calibrate_stream(stream, n_static=8)
    pts, trk = model_points(stream)
    direct = calibrate(pts, trk, sensor_segment_rotations(stream), n_static=8)
    np.testing.assert_array_equal(got.theta0, direct.theta0)
    np.testing.assert_array_equal(got.body_R_sensor, direct.body_R_sensor)
    assert got.skeleton.segment_lengths == direct.skeleton.segment_lengths


def test_frames_after_n_static_are_not_used() -> None:
    theta = standing("t-pose")
    points, tracked = static_frames(theta, 12)
    points[6:] += np.random.default_rng(0).normal(0.0, 0.2, points[6:].shape)
    cal = calibrate(points, tracked, n_static=6, prior_sd=np.inf)
    assert cal.n_static == 6
    assert cal.theta0_residual < 1e-8
    short = calibrate(points[:3], tracked[:3], n_static=6)
    assert short.n_static == 3


def test_too_few_tracked_frames_fail_clearly() -> None:
    points, tracked = static_frames(standing("t-pose"), 8)
    tracked[:6, MODEL_POINTS.index("l_hip")] = False
    with pytest.raises(CalibrationError, match="only 2 of the 8 static frames"):
        calibrate(points, tracked, n_static=8)


def test_a_segment_never_seen_fails_clearly() -> None:
    points, tracked = static_frames(standing("t-pose"), 5)
    tracked[:, MODEL_POINTS.index("r_hand")] = False
    with pytest.raises(CalibrationError, match="r_forearm.*never tracked"):
        calibrate(points, tracked, n_static=5)


def test_a_zero_length_segment_fails_clearly() -> None:
    points, tracked = static_frames(standing("t-pose"), 5)
    points[:, MODEL_POINTS.index("l_foot")] = points[:, MODEL_POINTS.index("l_knee")]
    with pytest.raises(CalibrationError, match="l_shank has length 0.0 mm"):
        calibrate(points, tracked, n_static=5)


def test_coinciding_hips_fail_clearly() -> None:
    points, tracked = static_frames(standing("t-pose"), 5)
    points[:, MODEL_POINTS.index("l_hip")] = points[:, MODEL_POINTS.index("r_hip")]
    with pytest.raises(CalibrationError, match="hips coincide"):
        calibrate(points, tracked, n_static=5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_static": 0}, "n_static"),
        ({"theta0": "t-pose"}, "theta0"),
        ({"fit_sd": -1.0}, "fit_sd"),
        ({"prior_sd": 0.0}, "prior_sd"),
        ({"project": "limits"}, "project"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, match: str) -> None:
    points, tracked = static_frames(standing("t-pose"), 4)
    with pytest.raises(CalibrationError, match=match):
        calibrate(points, tracked, **kwargs)


def test_bad_shapes_are_named() -> None:
    points, tracked = static_frames(standing("t-pose"), 4)
    with pytest.raises(CalibrationError, match="points must have shape"):
        calibrate(points[:, :12], tracked)
    with pytest.raises(CalibrationError, match="tracked must have shape"):
        calibrate(points, tracked[:2])
    with pytest.raises(CalibrationError, match="orientations must have shape"):
        calibrate(points, tracked, np.zeros((4, 8, 3, 3)))
    with pytest.raises(CalibrationError, match="no frames"):
        calibrate(points[:0], tracked[:0])
