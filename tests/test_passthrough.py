"""The sensor passthrough: exact orientations, flip correction, missing data, layouts."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import passthrough, registry
from jointbench.estimators.base import Estimate, Observations, run
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.passthrough import SensorPassthrough
from jointbench.models import rotations
from jointbench.models.calibration import Calibration, calibrate_stream, to_observations
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.skeleton import (
    BONE_DIRECTIONS,
    JOINT_SLICES,
    MODEL_POINTS,
    N_DOF,
    N_POINTS,
    SEGMENT_NAMES,
    Skeleton,
)
from jointbench.types.recordings import SensorStream
from jointbench.types.sensors import KINECT_V2, NITE, SensorLayout

SKELETON = Skeleton.default()
R_THIGH = SEGMENT_NAMES.index("r_thigh")
L_FOREARM = SEGMENT_NAMES.index("l_forearm")


def motion(n: int) -> np.ndarray:
    """Smooth motion (n, 19), starting at the T-posture with slightly bent limbs."""
    t = np.arange(n) / 30.0
    c = 1 - np.cos(2 * np.pi * t / 2.0)
    theta = np.zeros((n, N_DOF))
    theta[:, JOINT_SLICES["trunk"]] = np.stack([0.03 * c, 0.1 * c, -0.02 * c], -1)
    for side, sign in (("r", 1.0), ("l", -1.0)):
        theta[:, JOINT_SLICES[f"{side}_shoulder"]] = np.stack(
            [sign * 0.5 * c, 0.2 * c, sign * (0.1 + 0.3 * c)], -1
        )
        theta[:, JOINT_SLICES[f"{side}_elbow"]] = (0.2 + 0.5 * c)[:, None]
        theta[:, JOINT_SLICES[f"{side}_hip"]] = np.stack([sign * 0.05 * c, 0.1 * c, 0.4 * c], -1)
        theta[:, JOINT_SLICES[f"{side}_knee"]] = (0.1 + 0.6 * c)[:, None]
    return theta


def observations(theta: np.ndarray) -> Observations:
    n = len(theta)
    return Observations(
        time=np.arange(n) / 30.0,
        points=forward_kinematics(SKELETON, theta).reshape(n, N_POINTS, 3),
        tracked=np.ones((n, N_POINTS), bool),
        segment_rotations=segment_rotations(SKELETON, theta),
    )


def calibration(theta0: np.ndarray) -> Calibration:
    return Calibration(
        skeleton=SKELETON,
        theta0=theta0,
        body_R_sensor=np.eye(3),
        segment_alignment=np.broadcast_to(np.eye(3), (9, 3, 3)).copy(),
    )


def run_passthrough(obs: Observations, theta0: np.ndarray, **params):
    est = registry.build("passthrough", params)
    return run(est, obs, calibration(theta0), NoiseModel.paper(), np.random.default_rng(0))


def half_turn(segment: int) -> np.ndarray:
    return rotations.axis_angle(BONE_DIRECTIONS[SEGMENT_NAMES[segment]], np.array(np.pi))


def with_flips(obs: Observations, segment: int, frames: slice) -> Observations:
    """The sensor's segment turned by 180 deg about its long axis in ``frames``."""
    rots = obs.segment_rotations.copy()
    rots[frames, segment] = rots[frames, segment] @ half_turn(segment)
    return Observations(obs.time, obs.points, obs.tracked, rots)


def test_exact_orientations_give_the_exact_state() -> None:
    truth = motion(40)
    traj = run_passthrough(observations(truth), truth[0])
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)
    assert traj.valid.all() and not traj.partial.any()
    assert traj.diagnostics["flips"].sum() == 0


def test_a_simulated_flip_is_undone_until_it_flips_back() -> None:
    truth = motion(40)
    flipped = with_flips(
        with_flips(observations(truth), R_THIGH, slice(10, 25)), L_FOREARM, slice(30, None)
    )
    traj = run_passthrough(flipped, truth[0])
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)
    np.testing.assert_array_equal(np.flatnonzero(traj.diagnostics["flips"]), [10, 25, 30])
    assert traj.diagnostics["flipped_segments"][[9, 10, 24, 25, 30, 39]].tolist() == [
        0,
        1,
        1,
        0,
        1,
        1,
    ]


