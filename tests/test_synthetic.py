"""The synthetic generator: the five exercises, what NITE would report, the gold standard."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.synthetic import SensorArtefacts, SyntheticError
from jointbench.models import kinematics, rotations
from jointbench.models.calibration import to_observations
from jointbench.models.limits import RangeOfMotion
from jointbench.models.skeleton import BONE_DIRECTIONS, JOINT_SLICES, N_DOF, SEGMENT_NAMES
from jointbench.types.recordings import RecordingError
from jointbench.types.sensors import NITE

DEG = np.pi / 180
QUIET = SensorArtefacts.none()


@pytest.fixture(scope="module")
def trials():
    return synthetic.make_trials(seed=7)


def _deg(trial, dof: str) -> np.ndarray:
    from jointbench.models.skeleton import DOF_NAMES

    return np.rad2deg(trial.truth.states[:, DOF_NAMES.index(dof)])


def _angles_deg(trial, joint: str) -> np.ndarray:
    return np.rad2deg(trial.gold.angles[joint])


# --- the trials --------------------------------------------------------------------


def test_five_exercises_with_shapes_rates_and_metadata(trials) -> None:
    assert [t.meta.exercise for t in trials] == list(synthetic.EXERCISES)
    assert len({t.id for t in trials}) == 5
    for t in trials:
        assert t.sensor.layout is NITE
        assert t.sensor.positions.shape == (300, 15, 3)  # 10 s at 30 Hz
        assert t.sensor.orientations.shape == (300, 15, 3, 3)
        assert t.sensor.rate == pytest.approx(30.0)
        assert t.gold.time.shape == (1000,) and t.gold.convention == "jointbench"
        assert set(t.gold.rotations) == set(JOINT_SLICES)
        assert set(t.gold.angles) == {"r_hip", "l_hip", "r_knee", "l_knee"}
        assert t.meta.side == "right" and t.truth.states.shape == (300, N_DOF)
    # One subject for the set, as the paper's single volunteer.
    assert len({t.truth.skeleton.segment_lengths["r_thigh"] for t in trials}) == 1


def test_same_seed_same_trial_other_seed_other_trial() -> None:
    a = synthetic.make_trial("step", 11, duration=3.0)
    b = synthetic.make_trial("step", np.random.default_rng(11), duration=3.0)
    c = synthetic.make_trial("step", 12, duration=3.0)
    np.testing.assert_array_equal(a.sensor.positions, b.sensor.positions)
    np.testing.assert_array_equal(a.truth.states, b.truth.states)
    assert not np.allclose(a.truth.states, c.truth.states)


def test_each_trial_starts_with_a_held_t_posture(trials) -> None:
    for t in trials:
        hold = t.sensor.time < 1.0
        # Sway x 0.25 only: below a degree in every DOF.
        assert np.max(np.abs(t.truth.states[hold])) < 1.0 * DEG, t.id
        assert t.sensor.tracked[hold].all()  # nothing lost while calibrating
    # And the default duration holds for ~1 s then moves away from it.
    assert np.max(np.abs(trials[0].truth.states[-60:])) > 30 * DEG


def test_the_right_side_does_each_exercise(trials) -> None:
    back, sit, side, step, tandem = trials
    move = slice(100, None)  # after the hold and the transition (sitting down: ~2 s)
    assert 75 < _deg(back, "r_knee")[move].max() < 105 and _deg(back, "l_knee").max() < 15
    sit_knee = _deg(sit, "r_knee")[move]
    assert sit_knee.max() > 75 and sit_knee.min() < 25  # seated, then extended
    assert _deg(sit, "l_knee")[move].min() > 70  # the left stays bent under the chair
    assert np.percentile(_angles_deg(sit, "l_hip")[330:, 0], 10) > 70  # gold: 100 Hz
    abduction = -_angles_deg(side, "r_hip")[:, 1]
    assert 22 < abduction.max() < 40 and -_angles_deg(side, "l_hip")[:, 1].max() < 5
    assert 38 < _angles_deg(step, "r_hip")[:, 0].max() < 60 and _deg(step, "r_knee").max() > 50
    # Near tandem: the right foot ahead of the left (body x forward).
    rel = kinematics.forward_kinematics(tandem.truth.skeleton, tandem.truth.states[-30:])
    rel = rel.reshape(-1, 12, 3)
    assert np.all(rel[:, 8, 0] - rel[:, 11, 0] > 0.1)


def test_true_motion_is_smooth_and_within_the_ranges_of_motion(trials) -> None:
    rom = RangeOfMotion.healthy_adult(margin_deg=0.0)
    for t in trials:
        states = t.truth.states
        assert rom.within(states, "anatomical").all(), t.id
        step = rotations.difference(states[:-1], states[1:])
        assert np.max(np.abs(step)) < 8 * DEG, t.id  # per 1/30 s: no jumps
        accel = step[1:] - step[:-1]
        assert np.max(np.abs(accel)) < 2 * DEG, t.id  # C1 motion: no kinks


def test_durations_and_rates_are_parameters() -> None:
    t = synthetic.make_trial("back-knee", 0, duration=2.5, rate=25.0, gold_rate=50.0)
    assert len(t.sensor.time) == 62 and t.sensor.rate == pytest.approx(25.0)
    assert len(t.gold.time) == 125


# --- the gold standard ------------------------------------------------------------------


def test_gold_is_the_true_motion_on_its_own_lagged_clock() -> None:
    same = synthetic.make_trial("side-hip", 3, duration=3.0, gold_rate=30.0)
    mats = rotations.joint_matrices(same.truth.states)
    for joint in JOINT_SLICES:
        np.testing.assert_allclose(same.gold.rotations[joint], mats[joint], atol=1e-12)
    np.testing.assert_allclose(same.gold.time, same.sensor.time)
    lagged = synthetic.make_trial("side-hip", 3, duration=3.0, gold_rate=30.0, gold_lag=0.25)
    np.testing.assert_allclose(lagged.gold.time, same.gold.time + 0.25)
    assert lagged.truth.gold_lag == 0.25
    np.testing.assert_allclose(lagged.gold.rotations["r_hip"], same.gold.rotations["r_hip"])
    # 100 Hz gold sampled at the sensor's instants (every 10/3 samples: the common 10 Hz).
    fine = synthetic.make_trial("side-hip", 3, duration=3.0)
    np.testing.assert_allclose(
        fine.gold.rotations["r_hip"][::10], same.gold.rotations["r_hip"][::3], atol=1e-12
    )


def test_gold_angles_follow_the_conventions(trials) -> None:
    back, _, side, *_ = trials
    # Knee flexion positive (foot backward), equal to the revolute state.
    np.testing.assert_allclose(
        back.gold.angles["r_knee"][::10, 0][:30],
        back.truth.states[:, JOINT_SLICES["r_knee"].start][::3][:30],
        atol=1e-9,
    )
    # Side hip: abduction reads negative in the "abduction" column (adduction positive).
    assert _angles_deg(side, "r_hip")[:, 1].min() < -20


def test_true_states_helper() -> None:
    t = synthetic.make_trial("tandem", 1, duration=2.0)
    assert synthetic.true_states(t) is t.truth.states
    from dataclasses import replace

    with pytest.raises(SyntheticError, match="not synthetic"):
        synthetic.true_states(replace(t, truth=None))


# --- what the sensor reports -------------------------------------------------------------


def _true_calibration(trial):
    from jointbench.models.calibration import Calibration

    return Calibration(
        skeleton=trial.truth.skeleton,
        theta0=trial.truth.states[0],
        body_R_sensor=trial.truth.sensor_R_body.T,
    )


def test_noiseless_positions_are_the_forward_kinematics() -> None:
    t = synthetic.make_trial("step", 4, duration=4.0, noise_scale=0.0, artefacts=QUIET)
    obs = to_observations(t.sensor, _true_calibration(t))
    fk = kinematics.forward_kinematics(t.truth.skeleton, t.truth.states).reshape(-1, 12, 3)
    np.testing.assert_allclose(obs.points, fk, atol=1e-12)
    # The planted left foot stays still in the camera frame; the subject is ~2.5 m away.
    foot = t.sensor.positions[:, NITE.index("LEFT_FOOT")]
    np.testing.assert_allclose(foot, np.broadcast_to(foot[0], foot.shape), atol=1e-12)
    assert 2.3 < t.sensor.positions[0, NITE.index("TORSO"), 2] < 2.7


def test_position_noise_has_the_noise_models_covariance() -> None:
    # 30 s static: 900 frames. The hand's lateral SD must be the paper's ~150 mm.
    model = synthetic.default_noise_model()
    t = synthetic.make_trial("static", 5, duration=30.0, sway=0.0, artefacts=QUIET)
    obs = to_observations(t.sensor, _true_calibration(t))
    fk = kinematics.forward_kinematics(t.truth.skeleton, t.truth.states).reshape(-1, 12, 3)
    resid = (obs.points - fk).reshape(-1, 36)
    sd = resid.std(axis=0)
    # Relative SE of an SD from n = 900 normal draws is 1/sqrt(2n) = 2.4 %: 4 SE = 10 %.
    np.testing.assert_allclose(sd, model.obs_sd, rtol=0.10)
    hand_lateral = 3 * 2 + 2  # r_hand, body z (the camera's x)
    assert 0.13 < sd[hand_lateral] < 0.17
    corr = np.corrcoef(resid.T)
    # r_shoulder-r_elbow x-x: 0.5 by construction; SE of r ~ (1 - 0.25)/30 = 0.025.
    assert abs(corr[0, 3] - 0.5) < 0.1
    assert abs(corr[0, 1] - 0.3) < 0.1  # within a point, x-y


def test_default_noise_model_is_the_papers_sds_and_mirror_symmetric() -> None:
    from jointbench.evaluation.training.noise_model import observation_mirror

    model = synthetic.default_noise_model()
    np.testing.assert_allclose(model.obs_sd, NoiseModel.paper().obs_sd)
    m = observation_mirror()
    np.testing.assert_allclose(m @ model.obs_cov @ m.T, model.obs_cov, atol=1e-15)
    assert np.linalg.eigvalsh(model.obs_cov).min() > 0
    off = model.obs_cov / np.outer(model.obs_sd, model.obs_sd) - np.eye(36)
    assert np.abs(off).max() >= 0.5  # correlated, not diagonal


def test_lost_joints_are_nan_and_untracked() -> None:
    art = SensorArtefacts(lost_rate_per_min=30.0)
    t = synthetic.make_trial("back-knee", 6, duration=10.0, artefacts=art)
    lost = ~t.sensor.tracked
    assert 0.02 < lost.mean() < 0.5
    assert np.isnan(t.sensor.positions[lost]).all()
    assert np.isfinite(t.sensor.positions[~lost]).all()
    hands = [NITE.index("LEFT_HAND"), NITE.index("RIGHT_HAND")]
    assert lost[:, hands].mean() > lost[:, NITE.index("TORSO")].mean()


def _orientation_errors(trial):
    """Per segment joint: the sensor's orientation against the truth, in segment axes."""
    c = trial.truth.sensor_R_body
    seg = kinematics.segment_rotations(trial.truth.skeleton, trial.truth.states)
    out = {}
    for s, joint in NITE.segment_joints.items():
        o = trial.sensor.orientations[:, NITE.index(joint)]
        body = c.T @ o @ synthetic.NOMINAL_SENSOR_R_BODY  # back to the model's segment frame
        out[s] = rotations.log(np.swapaxes(seg[:, SEGMENT_NAMES.index(s)], 1, 2) @ body)
    return out


