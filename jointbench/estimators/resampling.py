"""Resampling schemes and resampling triggers of the particle filters, by name.

The schemes are filterpy's ``monte_carlo`` algorithms (multinomial, systematic,
stratified, residual; Douc, Cappé & Moulines 2005 compare them) rewritten to draw
their uniforms from an explicit :class:`numpy.random.Generator`: filterpy's draw from
the global ``np.random``, which no run may touch. Given the same uniforms they return
the same indexes as filterpy's (``tests/test_resampling.py`` checks it; residual
resampling departs on purpose, see :func:`residual`), and they are vectorised (no
Python loop over particles).

A scheme is ``scheme(weights, rng) -> indexes``; a trigger is
``trigger(weights, threshold) -> bool`` (resample now?). Both live in small registries
and are looked up with :func:`get_scheme` and :func:`get_trigger`, which raise
:class:`UnknownNameError` listing the valid names.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jointbench.models.kernels.resampling import systematic_index
from jointbench.types.errors import UnknownNameError

Scheme = Callable[[np.ndarray, np.random.Generator], np.ndarray]
Trigger = Callable[[np.ndarray, float], bool]


def lookup(registry: dict, kind: str, name: str):
    """``registry[name]``, or :class:`UnknownNameError` naming ``kind`` and the valid names."""
    try:
        return registry[name]
    except (KeyError, TypeError):
        valid = ", ".join(repr(k) for k in registry)
        raise UnknownNameError(f"unknown {kind} {name!r}; valid: {valid}") from None


def _cumulative(weights: np.ndarray) -> np.ndarray:
    """Cumulative sum of the normalised weights, its last element exactly 1."""
    w = np.asarray(weights, dtype=float)
    cumulative = np.cumsum(w / w.sum())
    # Round-off could leave the total just below a uniform close to 1 (filterpy then
    # indexes past the end): pin it to 1.
    cumulative[-1] = 1.0
    return cumulative


def _select(cumulative: np.ndarray, positions: np.ndarray, side: str) -> np.ndarray:
    # side="left": first j with cumulative[j] >= u (filterpy's searchsorted);
    # side="right": first j with cumulative[j] > u (filterpy's while loops).
    idx = np.searchsorted(cumulative, positions, side=side)
    return np.minimum(idx, len(cumulative) - 1)


def multinomial(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Multinomial resampling: N independent draws from the weights (the paper's scheme).

    Parameters
    ----------
    weights : array, shape (N,)
        Non-negative, any positive total.
    rng : numpy.random.Generator
        Draws ``rng.random(N)``.

    Returns
    -------
    array of int, shape (N,)
        Indexes of the selected particles.
    """
    cumulative = _cumulative(weights)
    return _select(cumulative, rng.random(len(cumulative)), "left")


def stratified(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Stratified resampling: one uniform draw inside each of N equal strata.

    Parameters and returns as :func:`multinomial`; draws ``rng.random(N)``.
    """
    cumulative = _cumulative(weights)
    n = len(cumulative)
    positions = (rng.random(n) + np.arange(n)) / n
    return _select(cumulative, positions, "right")


def systematic(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: N positions 1/N apart with one common random offset.

    Parameters and returns as :func:`multinomial`; draws one ``rng.random()``.
    """
    cumulative = _cumulative(weights)
    n = len(cumulative)
    positions = (rng.random() + np.arange(n)) / n
    return _select(cumulative, positions, "right")


def compiled_systematic(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """:func:`systematic` by the compiled kernel: the same indices, bit for bit, and the
    same one ``rng.random()`` (the numba backend's scheme for ``"systematic"``)."""
    return systematic_index(weights, rng.random())


def without_replacement(n: int, uniforms: np.ndarray) -> np.ndarray:
    """``len(uniforms)`` distinct indices in ``[0, n)``, uniformly at random, in random order.

    The first ``k`` steps of a Fisher–Yates shuffle of ``arange(n)``: step ``i`` swaps
    position ``i`` with ``i + floor(u_i (n - i))``. The fit proposal's draw of the
    particles it replaces (``uniforms = rng.random(k)``), here in numpy (the numpy
    backend's), as :func:`jointbench.models.kernels.resampling.without_replacement`
    compiled: the same indices.

    Parameters
    ----------
    n : int
        Population size, >= ``len(uniforms)``.
    uniforms : array, shape (k,)
        In [0, 1).

    Returns
    -------
    array of int, shape (k,)
    """
    u = np.asarray(uniforms, dtype=float)
    if u.ndim != 1 or not 0 <= len(u) <= n:
        raise ValueError(f"uniforms must have shape (k,) with k <= n = {n}, got {u.shape}")
    k = len(u)
    remaining = n - np.arange(k)
    # floor(u (n - i)) in [0, n - i): the minimum guards a product rounded up to n - i
    targets = np.arange(k) + np.minimum((u * remaining).astype(np.int64), remaining - 1)
    pool = np.arange(n)
    for i, j in enumerate(targets.tolist()):  # sequential swaps: each reads the last
        pool[i], pool[j] = pool[j], pool[i]
    return pool[:k].copy()


def residual(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling (Liu & Chen 1998): floor(N w) copies, the rest multinomial.

    The remaining draws are multinomial on the residuals ``N w - floor(N w)``. filterpy
    2.0 uses ``w - floor(N w)`` there (rlabbe/filterpy#290), which is negative for every
    particle with a copy and biases the draw; its deterministic copies are the same as
    these.

    Parameters and returns as :func:`multinomial`; draws ``rng.random(N - copies)``.
    """
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    n = len(w)
    copies = np.floor(n * w).astype(int)
    deterministic = np.repeat(np.arange(n), copies)
    k = len(deterministic)
    if k == n:
        return deterministic
    remainder = n * w - copies
    cumulative = _cumulative(remainder)
    rest = _select(cumulative, rng.random(n - k), "left")
    return np.concatenate([deterministic, rest])


SCHEMES: dict[str, Scheme] = {
    "multinomial": multinomial,
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
}


def get_scheme(name: str) -> Scheme:
    """The resampling scheme registered as ``name`` (see ``SCHEMES``)."""
    return lookup(SCHEMES, "resampling scheme", name)


# --- triggers -------------------------------------------------------------------


def effective_sample_size(weights: np.ndarray) -> float:
    """Kish's effective sample size ``(sum w_i)^2 / sum(w_i^2)``, in [1, N].

    The one ESS of the package: the resampling trigger, the particle filter's
    diagnostics and its annealing schedule all call it (the filter through
    :func:`jointbench.estimators.pf.state.log_weights_ess` for log-weights).

    Parameters
    ----------
    weights : array, shape (N,)
        Non-negative, any positive total (``1 / sum(w_i^2)`` of normalised weights).
    """
    w = np.asarray(weights, dtype=float)
    total = w.sum()
    return float(total * total / (w @ w))


def always(weights: np.ndarray, threshold: float) -> bool:
    """Resample at every frame (the paper's sample-resample filter); ignores ``threshold``."""
    return True


def ess_below(weights: np.ndarray, threshold: float) -> bool:
    """Resample when the ESS falls below ``threshold`` times the number of particles."""
    return effective_sample_size(weights) < threshold * len(weights)


TRIGGERS: dict[str, Trigger] = {
    "always": always,
    "ess": ess_below,
}


def get_trigger(name: str) -> Trigger:
    """The resampling trigger registered as ``name`` (see ``TRIGGERS``)."""
    return lookup(TRIGGERS, "resampling trigger", name)
