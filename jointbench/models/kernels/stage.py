"""A whole partitioned stage of the particle filter in one compiled call (issue 16).

One stage of partitioned sampling (``pf-real``, ``pf-partitioned``) was a dozen Python
calls around five kernels: the restricted walk with its anatomical check and redraws,
the fit proposal's draws and their check, the stage's FK with its point likelihood, the
weighing and the systematic resampling. :func:`stage_step` runs them all in one call,
drawing from the Generator inside (:mod:`jointbench.models.kernels.draws`), in the order
the unfused path draws: the walk's normals and each round of redraws, the fit's
``rng.random(M)`` and normals, then the resampling's one ``rng.random()``.

Every number comes from the kernel of the step it replaces, on the same arrays:
``proposal._stage_rounds_kernel`` and ``_fit_draws_kernel``,
``points._fk_log_g_kernel``, ``weighing._weigh_kernel``; so the particles, log-weights,
ancestors and the generator's state are those of the unfused path bit for bit.

Two things need numpy and leave the compiled call: a state the polynomial check leaves
undecided (the reference decides it) and a clamp of the states still outside (numpy's
``RangeOfMotion.clamp``). The kernel then returns at that point of the stage, the
wrapper does it, and a new call goes on from there; with neither (almost every stage)
the stage is one call.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit

from jointbench.models.kernels.draws import generator, handle
from jointbench.models.kernels.manifold import _moved_flags
from jointbench.models.kernels.points import COMPUTE_TRUNK, NO_TRUNK, _fk_log_g_kernel
from jointbench.models.kernels.proposal import (
    Decide,
    _fit_draws_kernel,
    _stage_rounds_kernel,
    keep_outside,
)
from jointbench.models.kernels.rom import INSIDE, UNDECIDED
from jointbench.models.kernels.scalar import CACHE, as_states
from jointbench.models.kernels.weighing import _weigh_kernel

#: The kernel's return: the stage is done, or it stopped for numpy after the walk or the fit.
DONE, AFTER_WALK, AFTER_FIT = 0, 1, 2

#: ``clamp(thetas (M, 19)) -> (M, 19)``: the stage's clamp onto the ranges (its DOFs read).
Clamp = Callable[[np.ndarray], np.ndarray]


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _stage_kernel(
    phase, previous, log_weights, dofs, step_sd, moved, lower, upper, joints, redraws,
    centre, fit_scale, chain, limbs, y, points, whitening, log_norm, density, nu, resample, h,
    walked, rows, codes, fit_index, fit_codes, log_g, out_log_weights, index, taken, counts,
    values, trunk, trunk_mode, trunk_taken,
):  # fmt: skip
    """The stage from ``phase`` on (0: the walk, 1: the fit draws, 2: the weighing).

    Returns :data:`DONE`, or :data:`AFTER_WALK` with ``counts = (m, rounds_left,
    undecided)`` of the walk's rounds (``stage_rounds_kernel``'s), or :data:`AFTER_FIT`
    with ``counts[3]`` the fit rows' undecided codes and ``counts[4]`` the rows outside.
    Done: ``values = (total, ess, u)``, ``log_g``, ``out_log_weights``, ``index`` and
    ``taken`` (the particles at ``index``) written.

    ``trunk_mode`` ``points.COMPUTE_TRUNK``: the FK computes the trunk's rotations; ``KEEP_TRUNK`` /
    ``READ_TRUNK``: it writes them to / reads them from ``trunk`` (N, 9), and the
    resampling gathers them into ``trunk_taken`` (``kernels.frame``'s carried trunk).
    """
    n = previous.shape[0]
    m_fit = fit_index.shape[0]
    if phase == 0:
        m, rounds, undecided = _stage_rounds_kernel(
            previous, dofs, step_sd, moved, lower, upper, joints, True, redraws + 1, h,
            walked, rows, n, codes,
        )  # fmt: skip
        if undecided or m:
            counts[0], counts[1], counts[2] = m, rounds, undecided
            return AFTER_WALK
    if phase <= 1 and m_fit > 0:
        # in place: the drawn rows are computed before any is written, and the other
        # rows stay, so ``walked`` ends as the copy the unfused path makes would
        undecided = _fit_draws_kernel(
            walked, centre, dofs, fit_scale, moved, lower, upper, joints, h, walked, fit_index,
            fit_codes,
        )  # fmt: skip
        outside = 0
        for i in range(m_fit):
            if fit_codes[i] != INSIDE:
                outside += 1
        if outside:
            counts[3], counts[4] = undecided, outside
            return AFTER_FIT
    proposed = walked
    _fk_log_g_kernel(
        proposed, trunk, trunk_mode, chain, limbs, y, points, whitening, log_norm, density,
        nu, log_g,
    )  # fmt: skip
    u = 0.0
    if resample:
        rng = generator(h)
        u = rng.random()
    total, ess = _weigh_kernel(log_weights, log_g, u, resample, out_log_weights, index)
    values[0], values[1], values[2] = total, ess, u
    if resample and np.isfinite(total):
        for i in range(n):
            src = index[i]
            for j in range(19):
                taken[i, j] = proposed[src, j]
            if trunk_mode != COMPUTE_TRUNK:
                for j in range(9):
                    trunk_taken[i, j] = trunk[src, j]
    return DONE


class StageResult(NamedTuple):
    """One fused stage: the proposal, its weighing and (optionally) its resampling.

    Attributes
    ----------
    proposed : array, shape (N, 19)
        The stage's proposal (walk, redraws, clamps, fit draws), radians.
    clamped : int
        Walked particles clamped after the redraws (``trim_reject``'s count).
    log_g : array, shape (N,)
        The stage's log-likelihood per particle (``-inf`` for NaN).
    total : float
        ``logsumexp(log_weights + log_g)``; not finite when every particle is impossible
        (then ``log_weights``, ``ess``, ``index`` and ``resampled`` are not set).
    log_weights : array, shape (N,)
        Normalised.
    ess : float
    u : float
        The systematic offset drawn (0.0 without resampling).
    index : array of int, shape (N,), or None
        Ancestors (None without resampling).
    resampled : array, shape (N, 19), or None
        ``proposed[index]``.
    """

    proposed: np.ndarray
    clamped: int
    log_g: np.ndarray
    total: float
    log_weights: np.ndarray
    ess: float
    u: float
    index: np.ndarray | None
    resampled: np.ndarray | None


def stage_step(
    previous: np.ndarray,
    log_weights: np.ndarray,
    dofs: np.ndarray,
    step_sd: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    joints: np.ndarray,
    redraws: int,
    n_fit: int,
    centre: np.ndarray,
    fit_scale: np.ndarray,
    terms: tuple,
    y: np.ndarray,
    resample: bool,
    rng: np.random.Generator,
    decide: Decide,
    clamp: Clamp,
) -> StageResult:
    """A partitioned stage's proposal, weighing and resampling, in one compiled call.

    The unfused path's steps, in its order, with its kernels: the restricted random walk
    trimmed by rejection on the stage's joints (``proposal.stage_walk_reject``, then the
    clamp of what is left), ``n_fit`` rows redrawn around ``centre``
    (``proposal.fit_draws``, then their clamp), the stage's FK with its point
    likelihood (``points.fk_point_log_g``), the weighing and, with ``resample``, the
    systematic resampling from one ``rng.random()`` (``weighing.weigh``).

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles before the stage, radians.
    log_weights : array, shape (N,)
        Their normalised log-weights.
    dofs : array of int
        The stage's DOFs, whole joints.
    step_sd : array, shape (19,)
        The walk's SD, radians per frame.
    lower, upper : array, shape (19,)
        ``RangeOfMotion.anatomical_lower`` / ``anatomical_upper``, radians.
    joints : array of int, shape (9,)
        ``rom.joint_flags(dofs)``.
    redraws : int
        Rounds of redraws, >= 0.
    n_fit : int
        Rows redrawn around the fit, in [0, N] (0: no fit proposal).
    centre : array, shape (19,)
        The fitted posture, radians (read only with ``n_fit``).
    fit_scale : array, shape (19,)
        SD of the fit draws per DOF, radians.
    terms : tuple
        ``(chain, levels, summed, whitening, log_norm, density, nu)``, the arguments of
        ``points.fk_point_log_g`` after ``thetas`` and ``y`` (``pf.likelihood.FusedTerms``).
    y : array, shape (36,)
        The observation, metres.
    resample : bool
    rng : numpy.random.Generator
    decide : callable
        ``(thetas (M, 19)) -> (M,) bool`` for states the compiled check leaves undecided.
    clamp : callable
        ``(thetas (M, 19)) -> (M, 19)``: the stage's clamp (only its DOFs are kept).

    Returns
    -------
    StageResult
    """
    previous = as_states(previous, "previous")
    n = previous.shape[0]
    dofs = np.asarray(dofs, dtype=np.int64)
    if not 0 <= n_fit <= n:
        raise ValueError(f"n_fit must be in [0, {n}], got {n_fit}")
    chain, limbs, points, whitening, log_norm, density, nu = terms
    moved = _moved_flags(dofs)
    h = handle(rng)
    walked = np.empty((n, 19))
    rows = np.empty(n, dtype=np.int64)
    codes = np.empty(n, dtype=np.int8)
    fit_index = np.empty(int(n_fit), dtype=np.int64)
    fit_codes = np.empty(int(n_fit), dtype=np.int8)
    log_g = np.empty(n)
    out_log_weights = np.empty(n)
    index = np.empty(n, dtype=np.int64)
    taken = np.empty((n, 19)) if resample else walked
    counts = np.zeros(5, dtype=np.int64)
    values = np.zeros(3)
    log_weights = np.ascontiguousarray(log_weights, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    redraws = int(redraws)

    def call(phase: int) -> int:
        return _stage_kernel(
            phase, previous, log_weights, dofs, step_sd, moved, lower, upper, joints, redraws,
            centre, fit_scale, chain, limbs, y, points, whitening, log_norm, density, nu,
            resample, h, walked, rows, codes, fit_index, fit_codes, log_g, out_log_weights,
            index, taken, counts, values, NO_TRUNK, COMPUTE_TRUNK, NO_TRUNK,
        )  # fmt: skip

    clamped = 0
    status = call(0)
    if status == AFTER_WALK:
        clamped = finish_walk(
            previous, dofs, step_sd, moved, lower, upper, joints, h, walked, rows, codes, counts,
            decide, clamp,
        )  # fmt: skip
        status = call(1)
    if status == AFTER_FIT:
        finish_fit(walked, dofs, fit_index, fit_codes, counts, decide, clamp)
        status = call(2)
    proposed = walked
    total, ess, u = values.tolist()
    done = math.isfinite(total)
    return StageResult(
        proposed,
        clamped,
        log_g,
        total,
        out_log_weights if done else log_weights,
        ess if done else 1.0,
        u,
        index if resample and done else None,
        taken if resample and done else None,
    )


def finish_walk(
    previous: np.ndarray,
    dofs: np.ndarray,
    step_sd: np.ndarray,
    moved: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    joints: np.ndarray,
    h: np.ndarray,
    walked: np.ndarray,
    rows: np.ndarray,
    codes: np.ndarray,
    counts: np.ndarray,
    decide: Decide,
    clamp: Clamp,
) -> int:
    """The walk of a stage the kernel stopped :data:`AFTER_WALK`, finished in numpy.

    ``proposal.stage_walk_reject``'s loop from where the kernel stopped: the undecided
    states decided by ``decide``, the rounds left walked by the same kernel, then the
    states still outside clamped by ``clamp`` (only ``dofs`` kept). ``walked`` is
    completed in place; the kernel then goes on from phase 1.

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles before the stage, radians.
    dofs : array of int64
        The stage's DOFs.
    step_sd : array, shape (19,)
        The walk's SD, radians per frame.
    moved : array of bool, shape (9,)
        ``manifold.moved_joints(dofs)``.
    lower, upper : array, shape (19,)
        The anatomical bounds, radians.
    joints : array of int64, shape (9,)
        ``rom.joint_flags(dofs)``.
    h : array of uint64, shape (6,)
        ``draws.handle(rng)``.
    walked : array, shape (N, 19)
        The walk so far (written).
    rows, codes : array, shape (N,)
        The kernel's row and code buffers (read, then reused).
    counts : array of int64
        ``counts[:3] = (m, rounds_left, undecided)`` as the kernel left them.
    decide, clamp : callable
        As :func:`stage_step`.

    Returns
    -------
    int
        The walked particles clamped (``trim_reject``'s count).
    """
    m, rounds, undecided = counts[:3].tolist()
    while True:  # proposal.stage_walk_reject's loop, from where the kernel stopped
        if undecided:
            m = keep_outside(rows, codes, m, walked, decide)
        if rounds == 0 or m == 0:
            break
        m, rounds, undecided = _stage_rounds_kernel(
            previous, dofs, step_sd, moved, lower, upper, joints, False, rounds, h, walked,
            rows, m, codes,
        )  # fmt: skip
        if not undecided:
            break
    if m:
        outside = rows[:m].copy()
        walked[np.ix_(outside, dofs)] = clamp(walked[outside])[:, dofs]
    return m


def finish_fit(
    walked: np.ndarray,
    dofs: np.ndarray,
    fit_index: np.ndarray,
    fit_codes: np.ndarray,
    counts: np.ndarray,
    decide: Decide,
    clamp: Clamp,
) -> None:
    """The fit rows of a stage the kernel stopped :data:`AFTER_FIT`, finished in numpy.

    The undecided rows (``counts[3]`` of them) decided by ``decide``, the rows outside
    clamped by ``clamp`` (only ``dofs`` kept), in ``walked`` in place; the kernel then
    goes on from phase 2 (the weighing).

    Parameters
    ----------
    walked : array, shape (N, 19)
        The proposal with the fit rows drawn, radians (written).
    dofs : array of int64
    fit_index : array of int64, shape (M,)
        The rows the fit drew.
    fit_codes : array of int8, shape (M,)
        Their anatomical codes.
    counts : array of int64
        As the kernel left them.
    decide, clamp : callable
        As :func:`stage_step`.
    """
    inside = fit_codes == INSIDE
    if counts[3]:
        unsure = np.flatnonzero(fit_codes == UNDECIDED)
        inside[unsure] = decide(walked[fit_index[unsure]])
    outside = fit_index[~inside]
    if len(outside):
        walked[np.ix_(outside, dofs)] = clamp(walked[outside])[:, dofs]
