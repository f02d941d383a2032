"""Calibration: the subject's skeleton, the sensor-to-body frame and the initial state."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jointbench.models.skeleton import Skeleton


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
        None when the sensor gives no orientations.
    n_static : int
        Number of frames used.
    """

    skeleton: Skeleton
    theta0: np.ndarray
    body_R_sensor: np.ndarray
    segment_alignment: np.ndarray | None = None
    n_static: int = 0
