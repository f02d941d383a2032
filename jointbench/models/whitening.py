"""The one per-mask whitening cache: ``Σy``'s observed sub-block, factorised once per mask.

The Gaussian likelihoods (numpy and compiled) and the pose fit all whiten residuals of
the observed coordinates by ``W = L⁻¹``, ``L`` the lower Cholesky factor of
``Σy[o, o]``; a recording has few tracking patterns, so each mask's factor is computed
on first use and kept (least recently used dropped beyond ``max_masks``).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_triangular

_LOG_2PI = math.log(2.0 * math.pi)


class BlockFactor(NamedTuple):
    """The whitening of one observed mask.

    Attributes
    ----------
    index : array of int64, shape (m,)
        The observed coordinates.
    whiten : array, shape (m, m)
        ``W = L⁻¹``, lower triangular, as the triangular solve returns it (Fortran
        order: numpy products with it keep the summation order they always had).
    whiten_c : array, shape (m, m)
        The same values, C-contiguous, for the compiled kernels.
    log_norm : float
        ``-sum(log diag L) - m/2 log(2π)``: the Gaussian's log normaliser.
    """

    index: np.ndarray
    whiten: np.ndarray
    whiten_c: np.ndarray
    log_norm: float


class BlockWhitening:
    """Per-mask factors of the observed sub-blocks of one covariance.

    Parameters
    ----------
    obs_cov : array, shape (n, n)
        Symmetric positive definite on every mask used (m², for ``Σy``).
    max_masks : int
        How many masks' factors to keep.
    """

    def __init__(self, obs_cov: np.ndarray, max_masks: int = 64) -> None:
        self.obs_cov = np.asarray(obs_cov, dtype=np.float64)
        self.max_masks = int(max_masks)
        self._factors: OrderedDict[bytes, BlockFactor] = OrderedDict()

    def __len__(self) -> int:
        """Masks currently cached."""
        return len(self._factors)

    def factor(self, observed_mask: np.ndarray) -> BlockFactor:
        """The factor of ``observed_mask`` (bool, shape (n,)), from the cache if there.

        Raises
        ------
        ValueError
            When the observed block is not positive definite.
        """
        mask = np.asarray(observed_mask, dtype=bool).reshape(-1)
        key = mask.tobytes()
        hit = self._factors.get(key)
        if hit is not None:
            self._factors.move_to_end(key)
            return hit
        index = np.flatnonzero(mask).astype(np.int64)
        m = len(index)
        if m == 0:
            entry = BlockFactor(index, np.zeros((0, 0)), np.zeros((0, 0)), 0.0)
        else:
            try:
                chol = np.linalg.cholesky(self.obs_cov[np.ix_(index, index)])
            except np.linalg.LinAlgError:
                raise ValueError(
                    "obs_cov is not positive definite on the observed coordinates"
                ) from None
            # Kept as an explicit inverse: one small product per use, where a triangular
            # solve per call costs far more in call overhead.
            whiten = solve_triangular(chol, np.eye(m), lower=True)
            whiten_c = np.ascontiguousarray(np.tril(whiten))
            log_norm = float(-np.sum(np.log(np.diag(chol))) - 0.5 * m * _LOG_2PI)
            entry = BlockFactor(index, whiten, whiten_c, log_norm)
        self._factors[key] = entry
        if len(self._factors) > self.max_masks:
            self._factors.popitem(last=False)
        return entry
