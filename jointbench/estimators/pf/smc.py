"""One frame of the particle filter, from its components (the generic SMC step).

The components come by role, as ``particles`` separates the Feynman–Kac model from the
SMC algorithm and Stone Soup passes predictors, updaters and resamplers in:

``stages``
    The partitions weighed in turn, each with the motion model restricted to its DOFs
    (one stage, the whole body, unless partitioned sampling).
``proposal``
    :class:`~jointbench.estimators.pf.proposals.Bootstrap` or ``FitMixture`` (with the
    range-of-motion trimming inside).
``likelihood``
    A :class:`~jointbench.estimators.pf.likelihood.StageLikelihood`.
``weighting``
    :class:`~jointbench.estimators.pf.weighting.OnePass` or ``AdaptiveAnnealing``.
``resampler``
    :class:`~jointbench.estimators.pf.resampler.Resampler`.
``smoother``
    The output stage (:mod:`jointbench.estimators.pf.smoothing`).
``backend``
    The kernels (:mod:`jointbench.estimators.pf.backend`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from jointbench.estimators.pf.backend import Backend
from jointbench.estimators.pf.fused_joint import FusedJoint
from jointbench.estimators.pf.fused_stage import FusedStage
from jointbench.estimators.pf.likelihood import StageLikelihood
from jointbench.estimators.pf.proposals import Bootstrap, Stage
from jointbench.estimators.pf.resampler import Resampler
from jointbench.estimators.pf.smoothing import FixedLagSmoother, NoSmoothing
from jointbench.estimators.pf.state import Cloud
from jointbench.estimators.pf.weighting import AdaptiveAnnealing, CompiledOnePass, OnePass
from jointbench.estimators.resampling import effective_sample_size


class FrameResult(NamedTuple):
    """What one frame produced: the next cloud, the estimate's pieces and diagnostics."""

    cloud: Cloud
    mean: np.ndarray
    covariance: np.ndarray | None
    diagnostics: dict[str, float]
    #: The weighted cloud ``mean`` was computed from (before the frame's last resampling):
    #: the posterior the per-angle intervals describe.
    weighted: Cloud | None = None


@dataclass(frozen=True)
class Components:
    """The particle filter's components for one run (built by the facade's ``reset``)."""

    stages: tuple[Stage, ...]
    proposal: Bootstrap
    likelihood: StageLikelihood
    weighting: OnePass | CompiledOnePass | AdaptiveAnnealing
    resampler: Resampler
    smoother: NoSmoothing | FixedLagSmoother
    backend: Backend
    covariance: bool
    report_stages: bool
    #: Weigh and resample the stages before the last in one compiled call
    #: (``CompiledOnePass.weigh_resample``; the facade sets it for a compiled
    #: ``weighting`` with systematic resampling at every stage).
    fused_stages: bool = False
    #: Each observed partitioned stage's proposal, weighing and resampling in one
    #: compiled call (the same numbers; set with ``fused_stages`` when the proposal's
    #: walk is compiled and the likelihood point-wise: ``pf.fused_stage``).
    fused_stage: FusedStage | None = None
    #: The paper's filter's observed frame proposed and weighed in one call of its two
    #: kernels (the same numbers; set for compiled joint sampling with the attitude box, the
    #: full-Σy Gaussian and one-pass weighting: ``pf.fused_joint``).
    fused_joint: FusedJoint | None = None


def smc_step(
    c: Components,
    cloud: Cloud,
    frame: int,
    y: np.ndarray,
    mask: np.ndarray,
    last_estimate: np.ndarray,
    rng: np.random.Generator,
) -> FrameResult:
    """Propagate, weigh, estimate and resample one frame.

    Parameters
    ----------
    c : Components
    cloud : Cloud
        After the previous frame.
    frame : int
        This frame's index in the recording (for the smoother).
    y : array, shape (36,)
        Metres; NaN where not observed.
    mask : array of bool, shape (36,)
        Observed coordinates.
    last_estimate : array, shape (19,)
        The previous frame's estimate (the fit's warm start).
    rng : numpy.random.Generator

    Returns
    -------
    FrameResult
    """
    observed = bool(mask.any())
    context = c.proposal.prepare(y, mask, last_estimate)
    whole_body = len(c.stages) == 1

    def log_g(stage: Stage, thetas: np.ndarray) -> np.ndarray:
        return c.likelihood.stage_log_g(stage.partition, whole_body, thetas, y, mask)

    increment, clamped, layers, injected = 0.0, 0, 0, 0
    ess_min, resampled = np.inf, False
    stages = c.stages
    if c.fused_stage is not None and observed:
        # every stage in one compiled call (issue 16, round 4; the same numbers)
        done_frame = c.fused_stage.frame(stages, cloud, rng, context, y, mask)
        if done_frame is not None:
            cloud = done_frame.cloud
            clamped, injected = done_frame.clamped, done_frame.injected
            increment, layers = 0.0 + done_frame.increment, done_frame.layers
            ess_min, resampled = done_frame.ess_min, True
            stages = ()
    if c.fused_joint is not None and observed:
        # the whole-state walk and its weighing in one call of their kernels (round 4)
        joint = c.fused_joint.step(cloud, rng, y, mask)
        if joint is not None:
            weighed = joint.weighed
            cloud = weighed.cloud
            clamped, increment, layers = joint.clamped, 0.0 + weighed.increment, weighed.layers
            ess_min, resampled = min(ess_min, weighed.ess_min), weighed.resampled
            stages = ()
    for k, stage in enumerate(stages):
        last = k == len(c.stages) - 1
        if c.fused_stage is not None and observed:
            done = c.fused_stage.step(stage, cloud, rng, context, y, mask, not last)
            if done is not None:  # the weighing and (before the last) resampling in it
                cloud = done.cloud
                clamped += done.clamped
                injected += done.injected
                increment += done.weighed.increment
                layers += done.weighed.layers
                ess_min = min(ess_min, done.weighed.ess_min)
                resampled |= not last
                continue
        proposed = c.proposal.propose(stage, cloud.particles, rng, context)
        cloud = cloud.with_particles(proposed.particles)
        clamped += proposed.clamped
        injected += proposed.injected
        if not observed:
            continue
        fuse = c.fused_stages and k < len(c.stages) - 1
        if fuse:
            weighed, cloud = c.weighting.weigh_resample(stage, cloud, log_g, rng)
        else:
            weighed = c.weighting.weigh(stage, cloud, log_g, rng)
            cloud = weighed.cloud
        increment += weighed.increment
        layers += weighed.layers
        ess_min = min(ess_min, weighed.ess_min)
        resampled |= weighed.resampled or fuse
        if not fuse and k < len(c.stages) - 1 and c.resampler.due_for(cloud):
            cloud = c.resampler.resample(cloud, rng)
            resampled = True
    weights = cloud.weights()
    ess = effective_sample_size(weights)
    thetas = cloud.particles.thetas
    mean, cov = c.backend.estimate(thetas, weights, c.covariance)
    c.smoother.revise(frame, cloud, weights)
    weighted = cloud
    if observed and c.resampler.due(weights):
        cloud = c.resampler.resample(cloud, rng)
        resampled = True
    cloud = cloud.remembering(c.smoother.lag)
    diagnostics = {"ess": ess, "log_likelihood": increment, "resampled": resampled}
    diagnostics["clamped"] = clamped
    if c.report_stages:
        diagnostics["ess_min"] = ess if not np.isfinite(ess_min) else min(ess_min, ess)
        diagnostics["layers"] = layers
        diagnostics["fit_injected"] = injected
    return FrameResult(cloud, mean, cov, diagnostics, weighted)
