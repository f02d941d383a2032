"""The random walk's log transition density between postures, in compiled pieces.

``log f(target | particle) = -½ |difference(target, particle) / step_sd|²`` up to a
constant: FFBSi's backward kernel. The tangent vectors are
:func:`jointbench.models.kernels.manifold.difference`'s (the same quaternion formulas) and
the 19 squares are added in numpy's order, so a density is
:func:`jointbench.estimators.pf.ffbsi.transition_log_density`'s numpy steps bit for bit.

A frame's particles are laid out once (:func:`particle_tables`: blocks of ``BLOCK``
particles as structures of arrays, with each ball joint's quaternion, so the loops over a
block vectorise); each target then costs one quaternion product and logarithm per ball
joint and particle (:func:`pair_terms`). Used by the densities of
:func:`jointbench.models.kernels.manifold.transition_log_density` and by the exact
backward pass of :mod:`jointbench.models.kernels.backward`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import (
    BLOCK,
    CACHE,
    REV,
    SPH,
    load_block,
    quat_from_rotvec,
    quat_product,
    rotvec_from_quat,
)

#: Floats a block's quaternions take: 5 ball joints x 4 components x BLOCK particles.
QUAT_WIDTH = 20 * BLOCK
#: Floats a block's states take: 19 DOFs x BLOCK particles.
STATE_WIDTH = 19 * BLOCK


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def particle_tables(particles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A frame's particles by blocks: ``(states, quats)``.

    ``states[c, j * BLOCK + i]`` is DOF j of particle ``c * BLOCK + i``;
    ``quats[c, (4 q + k) * BLOCK + i]`` component k (x, y, z, w) of its ball joint q's
    quaternion (``quat_from_rotvec``, computed once per particle instead of once per pair).
    """
    n = particles.shape[0]
    n_chunks = (n + BLOCK - 1) // BLOCK
    states = np.empty((n_chunks, STATE_WIDTH))
    quats = np.empty((n_chunks, QUAT_WIDTH))
    b = BLOCK
    for c in range(n_chunks):
        start = c * BLOCK
        count = min(BLOCK, n - start)
        block = states[c]
        load_block(particles, start, count, block)
        table = quats[c]
        for q in range(5):
            s = SPH[q]
            for i in range(count):
                x, y, z, w = quat_from_rotvec(
                    block[s * b + i], block[(s + 1) * b + i], block[(s + 2) * b + i]
                )
                table[4 * q * b + i] = x
                table[(4 * q + 1) * b + i] = y
                table[(4 * q + 2) * b + i] = z
                table[(4 * q + 3) * b + i] = w
    return states, quats


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def target_quaternions(origin: np.ndarray, out: np.ndarray) -> None:
    """``out[q] = `` the quaternion (x, y, z, w) of ``origin``'s ball joint q; out (5, 4)."""
    for q in range(5):
        s = SPH[q]
        quat = quat_from_rotvec(origin[s], origin[s + 1], origin[s + 2])
        for k in range(4):
            out[q, k] = quat[k]


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def _ball_terms(target_quats, table, inv_sd, terms, i: int, q: int, s: int) -> None:
    """``terms[s:s+3, i]``: ball joint q (first DOF s) of one pair."""
    b = BLOCK
    o = 4 * q * b + i
    x, y, z, w = quat_product(
        -target_quats[q, 0],
        -target_quats[q, 1],
        -target_quats[q, 2],
        target_quats[q, 3],
        table[o],
        table[o + b],
        table[o + 2 * b],
        table[o + 3 * b],
    )
    c0, c1, c2 = rotvec_from_quat(x, y, z, w)
    v0 = c0 * inv_sd[s]
    v1 = c1 * inv_sd[s + 1]
    v2 = c2 * inv_sd[s + 2]
    terms[s, i] = v0 * v0
    terms[s + 1, i] = v1 * v1
    terms[s + 2, i] = v2 * v2


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def pair_terms(
    target_quats: np.ndarray,
    origin: np.ndarray,
    block: np.ndarray,
    table: np.ndarray,
    count: int,
    inv_sd: np.ndarray,
    terms: np.ndarray,
) -> None:
    """``terms[k, i] = (difference(origin, particle_i)_k · inv_sd_k)²`` for a block's
    ``count`` particles (``block``, ``table``: one row of :func:`particle_tables`);
    ``target_quats`` from :func:`target_quaternions`; terms (19, BLOCK).

    The five ball joints of a particle in one iteration, not one joint at a time: their
    arctangent polynomials are independent chains the processor overlaps (the loop is
    latency-bound otherwise). Each entry's operations are the same.
    """
    b = BLOCK
    for i in range(count):
        _ball_terms(target_quats, table, inv_sd, terms, i, 0, 0)
        _ball_terms(target_quats, table, inv_sd, terms, i, 1, 3)
        _ball_terms(target_quats, table, inv_sd, terms, i, 2, 7)
        _ball_terms(target_quats, table, inv_sd, terms, i, 3, 11)
        _ball_terms(target_quats, table, inv_sd, terms, i, 4, 15)
        for r in REV:
            v = (block[r * b + i] - origin[r]) * inv_sd[r]
            terms[r, i] = v * v


@njit(cache=CACHE, fastmath=False, error_model="numpy", inline="always")
def log_density(terms: np.ndarray, i: int) -> float:
    """``-½ Σ_k terms[k, i]``, the 19 terms added as numpy's pairwise sum adds them (eight
    running sums, combined pairwise, then the last three added)."""
    r0 = terms[0, i] + terms[8, i]
    r1 = terms[1, i] + terms[9, i]
    r2 = terms[2, i] + terms[10, i]
    r3 = terms[3, i] + terms[11, i]
    r4 = terms[4, i] + terms[12, i]
    r5 = terms[5, i] + terms[13, i]
    r6 = terms[6, i] + terms[14, i]
    r7 = terms[7, i] + terms[15, i]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    total += terms[16, i]
    total += terms[17, i]
    total += terms[18, i]
    return -0.5 * total
