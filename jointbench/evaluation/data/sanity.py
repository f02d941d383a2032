"""Sanity checks on a lab's own recordings, each failing with a message that says what to fix.

A reader's output can be well-formed and still wrong: timestamps in milliseconds in a
seconds column, positions in metres in a millimetre column, a mirrored stream. Each of
these once gave a number (errors computed on one overlapping frame, "no trunk axis")
instead of an explanation. The checks here run in the readers of lab formats
(:mod:`jointbench.evaluation.data.readers`), before anything is calibrated:

* :func:`check_frame_rate`: the median frame interval gives a rate outside
  :data:`SENSOR_RATE_HZ` (sensors) or :data:`GOLD_RATE_HZ` (motion capture); the message
  guesses the unit (milliseconds, frame numbers);
* :func:`check_body_scale`: the median length of the body's segments in the first frames
  is outside :data:`SEGMENT_LENGTH_M`; the message gives the likely factor (x1000: metres
  in a millimetre column);
* :func:`check_facing`: for a camera-space stream (origin at the camera, as Kinect,
  NITE and Azure Kinect report), the body frame built from the points (up from mid-hips
  to mid-shoulders, right from the left to the right hip, forward = up x right) points
  away from the camera: the stream is mirrored (a left-handed frame) or its LEFT and
  RIGHT joints are swapped;
* :func:`check_estimator_inputs`: an estimator that reads the sensor's orientations
  (``Estimator.needs_orientations``) given a recording without them.

Every check raises :class:`~jointbench.types.recordings.RecordingError` (exit code 2 from
the CLI, a failed unit with the message in a study).
"""

from __future__ import annotations

import numpy as np

from jointbench.models.sensors import model_points
from jointbench.types.layout import MODEL_POINTS, SEGMENTS
from jointbench.types.recordings import RecordingError, SensorStream

#: Plausible frame rates, Hz: depth cameras and video pose trackers run at 5-120 Hz;
#: the bounds are wide so that only a unit error trips them.
SENSOR_RATE_HZ = (2.0, 1000.0)
#: Motion-capture systems: 50-2000 Hz usual, some force plates and IMUs faster.
GOLD_RATE_HZ = (2.0, 20000.0)
#: Median body segment length (upper arm, forearm, thigh, shank) in metres that is a
#: human's; children's forearms are ~0.15 m, adults' thighs ~0.45 m.
SEGMENT_LENGTH_M = (0.08, 1.0)
#: Frames at the start used by the scale and facing checks (the calibration's default).
N_CHECK_FRAMES = 8
#: The trunk joint must be at least this far from the origin (metres) for the facing
#: check to mean anything (a camera-space origin is at the camera, metres away).
MIN_CAMERA_DISTANCE_M = 0.5

_INDEX = {name: i for i, name in enumerate(MODEL_POINTS)}


def check_frame_rate(time: np.ndarray, where: str, kind: str = "sensor") -> None:
    """Fail when the median frame interval is not a plausible rate.

    Parameters
    ----------
    time : array, shape (T,)
        Timestamps as read, seconds (strictly increasing).
    where : str
        The file, for the message.
    kind : {"sensor", "gold"}
        Which bounds apply (:data:`SENSOR_RATE_HZ` or :data:`GOLD_RATE_HZ`).

    Raises
    ------
    RecordingError
        With a guess at the unit: milliseconds (interval 5-100 "s"), frame numbers
        (interval 1 "s").
    """
    time = np.asarray(time, float)
    if len(time) < 3:
        return
    dt = float(np.median(np.diff(time)))
    low, high = SENSOR_RATE_HZ if kind == "sensor" else GOLD_RATE_HZ
    rate = 1.0 / dt
    if low <= rate <= high:
        return
    if 0.5 <= dt <= 2.0:
        hint = "time_s looks like frame numbers: give seconds (frame / rate)"
    elif 2.0 < dt <= 1000.0:
        hint = "time_s looks like milliseconds: divide it by 1000"
    elif rate > high:
        hint = "time_s looks like it is in a unit larger than seconds (minutes?)"
    else:
        hint = "time_s must be in seconds"
    raise RecordingError(
        f"{where}: implausible {kind} frame rate {rate:.3g} Hz (median interval {dt:.3g} s; "
        f"expected {low:g}-{high:g} Hz): {hint}"
    )


