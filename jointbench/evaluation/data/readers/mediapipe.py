"""MediaPipe BlazePose world landmarks as CSV: 33 points per frame, no orientations.

MediaPipe Pose's ``pose_world_landmarks`` are metres, origin at the midpoint of the
hips, axes those of the image (x to the image's right, y down, z away from the camera:
right-handed); ``visibility`` in [0, 1]. MediaPipe writes no file; this reader takes
one row per frame with ``time_s`` and, per landmark ``name`` of the ``PoseLandmark``
enumeration in lower case (``nose``, ``left_shoulder``, ... ``right_foot_index``),
``name_x``, ``name_y``, ``name_z`` and ``name_visibility`` (the column names are this
reader's; docs/own-data.md). ``left``/``right`` are the subject's own sides (a selfie,
mirrored, video swaps them).

A landmark is tracked where its visibility is at least ``min_visibility`` (default 0.5).
The model's trunk joint, which BlazePose has no landmark for, is added as ``TORSO``:
the mean of both shoulders and both hips (tracked when all four are). With no
orientations, only the estimators that read positions apply (``passthrough`` refuses).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.evaluation.data.readers._vendor import Columns
from jointbench.types.recordings import SensorStream
from jointbench.types.sensors import MEDIAPIPE_POSE

LANDMARKS = MEDIAPIPE_POSE.joints[:-1]  # the 33; the last is the added TORSO
FIELDS = ("x", "y", "z", "visibility")
#: Direction towards the camera in the world-landmark frame (z points away from it).
CAMERA_DIRECTION = np.array([0.0, 0.0, -1.0])
_TORSO_FROM = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")


def read_mediapipe_csv(
    path: str | Path, *, min_visibility: float = 0.5, checks: bool = True
) -> SensorStream:
    """Read BlazePose world landmarks (module docstring).

    Returns
    -------
    SensorStream
        Layout ``MEDIAPIPE_POSE`` (33 landmarks + ``TORSO``); positions (T, 34, 3)
        metres; orientations None.
    """
    path = Path(path)
    cols = Columns(path)
    cols.require([f"{lm}_{f}" for lm in LANDMARKS for f in FIELDS])
    time = cols.time()
    n, nj = len(time), len(MEDIAPIPE_POSE.joints)
    positions = np.full((n, nj, 3), np.nan)
    tracked = np.zeros((n, nj), bool)
    for j, lm in enumerate(LANDMARKS):
        xyz = np.stack([cols.get(f"{lm}_{f}") for f in FIELDS[:3]], axis=-1)
        vis = np.nan_to_num(cols.get(f"{lm}_visibility"), nan=0.0)
        ok = (vis >= min_visibility) & np.isfinite(xyz).all(axis=-1)
        positions[ok, j] = xyz[ok]
        tracked[:, j] = ok
    idx = [MEDIAPIPE_POSE.index(k) for k in _TORSO_FROM]
    torso_ok = tracked[:, idx].all(axis=1)
    torso = MEDIAPIPE_POSE.index("TORSO")
    positions[torso_ok, torso] = positions[torso_ok][:, idx].mean(axis=1)
    tracked[:, torso] = torso_ok
    stream = SensorStream(
        time=time, positions=positions, tracked=tracked, orientations=None, layout=MEDIAPIPE_POSE
    )
    if checks:
        sanity.check_frame_rate(stream.time, str(path), "sensor")
        sanity.check_body_scale(stream, str(path))
        sanity.check_facing(stream, str(path), camera_direction=CAMERA_DIRECTION)
    return stream
