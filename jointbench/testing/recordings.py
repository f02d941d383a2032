"""The conformance suite's data: a noiseless recording in model terms, and holes in it.

The recording bypasses readers and calibration on purpose: the suite checks the
estimator contract alone, on data whose true states are known exactly. Other tests
(pathological frames, the README example, benchmarks) reuse it for the same reason.
"""

from __future__ import annotations

import numpy as np

from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_POINTS, SEGMENT_NAMES, Skeleton
from jointbench.types.contract import Observations

#: Frame rate of the synthetic recording, Hz (a Kinect's).
RATE_HZ = 30.0


def smooth_motion(n_frames: int = 60) -> np.ndarray:
    """True states, shape (n_frames, 19), radians: slow, smooth motion, bent elbows and knees.

    Limbs stay bent (>= 15 deg) so that every estimator, the geometric one included,
    can see the limbs' axial rotation; speeds stay well inside Table 1's random walk.
    """
    t = np.arange(n_frames) / RATE_HZ
    s = np.sin(2 * np.pi * t / 4.0)
    c = 1.0 - np.cos(2 * np.pi * t / 4.0)
    deg = np.deg2rad
    theta = np.zeros((n_frames, N_DOF))
    theta[:, JOINT_SLICES["trunk"]] = np.stack([deg(3) * s, deg(5) * s, deg(4) * c], -1)
    for side, sign in (("r", 1.0), ("l", -1.0)):
        theta[:, JOINT_SLICES[f"{side}_shoulder"]] = np.stack(
            [deg(10) * s, sign * deg(8) * c, deg(-20) + deg(10) * s], -1
        )
        theta[:, JOINT_SLICES[f"{side}_elbow"].start] = deg(40) + deg(20) * c
        # Hip: flexion about z grows with the motion; small adduction and rotation.
        hip_angles = np.stack([deg(20) + deg(15) * c, deg(4) * s, deg(6) * s], -1)
        side_name = "right" if side == "r" else "left"
        hip = rotations.log(rotations.from_anatomical(hip_angles, side_name))
        theta[:, JOINT_SLICES[f"{side}_hip"]] = hip
        theta[:, JOINT_SLICES[f"{side}_knee"].start] = deg(25) + deg(20) * c
    return theta


def noiseless_recording(
    n_frames: int = 60, skeleton: Skeleton | None = None
) -> tuple[Observations, Calibration, np.ndarray]:
    """A noiseless recording of :func:`smooth_motion`, sampled at :data:`RATE_HZ`.

    Parameters
    ----------
    n_frames : int
        Number of frames T.
    skeleton : Skeleton, optional
        The model that makes the points; :meth:`Skeleton.default` when None.

    Returns
    -------
    observations : Observations
        Points (T, 12, 3) in metres relative to the trunk joint, body axes, all tracked;
        segment rotations (T, 9, 3, 3).
    calibration : Calibration
        Identity sensor-to-body rotation and segment alignments; ``theta0`` is the first
        true state.
    truth : numpy.ndarray
        True states, shape (T, 19), radians.
    """
    skeleton = skeleton or Skeleton.default()
    truth = smooth_motion(n_frames)
    points = forward_kinematics(skeleton, truth).reshape(n_frames, N_POINTS, 3)
    obs = Observations(
        time=np.arange(n_frames) / RATE_HZ,
        points=points,
        tracked=np.ones((n_frames, N_POINTS), bool),
        segment_rotations=segment_rotations(skeleton, truth),
    )
    calibration = Calibration(
        skeleton=skeleton,
        theta0=truth[0].copy(),
        body_R_sensor=np.eye(3),
        segment_alignment=np.broadcast_to(np.eye(3), (len(SEGMENT_NAMES), 3, 3)).copy(),
        n_static=1,
    )
    return obs, calibration, truth


def with_missing(obs: Observations, frames: slice, points: list[int] | None) -> Observations:
    """A copy of ``obs`` with ``points`` (all when None) missing in ``frames``.

    Parameters
    ----------
    obs : Observations
        The recording; not modified.
    frames : slice
        The frames to hole.
    points : list of int or None
        Point indices (``skeleton.POINTS`` order); None removes every point and the
        segment rotations too.

    Returns
    -------
    Observations
        Missing points are NaN with ``tracked`` False (never zero).
    """
    pts = obs.points.copy()
    tracked = obs.tracked.copy()
    rots = None if obs.segment_rotations is None else obs.segment_rotations.copy()
    idx = slice(None) if points is None else points
    pts[frames, idx] = np.nan
    tracked[frames, idx] = False
    if rots is not None and points is None:
        rots[frames] = np.nan
    return Observations(obs.time, pts, tracked, rots)


def state_error_rms(states: np.ndarray, truth: np.ndarray) -> float:
    """RMS over frames and DOF of the manifold difference, radians.

    Parameters
    ----------
    states, truth : numpy.ndarray
        States, shape (T, 19), radians.
    """
    return float(np.sqrt(np.mean(rotations.difference(truth, states) ** 2)))


# --- the particle-filter suites' smooth motion around a bent posture ---------------

#: The state elements of the legs (hips and knees).
LEG_DOFS = np.r_[11:19]


def smooth_states(n_frames: int, period_s: float = 6.0) -> np.ndarray:
    """A smooth θ(t) (T, 19) around a bent posture, slow against Table 1's random walk."""
    t = np.arange(n_frames) / RATE_HZ
    s = np.sin(2 * np.pi * t / period_s)
    d = np.deg2rad
    theta = np.zeros((n_frames, N_DOF))
    theta[:, JOINT_SLICES["trunk"]] = np.stack([d(2) * s, d(4) * s, d(3) * s], -1)
    for side, sign in (("r", 1.0), ("l", -1.0)):
        theta[:, JOINT_SLICES[f"{side}_shoulder"]] = np.stack(
            [d(5) * s, sign * d(30) + d(5) * s, d(-20) + d(5) * s], -1
        )
        theta[:, JOINT_SLICES[f"{side}_elbow"].start] = d(50) + d(10) * s
        theta[:, JOINT_SLICES[f"{side}_hip"]] = np.stack(
            [d(3) * s, sign * d(3) * s, d(25) + d(10) * s], -1
        )
        theta[:, JOINT_SLICES[f"{side}_knee"].start] = d(35) + d(10) * s
    return theta


def bent_recording(
    truth: np.ndarray, skeleton: Skeleton | None = None
) -> tuple[Observations, Calibration]:
    """Noiseless observations of ``truth`` and a calibration starting at its first frame."""
    skeleton = skeleton or Skeleton.default()
    n = len(truth)
    obs = Observations(
        time=np.arange(n) / RATE_HZ,
        points=forward_kinematics(skeleton, truth).reshape(n, N_POINTS, 3),
        tracked=np.ones((n, N_POINTS), bool),
    )
    cal = Calibration(skeleton=skeleton, theta0=truth[0].copy(), body_R_sensor=np.eye(3))
    return obs, cal


def rms_deg(states: np.ndarray, truth: np.ndarray, dofs=slice(None)) -> float:
    """RMS of the manifold difference over frames and ``dofs``, degrees."""
    return float(np.rad2deg(np.sqrt(np.mean(rotations.difference(truth, states)[:, dofs] ** 2))))