def test_clean_orientations_are_the_segment_rotations() -> None:
    t = synthetic.make_trial("side-hip", 8, duration=3.0, artefacts=QUIET, yaw_sd_deg=0.0)
    for s, err in _orientation_errors(t).items():
        assert np.max(np.abs(err)) < 1e-9, s
    # Square T-posture: NITE reports the identity; hands and feet have no orientation.
    np.testing.assert_allclose(t.sensor.orientations[0, NITE.index("TORSO")], np.eye(3), atol=0.02)
    assert np.isnan(t.sensor.orientations[:, NITE.index("RIGHT_FOOT")]).all()


def test_flips_are_180_degrees_about_the_long_axis() -> None:
    art = SensorArtefacts(
        lost_rate_per_min=0.0, orientation_sd_deg=0.0, axial_walk_deg=0.0, flip_rate_per_min=20.0
    )
    t = synthetic.make_trial("back-knee", 9, duration=10.0, artefacts=art)
    flipped = 0
    for s, err in _orientation_errors(t).items():
        angle = np.linalg.norm(err, axis=1)
        if s == "trunk":
            assert angle.max() < 1e-9
            continue
        is_flip = angle > 1.0
        np.testing.assert_allclose(angle[is_flip], np.pi, atol=1e-6)
        axis = err[is_flip] / np.pi
        np.testing.assert_allclose(np.abs(axis @ BONE_DIRECTIONS[s]), 1.0, atol=1e-6)
        assert angle[~is_flip].max() < 1e-9
        assert not is_flip[t.sensor.time < 1.0].any()  # not while calibrating
        flipped += is_flip.sum()
    assert flipped > 30


