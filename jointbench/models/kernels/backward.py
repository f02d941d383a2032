"""Compiled MCMC backward kernel of FFBSi (Bunch & Godsill 2013; Dau & Chopin 2022).

One call moves every backward trajectory's particle index at frame t by ``K``
independent Metropolis–Hastings steps. The target is the exact backward kernel
``π(i) ∝ w_t^i f(x̃_{t+1} | x_t^i)``; the proposal is the filtering weights
``q(i) = w_t^i``, so the weights cancel and a proposal ``p`` replaces the current
index ``c`` with probability ``min(1, f(x̃_{t+1} | x_t^p) / f(x̃_{t+1} | x_t^c))``.
The chain starts at the forward genealogy's ancestor (a step away from the target, so
it starts where ``π`` is large). Each step costs one transition density per
trajectory: ``O(M · K)`` a frame instead of the exact kernel's ``O(M · N)``.

Reference: :func:`jointbench.estimators.pf.ffbsi.mcmc_backward_indices` (numpy), the
same decisions (its densities through :func:`jointbench.models.rotations.difference`).
The draws (proposals and uniforms) are made by the caller from the run's
``numpy.random.Generator``; the kernel draws nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import (
    BLOCK,
    CACHE,
    REV,
    SPH,
    quat_from_rotvec,
    quat_product,
    rotvec_from_quat,
)
from jointbench.models.kernels.transition import (
    log_density,
    pair_terms,
    particle_tables,
    target_quaternions,
)
from jointbench.models.skeleton import N_DOF


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _pair_log_density(target, particle, inv_sd) -> float:
    """``-½ |difference(target, particle) / step_sd|²`` of one pair (19,) and (19,)."""
    total = 0.0
    for q in range(5):
        s = SPH[q]
        ax, ay, az, aw = quat_from_rotvec(target[s], target[s + 1], target[s + 2])
        bx, by, bz, bw = quat_from_rotvec(particle[s], particle[s + 1], particle[s + 2])
        x, y, z, w = quat_product(-ax, -ay, -az, aw, bx, by, bz, bw)
        c0, c1, c2 = rotvec_from_quat(x, y, z, w)
        v0 = c0 * inv_sd[s]
        v1 = c1 * inv_sd[s + 1]
        v2 = c2 * inv_sd[s + 2]
        total += v0 * v0 + v1 * v1 + v2 * v2
    for r in REV:
        v = (particle[r] - target[r]) * inv_sd[r]
        total += v * v
    return -0.5 * total


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _mh_kernel(targets, particles, inv_sd, start, proposals, log_u, out) -> int:
    """``out[j]``: the index after ``K`` MH steps from ``start[j]``; returns the accepted
    moves (a proposal equal to the current index is not counted)."""
    accepted = 0
    for j in range(targets.shape[0]):
        target = targets[j]
        current = start[j]
        log_f = _pair_log_density(target, particles[current], inv_sd)
        for k in range(proposals.shape[1]):
            p = proposals[j, k]
            if p == current:
                continue
            log_fp = _pair_log_density(target, particles[p], inv_sd)
            # log u < log f_p - log f_c; a current density of -inf accepts any finite one
            if log_u[j, k] < log_fp - log_f:
                current = p
                log_f = log_fp
                accepted += 1
        out[j] = current
    return accepted


def mh_backward_indices(
    targets: np.ndarray,
    particles: np.ndarray,
    inv_sd: np.ndarray,
    start: np.ndarray,
    proposals: np.ndarray,
    log_u: np.ndarray,
) -> tuple[np.ndarray, int]:
    """Particle indices at frame t after ``K`` independent MH steps per trajectory.

    Parameters
    ----------
    targets : array, shape (M, 19)
        The backward trajectories at frame t+1, radians.
    particles : array, shape (N, 19)
        The filter's particles at frame t, radians.
    inv_sd : array, shape (19,)
        ``1 / step_sd`` of the random walk, 1/rad.
    start : array of int, shape (M,)
        Each chain's first index (the ancestor), in ``[0, N)``.
    proposals : array of int, shape (M, K)
        Proposed indices, drawn from the filtering weights ``w_t``.
    log_u : array, shape (M, K)
        ``log`` of uniform draws on (0, 1).

    Returns
    -------
    index : array of int, shape (M,)
    accepted : int
        Moves accepted (of at most ``M · K``).
    """
    targets = np.ascontiguousarray(np.atleast_2d(targets), dtype=np.float64)
    particles = np.ascontiguousarray(particles, dtype=np.float64)
    inv_sd = np.ascontiguousarray(inv_sd, dtype=np.float64)
    start = np.ascontiguousarray(start, dtype=np.int64)
    proposals = np.ascontiguousarray(np.atleast_2d(proposals), dtype=np.int64)
    log_u = np.ascontiguousarray(np.atleast_2d(log_u), dtype=np.float64)
    m, n = targets.shape[0], particles.shape[0]
    if targets.shape[1] != N_DOF or particles.ndim != 2 or particles.shape[1] != N_DOF:
        raise ValueError(f"targets and particles must be (., {N_DOF})")
    if inv_sd.shape != (N_DOF,):
        raise ValueError(f"inv_sd must have shape ({N_DOF},), got {inv_sd.shape}")
    if start.shape != (m,) or proposals.shape[0] != m or log_u.shape != proposals.shape:
        raise ValueError("start (M,), proposals (M, K) and log_u (M, K) must match targets")
    for name, idx in (("start", start), ("proposals", proposals)):
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"{name} must index the {n} particles")
    out = np.empty(m, dtype=np.int64)
    accepted = _mh_kernel(targets, particles, inv_sd, start, proposals, log_u, out)
    return out, int(accepted)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _row_keys_kernel(bits, multipliers, keys) -> None:
    """``keys[i] = Σ_k bits[i, k] · multipliers[k]`` in wrapping 64-bit arithmetic."""
    for i in range(bits.shape[0]):
        h = np.uint64(0)
        for k in range(bits.shape[1]):
            h += bits[i, k] * multipliers[k]
        keys[i] = h


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _ancestor_kernel(previous_bits, ancestor_bits, multipliers, out) -> None:
    """``out[j]``: the row of ``previous_bits`` equal to ``ancestor_bits[j]`` (-1: none).

    An open-addressing table of the previous rows' keys (linear probing, the first row
    of each key kept): O(N), where a sort costs several times more at N = 512.
    """
    n = previous_bits.shape[0]
    size = 1
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    slot_key = np.zeros(size, dtype=np.uint64)
    slot_row = np.full(size, -1, dtype=np.int64)
    keys = np.empty(n, dtype=np.uint64)
    _row_keys_kernel(previous_bits, multipliers, keys)
    shift = np.uint64(32)
    for i in range(n):
        s = np.int64((keys[i] >> shift) & mask)
        while slot_row[s] >= 0 and slot_key[s] != keys[i]:
            s = np.int64((s + 1) & (size - 1))
        if slot_row[s] < 0:  # a key seen before keeps its first row
            slot_key[s] = keys[i]
            slot_row[s] = i
    wanted = np.empty(ancestor_bits.shape[0], dtype=np.uint64)
    _row_keys_kernel(ancestor_bits, multipliers, wanted)
    for j in range(ancestor_bits.shape[0]):
        s = np.int64((wanted[j] >> shift) & mask)
        while slot_row[s] >= 0 and slot_key[s] != wanted[j]:
            s = np.int64((s + 1) & (size - 1))
        i = slot_row[s]
        if i >= 0:
            for k in range(previous_bits.shape[1]):
                if previous_bits[i, k] != ancestor_bits[j, k]:
                    i = -1
                    break
        out[j] = i


def ancestor_index(
    ancestors: np.ndarray, previous: np.ndarray, multipliers: np.ndarray
) -> np.ndarray:
    """Each row of ``ancestors`` (N, 19) as an index into ``previous`` (N', 19), by bits.

    The compiled :func:`jointbench.estimators.pf.ffbsi.ancestor_index` (the same rows,
    the same choice among equal keys: the lowest index); ``multipliers`` (19,) uint64,
    odd. -1 where no row has the same bits.
    """
    previous_bits = np.ascontiguousarray(previous, dtype=np.float64).view(np.uint64)
    ancestor_bits = np.ascontiguousarray(ancestors, dtype=np.float64).view(np.uint64)
    if previous_bits.ndim != 2 or ancestor_bits.shape[1:] != previous_bits.shape[1:]:
        raise ValueError("ancestors and previous must be (., 19) arrays")
    if len(previous_bits) == 0:
        return np.full(len(ancestor_bits), -1, dtype=np.intp)
    out = np.empty(len(ancestor_bits), dtype=np.intp)
    _ancestor_kernel(
        previous_bits, ancestor_bits, np.ascontiguousarray(multipliers, np.uint64), out
    )
    return out


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _mcmc_pass_kernel(
    particles, cdfs, ancestors, inv_sd, last, u_start, u_prop, log_u, index, accepted
) -> None:
    """The whole MCMC backward pass: ``index[t]`` (M,) for t = T-2 .. 0 from ``last``.

    Per frame: the chains' starts (the ancestors; an unknown one, -1, drawn from the
    filtering weights' unnormalised CDF ``cdfs[t]`` with ``u_start``), the proposals (the
    CDF inverted at ``u_prop``) and the MH steps of :func:`_mh_kernel`'s loop.
    """
    n_frames, n = cdfs.shape
    m = last.shape[0]
    n_steps = u_prop.shape[2]
    index[n_frames - 1] = last
    for t in range(n_frames - 2, -1, -1):
        cdf = cdfs[t]
        total = cdf[n - 1]
        moves = 0
        for j in range(m):
            target = particles[t + 1, index[t + 1, j]]
            current = ancestors[t + 1, index[t + 1, j]]
            if current < 0:
                current = min(np.searchsorted(cdf, u_start[t, j] * total, side="right"), n - 1)
            log_f = _pair_log_density(target, particles[t, current], inv_sd)
            for k in range(n_steps):
                p = min(np.searchsorted(cdf, u_prop[t, j, k] * total, side="right"), n - 1)
                if p == current:
                    continue
                log_fp = _pair_log_density(target, particles[t, p], inv_sd)
                if log_u[t, j, k] < log_fp - log_f:
                    current = p
                    log_f = log_fp
                    moves += 1
            index[t, j] = current
        accepted[t] = moves


def mcmc_backward_pass(
    particles: np.ndarray,
    cdfs: np.ndarray,
    ancestors: np.ndarray,
    inv_sd: np.ndarray,
    last: np.ndarray,
    u_start: np.ndarray,
    u_prop: np.ndarray,
    log_u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's particle index of every backward path, by the MCMC kernel, one call.

    Parameters
    ----------
    particles : array, shape (T, N, 19)
        Radians.
    cdfs : array, shape (T, N)
        Each frame's filtering weights' running sum (any positive scale; the numpy
        steps': ``cumsum(exp(logw - max(logw)))``).
    ancestors : array of int, shape (T, N)
        Index into frame t-1's particles (-1: unknown).
    inv_sd : array, shape (19,)
        1/rad.
    last : array of int, shape (M,)
        The paths' indices at the last frame.
    u_start, u_prop, log_u : arrays, shapes (T-1, M), (T-1, M, K), (T-1, M, K)
        Uniforms for unknown starts and proposals, log-uniforms for the MH tests (frame
        t's at row t).

    Returns
    -------
    index : array of int, shape (T, M)
    accepted : array of int, shape (T,)
        Accepted moves per frame (0 at the last).
    """
    particles = np.ascontiguousarray(particles, dtype=np.float64)
    cdfs = np.ascontiguousarray(cdfs, dtype=np.float64)
    ancestors = np.ascontiguousarray(ancestors, dtype=np.int64)
    n_frames = particles.shape[0]
    m = len(last)
    if particles.ndim != 3 or particles.shape[2] != N_DOF:
        raise ValueError(f"particles must be (T, N, {N_DOF})")
    if cdfs.shape != particles.shape[:2] or ancestors.shape != cdfs.shape:
        raise ValueError("cdfs and ancestors must be (T, N)")
    if u_start.shape != (n_frames - 1, m) or u_prop.shape[:2] != (n_frames - 1, m):
        raise ValueError("u_start (T-1, M) and u_prop (T-1, M, K) must match")
    if log_u.shape != u_prop.shape:
        raise ValueError("log_u must have u_prop's shape")
    index = np.empty((n_frames, m), dtype=np.int64)
    accepted = np.zeros(n_frames, dtype=np.int64)
    _mcmc_pass_kernel(
        particles,
        cdfs,
        ancestors,
        np.ascontiguousarray(inv_sd, dtype=np.float64),
        np.ascontiguousarray(last, dtype=np.int64),
        np.ascontiguousarray(u_start, dtype=np.float64),
        np.ascontiguousarray(u_prop, dtype=np.float64),
        np.ascontiguousarray(log_u, dtype=np.float64),
        index,
        accepted,
    )
    return index, accepted