def test_without_correction_the_flip_stays() -> None:
    truth = motion(40)
    flipped = with_flips(observations(truth), R_THIGH, slice(10, 25))
    traj = run_passthrough(flipped, truth[0], correct_flips=False)
    err = rotations.difference(truth, traj.states)
    hip = JOINT_SLICES["r_hip"]
    # The flip turns the hip by 180 deg about the thigh and the knee's axis with it.
    assert np.linalg.norm(err[10:25, hip], axis=1).min() == pytest.approx(np.pi, abs=1e-6)
    np.testing.assert_allclose(err[:10], 0.0, atol=1e-9)
    np.testing.assert_allclose(err[25:], 0.0, atol=1e-9)
    assert traj.diagnostics["flips"].sum() == 0


def test_a_flip_present_from_the_first_frame_is_undone() -> None:
    """The reference before the first frame is the model's posture at θ0."""
    truth = motion(10)
    traj = run_passthrough(with_flips(observations(truth), R_THIGH, slice(None)), truth[0])
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)
    assert traj.diagnostics["flips"][0] == 1


def test_a_fast_genuine_rotation_is_not_taken_for_a_flip() -> None:
    truth = motion(3)
    truth[1:, JOINT_SLICES["r_hip"]] = rotations.log(
        rotations.from_anatomical(np.deg2rad([0.0, 0.0, 60.0]), "right")
    )  # 60 deg of axial rotation in one frame: below the 90 deg threshold
    traj = run_passthrough(observations(truth), truth[0])
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)
    assert traj.diagnostics["flips"].sum() == 0


def test_a_jump_of_the_long_axis_is_not_taken_for_a_flip() -> None:
    """Kinect's knee failures swing the shank itself by ~170 deg: no half-turn undoes that."""
    truth = motion(3)
    truth[1, JOINT_SLICES["r_knee"]] += np.deg2rad(170.0)
    traj = run_passthrough(observations(truth), truth[0])
    assert traj.diagnostics["flips"].sum() == 0
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)


def test_missing_orientations_hold_and_never_seen_is_invalid() -> None:
    truth = motion(20)
    obs = observations(truth)
    rots = obs.segment_rotations.copy()
    r_shank = SEGMENT_NAMES.index("r_shank")
    rots[:3, L_FOREARM] = np.nan  # never seen before frame 3
    rots[8:10, r_shank] = np.nan  # lost for a while
    rots[10, r_shank] = 0.0  # finite but no rotation: missing too
    rots[11, r_shank] = -rots[11, r_shank]  # a reflection: missing too
    traj = run_passthrough(Observations(obs.time, obs.points, obs.tracked, rots), truth[0])
    assert not traj.valid[:3].any() and np.isnan(traj.states[:3]).all()
    assert traj.partial[:3].all()
    assert traj.valid[3:].all()
    knee = JOINT_SLICES["r_knee"]
    np.testing.assert_array_equal(traj.states[8:12, knee], np.repeat(traj.states[7:8, knee], 4, 0))
    assert traj.partial[8:12].all() and not traj.partial[12:].any()
    others = np.setdiff1d(np.arange(N_DOF), np.arange(N_DOF)[knee])
    err = rotations.difference(truth[3:], traj.states[3:])
    np.testing.assert_allclose(err[:, others], 0.0, atol=1e-9)
    assert (traj.diagnostics["missing_segments"][8:12] == 1).all()


def test_untracked_points_mark_the_estimate_partial() -> None:
    truth = motion(6)
    obs = observations(truth)
    tracked = obs.tracked.copy()
    tracked[2, 4] = False
    traj = run_passthrough(
        Observations(obs.time, obs.points, tracked, obs.segment_rotations), truth[0]
    )
    assert traj.partial.tolist() == [False, False, True, False, False, False]
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-9)


