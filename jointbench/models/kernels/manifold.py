"""Compiled manifold steps on many states: integrate, random walk, weighted mean,
difference, tangent covariance and the attitude-space range check.

References: :mod:`jointbench.models.rotations` and ``RangeOfMotion.within(θ, "attitude")``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import (
    BLOCK,
    CACHE,
    CHUNK,
    ONES,
    REV,
    SPH,
    TWO_PI,
    as_states,
    checked_out,
    compose_rotvec,
    load_block,
    quat_from_rotvec,
    quat_product,
    rotvec_from_quat,
    select_float,
    store_block,
)
from jointbench.models.kernels.transition import (
    log_density,
    pair_terms,
    particle_tables,
    target_quaternions,
)
from jointbench.models.skeleton import (
    N_DOF,
)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _compose_into(states, steps, result, i: int, s: int) -> None:
    o = s * BLOCK + i
    c0, c1, c2 = compose_rotvec(
        states[o],
        states[o + BLOCK],
        states[o + 2 * BLOCK],
        steps[o],
        steps[o + BLOCK],
        steps[o + 2 * BLOCK],
    )
    result[o] = c0
    result[o + BLOCK] = c1
    result[o + 2 * BLOCK] = c2


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _integrate_block(states, steps, count, result) -> None:
    """``result = states ⊕ steps`` on (19 x B) blocks."""
    b = BLOCK
    for i in range(count):
        _compose_into(states, steps, result, i, 0)
        _compose_into(states, steps, result, i, 3)
        _compose_into(states, steps, result, i, 7)
        _compose_into(states, steps, result, i, 11)
        _compose_into(states, steps, result, i, 15)
        result[6 * b + i] = states[6 * b + i] + steps[6 * b + i]
        result[10 * b + i] = states[10 * b + i] + steps[10 * b + i]
        result[14 * b + i] = states[14 * b + i] + steps[14 * b + i]
        result[18 * b + i] = states[18 * b + i] + steps[18 * b + i]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _integrate_some_block(states, steps, count, result, moved) -> None:
    """``_integrate_block`` on the joints whose flag in ``moved`` (9,) is set; the others
    are copied (a zero step is not the identity to the last bit). Joint order: the 3-DOF
    joints at ``SPH``, then the 1-DOF ones at ``REV``."""
    b = BLOCK
    for k in range(5):
        s = SPH[k]
        if moved[k]:
            for i in range(count):
                _compose_into(states, steps, result, i, s)
        else:
            for j in range(s * b, (s + 3) * b):
                result[j] = states[j]
    for k in range(4):
        r = REV[k]
        if moved[5 + k]:
            for i in range(count):
                result[r * b + i] = states[r * b + i] + steps[r * b + i]
        else:
            for i in range(count):
                result[r * b + i] = states[r * b + i]


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _integrate_blocks(thetas, deltas, scale, moved, everything, out):
    """``out = thetas ⊕ (scale * deltas)`` block by block, scale per DOF (19,); with
    ``everything`` false only the joints flagged in ``moved`` (9,) move. ``out`` may be
    ``thetas``."""
    states = np.empty(19 * BLOCK)
    steps = np.empty(19 * BLOCK)
    result = np.empty(19 * BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_block(thetas, start, count, states)
        load_block(deltas, start, count, steps)
        for j in range(19):
            scale_j = scale[j]
            for i in range(count):
                steps[j * BLOCK + i] *= scale_j
        if everything:
            _integrate_block(states, steps, count, result)
        else:
            _integrate_some_block(states, steps, count, result, moved)
        store_block(result, start, count, out)


_ALL_JOINTS = np.ones(9, dtype=np.bool_)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _integrate_kernel(thetas, deltas, scale, out):
    """``out = thetas ⊕ (scale * deltas)``, scale per DOF (19,); ``out`` may be ``thetas``."""
    _integrate_blocks(thetas, deltas, scale, _ALL_JOINTS, True, out)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _integrate_some_kernel(thetas, normals, dofs, scale, moved, out):
    """``_integrate_kernel`` moving only the joints flagged in ``moved`` (9,), by compact
    steps: ``normals`` (N, len(dofs)), column k the step of ``dofs[k]``, times ``scale``.

    The other joints are copied, and only the moved joints' columns are loaded into
    blocks (a stage moves one joint or two of nine: moving all 19 columns through the
    blocks cost more than the composition). The same ``_compose_into`` on the same
    numbers as ``_integrate_blocks``, so the same bits.
    """
    n = thetas.shape[0]
    column = np.full(19, -1, dtype=np.int64)
    for k in range(dofs.shape[0]):
        column[dofs[k]] = k
    for i in range(n):
        for j in range(19):
            out[i, j] = thetas[i, j]
    states = np.empty(3 * BLOCK)
    steps = np.empty(3 * BLOCK)
    result = np.empty(3 * BLOCK)
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        for k in range(5):
            if not moved[k]:
                continue
            s = SPH[k]
            for c in range(3):
                col, sc = column[s + c], scale[s + c]
                for i in range(count):
                    states[c * BLOCK + i] = thetas[start + i, s + c]
                    steps[c * BLOCK + i] = normals[start + i, col] * sc
            for i in range(count):
                _compose_into(states, steps, result, i, 0)
            for c in range(3):
                for i in range(count):
                    out[start + i, s + c] = result[c * BLOCK + i]
        for k in range(4):
            if not moved[5 + k]:
                continue
            r = REV[k]
            col, sc = column[r], scale[r]
            for i in range(count):
                out[start + i, r] = thetas[start + i, r] + normals[start + i, col] * sc


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _accumulate_moments(work, i: int, w_i: float, j: int, s: int, p: int) -> None:
    """Add ``w q q^T`` of joint j (state rows s..s+2) to its partial sums at row ``p``."""
    o = s * BLOCK + i
    q0, q1, q2, q3 = quat_from_rotvec(work[o], work[o + BLOCK], work[o + 2 * BLOCK])
    add_outer_moments(work, p + 10 * j * BLOCK + i, w_i, q0, q1, q2, q3)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def add_outer_moments(work, e: int, w_i: float, q0: float, q1: float, q2: float, q3: float):
    """Add ``w q q^T``'s 10 upper-triangle entries to the lane's sums at rows ``e``,
    ``e + BLOCK``, ... (the layout of :func:`_moments_block`)."""
    b = BLOCK
    work[e] += w_i * q0 * q0
    work[e + b] += w_i * q0 * q1
    work[e + 2 * b] += w_i * q0 * q2
    work[e + 3 * b] += w_i * q0 * q3
    work[e + 4 * b] += w_i * q1 * q1
    work[e + 5 * b] += w_i * q1 * q2
    work[e + 6 * b] += w_i * q1 * q3
    work[e + 7 * b] += w_i * q2 * q2
    work[e + 8 * b] += w_i * q2 * q3
    work[e + 9 * b] += w_i * q3 * q3


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _moments_block(work: np.ndarray, count: int) -> None:
    """Add a block's ``w q q^T`` and ``w angle`` to the per-lane partial sums.

    ``work`` holds the states (rows 0-18), the weights (row 19) and the partial sums
    (rows 20-73: 10 upper-triangle entries per 3-DOF joint, then the 4 angles). One buffer,
    so that LLVM sees every access at a constant distance and vectorises without checks.
    """
    b = BLOCK
    p = 20 * b
    for i in range(count):
        w_i = work[19 * b + i]
        _accumulate_moments(work, i, w_i, 0, 0, p)
        _accumulate_moments(work, i, w_i, 1, 3, p)
        _accumulate_moments(work, i, w_i, 2, 7, p)
        _accumulate_moments(work, i, w_i, 3, 11, p)
        _accumulate_moments(work, i, w_i, 4, 15, p)
        work[p + 50 * b + i] += w_i * work[6 * b + i]
        work[p + 51 * b + i] += w_i * work[10 * b + i]
        work[p + 52 * b + i] += w_i * work[14 * b + i]
        work[p + 53 * b + i] += w_i * work[18 * b + i]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _moments_kernel(thetas, weights, moments, rev_mean):
    """Sums over particles of ``w q q^T`` per 3-DOF joint (5, 4, 4) and of ``w angle`` (4,)."""
    b = BLOCK
    # Per-lane partial sums, added across lanes only at the end: the block loop stays a
    # SIMD loop without reassociating any sum.
    work = np.zeros(74 * b)
    p = 20 * b
    n = thetas.shape[0]
    for start in range(0, n, b):
        count = min(b, n - start)
        load_block(thetas, start, count, work)
        for i in range(count):
            work[19 * b + i] = weights[start + i]
        _moments_block(work, count)
    for j in range(5):
        e = 10 * j
        for a in range(4):
            for c in range(a, 4):
                value = 0.0
                for i in range(b):
                    value += work[p + e * b + i]
                moments[j, a, c] = value
                moments[j, c, a] = value
                e += 1
    for j in range(4):
        value = 0.0
        for i in range(b):
            value += work[p + (50 + j) * b + i]
        rev_mean[j] = value


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _relative_into(states, result, i: int, s: int, q) -> None:
    """``result[s:s+3] = log(exp(a)^T exp(θ_i[s:s+3]))`` with ``q`` the quaternion of a."""
    o = s * BLOCK + i
    bx, by, bz, bw = quat_from_rotvec(states[o], states[o + BLOCK], states[o + 2 * BLOCK])
    x, y, z, w = quat_product(-q[0], -q[1], -q[2], q[3], bx, by, bz, bw)
    c0, c1, c2 = rotvec_from_quat(x, y, z, w)
    result[o] = c0
    result[o + BLOCK] = c1
    result[o + 2 * BLOCK] = c2


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _quat4(quats: np.ndarray, j: int):
    return quats[j, 0], quats[j, 1], quats[j, 2], quats[j, 3]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _difference_block(states, count, quats, origin, result) -> None:
    """``result = difference(origin, states)`` on (19 x B) blocks; ``quats`` (5, 4) of origin."""
    q0 = _quat4(quats, 0)
    q1 = _quat4(quats, 1)
    q2 = _quat4(quats, 2)
    q3 = _quat4(quats, 3)
    q4 = _quat4(quats, 4)
    r6 = origin[6]
    r10 = origin[10]
    r14 = origin[14]
    r18 = origin[18]
    b = BLOCK
    for i in range(count):
        _relative_into(states, result, i, 0, q0)
        _relative_into(states, result, i, 3, q1)
        _relative_into(states, result, i, 7, q2)
        _relative_into(states, result, i, 11, q3)
        _relative_into(states, result, i, 15, q4)
        result[6 * b + i] = states[6 * b + i] - r6
        result[10 * b + i] = states[10 * b + i] - r10
        result[14 * b + i] = states[14 * b + i] - r14
        result[18 * b + i] = states[18 * b + i] - r18


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _difference_kernel(origin, thetas, out):
    """``out = difference(origin, thetas)``: origin (19,), thetas and out (N, 19)."""
    quats = np.empty((5, 4))
    for j in range(5):
        s = SPH[j]
        q = quat_from_rotvec(origin[s], origin[s + 1], origin[s + 2])
        for k in range(4):
            quats[j, k] = q[k]
    states = np.empty(19 * BLOCK)
    result = np.empty(19 * BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_block(thetas, start, count, states)
        _difference_block(states, count, quats, origin, result)
        store_block(result, start, count, out)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _transition_kernel(targets, particles, inv_sd, block_of, n_blocks, out):
    """``out[j, i, b] = -½ Σ_{k in b} (difference(targets[j], particles[i])_k inv_sd_k)²``.

    The tangent vectors are ``difference``'s (the same quaternion formulas; the
    particles' quaternions computed once instead of once per target,
    :mod:`jointbench.models.kernels.transition`), and the additions in numpy's order, so
    the result is ``transition_log_density``'s numpy steps bit for bit: one block
    (``n_blocks`` 1) is numpy's pairwise sum of 19 terms; several blocks are
    ``np.add.reduceat``'s per block: its first term plus the running sum of the others
    (blocks of fewer than 8 DOFs, where numpy's pairwise sum is a running sum).
    """
    n = particles.shape[0]
    states, pq = particle_tables(particles)
    quats = np.empty((5, 4))
    terms = np.empty((19, BLOCK))
    sums = np.empty(n_blocks)
    heads = np.empty(n_blocks)
    started = np.zeros(n_blocks, dtype=np.bool_)
    for j in range(targets.shape[0]):
        origin = targets[j]
        target_quaternions(origin, quats)
        for c in range(states.shape[0]):
            start = c * BLOCK
            count = min(BLOCK, n - start)
            pair_terms(quats, origin, states[c], pq[c], count, inv_sd, terms)
            for i in range(count):
                if n_blocks == 1:
                    out[j, start + i, 0] = log_density(terms, i)
                else:
                    # reduceat: a block's first term plus the running sum of the others
                    for m in range(n_blocks):
                        started[m] = False
                        sums[m] = 0.0
                    for k in range(19):
                        m = block_of[k]
                        if not started[m]:
                            heads[m] = terms[k, i]
                            started[m] = True
                        else:
                            sums[m] += terms[k, i]
                    for m in range(n_blocks):
                        out[j, start + i, m] = -0.5 * (heads[m] + sums[m])


def transition_log_density(
    targets: np.ndarray,
    particles: np.ndarray,
    inv_sd: np.ndarray,
    block_starts: np.ndarray | None = None,
) -> np.ndarray:
    """The random walk's log transition density between every target and particle.

    ``-½ |difference(targets_j, particles_i) / step_sd|²`` (per block of DOFs), the
    FFBSi backward kernel (:func:`jointbench.estimators.pf.ffbsi.transition_log_density`,
    equal to its numpy steps bit for bit: the same tangent vectors and the additions in
    numpy's order) in one call, without its (M, N, 19) temporaries (issue 16).

    Parameters
    ----------
    targets : array, shape (M, 19)
        Radians.
    particles : array, shape (N, 19)
        Radians.
    inv_sd : array, shape (19,)
        ``1 / step_sd``, 1/rad.
    block_starts : array of int, shape (B,), optional
        First DOF of each block, ascending from 0, every block shorter than 8 DOFs.

    Returns
    -------
    array, shape (M, N), or (M, N, B) with ``block_starts``
    """
    targets = as_states(np.atleast_2d(targets), "targets")
    particles = as_states(particles, "particles")
    inv_sd = np.ascontiguousarray(inv_sd, dtype=np.float64)
    if inv_sd.shape != (N_DOF,):
        raise ValueError(f"inv_sd must have shape ({N_DOF},), got {inv_sd.shape}")
    if block_starts is None:
        block_of = np.zeros(N_DOF, dtype=np.int64)
        n_blocks = 1
    else:
        starts = np.asarray(block_starts, dtype=np.int64)
        lengths = np.diff(np.r_[starts, N_DOF])
        if starts.ndim != 1 or len(starts) == 0 or starts[0] != 0 or np.any(lengths <= 0):
            raise ValueError(f"block_starts must ascend from 0 within {N_DOF}, got {starts}")
        if np.any(lengths >= 8):
            raise ValueError("blocks must be shorter than 8 DOFs (numpy's running sums)")
        block_of = np.repeat(np.arange(len(starts), dtype=np.int64), lengths)
        n_blocks = len(starts)
    out = np.empty((targets.shape[0], particles.shape[0], n_blocks))
    _transition_kernel(targets, particles, inv_sd, block_of, n_blocks, out)
    return out[:, :, 0] if block_starts is None else out


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def gather_tangents(result, b: int, count: int, o: int, start: int, weights, d, dw) -> None:
    """A block's tangent vectors (``result``, DOF-major in lanes of ``b``) into columns
    ``o ...`` of a chunk's ``d`` and their weighted copy ``dw`` (19, CHUNK)."""
    for j in range(19):
        for i in range(count):
            value = result[j * b + i]
            d[j, o + i] = value
            dw[j, o + i] = value * weights[start + i]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def add_chunk_covariance(used: int, d, dw, cov) -> None:
    """``cov += dw d^T`` over a chunk's ``used`` columns, by one BLAS product."""
    if used < CHUNK:  # the last chunk's unused columns count for nothing
        d[:, used:] = 0.0
        dw[:, used:] = 0.0
    cov += np.dot(dw, d.T)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _covariance_kernel(origin, thetas, weights, cov):
    """``cov = sum_i w_i d_i d_i^T`` with ``d_i = difference(origin, thetas[i])`` (19, 19).

    The tangent vectors of a chunk of particles are gathered as rows of a (19, chunk)
    array (one DOF per row) and multiplied with their weighted copy by BLAS, chunk after
    chunk: a few products, and no temporary growing with N.
    """
    quats = np.empty((5, 4))
    for j in range(5):
        s = SPH[j]
        q = quat_from_rotvec(origin[s], origin[s + 1], origin[s + 2])
        for k in range(4):
            quats[j, k] = q[k]
    n = thetas.shape[0]
    d = np.zeros((19, CHUNK))
    dw = np.zeros((19, CHUNK))
    states = np.empty(19 * BLOCK)
    result = np.empty(19 * BLOCK)
    cov[:, :] = 0.0
    for chunk in range(0, n, CHUNK):
        used = min(CHUNK, n - chunk)
        for start in range(chunk, chunk + used, BLOCK):
            count = min(BLOCK, n - start)
            load_block(thetas, start, count, states)
            _difference_block(states, count, quats, origin, result)
            gather_tangents(result, BLOCK, count, start - chunk, start, weights, d, dw)
        add_chunk_covariance(used, d, dw, cov)


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _in_box3(states, i: int, s: int, lower, upper) -> bool:
    """Whether the canonical attitude vector of DOF s..s+2 lies in its box (``limits``).

    As ``limits.canonical_attitude``: an angle beyond pi is wrapped into [-pi, pi), which
    flips the axis when negative; then each component is compared with its bounds.
    NaN is outside.
    """
    b = BLOCK
    v0 = states[s * b + i]
    v1 = states[(s + 1) * b + i]
    v2 = states[(s + 2) * b + i]
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    wrapped = angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)
    scale = select_float(angle > math.pi, wrapped / angle, 1.0)
    c0 = v0 * scale
    c1 = v1 * scale
    c2 = v2 * scale
    return (
        (c0 >= lower[s])
        & (c0 <= upper[s])
        & (c1 >= lower[s + 1])
        & (c1 <= upper[s + 1])
        & (c2 >= lower[s + 2])
        & (c2 <= upper[s + 2])
    )


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _in_range1(states, i: int, r: int, lower, upper) -> bool:
    a = states[r * BLOCK + i]
    return (a >= lower[r]) & (a <= upper[r])


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _tuple19(a: np.ndarray):
    return (
        a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9],
        a[10], a[11], a[12], a[13], a[14], a[15], a[16], a[17], a[18],
    )  # fmt: skip


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _within_block(states, count: int, lower_array, upper_array, inside) -> None:
    """``inside[i] = 1.0`` where state i of the block is inside the box, else 0.0."""
    lower = _tuple19(lower_array)
    upper = _tuple19(upper_array)
    for i in range(count):
        ok = (
            _in_box3(states, i, 0, lower, upper)
            & _in_box3(states, i, 3, lower, upper)
            & _in_range1(states, i, 6, lower, upper)
            & _in_box3(states, i, 7, lower, upper)
            & _in_range1(states, i, 10, lower, upper)
            & _in_box3(states, i, 11, lower, upper)
            & _in_range1(states, i, 14, lower, upper)
            & _in_box3(states, i, 15, lower, upper)
            & _in_range1(states, i, 18, lower, upper)
        )
        inside[i] = select_float(ok, 1.0, 0.0)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _within_kernel(thetas, lower, upper, out):
    states = np.empty(19 * BLOCK)
    inside = np.empty(BLOCK)
    n = thetas.shape[0]
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        load_block(thetas, start, count, states)
        _within_block(states, count, lower, upper, inside)
        for i in range(count):
            out[start + i] = inside[i] != 0.0


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _mean_kernel(thetas, weights, out):
    """``rotations.weighted_mean``: per 3-DOF joint the principal eigenvector of
    ``sum w q q^T`` (scipy's ``Rotation.mean``: LAPACK's symmetric eigensolver), per
    1-DOF joint the weighted mean angle. ``weights`` sum to 1."""
    moments = np.empty((5, 4, 4))
    rev_mean = np.empty(4)
    _moments_kernel(thetas, weights, moments, rev_mean)
    for j in range(5):
        _, vectors = np.linalg.eigh(moments[j])  # ascending eigenvalues
        s = SPH[j]
        c0, c1, c2 = rotvec_from_quat(vectors[0, 3], vectors[1, 3], vectors[2, 3], vectors[3, 3])
        out[s] = c0
        out[s + 1] = c1
        out[s + 2] = c2
    for j in range(4):
        out[REV[j]] = rev_mean[j]


