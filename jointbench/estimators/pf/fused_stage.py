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

:meth:`FusedStage.frame` (issue 16, round 4) goes one further: every stage of an observed
frame in one compiled call (:func:`jointbench.models.kernels.frame.frame_step`), the
stages looped inside the kernel, their fixed arguments gathered once per tracking
pattern and the scratch buffers once per run; the same numbers as :meth:`FusedStage.step`
stage after stage (``tests/test_pf_frame_kernel.py``).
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
def _frame_kernels():
    """:mod:`jointbench.models.kernels.frame`, looked up once (numba compiles on use)."""
    from jointbench.models.kernels import frame

    return frame


@functools.cache
def _systematic_index():
    from jointbench.models.kernels.resampling import systematic_index

    return systematic_index


class FusedFrame(NamedTuple):
    """A frame's fused stages: the cloud after the last and the stages' bookkeeping."""

    cloud: Cloud
    increment: float
    layers: int
    ess_min: float
    clamped: int
    injected: int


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
    #: Per (stages, tracking pattern): the frame call's plan (``kernels.frame.FramePlan``), or None
    #: when a stage is not one the fused call covers (bounded as ``_fixed``).
    _plans: dict = field(default_factory=dict, compare=False, repr=False)
    #: The run's scratch for the frame call, by fit rows (``kernels.frame.FrameBuffers``):
    #: run state, as the facade builds this component at every ``reset``.
    _buffers: dict = field(default_factory=dict, compare=False, repr=False)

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

    def _frame_plan(self, stages: tuple[Stage, ...], mask: np.ndarray):
        """The stages' fixed arguments for the frame call, or None (see :meth:`frame`)."""
        key = (tuple(stage.partition.name for stage in stages), mask.tobytes())
        if key in self._plans:
            return self._plans[key]
        frame = _frame_kernels()
        fixed = [self._stage_arguments(stage, mask) for stage in stages]
        plan = None
        if len(stages) > 1 and all(f is not None for f in fixed):
            shared = fixed[0]
            same = all(
                np.array_equal(f[i], shared[i]) for f in fixed for i in (1, 2, 3, 6)
            ) and all(f[5] == shared[5] for f in fixed)
            terms = [f[7] for f in fixed]
            same = same and all(
                np.array_equal(t[i], terms[0][i]) and t[5] == terms[0][5] and t[6] == terms[0][6]
                for t in terms
                for i in (0, 3, 4)
            )
            if same:  # one set of shared arguments (a run's stages share them)
                dofs, dof_offsets = frame.offsets([f[0] for f in fixed])
                points, point_offsets = frame.offsets([t[2] for t in terms])
                moved = _moved(fixed)
                chain, _levels, _summed, whitening, log_norm, density, nu = terms[0]
                plan = frame.FramePlan(
                    dofs=dofs,
                    dof_offsets=dof_offsets,
                    moved=moved,
                    joints=np.ascontiguousarray(np.stack([f[4] for f in fixed]), dtype=np.int64),
                    limbs=np.ascontiguousarray(np.stack([t[1] for t in terms]), dtype=np.int64),
                    points=points,
                    point_offsets=point_offsets,
                    step_sd=shared[1],
                    lower=shared[2],
                    upper=shared[3],
                    redraws=int(shared[5]),
                    fit_scale=shared[6],
                    chain=chain,
                    whitening=whitening,
                    log_norm=log_norm,
                    density=int(density),
                    nu=float(nu),
                    decide=tuple(f[8] for f in fixed),
                    clamp=tuple(f[9] for f in fixed),
                    carry=frame.carries_trunk([f[0] for f in fixed]),
                )
        if len(self._plans) < 256:  # memory stays flat on long recordings
            self._plans[key] = plan
        return plan

    def frame(
        self,
        stages: tuple[Stage, ...],
        cloud: Cloud,
        rng: np.random.Generator,
        context: np.ndarray | None,
        y: np.ndarray,
        mask: np.ndarray,
    ) -> FusedFrame | None:
        """Every stage of an observed frame in one compiled call (``kernels.frame``).

        :meth:`step` of each stage in turn, resampling before the last: the same
        particles, log-weights, bookkeeping and random stream bit for bit. Returns None
        when a stage is not one the fused call covers, the cloud carries velocities or
        an ancestry (fixed-lag smoothing re-indexes it at every resampling), or the run
        has one stage; the caller then goes stage by stage.
        """
        particles = cloud.particles
        if particles.velocities is not None or cloud.ancestry:
            return None
        plan = self._frame_plan(stages, mask)
        if plan is None:
            return None
        frame = _frame_kernels()
        n = len(particles)
        n_fit, centre = 0, plan.step_sd
        if isinstance(self.proposal, FitMixture) and context is not None:
            n_fit = int(round(self.proposal.fraction * n))
            centre = np.ascontiguousarray(context, dtype=np.float64)
        buffers = self._buffers.get(n_fit)
        if buffers is None or not buffers.fits(n, n_fit, plan.stages):
            buffers = frame.FrameBuffers(n, n_fit, plan.stages)
            if len(self._buffers) < 4:  # a run has one or two fit-row counts
                self._buffers[n_fit] = buffers
        thetas = np.ascontiguousarray(particles.thetas, dtype=np.float64)
        log_weights = np.ascontiguousarray(cloud.log_weights, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        result = frame.frame_step(plan, buffers, thetas, log_weights, centre, y, rng)
        increment, ess_min = 0.0, np.inf
        for total, ess in zip(result.totals, result.esses, strict=True):
            increment += total  # in stage order, as the per-stage loop adds them
            ess_min = min(ess_min, ess)
        return FusedFrame(
            Cloud(ParticleState(result.thetas), result.log_weights),
            increment,
            plan.stages,
            ess_min,
            sum(result.clamped),
            n_fit * plan.stages,
        )


def _moved(fixed: list) -> np.ndarray:
    """``manifold.moved_joints`` of each stage's DOFs, shape (S, 9) bool."""
    from jointbench.models.kernels.manifold import moved_joints

    return np.ascontiguousarray(np.stack([moved_joints(f[0]) for f in fixed]), dtype=np.bool_)
