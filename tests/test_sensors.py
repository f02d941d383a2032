"""Sensor layouts onto the model: points, segment orientations and observations."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.models import rotations
from jointbench.models.calibration import Calibration, to_observations
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.sensors import model_points, sensor_segment_rotations
from jointbench.models.skeleton import (
    JOINT_SLICES,
    MODEL_POINTS,
    N_DOF,
    N_POINTS,
    SEGMENT_NAMES,
    Skeleton,
)
from jointbench.types.recordings import SensorStream
from jointbench.types.sensors import KINECT_V2, NITE, SensorLayout, SensorMappingError

SENSOR_R_BODY = rotations.exp(np.array([0.1, 2.9, -0.05]))
SENSOR_ORIGIN = np.array([0.1, 0.9, 2.4])  # where the trunk joint stands, sensor frame


def postures(n: int) -> np.ndarray:
    """Postures (n, 19) with bent elbows and knees and some trunk motion."""
    rng = np.random.default_rng(11)
    theta = rng.uniform(-0.4, 0.4, (n, N_DOF))
    for joint in ("r_elbow", "l_elbow", "r_knee", "l_knee"):
        theta[:, JOINT_SLICES[joint]] = rng.uniform(0.3, 1.2, (n, 1))
    return theta


def sensor_stream(
    theta: np.ndarray,
    layout: SensorLayout,
    skeleton: Skeleton,
    conventions: np.ndarray | None = None,
) -> SensorStream:
    """A stream of ``layout`` showing ``theta`` from the sensor frame above.

    Joints of the layout that are no model point are untracked (NaN). With
    ``conventions`` (9, 3, 3), the sensor's segment orientation is
    ``sensor_R_body @ R_model @ conventions[s]``: its own axes for each segment.
    """
    t = len(theta)
    j = len(layout.joints)
    body = np.concatenate(
        [np.zeros((t, 1, 3)), forward_kinematics(skeleton, theta).reshape(t, N_POINTS, 3)], 1
    )
    positions = np.full((t, j, 3), np.nan)
    tracked = np.zeros((t, j), bool)
    for i, point in enumerate(MODEL_POINTS):
        k = layout.index(layout.model_points[point])
        positions[:, k] = body[:, i] @ SENSOR_R_BODY.T + SENSOR_ORIGIN
        tracked[:, k] = True
    orientations = None
    if conventions is not None:
        orientations = np.full((t, j, 3, 3), np.nan)
        model = segment_rotations(skeleton, theta)
        for s, segment in enumerate(SEGMENT_NAMES):
            k = layout.index(layout.segment_joints[segment])
            orientations[:, k] = SENSOR_R_BODY @ model[:, s] @ conventions[s]
    return SensorStream(
        time=np.arange(t) / 30.0,
        positions=positions,
        tracked=tracked,
        orientations=orientations,
        layout=layout,
    )


def random_conventions(seed: int = 5) -> np.ndarray:
    return rotations.exp(np.random.default_rng(seed).normal(0, 1.5, (len(SEGMENT_NAMES), 3)))


def exact_calibration(skeleton: Skeleton, conventions: np.ndarray | None) -> Calibration:
    alignment = None if conventions is None else np.swapaxes(conventions, -1, -2)
    return Calibration(
        skeleton=skeleton,
        theta0=np.zeros(N_DOF),
        body_R_sensor=SENSOR_R_BODY.T,
        segment_alignment=alignment,
    )


@pytest.mark.parametrize("layout", [NITE, KINECT_V2], ids=lambda lay: lay.name)
def test_model_points_picks_the_mapped_joints_in_model_order(layout: SensorLayout) -> None:
    skeleton = Skeleton.default()
    theta = postures(4)
    stream = sensor_stream(theta, layout, skeleton)
    points, tracked = model_points(stream)
    assert points.shape == (4, 13, 3) and tracked.shape == (4, 13)
    assert tracked.all()
    body = forward_kinematics(skeleton, theta).reshape(4, N_POINTS, 3)
    expected = np.concatenate([np.zeros((4, 1, 3)), body], 1) @ SENSOR_R_BODY.T + SENSOR_ORIGIN
    np.testing.assert_allclose(points, expected, atol=1e-12)


def test_model_points_untracked_or_nan_is_missing() -> None:
    stream = sensor_stream(postures(3), KINECT_V2, Skeleton.default())
    positions, tracked = stream.positions.copy(), stream.tracked.copy()
    tracked[0, KINECT_V2.index("RHand")] = False
    positions[1, KINECT_V2.index("LFoot"), 2] = np.nan  # tracked but not finite
    stream = SensorStream(stream.time, positions, tracked, None, KINECT_V2)
    points, ok = model_points(stream)
    r_hand, l_foot = MODEL_POINTS.index("r_hand"), MODEL_POINTS.index("l_foot")
    assert not ok[0, r_hand] and np.isnan(points[0, r_hand]).all()
    assert not ok[1, l_foot] and np.isnan(points[1, l_foot]).all()
    assert ok.sum() == 3 * 13 - 2


def test_a_layout_missing_a_model_point_is_named() -> None:
    mapping = dict(NITE.model_points)
    del mapping["l_knee"]
    layout = SensorLayout("partial", NITE.joints, mapping)
    stream = SensorStream(
        np.arange(2.0), np.zeros((2, 15, 3)), np.ones((2, 15), bool), None, layout
    )
    with pytest.raises(SensorMappingError, match="partial.*l_knee"):
        model_points(stream)


def test_sensor_segment_rotations_maps_and_blanks_whole_matrices() -> None:
    skeleton = Skeleton.default()
    theta = postures(3)
    conv = random_conventions()
    stream = sensor_stream(theta, NITE, skeleton, conv)
    orientations = stream.orientations.copy()
    orientations[2, NITE.index("RIGHT_KNEE"), 0, 1] = np.nan  # one bad entry
    stream = SensorStream(stream.time, stream.positions, stream.tracked, orientations, NITE)
    rots = sensor_segment_rotations(stream)
    expected = SENSOR_R_BODY @ segment_rotations(skeleton, theta) @ conv
    r_shank = SEGMENT_NAMES.index("r_shank")
    assert np.isnan(rots[2, r_shank]).all()
    ok = np.ones((3, 9), bool)
    ok[2, r_shank] = False
    np.testing.assert_allclose(rots[ok], expected[ok], atol=1e-12)


def test_sensor_segment_rotations_is_none_without_orientations() -> None:
    stream = sensor_stream(postures(2), NITE, Skeleton.default())
    assert sensor_segment_rotations(stream) is None


def test_to_observations_gives_the_model_points_in_body_axes() -> None:
    """Points relative to the trunk joint, rotated into body axes, equal the FK."""
    skeleton = Skeleton.default()
    theta = postures(5)
    conv = random_conventions()
    stream = sensor_stream(theta, KINECT_V2, skeleton, conv)
    obs = to_observations(stream, exact_calibration(skeleton, conv))
    np.testing.assert_allclose(
        obs.points.reshape(5, -1), forward_kinematics(skeleton, theta), atol=1e-12
    )
    assert obs.tracked.all()
    np.testing.assert_array_equal(obs.time, stream.time)
    # R_model = body_R_sensor @ R_sensor @ alignment gives back the model's segments.
    np.testing.assert_allclose(
        obs.segment_rotations, segment_rotations(skeleton, theta), atol=1e-12
    )


def test_to_observations_without_trunk_joint_has_nothing_tracked() -> None:
    skeleton = Skeleton.default()
    stream = sensor_stream(postures(3), NITE, skeleton)
    tracked = stream.tracked.copy()
    tracked[1, NITE.index("TORSO")] = False
    tracked[2, NITE.index("LEFT_HAND")] = False
    stream = SensorStream(stream.time, stream.positions, tracked, None, NITE)
    obs = to_observations(stream, exact_calibration(skeleton, None))
    assert not obs.tracked[1].any() and np.isnan(obs.points[1]).all()
    assert obs.tracked[0].all()
    l_hand = MODEL_POINTS.index("l_hand") - 1
    assert obs.tracked[2].sum() == N_POINTS - 1 and np.isnan(obs.points[2, l_hand]).all()
    assert obs.segment_rotations is None


def test_to_observations_without_alignment_has_no_segment_rotations() -> None:
    skeleton = Skeleton.default()
    stream = sensor_stream(postures(2), NITE, skeleton, random_conventions())
    obs = to_observations(stream, exact_calibration(skeleton, None))
    assert obs.segment_rotations is None
