"""Alignment: resampling, lag recovery, the positions reference angle and offset policies."""

import numpy as np
import pytest

from jointbench.evaluation.scoring import alignment, metrics
from jointbench.models import kinematics, rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, Skeleton


def _motion(t: np.ndarray) -> np.ndarray:
    """A smooth, non-periodic test angle (radians)."""
    return 0.6 * np.sin(2.1 * t) + 0.3 * np.sin(5.3 * t + 1.0) + 0.1 * t


def test_resample_angles_linear_and_nan_outside_span():
    time = np.array([0.0, 1.0, 2.0])
    angles = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, np.nan]])
    out = alignment.resample_angles(time, angles, np.array([-0.5, 0.0, 0.25, 1.0, 1.5, 2.5]))
    np.testing.assert_allclose(out[:, 0], [np.nan, 0.0, 0.25, 1.0, 1.5, np.nan])
    # A missing neighbour spoils only the interval it bounds; a sample hit exactly is kept.
    np.testing.assert_allclose(out[:, 1], [np.nan, 1.0, 1.0, 1.0, np.nan, np.nan])


def test_resample_angles_goes_the_short_way_round():
    out = alignment.resample_angles(np.array([0.0, 1.0]), np.array([3.1, -3.1]), np.array([0.5]))
    assert abs(abs(out[0]) - np.pi) < 1e-9  # not 0, the long way


def test_resample_rotations_is_geodesic():
    axis = np.array([0.3, 0.8, -0.5]) / np.linalg.norm([0.3, 0.8, -0.5])
    time = np.linspace(0, 1, 6)
    mats = rotations.axis_angle(axis, 2.0 * time)
    new_time = np.array([0.05, 0.33, 0.9, 1.2])
    out = alignment.resample_rotations(time, mats, new_time)
    np.testing.assert_allclose(out[:3], rotations.axis_angle(axis, 2.0 * new_time[:3]), atol=1e-12)
    assert np.isnan(out[3]).all()


@pytest.mark.parametrize("true_lag", [0.37, -0.81, 0.0])
def test_estimate_lag_recovers_a_known_lag(true_lag):
    rng = np.random.default_rng(3)
    sensor_time = np.arange(0, 6, 1 / 30)  # 30 Hz, true clock
    sensor = _motion(sensor_time) + rng.normal(0, 0.02, len(sensor_time))
    # Gold: 100 Hz on a clock shifted by the lag, with another zero and scale.
    gold_time = np.arange(-2, 9, 1 / 100)
    gold = 1.3 * _motion(gold_time - true_lag) + 0.4
    est = alignment.estimate_lag(sensor_time, sensor, gold_time, gold, max_lag_s=1.5)
    assert abs(est.lag_s - true_lag) < 0.005
    assert est.correlation > 0.99
    # Resampling with that lag lines the gold standard up with the sensor.
    aligned = alignment.resample_angles(gold_time, gold, sensor_time + est.lag_s)
    np.testing.assert_allclose((aligned - 0.4) / 1.3, _motion(sensor_time), atol=0.01)


def _per_lag_correlations(sensor_time, sensor, gold_time, gold, lags, need):
    """The lag search's correlations one resampling per lag (its definition)."""
    out = np.full(len(lags), np.nan)
    for i, lag in enumerate(lags):
        g = alignment.resample_angles(gold_time, gold, sensor_time + lag)
        ok = np.isfinite(g) & np.isfinite(sensor)
        if ok.sum() >= need:
            a, b = sensor[ok] - sensor[ok].mean(), g[ok] - g[ok].mean()
            out[i] = a @ b / np.sqrt((a @ a) * (b @ b))
    return out


