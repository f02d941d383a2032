"""Compiled systematic resampling: the ancestor indices of N evenly spaced positions.

Reference: :func:`jointbench.estimators.resampling.systematic`, bit for bit: the same
cumulative sum (numpy's ``cumsum`` adds in order, as this loop does) pinned to 1 at
the end, the same positions ``(u + i) / N`` and the first index whose cumulative
weight exceeds each position (``searchsorted(..., side="right")``), found here by one
merge pass since the positions are sorted. The partitioned filter resamples after
every stage, where the numpy version's dozen small calls cost more than the search.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.scalar import CACHE


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _systematic_kernel(normalised, u, out) -> None:
    n = normalised.shape[0]
    cumulative = np.empty(n)
    total = 0.0
    for j in range(n):
        total += normalised[j]
        cumulative[j] = total
    cumulative[n - 1] = 1.0  # round-off must not leave a position past the end
    j = 0
    for i in range(n):
        position = (u + i) / n
        while j < n and cumulative[j] <= position:
            j += 1
        out[i] = min(j, n - 1)


def systematic_index(weights: np.ndarray, u: float) -> np.ndarray:
    """Indices of systematic resampling with offset ``u`` (``rng.random()``).

    Parameters
    ----------
    weights : array, shape (N,)
        Non-negative, finite, any positive total.
    u : float
        The common offset, in [0, 1).

    Returns
    -------
    array of int, shape (N,)
        ``resampling.systematic(weights, rng)`` for an ``rng`` whose ``random()`` is ``u``.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or len(w) == 0:
        raise ValueError(f"weights must have shape (N,) with N >= 1, got {w.shape}")
    out = np.empty(len(w), dtype=np.int64)
    # normalised in numpy (a pairwise sum), as the reference does before its cumsum
    _systematic_kernel(np.ascontiguousarray(w / w.sum()), float(u), out)
    return out


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _without_replacement_kernel(n, uniforms, out) -> None:
    pool = np.arange(n)
    for i in range(uniforms.shape[0]):
        # floor(u (n - i)) in [0, n - i): the min guards a product rounded up to n - i
        j = i + min(int(uniforms[i] * (n - i)), n - i - 1)
        chosen = pool[j]
        pool[j] = pool[i]
        pool[i] = chosen
        out[i] = chosen


def without_replacement(n: int, uniforms: np.ndarray) -> np.ndarray:
    """``len(uniforms)`` distinct indices in ``[0, n)``, uniformly at random, in random order.

    The first ``k`` steps of a Fisher–Yates shuffle of ``arange(n)`` (Knuth's Algorithm
    P), step ``i`` swapping position ``i`` with ``i + floor(u_i (n - i))``. The compiled
    replacement of ``rng.choice(n, k, replace=False)`` in the fit proposal (issue 16:
    8-10 µs a call, a call a stage); equal, index for index, to its numpy reference
    :func:`jointbench.estimators.resampling.without_replacement`.

    Parameters
    ----------
    n : int
        Population size, >= ``len(uniforms)``.
    uniforms : array, shape (k,)
        In [0, 1) (``rng.random(k)``).

    Returns
    -------
    array of int, shape (k,)
    """
    u = np.ascontiguousarray(uniforms, dtype=np.float64)
    if u.ndim != 1 or not 0 <= len(u) <= n:
        raise ValueError(f"uniforms must have shape (k,) with k <= n = {n}, got {u.shape}")
    out = np.empty(len(u), dtype=np.int64)
    _without_replacement_kernel(int(n), u, out)
    return out
