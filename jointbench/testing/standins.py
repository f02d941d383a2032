"""Stand-in estimators and a tiny study document, for tests of the study harness.

The stand-ins cost nothing per frame, so tests of plans, seeds, failures, executors,
resume, the report and the CLI run fast and do not depend on a real estimator's speed.
They are not registered by default: :func:`registered` does it for a block and always
undoes it, so no other test sees them.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.noise import NoiseModel
from jointbench.models.calibration import Calibration
from jointbench.models.skeleton import Skeleton


@dataclass(kw_only=True)
class StillEstimator(Estimator):
    """Test stand-in: the calibration posture at every frame."""

    name: ClassVar[str] = "test-still"

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.theta_ = np.array(calibration.theta0, float)

    def step(self, frame: Frame) -> Estimate:
        return Estimate(state=self.theta_.copy(), diagnostics={"calls": 1.0})


@dataclass(kw_only=True)
class JitterEstimator(Estimator):
    """Test stand-in: the calibration posture plus noise from the unit's generator.

    Parameters
    ----------
    sd : float
        Standard deviation of the noise added to every state component, radians.
    """

    name: ClassVar[str] = "test-jitter"
    sd: float = 0.05

    def check_params(self) -> None:
        if not self.sd >= 0:
            raise ValueError(f"sd must be non-negative, got {self.sd}")

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.theta_ = np.array(calibration.theta0, float)
        self.rng_ = rng

    def step(self, frame: Frame) -> Estimate:
        return Estimate(state=self.theta_ + self.rng_.normal(0.0, self.sd, self.theta_.shape))


@dataclass(kw_only=True)
class BrokenEstimator(Estimator):
    """Test stand-in: fails every recording (its ``reset`` raises ``RuntimeError``)."""

    name: ClassVar[str] = "test-broken"

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        raise RuntimeError("deliberately broken")

    def step(self, frame: Frame) -> Estimate:  # pragma: no cover - never reached
        raise AssertionError


STANDINS: tuple[type[Estimator], ...] = (StillEstimator, JitterEstimator, BrokenEstimator)


@contextmanager
def registered(classes: tuple[type[Estimator], ...] = STANDINS) -> Iterator[None]:
    """Register ``classes`` in the estimator registry for the block, then unregister them.

    Process-pool workers forked inside the block see them too.
    """
    for cls in classes:
        registry.register(cls)
    try:
        yield
    finally:
        for cls in classes:
            registry.unregister(cls.name)


def tiny_study_doc(out: Path, **changes: Any) -> dict[str, Any]:
    """A study document: two 2 s synthetic trials, two seeds, stand-ins and the passthrough.

    Parameters
    ----------
    out : Path
        The study's output directory.
    **changes
        Top-level sections that replace the default ones (``executor={...}``).

    Returns
    -------
    dict
        The document as :func:`jointbench.evaluation.studies.config.parse_study` takes
        it; the stand-ins must be :func:`registered` when it runs.
    """
    doc: dict[str, Any] = {
        "study": {"name": "tiny", "seeds": [0, 1]},
        "data": {
            "source": "synthetic",
            "seed": 5,
            "exercises": ["back-knee", "side-hip"],
            "duration_s": 2.0,
        },
        "estimators": [
            {"name": "test-still"},
            {"name": "test-jitter", "sweep": {"sd": [0.02, 0.1]}},
            {"name": "passthrough"},
        ],
        "comparisons": {"baselines": ["test-still"]},
        "executor": {"name": "serial"},
        "output": {"dir": str(out), "timeseries": 1, "figures": False},
    }
    doc.update(changes)
    return doc
