"""Motion models (the prior ``f(θ_t | θ_{t-1})``) and range-of-motion trimming, by name.

A motion model is a pair of pure functions over a :class:`ParticleState`:
``initial(theta0, n)`` and ``propagate(state, rng, noise_model, params)``, plus
``moved_to(previous, proposed, thetas)`` which says what a particle's extra state
becomes when trimming moves it. Every draw comes from the explicit ``rng``. Time is
counted in frames: the noise model's ``step_sd`` is a per-frame SD, as in the paper.

Registered models (``MOTION_MODELS``):

``"random-walk"``
    The paper's model (De Rosario et al. 2014, eq. 2 and 4):
    ``θ_t = integrate(θ_{t-1}, ε_t)``, ``ε_t ~ N(0, diag(step_sd²))`` in the local
    tangent (the child's frame).
``"constant-velocity"``
    A damped constant-velocity model: each particle carries a tangent velocity ``v``
    (radians per frame, in the local frame of its joints), and per frame
    ``v_t = d · v_{t-1} + ε_t``, ``ε_t ~ N(0, (1 - d²) diag(step_sd²))``,
    ``θ_t = integrate(θ_{t-1}, v_t)`` with ``d`` the damping: an AR(1) velocity whose
    stationary SD is ``step_sd``, so each frame's step is as large as the random
    walk's, only persistent (correlation ``d`` from frame to frame). Because
    ``integrate`` acts on the right, a constant ``v`` is a rotation at constant rate
    about an axis fixed in the moving segment. ``d = 0`` is the random walk draw for
    draw; as ``d -> 1`` the velocity changes ever more slowly. Velocities start at
    zero, the subject being still at calibration (their spread approaches the
    stationary one within about ``1 / (1 - d²)`` frames). When trimming moves a
    particle, its velocity becomes the step it actually took
    (``difference(θ_{t-1}, θ_t)``), so a particle stopped at a limit does not keep
    pushing into it.

Trimming (``TRIMMING``) keeps the propagated particles within the ranges of motion
(:class:`jointbench.models.limits.RangeOfMotion`, in ``"attitude"`` or ``"anatomical"``
space): ``"reject"`` redraws out-of-range particles from the motion model up to
``attempts`` times, then clamps the remaining ones (the paper's "trimmed" prior,
with a bounded cost); ``"clamp"`` clamps at once; ``"none"`` leaves them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from jointbench.estimators.resampling import lookup
from jointbench.models import limits, rotations
from jointbench.models.skeleton import N_DOF

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel


@dataclass(frozen=True)
class ParticleState:
    """The particles' states and any extra per-particle state of the motion model.

    Attributes
    ----------
    thetas : array, shape (N, 19)
        Postures (joint relative attitude vectors, radians).
    velocities : array, shape (N, 19), or None
        Tangent velocities (radians per frame) for models that carry them.
    """

    thetas: np.ndarray
    velocities: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.thetas)

    def take(self, index: np.ndarray) -> ParticleState:
        """The particles at ``index`` (integer or boolean), e.g. after resampling."""
        index = np.asarray(index)
        if index.dtype == np.bool_:
            v = None if self.velocities is None else self.velocities[index]
            return ParticleState(self.thetas[index], v)
        # ndarray.take: the same rows as fancy indexing, in half the time (the filter
        # takes rows at every stage's resampling)
        v = None if self.velocities is None else self.velocities.take(index, axis=0)
        return ParticleState(self.thetas.take(index, axis=0), v)

    def put(self, index: np.ndarray, other: ParticleState) -> ParticleState:
        """A copy with the particles at ``index`` replaced by ``other``'s."""
        thetas = self.thetas.copy()
        thetas[index] = other.thetas
        v = None
        if self.velocities is not None:
            v = self.velocities.copy()
            v[index] = other.velocities
        return ParticleState(thetas, v)


