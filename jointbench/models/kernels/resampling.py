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
