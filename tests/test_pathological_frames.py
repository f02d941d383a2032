"""Pathological frames: every registered estimator keeps running and recovers.

Recordings are built as in ``jointbench.testing.recordings`` (noiseless smooth motion, exact
model points and segment rotations) with one fault each:

- every joint missing for 3 s (90 frames at 30 Hz);
- the right knee point thrown 2 m sideways for 5 frames;
- limbs exactly straight: the T-posture (the null state) held for 1 s, then a smooth
  ramp into the motion;

and one real UI-PRMD repetition (m05 s01 e01, sit to stand) with every joint blanked for 1 s.

"Keeps running": no exception, a state for every frame, finite wherever the
estimate is valid (NaN only where it says invalid), the same diagnostics keys every
frame, and frames without any joint flagged partial (or invalid).

"Recovers": the median error over frames ``end + SETTLE`` to ``end + SETTLE + WINDOW``
after the fault ends is at most the same estimator's median error over those frames of
the fault-free run plus ``2 * recovery_tolerance`` (each estimator's own declared bound
on noiseless motion). ``SETTLE`` is 10 frames (1/3 s): the slowest return measured, the
UKF's after the 2 m jump, takes 4 frames to come back within twice its pre-fault error
(1 frame after the 3 s gap); the other deterministic estimators are exact on the first
good frame. Measured with ``python tests/test_pathological_frames.py`` (median error in
degrees after the fault, in brackets the fault-free run's; seed 0, PF 128 particles):

===========  ============  ============  ============  ==================
estimator    3 s gap       2 m jump      null posture  UI-PRMD blank (*)
===========  ============  ============  ============  ==================
dls-ik       0.00 (0.00)   0.00 (0.00)   0.00 (0.00)   0.00 (0.00)
geometric    0.00 (0.00)   0.00 (0.00)   0.00 (0.00)   0.00 (0.00)
passthrough  0.00 (0.00)   0.00 (0.00)   0.00 (0.00)   0.00 (0.00)
ukf          1.29 (2.57)   2.93 (2.87)   2.54 (2.53)   3.56 (0.00)
pf           8.60 (12.57)  11.44 (16.28) 20.11 (11.55) 21.39 (21.17)
===========  ============  ============  ============  ==================

(*) difference to the unblanked run of the same seed; in brackets, between two unblanked
runs of seeds 0 and 1. The PF at 128 particles is that noisy on this motion without any
fault (seeds 0-5 after a 3 s gap: 8.6-20.8 deg against 10.5-13.8 fault-free), hence its
wide allowance (2 x 11.5 deg); the others' allowances are 2 x 3 deg (UKF), 2 x 0.5 deg
(dls-ik) and 2e-6 rad (geometric, passthrough).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import Observations, Trajectory, run
from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.skeleton import N_DOF, N_POINTS, POINTS
from jointbench.testing import RATE_HZ, noiseless_recording, smooth_motion, with_missing

UIPRMD_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "ui-prmd"
N_FRAMES = 150
GAP = slice(20, 110)  # 3 s without any joint
JUMP = slice(20, 25)  # 5 frames with the right knee 2 m off
JUMP_FRAMES = 70
NULL_HOLD, NULL_RAMP, NULL_FRAMES = 30, 20, 100
SETTLE, WINDOW = 10, 30
SEED = 0


def build(name: str):
    fields = registry.allowed_params(registry.get(name))
    return registry.build(name, {"particles": 128} if "particles" in fields else {})


def run_on(name: str, obs: Observations, calibration) -> Trajectory:
    return run(build(name), obs, calibration, NoiseModel.paper(), np.random.default_rng(SEED))


def error(states: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame RMS over the 19 DOF of the manifold difference, radians, shape (T,)."""
    return np.sqrt(np.mean(rotations.difference(truth, states) ** 2, axis=1))