def test_axial_rotation_drifts_only_while_a_limb_is_straight() -> None:
    art = SensorArtefacts(
        lost_rate_per_min=0.0, orientation_sd_deg=0.0, axial_walk_deg=3.0, flip_rate_per_min=0.0
    )
    t = synthetic.make_trial("back-knee", 10, duration=10.0, artefacts=art)
    err = _orientation_errors(t)
    r_knee = np.rad2deg(t.truth.states[:, JOINT_SLICES["r_knee"].start])
    # Straight left leg: the error is purely axial and wanders far.
    axial = err["l_thigh"] @ BONE_DIRECTIONS["l_thigh"]
    np.testing.assert_allclose(np.linalg.norm(err["l_thigh"], axis=1), np.abs(axial), atol=1e-9)
    assert np.ptp(axial) > 10 * DEG
    # Bent right knee (well past the 20 deg threshold for 10 frames): back to the truth.
    bent = np.convolve(r_knee > 40, np.ones(10), "same") >= 10
    assert bent.sum() > 20
    assert np.max(np.linalg.norm(err["r_shank"][bent], axis=1)) < 0.5 * DEG


def test_calibration_finds_the_body_frame_in_the_t_posture_hold() -> None:
    from jointbench.models.calibration import calibrate_stream

    t = synthetic.make_trial("step", 12, duration=3.0)
    cal = calibrate_stream(t.sensor, n_static=30, theta0="null")
    err = rotations.rotation_angle(cal.body_R_sensor @ t.truth.sensor_R_body)
    assert err < 2 * DEG  # 30 noisy frames of Table 1's noise