# --- the exact backward kernel, once per distinct target ----------------------------------


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _exact_logits(source, index, particles, logw, inv_sd, zero_below, rows, row, positions, values):
    """Frame t's backward log-weights, less each row's maximum, for the distinct targets.

    The targets are ``source[index]`` (frame t+1's particles on the paths): one row per
    distinct index, in ascending order (``np.unique``'s), and ``rows[j]`` path j's row.
    Row k is ``logw + log f(target_k | particles)`` (the numpy steps' sum); a row whose
    maximum is not finite (no particle reaches the target) is ``logw`` instead; then the
    row's maximum (NaN if any entry is) is subtracted (``row`` (N,) is the scratch). The
    entries ``exp`` does not take to exactly 0 (not below ``zero_below``) are listed,
    flat index ``k N + i`` in ``positions`` and value in ``values``.

    Returns
    -------
    (int, int)
        The distinct targets K and the listed entries.
    """
    n = particles.shape[0]
    mark = np.full(source.shape[0], -1, dtype=np.int64)
    for j in range(index.shape[0]):
        mark[index[j]] = 0
    n_rows = 0
    order = np.empty(index.shape[0], dtype=np.int64)
    for p in range(source.shape[0]):
        if mark[p] == 0:
            mark[p] = n_rows
            order[n_rows] = p
            n_rows += 1
    for j in range(index.shape[0]):
        rows[j] = mark[index[j]]
    states, table = particle_tables(particles)
    quats = np.empty((5, 4))
    terms = np.empty((19, BLOCK))
    listed = 0
    for k in range(n_rows):
        origin = source[order[k]]
        target_quaternions(origin, quats)
        for c in range(states.shape[0]):
            start = c * BLOCK
            count = min(BLOCK, n - start)
            pair_terms(quats, origin, states[c], table[c], count, inv_sd, terms)
            for i in range(count):
                row[start + i] = logw[start + i] + log_density(terms, i)
        top = _nan_max(row, n)
        if not np.isfinite(top):
            for i in range(n):
                row[i] = logw[i]
            top = _nan_max(row, n)
        for i in range(n):
            value = row[i] - top
            if not (value < zero_below):  # NaN is listed, as numpy's exp takes it
                positions[listed] = k * n + i
                values[listed] = value
                listed += 1
    return n_rows, listed


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _nan_max(row, n: int) -> float:
    """``np.max(row[:n])``: NaN if any entry is."""
    top = -np.inf
    for i in range(n):
        value = row[i]
        if value != value:
            return value
        if value > top:
            top = value
    return top


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _exact_draws(
    exp_values, positions, n_rows, rows, uniforms, particles, cumulative, index, out
) -> int:
    """Each path's index ∝ its row's weights (inverse CDF), its state, the distinct count.

    The weights (K rows of N, flat in ``cumulative``) are 0 but at ``positions``
    (``exp_values`` there); each row's running sum (``np.cumsum``'s order) is scaled by
    path j's uniform, and the index is the number of entries below it (a binary search
    where the row's sum is finite, so never decreasing), at most N - 1: the numpy steps'
    draw. ``out[j] = particles[index[j]]``.
    """
    n = particles.shape[0]
    for e in range(n_rows * n):
        cumulative[e] = 0.0
    for e in range(exp_values.shape[0]):
        cumulative[positions[e]] = exp_values[e]
    for k in range(n_rows):
        o = k * n
        running = cumulative[o]
        for i in range(1, n):
            running += cumulative[o + i]
            cumulative[o + i] = running
    seen = np.zeros(n, dtype=np.bool_)
    distinct = 0
    for j in range(rows.shape[0]):
        cdf = cumulative[rows[j] * n : (rows[j] + 1) * n]
        total = cdf[n - 1]
        u = uniforms[j] * total
        if np.isfinite(total):
            lo = 0
            hi = n
            while lo < hi:  # the first entry >= u: the count of those below
                mid = (lo + hi) // 2
                if cdf[mid] < u:
                    lo = mid + 1
                else:
                    hi = mid
            below = lo
        else:
            below = 0
            for i in range(n):
                if cdf[i] < u:
                    below += 1
        chosen = min(below, n - 1)
        index[j] = chosen
        if not seen[chosen]:
            seen[chosen] = True
            distinct += 1
        for d in range(particles.shape[1]):
            out[j, d] = particles[chosen, d]
    return distinct


