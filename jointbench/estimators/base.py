"""The estimator contract, its typed inputs and results, and the one batch loop.

An estimator is a keyword-only dataclass of hyperparameters (no work in ``__init__``).
``reset(model, calibration, noise_model, rng)`` creates its run state (attributes with a
trailing underscore); ``step(frame)`` consumes one :class:`Frame` and returns an
:class:`Estimate`. :func:`run` is the only loop over a recording: the harness, the
benchmark and the tests all use it.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Mapping
from typing import Any, ClassVar

import numpy as np

from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.params import check_params
from jointbench.models.calibration import Calibration
from jointbench.models.skeleton import Skeleton
from jointbench.types.contract import Estimate, Frame, IntervalMap, Observations, Trajectory

# The contract types are defined in jointbench.types.contract; estimators import them from here.
__all__ = [
    "Estimate",
    "Estimator",
    "Frame",
    "IntervalMap",
    "Observations",
    "Trajectory",
    "run",
    "stream",
]


class Estimator(ABC):
    """Base class of every estimator.

    Subclasses are ``@dataclass(kw_only=True)`` whose fields are the hyperparameters,
    all with defaults, stored unchanged. Class attributes:

    ``name``
        Registry name (``"pf"``, ``"ukf"``...).
    ``recovery_tolerance``
        Largest joint error (radians, RMS over the 19 DOF) allowed on noiseless synthetic
        motion by the conformance suite.
    ``expected_failures``
        Conformance checks this estimator cannot pass, each with the reason.
    """

    name: ClassVar[str] = ""
    recovery_tolerance: ClassVar[float] = 0.05
    expected_failures: ClassVar[Mapping[str, str]] = {}
    #: Whether :func:`stream` yields the estimates :func:`run` returns. An offline
    #: estimator (False: the smoothers ``pf-ffbsi``, ``ukf-rts``) revises earlier frames
    #: from later ones through :meth:`revisions`; a live consumer of :func:`stream` gets
    #: its filtered estimates, not its final ones. The registry lists it.
    online: ClassVar[bool] = True
    #: Whether the estimator reads ``Frame.segment_rotations`` (the sensor's orientations).
    needs_orientations: ClassVar[bool] = False
    #: Run state set by :func:`stream` after ``reset``: the angles a filter reports its
    #: intervals in (None: report none). Deterministic estimators ignore it.
    interval_map_: IntervalMap | None = None

    @property
    def is_online(self) -> bool:
        """Whether this instance's :func:`stream` estimates are final: the class's
        ``online``, unless its hyperparameters make it revise frames (a fixed-lag PF)."""
        return type(self).online

    def get_params(self) -> dict[str, Any]:
        """The hyperparameters, as given."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}

    def check_params(self) -> None:
        """Raise ``ValueError`` naming the hyperparameter when one is out of range.

        The generic check of the fields' declarations (``Literal`` choices and
        :mod:`jointbench.estimators.params` constraints in ``Annotated`` metadata);
        subclasses add only constraints across fields.
        """
        check_params(self)

    @abstractmethod
    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        """Create the run state for one recording. Never mutates ``model``."""

    @abstractmethod
    def step(self, frame: Frame) -> Estimate:
        """Consume one frame. Never raises on a bad frame: it says so in the estimate."""

    def revisions(self) -> Mapping[int, Estimate]:
        """Estimates of earlier frames revised by later ones, by frame index (offline use).

        An offline estimator (the particle filter's fixed-lag smoother) returns new
        :class:`Estimate` objects here instead of changing ones it has returned;
        :func:`run` puts them in place of the streamed ones. Default: none.
        """
        return {}


def stream(
    estimator: Estimator,
    frames: Iterable[Frame],
    calibration: Calibration,
    noise_model: NoiseModel,
    rng: np.random.Generator,
    interval_map: IntervalMap | None = None,
) -> Iterator[Estimate]:
    """Reset ``estimator`` and yield one estimate per frame (online use, flat memory).

    ``interval_map``: the joints and anatomical-angle map a filter reports its intervals
    in (``Estimate.intervals``); None, none. The map is set after ``reset`` and does not
    change the states.
    """
    estimator.check_params()
    estimator.reset(calibration.skeleton, calibration, noise_model, rng)
    estimator.interval_map_ = interval_map
    for frame in frames:
        yield estimator.step(frame)


def run(
    estimator: Estimator,
    observations: Observations,
    calibration: Calibration,
    noise_model: NoiseModel,
    rng: np.random.Generator,
    interval_map: IntervalMap | None = None,
) -> Trajectory:
    """Run ``estimator`` over a whole recording: the one generic batch loop.

    The trajectory holds the streamed estimates with the estimator's
    :meth:`Estimator.revisions` (e.g. fixed-lag smoothed states) in their place; a
    revision without intervals leaves that frame's intervals NaN (the filtered interval
    does not describe the smoothed state). ``interval_map``: see :func:`stream`.
    """
    estimates = list(
        stream(estimator, observations.frames(), calibration, noise_model, rng, interval_map)
    )
    for index, revised in estimator.revisions().items():
        estimates[index] = revised
    return Trajectory.from_estimates(observations.time, estimates)
