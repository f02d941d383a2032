"""The particle filter's output stage: the filtered estimates, or fixed-lag smoothed ones.

Kitagawa (1996), "Monte Carlo filter and smoother for non-Gaussian nonlinear state space
models", JCGS 5(1), section 4.1: each particle carries its ancestry of the last ``lag``
frames (:attr:`jointbench.estimators.pf.state.Cloud.ancestry`, re-indexed at every
resampling), and the estimate of frame ``s`` is the weighted mean at frame ``t`` of the
particles' ancestors at ``s``, for ``t`` up to ``s + lag``.

The smoother never touches an :class:`Estimate` it has seen (they are frozen): it keeps
its own revised copies, new objects, which :meth:`FixedLagSmoother.revisions` hands to
:func:`jointbench.estimators.base.run` (through ``Estimator.revisions``) to assemble the
trajectory. A live consumer of :func:`jointbench.estimators.base.stream` gets the
filtered estimates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from jointbench.estimators.pf.state import Cloud
from jointbench.types.contract import Estimate


class NoSmoothing:
    """The filter's own estimates (lag 0)."""

    lag = 0

    def revise(self, frame: int, cloud: Cloud, weights: np.ndarray) -> None:
        """Nothing to revise."""

    def emitted(self, frame: int, estimate: Estimate) -> None:
        """Nothing to remember."""

    def revisions(self) -> Mapping[int, Estimate]:
        """No revised estimates."""
        return {}


class FixedLagSmoother:
    """Fixed-lag smoothing of the state (covariance and diagnostics stay filtered).

    Parameters
    ----------
    lag : int
        Frames, >= 1.
    weighted_mean : callable
        ``(thetas (N, 19), weights (N,)) -> (19,)``: the backend's manifold mean.
    """

    def __init__(self, lag: int, weighted_mean: Callable[[np.ndarray, np.ndarray], np.ndarray]):
        self.lag = int(lag)
        self.weighted_mean = weighted_mean
        self._filtered: dict[int, Estimate] = {}  # the last ``lag`` frames' own estimates
        self._revised: dict[int, Estimate] = {}

    def revise(self, frame: int, cloud: Cloud, weights: np.ndarray) -> None:
        """Re-estimate the frames of ``cloud``'s ancestry from frame ``frame``'s weights.

        Parameters
        ----------
        frame : int
            Index of the current frame.
        cloud : Cloud
            Its ``ancestry`` holds frames ``frame - len(ancestry)`` to ``frame - 1``.
        weights : array, shape (N,)
            The current frame's normalised weights.
        """
        first = frame - len(cloud.ancestry)
        for k, past in enumerate(cloud.ancestry):
            filtered = self._filtered[first + k]
            state = np.array(self.weighted_mean(past, weights), dtype=float)
            self._revised[first + k] = dataclasses.replace(filtered, state=state)

    def emitted(self, frame: int, estimate: Estimate) -> None:
        """Remember frame ``frame``'s filtered estimate while it can still be revised."""
        self._filtered[frame] = estimate
        self._filtered.pop(frame - self.lag, None)

    def revisions(self) -> Mapping[int, Estimate]:
        """The revised estimates so far, by frame index (new objects)."""
        return dict(self._revised)
