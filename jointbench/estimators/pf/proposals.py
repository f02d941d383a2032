"""How the particle filter proposes a frame's particles: the motion model trimmed to the
ranges of motion (the bootstrap proposal), optionally mixed with draws around a fit.

:class:`RomTrimming` is the range-of-motion component (the trimming mode, the ranges and
the space they are checked in); :class:`Bootstrap` samples the motion model through it
(Gordon, Salmond & Smith 1993); :class:`FitMixture` then replaces a fraction of the
propagated particles by draws around the frame's fitted posture (sensor-resetting
localisation: Lenser & Veloso 2000; Thrun et al. 2001 "Mixture-MCL"; see
:class:`jointbench.estimators.pf.ParticleFilter`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from jointbench.estimators import motion as motion_models
from jointbench.estimators import resampling
from jointbench.estimators.likelihoods import Partition
from jointbench.estimators.motion import ParticleState, RangeOfMotionLike
from jointbench.estimators.pf.backend import CompiledBox, StageBox
from jointbench.estimators.pf.state import Cloud
from jointbench.models.fitting import (
    NumpyKinematics,
    Whitener,
    fit_pose,
    geometric_pose,
    geometric_state,
)
from jointbench.models.skeleton import N_DOF, N_POINTS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf.backend import Backend


@functools.cache
def _compiled_proposal():
    """:mod:`jointbench.models.kernels.proposal`, looked up once (numba compiles on use)."""
    from jointbench.models.kernels import proposal

    return proposal


@functools.cache
def _compiled_resampling():
    """:mod:`jointbench.models.kernels.resampling`, looked up once (numba compiles on use)."""
    from jointbench.models.kernels import resampling as kernels

    return kernels


@dataclass(frozen=True)
class Stage:
    """One weighting stage of a frame: its partition and the motion restricted to it."""

    partition: Partition
    motion: motion_models.MotionModel


@dataclass(frozen=True)
class RomTrimming:
    """Range-of-motion trimming: how propagated particles are kept within the ranges.

    Attributes
    ----------
    trimming : callable
        From :data:`jointbench.estimators.motion.TRIMMING`.
    rom : RangeOfMotionLike or None
        None with ``"none"`` trimming (no ranges at all).
    space : {"attitude", "anatomical"}
    redraws : int
        Redraws of an out-of-range particle before it is clamped (``"reject"``).
    fused_walk : bool
        The motion is the compiled random walk and the trimming ``"reject"`` on the
        compiled backend's ranges: a stage's walk, check and redraws then run in one
        compiled call drawing from ``rng`` inside (:meth:`fused_reject`; the same
        particles and random stream as ``motion.trim_reject``, issue 16).
    """

    trimming: motion_models.Trimming
    rom: RangeOfMotionLike | None
    space: str
    redraws: int
    fused_walk: bool = False

    def propagate(
        self,
        previous: ParticleState,
        motion: motion_models.MotionModel,
        rng: np.random.Generator,
        noise_model: NoiseModel,
        params: motion_models.MotionParams,
        dofs: np.ndarray | None = None,
    ) -> motion_models.Trimmed:
        """Sample ``motion`` from ``previous`` and trim (see ``motion.propagate_trimmed``).

        ``dofs``: the DOFs ``motion`` moves (a partitioned stage's), judged alone where
        the ranges allow it (:meth:`for_dofs`); None: the whole state.
        """
        if self.fused_walk and previous.velocities is None:
            fused = self.fused_reject(previous, rng, noise_model, dofs)
            if fused is not None:
                return fused
        return motion_models.propagate_trimmed(
            previous,
            motion,
            self.trimming,
            rng,
            noise_model,
            params,
            self.for_dofs(dofs),
            self.space,
            self.redraws,
        )

    def fused_reject(
        self,
        previous: ParticleState,
        rng: np.random.Generator,
        noise_model: NoiseModel,
        dofs: np.ndarray | None,
    ) -> motion_models.Trimmed | None:
        """``trim_reject`` of the compiled random walk in one compiled call, if it has one.

        The whole state checked in the attitude box (the paper's ``pf``:
        ``kernels.proposal.walk_reject_box``) or a partitioned stage's joints in
        anatomical angles (``kernels.proposal.stage_walk_reject``); the rows still
        outside after the redraws are clamped here, as ``trim_reject`` clamps them. The
        same particles, clamp count and generator state as ``propagate_trimmed``, bit
        for bit. None when neither applies (the caller takes the general path).
        """
        rom = self.for_dofs(dofs)
        step_sd = noise_model.step_sd
        whole = dofs is None or len(dofs) == N_DOF
        if whole and self.space == "attitude" and isinstance(rom, CompiledBox):
            thetas, outside = _compiled_proposal().walk_reject_box(
                previous.thetas, step_sd, rom.rom.lower, rom.rom.upper, self.redraws, rng
            )
            if len(outside):
                thetas[outside] = rom.clamp(thetas[outside], self.space)
            return motion_models.Trimmed(ParticleState(thetas), len(outside))
        if not whole and self.space == "anatomical" and isinstance(rom, StageBox):
            r = rom.rom
            thetas, outside = _compiled_proposal().stage_walk_reject(
                previous.thetas, dofs, step_sd, r.anatomical_lower, r.anatomical_upper,
                rom.joints, self.redraws, rng, rom.decide,
            )  # fmt: skip
            if len(outside):
                # the restricted motion keeps only the stage's DOFs of a clamped state
                clamped = rom.clamp(thetas[outside], self.space)
                thetas[np.ix_(outside, dofs)] = clamped[:, dofs]
            return motion_models.Trimmed(ParticleState(thetas), len(outside))
        return None

    def for_dofs(self, dofs: np.ndarray | None) -> RangeOfMotionLike | None:
        """The ranges judging the joints of ``dofs`` only, if they can (the compiled
        backend's ``StageBox``); otherwise, or for all 19 DOFs, the ranges themselves."""
        restricted = getattr(self.rom, "restricted", None)
        if dofs is None or restricted is None or len(dofs) == N_DOF:
            return self.rom
        return restricted(dofs)

    def clamp(self, thetas: np.ndarray) -> np.ndarray:
        """``thetas`` (N, 19) with the out-of-range rows clamped onto the ranges."""
        return self.clamp_counted(thetas)[0]

    def clamp_counted(
        self, thetas: np.ndarray, dofs: np.ndarray | None = None
    ) -> tuple[np.ndarray, int]:
        """:meth:`clamp` and how many rows it clamped (0: ``thetas`` itself returned).

        ``dofs``: the DOFs that moved (see :meth:`propagate`); None: the whole state.
        """
        rom = self.for_dofs(dofs)
        if rom is None:
            return thetas, 0
        out = ~rom.within(thetas, self.space)
        count = int(np.count_nonzero(out))
        if count:
            thetas = thetas.copy()
            thetas[out] = rom.clamp(thetas[out], self.space)
        return thetas, count

    def project_one(self, theta: np.ndarray) -> np.ndarray:
        """One posture (19,) clamped onto the ranges."""
        return self.rom.clamp(theta[None], self.space)[0]


class Proposed(NamedTuple):
    """One stage's proposal: the particles, how many were clamped, how many fitted."""

    particles: ParticleState
    clamped: int
    injected: int


@dataclass(frozen=True)
class Bootstrap:
    """The motion model trimmed to the ranges of motion: the paper's proposal."""

    trimming: RomTrimming
    noise_model: NoiseModel
    motion_params: motion_models.MotionParams

    def prepare(
        self, y: np.ndarray, mask: np.ndarray, last_estimate: np.ndarray
    ) -> np.ndarray | None:
        """What the frame's proposals share (the fit, for a mixture); None here."""
        return None

    def propose(
        self,
        stage: Stage,
        previous: ParticleState,
        rng: np.random.Generator,
        context: np.ndarray | None,
    ) -> Proposed:
        """Propagate ``previous`` through ``stage``'s motion, trimmed."""
        trimmed = self.trimming.propagate(
            previous,
            stage.motion,
            rng,
            self.noise_model,
            self.motion_params,
            stage.partition.dofs,
        )
        return Proposed(trimmed.state, trimmed.clamped, 0)


@dataclass(frozen=True)
class FitMixture(Bootstrap):
    """The bootstrap proposal with ``fraction`` of the particles drawn around a fit.

    Attributes
    ----------
    fraction : float
        In (0, 1): the share of the particles replaced each stage.
    source : {"dls", "geometric"}
        Damped least squares warm-started at the last estimate
        (:func:`jointbench.models.fitting.fit_pose`) or the geometric posture
        (:func:`jointbench.models.fitting.geometric_pose`).
    spread : float
        SD of the draws around the fit as a multiple of the step SDs, >= 0.
    iterations : int
        Levenberg–Marquardt iterations of the ``"dls"`` fit.
    skeleton : Skeleton
    backend : Backend
    """

    fraction: float
    source: str
    spread: float
    iterations: int
    skeleton: Skeleton
    backend: Backend
    kinematics: NumpyKinematics
    whitener: Whitener

    def prepare(
        self, y: np.ndarray, mask: np.ndarray, last_estimate: np.ndarray
    ) -> np.ndarray | None:
        """The frame's fitted posture (19,), or None when nothing is observed."""
        if not mask.any():
            return None
        start = last_estimate
        if self.source == "geometric":
            tracked = mask.reshape(N_POINTS, 3).all(axis=1)
            points = y.reshape(N_POINTS, 3)
            if self.backend.compiled:  # one call, equal to rounding (issue 16)
                pose = geometric_state(self.skeleton, points, tracked)
            else:
                pose = geometric_pose(self.skeleton, points, tracked, compiled=False).state
            return np.where(np.isfinite(pose), pose, start)
        project = None if self.trimming.rom is None else self.trimming.project_one
        return fit_pose(
            self.kinematics,
            y,
            mask,
            start,
            self.whitener,
            max_iterations=self.iterations,
            project=project,
        ).state

    def propose(
        self,
        stage: Stage,
        previous: ParticleState,
        rng: np.random.Generator,
        context: np.ndarray | None,
    ) -> Proposed:
        """Bootstrap, then ``round(fraction N)`` particles redrawn around the fit."""
        bootstrap = super().propose(stage, previous, rng, context)
        if context is None:
            return bootstrap
        state = bootstrap.particles
        n = len(state)
        n_fit = int(round(self.fraction * n))
        if n_fit == 0:
            return bootstrap
        dofs = stage.partition.dofs
        if self.trimming.fused_walk and state.velocities is None:
            box = self.trimming.for_dofs(dofs)
            if self.trimming.space == "anatomical" and hasattr(box, "decide"):
                return self._fused_fit(stage, state, rng, context, n_fit, box, bootstrap.clamped)
        # n_fit distinct particles: a partial Fisher-Yates shuffle on rng.random(n_fit),
        # compiled on the numba backend (the same indices; rng.choice cost 8 µs a stage)
        uniforms = rng.random(n_fit)
        if self.backend.compiled:
            index = _compiled_resampling().without_replacement(n, uniforms)
        else:
            index = resampling.without_replacement(n, uniforms)
        normals = rng.standard_normal((n_fit, len(dofs)))
        if self.backend.compiled:  # the same numbers in one call (models.kernels.manifold)
            scale = self.spread * self.noise_model.step_sd
            thetas = motion_models.compiled_manifold().draws_around(
                state.thetas, index, context, normals, dofs, scale
            )
        else:
            delta = np.zeros((n_fit, N_DOF))
            delta[:, dofs] = normals * (self.spread * self.noise_model.step_sd[dofs])
            drawn = self.backend.integrate(np.tile(context, (n_fit, 1)), delta)
            thetas = state.thetas[index]  # integer indexing: already a copy
            thetas[:, dofs] = drawn[:, dofs]
        thetas, clamped = self.trimming.clamp_counted(thetas, dofs)
        if clamped == 0 and state.velocities is None:
            # No extra state and nothing clamped: the rows agree with the proposal off the
            # stage's DOFs, so moved_to (a merge on the stage's DOFs) would return them.
            return Proposed(state.put(index, ParticleState(thetas)), bootstrap.clamped, n_fit)
        moved = stage.motion.moved_to(previous.take(index), state.take(index), thetas)
        return Proposed(state.put(index, moved), bootstrap.clamped, n_fit)

    def _fused_fit(
        self,
        stage: Stage,
        state: ParticleState,
        rng: np.random.Generator,
        centre: np.ndarray,
        n_fit: int,
        box: StageBox,
        clamped: int,
    ) -> Proposed:
        """:meth:`propose`'s fit draws on a partitioned stage by one compiled call
        (``kernels.proposal.fit_draws``, drawing from ``rng`` inside): the same rows,
        draws, check and clamp (of the stage's joints, which alone the restricted motion
        keeps), bit for bit."""
        dofs = stage.partition.dofs
        rom = box.rom
        out, _index, outside = _compiled_proposal().fit_draws(
            state.thetas, n_fit, centre, dofs, self.spread * self.noise_model.step_sd,
            rom.anatomical_lower, rom.anatomical_upper, box.joints, rng, box.decide,
        )  # fmt: skip
        if len(outside):
            out[np.ix_(outside, dofs)] = box.clamp(out[outside], self.trimming.space)[:, dofs]
        return Proposed(ParticleState(out), clamped, n_fit)


@dataclass(frozen=True)
class Diffusion:
    """The annealing layers' diffusion: a Gaussian step on some DOFs, clamped to the ranges.

    Attributes
    ----------
    trimming : RomTrimming
    backend : Backend
    noise_model : NoiseModel
        Its ``step_sd`` (19,), radians per frame, scales the step.
    """

    trimming: RomTrimming
    backend: Backend
    noise_model: NoiseModel

    def __call__(self, cloud: Cloud, dofs: np.ndarray, scale: float, rng) -> Cloud:
        """``cloud`` with ``dofs`` moved by ``N(0, (scale · step_sd)²)`` (velocities kept)."""
        n = len(cloud)
        delta = np.zeros((n, N_DOF))
        sd = scale * self.noise_model.step_sd[dofs]
        delta[:, dofs] = rng.standard_normal((n, len(dofs))) * sd
        thetas = self.trimming.clamp(self.backend.integrate(cloud.particles.thetas, delta))
        return cloud.with_particles(ParticleState(thetas, cloud.particles.velocities))
