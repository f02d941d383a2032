"""The particle filter of De Rosario et al. (2014), with its sub-algorithms chosen by name.

Per frame: propagate the particles through the motion model trimmed to the ranges of
motion (:mod:`jointbench.estimators.motion`), weight them by the observation
likelihood (:data:`LIKELIHOODS`), take the weighted mean on the manifold as the
estimate, and resample (:mod:`jointbench.estimators.resampling`) when the trigger says
so. Weights are kept as logarithms and normalised with ``logsumexp``, so that
thousands of particles and observations far in the tails cannot underflow.

The likelihood is one function ``log_likelihood(particles (N, 19), y (36,),
observed_mask (36,)) -> (N,)``: the unit a compiled FK-plus-likelihood kernel or a
robust likelihood replaces.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from jointbench.estimators import motion as motion_models
from jointbench.estimators import resampling
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.resampling import UnknownNameError, lookup
from jointbench.models import limits, rotations
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import N_OBS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

LogLikelihood = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Where the ranges of motion can be checked (``models/limits.py``).
ROM_SPACES = limits.SPACES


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


def gaussian_likelihood(skeleton: Skeleton, noise_model: NoiseModel) -> LogLikelihood:
    """The paper's likelihood: Gaussian around FK with the noise model's full ``Σy``."""
    return GaussianLikelihood(skeleton, noise_model.obs_cov)


#: Likelihood factories by name: ``factory(skeleton, noise_model) -> log_likelihood``.
LIKELIHOODS: dict[str, Callable[[Skeleton, NoiseModel], LogLikelihood]] = {
    "gaussian": gaussian_likelihood,
}


def _is_count(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(kw_only=True)
class ParticleFilter(Estimator):
    """Bootstrap particle filter on the 19-DOF joint attitudes (De Rosario et al. 2014).

    Algorithm (per frame t; Gordon, Salmond & Smith 1993; Cappé, Godsill & Moulines
    2007). Particles start at ``calibration.theta0`` with equal weights.

    1. Propagate every particle through the motion model (``motion``; the paper's
       random walk ``θ_t = θ_{t-1} ⊕ N(0, diag(step_sd²))``), trimmed to the ranges of
       motion (``rom_trimming`` in ``rom_space``).
    2. Weight: ``log w_i += log g(y_t | θ_i)``, the Gaussian around the forward
       kinematics with the full ``Σy`` (``likelihood``), over the tracked points only;
       normalise with ``logsumexp``.
    3. Estimate: the weighted mean on the manifold (``rotations.weighted_mean``, chordal
       mean per 3-DOF joint) and the weighted covariance in its tangent space.
    4. Resample by ``resampling`` when ``trigger`` says so; weights become uniform.

    A frame with no tracked point is predicted only (steps 1 and 3; ``partial=True``).
    Coordinates that are NaN are treated as not tracked.

    Hyperparameters
    ---------------
    particles : int
        Number of particles (the paper: 512; also 128 and 2048).
    resampling : str
        ``"multinomial"`` (the paper), ``"systematic"``, ``"stratified"``, ``"residual"``.
    trigger : str
        ``"always"`` (the paper: every frame) or ``"ess"``.
    ess_threshold : float
        With ``trigger="ess"``: resample when ESS < ``ess_threshold`` × particles, in (0, 1].
    rom_trimming : str
        ``"reject"`` (redraw up to ``rom_redraws`` times, then clamp), ``"clamp"``, ``"none"``.
    rom_space : str
        ``"attitude"`` (attitude-vector components) or ``"anatomical"`` (joint angles).
    rom_redraws : int
        Redraws of an out-of-range particle before it is clamped, >= 0.
    motion : str
        ``"random-walk"`` (the paper) or ``"constant-velocity"``.
    damping : float
        ``"constant-velocity"`` only: velocity kept per frame, in [0, 1).
    likelihood : str
        ``"gaussian"`` (the paper).
    covariance : bool
        Report the estimate's tangent covariance (costs one manifold difference per
        particle and frame).

    Diagnostics (every frame)
    -------------------------
    ess : float
        Effective sample size of the weights after weighting, in [1, particles].
    log_likelihood : float
        ``log Σ_i W_{t-1,i} g(y_t | θ_i)``: the frame's marginal likelihood increment
        (the log of the mean unnormalised weight after a resampled frame); 0 with no
        tracked point.
    resampled : bool
        Whether the particles were resampled at this frame.
    clamped : int
        Particles clamped onto the ranges of motion at this frame.
    """

    name: ClassVar[str] = "pf"
    # As published (512 particles, Table 1) the filter is degenerate on noiseless data:
    # Table 1's Σy is tight against the 19-D random walk, the ESS is 1-5 and the estimate
    # is close to one posterior draw. Along weakly observed directions (the elbow against
    # the shoulder's axial rotation: Table 1 gives the hand 150-180 mm SDs on two axes) it
    # wanders by the posterior's width. Measured on the conformance motion: 7-10 deg RMS
    # over 5 seeds (hips and knees 2-6 deg). 0.2 rad (11.5 deg) bounds that, no tighter.
    recovery_tolerance: ClassVar[float] = 0.2

    particles: int = 512
    resampling: str = "multinomial"
    trigger: str = "always"
    ess_threshold: float = 0.5
    rom_trimming: str = "reject"
    rom_space: str = "attitude"
    rom_redraws: int = 5
    motion: str = "random-walk"
    damping: float = 0.9
    likelihood: str = "gaussian"
    covariance: bool = True

    def check_params(self) -> None:
        if not _is_count(self.particles) or self.particles < 1:
            raise ValueError(f"particles must be a positive integer, got {self.particles!r}")
        if not 0.0 < self.ess_threshold <= 1.0:
            raise ValueError(f"ess_threshold must be in (0, 1], got {self.ess_threshold!r}")
        if not _is_count(self.rom_redraws) or self.rom_redraws < 0:
            raise ValueError(
                f"rom_redraws must be a non-negative integer, got {self.rom_redraws!r}"
            )
        if not 0.0 <= self.damping < 1.0:
            raise ValueError(f"damping must be in [0, 1), got {self.damping!r}")
        if self.rom_space not in ROM_SPACES:
            raise ValueError(
                f"rom_space: unknown space {self.rom_space!r}; valid: "
                + ", ".join(repr(s) for s in ROM_SPACES)
            )
        for param, registry, kind in (
            ("resampling", resampling.SCHEMES, "resampling scheme"),
            ("trigger", resampling.TRIGGERS, "resampling trigger"),
            ("rom_trimming", motion_models.TRIMMING, "range-of-motion trimming"),
            ("motion", motion_models.MOTION_MODELS, "motion model"),
            ("likelihood", LIKELIHOODS, "likelihood"),
        ):
            try:
                lookup(registry, kind, getattr(self, param))
            except UnknownNameError as e:
                raise ValueError(f"{param}: {e}") from None

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        self.noise_model_ = noise_model
        self.rng_ = rng
        self.motion_ = motion_models.get_motion_model(self.motion)
        self.motion_params_ = motion_models.MotionParams(damping=self.damping)
        self.trimming_ = motion_models.get_trimming(self.rom_trimming)
        self.rom_ = None if self.rom_trimming == "none" else motion_models.load_range_of_motion()
        self.scheme_ = resampling.get_scheme(self.resampling)
        self.trigger_ = resampling.get_trigger(self.trigger)
        self.log_likelihood_fn_ = LIKELIHOODS[self.likelihood](model, noise_model)
        self.state_ = self.motion_.initial(calibration.theta0, self.particles)
        self.log_weights_ = np.full(self.particles, -np.log(self.particles))

    def step(self, frame: Frame) -> Estimate:
        y = np.asarray(frame.observation, dtype=float).reshape(N_OBS)
        mask = np.repeat(np.asarray(frame.tracked, bool), 3) & np.isfinite(y)
        trimmed = motion_models.propagate_trimmed(
            self.state_,
            self.motion_,
            self.trimming_,
            self.rng_,
            self.noise_model_,
            self.motion_params_,
            self.rom_,
            self.rom_space,
            self.rom_redraws,
        )
        state = trimmed.state
        log_weights, increment = self.log_weights_, 0.0
        if mask.any():
            log_g = self.log_likelihood_fn_(state.thetas, y, mask)
            # A NaN density (a numerical accident) must not poison the whole cloud.
            log_g = np.where(np.isnan(log_g), -np.inf, log_g)
            unnormalised = self.log_weights_ + log_g
            total = logsumexp(unnormalised)
            if np.isfinite(total):
                log_weights, increment = unnormalised - total, float(total)
            else:  # every particle impossible: keep the prior weights, say so
                increment = -np.inf
        weights = np.exp(log_weights)
        weights /= weights.sum()
        ess = 1.0 / float(weights @ weights)
        mean = rotations.weighted_mean(state.thetas, weights)
        cov = rotations.tangent_covariance(state.thetas, mean, weights) if self.covariance else None
        resampled = bool(mask.any() and self.trigger_(weights, self.ess_threshold))
        if resampled:
            state = state.take(self.scheme_(weights, self.rng_))
            log_weights = np.full(self.particles, -np.log(self.particles))
        self.state_, self.log_weights_ = state, log_weights
        return Estimate(
            state=mean,
            covariance=cov,
            valid=True,
            partial=not bool(mask.all()),
            diagnostics={
                "ess": ess,
                "log_likelihood": increment,
                "resampled": resampled,
                "clamped": trimmed.clamped,
            },
        )
