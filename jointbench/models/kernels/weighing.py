"""Compiled one-pass weighing of a stage, with its systematic resampling, in one call.

Reference: :meth:`jointbench.estimators.pf.weighting.OnePass.weigh` followed by
:meth:`jointbench.estimators.pf.resampler.Resampler.resample` with the systematic
scheme (:func:`jointbench.estimators.resampling.systematic`): ``log w + log g``
normalised by its log-sum-exp, the ESS of the normalised weights, then the ancestors
of the N positions ``(u + i) / N``. The partitioned filter weighs and resamples after
each of its five stages, where the numpy version's dozen small calls (two log-sum-exps,
the ESS, the exponentials and the normalisation before the search) cost more than the
arithmetic (issue 16).

Equal to the reference to rounding, not bit for bit: numpy's ``exp`` is vectorised
(SIMD) and its sums pairwise, this loop's ``exp`` is libm's and its sums run in order.
The log-weights agree to about 1e-15 relative; an ancestor index can differ only where a
position falls within that rounding of a cumulative weight (tested against the
reference on random clouds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.resampling import _systematic_kernel
from jointbench.models.kernels.scalar import CACHE


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _weigh_kernel(log_weights, log_g, u, resample, out_log_weights, index):
    """Weigh, normalise, ESS and (``resample``) systematic indices; see :func:`weigh`.

    Returns ``(total, ess)``; ``total`` not finite means every particle is impossible,
    and then nothing is written.
    """
    n = log_weights.shape[0]
    top = -np.inf
    for i in range(n):
        a = log_weights[i] + log_g[i]
        if math.isnan(a):  # as the reference's log_g: a NaN density weighs nothing
            a = -np.inf
        out_log_weights[i] = a
        if a > top:
            top = a
    if not top > -np.inf or not math.isfinite(top):
        return top, 1.0
    s = 0.0
    for i in range(n):
        s += math.exp(out_log_weights[i] - top)
    total = top + math.log(s)
    # The normalised weights: exp(log w - total) = exp(a - top) / s; the ESS of any
    # scaling of them is the same, so it is taken on exp(a - top).
    # The weights are kept for the resampling below: the same exp of the same value
    # (a third exp per particle was about a fifth of the kernel, issue 16).
    weights = np.empty(n)
    s1, s2 = 0.0, 0.0
    for i in range(n):
        out_log_weights[i] -= total
        w = math.exp(out_log_weights[i])
        weights[i] = w
        s1 += w
        s2 += w * w
    ess = s1 * s1 / s2
    if resample:
        # the systematic positions over the normalised weights (the reference:
        # exp(log w - logsumexp), divided by its sum), by resampling's own search
        for i in range(n):
            weights[i] = weights[i] / s1
        _systematic_kernel(weights, u, index)
    return total, ess


def weigh(
    log_weights: np.ndarray, log_g: np.ndarray, u: float | None = None
) -> tuple[float, np.ndarray, float, np.ndarray | None]:
    """One pass of a stage's likelihood on the weights, and optionally systematic resampling.

    Parameters
    ----------
    log_weights : array, shape (N,)
        The cloud's normalised log-weights.
    log_g : array, shape (N,)
        The stage's log-likelihood of each particle; NaN is taken as ``-inf``.
    u : float, optional
        The systematic offset in [0, 1) (``rng.random()``); None: no resampling.

    Returns
    -------
    total : float
        ``logsumexp(log_weights + log_g)``, the stage's log-likelihood increment;
        ``-inf`` (or not finite) when every particle is impossible, and then the other
        outputs are the inputs' (``log_weights`` itself, ESS 1, no index).
    log_weights : array, shape (N,)
        Normalised (log-sum-exp 0).
    ess : float
        Kish's effective sample size of the new weights, in [1, N].
    index : array of int, shape (N,), or None
        The ancestors of systematic resampling with offset ``u`` (None without ``u``).
    """
    lw = np.ascontiguousarray(log_weights, dtype=np.float64)
    lg = np.ascontiguousarray(log_g, dtype=np.float64)
    if lw.ndim != 1 or lw.shape != lg.shape or len(lw) == 0:
        raise ValueError(f"log_weights {lw.shape} and log_g {lg.shape} must be the same (N,)")
    out = np.empty(len(lw))
    index = np.empty(len(lw), dtype=np.int64)
    resample = u is not None
    total, ess = _weigh_kernel(lw, lg, 0.0 if u is None else float(u), resample, out, index)
    if not math.isfinite(total):
        return float(total), log_weights, 1.0, None
    return float(total), out, float(ess), index if resample else None
