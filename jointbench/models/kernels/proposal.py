"""The particle filter's proposal in few compiled calls, drawing from the Generator inside.

Numba's nopython functions take a :class:`numpy.random.Generator` and draw from its bit
generator with numpy's own algorithms: ``rng.standard_normal()`` and ``rng.random()``
called element by element, in C order, give the values ``rng.standard_normal(shape)`` and
``rng.random(n)`` give in numpy, and leave the generator in the same state (checked
against numpy in ``tests/test_pf_proposal_kernels.py``). A normal drawn in a kernel costs
about 4 ns against numpy's 11 ns. Passing the Generator into a compiled call costs 8-13 µs (numba's
typeof and the unboxing of its bit generator), so the kernels take its
:func:`jointbench.models.kernels.draws.handle` (0.3 µs) and rebuild the Generator inside,
and each function here is one call for a whole step (issue 16):

:func:`walk_reject_box`
    The paper's proposal (``pf``): the random walk of every particle, the attitude box
    check and every round of redraws of ``motion.trim_reject``; the caller clamps what
    is left.
:func:`stage_walk_reject`
    A partitioned stage's restricted walk, its anatomical check on the stage's joints
    and its rounds of redraws (``motion.trim_reject`` through ``pf.backend.StageBox``);
    a round whose check leaves a state undecided returns to Python, which decides it
    with the numpy reference and calls again for the remaining rounds.
:func:`fit_draws`
    The fit proposal's rows (``rng.random(M)``, the partial Fisher-Yates shuffle), its
    draws around the fit (``rng.standard_normal((M, len(dofs)))``) and their check.

Each step computes its numbers with the very kernels of the path it replaces
(``manifold._integrate_kernel`` / ``_integrate_some_kernel`` on the same gathered rows,
``manifold._within_kernel``, ``rom._anatomical_codes_some_kernel``,
``resampling._without_replacement_kernel``), from the same draws in the same order, so
the particles and the generator's state after are those of the numpy-drawn path, bit
for bit: no random stream changes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from jointbench.models.kernels.draws import generator, handle
from jointbench.models.kernels.manifold import (
    _draws_around_kernel,
    _integrate_kernel,
    _integrate_some_kernel,
    _moved_flags,
    _within_kernel,
)
from jointbench.models.kernels.resampling import _without_replacement_kernel
from jointbench.models.kernels.rom import INSIDE, UNDECIDED, _anatomical_codes_some_kernel
from jointbench.models.kernels.scalar import CACHE, as_states
from jointbench.models.skeleton import N_DOF

#: ``decide(thetas (M, 19)) -> inside (M,) bool``: the numpy reference's decision of the
#: states the compiled check left undecided.
Decide = Callable[[np.ndarray], np.ndarray]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _fill_normals(rng, out) -> None:
    """``out[...] = rng.standard_normal(out.shape)``: element by element, C order, as
    numpy fills an array (the same values and generator state)."""
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = rng.standard_normal()


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _gather(source, rows, m, out) -> None:
    """``out[:m] = source[rows[:m]]`` (rows of 19)."""
    for r in range(m):
        src = rows[r]
        for j in range(19):
            out[r, j] = source[src, j]


# --- the paper's proposal: whole-state walk, attitude box, redraws -----------------------


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _walk_reject_box_kernel(previous, step_sd, lower, upper, attempts, h, out, rows) -> int:
    """``trim_reject`` of the compiled random walk checked in the attitude box; returns
    how many rows are still outside after ``attempts`` redraws (their indices in
    ``rows[:m]``, ascending). ``h``: the Generator's ``draws.handle``."""
    rng = generator(h)
    n = previous.shape[0]
    normals = np.empty((n, 19))
    _fill_normals(rng, normals)
    _integrate_kernel(previous, normals, step_sd, out)
    inside = np.empty(n, dtype=np.bool_)
    _within_kernel(out, lower, upper, inside)
    m = 0
    for i in range(n):
        if not inside[i]:
            rows[m] = i
            m += 1
    for _ in range(attempts):
        if m == 0:
            break
        # motion.propagate(previous.take(out)): the walk of the gathered rows, their own
        # (m, 19) normals, the same kernel on the same (m, 19) arrays
        start = np.empty((m, 19))
        _gather(previous, rows, m, start)
        drawn = np.empty((m, 19))
        _fill_normals(rng, drawn)
        walked = np.empty((m, 19))
        _integrate_kernel(start, drawn, step_sd, walked)
        ok = np.empty(m, dtype=np.bool_)
        _within_kernel(walked, lower, upper, ok)
        kept = 0
        for r in range(m):
            row = rows[r]
            for j in range(19):
                out[row, j] = walked[r, j]
            if not ok[r]:
                rows[kept] = row
                kept += 1
        m = kept
    return m


