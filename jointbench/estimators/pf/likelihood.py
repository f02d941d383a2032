"""The particle filter's observation likelihoods, by name, as components that weigh a stage.

``"gaussian"``
    The paper's: one Gaussian around the forward kinematics with the full ``Σy``
    (:class:`GaussianLikelihood`, or its compiled twin ``models.fast.Likelihood``).
    It does not factorise over body partitions, so it serves joint sampling only.
``"gaussian-blockdiag"``
    The Gaussian of each tracked point under its 3×3 block of ``Σy``: the covariances
    between points are dropped (:class:`jointbench.estimators.likelihoods.PointLikelihood`).
    It factorises over partitions, so partitioned sampling can weigh each stage by its
    own points; with a ``Σy`` block-diagonal by point (Table 1 is diagonal) it equals
    ``"gaussian"``.
``"student-t"``
    A 3-variate Student t per tracked point on the same blocks (Lange, Little & Taylor
    1989).

A component's :meth:`~StageLikelihood.stage_log_g` gives ``log g`` of one stage's
points for every particle, ``-inf`` where the density is NaN (a numerical accident must
not poison the whole cloud).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from scipy.linalg import solve_triangular

from jointbench.estimators.likelihoods import Partition, PointLikelihood
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf.backend import Backend, LogLikelihood

#: Likelihood names (the ``likelihood`` hyperparameter).
LIKELIHOODS = ("gaussian", "gaussian-blockdiag", "student-t")


class GaussianLikelihood:
    """``log g(y | θ)``: Gaussian around the forward kinematics with the full ``Σy``.

    Missing coordinates are marginalised out: the density is that of the observed
    sub-vector under the observed sub-block of ``Σy`` (exact for a Gaussian). The
    whitening factor ``L⁻¹`` of each sub-block's Cholesky factor and its log
    normaliser are cached by mask, so a recording with a few tracking patterns
    factorises a few matrices.

    Parameters
    ----------
    skeleton : Skeleton
    obs_cov : array, shape (36, 36)
        ``Σy`` in square metres.
    """

    def __init__(self, skeleton: Skeleton, obs_cov: np.ndarray) -> None:
        self.skeleton = skeleton
        self.obs_cov = np.asarray(obs_cov, dtype=float)
        self._whitening: dict[bytes, tuple[np.ndarray, float]] = {}

    def whitening(self, observed_mask: np.ndarray) -> tuple[np.ndarray, float]:
        """(``L⁻¹`` of the observed block, shape (m, m); its log normalising constant)."""
        key = observed_mask.tobytes()
        if key not in self._whitening:
            block = self.obs_cov[np.ix_(observed_mask, observed_mask)]
            chol = np.linalg.cholesky(block)
            inv_chol = solve_triangular(chol, np.eye(len(block)), lower=True)
            log_norm = -0.5 * len(block) * np.log(2 * np.pi) - np.sum(np.log(np.diag(chol)))
            self._whitening[key] = (inv_chol, float(log_norm))
        return self._whitening[key]

    def __call__(
        self, particles: np.ndarray, y: np.ndarray, observed_mask: np.ndarray
    ) -> np.ndarray:
        """Log-density of ``y`` for every particle.

        Parameters
        ----------
        particles : array, shape (N, 19)
        y : array, shape (36,)
            Observation, metres; only ``y[observed_mask]`` is read.
        observed_mask : array of bool, shape (36,)

        Returns
        -------
        array, shape (N,)
            ``log g(y_obs | θ_i)``; zeros when nothing is observed.
        """
        if not observed_mask.any():
            return np.zeros(len(particles))
        inv_chol, log_norm = self.whitening(observed_mask)
        residuals = (
            y[observed_mask] - forward_kinematics(self.skeleton, particles)[:, observed_mask]
        )
        white = residuals @ inv_chol.T
        return log_norm - 0.5 * np.einsum("ij,ij->i", white, white)


class StageLikelihood(Protocol):
    """What the weighting needs of a likelihood."""

    name: str

    def stage_log_g(
        self, partition: Partition, whole_body: bool, thetas: np.ndarray, y, mask
    ) -> np.ndarray:
        """``log g`` of ``partition``'s points (all points when ``whole_body``), (N,)."""
        ...


def _no_nan(log_g: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(log_g), -np.inf, log_g)


class WholeBodyGaussian:
    """``"gaussian"``: the full-``Σy`` Gaussian, for joint sampling only.

    Parameters
    ----------
    log_likelihood : callable
        ``(thetas (N, 19), y (36,), mask (36,)) -> (N,)``, from the backend.
    """

    name = "gaussian"

    def __init__(self, log_likelihood: LogLikelihood) -> None:
        self.log_likelihood = log_likelihood

    def stage_log_g(
        self, partition: Partition, whole_body: bool, thetas: np.ndarray, y, mask
    ) -> np.ndarray:
        """``log g`` of every point; ``whole_body`` must be True (one stage)."""
        if not whole_body:  # the facade never builds this; a guard against misuse
            raise ValueError("the full-Σy Gaussian does not factorise over partitions")
        return _no_nan(self.log_likelihood(thetas, y, mask))


class Pointwise:
    """``"gaussian-blockdiag"`` or ``"student-t"``: a sum of per-point terms.

    Parameters
    ----------
    name : {"gaussian-blockdiag", "student-t"}
    point_likelihood : PointLikelihood
    """

    def __init__(self, name: str, point_likelihood: PointLikelihood) -> None:
        self.name = name
        self.point_likelihood = point_likelihood

    def stage_log_g(
        self, partition: Partition, whole_body: bool, thetas: np.ndarray, y, mask
    ) -> np.ndarray:
        """Sum of the terms of ``partition``'s points (of every point when ``whole_body``)."""
        if whole_body:
            return _no_nan(self.point_likelihood(thetas, y, mask))
        terms = self.point_likelihood.point_terms(thetas, y, mask)
        return _no_nan(terms[:, partition.points].sum(axis=1))


def build_likelihood(
    name: str, skeleton: Skeleton, noise_model: NoiseModel, backend: Backend, dof: float
) -> StageLikelihood:
    """The likelihood component called ``name`` (see the module docstring).

    Parameters
    ----------
    name : {"gaussian", "gaussian-blockdiag", "student-t"}
    skeleton : Skeleton
    noise_model : NoiseModel
        Its ``obs_cov`` (36, 36), m².
    backend : Backend
        Supplies the forward kinematics (and the compiled full Gaussian).
    dof : float
        Student t degrees of freedom (read by ``"student-t"`` only).
    """
    if name == "gaussian":
        return WholeBodyGaussian(backend.full_gaussian(skeleton, noise_model.obs_cov))
    if name not in LIKELIHOODS:
        raise ValueError(f"likelihood: unknown likelihood {name!r}; valid: {LIKELIHOODS}")
    density = "gaussian" if name == "gaussian-blockdiag" else "student-t"
    point = PointLikelihood(
        skeleton, noise_model.obs_cov, density, dof, forward_kinematics=backend.forward_kinematics
    )
    return Pointwise(name, point)
