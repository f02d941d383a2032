"""Forward filtering–backward simulation (FFBSi): the particle filter's offline smoother.

Godsill, Doucet & West (2004), "Monte Carlo smoothing for nonlinear time series", JASA
99(465), section 3 (algorithm 1). The forward pass is the filter as it is; every frame's
weighted particles ``{x_t^i, w_t^i}`` (the cloud the frame's estimate is taken from,
before its resampling) are kept. At the end, ``M`` trajectories are drawn backwards:

* ``x̃_{T-1} ~ Σ_i w_{T-1}^i δ(x_{T-1}^i)``;
* for ``t = T-2 .. 0``: ``x̃_t = x_t^i`` with probability ∝ ``w_t^i · f(x̃_{t+1} | x_t^i)``,

with ``f`` the filter's own transition density: the random walk on the joint-attitude
manifold ``x_{t+1} = x_t ⊕ ε``, ``ε ~ N(0, diag(step_sd²))`` in the child's local tangent,
so ``log f(x_{t+1} | x_t) = -½ Σ_k (difference(x_t, x_{t+1})_k / step_sd_k)² + const``.
Each backward draw is one sample of the joint smoothing distribution, unlike the
resampled ancestry (which degenerates to a handful of ancestors a few frames back).

Two approximations, both of the transition density only: the Jacobian of the exponential
map (``1 + O(|ε|²)`` for steps of a few degrees) is left out, and so is the
range-of-motion trimming's normalisation (the mass of the random walk that falls inside
the ranges, below 1 only for particles at a limit). Neither changes a draw's support.

Memory and cost: ``T × N × 19`` floats for the particles and ``T × N`` for the weights
(about 19 MB for 240 frames of 512 particles), ``O(T · K · N)`` for the backward pass
with ``K <= M`` the distinct particles the trajectories pass through at a frame (the
densities and backward CDF once per distinct target, in two compiled calls a frame
with numpy's ``exp`` between them, :func:`jointbench.models.kernels.backward.exact_backward_pass`;
the same draws as one row per trajectory, bit for bit). Offline use only.

MCMC backward kernel (``mcmc_steps = K >= 1``; Bunch & Godsill 2013, "Improved particle
approximations to the joint smoothing distribution using Markov chain Monte Carlo",
IEEE TSP 61(4); Dau & Chopin 2022, "On backward smoothing algorithms", Ann. Statist.
50(6); Chopin's ``particles.smoothing.backward_sampling_mcmc``): instead of the exact
draw from ``π(i) ∝ w_t^i f(x̃_{t+1} | x_t^i)``, each trajectory's index starts at the
forward genealogy's ancestor of its particle at t+1 and takes ``K`` independent
Metropolis–Hastings steps proposing from ``w_t`` (accepted with the ratio of transition
densities, :mod:`jointbench.models.kernels.backward`). The MH kernel leaves ``π``
invariant, so the smoother targets the same distribution, at ``O(T · M · K)``. The
ancestors are ``T × N`` ints, found from the cloud's one-frame ancestry
(:func:`ancestor_index`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np

from jointbench.estimators.intervals import cloud_intervals
from jointbench.estimators.pf.state import Cloud
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF
from jointbench.types.contract import Estimate, IntervalMap

#: The diagnostics key of the distinct particles among the backward paths at a frame.
DISTINCT_KEY = "backward_distinct"
#: The diagnostics key of the MCMC backward kernel's accepted moves at a frame (0 to 1;
#: NaN for the exact kernel and the last frame).
ACCEPTED_KEY = "backward_accepted"
#: Odd 64-bit multipliers of :func:`_row_keys` (one per DOF): a row's key mixes all its bits.
_KEY_MULTIPLIERS = np.random.default_rng(20131203).integers(
    1, 2**62, N_DOF, dtype=np.uint64
) * np.uint64(2) + np.uint64(1)
#: Smallest step SD (rad) the transition density divides by: a DOF the noise model keeps
#: still would otherwise make every backward weight 0/0.
MIN_STEP_SD = 1e-9


def transition_log_density(
    targets: np.ndarray,
    particles: np.ndarray,
    step_sd: np.ndarray,
    compiled: bool = True,
    block_starts: np.ndarray | None = None,
) -> np.ndarray:
    """``log f(targets_j | particles_i)`` of the manifold random walk, up to a constant.

    Parameters
    ----------
    targets : array, shape (M, 19)
        States at frame t+1 (the backward trajectories drawn so far), radians.
    particles : array, shape (N, 19)
        The filter's particles at frame t, radians.
    step_sd : array, shape (19,)
        Per-frame SD of the random walk in the local tangent, radians.
    compiled : bool
        Use the compiled :func:`jointbench.models.kernels.manifold.difference` (one
        origin, many states) instead of :func:`jointbench.models.rotations.difference`.
    block_starts : array of int, shape (B,), optional
        First state index of each block of DOFs (ascending, from 0): the density's
        factors per block (the random walk's covariance is diagonal, so it factorises
        over any blocks of whole joints).

    Returns
    -------
    array, shape (M, N), or (M, N, B) with ``block_starts``
        ``-½ |difference(particles_i, targets_j) / step_sd|²`` (per block).
    """
    targets = np.atleast_2d(np.asarray(targets, float))
    particles = np.asarray(particles, float)
    inv_sd = 1.0 / np.maximum(np.asarray(step_sd, float), MIN_STEP_SD)
    short_blocks = block_starts is None or np.all(np.diff(np.r_[block_starts, N_DOF]) < 8)
    if compiled and short_blocks:  # one call, the same numbers (issue 16)
        from jointbench.models.kernels import manifold  # late: numba compiles on first use

        return manifold.transition_log_density(targets, particles, inv_sd, block_starts)
    if compiled:
        from jointbench.models.kernels import manifold

        squares = np.empty((len(targets), *particles.shape))
        for j, target in enumerate(targets):
            # difference(target, x_i) is minus difference(x_i, target) (the inverse
            # rotation's vector; the revolute DOFs' sign): the same squared norm.
            squares[j] = (manifold.difference(target, particles) * inv_sd) ** 2
    else:
        steps = rotations.difference(particles[None, :, :], targets[:, None, :])
        squares = (steps * inv_sd) ** 2
    if block_starts is None:
        return -0.5 * squares.sum(axis=2)
    return -0.5 * np.add.reduceat(squares, np.asarray(block_starts, np.intp), axis=2)


#: Below this ``exp`` is 0 in float64 (the smallest subnormal is ``exp(-744.4)``).
EXP_ZERO_BELOW = -750.0


def exp_underflowing(x: np.ndarray) -> np.ndarray:
    """``np.exp(x)`` bit for bit, without numpy's slow path for inputs that underflow.

    NumPy's SIMD ``exp`` takes about 5-13 ns an element whose result underflows,
    against about 1 ns otherwise (docs/issue-16/pf-ffbsi-backward.md), and a backward
    row is mostly such elements (the particles far from the target). Those entries
    (below :data:`EXP_ZERO_BELOW`) are set to their exact value 0; the others (NaN
    included) go through ``np.exp``, which computes each element on its own, so they
    get the same bits.

    Parameters
    ----------
    x : array
        Any shape.

    Returns
    -------
    array, the shape of ``x``
    """
    out = np.zeros_like(x, dtype=float)
    keep = ~(x < EXP_ZERO_BELOW)  # not ``x >= ...``: NaN stays NaN
    out[keep] = np.exp(x[keep])
    return out


def _draw_rows(
    log_weights: np.ndarray, rng: np.random.Generator, rows: np.ndarray | None = None
) -> np.ndarray:
    """One index per draw, ∝ ``exp`` of its row of ``log_weights`` (K, N) (inverse CDF).

    ``rows`` (M,) names each draw's row (None: one draw per row, ``M = K``): rows shared
    by several draws are exponentiated and summed once, and each draw still takes its
    own uniform, in draw order, so the indices are those of the rows repeated (M, N)
    bit for bit (each row's numbers depend on that row alone). Rows that are ``-inf``
    everywhere must have been replaced by the caller.
    """
    top = np.max(log_weights, axis=1, keepdims=True)
    weights = exp_underflowing(log_weights - top)
    cdf = np.cumsum(weights, axis=1)
    n = log_weights.shape[1]
    if rows is None:
        u = rng.random(len(cdf)) * cdf[:, -1]
        return np.minimum((cdf < u[:, None]).sum(axis=1), n - 1)
    u = rng.random(len(rows)) * cdf[rows, -1]
    if 4 * len(cdf) > len(rows) or not np.isfinite(cdf[:, -1]).all():
        index = (cdf[rows] < u[:, None]).sum(axis=1)
    else:
        # Few distinct rows, all finite: a running sum of weights >= 0 never decreases,
        # so the count of its entries below u is its left insertion point.
        index = np.empty(len(rows), dtype=np.intp)
        for k in range(len(cdf)):
            draws = rows == k
            index[draws] = np.searchsorted(cdf[k], u[draws], side="left")
    return np.minimum(index, n - 1)


def _backward_draw(
    logw: np.ndarray,
    log_f: np.ndarray,
    rng: np.random.Generator,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """Indices ∝ ``w_t^i f(x̃_{t+1,j} | x_t^i)``; ``log_f`` (K, N), one row per distinct
    target, ``rows`` (M,) each draw's target (None: one draw per row). A target no
    particle reaches (every product 0) falls back on the filter's weights alone."""
    backward = logw[None, :] + log_f
    dead = ~np.isfinite(backward.max(axis=1))
    if dead.any():
        backward[dead] = logw
    return _draw_rows(backward, rng, rows)


def _row_keys(thetas: np.ndarray) -> np.ndarray:
    """A 64-bit key per row of ``thetas`` (N, 19) from its exact bits (wrapping integer
    arithmetic: equal rows give equal keys, whatever their position)."""
    bits = np.ascontiguousarray(thetas, dtype=np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        return (bits * _KEY_MULTIPLIERS).sum(axis=1, dtype=np.uint64)


def ancestor_index(
    ancestors: np.ndarray, previous: np.ndarray, compiled: bool = True
) -> np.ndarray:
    """Each particle's ancestor as an index into the previous frame's particles.

    The forward pass's one-frame ancestry (``Cloud.ancestry`` at lag 1, re-indexed at
    every resampling) holds the ancestors' postures: exact copies of rows of the
    previous frame's weighted cloud, so each is found by its bits (a 64-bit key per row,
    a stable sort and a binary search; the row then compared bit for bit).

    Parameters
    ----------
    ancestors : array, shape (N, 19)
        The ancestors' postures, radians.
    previous : array, shape (N', 19)
        The previous frame's particles (the stored weighted cloud), radians.
    compiled : bool
        :func:`jointbench.models.kernels.backward.ancestor_index` (the same indices)
        instead of these numpy steps.

    Returns
    -------
    array of int, shape (N,)
        Index into ``previous`` (of equal rows, the first by key order); -1 where no
        row has the same bits (the MCMC kernel then starts that chain from the
        filtering weights instead).
    """
    if compiled:
        from jointbench.models.kernels import backward

        return backward.ancestor_index(ancestors, previous, _KEY_MULTIPLIERS)
    previous = np.ascontiguousarray(previous, dtype=np.float64)
    ancestors = np.ascontiguousarray(ancestors, dtype=np.float64)
    keys = _row_keys(previous)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    wanted = _row_keys(ancestors)
    pos = np.minimum(np.searchsorted(sorted_keys, wanted), len(order) - 1)
    index = order[pos]
    found = np.all(previous[index].view(np.uint64) == ancestors.view(np.uint64), axis=1)
    return np.where(found, index, -1).astype(np.intp)


def _invert_cdf(cdf: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Indices at ``uniforms`` (any shape) of the running sum ``cdf`` (N,) of weights:
    the inverse CDF, as the compiled pass does it."""
    return np.minimum(np.searchsorted(cdf, uniforms * cdf[-1], side="right"), len(cdf) - 1)


def mcmc_backward_indices(
    targets: np.ndarray,
    particles: np.ndarray,
    inv_sd: np.ndarray,
    start: np.ndarray,
    proposals: np.ndarray,
    log_u: np.ndarray,
    compiled: bool = True,
) -> tuple[np.ndarray, int]:
    """``K`` independent MH steps of the backward kernel per trajectory.

    Target ``π(i) ∝ w_t^i f(x̃_{t+1,j} | x_t^i)``, proposal ``w_t`` (so the acceptance is
    the ratio of transition densities). Compiled:
    :func:`jointbench.models.kernels.backward.mh_backward_indices`; this numpy loop over
    the ``K`` steps is its reference.

    Parameters
    ----------
    targets : array, shape (M, 19)
        The trajectories at frame t+1, radians.
    particles : array, shape (N, 19)
        Frame t's particles, radians.
    inv_sd : array, shape (19,)
        ``1 / step_sd``, 1/rad.
    start : array of int, shape (M,)
        First index of each chain.
    proposals : array of int, shape (M, K)
        Drawn from the filtering weights.
    log_u : array, shape (M, K)
        Log-uniforms.
    compiled : bool

    Returns
    -------
    index : array of int, shape (M,)
    accepted : int
        Accepted moves to another index.
    """
    if compiled:
        from jointbench.models.kernels import backward  # late: numba compiles on first use

        return backward.mh_backward_indices(targets, particles, inv_sd, start, proposals, log_u)
    targets = np.atleast_2d(np.asarray(targets, float))

    def log_f(index: np.ndarray) -> np.ndarray:
        steps = rotations.difference(targets, particles[index])
        return -0.5 * np.sum((steps * inv_sd) ** 2, axis=1)

    current = np.asarray(start, np.intp).copy()
    current_log_f = log_f(current)
    accepted = 0
    for k in range(proposals.shape[1]):
        proposed = np.asarray(proposals[:, k], np.intp)
        proposed_log_f = log_f(proposed)
        with np.errstate(invalid="ignore"):
            move = (proposed != current) & (log_u[:, k] < proposed_log_f - current_log_f)
        accepted += int(move.sum())
        current = np.where(move, proposed, current)
        current_log_f = np.where(move, proposed_log_f, current_log_f)
    return current, accepted


class BackwardPaths(NamedTuple):
    """What :func:`backward_simulation` drew.

    Attributes
    ----------
    paths : array, shape (T, M, 19)
        The backward trajectories, radians.
    distinct : array, shape (T,)
        Distinct particles among the M draws at each frame (with blocks: the mean over
        the blocks): M for independent draws, 1 when every path went through one
        particle (the path degeneracy FFBSi is meant to avoid).
    accepted : array, shape (T,)
        The MCMC backward kernel's accepted moves at each frame, as a fraction of
        ``M · K``; NaN for the exact kernel (and at the last frame, drawn exactly).
    """

    paths: np.ndarray
    distinct: np.ndarray
    accepted: np.ndarray


def joint_block_starts() -> np.ndarray:
    """First state index of each joint (:data:`jointbench.models.skeleton.JOINTS` order)."""
    return np.array(sorted(s.start for s in JOINT_SLICES.values()), dtype=np.intp)


def _block_densities(
    block_index: np.ndarray,
    bounds: list[tuple[int, int]],
    previous: np.ndarray,
    particles: np.ndarray,
    step_sd: np.ndarray,
    compiled: bool,
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """The blocked kernel's densities once per distinct particle of each block.

    A block of whole joints has a density that depends on the target's own DOFs in
    that block only. So K synthetic targets suffice, K the most distinct particles any
    block's column of ``block_index`` (M, B) holds: target k's DOFs of block b are
    those of the k-th distinct particle (of ``previous``, frame t+1) in block b's
    column, the last one repeated where that column has fewer. One call gives every
    block's rows.

    Returns
    -------
    log_f : array, shape (K, N, B)
    rows : list of B arrays of int, shape (M,)
        Each path's row of ``log_f`` for each block.
    """
    uniques: list[np.ndarray] = []
    rows: list[np.ndarray | None] = []
    for b in range(len(bounds)):
        unique, inverse = np.unique(block_index[:, b], return_inverse=True)
        uniques.append(unique)
        rows.append(inverse)
    n_rows = max(len(unique) for unique in uniques)
    targets = np.empty((n_rows, previous.shape[1]))
    for (lo, hi), unique in zip(bounds, uniques, strict=True):
        padded = np.concatenate([unique, np.repeat(unique[-1:], n_rows - len(unique))])
        targets[:, lo:hi] = previous[padded, lo:hi]
    starts = np.array([lo for lo, _hi in bounds], dtype=np.intp)
    return transition_log_density(targets, particles, step_sd, compiled, starts), rows


def backward_simulation(
    particles: list[np.ndarray] | np.ndarray,
    log_weights: list[np.ndarray] | np.ndarray,
    step_sd: np.ndarray,
    n_trajectories: int,
    rng: np.random.Generator,
    compiled: bool = True,
    block_starts: np.ndarray | None = None,
    ancestors: list[np.ndarray] | np.ndarray | None = None,
    mcmc_steps: int = 0,
    deduplicate: bool = True,
) -> BackwardPaths:
    """Draw ``n_trajectories`` smoothing trajectories backwards (Godsill et al. 2004).

    Parameters
    ----------
    particles : sequence of T arrays, shape (N, 19)
        Every frame's particles, radians (the forward pass's weighted clouds).
    log_weights : sequence of T arrays, shape (N,)
        Their normalised log-weights.
    step_sd : array, shape (19,)
        Per-frame SD of the random walk, radians.
    n_trajectories : int
        M, >= 1.
    rng : numpy.random.Generator
    compiled : bool
        See :func:`transition_log_density`.
    block_starts : array of int, optional
        None (default): the exact algorithm, one particle index per path and frame.
        Blocks of whole joints (e.g. :func:`joint_block_starts`): each block's index is
        drawn on its own, ∝ ``w_t^i f_b(x̃_{t+1}[b] | x_t^i[b])``, and the frame's state
        assembled from the blocks' particles. This is the blocked approximation of
        Finke & Singh (2017), "Approximate smoothing and parameter estimation in
        high-dimensional state-space models", IEEE TSP 65(22): biased (it drops the
        dependence between blocks given the next frame), but its backward weights do not
        degenerate with the state's dimension.
    ancestors : sequence of T arrays of int, shape (N,), optional
        Frame t's particles' ancestors as indices into frame t-1's (-1: unknown; frame
        0's unused), from :func:`ancestor_index`. Needed with ``mcmc_steps``.
    mcmc_steps : int
        0 (default): the exact backward kernel, ``O(M · N)`` densities a frame. K >= 1:
        the MCMC backward kernel (Bunch & Godsill 2013; Dau & Chopin 2022), each chain
        started at the ancestor and moved by K MH steps, ``O(M · K)`` a frame; the same
        target. Not with ``block_starts``.
    deduplicate : bool
        True (default): the exact kernel's transition densities and backward CDF once
        per *distinct* target (the paths share a few particles a frame), each path
        then drawing with its own uniform, in path order, from its target's CDF; with
        blocks, once per distinct particle of each block. The same draws, bit for bit,
        as False: every path's row computed on its own (the reference, for tests).

    Returns
    -------
    BackwardPaths
    """
    n_frames = len(particles)
    if n_trajectories < 1:
        raise ValueError(f"n_trajectories must be >= 1, got {n_trajectories}")
    if mcmc_steps < 0:
        raise ValueError(f"mcmc_steps must be >= 0, got {mcmc_steps}")
    if mcmc_steps and (ancestors is None or block_starts is not None):
        raise ValueError("the MCMC backward kernel needs ancestors and no block_starts")
    if n_frames == 0:
        empty = np.empty(0)
        return BackwardPaths(np.empty((0, n_trajectories, len(step_sd))), empty, empty)
    n_dof = particles[0].shape[1]
    out = np.empty((n_frames, n_trajectories, n_dof))
    distinct = np.empty(n_frames)
    accepted = np.full(n_frames, np.nan)
    last = np.asarray(log_weights[-1], float)
    index = _draw_rows(np.broadcast_to(last, (n_trajectories, len(last))), rng)
    out[-1] = particles[-1][index]
    distinct[-1] = len(np.unique(index))
    if mcmc_steps:
        # Every uniform drawn up front (the same numbers for the compiled pass and the
        # numpy loop): unknown starts, proposals, MH tests; frame t's at row t.
        inv_sd = 1.0 / np.maximum(np.asarray(step_sd, float), MIN_STEP_SD)
        shape = (n_frames - 1, n_trajectories)
        u_start = rng.random(shape)
        u_prop = rng.random((*shape, mcmc_steps))
        log_u = np.log(rng.random((*shape, mcmc_steps)))
        # The filtering weights' running sums, once for both paths (the same numbers).
        logws = np.stack(log_weights)
        cdfs = np.cumsum(np.exp(logws - logws.max(axis=1, keepdims=True)), axis=1)
        if compiled:
            from jointbench.models.kernels import backward

            indices, moves = backward.mcmc_backward_pass(
                np.stack(particles),
                cdfs,
                np.stack(ancestors),
                inv_sd,
                index,
                u_start,
                u_prop,
                log_u,
            )
        else:
            indices = np.empty((n_frames, n_trajectories), dtype=np.intp)
            moves = np.zeros(n_frames, dtype=np.intp)
            indices[-1] = index
            for t in range(n_frames - 2, -1, -1):
                start = np.asarray(ancestors[t + 1], np.intp)[indices[t + 1]]
                unknown = start < 0  # no ancestor found: the chain starts from the weights
                start = np.where(unknown, _invert_cdf(cdfs[t], u_start[t]), start)
                proposals = _invert_cdf(cdfs[t], u_prop[t])
                indices[t], moves[t] = mcmc_backward_indices(
                    particles[t + 1][indices[t + 1]],
                    particles[t],
                    inv_sd,
                    start,
                    proposals,
                    log_u[t],
                    compiled=False,
                )
        for t in range(n_frames):
            out[t] = particles[t][indices[t]]
        ordered = np.sort(indices, axis=1)
        distinct[:] = 1 + np.count_nonzero(np.diff(ordered, axis=1), axis=1)
        accepted[:-1] = moves[:-1] / (n_trajectories * mcmc_steps)
        return BackwardPaths(out, distinct, accepted)
    bounds = None
    if block_starts is not None:
        starts = np.asarray(block_starts, np.intp)
        bounds = list(zip(starts, [*starts[1:], n_dof], strict=True))
        # Each block's particle index of every path at t+1 (the targets' blocks).
        block_index = np.repeat(index[:, None], len(bounds), axis=1)
        # A block's density depends on its own DOFs alone only if it holds whole joints.
        deduplicate = deduplicate and set(starts.tolist()) <= set(joint_block_starts().tolist())
    if compiled and deduplicate and bounds is None:
        # The same draws in two compiled calls a frame (numpy's exp between them): one
        # uniform per path and frame, drawn up front in the loop's order (a Generator's
        # doubles are the same drawn at once or frame by frame).
        from jointbench.models.kernels import backward

        counts = backward.exact_backward_pass(
            [np.ascontiguousarray(p, dtype=np.float64) for p in particles],
            [np.ascontiguousarray(w, dtype=np.float64) for w in log_weights],
            1.0 / np.maximum(np.asarray(step_sd, float), MIN_STEP_SD),
            index,
            rng.random((n_frames - 1, n_trajectories)),
            EXP_ZERO_BELOW,
            out,
        )
        distinct[:-1] = counts[:-1]
        return BackwardPaths(out, distinct, accepted)
    unique, rows = np.unique(index, return_inverse=True)
    for t in range(n_frames - 2, -1, -1):
        logw = np.asarray(log_weights[t], float)
        if bounds is None:
            if deduplicate:
                # out[t + 1] = particles[t + 1][index]: a density row depends on its
                # target alone, so one row per distinct index, shared by its paths.
                targets, paths_rows = particles[t + 1][unique], rows
            else:
                targets, paths_rows = out[t + 1], None
            log_f = transition_log_density(targets, particles[t], step_sd, compiled)
            index = _backward_draw(logw, log_f, rng, paths_rows)
            out[t] = particles[t][index]
            unique, rows = np.unique(index, return_inverse=True)
            distinct[t] = len(unique)
            continue
        if deduplicate:
            log_f, block_rows = _block_densities(
                block_index, bounds, particles[t + 1], particles[t], step_sd, compiled
            )
        else:
            log_f = transition_log_density(
                out[t + 1], particles[t], step_sd, compiled, block_starts
            )
            block_rows = [None] * len(bounds)
        counts = []
        for b, (lo, hi) in enumerate(bounds):
            index = _backward_draw(logw, log_f[:, :, b], rng, block_rows[b])
            out[t, :, lo:hi] = particles[t][index, lo:hi]
            block_index[:, b] = index
            counts.append(len(np.unique(index)))
        distinct[t] = float(np.mean(counts))
    return BackwardPaths(out, distinct, accepted)


class BackwardSimulationSmoother:
    """The particle filter's FFBSi output stage (lag 0: it keeps no ancestry).

    The same interface as :class:`jointbench.estimators.pf.smoothing.FixedLagSmoother`:
    ``revise`` stores each frame's weighted cloud, ``emitted`` its filtered estimate, and
    :meth:`smooth` (at the end of the recording) draws the backward trajectories and
    returns new :class:`Estimate` objects; the streamed ones are never touched.

    Parameters
    ----------
    n_trajectories : int
        M backward trajectories.
    step_sd : array, shape (19,)
        The filter's per-frame random-walk SDs (after ``step_scale``), radians.
    weighted_mean : callable
        ``(thetas (M, 19), weights (M,)) -> (19,)``: the backend's manifold mean.
    tangent_covariance : callable or None
        ``(thetas, mean, weights) -> (19, 19)``; None: no covariance reported.
    rng : numpy.random.Generator
        The backward pass's own generator (spawned from the run's, so the forward pass
        draws exactly what the filter alone would).
    compiled : bool
        The compiled ``difference`` kernel for the transition density.
    block_starts : array of int, optional
        Blocked backward kernel (:func:`backward_simulation`); None: exact FFBSi.
    mcmc_steps : int
        0: the exact backward kernel. K >= 1: the MCMC backward kernel with K MH steps;
        the smoother then asks the forward pass for a one-frame ancestry (``lag`` 1) to
        find each particle's ancestor.

    Each revised estimate's diagnostics add ``backward_distinct``: the distinct particles
    among the M paths at that frame (:class:`BackwardPaths`), and with the MCMC kernel
    ``backward_accepted``.
    """

    def __init__(
        self,
        n_trajectories: int,
        step_sd: np.ndarray,
        weighted_mean: Callable[[np.ndarray, np.ndarray], np.ndarray],
        tangent_covariance: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None,
        rng: np.random.Generator,
        compiled: bool = True,
        block_starts: np.ndarray | None = None,
        mcmc_steps: int = 0,
    ) -> None:
        self.n_trajectories = int(n_trajectories)
        self.block_starts = block_starts
        self.mcmc_steps = int(mcmc_steps)
        #: Frames of ancestry the forward pass keeps (``smc_step`` reads it): the MCMC
        #: kernel's chains start at the ancestors, the exact kernel needs none.
        self.lag = 1 if self.mcmc_steps else 0
        self.step_sd = np.asarray(step_sd, float).copy()
        self.weighted_mean = weighted_mean
        self.tangent_covariance = tangent_covariance
        self.rng = rng
        self.compiled = compiled
        # One copy a frame, in a list: a preallocated (T, N, 19) buffer grown by doubling
        # was slower here, its fresh pages (tens of MB) costing more to fault in than
        # the per-frame copies, which reuse the heap's (docs/issue-16/pf-ffbsi-backward.md).
        self._particles: list[np.ndarray] = []
        self._log_weights: list[np.ndarray] = []
        self._ancestors: list[np.ndarray] = []
        self._filtered: list[Estimate] = []
        #: The backward draws, once per recording (None: not yet).
        self.backward_: BackwardPaths | None = None

    @property
    def trajectories_(self) -> np.ndarray | None:
        """The backward trajectories, shape (T, M, 19), radians (None: not drawn yet)."""
        return None if self.backward_ is None else self.backward_.paths

    @property
    def forward_record(self) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """What the forward pass left: per frame the particles (N, 19), their normalised
        log-weights (N,) and (with the MCMC kernel; else empty) their ancestors (N,)
        as indices into the previous frame's particles. For drawing other backward
        passes from one forward pass (:func:`backward_simulation`); not copies."""
        return self._particles, self._log_weights, self._ancestors

    def revise(self, frame: int, cloud: Cloud, weights: np.ndarray) -> None:
        """Store frame ``frame``'s weighted particles (before its resampling)."""
        if frame != len(self._particles):
            raise ValueError(
                f"FFBSi expects frames in order: got {frame}, next {len(self._particles)}"
            )
        thetas = np.array(cloud.particles.thetas, dtype=float)
        if self.mcmc_steps:
            # Frame 0 has no previous frame (and no ancestry): its row is never read.
            self._ancestors.append(
                ancestor_index(cloud.ancestry[-1], self._particles[-1], self.compiled)
                if frame > 0 and cloud.ancestry
                else np.full(len(thetas), -1, dtype=np.intp)
            )
        self._particles.append(thetas)
        self._log_weights.append(np.array(cloud.log_weights, dtype=float))
        self.backward_ = None

    def emitted(self, frame: int, estimate: Estimate) -> None:
        """Store frame ``frame``'s filtered estimate (the template of its revision)."""
        self._filtered.append(estimate)

    def revisions(self) -> Mapping[int, Estimate]:
        """The smoothed estimates without intervals; see :meth:`smooth`."""
        return self.smooth(None)

    def smooth(self, interval_map: IntervalMap | None) -> Mapping[int, Estimate]:
        """New estimates by frame from the backward trajectories of the frames so far.

        The backward pass runs once (its draws are kept in ``backward_`` until the
        next frame), so calling this again, with or without intervals, gives the same
        states.

        Parameters
        ----------
        interval_map : IntervalMap or None
            The angles to report 90% intervals in, from the backward trajectories'
            angles (equal weights); None: no intervals.

        Returns
        -------
        dict of int to Estimate
            Per frame: the manifold mean of the M trajectories as the state, their
            tangent covariance (if the filter reports one), their intervals; the valid,
            partial and diagnostics fields of the filtered estimate, with
            ``backward_distinct``.
        """
        if self.backward_ is None:
            particles, log_weights, ancestors = self.forward_record
            self.backward_ = backward_simulation(
                particles,
                log_weights,
                self.step_sd,
                self.n_trajectories,
                self.rng,
                self.compiled,
                self.block_starts,
                ancestors if self.mcmc_steps else None,
                self.mcmc_steps,
            )
        paths, distinct, accepted = self.backward_
        equal = np.full(self.n_trajectories, 1.0 / self.n_trajectories)
        smoothed: dict[int, Estimate] = {}
        for t, filtered in enumerate(self._filtered[: len(paths)]):
            mean = np.array(self.weighted_mean(paths[t], equal), dtype=float)
            cov = None
            if self.tangent_covariance is not None and filtered.covariance is not None:
                cov = np.array(self.tangent_covariance(paths[t], mean, equal), dtype=float)
            intervals = (
                None if interval_map is None else cloud_intervals(paths[t], equal, interval_map)
            )
            smoothed[t] = dataclasses.replace(
                filtered,
                state=mean,
                covariance=cov,
                intervals=intervals,
                interval_joints=() if interval_map is None else interval_map.joints,
                diagnostics={
                    **filtered.diagnostics,
                    DISTINCT_KEY: float(distinct[t]),
                    **({ACCEPTED_KEY: float(accepted[t])} if self.mcmc_steps else {}),
                },
            )
        return smoothed
