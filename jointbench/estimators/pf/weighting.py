"""How the particle filter applies a stage's likelihood: in one pass, or annealed in layers.

:class:`OnePass` multiplies the weights by ``g`` (the paper). :class:`AdaptiveAnnealing`
applies ``g^Δβ_1, g^Δβ_2, ...`` with ``Σ Δβ = 1`` (Deutscher, Blake & Reid 2000,
"Articulated body motion capture by annealed particle filtering", CVPR), each ``Δβ`` the
largest keeping the ESS at a target (:func:`tempering_increment`), resampling and
diffusing the particles between layers.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from jointbench.estimators.pf.proposals import Stage
from jointbench.estimators.pf.resampler import Resampler
from jointbench.estimators.pf.state import Cloud, log_weights_ess, logsumexp

#: ``log_g(stage, thetas (N, 19)) -> (N,)``: the stage's log-likelihood of this frame.
StageLogG = Callable[[Stage, np.ndarray], np.ndarray]
#: ``jitter(cloud, dofs, scale, rng) -> cloud``: the layer diffusion on ``dofs``.
Jitter = Callable[[Cloud, np.ndarray, float, np.random.Generator], Cloud]


class Weighed(NamedTuple):
    """A stage's weighting: the cloud, the log-likelihood increment and its bookkeeping."""

    cloud: Cloud
    increment: float
    layers: int
    ess_min: float
    resampled: bool


def tempering_increment(
    log_weights: np.ndarray, log_g: np.ndarray, remaining: float, target_ess: float
) -> float:
    """The largest exponent step ``Δβ <= remaining`` whose weights keep ESS >= target.

    Adaptive tempering (Jasra, Stephens, Doucet & Tsagaris 2011, "Inference for Lévy-
    driven stochastic volatility models via adaptive sequential Monte Carlo", Scand. J.
    Stat. 38: the ESS-bisection rule): the weights ``w ∝ W g^Δβ`` are found by bisection
    on ``Δβ`` so that their ESS is ``target_ess`` (a count); the full ``remaining`` is
    taken when even it keeps the ESS above the target.

    Parameters
    ----------
    log_weights : array, shape (N,)
        Current normalised log-weights.
    log_g : array, shape (N,)
        Log-likelihood of each particle (``-inf`` allowed).
    remaining : float
        ``1 - β`` so far, in (0, 1].
    target_ess : float
        In particles, in [1, N].

    Returns
    -------
    float
        In (0, remaining].
    """
    if log_weights_ess(log_weights + remaining * log_g) >= target_ess:
        return remaining
    lo, hi = 0.0, remaining
    for _ in range(30):  # 2^-30 of the exponent: far below any effect on the weights
        mid = 0.5 * (lo + hi)
        if log_weights_ess(log_weights + mid * log_g) >= target_ess:
            lo = mid
        else:
            hi = mid
    return max(lo, 1e-6 * remaining)


@dataclass(frozen=True)
class OnePass:
    """``log w += log g`` once, normalised (the paper's weighting).

    Attributes
    ----------
    track_ess : bool
        Compute each stage's ESS (``Weighed.ess_min``). Only the ``ess_min`` diagnostic
        reads it, so the paper's filter (which does not report it) skips it: an output
        only cost of about 10 µs a frame (issue 16); without it ``ess_min`` is ``inf``.
    """

    track_ess: bool = True

    def weigh(
        self,
        stage: Stage,
        cloud: Cloud,
        log_g: StageLogG,
        rng: np.random.Generator,
    ) -> Weighed:
        """Weigh ``cloud`` by the stage's likelihood; prior weights kept if all are 0."""
        return self.weighed(cloud, cloud.log_weights + log_g(stage, cloud.particles.thetas))

    def weighed(self, cloud: Cloud, unnormalised: np.ndarray) -> Weighed:
        """:meth:`weigh` from ``cloud.log_weights + log_g`` (N,) already summed (by a
        compiled call that computed ``log_g``: ``pf.fused_joint``)."""
        total = logsumexp(unnormalised)
        if not np.isfinite(total):  # every particle impossible: keep the prior weights
            return Weighed(cloud, -np.inf, 1, np.inf, False)
        weighed = cloud.with_log_weights(unnormalised - total)
        ess = weighed.ess() if self.track_ess else np.inf
        return Weighed(weighed, float(total), 1, ess, False)


@functools.cache
def _weighing():
    """:mod:`jointbench.models.kernels.weighing`, imported on first use (numba compiles
    then) and looked up once (a per-call import costs microseconds; five calls a frame)."""
    from jointbench.models.kernels import weighing

    return weighing


