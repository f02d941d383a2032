"""Synthetic trials: the paper's five exercises, seen by a NITE-era Kinect.

De Rosario et al. (2014) recorded one volunteer doing five iStoppFalls exercises with
the right-hand side, each starting in the T-posture: ``"back-knee"`` (knee flexion
standing), ``"sit-front-knee"`` (sit, then knee extensions), ``"side-hip"`` (lateral leg
elevation), ``"step"`` (step up and down) and ``"tandem"`` (near-tandem stance, right
foot ahead). :func:`make_trial` builds one such trial from a seed, with the true motion
as its gold standard; :func:`make_trials` builds a set. ``"static"`` (the T-posture held
throughout, for training ``Σy``) is also available.

The true motion
    Per exercise, a sequence of keyframe postures (joint angles in degrees: trunk lean, arm
    elevation, elbow, hip flexion / adduction / rotation, knee), with the duration and
    amplitude of every cycle drawn at random (durations x U(0.85, 1.2), amplitudes x U(0.85,
    1.1); then durations / ``speed_scale`` and amplitudes x ``amplitude_scale``, both 1 by
    default, for the sweeps of issue 15), interpolated by a monotone cubic (PCHIP: C1, no
    overshoot, so the angles stay between keyframes and inside the ranges of motion), plus a
    small band-limited postural sway (three sinusoids of 0.1-0.8 Hz per channel). Every
    trial holds the T-posture for ``hold`` seconds (sway x 0.25), moves to the exercise's
    base posture in 1-2 s (longest for sitting down), then repeats the exercise until
    ``duration``. The subject (``Skeleton.default()`` scaled by U(0.92, 1.08)) stands ~2.5 m
    in front of the camera, facing it (yaw N(0, 5 deg)); the left foot is planted: the trunk
    moves so that it stays still, as the body would.

The camera frame
    Right-handed, metres: x lateral (towards the subject's right, the camera's left), y
    up, z depth (away from the camera). ``GroundTruth.sensor_R_body`` is the subject's
    body axes in it (body x forward = camera -z when facing it squarely).

What the sensor reports (layout ``types.sensors.NITE``, ``rate`` Hz, default 30)
    * positions: the model's points (plus NECK and HEAD on the trunk) with noise drawn
      from ``noise_model.obs_cov`` (the full 36x36 ``Σy`` in body axes, rotated into the
      camera frame), the points relative to the trunk joint having exactly that
      covariance; the whole skeleton also jitters by N(0, (5 mm)^2) per axis, which the
      trunk-relative observations do not see. Default: :func:`default_noise_model`.
    * lost joints: episodes of ``lost_rate_per_min`` per joint (x3 for hands and feet,
      x0.2 for the torso) lasting U(``lost_duration_s``): NaN and ``tracked`` False;
    * orientations, NITE-style: for every joint that starts a segment, the segment's
      global rotation in the camera frame, ``sensor_R_body R_segment nominal_R^T`` (the
      identity in a square T-posture), times (in the segment's own frame) a temporally
      correlated noise rotation (SD ``orientation_sd_deg`` per axis, correlation time
      0.2 s), an axial rotation that random-walks (step SD ``axial_walk_deg`` per frame)
      while the limb's elbow or knee is straighter than ``straight_limb_deg`` (fully
      below half of it, fading in above) and relaxes back to zero (halving every frame)
      once it bends (the axial rotation of a straight limb is indeterminate, NITE 1.3
      notes), and occasional axial 180-degree flips (episodes of
      ``flip_rate_per_min`` per limb segment, U(``flip_duration_s``) long). NECK and HEAD
      carry the trunk's orientation; hands and feet have none (NaN), as in NITE.
      Lost joints and flips start only after the T-posture hold, so calibration sees
      every joint.

The gold standard
    The true motion sampled at ``gold_rate`` (default 100 Hz) on its own clock, which
    reads ``t + gold_lag`` at true time ``t`` (default lag 0): ``rotations`` of every
    joint of ``skeleton.JOINT_NAMES`` (``parentRchild``) and anatomical ``angles``
    (convention ``"jointbench"``) of hips and knees. :func:`true_states` gives the true
    state at every sensor frame.

The default ``Σy`` (:func:`default_noise_model`)
    SDs of the paper's Table 1 (``NoiseModel.paper()``, its camera axes mapped to body
    axes) with a correlation matrix ``P ⊗ A`` made mirror-symmetric (the left points
    use ``S A S``, S = diag(1, 1, -1), so that it equals its left-right mirror, as the
    paper's symmetrised model does). A, between the coordinates of one point (body x
    forward, y up, z right): corr(x, y) = 0.3 (depth errors move a point along the
    inclined viewing ray, coupling depth and height), corr(y, z) = 0.2 (in-plane errors
    of the body-part fit are blob-like), corr(x, z) = 0. P, between points: a Gaussian
    tree with correlation 0.5 between neighbours along each limb (shoulder-elbow-hand,
    hip-knee-foot: the fitted skeleton drags its neighbours along), 0.6 between the two
    hips (one pelvis estimate), 0.4 between the two shoulders, and the products of these
    along the tree elsewhere (0.25 shoulder-hand, 0 arms-legs). A tree's correlation
    matrix is positive definite for any edge correlations in (-1, 1). The paper reports
    "medium-to-high correlations ... between some coordinates" without values; these are
    plausible, not measured.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.scoring import metrics
from jointbench.models import rotations
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.skeleton import (
    BONE_DIRECTIONS,
    JOINT_NAMES,
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_POINTS,
    POINTS,
    SEGMENT_NAMES,
    Skeleton,
)
from jointbench.types.errors import SyntheticError
from jointbench.types.recordings import GoldStandard, GroundTruth, SensorStream, Trial, TrialMeta
from jointbench.types.sensors import NITE

#: The paper's five exercises, in its order.
EXERCISES: tuple[str, ...] = ("back-knee", "sit-front-knee", "side-hip", "step", "tandem")
#: The T-posture held throughout (for training Σy), not one of the paper's exercises.
STATIC = "static"
#: Largest ``amplitude_scale``: x1.2 keeps 1.1 x 90 deg knee flexion (119 deg) and
#: 1.1 x 30 deg hip abduction (40 deg) inside the ranges of motion (models/limits.py).
MAX_AMPLITUDE_SCALE = 1.2

#: Sensor frame of a subject squarely facing the camera: body x (forward) -> camera -z,
#: body y (up) -> camera y, body z (right) -> camera x. Columns are the body axes.
NOMINAL_SENSOR_R_BODY = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
NOMINAL_SENSOR_R_BODY.setflags(write=False)
_MIRROR = np.diag([1.0, 1.0, -1.0])


@dataclass(frozen=True)
class SensorArtefacts:
    """The NITE failure modes the generator adds besides the position noise.

    Attributes
    ----------
    lost_rate_per_min : float
        Lost-joint episodes per joint per minute (hands and feet x3, torso x0.2).
    lost_duration_s : (float, float)
        Episode length range, seconds.
    orientation_sd_deg : float
        SD of the orientation noise per axis, degrees (temporally correlated, 0.2 s).
    axial_walk_deg : float
        Step SD (degrees per frame) of the axial rotation of a straight limb.
    straight_limb_deg : float
        Elbow or knee flexion (degrees) below which a limb counts as straight.
    flip_rate_per_min : float
        Axial 180-degree flip episodes per limb segment per minute.
    flip_duration_s : (float, float)
        Flip episode length range, seconds.
    """

    lost_rate_per_min: float = 1.0
    lost_duration_s: tuple[float, float] = (0.1, 0.6)
    orientation_sd_deg: float = 4.0
    axial_walk_deg: float = 2.0
    straight_limb_deg: float = 20.0
    flip_rate_per_min: float = 1.5
    flip_duration_s: tuple[float, float] = (0.2, 1.5)

    @classmethod
    def none(cls) -> SensorArtefacts:
        """No lost joints, no orientation noise, drift or flips."""
        return cls(
            lost_rate_per_min=0.0, orientation_sd_deg=0.0, axial_walk_deg=0.0, flip_rate_per_min=0.0
        )

    def check(self) -> None:
        for name in (
            "lost_rate_per_min",
            "orientation_sd_deg",
            "axial_walk_deg",
            "flip_rate_per_min",
            "straight_limb_deg",
        ):
            _check_nonneg(name, getattr(self, name))
        for name in ("lost_duration_s", "flip_duration_s"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi):
                raise SyntheticError(f"{name} must be (low, high) with 0 < low <= high")


# --- the default observation noise ------------------------------------------------

_AXIS_CORR = np.array([[1.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 1.0]])
#: Edges of the Gaussian tree of point correlations (POINTS names).
_POINT_TREE = (
    ("r_shoulder", "l_shoulder", 0.4),
    ("r_shoulder", "r_elbow", 0.5),
    ("r_elbow", "r_hand", 0.5),
    ("l_shoulder", "l_elbow", 0.5),
    ("l_elbow", "l_hand", 0.5),
    ("r_hip", "l_hip", 0.6),
    ("r_hip", "r_knee", 0.5),
    ("r_knee", "r_foot", 0.5),
    ("l_hip", "l_knee", 0.5),
    ("l_knee", "l_foot", 0.5),
)


def _tree_correlation() -> np.ndarray:
    """Correlation (12, 12) of a Gaussian tree: products of edge values along paths."""
    index = {p: i for i, p in enumerate(POINTS)}
    neighbours: dict[int, list[tuple[int, float]]] = {i: [] for i in range(N_POINTS)}
    for a, b, rho in _POINT_TREE:
        neighbours[index[a]].append((index[b], rho))
        neighbours[index[b]].append((index[a], rho))
    corr = np.zeros((N_POINTS, N_POINTS))
    for start in range(N_POINTS):
        corr[start, start] = 1.0
        stack = [(start, 1.0)]
        seen = {start}
        while stack:
            node, value = stack.pop()
            for nxt, rho in neighbours[node]:
                if nxt not in seen:
                    seen.add(nxt)
                    corr[start, nxt] = value * rho
                    stack.append((nxt, value * rho))
    return corr


def default_noise_model() -> NoiseModel:
    """The paper's Table 1 SDs with the documented correlation structure (module doc).

    Returns
    -------
    NoiseModel
        ``step_sd`` as ``NoiseModel.paper()``; ``obs_cov`` (36, 36) full, m^2, body axes.
    """
    paper = NoiseModel.paper()
    sd = paper.obs_sd
    signs = np.ones(3 * N_POINTS)
    for i, p in enumerate(POINTS):
        if p.startswith("l_"):
            signs[3 * i + 2] = -1.0  # S A S on the left: the mirror of the right's A
    corr = np.kron(_tree_correlation(), _AXIS_CORR) * np.outer(signs, signs)
    return NoiseModel(
        step_sd=paper.step_sd,
        obs_cov=corr * np.outer(sd, sd),
        source="De Rosario et al. 2014 Table 1 SDs; synthetic correlations (synthetic.py)",
    )


# --- the exercises ---------------------------------------------------------------

#: Motion channels (degrees) and what each means (right side; left mirrored).
CHANNELS: tuple[str, ...] = (
    "trunk_forward",  # lean forward
    "trunk_left",  # lean to the left
    "trunk_twist",  # axial rotation, front turning left
    "r_arm_down",  # lowering from horizontal in the frontal plane (90: hanging)
    "r_arm_forward",  # swing forward about the vertical
    "r_elbow",
    "l_arm_down",
    "l_arm_forward",
    "l_elbow",
    "r_hip_flexion",
    "r_hip_adduction",
    "r_hip_rotation",  # internal
    "r_knee",
    "l_hip_flexion",
    "l_hip_adduction",
    "l_hip_rotation",
    "l_knee",
)
_SWAY_DEG = {"trunk": 0.6, "arm": 1.5, "elbow": 2.0, "hip": 0.8, "knee": 0.8}

#: Arms relaxed at the sides, knees and elbows soft: the base of the standing exercises.
_STANDING = {
    "r_arm_down": 75.0,
    "l_arm_down": 75.0,
    "r_arm_forward": 10.0,
    "l_arm_forward": 10.0,
    "r_elbow": 15.0,
    "l_elbow": 15.0,
    "r_knee": 4.0,
    "l_knee": 4.0,
}


@dataclass(frozen=True)
class _Program:
    """An exercise: its base posture and one cycle of (duration s, posture) keyframes."""

    base: dict[str, float]
    cycle: tuple[tuple[float, dict[str, float]], ...]
    transition: float = 1.0
    sway: float = 1.0


def _program(exercise: str) -> _Program:
    if exercise == "back-knee":
        flexed = {"r_knee": 90.0, "r_hip_flexion": -3.0, "trunk_forward": 4.0}
        return _Program(
            base=_STANDING,
            cycle=((0.9, flexed), (0.5, flexed), (0.9, {}), (0.5, {})),
        )
    if exercise == "sit-front-knee":
        sitting = {
            **_STANDING,
            "trunk_forward": 8.0,
            "r_hip_flexion": 85.0,
            "l_hip_flexion": 85.0,
            "r_knee": 88.0,
            "l_knee": 88.0,
            "r_arm_down": 80.0,
            "l_arm_down": 80.0,
            "r_arm_forward": 30.0,
            "l_arm_forward": 30.0,
            "r_elbow": 35.0,
            "l_elbow": 35.0,
        }
        extended = {"r_knee": 12.0, "r_hip_flexion": 90.0, "trunk_forward": 4.0}
        return _Program(
            base=sitting,
            cycle=((1.0, extended), (0.7, extended), (1.0, {}), (0.6, {})),
            transition=1.8,
        )
    if exercise == "side-hip":
        raised = {"r_hip_adduction": -30.0, "r_hip_flexion": 5.0, "trunk_left": 5.0}
        return _Program(
            base=_STANDING,
            cycle=((0.9, raised), (0.5, raised), (0.9, {}), (0.6, {})),
        )
    if exercise == "step":
        lifted = {"r_hip_flexion": 48.0, "r_knee": 65.0, "trunk_forward": 6.0}
        placed = {"r_hip_flexion": 38.0, "r_knee": 50.0, "trunk_forward": 8.0}
        up = {"r_hip_flexion": 6.0, "r_knee": 8.0, "l_hip_flexion": 12.0, "l_knee": 30.0}
        return _Program(
            base=_STANDING,
            cycle=((0.7, lifted), (0.4, placed), (0.9, up), (0.4, up), (0.9, placed), (0.6, {})),
        )
    if exercise == "tandem":
        stance = {
            **_STANDING,
            "r_arm_down": 60.0,
            "l_arm_down": 60.0,
            "r_hip_flexion": 12.0,
            "r_hip_adduction": 4.0,
            "l_hip_flexion": -8.0,
            "l_hip_adduction": 4.0,
            "r_knee": 6.0,
        }
        return _Program(base=stance, cycle=(), transition=1.5, sway=2.0)
    if exercise == STATIC:
        return _Program(base={}, cycle=(), transition=0.5, sway=0.25)
    raise SyntheticError(f"unknown exercise {exercise!r}; known: {', '.join((*EXERCISES, STATIC))}")


class _Motion:
    """The true motion of one trial: ``motion(t) -> states (N, 19)``, t in seconds."""

    def __init__(
        self,
        exercise: str,
        duration: float,
        hold: float,
        sway: float,
        rng: np.random.Generator,
        speed_scale: float = 1.0,
        amplitude_scale: float = 1.0,
    ) -> None:
        prog = _program(exercise)
        base = {c: prog.base.get(c, 0.0) for c in CHANNELS}
        times = [0.0, hold]
        poses = [dict.fromkeys(CHANNELS, 0.0), dict.fromkeys(CHANNELS, 0.0)]
        t = hold + prog.transition * rng.uniform(0.85, 1.2)
        times.append(t)
        poses.append(base)
        while prog.cycle:
            # The draws are the same at every scale (common random numbers across a sweep).
            amp = rng.uniform(0.85, 1.1) * amplitude_scale
            steps = [(d * rng.uniform(0.85, 1.2) / speed_scale, pose) for d, pose in prog.cycle]
            if t + sum(d for d, _ in steps) > duration:
                break
            for d, pose in steps:
                t += d
                times.append(t)
                poses.append({c: base[c] + amp * (pose.get(c, base[c]) - base[c]) for c in base})
        end = max(duration, times[-1]) + 1.0
        times.append(end)
        poses.append(poses[-1])
        values = np.array([[p[c] for c in CHANNELS] for p in poses])
        self._curve = PchipInterpolator(np.array(times), values, axis=0)
        self._hold = hold
        self._ramp = prog.transition
        # Postural sway: three sinusoids per channel, amplitude by channel kind.
        amp_deg = np.array([_SWAY_DEG[_channel_kind(c)] for c in CHANNELS]) * prog.sway * sway
        self._freq = rng.uniform(0.1, 0.8, size=(3, len(CHANNELS)))
        self._phase = rng.uniform(0, 2 * np.pi, size=(3, len(CHANNELS)))
        self._amp = amp_deg * rng.uniform(0.5, 1.0, size=(3, len(CHANNELS))) / 3.0

    def channels(self, t: np.ndarray) -> np.ndarray:
        """Channel values (degrees), shape (N, len(CHANNELS))."""
        t = np.asarray(t, float)
        ramp = np.clip((t - self._hold) / self._ramp, 0.0, 1.0)
        scale = 0.25 + 0.75 * ramp * ramp * (3 - 2 * ramp)
        wave = np.sum(
            self._amp * np.sin(2 * np.pi * self._freq * t[:, None, None] + self._phase), axis=1
        )
        out = self._curve(t) + scale[:, None] * wave
        # Sway must not bend an elbow or knee backwards past straight.
        for c in ("r_elbow", "l_elbow", "r_knee", "l_knee"):
            k = CHANNELS.index(c)
            out[:, k] = np.abs(out[:, k])
        return out

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return channels_to_states(self.channels(t))


def _channel_kind(channel: str) -> str:
    if channel.startswith("trunk"):
        return "trunk"
    if "arm" in channel:
        return "arm"
    return channel.split("_")[1]


def channels_to_states(channels: np.ndarray) -> np.ndarray:
    """States (N, 19) from motion channels (N, len(CHANNELS)) in degrees.

    Trunk: ``Rz(-forward) Rx(-left) Ry(twist)``; right arm: ``Ry(forward) Rx(down)``
    (left mirrored); hips: ``rotations.from_anatomical`` of (flexion, adduction,
    rotation); elbows and knees: their flexion angle.
    """
    ch = {c: np.deg2rad(channels[:, k]) for k, c in enumerate(CHANNELS)}
    n = len(channels)
    states = np.zeros((n, N_DOF))
    trunk = rotations.from_anatomical(
        np.stack([-ch["trunk_forward"], -ch["trunk_left"], ch["trunk_twist"]], -1), "right"
    )
    states[:, JOINT_SLICES["trunk"]] = rotations.log(trunk)
    y_axis, x_axis = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    for side in ("r", "l"):
        arm = rotations.axis_angle(y_axis, ch[f"{side}_arm_forward"]) @ rotations.axis_angle(
            x_axis, ch[f"{side}_arm_down"]
        )
        if side == "l":
            arm = _MIRROR @ arm @ _MIRROR
        states[:, JOINT_SLICES[f"{side}_shoulder"]] = rotations.log(arm)
        states[:, JOINT_SLICES[f"{side}_elbow"]] = ch[f"{side}_elbow"][:, None]
        hip = rotations.from_anatomical(
            np.stack([ch[f"{side}_hip_{c}"] for c in ("flexion", "adduction", "rotation")], -1),
            "right" if side == "r" else "left",
        )
        states[:, JOINT_SLICES[f"{side}_hip"]] = rotations.log(hip)
        states[:, JOINT_SLICES[f"{side}_knee"]] = ch[f"{side}_knee"][:, None]
    return states


# --- rendering: what the sensor reports ----------------------------------------------

#: NITE joint -> model segment whose orientation it reports (NECK, HEAD: the trunk's).
_ORIENTED = {**{j: s for s, j in NITE.segment_joints.items()}, "NECK": "trunk", "HEAD": "trunk"}
_LIMB_OF_SEGMENT = {seg: k for k, limb in enumerate(LIMBS) for seg in limb[2:]}


def render_trial(
    time: np.ndarray,
    states: np.ndarray,
    rng: np.random.Generator,
    *,
    skeleton: Skeleton,
    gold_time: np.ndarray | None = None,
    gold_states: np.ndarray | None = None,
    gold_lag: float = 0.0,
    noise_model: NoiseModel | None = None,
    noise_scale: float = 1.0,
    artefacts: SensorArtefacts | None = None,
    artefact_start: float = 0.0,
    sensor_R_body: np.ndarray | None = None,
    trunk_position: Sequence[float] = (0.0, 0.1, 2.5),
    anchor: str | None = "l_foot",
    exercise: str = "custom",
    subject: str = "synthetic",
    repetition: int = 1,
    source: str = "jointbench.evaluation.data.synthetic.render_trial",
) -> Trial:
    """A trial from a known motion: what a NITE-era Kinect reports, and the gold standard.

    Parameters
    ----------
    time : array, shape (T,)
        Sensor frame times, seconds, strictly increasing.
    states : array, shape (T, 19)
        True states at those times.
    rng : numpy.random.Generator
    skeleton : Skeleton
        The true body model.
    gold_time, gold_states : arrays, shapes (Tg,) and (Tg, 19), optional
        The gold standard's sampling (true times) and states; default: the sensor's.
    gold_lag : float
        Seconds added to the gold standard's clock.
    noise_model : NoiseModel, optional
        Its ``obs_cov`` is the position noise (body axes); default
        :func:`default_noise_model`.
    noise_scale : float
        Multiplies the position noise SDs (0: noiseless positions).
    artefacts : SensorArtefacts, optional
        Default ``SensorArtefacts()``; ``SensorArtefacts.none()`` for none.
    artefact_start : float
        Seconds before which no joint is lost and no flip happens (calibration frames).
    sensor_R_body : array, shape (3, 3), optional
        Body axes in the camera frame; default :data:`NOMINAL_SENSOR_R_BODY`.
    trunk_position : 3 floats
        Trunk joint at the first frame, camera frame, metres.
    anchor : str or None
        A ``skeleton.POINTS`` name kept still in the camera frame (the planted foot);
        None keeps the trunk still instead.
    exercise, subject, repetition, source : metadata.

    Returns
    -------
    Trial
        With ``truth`` set (:class:`~jointbench.types.recordings.GroundTruth`).
    """
    time = np.asarray(time, float)
    states = np.asarray(states, float)
    if states.shape != (len(time), N_DOF):
        raise SyntheticError(f"states must be ({len(time)}, {N_DOF}), got {states.shape}")
    if noise_scale < 0 or not np.isfinite(noise_scale):
        raise SyntheticError(f"noise_scale must be finite and >= 0, got {noise_scale}")
    artefacts = SensorArtefacts() if artefacts is None else artefacts
    artefacts.check()
    noise_model = default_noise_model() if noise_model is None else noise_model
    c = NOMINAL_SENSOR_R_BODY if sensor_R_body is None else np.asarray(sensor_R_body, float)
    if anchor is not None and anchor not in POINTS:
        raise SyntheticError(f"anchor must be one of {POINTS} or None, got {anchor!r}")
    n = len(time)
    dt = float(np.median(np.diff(time))) if n > 1 else 1.0 / 30.0

    # True geometry in body axes, relative to the trunk joint.
    rel = forward_kinematics(skeleton, states).reshape(n, N_POINTS, 3)
    seg_rot = segment_rotations(skeleton, states)  # (T, 9, 3, 3)
    neck_up = float(np.mean([skeleton.attachments[k][1] for k in ("r_shoulder", "l_shoulder")]))
    head_local = np.array([[0.0, neck_up, 0.0], [0.0, neck_up + 0.2 * neck_up / 0.22, 0.0]])
    neck_head = np.einsum("tij,kj->tki", seg_rot[:, 0], head_local)
    trunk = np.asarray(trunk_position, float)
    if anchor is not None:
        k = POINTS.index(anchor)
        trunk = trunk + (rel[0, k] - rel[:, k]) @ c.T  # keeps the anchor point still
    else:
        trunk = np.broadcast_to(trunk, (n, 3))

    # Position noise: Σy for the trunk-relative points, a common jitter for the whole body.
    z = rng.standard_normal((n, 3 * N_POINTS))
    eps = (z @ noise_model.obs_chol.T).reshape(n, N_POINTS, 3) * noise_scale
    common = rng.normal(0.0, 0.005 * noise_scale, size=(n, 1, 3))
    head_noise = rng.normal(0.0, 0.010 * noise_scale, size=(n, 2, 3))
    body_points = {"TORSO": np.zeros((n, 3))}
    for p_name, joint in NITE.model_points.items():
        if p_name != "trunk":
            i = POINTS.index(p_name)
            body_points[joint] = rel[:, i] + eps[:, i]
    body_points["NECK"] = neck_head[:, 0] + head_noise[:, 0]
    body_points["HEAD"] = neck_head[:, 1] + head_noise[:, 1]
    positions = np.stack([body_points[j] for j in NITE.joints], axis=1) @ c.T
    positions += trunk[:, None, :] + common

    orientations = _orientations(seg_rot, states, c, dt, rng, artefacts, time >= artefact_start)
    tracked = _tracking(n, dt, rng, artefacts, time >= artefact_start)
    positions[~tracked] = np.nan
    orientations[~tracked] = np.nan
    sensor = SensorStream(
        time=time.copy(),
        positions=positions,
        tracked=tracked,
        orientations=orientations,
        layout=NITE,
    )

    if gold_time is None:
        gold_time, gold_states = time, states
    elif gold_states is None:
        raise SyntheticError("gold_states must be given with gold_time")
    gold_states = np.asarray(gold_states, float)
    mats = rotations.joint_matrices(gold_states)
    gold = GoldStandard(
        time=np.asarray(gold_time, float) + gold_lag,
        rotations={j: mats[j] for j in JOINT_NAMES},
        angles={j: metrics.joint_angles(j, mats[j]) for j in metrics.DEFAULT_JOINTS},
        convention="jointbench",
    )
    truth = GroundTruth(
        states=states.copy(), skeleton=skeleton, sensor_R_body=c.copy(), gold_lag=gold_lag
    )
    meta = TrialMeta(
        subject=subject,
        exercise=exercise,
        repetition=repetition,
        side="both" if exercise == STATIC else "right",
        source=source,
    )
    trial_id = f"{subject}-{exercise}-{repetition:02d}"
    return Trial(id=trial_id, sensor=sensor, gold=gold, meta=meta, truth=truth)


def _episodes(
    n: int, dt: float, rate_per_min: float, duration: tuple[float, float],
    allowed: np.ndarray, rng: np.random.Generator,
) -> np.ndarray:  # fmt: skip
    """Boolean (n,) mask of Poisson episodes starting where ``allowed``."""
    mask = np.zeros(n, bool)
    if rate_per_min <= 0:
        return mask
    starts = np.flatnonzero(allowed & (rng.random(n) < rate_per_min * dt / 60.0))
    for s in starts:
        length = max(1, int(round(rng.uniform(*duration) / dt)))
        mask[s : s + length] = True
    return mask


def _tracking(
    n: int, dt: float, rng: np.random.Generator, art: SensorArtefacts, allowed: np.ndarray
) -> np.ndarray:
    tracked = np.ones((n, len(NITE.joints)), bool)
    for j, joint in enumerate(NITE.joints):
        factor = 3.0 if joint.endswith(("HAND", "FOOT")) else 0.2 if joint == "TORSO" else 1.0
        lost = _episodes(n, dt, art.lost_rate_per_min * factor, art.lost_duration_s, allowed, rng)
        tracked[lost, j] = False
    return tracked


def _orientations(
    seg_rot: np.ndarray,
    states: np.ndarray,
    c: np.ndarray,
    dt: float,
    rng: np.random.Generator,
    art: SensorArtefacts,
    allowed: np.ndarray,
) -> np.ndarray:
    """NITE joint orientations (T, 15, 3, 3), camera frame (module docstring)."""
    n = len(seg_rot)
    # Temporally correlated noise: AR(1) with a 0.2 s correlation time, stationary SD.
    phi = np.exp(-dt / 0.2)
    sd = np.deg2rad(art.orientation_sd_deg)
    noise = np.zeros((n, len(SEGMENT_NAMES), 3))
    if sd > 0:
        noise[0] = rng.normal(0, sd, (len(SEGMENT_NAMES), 3))
        innov = rng.normal(0, sd * np.sqrt(1 - phi**2), (n, len(SEGMENT_NAMES), 3))
        for k in range(1, n):
            noise[k] = phi * noise[k - 1] + innov[k]
    # Axial rotation of each limb: indeterminate (random walk) while it is straight.
    axial = np.zeros((n, len(LIMBS)))
    straight = np.deg2rad(art.straight_limb_deg)
    walk = np.deg2rad(art.axial_walk_deg)
    for k, (_prox, rev, _u, _l) in enumerate(LIMBS):
        flex = np.abs(states[:, JOINT_SLICES[rev].start])
        w = np.clip(2.0 - 2.0 * flex / straight, 0.0, 1.0) if straight > 0 else np.zeros(n)
        steps = rng.standard_normal(n) * walk
        for t in range(1, n):
            # Bent: the limb's plane fixes the axial rotation again (halved every frame).
            axial[t, k] = axial[t - 1, k] * (1.0 - 0.5 * (1.0 - w[t])) + w[t] * steps[t]
    out = np.full((n, len(NITE.joints), 3, 3), np.nan)
    for j, joint in enumerate(NITE.joints):
        seg = _ORIENTED.get(joint)
        if seg is None:
            continue  # hands and feet: NITE gives no orientation
        s = SEGMENT_NAMES.index(seg)
        r = seg_rot[:, s] @ rotations.exp(noise[:, s])
        if seg in _LIMB_OF_SEGMENT:
            axis = BONE_DIRECTIONS[seg]
            k = _LIMB_OF_SEGMENT[seg]
            flips = _episodes(n, dt, art.flip_rate_per_min, art.flip_duration_s, allowed, rng)
            angle = axial[:, k] + np.where(flips, np.pi, 0.0)
            r = r @ rotations.axis_angle(axis, angle)
        out[:, j] = c @ r @ NOMINAL_SENSOR_R_BODY.T
    return out


# --- trials ------------------------------------------------------------------------


def random_skeleton(rng: np.random.Generator) -> Skeleton:
    """``Skeleton.default()`` scaled by U(0.92, 1.08): an adult of 1.6-1.9 m."""
    scale = rng.uniform(0.92, 1.08)
    ref = Skeleton.default()
    return Skeleton(
        segment_lengths={k: v * scale for k, v in ref.segment_lengths.items()},
        attachments={k: v * scale for k, v in ref.attachments.items()},
    )


def make_trial(
    exercise: str,
    rng: np.random.Generator | int | np.random.SeedSequence,
    *,
    duration: float = 10.0,
    rate: float = 30.0,
    gold_rate: float = 100.0,
    gold_lag: float = 0.0,
    hold: float = 1.0,
    noise_model: NoiseModel | None = None,
    noise_scale: float = 1.0,
    artefacts: SensorArtefacts | None = None,
    sway: float = 1.0,
    skeleton: Skeleton | None = None,
    yaw_sd_deg: float = 5.0,
    subject: str = "synthetic",
    repetition: int = 1,
    speed_scale: float = 1.0,
    amplitude_scale: float = 1.0,
) -> Trial:
    """One synthetic trial of an exercise (module docstring), reproducible from a seed.

    Parameters
    ----------
    exercise : str
        One of :data:`EXERCISES` or ``"static"``.
    rng : Generator, int or SeedSequence
        The randomness (an int or SeedSequence seeds a new Generator).
    duration : float
        Seconds, including the T-posture hold (the paper's measurements: ~10 s).
    rate, gold_rate : float
        Sensor and gold-standard frame rates, Hz.
    gold_lag : float
        Seconds the gold standard's clock runs ahead of the sensor's.
    hold : float
        Seconds of T-posture at the start.
    noise_model : NoiseModel, optional
        Position noise ``Σy``; default :func:`default_noise_model`.
    noise_scale : float
        Multiplies the position noise SDs (0: noiseless).
    artefacts : SensorArtefacts, optional
        Lost joints, orientation noise, axial drift and flips; default ``SensorArtefacts()``.
    sway : float
        Multiplies the postural sway (0: none).
    skeleton : Skeleton, optional
        Default: :func:`random_skeleton`.
    yaw_sd_deg : float
        SD of the subject's facing direction relative to the camera, degrees.
    subject, repetition : metadata.
    speed_scale : float
        Divides every cycle keyframe's duration (2: twice as fast; 0.5: half speed). The
        hold and the transition to the base posture are not scaled.
    amplitude_scale : float
        Multiplies every cycle's excursion from the base posture, at most
        :data:`MAX_AMPLITUDE_SCALE`, so that the largest excursions (90 deg knee flexion,
        30 deg hip abduction, x1.1 at most) stay inside the ranges of motion.

    Returns
    -------
    Trial
        NITE stream at ``rate``, gold standard at ``gold_rate``, ``truth`` set.
    """
    for name, value in (("duration", duration), ("rate", rate), ("gold_rate", gold_rate)):
        if not np.isfinite(value) or value <= 0:
            raise SyntheticError(f"{name} must be positive, got {value}")
    if not (0 <= hold < duration):
        raise SyntheticError(f"hold must be in [0, duration={duration}), got {hold}")
    for name, value in (("sway", sway), ("yaw_sd_deg", yaw_sd_deg)):
        _check_nonneg(name, value)
    if not (np.isfinite(speed_scale) and speed_scale > 0):
        raise SyntheticError(f"speed_scale must be positive, got {speed_scale}")
    if not (np.isfinite(amplitude_scale) and 0 < amplitude_scale <= MAX_AMPLITUDE_SCALE):
        raise SyntheticError(
            f"amplitude_scale must be in (0, {MAX_AMPLITUDE_SCALE}], got {amplitude_scale}"
        )
    if not np.isfinite(gold_lag):
        raise SyntheticError(f"gold_lag must be finite, got {gold_lag}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    _program(exercise)  # validates the name
    skeleton = random_skeleton(rng) if skeleton is None else skeleton
    motion = _Motion(exercise, duration, hold, sway, rng, speed_scale, amplitude_scale)
    time = np.arange(int(round(duration * rate))) / rate
    gold_time = np.arange(int(round(duration * gold_rate))) / gold_rate
    yaw = np.deg2rad(rng.normal(0.0, yaw_sd_deg))
    c = NOMINAL_SENSOR_R_BODY @ rotations.axis_angle(np.array([0.0, 1.0, 0.0]), yaw)
    position = (rng.uniform(-0.1, 0.1), rng.uniform(0.0, 0.2), rng.uniform(2.35, 2.65))
    return render_trial(
        time,
        motion(time),
        rng,
        skeleton=skeleton,
        gold_time=gold_time,
        gold_states=motion(gold_time),
        gold_lag=gold_lag,
        noise_model=noise_model,
        noise_scale=noise_scale,
        artefacts=artefacts,
        artefact_start=hold,
        sensor_R_body=c,
        trunk_position=position,
        anchor="l_foot",
        exercise=exercise,
        subject=subject,
        repetition=repetition,
        source=f"jointbench.evaluation.data.synthetic.make_trial({exercise!r})",
    )


def make_trials(
    exercises: Sequence[str] = EXERCISES,
    seed: int | np.random.SeedSequence = 0,
    *,
    repetitions: int = 1,
    same_subject: bool = True,
    **kwargs,
) -> list[Trial]:
    """A set of synthetic trials, one generator per trial spawned from ``seed``.

    Parameters
    ----------
    exercises : sequence of str
        Default: the paper's five.
    seed : int or SeedSequence
    repetitions : int
        Trials per exercise.
    same_subject : bool
        One skeleton for every trial (the paper's single volunteer), drawn from the
        first spawned seed; otherwise one per trial.
    **kwargs
        Passed to :func:`make_trial` (``duration``, ``gold_lag``, ``noise_model``...).

    Returns
    -------
    list of Trial
        Exercise-major order.
    """
    if repetitions < 1:
        raise SyntheticError(f"repetitions must be >= 1, got {repetitions}")
    for exercise in exercises:
        _program(exercise)
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    children = root.spawn(1 + len(exercises) * repetitions)
    if same_subject and "skeleton" not in kwargs:
        kwargs["skeleton"] = random_skeleton(np.random.default_rng(children[0]))
    trials = []
    k = 1
    for exercise in exercises:
        for rep in range(1, repetitions + 1):
            rng = np.random.default_rng(children[k])
            trials.append(make_trial(exercise, rng, repetition=rep, **kwargs))
            k += 1
    return trials


def true_states(trial: Trial) -> np.ndarray:
    """The true state at every sensor frame of a synthetic trial, shape (T, 19)."""
    if trial.truth is None:
        raise SyntheticError(f"trial {trial.id} is not synthetic: it has no true states")
    return trial.truth.states


def random_walk(
    n_frames: int,
    step_sd: np.ndarray,
    rng: np.random.Generator,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """States of the paper's random walk, ``θ_t = θ_{t-1} ⊕ N(0, diag(step_sd²))``.

    Parameters
    ----------
    n_frames : int
    step_sd : array, shape (19,)
        Radians per frame, tangent space (``rotations.integrate``).
    rng : numpy.random.Generator
    start : array, shape (19,), optional
        Default: the null (T-) posture.

    Returns
    -------
    array, shape (n_frames, 19)
    """
    step_sd = np.asarray(step_sd, float)
    if step_sd.shape != (N_DOF,):
        raise SyntheticError(f"step_sd must have {N_DOF} values, got {step_sd.shape}")
    out = np.empty((n_frames, N_DOF))
    out[0] = np.zeros(N_DOF) if start is None else start
    steps = rng.standard_normal((n_frames, N_DOF)) * step_sd
    for t in range(1, n_frames):
        out[t] = rotations.integrate(out[t - 1], steps[t])
    return out


def _check_nonneg(name: str, value: float) -> None:
    if not np.isfinite(value) or value < 0:
        raise SyntheticError(f"{name} must be finite and >= 0, got {value}")


__all__ = [
    "CHANNELS",
    "EXERCISES",
    "NOMINAL_SENSOR_R_BODY",
    "STATIC",
    "SensorArtefacts",
    "SyntheticError",
    "channels_to_states",
    "default_noise_model",
    "make_trial",
    "make_trials",
    "random_skeleton",
    "random_walk",
    "render_trial",
    "true_states",
]
