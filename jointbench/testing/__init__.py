"""Test support for jointbench and for packages that add estimators to it.

- :func:`parametrize_with_checks` runs the conformance suite (:mod:`.checks`) on any
  estimator, built-in or registered from another package.
- :mod:`.recordings`: the noiseless synthetic recording the checks use, and holes in it.
- :mod:`.standins`: trivial estimators and a tiny study document for harness tests.
- :mod:`.study_outputs`: two study output folders hold the same results.
- :mod:`.filters`: a reset particle filter's components, for the compiled paths' tests.
- :mod:`.linear_gaussian`: a random linear-Gaussian problem, its Kalman filter and RTS
  smoother (the closed form the UKF and its smoother are tested against).

Nothing else in the package imports this one (it sits on top of the layers), and it does
not import pytest until :func:`parametrize_with_checks` is called.
"""

from jointbench.testing.checks import CHECKS, COST_CAPS, estimator_checks
from jointbench.testing.parametrize import parametrize_with_checks
from jointbench.testing.recordings import (
    RATE_HZ,
    noiseless_recording,
    smooth_motion,
    state_error_rms,
    with_missing,
)

__all__ = [
    "CHECKS",
    "COST_CAPS",
    "RATE_HZ",
    "estimator_checks",
    "noiseless_recording",
    "parametrize_with_checks",
    "smooth_motion",
    "state_error_rms",
    "with_missing",
]
