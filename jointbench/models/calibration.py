"""Calibration: the subject's skeleton, the sensor-to-body frame and the initial state.

From a recording's first static frames (De Rosario et al. 2014: "limb lengths ... were
obtained by an initial calibration, through measuring distances between joints in the
first static instants"), :func:`calibrate` finds, in this order:

1. the **body frame** (CONVENTIONS.md): y from mid-hips to mid-shoulders, z from the left
   to the right hip orthogonalised against y, x = y × z, built from the per-coordinate
   median over the static frames of every point relative to the trunk joint (a median,
   so a few outlier frames do not move it);
2. the **trunk attachments**: those median shoulder and hip positions in body axes;
3. the **segment lengths**: per frame, the distance between a segment's two end points
   where both are tracked; the median over the static frames;
4. **θ0**: the model fitted to the median static posture by
   :func:`jointbench.models.fitting.fit_pose`, started from the posture read straight
   off the points (:func:`jointbench.models.fitting.geometric_pose`), from the T-posture
   and from standing with the arms down (the smallest residual wins), within the ranges
   of motion, so a recording that starts in any posture calibrates, not only the
   T-posture. A weak prior at the start (SD 1 rad) keeps what the points cannot tell
   (the axial rotation of a straight arm or leg) at the start's value: without it, a
   few millimetres of noise in a straight limb set that rotation anywhere (tens of
   degrees in a test);
5. the **segment alignment** (when the sensor gives orientations): per segment, the
   constant rotation ``A`` with ``body_R_sensor @ R_sensor @ A = R_model(θ0)`` over the
   static frames: a robust mean (inliers within 45° of the medoid) of the per-frame
   solutions.

Choice of ``n_static`` (:data:`DEFAULT_N_STATIC` = 8): the real UI-PRMD repetitions are
short (44–105 frames at 30 Hz) and start moving soon. Over the 140 Kinect repetitions of
s01–s02 (m01–m07), sustained motion (some point other than the hands more than 8 cm from
its starting place, 3-frame median, 3 frames running) begins at frame 4 at the earliest,
frame 8 at the 10th percentile and frame 12 at the median. With 8 frames (0.27 s) every
repetition has at least half of its calibration frames before the motion starts, which
the medians tolerate, and 94 % have all 8 before it; 10 frames would leave 2 % with the
majority of the frames moving, and 15 frames 6 %. (Measured on the positions of
:mod:`jointbench.evaluation.data.readers.uiprmd`, points relative to the trunk joint.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from jointbench.models import limits, rotations
from jointbench.models.fitting import (
    FitResult,
    NumpyKinematics,
    Whitener,
    fit_pose,
    geometric_pose,
)
from jointbench.models.kinematics import forward_kinematics, segment_rotations
from jointbench.models.sensors import model_points, sensor_segment_rotations
from jointbench.models.skeleton import (
    JOINT_SLICES,
    MODEL_POINTS,
    N_DOF,
    N_OBS,
    SEGMENT_NAMES,
    SEGMENTS,
    TRUNK_ATTACHMENTS,
    Skeleton,
)
from jointbench.types.contract import Observations
from jointbench.types.errors import CalibrationError
from jointbench.types.recordings import SensorStream

#: Static frames used by default (see the module docstring for why 8).
DEFAULT_N_STATIC = 8
#: Fewest static frames with the trunk, shoulders and hips tracked that calibrate.
DEFAULT_MIN_FRAMES = 3
#: Shortest segment (metres) taken for a real one: below it the points coincide.
MIN_SEGMENT_LENGTH = 0.02
#: Observation SD (metres, isotropic) that whitens the θ0 fit.
DEFAULT_FIT_SD = 0.02
#: SD (radians) of the θ0 fit's prior at its standing start: weak against anything the
#: points determine, it keeps what they do not (the axial rotation of a straight limb)
#: at the start's instead of wherever the noise pulls it.
DEFAULT_PRIOR_SD = 1.0
#: Per-frame alignments farther than this from the medoid are outliers (radians).
_ALIGNMENT_INLIER_ANGLE = np.deg2rad(45.0)

_POINT_INDEX = {name: i for i, name in enumerate(MODEL_POINTS)}


@dataclass(frozen=True)
class Calibration:
    """What a recording's first static frames tell about the subject and the sensor.

    Attributes
    ----------
    skeleton : Skeleton
        Segment lengths and trunk attachments.
    theta0 : array, shape (19,)
        Initial state (the posture of the static frames).
    body_R_sensor : array, shape (3, 3)
        Rotation from sensor axes to body axes (x forward, y up, z right) at calibration.
    segment_alignment : array, shape (9, 3, 3), or None
        Constant rotation per segment (``SEGMENT_NAMES``) taking the sensor's own segment
        orientation to the model's: ``R_model = body_R_sensor @ R_sensor @ alignment``.
        None when the sensor gives no orientations; NaN for a segment whose orientation
        was never given in the static frames.
    n_static : int
        Number of frames used.
    theta0_residual : float
        RMS distance (metres) between the model's points at ``theta0`` and the median
        static points; NaN when ``theta0`` was not fitted.
    """

    skeleton: Skeleton
    theta0: np.ndarray
    body_R_sensor: np.ndarray
    segment_alignment: np.ndarray | None = None
    n_static: int = 0
    theta0_residual: float = float("nan")


def standing_postures() -> dict[str, np.ndarray]:
    """Starting postures of the θ0 fit, each shape (19,).

    ``"t-pose"`` is the null state; ``"arms-down"`` lowers both straight arms to the
    sides (shoulders rotated 90° about the forward axis, palms towards the thighs).
    """
    arms_down = np.zeros(N_DOF)
    arms_down[JOINT_SLICES["r_shoulder"]] = [np.pi / 2, 0.0, 0.0]
    arms_down[JOINT_SLICES["l_shoulder"]] = [-np.pi / 2, 0.0, 0.0]
    return {"t-pose": np.zeros(N_DOF), "arms-down": arms_down}


def range_of_motion_projection(space: str = "attitude") -> Callable[[np.ndarray], np.ndarray]:
    """``(19,) -> (19,)``: clamp a posture onto the healthy-adult ranges of motion.

    Parameters
    ----------
    space : {"attitude", "anatomical"}
        Where :meth:`jointbench.models.limits.RangeOfMotion.clamp` clamps.
    """

    rom = limits.RangeOfMotion.healthy_adult()

    def project(theta: np.ndarray) -> np.ndarray:
        return rom.clamp(np.asarray(theta, float)[None], space)[0]

    return project


def calibrate(
    points: np.ndarray,
    tracked: np.ndarray,
    orientations: np.ndarray | None = None,
    *,
    n_static: int = DEFAULT_N_STATIC,
    theta0: Literal["fit", "null"] = "fit",
    min_frames: int = DEFAULT_MIN_FRAMES,
    fit_sd: float = DEFAULT_FIT_SD,
    prior_sd: float = DEFAULT_PRIOR_SD,
    project: Callable[[np.ndarray], np.ndarray] | None | Literal["rom"] = "rom",
) -> Calibration:
    """Calibrate from the first ``n_static`` frames of a recording.

    Parameters
    ----------
    points : array, shape (T, 13, 3)
        The model's points (``skeleton.MODEL_POINTS``: trunk joint then ``POINTS``) in the
        sensor frame, metres; NaN where not tracked (:func:`sensors.model_points`).
    tracked : array of bool, shape (T, 13)
    orientations : array, shape (T, 9, 3, 3), or None
        The sensor's global segment orientations in the sensor frame
        (:func:`sensors.sensor_segment_rotations`), NaN where missing.
    n_static : int
        Static frames at the start of the recording to use (all frames if fewer), >= 1.
    theta0 : {"fit", "null"}
        ``"fit"``: fit the model to the median static posture; ``"null"``: the subject
        is taken to stand in the T-posture (the paper's protocol).
    min_frames : int
        Fewest static frames with the trunk joint, both shoulders and both hips tracked.
    fit_sd : float
        Isotropic observation SD (metres) whitening the θ0 fit.
    prior_sd : float
        SD (radians) of the θ0 fit's Gaussian prior at each standing start
        (``inf``: none).
    project : callable, None or "rom"
        Projection onto the ranges of motion for the θ0 fit; ``"rom"`` (default) is
        :func:`range_of_motion_projection`, None fits without limits.

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationError
        Bad shapes or arguments, too few usable static frames, a segment never seen or
        of zero length, a degenerate trunk (hips or shoulders on top of each other).
    """
    points, tracked, orientations = _check_inputs(points, tracked, orientations)
    if not isinstance(n_static, int | np.integer) or n_static < 1:
        raise CalibrationError(f"n_static must be a positive integer, got {n_static!r}")
    if theta0 not in ("fit", "null"):
        raise CalibrationError(f"theta0 must be 'fit' or 'null', got {theta0!r}")
    if not np.isfinite(fit_sd) or fit_sd <= 0:
        raise CalibrationError(f"fit_sd must be a positive number of metres, got {fit_sd!r}")
    if not isinstance(min_frames, int | np.integer) or min_frames < 1:
        raise CalibrationError(f"min_frames must be a positive integer, got {min_frames!r}")
    if not prior_sd > 0:
        raise CalibrationError(f"prior_sd must be a positive number of radians, got {prior_sd!r}")
    n = min(int(n_static), len(points))
    pts, trk = points[:n], tracked[:n]

    relative, rel_ok = _relative_to_trunk(pts, trk)
    trunk_pts = [_POINT_INDEX[k] - 1 for k in TRUNK_ATTACHMENTS]
    usable = rel_ok[:, trunk_pts].all(axis=1)
    if usable.sum() < min(min_frames, n):
        raise CalibrationError(
            f"only {int(usable.sum())} of the {n} static frames have the trunk joint, both "
            f"shoulders and both hips tracked; need at least {min(min_frames, n)}"
        )
    median = _median_points(relative, rel_ok)  # (12, 3) sensor axes, NaN if never seen
    body_r_sensor = _body_frame(median)
    body_median = median @ body_r_sensor.T
    attachments = {k: body_median[_POINT_INDEX[k] - 1] for k in TRUNK_ATTACHMENTS}
    skeleton = Skeleton(segment_lengths=_segment_lengths(pts, trk), attachments=attachments)

    residual = float("nan")
    if theta0 == "fit":
        if isinstance(project, str):
            if project != "rom":
                raise CalibrationError(
                    f"project must be a callable, None or 'rom', got {project!r}"
                )
            project = range_of_motion_projection()
        fit = _fit_theta0(skeleton, body_median, fit_sd, prior_sd, project)
        state = fit.state
        model = forward_kinematics(skeleton, state[None])[0].reshape(-1, 3)
        seen = np.all(np.isfinite(body_median), axis=1)
        residual = float(np.sqrt(np.mean(np.sum((model - body_median)[seen] ** 2, axis=1))))
    else:
        state = np.zeros(N_DOF)

    alignment = None
    if orientations is not None:
        alignment = _segment_alignment(skeleton, state, body_r_sensor, orientations[:n])
    return Calibration(
        skeleton=skeleton,
        theta0=state,
        body_R_sensor=body_r_sensor,
        segment_alignment=alignment,
        n_static=n,
        theta0_residual=residual,
    )


def calibrate_stream(
    stream: SensorStream,
    n_static: int = DEFAULT_N_STATIC,
    theta0: Literal["fit", "null"] = "fit",
    **kwargs: Any,
) -> Calibration:
    """:func:`calibrate` on a sensor stream's first ``n_static`` frames.

    Unlike :func:`calibrate` on arrays, which uses all frames when there are fewer than
    ``n_static``, a recording shorter than ``n_static`` is an error here: a
    recording's frames beyond its static start are movement, and a calibration over its
    whole length would take the movement's median posture for the static one, silently.

    Parameters
    ----------
    stream : SensorStream
        Its layout maps its joints to the model's points and segments.
    n_static, theta0, **kwargs
        As :func:`calibrate`.

    Raises
    ------
    CalibrationError
        As :func:`calibrate`, and ``n_static`` larger than the recording.
    """
    n_frames = len(stream.time)
    if isinstance(n_static, int | np.integer) and n_static > n_frames:
        raise CalibrationError(
            f"calibration.n_static = {n_static} static frames, but the recording has only "
            f"{n_frames} frames (it would calibrate on its movement); set at most {n_frames}"
        )
    points, tracked = model_points(stream)
    return calibrate(
        points,
        tracked,
        sensor_segment_rotations(stream),
        n_static=n_static,
        theta0=theta0,
        **kwargs,
    )


# --- the steps ---------------------------------------------------------------------


def _check_inputs(points, tracked, orientations):
    points = np.asarray(points, dtype=float)
    if points.ndim != 3 or points.shape[1:] != (len(MODEL_POINTS), 3):
        raise CalibrationError(
            f"points must have shape (T, {len(MODEL_POINTS)}, 3), got {points.shape}"
        )
    tracked = np.asarray(tracked)
    if tracked.shape != points.shape[:2]:
        raise CalibrationError(f"tracked must have shape {points.shape[:2]}, got {tracked.shape}")
    if len(points) == 0:
        raise CalibrationError("no frames to calibrate from")
    tracked = tracked.astype(bool) & np.all(np.isfinite(points), axis=-1)
    if orientations is not None:
        orientations = np.asarray(orientations, dtype=float)
        expected = (len(points), len(SEGMENT_NAMES), 3, 3)
        if orientations.shape != expected:
            raise CalibrationError(
                f"orientations must have shape {expected}, got {orientations.shape}"
            )
    return points, tracked, orientations


def _relative_to_trunk(pts: np.ndarray, trk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points relative to the trunk joint (T, 12, 3), sensor axes, and where they exist."""
    ok = trk[:, 1:] & trk[:, :1]
    rel = np.where(ok[..., None], pts[:, 1:] - pts[:, :1], np.nan)
    return rel, ok


def _median_points(relative: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Per-coordinate median over frames where each point is seen; (12, 3), NaN if never."""
    out = np.full(relative.shape[1:], np.nan)
    for i in range(relative.shape[1]):
        if ok[:, i].any():
            out[i] = np.median(relative[ok[:, i], i], axis=0)
    return out


def _body_frame(median: np.ndarray) -> np.ndarray:
    """``body_R_sensor`` (rows: body x, y, z in sensor axes) from the median points."""
    p = {k: median[_POINT_INDEX[k] - 1] for k in TRUNK_ATTACHMENTS}
    up = 0.5 * (p["r_shoulder"] + p["l_shoulder"]) - 0.5 * (p["r_hip"] + p["l_hip"])
    right = p["r_hip"] - p["l_hip"]
    if np.linalg.norm(up) < MIN_SEGMENT_LENGTH:
        raise CalibrationError("mid-shoulders and mid-hips coincide: no trunk axis")
    y = up / np.linalg.norm(up)
    right = right - (right @ y) * y
    if np.linalg.norm(right) < MIN_SEGMENT_LENGTH / 2:
        raise CalibrationError("the hips coincide (or lie along the trunk): no lateral axis")
    z = right / np.linalg.norm(right)
    x = np.cross(y, z)
    return np.stack([x, y, z])


def _segment_lengths(pts: np.ndarray, trk: np.ndarray) -> dict[str, float]:
    """Median distance between each limb segment's end points over the static frames."""
    lengths = {}
    for segment, joint, distal in SEGMENTS[1:]:
        # A limb segment starts at its proximal joint's point (the elbow's for a forearm).
        a, b = _POINT_INDEX[joint], _POINT_INDEX[distal]
        both = trk[:, a] & trk[:, b]
        if not both.any():
            raise CalibrationError(
                f"segment {segment}: {joint} and {distal} are never tracked together in "
                f"the {len(pts)} static frames"
            )
        length = float(np.median(np.linalg.norm(pts[both, b] - pts[both, a], axis=-1)))
        if length < MIN_SEGMENT_LENGTH:
            raise CalibrationError(
                f"segment {segment} has length {length * 1000:.1f} mm in the static frames "
                f"(at least {MIN_SEGMENT_LENGTH * 1000:.0f} mm needed)"
            )
        lengths[segment] = length
    return lengths


def _fit_theta0(
    skeleton: Skeleton,
    body_median: np.ndarray,
    fit_sd: float,
    prior_sd: float,
    project: Callable[[np.ndarray], np.ndarray] | None,
) -> FitResult:
    """Best fit of the model to the median static posture from each standing start."""
    y = body_median.reshape(N_OBS)
    observed = np.isfinite(y)
    kinematics = NumpyKinematics(skeleton)
    whitener = Whitener(np.eye(N_OBS) * fit_sd**2)
    starts = list(standing_postures().values())
    # The posture read off the points themselves is the start nearest to most postures
    # (arms crossed, knees bent...), where the two standing ones can fall in a local
    # minimum; its straight limbs have no axial rotation.
    guess = geometric_pose(skeleton, body_median, np.all(np.isfinite(body_median), axis=1))
    if np.all(np.isfinite(guess.state)):
        start = guess.state if project is None else np.asarray(project(guess.state), float)
        starts.insert(0, start)
    fits = [
        fit_pose(
            kinematics,
            y,
            observed,
            start,
            whitener,
            damping=1e-3,
            max_iterations=200,
            tolerance=1e-10,
            project=project,
            prior=start,
            prior_sd=prior_sd,
        )
        for start in starts
    ]
    return min(fits, key=lambda f: f.residual_norm)


def _segment_alignment(
    skeleton: Skeleton,
    theta0: np.ndarray,
    body_r_sensor: np.ndarray,
    orientations: np.ndarray,
) -> np.ndarray:
    """Per segment, ``A`` with ``body_R_sensor @ R_sensor @ A = R_model(θ0)``, (9, 3, 3)."""
    model = segment_rotations(skeleton, theta0[None])[0]
    out = np.full((len(SEGMENT_NAMES), 3, 3), np.nan)
    for s in range(len(SEGMENT_NAMES)):
        sensor = orientations[:, s]
        ok = np.all(np.isfinite(sensor), axis=(-2, -1))
        if not ok.any():
            continue
        body = body_r_sensor @ sensor[ok]
        per_frame = np.swapaxes(body, -1, -2) @ model[s]
        out[s] = _robust_mean_rotation(per_frame)
    return out


def _robust_mean_rotation(matrices: np.ndarray) -> np.ndarray:
    """Chordal mean of the rotations within 45° of their medoid, (K, 3, 3) -> (3, 3)."""
    rel = np.swapaxes(matrices[:, None], -1, -2) @ matrices[None, :]
    distances = rotations.rotation_angle(rel)  # (K, K)
    medoid = matrices[int(np.argmin(distances.sum(axis=1)))]
    to_medoid = rotations.rotation_angle(np.swapaxes(medoid, -1, -2) @ matrices)
    inliers = matrices[to_medoid <= _ALIGNMENT_INLIER_ANGLE]
    return rotations.exp(rotations.mean_rotvec(rotations.log(inliers)))


def to_observations(stream: SensorStream, calibration: Calibration) -> Observations:
    """A sensor stream in model terms: what estimators consume.

    Points become positions relative to the trunk joint in body axes,
    ``body_R_sensor @ (p - p_trunk)``; a frame whose trunk joint is not tracked has
    every point untracked (there is nothing to measure them from). Segment orientations
    become ``body_R_sensor @ R_sensor @ segment_alignment``.

    Parameters
    ----------
    stream : SensorStream
    calibration : Calibration
        Its ``body_R_sensor`` and ``segment_alignment``.

    Returns
    -------
    Observations
        ``segment_rotations`` is None when the stream has no orientations or the
        calibration no ``segment_alignment``; NaN where the sensor gave none.
    """
    points, tracked = model_points(stream)
    body_r_sensor = np.asarray(calibration.body_R_sensor, float)
    relative = points[:, 1:] - points[:, :1]
    body_points = relative @ body_r_sensor.T
    body_tracked = tracked[:, 1:] & tracked[:, :1]
    body_points[~body_tracked] = np.nan
    rotations = None
    sensor_rots = sensor_segment_rotations(stream)
    if sensor_rots is not None and calibration.segment_alignment is not None:
        # NaN matrices stay NaN through the products.
        rotations = body_r_sensor @ sensor_rots @ np.asarray(calibration.segment_alignment)
    return Observations(
        time=np.array(stream.time, dtype=float),
        points=body_points,
        tracked=body_tracked,
        segment_rotations=rotations,
    )
