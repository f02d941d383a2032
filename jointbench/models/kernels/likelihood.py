"""The Gaussian observation likelihood fused with the compiled forward kinematics.

:class:`Likelihood` (and its convenience form :func:`log_likelihood`) equal
``scipy.stats.multivariate_normal.logpdf`` of the observed coordinates under Σy's
observed sub-block (whitening cached per mask by
:class:`jointbench.models.whitening.BlockWhitening`).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from numba import njit

from jointbench.models.kernels.kinematics import chain_constants, fk_block
from jointbench.models.kernels.scalar import BLOCK, CACHE, CHUNK, as_states, checked_out, load_block
from jointbench.models.skeleton import (
    N_OBS,
    Skeleton,
)
from jointbench.models.whitening import BlockFactor, BlockWhitening


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _loglik_kernel(thetas, chain, y_obs, obs_index, whiten, diagonal, constant, out):
    """Log-densities of the observed coordinates, chunk by chunk of ``CHUNK`` particles.

    Per block: forward kinematics, then the residuals ``y_o - f_o`` into the chunk's
    (m, chunk) array; per chunk, ``|W r|^2`` for every column: elementwise for a
    diagonal Σy, else by one BLAS product ``W @ R`` (W is lower triangular; BLAS on the
    full square is faster than the triangle in loops).
    """
    states = np.empty(19 * BLOCK)
    pts = np.empty(36 * BLOCK)
    m = obs_index.shape[0]
    resid = np.zeros((max(m, 1), CHUNK))
    total = np.empty(CHUNK)
    n = thetas.shape[0]
    for chunk in range(0, n, CHUNK):
        used = min(CHUNK, n - chunk)
        for start in range(chunk, chunk + used, BLOCK):
            count = min(BLOCK, n - start)
            load_block(thetas, start, count, states)
            fk_block(states, count, chain, pts)
            o = start - chunk
            for j in range(m):
                y_j = y_obs[j]
                row = obs_index[j] * BLOCK
                for i in range(count):
                    resid[j, o + i] = y_j - pts[row + i]
        for i in range(used):
            total[i] = 0.0
        if diagonal:
            for j in range(m):
                w_j = whiten[j, j]
                for i in range(used):
                    d = w_j * resid[j, i]
                    total[i] += d * d
        elif m > 0:
            if used < CHUNK:  # the last chunk's unused columns must stay finite
                resid[:, used:] = 0.0
            white = np.dot(whiten, resid)
            for j in range(m):
                for i in range(used):
                    total[i] += white[j, i] * white[j, i]
        for i in range(used):
            out[chunk + i] = constant - 0.5 * total[i]


class Likelihood:
    """The Gaussian observation log-likelihood of many states, fused with the FK.

    Built once per run from the skeleton and Σy; the whitening factor of each observed
    mask is computed on first use and kept (a few masks recur along a recording).

    Parameters
    ----------
    skeleton : Skeleton
    obs_cov : array, shape (36, 36)
        Σy in square metres (``NoiseModel.obs_cov``), symmetric positive definite.
    max_masks : int
        How many masks' factors to keep (least recently used dropped first).

    Notes
    -----
    In a particle filter::

        lik = Likelihood(skeleton, noise_model.obs_cov)                    # in reset
        log_g = lik(particles, frame.observation, frame.observed_mask)     # in step, (N,)

    """

    def __init__(self, skeleton: Skeleton, obs_cov: np.ndarray, max_masks: int = 64) -> None:
        cov = np.array(obs_cov, dtype=np.float64)
        if cov.shape != (N_OBS, N_OBS):
            raise ValueError(f"obs_cov must have shape ({N_OBS}, {N_OBS}), got {cov.shape}")
        if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=0, atol=1e-12):
            raise ValueError("obs_cov must be finite and symmetric")
        self.skeleton = skeleton
        self.obs_cov = cov
        self.diagonal = bool(np.all(cov[~np.eye(N_OBS, dtype=bool)] == 0.0))
        self.max_masks = int(max_masks)
        self._chain = chain_constants(skeleton)
        self._factors = BlockWhitening(cov, max_masks)

    def factor(self, observed_mask: np.ndarray) -> BlockFactor:
        """Observed indices (m,), whitening ``W = L^-1`` (m, m) and the log-normaliser.

        ``L`` is the lower Cholesky factor of ``obs_cov[o][:, o]``; the constant is
        ``-sum(log diag L) - m/2 log(2 pi)`` (from the one per-mask cache,
        :class:`jointbench.models.whitening.BlockWhitening`).
        """
        mask = np.asarray(observed_mask, dtype=bool).reshape(-1)
        if mask.shape != (N_OBS,):
            raise ValueError(f"observed_mask must have shape ({N_OBS},), got {mask.shape}")
        return self._factors.factor(mask)

    def kernel_arguments(self, y: np.ndarray, observed_mask: np.ndarray) -> tuple:
        """``(chain, y_obs, index, whiten, diagonal, constant)``: what the kernel takes
        after the states for this observation (for a caller fusing it with other steps,
        ``kernels.joint``; :meth:`__call__` passes the same)."""
        factor = self.factor(observed_mask)
        index = factor.index
        y_obs = np.ascontiguousarray(np.asarray(y, dtype=np.float64).reshape(N_OBS)[index])
        return self._chain, y_obs, index, factor.whiten_c, self.diagonal, factor.log_norm

    def __call__(
        self,
        particles: np.ndarray,
        y: np.ndarray,
        observed_mask: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Log-likelihood of the observation for every particle.

        Parameters
        ----------
        particles : array, shape (N, 19)
        y : array, shape (36,)
            Observed coordinates in metres (NaN where not observed: they are not read).
        observed_mask : array of bool, shape (36,)
        out : array, shape (N,), optional

        Returns
        -------
        array, shape (N,)
            ``log N(y_o; f_o(θ_i), Σy[o, o])``; all zeros when nothing is observed.
        """
        particles = as_states(particles, "particles")
        y = np.asarray(y, dtype=np.float64)
        if y.size != N_OBS:
            raise ValueError(f"y must have {N_OBS} values, got shape {y.shape}")
        factor = self.factor(observed_mask)
        index, whiten, constant = factor.index, factor.whiten_c, factor.log_norm
        y_obs = np.ascontiguousarray(y.reshape(N_OBS)[index])
        out = checked_out(out, (particles.shape[0],))
        _loglik_kernel(
            particles,
            self._chain,
            y_obs,
            index,
            whiten,
            self.diagonal,
            constant,
            out,
        )
        return out