def assert_kept_running(traj: Trajectory, n_frames: int, blank: slice | None = None) -> None:
    assert len(traj) == n_frames and traj.states.shape == (n_frames, N_DOF)
    valid = traj.valid
    assert np.isfinite(traj.states[valid]).all(), "a valid estimate is not finite"
    assert np.isnan(traj.states[~valid]).all(), "an invalid estimate is not NaN"
    for key, values in traj.diagnostics.items():
        assert values.shape == (n_frames,), key
    if blank is not None:
        # Frames without any joint: the estimate says so (partial, or invalid).
        assert np.all(traj.partial[blank] | ~valid[blank])
    # Every frame outside the fault has data: it must give a valid, finite estimate.
    outside = np.ones(n_frames, bool)
    if blank is not None:
        outside[blank] = False
    assert valid[outside].all()


def recovered(
    name: str, faulty: np.ndarray, clean: np.ndarray, end: int
) -> tuple[float, float, float]:
    """(median error after the fault, the fault-free run's, allowed), radians."""
    window = slice(end + SETTLE, end + SETTLE + WINDOW)
    after = float(np.median(faulty[window]))
    reference = float(np.median(clean[window]))
    return after, reference, reference + 2.0 * registry.get(name).recovery_tolerance


# --- recordings ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording():
    return noiseless_recording(N_FRAMES)


def jumped(obs: Observations, frames: slice, point: str = "r_knee") -> Observations:
    """``obs`` with one point thrown 2 m along the body's x axis in ``frames``."""
    points = obs.points.copy()
    points[frames, POINTS.index(point), 0] += 2.0
    return Observations(obs.time, points, obs.tracked.copy(), obs.segment_rotations)


def null_posture_recording(calibration):
    """The T-posture (every limb exactly straight) held, then ramped into the motion.

    Scaling every attitude vector by a smooth weight from 0 to 1 keeps each joint on
    the geodesic from the identity, so the ramp is smooth motion too.
    """
    k = np.arange(NULL_FRAMES)
    w = np.clip((k - NULL_HOLD) / NULL_RAMP, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * w)
    truth = smooth_motion(NULL_FRAMES) * w[:, None]
    skeleton = calibration.skeleton
    obs = Observations(
        time=k / RATE_HZ,
        points=forward_kinematics(skeleton, truth).reshape(NULL_FRAMES, N_POINTS, 3),
        tracked=np.ones((NULL_FRAMES, N_POINTS), bool),
        segment_rotations=segment_rotations(skeleton, truth),
    )
    return obs, dataclasses.replace(calibration, theta0=np.zeros(N_DOF)), truth


@pytest.fixture(scope="module")
def clean_runs(recording):
    """Each estimator on the fault-free recording (the reference of every check)."""
    obs, cal, truth = recording
    return {name: error(run_on(name, obs, cal).states, truth) for name in registry.names()}


NAMES = registry.names()


@pytest.mark.parametrize("name", NAMES)
def test_all_joints_missing_for_three_seconds(name, recording, clean_runs):
    obs, cal, truth = recording
    traj = run_on(name, with_missing(obs, GAP, None), cal)
    assert_kept_running(traj, N_FRAMES, blank=GAP)
    e = error(traj.states, truth)
    after, reference, allowed = recovered(name, e, clean_runs[name], GAP.stop)
    MEASURED[("gap", name)] = (after, reference)
    assert after <= allowed, np.rad2deg([after, reference, allowed])


@pytest.mark.parametrize("name", NAMES)
def test_a_joint_jumping_two_metres(name, recording, clean_runs):
    obs, cal, truth = recording
    short = Observations(
        obs.time[:JUMP_FRAMES],
        obs.points[:JUMP_FRAMES],
        obs.tracked[:JUMP_FRAMES],
        obs.segment_rotations[:JUMP_FRAMES],
    )
    traj = run_on(name, jumped(short, JUMP), cal)
    assert_kept_running(traj, JUMP_FRAMES)
    e = error(traj.states, truth[:JUMP_FRAMES])
    after, reference, allowed = recovered(name, e, clean_runs[name], JUMP.stop)
    MEASURED[("jump", name)] = (after, reference)
    assert after <= allowed, np.rad2deg([after, reference, allowed])


