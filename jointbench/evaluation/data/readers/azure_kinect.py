"""Azure Kinect Body Tracking: the JSON written by the SDK samples' ``offline_processor``.

Format (Azure-Kinect-Samples, ``body-tracking-samples/offline_processor/main.cpp``)::

    {"k4abt_sdk_version": "...", "source_file": "...",
     "joint_names": ["PELVIS", "SPINE_NAVEL", ...],          # 32, k4abt_joint_id_t order
     "bone_list": [["SPINE_CHEST", "SPINE_NAVEL"], ...],
     "frames": [{"frame_id": 0, "timestamp_usec": 1234567, "num_bodies": 1,
                 "bodies": [{"body_id": 1,
                             "joint_positions": [[x, y, z], ...],         # mm, 32
                             "joint_orientations": [[w, x, y, z], ...]}]}]}  # 32

Positions are millimetres in the depth camera's frame (right-handed: x right, y down,
z forward from the camera), orientations absolute unit quaternions in the same frame.
The file carries no confidence level: a joint is tracked wherever its position is
finite (a frame without the chosen body has every joint untracked). ``body_id``
chooses the subject (default: the body of the first frame that has one).
Which segment a joint's orientation follows is an assumption (layout ``AZURE_KINECT``):
the bone the joint starts (``ELBOW_RIGHT``: the forearm).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.evaluation.data.readers._vendor import quaternions_to_matrices
from jointbench.types.recordings import RecordingError, SensorStream
from jointbench.types.sensors import AZURE_KINECT

#: The SDK's documentation spells one joint SPINE_NAVAL; the samples write SPINE_NAVEL.
_ALIASES = {"SPINE_NAVAL": "SPINE_NAVEL"}


def read_azure_kinect_json(
    path: str | Path, *, body_id: int | None = None, checks: bool = True
) -> SensorStream:
    """Read an offline-processor JSON file (module docstring).

    Parameters
    ----------
    path : path
    body_id : int, optional
        The tracked body to read; default the first frame's first body.
    checks : bool
        Run :func:`jointbench.evaluation.data.sanity.check_stream`.

    Returns
    -------
    SensorStream
        Layout ``AZURE_KINECT``; time from ``timestamp_usec`` (seconds); positions
        (T, 32, 3) metres; orientations (T, 32, 3, 3).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RecordingError(f"{path}: not a readable JSON file ({err})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list):
        raise RecordingError(f"{path}: no 'frames' array (not an offline_processor file?)")
    names = [_ALIASES.get(n, n) for n in doc.get("joint_names", AZURE_KINECT.joints)]
    if tuple(names) != AZURE_KINECT.joints:
        raise RecordingError(
            f"{path}: joint_names are not the 32 of Azure Kinect Body Tracking in SDK order"
        )
    frames = doc["frames"]
    if not frames:
        raise RecordingError(f"{path}: no frames")
    if body_id is None:
        body_id = next((f["bodies"][0].get("body_id") for f in frames if f.get("bodies")), None)
        if body_id is None:
            raise RecordingError(f"{path}: no frame has a body")
    n, nj = len(frames), len(AZURE_KINECT.joints)
    time = np.full(n, np.nan)
    positions = np.full((n, nj, 3), np.nan)
    quats = np.full((n, nj, 4), np.nan)
    for i, frame in enumerate(frames):
        try:
            time[i] = float(frame["timestamp_usec"]) * 1e-6
            body = next((b for b in frame.get("bodies", []) if b.get("body_id") == body_id), None)
            if body is None:
                continue
            positions[i] = np.asarray(body["joint_positions"], float).reshape(nj, 3) / 1000.0
            quats[i] = np.asarray(body["joint_orientations"], float).reshape(nj, 4)
        except (KeyError, TypeError, ValueError) as err:
            raise RecordingError(
                f"{path}: frame {i} (frame_id {frame.get('frame_id', '?')}) is malformed: "
                f"{type(err).__name__}: {err}"
            ) from None
    steps = np.flatnonzero(~(np.diff(time) > 0))
    if len(steps):
        raise RecordingError(f"{path}: timestamp_usec does not increase at frame {steps[0] + 1}")
    tracked = np.isfinite(positions).all(axis=-1)
    stream = SensorStream(
        time=time,
        positions=positions,
        tracked=tracked,
        orientations=quaternions_to_matrices(quats),
        layout=AZURE_KINECT,
    )
    if checks:
        sanity.check_stream(stream, str(path))
    return stream
