"""Every partitioned stage of a frame in one compiled call (issue 16, round 4).

:func:`jointbench.models.kernels.stage.stage_step` made each partitioned stage one
compiled call; a frame of ``pf-real`` still made five of them, each with its own Python
around it (the arguments, the buffers, the Generator's handle, a ``Cloud`` per stage).
:func:`frame_step` loops over the stages inside the kernel instead: stage ``k`` is
``stage._stage_kernel`` on stage ``k``'s arguments (gathered once per run and tracking
pattern into :class:`FramePlan`), its resampled particles the next stage's start, with
the Generator's handle passed once. The stages, their kernels, their draws and their
order are the per-stage path's, so the particles, log-weights, ESS, clamps and the
generator's state are that path's bit for bit (``tests/test_pf_frame_kernel.py``).

As :func:`stage_step`, the call leaves the kernel where numpy must decide: a state the
polynomial check leaves undecided, a clamp (``stage.finish_walk`` / ``finish_fit``, the
same helpers), and a stage where every particle is impossible (its prior weights are
resampled by ``resampling.systematic_index``, numpy's sum). It then goes on from there
with a new call; almost every frame is one call.

The scratch buffers are allocated once per run (:class:`FrameBuffers`); the frame's
result (the last stage's particles and log-weights) is written into new arrays, since
the filter's ``Cloud`` keeps them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from jointbench.models.kernels.draws import handle
from jointbench.models.kernels.points import COMPUTE_TRUNK, KEEP_TRUNK, READ_TRUNK
from jointbench.models.kernels.resampling import systematic_index
from jointbench.models.kernels.scalar import CACHE
from jointbench.models.kernels.stage import (
    AFTER_FIT,
    AFTER_WALK,
    DONE,
    Clamp,
    _stage_kernel,
    finish_fit,
    finish_walk,
)

#: The frame kernel's extra return: stage ``counts[5]`` left every particle impossible.
IMPOSSIBLE = 3

#: ``decide(thetas (M, 19)) -> (M,) bool``, as :data:`stage.Decide`.
Decide = Callable[[np.ndarray], np.ndarray]


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _frame_kernel(
    start, phase, thetas, log_weights, uniform, dofs, dof_offsets, moved, joints, limbs,
    points, point_offsets, step_sd, lower, upper, redraws, centre, fit_scale, chain, y,
    whitening, log_norm, density, nu, h, ping, walked, final, rows, codes, fit_index,
    fit_codes, log_g, scratch_log_weights, final_log_weights, index, counts, values, totals,
    esses, carry, trunk, trunk_ping,
):  # fmt: skip
    """Stages ``start`` on (stage ``start`` from ``phase``), each ``_stage_kernel``.

    Stage 0 starts from ``thetas`` / ``log_weights``; stage ``k > 0`` from ``ping[(k - 1)
    % 2]`` (where stage ``k - 1`` gathered its resampled particles) with the ``uniform``
    log-weights. The last stage proposes into ``final`` and weighs into
    ``final_log_weights`` and does not resample. Returns :data:`DONE`, or the stopped
    stage's status (``stage.AFTER_WALK`` / ``AFTER_FIT``, or :data:`IMPOSSIBLE` after
    its weighing) with ``counts[5]`` the stage; ``totals[k]``, ``esses[k]`` written for
    every stage done (and ``values`` holding the stopped stage's ``(total, ess, u)``).

    ``carry``: stage 0 is the trunk's and no later stage moves it, so stage 0 keeps each
    proposal's trunk rotation in ``trunk`` (N, 9), each resampling gathers them into
    ``trunk_ping[k % 2]`` and the limbs' stages read them (``points.READ_TRUNK``)
    instead of recomputing them.
    """
    n_stages = dof_offsets.shape[0] - 1
    for k in range(start, n_stages):
        last = k == n_stages - 1
        previous = thetas if k == 0 else ping[(k - 1) % 2]
        weights_in = log_weights if k == 0 else uniform
        out = final if last else walked
        out_log_weights = final_log_weights if last else scratch_log_weights
        taken = out if last else ping[k % 2]
        # numba takes no inline conditionals among a call's arguments: named first
        stage_phase = phase if k == start else 0
        resample = not last
        stage_dofs = dofs[dof_offsets[k] : dof_offsets[k + 1]]
        stage_points = points[point_offsets[k] : point_offsets[k + 1]]
        trunk_mode = COMPUTE_TRUNK
        trunk_in = trunk
        if carry:
            trunk_mode = KEEP_TRUNK if k == 0 else READ_TRUNK
            if k > 0:
                trunk_in = trunk_ping[(k - 1) % 2]
        trunk_out = trunk_ping[k % 2]
        status = _stage_kernel(
            stage_phase, previous, weights_in, stage_dofs, step_sd, moved[k], lower, upper,
            joints[k], redraws, centre, fit_scale, chain, limbs[k], y, stage_points, whitening,
            log_norm, density, nu, resample, h, out, rows, codes, fit_index, fit_codes, log_g,
            out_log_weights, index, taken, counts, values, trunk_in, trunk_mode, trunk_out,
        )  # fmt: skip
        if status != DONE:
            counts[5] = k
            return status
        if not np.isfinite(values[0]):
            counts[5] = k
            return IMPOSSIBLE
        totals[k] = values[0]
        esses[k] = values[1]
    return DONE


@dataclass(frozen=True)
class FramePlan:
    """What a frame's call takes that is fixed for a run and a tracking pattern.

    Attributes
    ----------
    dofs : array of int64
        Every stage's DOFs, concatenated in stage order; stage ``k``'s are
        ``dofs[dof_offsets[k]:dof_offsets[k + 1]]``.
    dof_offsets : array of int64, shape (S + 1,)
    moved : array of bool, shape (S, 9)
        ``manifold.moved_joints`` of each stage's DOFs.
    joints : array of int64, shape (S, 9)
        ``rom.joint_flags`` of each stage's DOFs.
    limbs : array of int64, shape (S, 4)
        ``kinematics.limb_levels`` of each stage's summed points.
    points : array of int64
        Each stage's summed (tracked) points, concatenated; offsets as ``dofs``.
    point_offsets : array of int64, shape (S + 1,)
    step_sd, lower, upper, fit_scale : array, shape (19,)
        The walk's SD, the anatomical bounds and the fit draws' SD, radians.
    redraws : int
    chain : array, shape (4, 12)
        ``kinematics.chain_constants``.
    whitening : array, shape (12, 3, 3)
    log_norm : array, shape (12,)
    density : int
    nu : float
        As ``points.fk_point_log_g``.
    decide, clamp : tuple of callables, one per stage
        As ``stage.stage_step``'s.
    carry : bool
        Carry the trunk's rotations from stage 0 (:func:`carries_trunk`).
    """

    dofs: np.ndarray
    dof_offsets: np.ndarray
    moved: np.ndarray
    joints: np.ndarray
    limbs: np.ndarray
    points: np.ndarray
    point_offsets: np.ndarray
    step_sd: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    redraws: int
    fit_scale: np.ndarray
    chain: np.ndarray
    whitening: np.ndarray
    log_norm: np.ndarray
    density: int
    nu: float
    decide: tuple[Decide, ...]
    clamp: tuple[Clamp, ...]
    #: Stage 0 moves the trunk's DOFs (0-2) and no later stage does: the trunk's
    #: rotations are carried from stage 0 (see ``_frame_kernel``).
    carry: bool = False

    @property
    def stages(self) -> int:
        """The number of stages, S."""
        return len(self.dof_offsets) - 1

    def stage_dofs(self, k: int) -> np.ndarray:
        """Stage ``k``'s DOFs (a view)."""
        return self.dofs[self.dof_offsets[k] : self.dof_offsets[k + 1]]


def carries_trunk(stage_dofs: Sequence[np.ndarray]) -> bool:
    """Whether the first stage moves exactly the trunk's DOFs (0, 1, 2) and no later
    stage moves any of them (then the trunk's rotation of a particle is the one the
    first stage computed, through every later stage)."""
    if not stage_dofs or sorted(np.asarray(stage_dofs[0]).tolist()) != [0, 1, 2]:
        return False
    return all(not set(np.asarray(d).tolist()) & {0, 1, 2} for d in stage_dofs[1:])


def offsets(parts: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``parts`` (int arrays) concatenated, and their offsets, shape (len(parts) + 1,)."""
    lengths = [len(p) for p in parts]
    flat = np.ascontiguousarray(np.concatenate(parts), dtype=np.int64)
    return flat, np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)


class FrameBuffers:
    """A run's scratch arrays for :func:`frame_step` (N particles, M fit rows, S stages).

    Allocated once per run (by the filter's run state, not its model); nothing in them
    outlives a frame's call.
    """

    def __init__(self, n: int, n_fit: int, stages: int) -> None:
        self.n, self.n_fit, self.stages = n, n_fit, stages
        self.ping = np.empty((2, n, 19))
        self.walked = np.empty((n, 19))
        self.rows = np.empty(n, dtype=np.int64)
        self.codes = np.empty(n, dtype=np.int8)
        self.fit_index = np.empty(n_fit, dtype=np.int64)
        self.fit_codes = np.empty(n_fit, dtype=np.int8)
        self.log_g = np.empty(n)
        self.log_weights = np.empty(n)
        self.index = np.empty(n, dtype=np.int64)
        self.counts = np.zeros(6, dtype=np.int64)
        self.values = np.zeros(3)
        self.totals = np.empty(stages)
        self.esses = np.empty(stages)
        # Cloud.resampled's weights: np.full(n, -np.log(n)), the same bits
        self.uniform = np.full(n, -np.log(n))
        self.trunk = np.empty((n, 9))  # the trunk's stage's rotations (row-major 3x3)
        self.trunk_ping = np.empty((2, n, 9))

    def fits(self, n: int, n_fit: int, stages: int) -> bool:
        """Whether these buffers are for ``n`` particles, ``n_fit`` fit rows, ``stages``."""
        return (self.n, self.n_fit, self.stages) == (n, n_fit, stages)


class FrameResult(NamedTuple):
    """A frame's partitioned stages.

    Attributes
    ----------
    thetas : array, shape (N, 19)
        The last stage's proposal, radians (a new array).
    log_weights : array, shape (N,)
        Its normalised log-weights (the prior ones if every particle was impossible).
    totals : list of float
        Each stage's ``logsumexp(log_weights + log_g)`` (``-inf``: every particle impossible).
    esses : list of float
        Each stage's ESS (``inf`` where every particle was impossible, as the per-stage path).
    clamped : list of int
        Each stage's walked particles clamped.
    """

    thetas: np.ndarray
    log_weights: np.ndarray
    totals: list[float]
    esses: list[float]
    clamped: list[int]


def frame_step(
    plan: FramePlan,
    buffers: FrameBuffers,
    thetas: np.ndarray,
    log_weights: np.ndarray,
    centre: np.ndarray,
    y: np.ndarray,
    rng: np.random.Generator,
) -> FrameResult:
    """Every stage of an observed frame: ``stage_step`` of each in turn, in one call.

    Stage ``k`` is ``stage_step`` on the particles stage ``k - 1`` resampled (the first on
    ``thetas``), with resampling before the last stage only; the same numbers bit for bit.

    Parameters
    ----------
    plan : FramePlan
        The stages' fixed arguments (for this frame's tracking pattern).
    buffers : FrameBuffers
        Scratch, for ``len(thetas)`` particles and ``len(buffers.fit_index)`` fit rows.
    thetas : array, shape (N, 19)
        The particles before the frame, radians (C-contiguous float64; not written).
    log_weights : array, shape (N,)
        Their normalised log-weights (float64; not written).
    centre : array, shape (19,)
        The fitted posture, radians (read only with fit rows).
    y : array, shape (36,)
        The observation, metres (C-contiguous float64).
    rng : numpy.random.Generator

    Returns
    -------
    FrameResult
    """
    b = buffers
    n = thetas.shape[0]
    final = np.empty((n, 19))
    final_log_weights = np.empty(n)
    clamped = [0] * plan.stages
    h = handle(rng)

    def call(start: int, phase: int) -> int:
        return _frame_kernel(
            start, phase, thetas, log_weights, b.uniform, plan.dofs, plan.dof_offsets,
            plan.moved, plan.joints, plan.limbs, plan.points, plan.point_offsets, plan.step_sd,
            plan.lower, plan.upper, plan.redraws, centre, plan.fit_scale, plan.chain, y,
            plan.whitening, plan.log_norm, plan.density, plan.nu, h, b.ping, b.walked, final,
            b.rows, b.codes, b.fit_index, b.fit_codes, b.log_g, b.log_weights,
            final_log_weights, b.index, b.counts, b.values, b.totals, b.esses, plan.carry,
            b.trunk, b.trunk_ping,
        )  # fmt: skip

    last = plan.stages - 1
    status = call(0, 0)
    while status != DONE:
        k = int(b.counts[5])
        dofs = plan.stage_dofs(k)
        previous = thetas if k == 0 else b.ping[(k - 1) % 2]
        walked = final if k == last else b.walked
        if status == AFTER_WALK:
            clamped[k] = finish_walk(
                previous, dofs, plan.step_sd, plan.moved[k], plan.lower, plan.upper,
                plan.joints[k], h, walked, b.rows, b.codes, b.counts, plan.decide[k],
                plan.clamp[k],
            )  # fmt: skip
            status = call(k, 1)
        elif status == AFTER_FIT:
            finish_fit(
                walked, dofs, b.fit_index, b.fit_codes, b.counts, plan.decide[k], plan.clamp[k]
            )
            status = call(k, 2)
        else:  # IMPOSSIBLE: the stage's prior weights stand (and are resampled)
            weights_in = log_weights if k == 0 else b.uniform
            b.totals[k], b.esses[k] = -np.inf, np.inf
            if k == last:
                final_log_weights[:] = weights_in
                break
            weights = np.exp(weights_in)  # Cloud.weights(), as the per-stage path
            index = systematic_index(weights / weights.sum(), float(b.values[2]))
            b.ping[k % 2] = walked[index]
            if plan.carry:  # the carried trunk rotations follow their particles
                b.trunk_ping[k % 2] = (b.trunk if k == 0 else b.trunk_ping[(k - 1) % 2])[index]
            status = call(k + 1, 0)
    return FrameResult(final, final_log_weights, b.totals.tolist(), b.esses.tolist(), clamped)
