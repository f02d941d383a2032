"""A partitioned stage's proposal, weighing and resampling by one compiled call (issue 16).

The compiled partitioned filters (``pf-real``, ``pf-partitioned``: the random walk
trimmed by rejection in anatomical angles, the point-wise likelihood with the compiled
FK, :class:`~jointbench.estimators.pf.weighting.CompiledOnePass` with systematic
resampling after every stage) spent most of a stage in the Python between its kernels.
:class:`FusedStage` runs the stage through
:func:`jointbench.models.kernels.stage.stage_step` instead: the same kernels, draws and
order, so the same particles, weights, ancestors and random stream bit for bit as
``Bootstrap``/``FitMixture.propose`` followed by ``CompiledOnePass.weigh`` or
``weigh_resample`` (``tests/test_pf_proposal_kernels.py`` runs both).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from jointbench.estimators.motion import ParticleState
from jointbench.estimators.pf.backend import StageBox
from jointbench.estimators.pf.likelihood import Pointwise
from jointbench.estimators.pf.proposals import Bootstrap, FitMixture, Stage
from jointbench.estimators.pf.state import Cloud
from jointbench.estimators.pf.weighting import Weighed


@functools.cache
def _stage_kernels():
    """:mod:`jointbench.models.kernels.stage`, looked up once (numba compiles on use)."""
    from jointbench.models.kernels import stage

    return stage


@functools.cache
def _systematic_index():
    from jointbench.models.kernels.resampling import systematic_index

    return systematic_index


class FusedResult(NamedTuple):
    """A fused stage: its weighing, the cloud after it, and the proposal's counts."""

    weighed: Weighed
    cloud: Cloud
    clamped: int
    injected: int


@dataclass(frozen=True)
class FusedStage:
    """One compiled call per partitioned stage (see the module docstring).

    Attributes
    ----------
    proposal : Bootstrap
        ``Bootstrap`` or ``FitMixture`` with a ``fused_walk`` trimming in anatomical
        angles (the facade builds this component only then).
    likelihood : Pointwise
        The compiled point-wise likelihood.
    """

    proposal: Bootstrap
    likelihood: Pointwise
    #: Per (stage, tracking pattern): what a stage's call takes that does not change from
    #: frame to frame (a run has five stages and a few patterns; bounded below).
    _fixed: dict = field(default_factory=dict, compare=False, repr=False)

    def _stage_arguments(self, stage: Stage, mask: np.ndarray) -> tuple | None:
        key = (stage.partition.name, mask.tobytes())
        hit = self._fixed.get(key)
        if hit is not None:
            return hit
        trimming = self.proposal.trimming
        box = trimming.for_dofs(stage.partition.dofs)
        if not isinstance(box, StageBox):
            return None
        terms = self.likelihood.fused_terms(stage.partition, False, mask)
        if terms is None:
            return None
        rom = box.rom
        step_sd = np.ascontiguousarray(self.proposal.noise_model.step_sd, dtype=np.float64)
        fit_scale = step_sd
        if isinstance(self.proposal, FitMixture):
            fit_scale = np.ascontiguousarray(self.proposal.spread * step_sd)
        hit = (
            box.dofs,
            step_sd,
            np.ascontiguousarray(rom.anatomical_lower, dtype=np.float64),
            np.ascontiguousarray(rom.anatomical_upper, dtype=np.float64),
            box.joints,
            trimming.redraws,
            fit_scale,
            terms,
            box.decide,
            functools.partial(box.clamp, space=trimming.space),
        )
        if len(self._fixed) < 256:  # memory stays flat on long recordings
            self._fixed[key] = hit
        return hit

    def step(
        self,
        stage: Stage,
        cloud: Cloud,
        rng: np.random.Generator,
        context: np.ndarray | None,
        y: np.ndarray,
        mask: np.ndarray,
        resample: bool,
    ) -> FusedResult | None:
        """Propose, weigh and (``resample``) resample ``stage`` of an observed frame.

        Returns None when the stage is not one the fused call covers (the whole body,
        a motion with velocities, the ranges not judged on the stage's joints, a
        non-compiled FK); the caller then takes the general path, which gives the same
        numbers.
        """
        particles = cloud.particles
        if particles.velocities is not None:
            return None
        fixed = self._stage_arguments(stage, mask)
        if fixed is None:
            return None
        dofs, step_sd, lower, upper, joints, redraws, fit_scale, terms, decide, clamp = fixed
        n = len(particles)
        n_fit, centre = 0, step_sd
        if isinstance(self.proposal, FitMixture) and context is not None:
            n_fit = int(round(self.proposal.fraction * n))
            centre = np.ascontiguousarray(context, dtype=np.float64)
        result = _stage_kernels().stage_step(
            particles.thetas, cloud.log_weights, dofs, step_sd, lower, upper, joints, redraws,
            n_fit, centre, fit_scale, terms, y, resample, rng, decide, clamp,
        )  # fmt: skip
        proposed = cloud.with_particles(ParticleState(result.proposed))
        if not np.isfinite(result.total):  # every particle impossible: the prior weights
            weighed = Weighed(proposed, -np.inf, 1, np.inf, False)
            after = proposed
            if resample:
                index = _systematic_index()(proposed.weights(), result.u)
                after = proposed.resampled(index)
            return FusedResult(weighed, after, result.clamped, n_fit)
        weighted = proposed.with_log_weights(result.log_weights)
        weighed = Weighed(weighted, result.total, 1, result.ess, False)
        after = weighted
        if resample:
            after = weighted.resampled(result.index, ParticleState(result.resampled))
        return FusedResult(weighed, after, result.clamped, n_fit)
