"""The particle filter's observation likelihoods, by name, as components that weigh a stage.

``"gaussian"``
    The paper's: one Gaussian around the forward kinematics with the full ``Σy``
    (:class:`jointbench.estimators.likelihoods.GaussianLikelihood`, or its compiled
    twin ``models.kernels.likelihood.Likelihood``).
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

import functools
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from jointbench.estimators.likelihoods import GaussianLikelihood, Partition, PointLikelihood
from jointbench.models.skeleton import N_POINTS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf.backend import Backend, LogLikelihood

__all__ = ["LIKELIHOODS", "GaussianLikelihood", "Pointwise", "WholeBodyGaussian"]

#: Likelihood names (the ``likelihood`` hyperparameter).
LIKELIHOODS = ("gaussian", "gaussian-blockdiag", "student-t")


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


@functools.cache
def _compiled_kernels():
    """The compiled FK and point-likelihood kernels, imported on first use (numba compiles
    then) and looked up once (a per-call import costs microseconds; five stages a frame)."""
    from jointbench.models.kernels import kinematics, points

    return kinematics, points


class FusedTerms(NamedTuple):
    """A stage's point-wise likelihood as ``points.fk_point_log_g`` takes it (after
    ``thetas``, ``y``): the chains, the FK levels, the summed points (tracked, in the
    reference's order), the 3x3 whitening (12, 3, 3) 1/m and log-normalisers (12,), the
    density code and the Student t degrees of freedom."""

    chain: np.ndarray
    levels: np.ndarray
    summed: np.ndarray
    whitening: np.ndarray
    log_norm: np.ndarray
    density: int
    nu: float


class Pointwise:
    """``"gaussian-blockdiag"`` or ``"student-t"``: a sum of per-point terms.

    Parameters
    ----------
    name : {"gaussian-blockdiag", "student-t"}
    point_likelihood : PointLikelihood
    compiled : bool
        Sum the stage's terms in one compiled call
        (:func:`jointbench.models.kernels.points.point_log_g`, equal to rounding)
        instead of the numpy ``point_terms``.
    """

    def __init__(self, name: str, point_likelihood: PointLikelihood, compiled: bool = False):
        self.name = name
        self.point_likelihood = point_likelihood
        self.compiled = compiled
        # tracked points by mask, and the FK levels that compute them
        self._summed: dict[tuple[str, bytes], tuple[np.ndarray, np.ndarray]] = {}
        self._chain: np.ndarray | None = None  # the compiled FK's constants, built once

    def stage_log_g(
        self, partition: Partition, whole_body: bool, thetas: np.ndarray, y, mask
    ) -> np.ndarray:
        """Sum of the terms of ``partition``'s points (of every point when ``whole_body``)."""
        if self.compiled:
            return self._compiled_log_g(partition, whole_body, thetas, y, mask)
        if whole_body:
            return _no_nan(self.point_likelihood(thetas, y, mask))
        terms = self.point_likelihood.point_terms(thetas, y, mask)
        return _no_nan(terms[:, partition.points].sum(axis=1))

    def fused_terms(
        self, partition: Partition, whole_body: bool, mask: np.ndarray
    ) -> FusedTerms | None:
        """The arguments of ``points.fk_point_log_g`` for this stage and mask (the FK
        fused with the sum), or None when the FK is not the compiled one."""
        if not self.compiled:
            return None
        kinematics, points = _compiled_kernels()
        pl = self.point_likelihood
        if pl.forward_kinematics is not kinematics.forward_kinematics:
            return None
        summed, levels = self._summed_points(partition, whole_body, mask)
        if self._chain is None:
            self._chain = kinematics.chain_constants(pl.skeleton)
        density = points.GAUSSIAN if pl.density == "gaussian" else points.STUDENT_T
        return FusedTerms(
            np.ascontiguousarray(self._chain, dtype=np.float64),
            np.ascontiguousarray(levels, dtype=np.int64),
            summed,
            np.ascontiguousarray(pl.whitening, dtype=np.float64),
            np.ascontiguousarray(pl.log_norm, dtype=np.float64),
            int(density),
            float(pl.dof),
        )

    def _summed_points(self, partition, whole_body, mask) -> tuple[np.ndarray, np.ndarray]:
        kinematics, _points = _compiled_kernels()
        key = ("" if whole_body else partition.name, mask.tobytes())
        hit = self._summed.get(key)
        if hit is None:  # a recording has a few tracking patterns: cache them
            tracked = np.asarray(mask, bool).reshape(N_POINTS, 3).all(axis=1)
            chosen = np.arange(N_POINTS) if whole_body else np.asarray(partition.points)
            summed = chosen[tracked[chosen]].astype(np.int64)  # the reference's order
            hit = (summed, kinematics.limb_levels(summed))
            if len(self._summed) < 256:  # bounded: memory stays flat on long recordings
                self._summed[key] = hit
        return hit

    def _compiled_log_g(self, partition, whole_body, thetas, y, mask) -> np.ndarray:
        kinematics, points = _compiled_kernels()  # only the numba backend gets here
        summed, levels = self._summed_points(partition, whole_body, mask)
        pl = self.point_likelihood
        density = points.GAUSSIAN if pl.density == "gaussian" else points.STUDENT_T
        if pl.forward_kinematics is kinematics.forward_kinematics:
            # Only the summed points' chains (a stage weighs one limb's points, or the
            # trunk's attachments), fused with their sum: the same values as the FK of
            # those points and point_log_g, bit for bit (issue 16).
            if self._chain is None:
                self._chain = kinematics.chain_constants(pl.skeleton)
            return points.fk_point_log_g(
                thetas, self._chain, levels, y, summed, pl.whitening, pl.log_norm, density, pl.dof
            )
        fk = pl.forward_kinematics(pl.skeleton, thetas)
        return points.point_log_g(fk, y, summed, pl.whitening, pl.log_norm, density, pl.dof)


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
    return Pointwise(name, point, compiled=backend.compiled)