@pytest.mark.parametrize("name", NAMES)
def test_limbs_exactly_straight(name, recording, clean_runs):
    _, cal, _ = recording
    obs, null_cal, truth = null_posture_recording(cal)
    traj = run_on(name, obs, null_cal)
    assert_kept_running(traj, NULL_FRAMES)
    e = error(traj.states, truth)
    tolerance = 2.0 * registry.get(name).recovery_tolerance
    # Holding the null state: no worse than on ordinary motion.
    hold = float(np.median(e[5:NULL_HOLD]))
    reference = float(np.median(clean_runs[name][5:NULL_HOLD]))
    assert hold <= reference + tolerance, np.rad2deg([hold, reference])
    # Leaving it: the motion is the fault-free one from the end of the ramp on.
    after, reference, allowed = recovered(name, e, clean_runs[name], NULL_HOLD + NULL_RAMP)
    MEASURED[("null", name)] = (after, reference)
    assert after <= allowed, np.rad2deg([after, reference, allowed])


# --- a real repetition with frames blanked ------------------------------------------------

UIPRMD_BLANK = slice(15, 45)  # 1 s of the 80 frames (2.7 s) of m05 s01 e01
UIPRMD_WINDOW = 20


@pytest.fixture(scope="module")
def uiprmd_observations():
    if not (UIPRMD_ROOT / "Segmented Movements").is_dir():
        pytest.skip(f"the UI-PRMD sample is not at {UIPRMD_ROOT}")
    from jointbench.evaluation.data.readers.uiprmd import read_uiprmd_trial
    from jointbench.models.calibration import calibrate_stream, to_observations

    sensor = read_uiprmd_trial(UIPRMD_ROOT, 5, 1, 1).sensor
    assert len(sensor.time) >= UIPRMD_BLANK.stop + SETTLE + UIPRMD_WINDOW
    calibration = calibrate_stream(sensor)
    clean = to_observations(sensor, calibration)
    blank = dataclasses.replace(
        sensor,
        positions=sensor.positions.copy(),
        tracked=sensor.tracked.copy(),
        orientations=sensor.orientations.copy(),
    )
    blank.positions[UIPRMD_BLANK] = np.nan
    blank.tracked[UIPRMD_BLANK] = False
    blank.orientations[UIPRMD_BLANK] = np.nan
    return clean, to_observations(blank, calibration), calibration


@pytest.mark.parametrize("name", NAMES)
def test_real_repetition_with_frames_blanked(name, uiprmd_observations):
    """Against the same estimator, same seed, on the unblanked repetition: after the
    blank its states come back to that run's (no gold standard needed). A stochastic
    filter's runs differ by its spread even without a fault, so the reference is the
    difference between two fault-free runs of different seeds (zero for deterministic
    estimators)."""
    clean_obs, blank_obs, cal = uiprmd_observations
    n = len(clean_obs.time)
    clean = run_on(name, clean_obs, cal)
    other_seed = run(build(name), clean_obs, cal, NoiseModel.paper(), np.random.default_rng(1))
    traj = run_on(name, blank_obs, cal)
    assert_kept_running(traj, n, blank=UIPRMD_BLANK)
    assert clean.valid.all()
    window = slice(UIPRMD_BLANK.stop + SETTLE, UIPRMD_BLANK.stop + SETTLE + UIPRMD_WINDOW)
    after = float(np.median(error(traj.states, clean.states)[window]))
    reference = float(np.median(error(other_seed.states, clean.states)[window]))
    MEASURED[("uiprmd", name)] = (after, reference)
    allowed = reference + 2.0 * registry.get(name).recovery_tolerance
    assert after <= allowed, np.rad2deg([after, reference, allowed])


#: (check, estimator) -> (median error after the fault, the fault-free run's), radians;
#: filled by the tests, printed by ``python tests/test_pathological_frames.py``.
MEASURED: dict[tuple[str, str], tuple[float, float]] = {}


if __name__ == "__main__":  # the measurement behind the bounds
    import sys

    code = pytest.main([__file__, "-q", "-p", "no:cacheprovider"])
    measured = sys.modules["test_pathological_frames"].MEASURED  # pytest's import of it
    for (check, name), (after, reference) in sorted(measured.items()):
        print(
            f"{check:7s} {name:12s} after {np.rad2deg(after):7.3f} deg "
            f"(fault-free {np.rad2deg(reference):7.3f} deg)"
        )
    sys.exit(code)