def check_body_scale(stream: SensorStream, where: str) -> None:
    """Fail when the body's segments in the first frames are not a human's length.

    Parameters
    ----------
    stream : SensorStream
        Positions in metres after reading.
    where : str

    Raises
    ------
    RecordingError
        The median over the limb segments (``skeleton.SEGMENTS``) of their median length
        over the first :data:`N_CHECK_FRAMES` frames is outside :data:`SEGMENT_LENGTH_M`;
        the message gives the power of ten that would make it 0.3 m.
    """
    lengths = _segment_lengths(stream)
    if lengths.size == 0:
        return
    median = float(np.median(lengths))
    low, high = SEGMENT_LENGTH_M
    if low <= median <= high or median == 0.0:
        return
    factor = 10.0 ** round(np.log10(0.3 / median))
    raise RecordingError(
        f"{where}: implausible segment lengths (median upper arm / forearm / thigh / shank "
        f"{median * 1000:.3g} mm, expected {low * 1000:g}-{high * 1000:g} mm): the positions "
        f"look {factor:g} times too {'small' if factor > 1 else 'large'}; check the units "
        "(metres written in _mm columns need multiplying by 1000)"
    )


def check_facing(
    stream: SensorStream, where: str, camera_direction: np.ndarray | None = None
) -> None:
    """Fail when a camera-space stream's subject faces away from the camera.

    Kinect-style trackers report camera space (origin at the camera, subject in front,
    facing it) and track only a subject facing them, so the body's forward axis built
    from the points must point towards the camera. If it points away, the body frame is
    mirrored: the stream's frame is left-handed, or LEFT and RIGHT are swapped (NITE's
    mirror mode, a logger that labels from the camera's point of view).

    Skipped when the trunk joint is within :data:`MIN_CAMERA_DISTANCE_M` of the origin
    (not camera space) or the trunk is not tracked in the first frames.

    Parameters
    ----------
    stream : SensorStream
    where : str
    camera_direction : array, shape (3,), optional
        Direction from the subject towards the camera in the stream's frame, for
        frames whose origin is not the camera (MediaPipe world landmarks: -z). Default:
        camera space, the direction from the trunk joint to the origin.

    Raises
    ------
    RecordingError
    """
    points, tracked = model_points(stream)
    n = min(N_CHECK_FRAMES, len(points))
    need = ["trunk", "r_shoulder", "l_shoulder", "r_hip", "l_hip"]
    idx = [_INDEX[k] for k in need]
    ok = tracked[:n][:, idx].all(axis=1)
    if not ok.any():
        return
    p = np.median(points[:n][ok][:, idx], axis=0)  # (5, 3)
    trunk, rs, ls, rh, lh = p
    if camera_direction is None:
        if np.linalg.norm(trunk) < MIN_CAMERA_DISTANCE_M:
            return
        camera = -trunk
    else:
        camera = np.asarray(camera_direction, float)
    up = 0.5 * (rs + ls) - 0.5 * (rh + lh)
    right = rh - lh
    forward = np.cross(up, right)
    norm = np.linalg.norm(forward) * np.linalg.norm(camera)
    if norm == 0:
        return
    towards_camera = float(forward @ camera) / norm
    if towards_camera < -0.5:
        raise RecordingError(
            f"{where}: the subject faces away from the camera in the body frame built from "
            "the points (forward = up x right): the stream is mirrored (a left-handed frame) "
            "or its LEFT/RIGHT joints are swapped. Un-mirror it before writing: negate x and "
            "swap the LEFT_ and RIGHT_ columns (docs/own-data.md, 'Handedness')"
        )


def check_stream(stream: SensorStream, where: str, camera_space: bool = True) -> None:
    """Every stream check: frame rate, body scale and, in camera space, facing."""
    check_frame_rate(stream.time, where, "sensor")
    check_body_scale(stream, where)
    if camera_space:
        check_facing(stream, where)


def check_estimator_inputs(
    estimator_name: str, needs_orientations: bool, has_orientations: bool, where: str
) -> None:
    """Fail when an estimator that reads the sensor's orientations gets a stream without.

    Parameters
    ----------
    estimator_name : str
    needs_orientations : bool
        ``Estimator.needs_orientations`` of its class.
    has_orientations : bool
        Whether the observations carry segment rotations.
    where : str
        The trial, for the message.

    Raises
    ------
    RecordingError
    """
    if needs_orientations and not has_orientations:
        raise RecordingError(
            f"{where}: estimator {estimator_name!r} needs the sensor's joint orientations and "
            "this recording has none (positions only); use an estimator that reads positions "
            "(geometric, dls-ik, ukf, pf) or a stream with orientation columns"
        )


def _segment_lengths(stream: SensorStream) -> np.ndarray:
    """Median length (metres) of each limb segment tracked in the first frames."""
    points, tracked = model_points(stream)
    n = min(N_CHECK_FRAMES, len(points))
    out = []
    for _segment, joint, distal in SEGMENTS[1:]:
        a, b = _INDEX[joint], _INDEX[distal]
        both = tracked[:n, a] & tracked[:n, b]
        if both.any():
            d = np.linalg.norm(points[:n][both, b] - points[:n][both, a], axis=-1)
            out.append(float(np.median(d)))
    return np.asarray(out)
