"""Point-wise observation likelihoods and the partition of the body for partitioned sampling.

The paper's likelihood (:class:`GaussianLikelihood`) is one
Gaussian over the 36 coordinates with the full ``Σy``. The particle filter's variants
need it split into terms: per tracked point (a heavy-tailed density per point), and per
body partition (partitioned sampling weighs the trunk, then each limb, by its own
points). :class:`PointLikelihood` keeps the 3×3 block of ``Σy`` of each point and drops
the covariances between points, so that

    log g(y | θ) = Σ_k log g_k(y_k | θ),    k over the tracked points,

holds exactly; with a ``Σy`` that is block-diagonal by point (the paper's Table 1 is
diagonal) it is the full Gaussian, otherwise the product of the points' marginals.

Densities of one point's residual ``e_k = y_k - f_k(θ)`` (3,), whitened by the inverse
``W_k`` of the lower Cholesky factor of its block, ``r_k = W_k e_k``:

``"gaussian"``
    ``log N = -|r_k|²/2 - log det L_k - 3/2 log 2π``.
``"student-t"``
    The 3-variate Student t with ``ν`` degrees of freedom and scale matrix ``Σ_k``
    (Lange, Little & Taylor 1989, "Robust statistical modeling using the t
    distribution", JASA 84: eq. 1):
    ``log t = lgamma((ν+3)/2) - lgamma(ν/2) - 3/2 log(νπ) - log det L_k
    - (ν+3)/2 log(1 + |r_k|²/ν)``. Its tails fall polynomially, so one glitching point
    (a Kinect foot jumping 30 cm) costs a particle a bounded log-weight instead of
    ``-|r|²/2``; as ``ν → ∞`` it tends to the Gaussian above.

The forward kinematics is the compiled kernel of :mod:`jointbench.models.kernels.kinematics` (tested
equal to :func:`jointbench.models.kinematics.forward_kinematics`) unless another is
given (the particle filter's numpy backend gives the numpy one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_POINTS,
    POINTS,
    SEGMENTS,
    Skeleton,
)
from jointbench.models.whitening import BlockWhitening

#: Densities of one point's whitened residual.
POINT_DENSITIES = ("gaussian", "student-t")


@dataclass(frozen=True)
class Partition:
    """One stage of partitioned sampling: the DOFs it samples and the points it weighs.

    Attributes
    ----------
    name : str
        ``"trunk"`` or the limb's 3-DOF joint (``"r_shoulder"``...).
    dofs : array of int
        State indices (into the 19) sampled at this stage.
    points : array of int
        Observed points (into ``skeleton.POINTS``) whose positions depend on these DOFs
        given the earlier stages' ones (and on no later stage's).
    """

    name: str
    dofs: np.ndarray
    points: np.ndarray


def body_partitions() -> tuple[Partition, ...]:
    """Trunk first, then each limb (``skeleton.LIMBS`` order).

    The trunk's attitude places the four points attached to the trunk (shoulders,
    hips); given the trunk, each limb's 3-DOF and 1-DOF joints place its middle and
    distal points and nothing else, so the point-wise likelihood factorises by limb
    (MacCormick & Isard 2000).
    """
    limb_points = []
    parts = []
    for prox, rev, _upper, lower in LIMBS:
        dofs = np.r_[np.arange(N_DOF)[JOINT_SLICES[prox]], np.arange(N_DOF)[JOINT_SLICES[rev]]]
        distal = next(d for s, _j, d in SEGMENTS if s == lower)
        points = np.array([POINTS.index(rev), POINTS.index(distal)])
        limb_points.extend(points.tolist())
        parts.append(Partition(prox, dofs, points))
    trunk_points = np.array([k for k in range(N_POINTS) if k not in limb_points])
    trunk = Partition("trunk", np.arange(N_DOF)[JOINT_SLICES["trunk"]], trunk_points)
    return (trunk, *parts)


class PointLikelihood:
    """``log g(y | θ)`` as a sum over tracked points (see the module docstring).

    A point counts as tracked when its three coordinates are observed; a point with
    only some coordinates observed is left out.

    Parameters
    ----------
    skeleton : Skeleton
    obs_cov : array, shape (36, 36)
        ``Σy`` in square metres; only its 3×3 diagonal blocks are used.
    density : {"gaussian", "student-t"}
    dof : float
        Degrees of freedom ``ν`` of the Student t, > 0 (ignored by the Gaussian).
    forward_kinematics : callable, optional
        ``(skeleton, thetas (N, 19)) -> (N, 36)``; default the compiled
        :func:`jointbench.models.kernels.kinematics.forward_kinematics`.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        obs_cov: np.ndarray,
        density: str = "gaussian",
        dof: float = 4.0,
        forward_kinematics: Callable[[Skeleton, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if density not in POINT_DENSITIES:
            raise ValueError(f"density must be one of {POINT_DENSITIES}, got {density!r}")
        if not dof > 0:
            raise ValueError(f"dof must be > 0, got {dof!r}")
        if forward_kinematics is None:
            from jointbench.models.kernels import kinematics  # late: numba compiles

            forward_kinematics = kinematics.forward_kinematics
        self.forward_kinematics = forward_kinematics
        self.skeleton = skeleton
        self.density = density
        self.dof = float(dof)
        cov = np.asarray(obs_cov, float)
        blocks = np.stack([cov[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(N_POINTS)])
        chol = np.linalg.cholesky(blocks)  # (12, 3, 3)
        self.whitening = np.linalg.inv(chol)  # lower triangular inverses, (12, 3, 3)
        log_det = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)  # (12,)
        if density == "gaussian":
            self.log_norm = -log_det - 1.5 * np.log(2 * np.pi)
        else:
            nu = self.dof
            self.log_norm = (
                gammaln((nu + 3) / 2) - gammaln(nu / 2) - 1.5 * np.log(nu * np.pi) - log_det
            )

    def point_terms(
        self, particles: np.ndarray, y: np.ndarray, observed_mask: np.ndarray
    ) -> np.ndarray:
        """Log-density of each point for every particle.

        Parameters
        ----------
        particles : array, shape (N, 19)
        y : array, shape (36,)
            Metres; only observed coordinates are read.
        observed_mask : array of bool, shape (36,)

        Returns
        -------
        array, shape (N, 12)
            ``log g_k(y_k | θ_i)``; 0 for points not tracked.
        """
        tracked = np.asarray(observed_mask, bool).reshape(N_POINTS, 3).all(axis=1)
        n = len(particles)
        out = np.zeros((n, N_POINTS))
        if not tracked.any():
            return out
        fk = self.forward_kinematics(self.skeleton, particles).reshape(n, N_POINTS, 3)
        idx = np.flatnonzero(tracked)
        residual = np.asarray(y, float).reshape(N_POINTS, 3)[idx] - fk[:, idx]  # (N, m, 3)
        # (m, N, 3) @ (m, 3, 3): one small matmul per point, far cheaper than an einsum.
        white = np.matmul(residual.transpose(1, 0, 2), self.whitening[idx].transpose(0, 2, 1))
        sq = np.square(white).sum(axis=2).T
        if self.density == "gaussian":
            out[:, idx] = self.log_norm[idx] - 0.5 * sq
        else:
            nu = self.dof
            out[:, idx] = self.log_norm[idx] - 0.5 * (nu + 3) * np.log1p(sq / nu)
        return out

    def __call__(
        self, particles: np.ndarray, y: np.ndarray, observed_mask: np.ndarray
    ) -> np.ndarray:
        """``Σ_k log g_k``, shape (N,): the likelihood of every tracked point."""
        return self.point_terms(particles, y, observed_mask).sum(axis=1)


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
        self.factors = BlockWhitening(self.obs_cov)

    def whitening(self, observed_mask: np.ndarray) -> tuple[np.ndarray, float]:
        """(``L⁻¹`` of the observed block, shape (m, m); its log normalising constant)."""
        factor = self.factors.factor(observed_mask)
        return factor.whiten, factor.log_norm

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