@pytest.mark.parametrize("block_values", [1 << 20, 100, 1])
def test_estimate_lag_is_the_per_lag_search(monkeypatch, block_values):
    # The blocked resampling gives the very correlations of one resampling per lag (so
    # the same lag, bit for bit), however the lags are cut into blocks, gaps included.
    monkeypatch.setattr(alignment, "_LAG_BLOCK_VALUES", block_values)
    rng = np.random.default_rng(7)
    sensor_time = np.arange(70) / 30.0
    gold_time = np.arange(-50, 300) / 100.0
    sensor = _motion(sensor_time) + rng.normal(0, 0.02, 70)
    gold = _motion(gold_time - 0.23)
    sensor[[3, 40, 41]] = np.nan
    gold[100:110] = np.nan
    est = alignment.estimate_lag(sensor_time, sensor, gold_time, gold, max_lag_s=1.0)
    step = 0.5 * 0.01
    lags = np.arange(-200, 201) * step
    corr = _per_lag_correlations(sensor_time, sensor, gold_time, gold, lags, 35)
    best = int(np.nanargmax(corr))
    assert est.correlation == corr[best]
    assert abs(est.lag_s - lags[best]) <= step / 2  # the parabolic refinement's reach
    assert abs(est.lag_s - 0.23) < 0.02


def test_estimate_lag_stays_inside_its_window():
    t = np.arange(0, 6, 1 / 30)
    gold_time = np.arange(-3, 10, 1 / 100)
    est = alignment.estimate_lag(t, _motion(t), gold_time, _motion(gold_time - 2.0), max_lag_s=0.5)
    assert abs(est.lag_s) <= 0.5 + 1e-9


def test_estimate_lag_without_overlap_reports_nan():
    t = np.arange(0, 2, 1 / 30)
    est = alignment.estimate_lag(t, _motion(t), t + 100.0, _motion(t), max_lag_s=1.0)
    assert est.lag_s == 0.0 and np.isnan(est.correlation) and est.n_overlap == 0


def test_positions_angles_match_the_state():
    skeleton = Skeleton.default()
    theta = np.zeros((3, N_DOF))
    theta[:, JOINT_SLICES["r_knee"]] = np.array([[0.1], [0.7], [1.2]])
    theta[:, JOINT_SLICES["r_hip"].start + 2] = [0.2, -0.3, 0.9]  # pure flexion about z
    theta[:, JOINT_SLICES["l_hip"].start] = [0.25, 0.0, -0.1]  # about x: left adduction -x
    points = kinematics.forward_kinematics(skeleton, theta).reshape(3, 12, 3)
    np.testing.assert_allclose(alignment.positions_angle(points, "r_knee.flexion"), [0.1, 0.7, 1.2])
    np.testing.assert_allclose(alignment.positions_angle(points, "r_hip.flexion"), [0.2, -0.3, 0.9])
    expected = rotations.anatomical_angles(rotations.exp(theta[:, 15:18]), "left")[:, 1]
    np.testing.assert_allclose(alignment.positions_angle(points, "l_hip.abduction"), expected)


def test_positions_angle_rejects_unknown_angle():
    with pytest.raises(ValueError, match="r_elbow.abduction"):
        alignment.positions_angle(np.zeros((1, 12, 3)), "r_elbow.abduction")