@dataclass(frozen=True)
class CompiledOnePass:
    """:class:`OnePass` by the compiled kernel, and fused with systematic resampling.

    The numba backend's weighting of the partitioned stages
    (:func:`jointbench.models.kernels.weighing.weigh`): the same log-weights, increment
    and ESS to rounding (about 1e-15 relative), and with :meth:`weigh_resample` the
    indices of systematic resampling from the same one ``rng.random()``, in one call
    instead of a dozen numpy ones per stage (issue 16). Numpy's SIMD ``exp`` and pairwise
    sums are not matched bit for bit, so an ancestor can differ where a position falls
    within rounding of a cumulative weight: the random stream of the filters that use it
    is not the numpy path's.
    """

    def weigh(
        self,
        stage: Stage,
        cloud: Cloud,
        log_g: StageLogG,
        rng: np.random.Generator,
    ) -> Weighed:
        """Weigh ``cloud`` by the stage's likelihood; prior weights kept if all are 0."""
        return self._weigh(stage, cloud, log_g, None)[0]

    def weigh_resample(
        self,
        stage: Stage,
        cloud: Cloud,
        log_g: StageLogG,
        rng: np.random.Generator,
    ) -> tuple[Weighed, Cloud]:
        """:meth:`weigh`, then systematic resampling (one ``rng.random()``, as the
        ``"systematic"`` scheme draws after the weighing).

        Returns
        -------
        Weighed
            The weighted cloud (before resampling) and its bookkeeping.
        Cloud
            Resampled: equal weights, ancestry re-indexed.
        """
        u = rng.random()
        weighed, index = self._weigh(stage, cloud, log_g, u)
        if index is None:  # every particle impossible: resample the prior weights
            from jointbench.models.kernels import resampling as resampling_kernels

            index = resampling_kernels.systematic_index(cloud.weights(), u)
        return weighed, weighed.cloud.resampled(index)

    @staticmethod
    def _weigh(
        stage: Stage, cloud: Cloud, log_g: StageLogG, u: float | None
    ) -> tuple[Weighed, np.ndarray | None]:
        g = log_g(stage, cloud.particles.thetas)
        total, log_weights, ess, index = _weighing().weigh(cloud.log_weights, g, u)
        if not np.isfinite(total):
            return Weighed(cloud, -np.inf, 1, np.inf, False), None
        return Weighed(cloud.with_log_weights(log_weights), total, 1, ess, False), index


@dataclass(frozen=True)
class AdaptiveAnnealing:
    """Up to ``layers`` likelihood layers, each keeping the ESS at ``ess`` × N.

    Attributes
    ----------
    layers : int
        Most layers per stage, >= 2; the last takes whatever exponent remains.
    ess : float
        Target ESS of each layer as a fraction of the particles, in (0, 1).
    jitter_scale : float
        Layer diffusion as a multiple of the step SDs, times ``sqrt(1 - β)``.
    resampler : Resampler
        Resamples between layers (its trigger is not consulted: always).
    jitter : callable
        ``(cloud, dofs, scale, rng) -> cloud``, the diffusion (clamped to the ranges):
        :class:`jointbench.estimators.pf.proposals.Diffusion`.
    """

    layers: int
    ess: float
    jitter_scale: float
    resampler: Resampler
    jitter: Jitter

    def weigh(
        self,
        stage: Stage,
        cloud: Cloud,
        log_g: StageLogG,
        rng: np.random.Generator,
    ) -> Weighed:
        """Weigh ``cloud`` in layers; see the module docstring."""
        g = log_g(stage, cloud.particles.thetas)
        beta, layers, increment, ess_min, resampled = 0.0, 0, 0.0, np.inf, False
        while True:
            layers += 1
            remaining = 1.0 - beta
            if layers >= self.layers:
                step = remaining
            else:
                target = self.ess * len(cloud)
                step = tempering_increment(cloud.log_weights, g, remaining, target)
            unnormalised = cloud.log_weights + step * g
            total = logsumexp(unnormalised)
            if not np.isfinite(total):  # every particle impossible: keep the prior weights
                return Weighed(cloud, -np.inf, layers, ess_min, resampled)
            cloud = cloud.with_log_weights(unnormalised - total)
            increment, beta = increment + float(total), beta + step
            ess_min = min(ess_min, cloud.ess())
            if layers >= self.layers or beta >= 1.0 - 1e-12:
                return Weighed(cloud, increment, layers, ess_min, resampled)
            cloud = self.resampler.resample(cloud, rng)
            resampled = True
            scale = self.jitter_scale * np.sqrt(1 - beta)
            cloud = self.jitter(cloud, stage.partition.dofs, scale, rng)
            g = log_g(stage, cloud.particles.thetas)