def integrate(thetas: np.ndarray, deltas: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """States moved by tangent vectors (local frame): the compiled ``rotations.integrate``.

    Parameters
    ----------
    thetas, deltas : array, shape (N, 19) or (19,)
        Broadcast against each other (one state moved by many steps, or many by one).
    out : array, shape (N, 19), optional
        May be ``thetas`` itself (each row is read before it is written).

    Returns
    -------
    array, shape (N, 19), or (19,) when both inputs are single states
        ``thetas ⊕ deltas``: rotation vectors composed ``exp(a) @ exp(d)`` (angle in
        [0, pi]), revolute angles added.
    """
    single = np.ndim(thetas) == 1 and np.ndim(deltas) == 1
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    deltas = np.atleast_2d(np.asarray(deltas, dtype=np.float64))
    if thetas.shape != deltas.shape:
        try:
            thetas, deltas = np.broadcast_arrays(thetas, deltas)
        except ValueError:
            raise ValueError(
                f"thetas {thetas.shape} and deltas {deltas.shape} do not broadcast"
            ) from None
    thetas = as_states(thetas)
    deltas = as_states(deltas, "deltas")
    out = checked_out(out, thetas.shape)
    _integrate_kernel(thetas, deltas, ONES, out)
    return out[0] if single else out


def random_walk(
    thetas: np.ndarray,
    step_sd: np.ndarray,
    rng: np.random.Generator,
    out: np.ndarray | None = None,
    dofs: np.ndarray | None = None,
) -> np.ndarray:
    """One step of the random walk in the tangent space, for every particle.

    Equal to ``rotations.integrate(thetas, step_sd * rng.standard_normal(thetas.shape))``
    with the same generator state (the same draws, in the same order). With ``dofs``
    only those joints move, the others keep their values bit for bit (the partitioned
    stages' restricted walk, ``motion.restricted``), and only the moved DOFs' normals
    are drawn: ``rng.standard_normal((N, len(dofs)))``, column k the step of
    ``dofs[k]`` (issue 16; drawing all 19 per stage was the stages' largest cost).

    Parameters
    ----------
    thetas : array, shape (N, 19)
    step_sd : array, shape (19,)
        Standard deviation of the step per DOF (radians).
    rng : numpy.random.Generator
    out : array, shape (N, 19), optional
        May be ``thetas`` itself (in-place step).
    dofs : array of int, optional
        State indices that move, whole joints only (default: all).

    Returns
    -------
    array, shape (N, 19)
    """
    thetas = as_states(thetas)
    step_sd = np.ascontiguousarray(step_sd, dtype=np.float64)
    if step_sd.shape != (N_DOF,):
        raise ValueError(f"step_sd must have shape ({N_DOF},), got {step_sd.shape}")
    out = checked_out(out, thetas.shape)
    if dofs is None:
        _integrate_kernel(thetas, rng.standard_normal(thetas.shape), step_sd, out)
    else:
        dofs = np.asarray(dofs, dtype=np.int64)
        # The unmoved joints are copied, not integrated (their steps are unread).
        flags = _moved_flags(dofs)
        normals = rng.standard_normal((thetas.shape[0], len(dofs)))
        _integrate_some_kernel(thetas, normals, dofs, step_sd, flags, out)
    return out


_MOVED_JOINTS: dict[bytes, np.ndarray] = {}


def _moved_flags(dofs: np.ndarray) -> np.ndarray:
    """:func:`moved_joints` of ``dofs`` (int64), cached: a run has a handful of partitions."""
    key = dofs.tobytes()
    flags = _MOVED_JOINTS.get(key)
    if flags is None:
        flags = moved_joints(dofs)
        if len(_MOVED_JOINTS) < 64:  # bounded
            _MOVED_JOINTS[key] = flags
    return flags


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _draws_around_kernel(thetas, index, centre, normals, dofs, scale, moved, out):
    """``out[i] = thetas[index[i]]`` with ``dofs`` taken from ``centre ⊕ scale * normal_i``."""
    n_fit = index.shape[0]
    tiled = np.empty((n_fit, 19))
    for i in range(n_fit):
        for j in range(19):
            tiled[i, j] = centre[j]
    # The restricted walk's kernel, same signature: compiled once for both, and the same
    # per-joint composition as integrate(tile(centre), scale * deltas).
    _integrate_some_kernel(tiled, normals, dofs, scale, moved, tiled)
    for i in range(n_fit):
        src = index[i]
        for j in range(19):
            out[i, j] = thetas[src, j]
        for k in range(dofs.shape[0]):
            out[i, dofs[k]] = tiled[i, dofs[k]]


def draws_around(
    thetas: np.ndarray,
    index: np.ndarray,
    centre: np.ndarray,
    normals: np.ndarray,
    dofs: np.ndarray,
    scale: np.ndarray,
) -> np.ndarray:
    """Rows of ``thetas`` whose ``dofs`` are redrawn around ``centre`` (the fit proposal).

    Equal, bit for bit, to the numpy steps of
    :meth:`jointbench.estimators.pf.proposals.FitMixture.propose`::

        delta = zeros((n, 19)); delta[:, dofs] = normals * scale[dofs]
        drawn = integrate(tile(centre, (n, 1)), delta)
        out = thetas[index]; out[:, dofs] = drawn[:, dofs]

    in one compiled call (issue 16: the fit's share of a partitioned stage was mostly
    the Python around these few array operations).

    Parameters
    ----------
    thetas : array, shape (N, 19)
        The proposed particles, radians.
    index : array of int, shape (n,)
        Rows to redraw.
    centre : array, shape (19,)
        The fitted posture, radians.
    normals : array, shape (n, len(dofs))
        Standard normal draws, column k for ``dofs[k]``.
    dofs : array of int
        State indices redrawn, whole joints only.
    scale : array, shape (19,)
        SD of the draws per DOF, radians (only ``scale[dofs]`` is read).

    Returns
    -------
    array, shape (n, 19)
    """
    thetas = as_states(thetas)
    dofs = np.asarray(dofs, dtype=np.int64)
    index = np.asarray(index, dtype=np.int64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    if normals.shape != (len(index), len(dofs)):
        raise ValueError(f"normals must have shape {(len(index), len(dofs))}, got {normals.shape}")
    centre = np.ascontiguousarray(centre, dtype=np.float64)
    scale = np.ascontiguousarray(scale, dtype=np.float64)
    out = np.empty((len(index), N_DOF))
    _draws_around_kernel(thetas, index, centre, normals, dofs, scale, _moved_flags(dofs), out)
    return out


def moved_joints(dofs: np.ndarray) -> np.ndarray:
    """Flags (9,) of the joints ``dofs`` covers, 3-DOF joints (``SPH``) then 1-DOF (``REV``).

    Raises ``ValueError`` unless ``dofs`` is a union of whole joints.
    """
    chosen = np.zeros(N_DOF, dtype=bool)
    chosen[np.asarray(dofs, dtype=np.int64)] = True
    flags = np.empty(9, dtype=np.bool_)
    for k, s in enumerate(SPH):
        if chosen[s : s + 3].any() and not chosen[s : s + 3].all():
            raise ValueError(f"dofs must cover whole joints; got part of DOFs {s}..{s + 2}")
        flags[k] = chosen[s]
    for k, r in enumerate(REV):
        flags[5 + k] = chosen[r]
    return flags


def weighted_mean(thetas: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean posture on the manifold: the compiled ``rotations.weighted_mean``.

    The chordal L2 mean of each 3-DOF joint (the principal eigenvector of the weighted sum
    of ``q q^T`` over the particles' quaternions, as ``scipy``'s ``Rotation.mean``) and the
    weighted arithmetic mean of each 1-DOF angle.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    weights : array, shape (N,), optional
        Non-negative, summing to anything positive; uniform when None.

    Returns
    -------
    array, shape (19,)
    """
    thetas = as_states(thetas)
    n = thetas.shape[0]
    if weights is None:
        weights = np.full(n, 1.0 / n)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {weights.shape}")
    weights = weights / weights.sum()
    out = np.empty(N_DOF)
    _mean_kernel(thetas, weights, out)
    return out


def difference(origin: np.ndarray, thetas: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Tangent vectors from one state to many: the compiled ``rotations.difference``.

    Parameters
    ----------
    origin : array, shape (19,)
    thetas : array, shape (N, 19)
    out : array, shape (N, 19), optional

    Returns
    -------
    array, shape (N, 19)
        ``delta_i`` with ``integrate(origin, delta_i) == thetas[i]``: for the 3-DOF joints
        the rotation vector of ``exp(a0).T @ exp(a_i)``, for the 1-DOF joints the difference.
    """
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    if origin.shape != (N_DOF,):
        raise ValueError(f"origin must have shape ({N_DOF},), got {origin.shape}")
    thetas = as_states(thetas)
    out = checked_out(out, thetas.shape)
    _difference_kernel(origin, thetas, out)
    return out


def tangent_covariance(
    thetas: np.ndarray, mean: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Weighted covariance of states around ``mean`` in its tangent space: the compiled
    ``rotations.tangent_covariance``.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    mean : array, shape (19,)
    weights : array, shape (N,), optional
        Non-negative, any positive total; uniform when None.

    Returns
    -------
    array, shape (19, 19)
        Radians squared.
    """
    thetas = as_states(thetas)
    mean = np.ascontiguousarray(mean, dtype=np.float64)
    if mean.shape != (N_DOF,):
        raise ValueError(f"mean must have shape ({N_DOF},), got {mean.shape}")
    n = thetas.shape[0]
    w = np.full(n, 1.0 / n) if weights is None else np.asarray(weights, float) / np.sum(weights)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {w.shape}")
    cov = np.empty((N_DOF, N_DOF))
    _covariance_kernel(mean, thetas, np.ascontiguousarray(w), cov)
    return cov


def within_box(thetas: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each state is inside a box on its canonical attitude components.

    The compiled ``RangeOfMotion.within(thetas, "attitude")`` with
    ``lower = rom.lower``, ``upper = rom.upper``: every 3-DOF attitude vector is first
    brought to an angle in [0, pi] (``limits.canonical_attitude``), then all 19
    components are compared with their bounds. NaN is outside.

    Parameters
    ----------
    thetas : array, shape (N, 19)
    lower, upper : array, shape (19,)
        Radians.

    Returns
    -------
    array of bool, shape (N,)
    """
    thetas = as_states(thetas)
    lower = np.ascontiguousarray(lower, dtype=np.float64)
    upper = np.ascontiguousarray(upper, dtype=np.float64)
    if lower.shape != (N_DOF,) or upper.shape != (N_DOF,):
        raise ValueError(f"lower and upper must have shape ({N_DOF},)")
    out = np.empty(thetas.shape[0], dtype=np.bool_)
    _within_kernel(thetas, lower, upper, out)
    return out