def walk_reject_box(
    previous: np.ndarray,
    step_sd: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    attempts: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The random walk trimmed by rejection in the attitude box, in one compiled call.

    ``motion.trim_reject`` of the compiled ``motion.random_walk`` with the ranges'
    ``within(θ, "attitude")`` (``manifold.within_box``), without its clamp: every
    particle walks by ``step_sd * rng.standard_normal((N, 19))``; the ones outside walk
    again from ``previous`` by ``rng.standard_normal((M, 19))`` (M of them, ascending
    order), up to ``attempts`` rounds. The same particles and generator state as that
    path, bit for bit.

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles at t-1, radians.
    step_sd : array, shape (19,)
        The walk's SD per DOF, radians per frame.
    lower, upper : array, shape (19,)
        The attitude box (``RangeOfMotion.lower`` / ``upper``), radians.
    attempts : int
        Rounds of redraws, >= 0.
    rng : numpy.random.Generator

    Returns
    -------
    thetas : array, shape (N, 19)
        The walked particles, radians; the rows in ``outside`` are their last redraw.
    outside : array of int, shape (K,)
        The rows still outside after the redraws, ascending (for the caller's clamp).
    """
    previous = as_states(previous, "previous")
    step_sd = np.ascontiguousarray(step_sd, dtype=np.float64)
    lower = np.ascontiguousarray(lower, dtype=np.float64)
    upper = np.ascontiguousarray(upper, dtype=np.float64)
    if step_sd.shape != (N_DOF,) or lower.shape != (N_DOF,) or upper.shape != (N_DOF,):
        raise ValueError(f"step_sd, lower and upper must have shape ({N_DOF},)")
    out = np.empty(previous.shape)
    rows = np.empty(previous.shape[0], dtype=np.int64)
    m = _walk_reject_box_kernel(
        previous, step_sd, lower, upper, int(attempts), handle(rng), out, rows
    )
    return out, rows[:m]


# --- a partitioned stage: restricted walk, anatomical check of its joints, redraws -------


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _stage_rounds_kernel(
    previous, dofs, step_sd, moved, lower, upper, joints, first, rounds, h, out, rows, m, codes
):
    """Walk and check rounds of a stage until none is left, every row is inside, or a
    round leaves a state undecided.

    ``first``: round one walks every row (``rows`` ignored, ``m`` = N); later rounds walk
    ``rows[:m]``. Returns ``(m, rounds_left, undecided)``: with ``undecided`` 0, the rows
    still outside are ``rows[:m]``; otherwise ``rows[:m]`` are the last round's rows and
    ``codes[:m]`` their codes, for the caller to decide and compact.
    """
    rng = generator(h)
    n = previous.shape[0]
    k = dofs.shape[0]
    if first:
        normals = np.empty((n, k))
        _fill_normals(rng, normals)
        _integrate_some_kernel(previous, normals, dofs, step_sd, moved, out)
        undecided = _anatomical_codes_some_kernel(out, lower, upper, joints, codes)
        rounds -= 1
        m = 0
        if undecided:
            for i in range(n):
                rows[i] = i
            return n, rounds, undecided
        for i in range(n):
            if codes[i] != 1:  # INSIDE
                rows[m] = i
                m += 1
    while rounds > 0 and m > 0:
        rounds -= 1
        start = np.empty((m, 19))
        _gather(previous, rows, m, start)
        drawn = np.empty((m, k))
        _fill_normals(rng, drawn)
        walked = np.empty((m, 19))
        _integrate_some_kernel(start, drawn, dofs, step_sd, moved, walked)
        undecided = _anatomical_codes_some_kernel(walked, lower, upper, joints, codes)
        for r in range(m):
            row = rows[r]
            for j in range(19):
                out[row, j] = walked[r, j]
        if undecided:
            return m, rounds, undecided
        kept = 0
        for r in range(m):
            if codes[r] != 1:
                rows[kept] = rows[r]
                kept += 1
        m = kept
    return m, rounds, 0


def stage_walk_reject(
    previous: np.ndarray,
    dofs: np.ndarray,
    step_sd: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    joints: np.ndarray,
    redraws: int,
    rng: np.random.Generator,
    decide: Decide,
) -> tuple[np.ndarray, np.ndarray]:
    """A partitioned stage's restricted random walk trimmed by rejection, compiled.

    ``motion.trim_reject`` of the restricted ``motion.random_walk_some`` judged on the
    stage's joints in anatomical angles (``pf.backend.StageBox.within``), without its
    clamp: the ``dofs`` move by ``step_sd * rng.standard_normal((N, len(dofs)))`` (the
    others copied), the rows outside walk again from ``previous`` by
    ``rng.standard_normal((M, len(dofs)))``, up to ``redraws`` rounds. One compiled call
    unless a check leaves states undecided (``decide`` then judges them, as
    ``rom.within_anatomical_joints`` does, and the rounds go on in a new call). The same
    particles and generator state as that path, bit for bit.

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles before the stage, radians.
    dofs : array of int
        The stage's DOFs, whole joints.
    step_sd : array, shape (19,)
        Radians per frame.
    lower, upper : array, shape (19,)
        ``RangeOfMotion.anatomical_lower`` / ``anatomical_upper``, radians.
    joints : array of int, shape (9,)
        ``rom.joint_flags(dofs)``: the joints judged.
    redraws : int
        Rounds of redraws, >= 0.
    rng : numpy.random.Generator
    decide : callable
        ``(thetas (M, 19)) -> (M,) bool``: whether undecided states are inside.

    Returns
    -------
    thetas : array, shape (N, 19)
        Radians.
    outside : array of int, shape (K,)
        The rows still outside after the redraws, ascending (for the caller's clamp).
    """
    previous = as_states(previous, "previous")
    dofs = np.asarray(dofs, dtype=np.int64)
    step_sd = np.ascontiguousarray(step_sd, dtype=np.float64)
    if step_sd.shape != (N_DOF,):
        raise ValueError(f"step_sd must have shape ({N_DOF},), got {step_sd.shape}")
    n = previous.shape[0]
    moved = _moved_flags(dofs)
    h = handle(rng)
    out = np.empty(previous.shape)
    rows = np.empty(n, dtype=np.int64)
    codes = np.empty(n, dtype=np.int8)
    m, rounds, first = n, int(redraws) + 1, True
    while True:
        m, rounds, undecided = _stage_rounds_kernel(
            previous, dofs, step_sd, moved, lower, upper, joints, first, rounds, h, out, rows,
            m, codes,
        )  # fmt: skip
        first = False
        if not undecided:
            return out, rows[:m]
        m = keep_outside(rows, codes, m, out, decide)
        if rounds == 0 or m == 0:
            return out, rows[:m]


def keep_outside(
    rows: np.ndarray, codes: np.ndarray, m: int, states: np.ndarray, decide: Decide
) -> int:
    """The round's rows still outside, first in ``rows``; returns how many.

    ``rows[:m]`` are the round's rows of ``states`` and ``codes[:m]`` the kernel's
    decisions on them (``rom.INSIDE``, ``UNDECIDED`` or outside): the reference
    (``decide``, ``within_anatomical_joints``) decides what the polynomials could not.
    """
    round_rows = rows[:m]
    inside = codes[:m] == INSIDE
    unsure = np.flatnonzero(codes[:m] == UNDECIDED)
    inside[unsure] = decide(states[round_rows[unsure]])
    left = round_rows[~inside]
    rows[: len(left)] = left
    return len(left)


# --- the fit proposal's draws on a stage --------------------------------------------------


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fit_draws_kernel(
    thetas, centre, dofs, scale, moved, lower, upper, joints, h, out, index, codes
) -> int:
    """``out``'s rows ``index`` (drawn without replacement from ``rng.random(M)``) set to
    ``thetas``' redrawn around ``centre`` on ``dofs`` (``rng.standard_normal((M,
    len(dofs)))``), and those rows' codes; returns how many are undecided. The other
    rows of ``out`` are not written (``out`` may be ``thetas``: the drawn rows are
    computed before any is written)."""
    rng = generator(h)
    n = thetas.shape[0]
    m = index.shape[0]
    uniforms = np.empty(m)
    for i in range(m):
        uniforms[i] = rng.random()
    _without_replacement_kernel(n, uniforms, index)
    normals = np.empty((m, dofs.shape[0]))
    _fill_normals(rng, normals)
    drawn = np.empty((m, 19))
    _draws_around_kernel(thetas, index, centre, normals, dofs, scale, moved, drawn)
    undecided = _anatomical_codes_some_kernel(drawn, lower, upper, joints, codes)
    for i in range(m):
        for j in range(19):
            out[index[i], j] = drawn[i, j]
    return undecided


def fit_draws(
    thetas: np.ndarray,
    n_fit: int,
    centre: np.ndarray,
    dofs: np.ndarray,
    scale: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    joints: np.ndarray,
    rng: np.random.Generator,
    decide: Decide,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fit proposal's draws on a partitioned stage, with their check, in one call.

    ``FitMixture.propose``'s numbers from the same draws in the same order:
    ``rng.random(M)`` picks the rows (``resampling.without_replacement``), then
    ``rng.standard_normal((M, len(dofs)))`` redraws their ``dofs`` around ``centre``
    (``manifold.draws_around``), and the stage's anatomical check judges them
    (undecided states by ``decide``).

    Parameters
    ----------
    thetas : array, shape (N, 19)
        The stage's bootstrap proposal, radians.
    n_fit : int
        M, the rows redrawn, in [0, N].
    centre : array, shape (19,)
        The frame's fitted posture, radians.
    dofs : array of int
        The stage's DOFs, whole joints.
    scale : array, shape (19,)
        SD of the draws per DOF, radians.
    lower, upper : array, shape (19,)
        ``RangeOfMotion.anatomical_lower`` / ``anatomical_upper``, radians.
    joints : array of int, shape (9,)
        ``rom.joint_flags(dofs)``.
    rng : numpy.random.Generator
    decide : callable
        ``(thetas (K, 19)) -> (K,) bool`` for undecided states.

    Returns
    -------
    out : array, shape (N, 19)
        ``thetas`` with the rows ``index`` redrawn.
    index : array of int, shape (M,)
    outside : array of int
        The rows of ``out`` (among ``index``, in its order) outside the ranges.
    """
    thetas = as_states(thetas)
    n = thetas.shape[0]
    if not 0 <= n_fit <= n:
        raise ValueError(f"n_fit must be in [0, {n}], got {n_fit}")
    dofs = np.asarray(dofs, dtype=np.int64)
    out = thetas.copy()
    index = np.empty(int(n_fit), dtype=np.int64)
    codes = np.empty(int(n_fit), dtype=np.int8)
    undecided = _fit_draws_kernel(
        thetas,
        np.ascontiguousarray(centre, dtype=np.float64),
        dofs,
        np.ascontiguousarray(scale, dtype=np.float64),
        _moved_flags(dofs),
        lower,
        upper,
        joints,
        handle(rng),
        out,
        index,
        codes,
    )
    inside = codes == 1
    if undecided:
        unsure = np.flatnonzero(codes == UNDECIDED)
        inside[unsure] = decide(out[index[unsure]])
    return out, index, index[~inside]