def test_angle_offset_policies():
    t = np.arange(40)
    gold = np.column_stack([0.01 * t, np.zeros(40), np.full(40, np.nan)])
    estimate = gold + np.array([0.2, 0.0, 0.0])
    estimate[20:, 0] += 0.4  # later frames drift: first-frames ignores them, the mean does not
    first = alignment.angle_offset(estimate, gold, "first-frames", n_frames=10)
    mean = alignment.angle_offset(estimate, gold, "scored-mean-shape-only")
    none = alignment.angle_offset(estimate, gold, "none")
    np.testing.assert_allclose(first[:2], [0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(mean[:2], [0.4, 0.0], atol=1e-12)
    assert np.isnan(first[2]) and np.isnan(mean[2])
    np.testing.assert_array_equal(none, 0.0)
    shifted = alignment.apply_angle_offset(gold, first)
    np.testing.assert_allclose(shifted[:10, 0], estimate[:10, 0])
    with pytest.raises(ValueError, match="offset policy"):
        alignment.angle_offset(estimate, gold, "mean")


def test_rotation_offset_recovers_a_constant_rotation():
    rng = np.random.default_rng(1)
    gold = rotations.exp(rng.normal(0, 0.5, (30, 3)))
    offset = rotations.exp(np.array([0.1, -0.05, 0.2]))
    estimate = gold @ offset
    estimate[0] = np.nan  # missing frames are skipped, not averaged as zeros
    c = alignment.rotation_offset(estimate, gold, "first-frames", n_frames=5)
    np.testing.assert_allclose(c, offset, atol=1e-12)
    corrected = alignment.apply_rotation_offset(gold, c)
    np.testing.assert_allclose(corrected[1:], estimate[1:], atol=1e-12)
    np.testing.assert_allclose(alignment.rotation_offset(estimate, gold, "none"), np.eye(3))


@pytest.mark.parametrize("policy", alignment.CROSS_TRIAL_POLICIES)
def test_cross_trial_policies_apply_nothing_within_a_unit(policy):
    rng = np.random.default_rng(4)
    gold = rotations.exp(rng.normal(0, 0.5, (10, 3)))
    estimate = gold @ rotations.exp(np.array([0.1, 0.0, 0.0]))
    np.testing.assert_array_equal(alignment.rotation_offset(estimate, gold, policy), np.eye(3))
    a = metrics.joint_angles("r_hip", gold)
    np.testing.assert_array_equal(alignment.angle_offset(a + 0.1, a, policy), 0.0)


@pytest.mark.parametrize("joint", ["r_hip", "l_knee", "r_shoulder", "l_elbow"])
def test_calibration_offset_recovers_and_removes_a_constant_rotation(joint):
    """A sensor with a constant offset C: a calibration trial measures C, and removing it
    from another trial leaves only that trial's own (here zero) error."""
    rng = np.random.default_rng(7)
    c = rotations.exp(np.array([0.12, -0.08, 0.2]))

    def trial(n):
        gold = rotations.exp(rng.normal(0, 0.4, (n, 3)))
        return gold, gold @ c

    gold_cal, est_cal = trial(25)
    offset = alignment.calibration_offset(
        joint, metrics.score_rotations(joint, est_cal, gold_cal), "rotations"
    )
    np.testing.assert_allclose(offset.rotation, c, atol=1e-9)
    assert offset.n_frames == 25
    gold, est = trial(30)
    raw = metrics.score_rotations(joint, est, gold)
    assert np.nanmin(raw.error[:, 3]) > 0.2  # the offset is there before calibration
    fixed = alignment.apply_calibration(joint, raw, offset)
    np.testing.assert_allclose(fixed.error, 0.0, atol=1e-8)
    np.testing.assert_allclose(fixed.estimate, raw.estimate)


def test_calibration_offset_of_angles_per_component():
    t = np.linspace(0, 1, 50)
    gold = np.column_stack([np.sin(3 * t), 0.1 * t, np.full(50, np.nan)])
    offset_true = np.array([0.15, -0.05, np.nan])
    est_r = metrics.rotations_from_angles("r_hip", np.nan_to_num(gold + offset_true))
    cal = metrics.score_angles("r_hip", est_r, gold)
    offset = alignment.calibration_offset("r_hip", cal, "angles")
    np.testing.assert_allclose(offset.angles[:2], offset_true[:2], atol=1e-12)
    assert np.isnan(offset.angles[2])
    fixed = alignment.apply_calibration("r_hip", cal, offset)
    np.testing.assert_allclose(fixed.error[:, :2], 0.0, atol=1e-12)
    assert np.isnan(fixed.error[:, 2:]).all()


def test_calibration_offset_from_the_first_frames_only():
    rng = np.random.default_rng(9)
    gold = rotations.exp(rng.normal(0, 0.3, (40, 3)))
    c_start, c_late = (
        rotations.exp(np.array([0.1, 0.0, 0.0])),
        rotations.exp(np.array([0.0, 0.4, 0.0])),
    )
    estimate = np.concatenate([gold[:10] @ c_start, gold[10:] @ c_late])
    estimate[0] = np.nan  # frames without data do not count
    score = metrics.score_rotations("r_hip", estimate, gold)
    first = alignment.calibration_offset("r_hip", score, "rotations", n_frames=9)
    np.testing.assert_allclose(first.rotation, c_start, atol=1e-9)
    assert first.n_frames == 9
    whole = alignment.calibration_offset("r_hip", score, "rotations")
    assert whole.n_frames == 39 and not np.allclose(whole.rotation, c_start, atol=1e-3)