def sensor_stream(
    theta: np.ndarray, layout: SensorLayout, sensor_r_body, conventions
) -> SensorStream:
    """A stream of ``layout``: global orientations ``sensor_R_body @ R_model @ convention``."""
    n, j = len(theta), len(layout.joints)
    body = np.concatenate(
        [np.zeros((n, 1, 3)), forward_kinematics(SKELETON, theta).reshape(n, N_POINTS, 3)], 1
    )
    positions = np.full((n, j, 3), np.nan)
    orientations = np.full((n, j, 3, 3), np.nan)
    for i, point in enumerate(MODEL_POINTS):
        positions[:, layout.index(layout.model_points[point])] = body[:, i] @ sensor_r_body.T + 1.0
    model = segment_rotations(SKELETON, theta)
    for s, segment in enumerate(SEGMENT_NAMES):
        orientations[:, layout.index(layout.segment_joints[segment])] = (
            sensor_r_body @ model[:, s] @ conventions[s]
        )
    return SensorStream(
        np.arange(n) / 30.0, positions, np.isfinite(positions[..., 0]), orientations, layout
    )


@pytest.mark.parametrize("layout", [NITE, KINECT_V2], ids=lambda lay: lay.name)
def test_through_calibration_any_sensor_convention_gives_the_state(layout: SensorLayout) -> None:
    """Calibration aligns the sensor's own segment axes; the passthrough then reads the state."""
    truth = motion(30)
    sensor_r_body = rotations.exp(np.array([0.05, 3.0, 0.1]))
    conventions = rotations.exp(np.random.default_rng(4).normal(0.0, 1.5, (9, 3)))
    stream = sensor_stream(truth, layout, sensor_r_body, conventions)
    cal = calibrate_stream(stream, n_static=1, prior_sd=np.inf)
    obs = to_observations(stream, cal)
    traj = run(
        registry.build("passthrough"), obs, cal, NoiseModel.paper(), np.random.default_rng(0)
    )
    np.testing.assert_allclose(rotations.difference(truth, traj.states), 0.0, atol=1e-6)


def test_flip_threshold_is_checked() -> None:
    for bad in (0.0, 180.0, -5.0):
        with pytest.raises(ValueError, match="flip_threshold_deg"):
            registry.build("passthrough", {"flip_threshold_deg": bad})


