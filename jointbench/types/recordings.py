"""The trial type: a sensor stream, its gold standard and metadata, validated once.

Readers (:mod:`jointbench.evaluation.data.readers`) and the synthetic generator
(:mod:`jointbench.evaluation.data.synthetic`) build these; everything downstream trusts them.
Shared by every layer, so it sits at the top of the package.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from jointbench.types.errors import RecordingError
from jointbench.types.layout import N_DOF
from jointbench.types.sensors import SensorLayout


@dataclass(frozen=True)
class SensorStream:
    """What the depth camera's middleware reported, time first.

    Attributes
    ----------
    time : array, shape (T,)
        Seconds, strictly increasing.
    positions : array, shape (T, J, 3)
        Metres, sensor frame; NaN where not tracked.
    tracked : array of bool, shape (T, J)
    orientations : array, shape (T, J, 3, 3), or None
        The sensor's global joint orientations (sensor frame), NaN where missing.
    layout : SensorLayout
    """

    time: np.ndarray
    positions: np.ndarray
    tracked: np.ndarray
    orientations: np.ndarray | None
    layout: SensorLayout

    def __post_init__(self) -> None:
        t, j = len(self.time), len(self.layout.joints)
        if self.positions.shape != (t, j, 3):
            raise RecordingError(f"positions must be ({t}, {j}, 3), got {self.positions.shape}")
        if self.tracked.shape != (t, j):
            raise RecordingError(f"tracked must be ({t}, {j}), got {self.tracked.shape}")
        if self.orientations is not None and self.orientations.shape != (t, j, 3, 3):
            raise RecordingError(
                f"orientations must be ({t}, {j}, 3, 3), got {self.orientations.shape}"
            )
        if t and np.any(np.diff(self.time) <= 0):
            raise RecordingError("sensor timestamps must be strictly increasing")

    @property
    def rate(self) -> float:
        """Mean frame rate in Hz (0 for fewer than two frames)."""
        if len(self.time) < 2:
            return 0.0
        return float((len(self.time) - 1) / (self.time[-1] - self.time[0]))


#: Gold-standard angle conventions jointbench knows how to compare.
#: "jointbench": CONVENTIONS.md (ISB Z-X'-Y'', flexion/adduction/internal rotation +,
#: left mirrored). "plug-in-gait": Vicon Plug-in-Gait output; see the UI-PRMD reader
#: for how it maps.
GOLD_CONVENTIONS = ("jointbench", "plug-in-gait")


@dataclass(frozen=True)
class GoldStandard:
    """The motion-capture reference, on its own time base.

    Attributes
    ----------
    time : array, shape (Tg,)
        Seconds, strictly increasing, on the gold standard's clock (not synchronised).
    rotations : dict[str, array (Tg, 3, 3)]
        Full joint relative rotations ``proximalRdistal`` in body axes, for joints in
        ``skeleton.JOINT_NAMES``. Empty when only angles are known.
    angles : dict[str, array (Tg, 3)]
        Anatomical angles (flexion, abduction, rotation) in radians, per joint name
        (``r_hip``, ``l_knee``...), NaN where a component is not given.
    convention : str
        One of ``GOLD_CONVENTIONS``: how ``angles`` are defined.
    markers : dict[str, array (Tg, 3)]
        Raw motion-capture marker positions in metres, in the capture system's own lab
        frame (the reader says which), NaN where a marker dropped out. Empty when the
        source has none. Not used for scoring; there for checks and custom models.
    """

    time: np.ndarray
    rotations: dict[str, np.ndarray] = field(default_factory=dict)
    angles: dict[str, np.ndarray] = field(default_factory=dict)
    convention: str = "jointbench"
    markers: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        tg = len(self.time)
        if self.convention not in GOLD_CONVENTIONS:
            raise RecordingError(
                f"unknown gold-standard convention {self.convention!r}; known: {GOLD_CONVENTIONS}"
            )
        for k, v in self.rotations.items():
            if v.shape != (tg, 3, 3):
                raise RecordingError(f"gold rotation {k} must be ({tg}, 3, 3), got {v.shape}")
        for k, v in self.angles.items():
            if v.shape != (tg, 3):
                raise RecordingError(f"gold angles {k} must be ({tg}, 3), got {v.shape}")
        for k, v in self.markers.items():
            if v.shape != (tg, 3):
                raise RecordingError(f"marker {k} must be ({tg}, 3), got {v.shape}")
        if tg and np.any(np.diff(self.time) <= 0):
            raise RecordingError("gold-standard timestamps must be strictly increasing")

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.rotations) | set(self.angles)))


@dataclass(frozen=True)
class TrialMeta:
    subject: str
    exercise: str
    repetition: int = 1
    side: str = "right"  # the side doing the exercise: "right", "left" or "both"
    source: str = ""  # file or generator that produced the trial


class BodyModel(Protocol):
    """What a trial's ground truth says of the body: :class:`jointbench.models.skeleton.Skeleton`
    satisfies it (the types layer names no model class)."""

    segment_lengths: Mapping[str, float]
    attachments: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class GroundTruth:
    """What a synthetic trial was made from: known exactly, so tests can compare.

    Attributes
    ----------
    states : array, shape (T, 19)
        The true state at each sensor frame (``skeleton.DOF_NAMES`` order, radians).
    skeleton : BodyModel
        The true body model (segment lengths, trunk attachments).
    sensor_R_body : array, shape (3, 3)
        The subject's body axes in the sensor frame at the start (``sensor_R_body @ v_body
        = v_sensor``).
    gold_lag : float
        Seconds: the gold standard's clock reads ``t + gold_lag`` at sensor time ``t``.
    """

    states: np.ndarray
    skeleton: BodyModel
    sensor_R_body: np.ndarray
    gold_lag: float = 0.0

    def __post_init__(self) -> None:
        if self.states.ndim != 2 or self.states.shape[1] != N_DOF:
            raise RecordingError(f"true states must be (T, {N_DOF}), got {self.states.shape}")
        if np.shape(self.sensor_R_body) != (3, 3):
            raise RecordingError("sensor_R_body must be 3x3")


@dataclass(frozen=True)
class Trial:
    """One recording: sensor stream, gold standard (optional) and metadata.

    ``truth`` is set only by the synthetic generator (:class:`GroundTruth`, aligned with
    the sensor frames); recorded trials have None.
    """

    id: str
    sensor: SensorStream
    gold: GoldStandard | None
    meta: TrialMeta
    truth: GroundTruth | None = None

    def __post_init__(self) -> None:
        if self.truth is not None and len(self.truth.states) != len(self.sensor.time):
            raise RecordingError(
                f"trial {self.id}: {len(self.truth.states)} true states for "
                f"{len(self.sensor.time)} sensor frames"
            )
