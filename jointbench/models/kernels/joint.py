"""The paper's filter's proposal and likelihood in one compiled call (issue 16, round 4).

A ``pf`` frame (joint sampling, the attitude box, the full-Σy Gaussian) went through
a dozen Python layers around its two kernels: the random walk with its rejection
rounds (``proposal._walk_reject_box_kernel``, drawing inside) and the fused FK and
likelihood (``likelihood._loglik_kernel``), then NaN made ``-inf`` and the prior
log-weights added in numpy. :func:`walk_weigh` runs both kernels in one call on the
same arrays, and does the elementwise ``-inf`` and the addition in the loop (the same
IEEE operations, so the same bits). The clamp of the rows still outside after the
redraws needs numpy (``RangeOfMotion.clamp``): the kernel then returns before the
likelihood, the wrapper clamps, and a second call weighs.

What stays numpy (the ``logsumexp`` and its ``exp``, whose SIMD numpy rounds its own
way) is the caller's, so the stream is ``Bootstrap.propose`` then ``OnePass.weigh`` bit
for bit (``tests/test_pf_frame_kernel.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from jointbench.models.kernels.draws import handle
from jointbench.models.kernels.likelihood import _loglik_kernel
from jointbench.models.kernels.proposal import _walk_reject_box_kernel
from jointbench.models.kernels.scalar import CACHE


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _walk_weigh_kernel(
    phase, previous, step_sd, lower, upper, attempts, h, out, rows, chain, y_obs, obs_index,
    whiten, diagonal, constant, log_weights, log_g, unnormalised,
):  # fmt: skip
    """Phase 0: the walk with its redraws, then (if every row is inside) phase 1: the
    likelihood and ``log_weights + log_g`` (NaN ``log_g`` as ``-inf``). Returns the rows
    still outside after phase 0 (``rows[:m]``; 0: phase 1 done)."""
    if phase == 0:
        m = _walk_reject_box_kernel(previous, step_sd, lower, upper, attempts, h, out, rows)
        if m:
            return m
    _loglik_kernel(out, chain, y_obs, obs_index, whiten, diagonal, constant, log_g)
    for i in range(out.shape[0]):
        g = log_g[i]
        if math.isnan(g):
            g = -np.inf
        log_g[i] = g
        unnormalised[i] = log_weights[i] + g
    return 0


def walk_weigh(
    previous: np.ndarray,
    log_weights: np.ndarray,
    step_sd: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    attempts: int,
    rng: np.random.Generator,
    clamp: Callable[[np.ndarray], np.ndarray],
    likelihood_arguments: tuple,
) -> tuple[np.ndarray, int, np.ndarray]:
    """The walk trimmed in the attitude box and its weighing, in one compiled call.

    ``proposal.walk_reject_box`` with the clamp of the rows left outside, then the
    full-Σy log-likelihood (``likelihood.Likelihood``) with NaN as ``-inf``, added to
    ``log_weights``: the same particles, generator state and sums bit for bit.

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles at t-1, radians (C-contiguous float64).
    log_weights : array, shape (N,)
        Their normalised log-weights (float64).
    step_sd, lower, upper : array, shape (19,)
        The walk's SD (radians per frame) and the attitude box (radians), float64.
    attempts : int
        Rounds of redraws, >= 0.
    rng : numpy.random.Generator
    clamp : callable
        ``(thetas (M, 19)) -> (M, 19)``: the box's clamp of the rows still outside.
    likelihood_arguments : tuple
        ``Likelihood.kernel_arguments(y, mask)``.

    Returns
    -------
    thetas : array, shape (N, 19)
        The proposal, radians.
    clamped : int
        Rows clamped.
    unnormalised : array, shape (N,)
        ``log_weights + log_g``.
    """
    n = previous.shape[0]
    out = np.empty((n, 19))
    rows = np.empty(n, dtype=np.int64)
    log_g = np.empty(n)
    unnormalised = np.empty(n)
    h = handle(rng)
    chain, y_obs, index, whiten, diagonal, constant = likelihood_arguments

    def call(phase: int) -> int:
        return _walk_weigh_kernel(
            phase, previous, step_sd, lower, upper, attempts, h, out, rows, chain, y_obs,
            index, whiten, diagonal, constant, log_weights, log_g, unnormalised,
        )  # fmt: skip

    m = call(0)
    if m:
        outside = rows[:m].copy()
        out[outside] = clamp(out[outside])
        call(1)
    return out, m, unnormalised
