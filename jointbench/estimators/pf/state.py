"""The particle filter's run state: one object holding the cloud, its log-weights and ancestry.

:class:`Cloud` is immutable: every stage of a frame (propagation, weighting, resampling)
returns a new one, so nothing a caller holds is rewritten behind its back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from jointbench.estimators.motion import ParticleState
from jointbench.estimators.resampling import effective_sample_size


def logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` of a 1-D array, safe for ``-inf`` entries.

    Equal to ``scipy.special.logsumexp`` on 1-D input; ten times cheaper per call, and
    the filter calls it several times per frame.
    """
    a = np.asarray(a)
    top = float(a.max())  # the methods: the same reductions without the dispatch
    if not np.isfinite(top):
        return top
    return top + float(np.log(np.exp(a - top).sum()))


def log_weights_ess(log_weights: np.ndarray) -> float:
    """Effective sample size of log-weights (any normalisation), in [1, N].

    :func:`jointbench.estimators.resampling.effective_sample_size` of the weights
    shifted by their largest log-weight (so none overflows); 1 when every weight is 0.
    """
    top = np.asarray(log_weights).max()
    if not np.isfinite(top):
        return 1.0
    return effective_sample_size(np.exp(log_weights - top))


@dataclass(frozen=True)
class Cloud:
    """The weighted particle cloud at one point of a frame.

    Attributes
    ----------
    particles : ParticleState
        N particles' postures, shape (N, 19), radians (and velocities, if the motion
        model carries them).
    log_weights : array, shape (N,)
        Normalised log-weights (``logsumexp`` 0).
    ancestry : tuple of arrays, each shape (N, 19)
        The postures of each particle's ancestors over the last frames, oldest first
        (empty without fixed-lag smoothing); re-indexed at every resampling.
    """

    particles: ParticleState
    log_weights: np.ndarray
    ancestry: tuple[np.ndarray, ...] = ()

    def __len__(self) -> int:
        return len(self.log_weights)

    @classmethod
    def uniform(cls, particles: ParticleState) -> Cloud:
        """``particles`` with equal weights and no ancestry."""
        n = len(particles)
        return cls(particles, np.full(n, -np.log(n)))

    def with_particles(self, particles: ParticleState) -> Cloud:
        """The same weights and ancestry on moved particles."""
        # the constructor, not dataclasses.replace: called several times per stage
        return Cloud(particles, self.log_weights, self.ancestry)

    def with_log_weights(self, log_weights: np.ndarray) -> Cloud:
        """The same particles with new (normalised) log-weights."""
        return Cloud(self.particles, log_weights, self.ancestry)

    def weights(self) -> np.ndarray:
        """Normalised weights, shape (N,), summing to 1."""
        weights = np.exp(self.log_weights)
        return weights / weights.sum()

    def ess(self) -> float:
        """Effective sample size of the weights, in [1, N]."""
        return log_weights_ess(self.log_weights)

    def resampled(self, index: np.ndarray, taken: ParticleState | None = None) -> Cloud:
        """The particles (and their ancestries) at ``index``, with equal weights.

        ``taken``: ``self.particles.take(index)`` when the caller has it already (a
        compiled stage gathers the rows in its call).
        """
        n = len(self)
        ancestry = tuple(past[index] for past in self.ancestry)
        particles = self.particles.take(index) if taken is None else taken
        return Cloud(particles, np.full(n, -np.log(n)), ancestry)

    def remembering(self, lag: int) -> Cloud:
        """This frame's postures appended to the ancestry, at most ``lag`` frames kept."""
        if lag == 0:
            return self
        ancestry = (*self.ancestry, self.particles.thetas.copy())[-lag:]
        return replace(self, ancestry=ancestry)