# Likelihoods built by log_likelihood(), keyed by the identity of their inputs. Entries
# hold the skeleton and Σy themselves, so an id cannot be reused while it is cached.
_LIKELIHOODS: OrderedDict[tuple, tuple[Skeleton, np.ndarray, Likelihood]] = OrderedDict()
_MAX_LIKELIHOODS = 8


def log_likelihood(
    skeleton: Skeleton,
    particles: np.ndarray,
    y: np.ndarray,
    observed_mask: np.ndarray,
    obs_cov: np.ndarray,
) -> np.ndarray:
    """Log-likelihood of ``y`` for every particle, fused with the FK (see :class:`Likelihood`).

    Convenience form of ``Likelihood(skeleton, obs_cov)(particles, y, observed_mask)``
    that keeps the :class:`Likelihood` (and its per-mask factors) between calls for the
    same ``skeleton`` and ``obs_cov`` objects. A writeable ``obs_cov`` is keyed by its
    content instead, so editing it in place cannot serve a stale factor.

    Parameters
    ----------
    skeleton : Skeleton
    particles : array, shape (N, 19)
    y : array, shape (36,)
    observed_mask : array of bool, shape (36,)
    obs_cov : array, shape (36, 36)

    Returns
    -------
    array, shape (N,)
    """
    cov_key = (
        np.asarray(obs_cov).tobytes()
        if getattr(obs_cov, "flags", None) is None or obs_cov.flags.writeable
        else id(obs_cov)
    )
    key = (id(skeleton), cov_key)
    hit = _LIKELIHOODS.get(key)
    if hit is None or hit[0] is not skeleton:
        lik = Likelihood(skeleton, obs_cov)
        _LIKELIHOODS[key] = (skeleton, obs_cov, lik)
        if len(_LIKELIHOODS) > _MAX_LIKELIHOODS:
            _LIKELIHOODS.popitem(last=False)
    else:
        _LIKELIHOODS.move_to_end(key)
        lik = hit[2]
    return lik(particles, y, observed_mask)