class MotionParams(NamedTuple):
    """Hyperparameters of the motion models (each model reads the ones it uses).

    Attributes
    ----------
    damping : float
        Constant-velocity model: fraction of the velocity kept from one frame to the
        next, in [0, 1).
    compiled : bool
        Integrate with the compiled :func:`jointbench.models.kernels.manifold.integrate` (equal to
        :func:`jointbench.models.rotations.integrate` to rounding, about 25 times faster
        on 512 particles) instead of the numpy reference.
    """

    damping: float = 0.9
    compiled: bool = False


@functools.cache
def compiled_manifold() -> ModuleType:
    """:mod:`jointbench.models.kernels.manifold`, imported on first use (numba compiles
    then) and looked up once: a per-call ``from ... import`` costs microseconds, and the
    partitioned filter's stages call the walk several times per frame."""
    from jointbench.models.kernels import manifold

    return manifold


def _integrate(params: MotionParams, thetas: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    if params.compiled:
        return compiled_manifold().integrate(thetas, deltas)
    return rotations.integrate(thetas, deltas)


class MotionModel(NamedTuple):
    """A motion model as three pure functions (see the module docstring).

    ``propagate_some``, optional, is ``propagate`` moving only some DOFs (its last
    argument), equal to ``restricted``'s merge of a full step but without computing the
    DOFs it then discards (partitioned sampling's stages, where most DOFs stay).
    """

    initial: Callable[[np.ndarray, int], ParticleState]
    propagate: Callable[
        [ParticleState, np.random.Generator, NoiseModel, MotionParams], ParticleState
    ]
    moved_to: Callable[[ParticleState, ParticleState, np.ndarray], ParticleState]
    propagate_some: (
        Callable[
            [ParticleState, np.random.Generator, NoiseModel, MotionParams, np.ndarray],
            ParticleState,
        ]
        | None
    ) = None


def _tangent_noise(n: int, rng: np.random.Generator, noise_model: NoiseModel) -> np.ndarray:
    return rng.standard_normal((n, N_DOF)) * noise_model.step_sd


# --- random walk ----------------------------------------------------------------


def random_walk_initial(theta0: np.ndarray, n: int) -> ParticleState:
    """``n`` particles at ``theta0`` (19,)."""
    return ParticleState(np.tile(np.asarray(theta0, float), (n, 1)))


def random_walk(
    state: ParticleState,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
) -> ParticleState:
    """One random-walk step: ``θ_t = integrate(θ_{t-1}, N(0, diag(step_sd²)))``."""
    if params.compiled:  # the same draws, in the same order, fused with the integrate
        walk = compiled_manifold().random_walk
        return ParticleState(walk(state.thetas, noise_model.step_sd, rng))
    step = _tangent_noise(len(state), rng, noise_model)
    return ParticleState(_integrate(params, state.thetas, step))


def random_walk_some(
    state: ParticleState,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
    dofs: np.ndarray,
) -> ParticleState:
    """:func:`random_walk` moving only ``dofs`` (whole joints); the others kept bit for bit.

    Only the moved DOFs' normals are drawn, ``rng.standard_normal((N, len(dofs)))``
    (column k the step of ``dofs[k]``; issue 16), the same in both backends; compiled
    it integrates only the moved joints, in numpy it merges.
    """
    if params.compiled:
        walk = compiled_manifold().random_walk
        moved = walk(state.thetas, noise_model.step_sd, rng, dofs=dofs)
        return ParticleState(moved)
    step = np.zeros(state.thetas.shape)
    step[:, dofs] = rng.standard_normal((len(state), len(dofs))) * noise_model.step_sd[dofs]
    thetas = state.thetas.copy()
    thetas[:, dofs] = rotations.integrate(state.thetas, step)[:, dofs]
    return ParticleState(thetas)


def random_walk_moved_to(
    previous: ParticleState, proposed: ParticleState, thetas: np.ndarray
) -> ParticleState:
    return ParticleState(thetas)


# --- damped constant velocity ---------------------------------------------------


def constant_velocity_initial(theta0: np.ndarray, n: int) -> ParticleState:
    """``n`` particles at ``theta0`` (19,), at rest."""
    return ParticleState(np.tile(np.asarray(theta0, float), (n, 1)), np.zeros((n, N_DOF)))


def constant_velocity(
    state: ParticleState,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
) -> ParticleState:
    """One damped constant-velocity step (``v_t = damping v_{t-1} + ε``, move by ``v_t``)."""
    # Innovation SD sqrt(1 - d²) step_sd keeps v stationary with SD step_sd: each
    # frame's step is as large as the random walk's, only persistent.
    innovation = np.sqrt(1.0 - params.damping**2) * _tangent_noise(len(state), rng, noise_model)
    v = params.damping * state.velocities + innovation
    return ParticleState(_integrate(params, state.thetas, v), v)


def constant_velocity_moved_to(
    previous: ParticleState, proposed: ParticleState, thetas: np.ndarray
) -> ParticleState:
    return ParticleState(thetas, rotations.difference(previous.thetas, thetas))


MOTION_MODELS: dict[str, MotionModel] = {
    "random-walk": MotionModel(
        random_walk_initial, random_walk, random_walk_moved_to, random_walk_some
    ),
    "constant-velocity": MotionModel(
        constant_velocity_initial, constant_velocity, constant_velocity_moved_to
    ),
}


def get_motion_model(name: str) -> MotionModel:
    """The motion model registered as ``name`` (see ``MOTION_MODELS``)."""
    return lookup(MOTION_MODELS, "motion model", name)


# --- range-of-motion trimming ---------------------------------------------------


class RangeOfMotionLike(Protocol):
    """What trimming needs of :class:`jointbench.models.limits.RangeOfMotion`."""

    def within(self, thetas: np.ndarray, space: str) -> np.ndarray: ...

    def clamp(self, thetas: np.ndarray, space: str) -> np.ndarray: ...


def load_range_of_motion() -> RangeOfMotionLike:
    """The ranges of motion the filters trim to: healthy adults', ``models/limits.py``."""
    return limits.RangeOfMotion.healthy_adult()


class Trimmed(NamedTuple):
    """Trimming's result: the particles and how many had to be clamped."""

    state: ParticleState
    clamped: int


def trim_none(
    previous: ParticleState,
    proposed: ParticleState,
    motion: MotionModel,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
    rom: RangeOfMotionLike | None,
    space: str,
    attempts: int,
) -> Trimmed:
    """Leave the proposals as they are (no range-of-motion constraint)."""
    return Trimmed(proposed, 0)


def _clamp_subset(
    previous: ParticleState,
    proposed: ParticleState,
    motion: MotionModel,
    rom: RangeOfMotionLike,
    space: str,
    index: np.ndarray,
) -> ParticleState:
    clamped = rom.clamp(proposed.thetas[index], space)
    moved = motion.moved_to(previous.take(index), proposed.take(index), clamped)
    return proposed.put(index, moved)


def trim_clamp(
    previous: ParticleState,
    proposed: ParticleState,
    motion: MotionModel,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
    rom: RangeOfMotionLike | None,
    space: str,
    attempts: int,
) -> Trimmed:
    """Clamp every out-of-range proposal onto the ranges of motion."""
    out = np.flatnonzero(~rom.within(proposed.thetas, space))
    if len(out) == 0:
        return Trimmed(proposed, 0)
    return Trimmed(_clamp_subset(previous, proposed, motion, rom, space, out), len(out))


def trim_reject(
    previous: ParticleState,
    proposed: ParticleState,
    motion: MotionModel,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
    rom: RangeOfMotionLike | None,
    space: str,
    attempts: int,
) -> Trimmed:
    """Redraw out-of-range proposals up to ``attempts`` times, then clamp what is left.

    Rejection samples the motion model truncated to the ranges of motion exactly for
    the particles that get back in; the clamp bounds the cost for particles sitting at
    a limit (whose redraws would mostly fall outside again).
    """
    out = np.flatnonzero(~rom.within(proposed.thetas, space))
    for _ in range(attempts):
        if len(out) == 0:
            return Trimmed(proposed, 0)
        redrawn = motion.propagate(previous.take(out), rng, noise_model, params)
        proposed = proposed.put(out, redrawn)
        out = out[~rom.within(redrawn.thetas, space)]
    if len(out) == 0:
        return Trimmed(proposed, 0)
    return Trimmed(_clamp_subset(previous, proposed, motion, rom, space, out), len(out))


Trimming = Callable[..., Trimmed]

TRIMMING: dict[str, Trimming] = {
    "reject": trim_reject,
    "clamp": trim_clamp,
    "none": trim_none,
}


def get_trimming(name: str) -> Trimming:
    """The range-of-motion trimming mode registered as ``name`` (see ``TRIMMING``)."""
    return lookup(TRIMMING, "range-of-motion trimming", name)


def propagate_trimmed(
    previous: ParticleState,
    motion: MotionModel,
    trimming: Trimming,
    rng: np.random.Generator,
    noise_model: NoiseModel,
    params: MotionParams,
    rom: RangeOfMotionLike | None,
    space: str,
    attempts: int,
) -> Trimmed:
    """Sample the motion model from ``previous`` and trim to the ranges of motion.

    Parameters
    ----------
    previous : ParticleState
        The particles at t-1, N of them.
    motion, trimming
        From :func:`get_motion_model` and :func:`get_trimming`.
    rng : numpy.random.Generator
    noise_model : NoiseModel
        Its ``step_sd`` (19,) is the per-frame tangent noise SD, radians.
    params : MotionParams
    rom : RangeOfMotion or None
        None only with ``trim_none``.
    space : {"attitude", "anatomical"}
        Where the ranges are checked.
    attempts : int
        Redraws for ``"reject"``.

    Returns
    -------
    Trimmed
        The particles at t and the number that were clamped.
    """
    proposed = motion.propagate(previous, rng, noise_model, params)
    return trimming(previous, proposed, motion, rng, noise_model, params, rom, space, attempts)


def restricted(motion: MotionModel, dofs: np.ndarray) -> MotionModel:
    """``motion`` acting on the DOFs ``dofs`` only; every other DOF (and its velocity) stays.

    The stage of partitioned sampling (MacCormick & Isard 2000) that samples one body
    partition. ``dofs`` must be whole joints (a 3-DOF joint's three indices together):
    ``rotations.integrate`` composes each joint on its own, so taking those columns of a
    full step is exactly the step of those joints.

    Parameters
    ----------
    motion : MotionModel
    dofs : array of int
        State indices (into the 19) that move.

    Returns
    -------
    MotionModel
        Its ``propagate`` and ``moved_to`` leave the other DOFs' postures and velocities
        as they were; ``initial`` is ``motion``'s.
    """
    dofs = np.asarray(dofs, dtype=int)

    def _merge(base: ParticleState, moved: ParticleState) -> ParticleState:
        thetas = base.thetas.copy()
        thetas[:, dofs] = moved.thetas[:, dofs]
        v = None
        if base.velocities is not None:
            v = base.velocities.copy()
            v[:, dofs] = moved.velocities[:, dofs]
        return ParticleState(thetas, v)

    def propagate(
        state: ParticleState,
        rng: np.random.Generator,
        noise_model: NoiseModel,
        params: MotionParams,
    ) -> ParticleState:
        if motion.propagate_some is not None:
            return motion.propagate_some(state, rng, noise_model, params, dofs)
        return _merge(state, motion.propagate(state, rng, noise_model, params))

    def moved_to(
        previous: ParticleState, proposed: ParticleState, thetas: np.ndarray
    ) -> ParticleState:
        return _merge(proposed, motion.moved_to(previous, proposed, thetas))

    return MotionModel(motion.initial, propagate, moved_to)
