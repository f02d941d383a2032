"""An estimator defined outside the package runs the public conformance suite, and the
suite catches broken ones.

``MovingAverageGeometric`` is what another package would write: an
:class:`~jointbench.estimators.base.Estimator` dataclass built on public API only (the
geometric estimator and the manifold mean), registered with ``registry.register`` for
this module and unregistered after. It must pass every check of
:mod:`jointbench.testing`. Two deliberately broken estimators show that the checks can
fail: one mutates the calibration, one ignores the seed.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.geometric import GeometricAngles
from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.skeleton import N_DOF, Skeleton
from jointbench.testing import CHECKS, estimator_checks, parametrize_with_checks
from jointbench.testing.checks import (
    check_defaults_do_no_work,
    check_model_not_mutated,
    check_reset_twice_equals_once,
    check_same_seed_same_result,
)
from jointbench.testing.standins import registered


@dataclass(kw_only=True)
class MovingAverageGeometric(Estimator):
    """Geometric joint angles averaged (manifold mean) over the last ``window`` valid frames.

    Parameters
    ----------
    window : int
        Number of frames in the causal mean, at least 1.
    """

    name: ClassVar[str] = "third-party-geometric-mean"
    # A causal mean over w frames lags (w - 1) / 2 frames: one frame (1/30 s) at w = 3.
    # The suite's motion turns a joint at 31 deg/s at most (20 deg amplitude, 4 s period),
    # so the lag costs at most about 1.05 deg per DOF; 1.5 deg leaves room for the mean
    # cutting the curve of the path. Derived from the motion, not from a measured error.
    recovery_tolerance: ClassVar[float] = float(np.deg2rad(1.5))

    window: int = 3

    def check_params(self) -> None:
        if not isinstance(self.window, int) or self.window < 1:
            raise ValueError(f"window must be an integer >= 1, got {self.window!r}")

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        self.inner_ = GeometricAngles()
        self.inner_.reset(model, calibration, noise_model, rng)
        self.recent_: deque[np.ndarray] = deque(maxlen=self.window)

    def step(self, frame: Frame) -> Estimate:
        inner = self.inner_.step(frame)
        diagnostics = dict(inner.diagnostics)
        if inner.valid:
            self.recent_.append(inner.state)
        diagnostics["mean_frames"] = len(self.recent_)
        if not self.recent_:
            return Estimate(
                state=np.full(N_DOF, np.nan), valid=False, partial=True, diagnostics=diagnostics
            )
        state = rotations.weighted_mean(np.stack(self.recent_))
        return Estimate(state=state, partial=inner.partial, diagnostics=diagnostics)


@dataclass(kw_only=True)
class CalibrationMutator(MovingAverageGeometric):
    """Broken on purpose: shifts the calibration's reference posture at every reset."""

    name: ClassVar[str] = "third-party-mutator"

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        calibration.theta0[6] += 0.1  # bends the caller's elbow in place
        super().reset(model, calibration, noise_model, rng)


@dataclass(kw_only=True)
class UnseededJitter(MovingAverageGeometric):
    """Broken on purpose: adds noise from a generator of its own, ignoring the one given."""

    name: ClassVar[str] = "third-party-unseeded"
    expected_failures: ClassVar[dict[str, str]] = {
        "same-seed-same-result": "draws from its own unseeded generator",
        "reset-twice-equals-once": "draws from its own unseeded generator",
    }

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        super().reset(model, calibration, noise_model, rng)
        self.own_rng_ = np.random.default_rng()  # the bug: fresh OS entropy

    def step(self, frame: Frame) -> Estimate:
        e = super().step(frame)
        # 1e-4 rad: far inside every tolerance, so only the determinism checks see it.
        noisy = e.state + self.own_rng_.normal(0.0, 1e-4, N_DOF)
        return Estimate(state=noisy, valid=e.valid, partial=e.partial, diagnostics=e.diagnostics)


THIRD_PARTY = (MovingAverageGeometric, CalibrationMutator, UnseededJitter)


@pytest.fixture(autouse=True, scope="module")
def third_party_registered() -> Iterator[None]:
    """Registered as another package would, for this module only."""
    with registered(THIRD_PARTY):
        yield
    assert not set(registry.names()) & {cls.name for cls in THIRD_PARTY}


@parametrize_with_checks([MovingAverageGeometric(), MovingAverageGeometric(window=1)])
def test_third_party_estimator_passes_the_suite(
    estimator: Estimator, check: Callable[[Estimator], None]
) -> None:
    check(estimator)


# The declared failures run as strict xfails: both must fail for the suite to pass, and
# the other eight checks must pass.
@parametrize_with_checks([UnseededJitter()])
def test_declared_failures_run_as_strict_xfail(
    estimator: Estimator, check: Callable[[Estimator], None]
) -> None:
    check(estimator)


def test_a_mutating_estimator_fails_model_not_mutated() -> None:
    est = CalibrationMutator()
    with pytest.raises(AssertionError):
        check_model_not_mutated(est)
    check_defaults_do_no_work(est)  # the failure is specific to the broken behaviour


def test_an_unseeded_estimator_fails_the_determinism_checks() -> None:
    est = UnseededJitter()
    with pytest.raises(AssertionError, match="states differ under one seed"):
        check_same_seed_same_result(est)
    with pytest.raises(AssertionError, match="run state leaked"):
        check_reset_twice_equals_once(est)
    # The same estimator with a seeded generator passes both.
    check_same_seed_same_result(MovingAverageGeometric())
    check_reset_twice_equals_once(MovingAverageGeometric())


def test_ids_and_marks_follow_the_declarations() -> None:
    mark = parametrize_with_checks([MovingAverageGeometric(), UnseededJitter()]).mark
    argnames, cases = mark.args
    assert argnames == ("estimator", "check")
    ids = [c.id for c in cases]
    assert ids[: len(CHECKS)] == [f"third-party-geometric-mean-{c}" for c in CHECKS]
    assert ids[len(CHECKS) :] == [f"third-party-unseeded-{c}" for c in CHECKS]
    (windowed,) = parametrize_with_checks([MovingAverageGeometric(window=5)]).mark.args[1][:1]
    assert windowed.id == "third-party-geometric-mean(window=5)-defaults-do-no-work"
    xfails = {c.id: m.kwargs for c in cases for m in c.marks if m.name == "xfail"}
    assert xfails == {
        f"third-party-unseeded-{c}": {"reason": r, "strict": True}
        for c, r in UnseededJitter.expected_failures.items()
    }


def test_an_unknown_expected_failure_is_an_error() -> None:
    @dataclass(kw_only=True)
    class Typo(MovingAverageGeometric):
        name: ClassVar[str] = "third-party-typo"
        expected_failures: ClassVar[dict[str, str]] = {"same-seed-same-results": "typo"}

    with pytest.raises(ValueError, match="unknown checks"):
        estimator_checks(Typo())


def test_two_estimators_with_one_id_are_an_error() -> None:
    with pytest.raises(ValueError, match="the id 'third-party-geometric-mean\\(window=2\\)'"):
        parametrize_with_checks([MovingAverageGeometric(window=2)] * 2)
