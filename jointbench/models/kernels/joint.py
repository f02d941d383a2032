"""The paper's filter's proposal and likelihood in one call of two kernels (issue 16, round 4).

A ``pf`` frame (joint sampling, the attitude box, the full-Σy Gaussian) went through
a dozen Python layers around its two kernels: the random walk with its rejection
rounds (``proposal._walk_reject_box_kernel``, drawing inside) and the fused FK and
likelihood (``likelihood._loglik_kernel``), then NaN made ``-inf`` and the prior
log-weights added in numpy. :func:`walk_weigh` calls the two kernels directly, one
after the other on the same arrays, with the clamp of the rows still outside after the
redraws between them (numpy's ``RangeOfMotion.clamp``), and does the ``-inf`` and the
addition with the same numpy operations: the stream is ``Bootstrap.propose`` then
``OnePass.weigh`` bit for bit (``tests/test_pf_frame_kernel.py``).

The two kernels are not wrapped in a third compiled function on purpose: numba compiles
such a wrapper with both inside (1.4 s cold on its own, ``docs/issue-16/pf-round4-cold.py``
on commit 5428983), and the README's first run is ``pf``'s; two dispatches cost a few
microseconds a frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jointbench.models.kernels.draws import handle
from jointbench.models.kernels.likelihood import _loglik_kernel
from jointbench.models.kernels.proposal import _walk_reject_box_kernel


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
    """The walk trimmed in the attitude box and its weighing, its two kernels in turn.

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
    m = _walk_reject_box_kernel(previous, step_sd, lower, upper, attempts, handle(rng), out, rows)
    if m:
        outside = rows[:m].copy()
        out[outside] = clamp(out[outside])
    chain, y_obs, index, whiten, diagonal, constant = likelihood_arguments
    _loglik_kernel(out, chain, y_obs, index, whiten, diagonal, constant, log_g)
    # OnePass.weigh's sum with WholeBodyGaussian's NaN as -inf, the same numpy operations
    unnormalised = log_weights + np.where(np.isnan(log_g), -np.inf, log_g)
    return out, m, unnormalised