# --- errors -------------------------------------------------------------------------------


def test_bad_parameters_raise_clear_errors() -> None:
    with pytest.raises(SyntheticError, match="unknown exercise 'jump'; known: back-knee"):
        synthetic.make_trial("jump", 0)
    with pytest.raises(SyntheticError, match="duration must be positive"):
        synthetic.make_trial("step", 0, duration=0.0)
    with pytest.raises(SyntheticError, match=r"hold must be in \[0, duration"):
        synthetic.make_trial("step", 0, duration=1.0, hold=2.0)
    with pytest.raises(SyntheticError, match="noise_scale"):
        synthetic.make_trial("step", 0, duration=2.0, noise_scale=-1.0)
    with pytest.raises(SyntheticError, match="lost_duration_s"):
        synthetic.make_trial(
            "step", 0, duration=2.0, artefacts=SensorArtefacts(lost_duration_s=(1, 0))
        )
    with pytest.raises(SyntheticError, match="repetitions"):
        synthetic.make_trials(repetitions=0)
    assert issubclass(SyntheticError, ValueError) and not issubclass(SyntheticError, RecordingError)


def test_random_walk_has_the_requested_steps() -> None:
    sd = NoiseModel.paper().step_sd
    walk = synthetic.random_walk(4000, sd, np.random.default_rng(0))
    steps = rotations.difference(walk[:-1], walk[1:])
    # RMS of 3999 normal steps: relative SE 1/sqrt(2 n) = 1.1 %; 4 SE.
    np.testing.assert_allclose(np.sqrt(np.mean(steps**2, axis=0)), sd, rtol=0.045)