@pytest.mark.parametrize("correct_flips", [True, False])
def test_compiled_step_equals_the_reference_step_frame_by_frame(correct_flips: bool) -> None:
    """Flips, sensor noise (float32, 1e-4 off orthonormal), missing and invalid matrices."""
    from jointbench.estimators.base import Frame
    from jointbench.estimators.passthrough import SensorPassthrough

    rng = np.random.default_rng(3)
    truth = motion(80) + rng.normal(0.0, 0.05, (80, N_DOF))
    obs = with_flips(observations(truth), R_THIGH, slice(10, 30))
    obs = with_flips(obs, L_FOREARM, slice(25, 60))
    rots = obs.segment_rotations.copy()
    rots[40:50, 3] += rng.normal(0.0, 3e-5, (10, 3, 3))  # within the tolerance
    rots = rots.astype(np.float32).astype(float)
    rots[5:8, 2] = np.nan  # missing: the joints hold
    rots[12, 4] *= 2.0  # not a rotation: missing too
    rots[15, 6] = -rots[15, 6]  # a reflection: missing too
    rots[0:3, 0] = np.nan  # the trunk never seen yet: not valid
    tracked = obs.tracked.copy()
    tracked[20, 5] = False
    compiled = SensorPassthrough(correct_flips=correct_flips)
    reference = SensorPassthrough(correct_flips=correct_flips)
    for est in (compiled, reference):
        est.reset(SKELETON, calibration(truth[0]), NoiseModel.paper(), np.random.default_rng(0))
    flips = 0
    for t in range(len(truth)):
        frame = Frame(
            time=float(obs.time[t]),
            points=obs.points[t],
            tracked=tracked[t],
            segment_rotations=rots[t],
        )
        a, b = compiled.step(frame), reference_step(reference, frame)
        assert (a.valid, a.partial, a.diagnostics) == (b.valid, b.partial, b.diagnostics), t
        # Uncorrected, a flipped thigh (forearm) makes the knee's (elbow's) relative
        # rotation a half-turn about an axis perpendicular to the joint's: its twist is
        # atan2(~0, ~0), pure rounding in both implementations. Not compared there.
        compare = np.ones(N_DOF, bool)
        if not correct_flips:
            compare[JOINT_SLICES["r_knee"]] = not 10 <= t < 30
            compare[JOINT_SLICES["l_elbow"]] = not 25 <= t < 60
        np.testing.assert_allclose(a.state[compare], b.state[compare], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(compiled.flipped_, reference.flipped_)
        np.testing.assert_allclose(compiled.previous_, reference.previous_, atol=1e-12)
        flips += a.diagnostics["flips"]
    assert flips == (4 if correct_flips else 0)  # both flips on and off


# --- the numpy reference of the compiled step (test-only, moved out of the package) ---


def reference_step(self: SensorPassthrough, frame) -> Estimate:
    """The numpy/scipy step that ``SensorPassthrough.step`` compiles (tested equal to it)."""
    n_seg = len(SEGMENT_NAMES)
    if frame.segment_rotations is None:
        rots = np.full((n_seg, 3, 3), np.nan)
    else:
        rots = np.array(frame.segment_rotations, dtype=float).reshape(n_seg, 3, 3)
    present = _is_rotation(rots)
    rots[self.flipped_ & present] = (
        rots[self.flipped_ & present] @ passthrough.HALF_TURNS[self.flipped_ & present]
    )
    flips = 0
    if self.correct_flips:
        flips = _correct_flips(self, rots, present)
    self.previous_[present] = rots[present]

    computed = 0
    for k, (joint, parent, child) in enumerate(passthrough.JOINT_SEGMENTS):
        c = passthrough.SEGMENT_INDEX[child]
        p = None if parent is None else passthrough.SEGMENT_INDEX[parent]
        if not present[c] or (p is not None and not present[p]):
            continue
        relative = rots[c] if p is None else rots[p].T @ rots[c]
        s = JOINT_SLICES[joint]
        if s.stop - s.start == 3:
            self.state_[s] = rotations.log(relative)
        else:
            self.state_[s] = rotations.revolute_angle(joint, relative)
        self.seen_[k] = True
        computed += 1
    return self.estimate_from(
        frame,
        flips,
        computed,
        int(present.sum()),
        int(self.flipped_.sum()),
        bool(self.seen_.all()),
    )


def _correct_flips(self: SensorPassthrough, rots: np.ndarray, present: np.ndarray) -> int:
    """Toggle the half-turn of limb segments that jumped by one; returns how many."""
    idx = passthrough.LIMB_INDEX[present[passthrough.LIMB_INDEX]]
    if len(idx) == 0:
        return 0
    prev_t = np.swapaxes(self.previous_[idx], -1, -2)
    jump = rotations.rotation_angle(prev_t @ rots[idx])
    turned = rots[idx] @ passthrough.HALF_TURNS[idx]
    jump_turned = rotations.rotation_angle(prev_t @ turned)
    toggle = (jump > self.threshold_) & (jump_turned < np.pi - self.threshold_)
    hit = idx[toggle]
    rots[hit] = turned[toggle]
    self.flipped_[hit] = ~self.flipped_[hit]
    return int(toggle.sum())


def _is_rotation(matrices: np.ndarray) -> np.ndarray:
    """Which of (..., 3, 3) are finite rotation matrices, to within sensor rounding."""
    finite = np.all(np.isfinite(matrices), axis=(-2, -1))
    safe = np.where(finite[..., None, None], matrices, np.eye(3))
    gram = np.swapaxes(safe, -1, -2) @ safe
    tolerance = passthrough.ORTHONORMAL_TOLERANCE
    orthonormal = np.all(np.abs(gram - np.eye(3)) < tolerance, axis=(-2, -1))
    return finite & orthonormal & (np.linalg.det(safe) > 0)
