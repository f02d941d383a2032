"""From a sensor stream to the model's 13 points and 9 segments, in the sensor frame.

:func:`model_points` and :func:`sensor_segment_rotations` apply a stream's
:class:`~jointbench.types.sensors.SensorLayout`; the sensor-to-body transform found at
calibration is applied by :func:`jointbench.models.calibration.to_observations`.
"""

from __future__ import annotations

import numpy as np

from jointbench.types.layout import MODEL_POINTS, SEGMENT_NAMES
from jointbench.types.recordings import SensorStream
from jointbench.types.sensors import SensorMappingError

# --- from a sensor stream to the model's points, segments and observations ---------


def model_points(stream: SensorStream) -> tuple[np.ndarray, np.ndarray]:
    """The model's 13 points picked out of a sensor stream, in the sensor frame.

    Parameters
    ----------
    stream : SensorStream
        Positions in metres, sensor frame, with the stream's layout.

    Returns
    -------
    points : array, shape (T, 13, 3)
        ``skeleton.MODEL_POINTS`` order (trunk joint, then ``skeleton.POINTS``), metres,
        sensor frame; NaN where not tracked.
    tracked : array of bool, shape (T, 13)
        Tracked by the sensor and finite.
    """
    layout = stream.layout
    missing = [p for p in MODEL_POINTS if p not in layout.model_points]
    if missing:
        raise SensorMappingError(f"layout {layout.name!r} maps no sensor joint to {missing}")
    idx = [layout.index(layout.model_points[p]) for p in MODEL_POINTS]
    points = np.array(stream.positions[:, idx], dtype=float)
    tracked = np.asarray(stream.tracked[:, idx], bool) & np.all(np.isfinite(points), axis=-1)
    points[~tracked] = np.nan
    return points, tracked


def sensor_segment_rotations(stream: SensorStream) -> np.ndarray | None:
    """The sensor's own global orientation of each model segment, sensor frame.

    Parameters
    ----------
    stream : SensorStream
        Its ``orientations`` are global joint orientations in the sensor frame (readers
        turn NITE's global matrices and Kinect v2's hierarchical ones into these).

    Returns
    -------
    array, shape (T, 9, 3, 3), or None
        ``skeleton.SEGMENT_NAMES`` order; a matrix with any non-finite entry is NaN as a
        whole. None when the stream or its layout has no orientations.
    """
    layout = stream.layout
    if stream.orientations is None or not layout.segment_joints:
        return None
    missing = [s for s in SEGMENT_NAMES if s not in layout.segment_joints]
    if missing:
        raise SensorMappingError(f"layout {layout.name!r} maps no sensor joint to {missing}")
    idx = [layout.index(layout.segment_joints[s]) for s in SEGMENT_NAMES]
    rots = np.array(stream.orientations[:, idx], dtype=float)
    bad = ~np.all(np.isfinite(rots), axis=(-2, -1))
    rots[bad] = np.nan
    return rots