def exact_backward_pass(
    particles: list[np.ndarray],
    log_weights: list[np.ndarray],
    inv_sd: np.ndarray,
    last: np.ndarray,
    uniforms: np.ndarray,
    zero_below: float,
    out: np.ndarray,
) -> np.ndarray:
    """The exact FFBSi backward draws for t = T-2 .. 0, two compiled calls a frame.

    The same draws, bit for bit, as :func:`jointbench.estimators.pf.ffbsi.backward_simulation`'s
    numpy steps with ``deduplicate``: per frame, the densities and backward CDF once per
    distinct target, each path then inverting its target's CDF at its own uniform.
    Between the two calls numpy's ``exp`` exponentiates the listed entries (numpy's own
    exponentials, whose bits a compiled ``exp`` does not always match).

    Parameters
    ----------
    particles : list of T arrays, shape (N, 19), C-contiguous float64
        Every frame's weighted particles, radians.
    log_weights : list of T arrays, shape (N,), float64
        Their normalised log-weights.
    inv_sd : array, shape (19,)
        ``1 / step_sd``, 1/rad.
    last : array of int, shape (M,)
        The paths' particle indices at the last frame.
    uniforms : array, shape (T-1, M)
        Uniforms on [0, 1); row ``s`` is frame ``T-2-s``'s (the order the frames are drawn).
    zero_below : float
        Log-weights (less their row's maximum) below this have ``exp`` exactly 0.
    out : array, shape (T, M, 19)
        Filled at frames 0 .. T-2 with the paths' states.

    Returns
    -------
    array of int, shape (T,)
        The distinct particles among the M paths at each frame (the last frame's left 0).
    """
    n_frames = len(particles)
    m = len(last)
    inv_sd = np.ascontiguousarray(inv_sd, dtype=np.float64)
    distinct = np.zeros(n_frames, dtype=np.int64)
    n_max = max((len(p) for p in particles), default=0)
    row = np.empty(n_max)
    cumulative = np.empty(m * n_max)
    positions = np.empty(m * n_max, dtype=np.int64)
    values = np.empty(m * n_max)
    rows = np.empty(m, dtype=np.int64)
    index = np.ascontiguousarray(last, dtype=np.int64)
    for t in range(n_frames - 2, -1, -1):
        n_rows, listed = _exact_logits(
            particles[t + 1],
            index,
            particles[t],
            log_weights[t],
            inv_sd,
            zero_below,
            rows,
            row,
            positions,
            values,
        )
        index = np.empty(m, dtype=np.int64)
        distinct[t] = _exact_draws(
            np.exp(values[:listed]),
            positions[:listed],
            n_rows,
            rows,
            uniforms[n_frames - 2 - t],
            particles[t],
            cumulative,
            index,
            out[t],
        )
    return distinct
