"""The particle filter's resampling component: a scheme, a trigger and its threshold."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jointbench.estimators.pf.state import Cloud, logsumexp
from jointbench.estimators.resampling import Scheme, Trigger, always


@dataclass(frozen=True)
class Resampler:
    """When and how to resample a :class:`Cloud`.

    Attributes
    ----------
    scheme : callable
        ``scheme(weights (N,), rng) -> index (N,)``, from
        :data:`jointbench.estimators.resampling.SCHEMES`.
    trigger : callable
        ``trigger(weights (N,), threshold) -> bool``, from ``resampling.TRIGGERS``.
    threshold : float
        The trigger's ESS fraction, in (0, 1] (read by ``"ess"`` only).
    """

    scheme: Scheme
    trigger: Trigger
    threshold: float

    def due(self, weights: np.ndarray) -> bool:
        """Whether the trigger fires on normalised ``weights`` (N,)."""
        return bool(self.trigger(weights, self.threshold))

    def due_for(self, cloud: Cloud) -> bool:
        """:meth:`due` on ``cloud``'s weights, which ``"always"`` does not compute (it
        ignores them, and the partitioned stages ask after every stage)."""
        return self.trigger is always or self.due(cloud.weights())

    def resample(self, cloud: Cloud, rng: np.random.Generator) -> Cloud:
        """``cloud`` resampled by the scheme (weights uniform, ancestry re-indexed)."""
        weights = np.exp(cloud.log_weights - logsumexp(cloud.log_weights))
        weights = weights / weights.sum()
        return cloud.resampled(self.scheme(weights, rng))
