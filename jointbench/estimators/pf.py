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

from jointbench.estimators import motion as motion_models
from jointbench.estimators import resampling
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.likelihoods import Partition, PointLikelihood, body_partitions
from jointbench.estimators.resampling import UnknownNameError, lookup
from jointbench.models import fast, limits, rotations
from jointbench.models.fitting import NumpyKinematics, Whitener, fit_pose, geometric_pose
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import N_DOF, N_OBS, N_POINTS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

LogLikelihood = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Where the ranges of motion can be checked (``models/limits.py``).
ROM_SPACES = limits.SPACES


def _logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` of a 1-D array, safe for -inf entries.

    Equal to ``scipy.special.logsumexp`` on 1-D input; ten times cheaper per call, and
    the filter calls it several times per frame.
    """
    top = float(np.max(a))
    if not np.isfinite(top):
        return top
    return top + float(np.log(np.sum(np.exp(a - top))))


class _CompiledBox:
    """A range of motion whose attitude-space ``within`` runs compiled (same answers)."""

    def __init__(self, rom: limits.RangeOfMotion) -> None:
        self.rom = rom

    def within(self, thetas: np.ndarray, space: str) -> np.ndarray:
        if space != "attitude":
            return self.rom.within(thetas, space)
        return fast.within_box(np.ascontiguousarray(thetas), self.rom.lower, self.rom.upper)

    def clamp(self, thetas: np.ndarray, space: str) -> np.ndarray:
        return self.rom.clamp(thetas, space)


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


def student_t_likelihood(
    skeleton: Skeleton, noise_model: NoiseModel, dof: float = 4.0
) -> LogLikelihood:
    """Robust likelihood: a 3-variate Student t per tracked point, on ``Σy``'s point blocks.

    Lange, Little & Taylor (1989); see :mod:`jointbench.estimators.likelihoods`.
    """
    return PointLikelihood(skeleton, noise_model.obs_cov, "student-t", dof)


#: Likelihood factories by name: ``factory(skeleton, noise_model) -> log_likelihood``.
LIKELIHOODS: dict[str, Callable[[Skeleton, NoiseModel], LogLikelihood]] = {
    "gaussian": gaussian_likelihood,
    "student-t": student_t_likelihood,
}


def _is_count(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


#: How the particles are proposed and weighed within a frame.
SAMPLINGS = ("joint", "partitioned")
#: What the fit-informed proposal fits each frame.
FIT_SOURCES = ("dls", "geometric")


def _is_count(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _ess(log_weights: np.ndarray) -> float:
    """Effective sample size ``1 / Σ w²`` of normalised log-weights."""
    top = np.max(log_weights)
    if not np.isfinite(top):
        return 1.0
    w = np.exp(log_weights - top)
    total = w.sum()
    return float(total * total / (w @ w))


def tempering_increment(
    log_weights: np.ndarray, log_g: np.ndarray, remaining: float, target_ess: float
) -> float:
    """The largest exponent step ``Δβ <= remaining`` whose weights keep ESS >= target.

    Adaptive tempering (Jasra, Stephens, Doucet & Tsagaris 2011, "Inference for Lévy-
    driven stochastic volatility models via adaptive sequential Monte Carlo", Scand. J.
    Stat. 38: the ESS-bisection rule): the weights ``w ∝ W g^Δβ`` are found by bisection
    on ``Δβ`` so that their ESS is ``target_ess`` (a count); the full ``remaining`` is
    taken when even it keeps the ESS above the target.

    Parameters
    ----------
    log_weights : array, shape (N,)
        Current normalised log-weights.
    log_g : array, shape (N,)
        Log-likelihood of each particle (``-inf`` allowed).
    remaining : float
        ``1 - β`` so far, in (0, 1].
    target_ess : float
        In particles, in [1, N].

    Returns
    -------
    float
        In (0, remaining].
    """
    if _ess(log_weights + remaining * log_g) >= target_ess:
        return remaining
    lo, hi = 0.0, remaining
    for _ in range(30):  # 2^-30 of the exponent: far below any effect on the weights
        mid = 0.5 * (lo + hi)
        if _ess(log_weights + mid * log_g) >= target_ess:
            lo = mid
        else:
            hi = mid
    return max(lo, 1e-6 * remaining)


@dataclass(frozen=True)
class _Stage:
    """One weighting stage of a frame: its partition and the motion restricted to it."""

    partition: Partition
    motion: motion_models.MotionModel


@dataclass(kw_only=True)
class ParticleFilter(Estimator):
    """Particle filter on the 19-DOF joint attitudes (De Rosario et al. 2014), with variants.

    Algorithm (per frame t; Gordon, Salmond & Smith 1993; Cappé, Godsill & Moulines
    2007). Particles start at ``calibration.theta0`` with equal weights. With the default
    hyperparameters this is the paper's bootstrap filter, draw for draw:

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

    Variants (each off by default)
    ------------------------------
    Trained noise, scaled (``step_scale``, ``obs_scale``)
        The noise model given to ``reset`` (e.g. one trained by
        :mod:`jointbench.evaluation.training.noise_model`, the paper's "Model training")
        with its step SDs and observation SDs multiplied by these factors.
    Partitioned sampling (``sampling="partitioned"``)
        MacCormick & Isard (2000), "Partitioned sampling, articulated objects, and
        interface-quality hand tracking", ECCV; hierarchical as Deutscher & Reid (2005),
        IJCV 61(2). Steps 1-2 run once per partition of
        :func:`jointbench.estimators.likelihoods.body_partitions`: the trunk's DOFs are
        propagated and weighed by the trunk's points, then (after resampling by the
        trigger: the "weighted resampling" between partitions) each limb's DOFs by its
        own points. The point-wise likelihood factorises over the partitions, so the
        weights' product is the full likelihood (with the point blocks of ``Σy``).
    Annealing (``anneal_layers > 1``)
        Deutscher, Blake & Reid (2000), "Articulated body motion capture by annealed
        particle filtering", CVPR, with the ESS-adaptive exponents of
        :func:`tempering_increment`: each stage's likelihood is applied in layers
        ``g^Δβ_1, g^Δβ_2, ...`` with ``Σ Δβ = 1``, each ``Δβ`` the largest keeping the ESS
        at ``anneal_ess`` × particles; between layers the particles are resampled and
        diffused by ``anneal_jitter`` × ``step_sd`` × ``sqrt(1 - β)`` on the stage's DOFs
        (clamped to the ranges), the layer diffusion of Deutscher et al. The last layer
        takes whatever exponent remains. One layer is the plain filter.
    Robust likelihood (``likelihood="student-t"``, ``dof``)
        A 3-variate Student t per tracked point on the whitened residuals (Lange, Little
        & Taylor 1989; :mod:`jointbench.estimators.likelihoods`).
    Fit-informed proposal (``fit_fraction > 0``)
        Each frame, the posture is fitted to the frame (``fit_source="dls"``:
        :func:`jointbench.models.fitting.fit_pose`, damped least squares warm-started at
        the previous estimate, ``fit_iterations`` steps, projected on the ranges;
        ``"geometric"``: :func:`jointbench.models.fitting.geometric_pose`), and a random
        ``fit_fraction`` of the propagated particles is replaced, on each stage's DOFs,
        by draws ``fit ⊕ N(0, (fit_spread · step_sd)²)``. They are weighed by the
        likelihood alone, as the rest: the mixture proposal of sensor-resetting
        localisation (Lenser & Veloso 2000, IROS; Thrun, Fox, Burgard & Dellaert 2001,
        "Robust Monte Carlo localization for mobile robots", AI 128, "Mixture-MCL"),
        which is not an exact importance sampler (the prior's density of the injected
        particles is not divided out) but keeps particles where the data are when the
        motion model lags behind.
    Fixed-lag smoothing (``smoothing_lag > 0``; offline)
        Kitagawa (1996), "Monte Carlo filter and smoother for non-Gaussian nonlinear
        state space models", JCGS 5(1), section 4.1: each particle carries its ancestry
        of the last ``smoothing_lag`` frames (re-indexed at every resampling), and the
        estimate of frame ``s`` is the weighted mean at frame ``t`` of the particles'
        ancestors at ``s``, for ``t`` up to ``s + smoothing_lag``. This makes the
        estimator offline: the :class:`Estimate` returned for frame ``s`` is the
        filtered one and its ``state`` array is *revised in place* as the next
        ``smoothing_lag`` frames arrive (so :func:`jointbench.estimators.base.run`'s
        trajectory holds the smoothed states; a live consumer must read it late or
        copy it at once for the filtered value). The covariance and diagnostics stay
        the filtered ones.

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
        ``"gaussian"`` (the paper; full ``Σy`` with ``sampling="joint"``, its point
        blocks with ``"partitioned"``) or ``"student-t"``.
    dof : float
        ``"student-t"`` only: degrees of freedom, > 0.
    covariance : bool
        Report the estimate's tangent covariance (costs one manifold difference per
        particle and frame).
    step_scale, obs_scale : float
        Factors on the noise model's step SDs and observation SDs, > 0 (1: as given).
    sampling : str
        ``"joint"`` (the paper) or ``"partitioned"``.
    anneal_layers : int
        Most likelihood layers per stage, >= 1 (1: no annealing).
    anneal_ess : float
        Target ESS of each layer as a fraction of the particles, in (0, 1).
    anneal_jitter : float
        Layer diffusion as a multiple of the step SDs, >= 0.
    fit_fraction : float
        Fraction of the particles drawn around the frame's fit, in [0, 1).
    fit_source : str
        ``"dls"`` or ``"geometric"``.
    fit_spread : float
        SD of the draws around the fit as a multiple of the step SDs, >= 0.
    fit_iterations : int
        Levenberg–Marquardt iterations of the ``"dls"`` fit per frame, >= 1.
    smoothing_lag : int
        Frames of fixed-lag smoothing, >= 0 (0: the filter).
    compiled : bool
        Use the compiled kernels of :mod:`jointbench.models.fast` (default): the random
        walk, the attitude-space range-of-motion check, the forward kinematics fused with
        the Gaussian likelihood, the manifold steps, the mean and the covariance. They
        equal the numpy references to rounding (tests/test_fast_kernels.py); False runs
        the numpy reference path.

    Diagnostics (every frame)
    -------------------------
    ess : float
        Effective sample size of the weights after weighting, in [1, particles].
    ess_min, layers, fit_injected
        Reported only with partitioned sampling, annealing or the fit proposal on (the
        paper's filter keeps its four keys).
    ess_min : float
        Smallest ESS after any stage or layer of this frame (equals ``ess`` for the
        plain filter).
    log_likelihood : float
        ``log Σ_i W_{t-1,i} g(y_t | θ_i)``: the frame's marginal likelihood increment
        (the log of the mean unnormalised weight after a resampled frame); 0 with no
        tracked point. With stages or layers, the sum of their increments.
    layers : int
        Likelihood layers applied this frame, over all stages (1 for the plain filter).
    resampled : bool
        Whether the particles were resampled at this frame (after any stage or layer).
    clamped : int
        Particles clamped onto the ranges of motion at this frame.
    fit_injected : int
        Particles drawn around the frame's fit (per stage).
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
    dof: float = 4.0
    step_scale: float = 1.0
    obs_scale: float = 1.0
    sampling: str = "joint"
    anneal_layers: int = 1
    anneal_ess: float = 0.5
    anneal_jitter: float = 0.5
    fit_fraction: float = 0.0
    fit_source: str = "dls"
    fit_spread: float = 1.0
    fit_iterations: int = 10
    smoothing_lag: int = 0
    compiled: bool = True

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
        for param, valid in (("sampling", SAMPLINGS), ("fit_source", FIT_SOURCES)):
            if getattr(self, param) not in valid:
                raise ValueError(
                    f"{param}: unknown value {getattr(self, param)!r}; valid: "
                    + ", ".join(repr(s) for s in valid)
                )
        positive = ("dof", "step_scale", "obs_scale")
        for param in positive:
            value = getattr(self, param)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"{param} must be a finite number > 0, got {value!r}")
        for param in ("anneal_jitter", "fit_spread"):
            value = getattr(self, param)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{param} must be a finite number >= 0, got {value!r}")
        if not 0.0 < self.anneal_ess < 1.0:
            raise ValueError(f"anneal_ess must be in (0, 1), got {self.anneal_ess!r}")
        if not 0.0 <= self.fit_fraction < 1.0:
            raise ValueError(f"fit_fraction must be in [0, 1), got {self.fit_fraction!r}")
        for param, low in (("anneal_layers", 1), ("fit_iterations", 1), ("smoothing_lag", 0)):
            value = getattr(self, param)
            if not _is_count(value) or value < low:
                raise ValueError(f"{param} must be an integer >= {low}, got {value!r}")

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        if self.step_scale != 1.0 or self.obs_scale != 1.0:
            noise_model = noise_model.scaled(self.step_scale, self.obs_scale)
        self.noise_model_ = noise_model
        self.rng_ = rng
        self.skeleton_ = model
        self.motion_ = motion_models.get_motion_model(self.motion)
        self.motion_params_ = motion_models.MotionParams(
            damping=self.damping, compiled=self.compiled
        )
        self.trimming_ = motion_models.get_trimming(self.rom_trimming)
        self.rom_ = None if self.rom_trimming == "none" else motion_models.load_range_of_motion()
        self.scheme_ = resampling.get_scheme(self.resampling)
        self.trigger_ = resampling.get_trigger(self.trigger)
        if self.sampling == "joint":
            everything = Partition("body", np.arange(N_DOF), np.arange(N_POINTS))
            self.stages_ = (_Stage(everything, self.motion_),)
        else:
            self.stages_ = tuple(
                _Stage(p, motion_models.restricted(self.motion_, p.dofs)) for p in body_partitions()
            )
        if self.compiled and self.rom_ is not None and self.rom_space == "attitude":
            self.rom_ = _CompiledBox(self.rom_)
        if self.likelihood == "gaussian" and self.sampling == "joint":
            if self.compiled:  # FK fused with the whitened residual, no (N, 36) temporaries
                self.log_likelihood_fn_ = fast.Likelihood(model, noise_model.obs_cov)
            else:
                self.log_likelihood_fn_ = LIKELIHOODS[self.likelihood](model, noise_model)
            self.point_likelihood_ = None
        else:
            density = "gaussian" if self.likelihood == "gaussian" else "student-t"
            self.point_likelihood_ = PointLikelihood(model, noise_model.obs_cov, density, self.dof)
            self.log_likelihood_fn_ = self.point_likelihood_
        if self.fit_fraction > 0:
            self.fit_kinematics_ = NumpyKinematics(model)
            self.fit_whitener_ = Whitener(noise_model.obs_cov)
        self.last_estimate_ = np.array(calibration.theta0, dtype=float)
        self.state_ = self.motion_.initial(calibration.theta0, self.particles)
        self.log_weights_ = np.full(self.particles, -np.log(self.particles))
        self.history_: list[np.ndarray] = []  # ancestors' postures, oldest first
        self.pending_: list[Estimate] = []  # their estimates, revised in place

    def _reports_stages(self) -> bool:
        """Whether the stage diagnostics are reported (the paper's filter has one stage)."""
        return self.sampling != "joint" or self.anneal_layers > 1 or self.fit_fraction > 0

    # --- pieces of a step ------------------------------------------------------------

    def _stage_log_g(
        self, stage: _Stage, thetas: np.ndarray, y: np.ndarray, mask: np.ndarray
    ) -> np.ndarray:
        if self.point_likelihood_ is None or len(self.stages_) == 1:
            log_g = self.log_likelihood_fn_(thetas, y, mask)
        else:
            terms = self.point_likelihood_.point_terms(thetas, y, mask)
            log_g = terms[:, stage.partition.points].sum(axis=1)
        # A NaN density (a numerical accident) must not poison the whole cloud.
        return np.where(np.isnan(log_g), -np.inf, log_g)

    def _resample(self, state: motion_models.ParticleState, log_weights: np.ndarray):
        weights = np.exp(log_weights - _logsumexp(log_weights))
        index = self.scheme_(weights / weights.sum(), self.rng_)
        self.history_ = [h[index] for h in self.history_]
        return state.take(index), np.full(self.particles, -np.log(self.particles))

    def _integrate(self, thetas: np.ndarray, deltas: np.ndarray) -> np.ndarray:
        kernels = fast if self.compiled else rotations
        return kernels.integrate(thetas, deltas)

    def _clamp(self, thetas: np.ndarray) -> np.ndarray:
        if self.rom_ is None:
            return thetas
        out = ~self.rom_.within(thetas, self.rom_space)
        if out.any():
            thetas = thetas.copy()
            thetas[out] = self.rom_.clamp(thetas[out], self.rom_space)
        return thetas

    def _jitter(self, state, dofs: np.ndarray, scale: float):
        delta = np.zeros((len(state), N_DOF))
        sd = scale * self.noise_model_.step_sd[dofs]
        delta[:, dofs] = self.rng_.standard_normal((len(state), len(dofs))) * sd
        thetas = self._clamp(self._integrate(state.thetas, delta))
        return motion_models.ParticleState(thetas, state.velocities)

    def _weigh(self, stage: _Stage, state, log_weights: np.ndarray, y, mask):
        """Apply the stage's likelihood, in annealing layers; see the class docstring."""
        log_g = self._stage_log_g(stage, state.thetas, y, mask)
        beta, layers, increment, ess_min, resampled = 0.0, 0, 0.0, np.inf, False
        while True:
            layers += 1
            remaining = 1.0 - beta
            if layers >= self.anneal_layers:
                step = remaining
            else:
                target = self.anneal_ess * self.particles
                step = tempering_increment(log_weights, log_g, remaining, target)
            unnormalised = log_weights + step * log_g
            total = _logsumexp(unnormalised)
            if not np.isfinite(total):  # every particle impossible: keep the prior weights
                return state, log_weights, -np.inf, layers, ess_min, resampled
            log_weights, increment, beta = (
                unnormalised - total,
                increment + float(total),
                beta + step,
            )
            ess_min = min(ess_min, _ess(log_weights))
            if layers >= self.anneal_layers or beta >= 1.0 - 1e-12:
                return state, log_weights, increment, layers, ess_min, resampled
            state, log_weights = self._resample(state, log_weights)
            resampled = True
            state = self._jitter(
                state, stage.partition.dofs, self.anneal_jitter * np.sqrt(1 - beta)
            )
            log_g = self._stage_log_g(stage, state.thetas, y, mask)

    def _frame_fit(self, frame: Frame, y: np.ndarray, mask: np.ndarray) -> np.ndarray:
        start = self.last_estimate_
        if self.fit_source == "geometric":
            tracked = mask.reshape(N_POINTS, 3).all(axis=1)
            pose = geometric_pose(self.skeleton_, y.reshape(N_POINTS, 3), tracked).state
            return np.where(np.isfinite(pose), pose, start)
        project = None
        if self.rom_ is not None:
            rom, space = self.rom_, self.rom_space
            project = lambda theta: rom.clamp(theta[None], space)[0]  # noqa: E731
        return fit_pose(
            self.fit_kinematics_,
            y,
            mask,
            start,
            self.fit_whitener_,
            max_iterations=self.fit_iterations,
            project=project,
        ).state

    def _inject(self, stage: _Stage, before, state, fit: np.ndarray):
        n_fit = int(round(self.fit_fraction * self.particles))
        if n_fit == 0:
            return state, 0
        index = self.rng_.choice(self.particles, n_fit, replace=False)
        dofs = stage.partition.dofs
        delta = np.zeros((n_fit, N_DOF))
        sd = self.fit_spread * self.noise_model_.step_sd[dofs]
        delta[:, dofs] = self.rng_.standard_normal((n_fit, len(dofs))) * sd
        drawn = self._integrate(np.tile(fit, (n_fit, 1)), delta)
        thetas = state.thetas[index].copy()
        thetas[:, dofs] = drawn[:, dofs]
        thetas = self._clamp(thetas)
        moved = stage.motion.moved_to(before.take(index), state.take(index), thetas)
        return state.put(index, moved), n_fit

    # --- the step ----------------------------------------------------------------------

    def step(self, frame: Frame) -> Estimate:
        y = np.asarray(frame.observation, dtype=float).reshape(N_OBS)
        mask = np.repeat(np.asarray(frame.tracked, bool), 3) & np.isfinite(y)
        observed = bool(mask.any())
        fit = self._frame_fit(frame, y, mask) if self.fit_fraction > 0 and observed else None
        state, log_weights = self.state_, self.log_weights_
        increment, clamped, layers, injected = 0.0, 0, 0, 0
        ess_min, resampled = np.inf, False
        for k, stage in enumerate(self.stages_):
            before = state
            trimmed = motion_models.propagate_trimmed(
                state,
                stage.motion,
                self.trimming_,
                self.rng_,
                self.noise_model_,
                self.motion_params_,
                self.rom_,
                self.rom_space,
                self.rom_redraws,
            )
            state, clamped = trimmed.state, clamped + trimmed.clamped
            if fit is not None:
                state, n_fit = self._inject(stage, before, state, fit)
                injected += n_fit
            if not observed:
                continue
            state, log_weights, inc, n_layers, stage_ess, stage_resampled = self._weigh(
                stage, state, log_weights, y, mask
            )
            increment += inc
            layers += n_layers
            ess_min = min(ess_min, stage_ess)
            resampled |= stage_resampled
            last = k == len(self.stages_) - 1
            if not last:
                weights = np.exp(log_weights)
                if self.trigger_(weights / weights.sum(), self.ess_threshold):
                    state, log_weights = self._resample(state, log_weights)
                    resampled = True
        weights = np.exp(log_weights)
        weights /= weights.sum()
        ess = 1.0 / float(weights @ weights)
        kernels = fast if self.compiled else rotations
        mean = kernels.weighted_mean(state.thetas, weights)
        cov = kernels.tangent_covariance(state.thetas, mean, weights) if self.covariance else None
        for past, estimate in zip(self.history_, self.pending_, strict=True):
            estimate.state[:] = fast.weighted_mean(past, weights)
        if observed and self.trigger_(weights, self.ess_threshold):
            state, log_weights = self._resample(state, log_weights)
            resampled = True
        self.state_, self.log_weights_ = state, log_weights
        self.last_estimate_ = mean
        diagnostics = {
            "ess": ess,
            "log_likelihood": increment,
            "resampled": resampled,
            "clamped": clamped,
        }
        if self._reports_stages():
            diagnostics["ess_min"] = ess if not np.isfinite(ess_min) else min(ess_min, ess)
            diagnostics["layers"] = layers
            diagnostics["fit_injected"] = injected
        estimate = Estimate(
            state=np.array(mean, dtype=float),
            covariance=cov,
            valid=True,
            partial=not bool(mask.all()),
            diagnostics=diagnostics,
        )
        if self.smoothing_lag > 0:
            self.history_.append(state.thetas.copy())
            self.pending_.append(estimate)
            if len(self.history_) > self.smoothing_lag:
                self.history_.pop(0)
                self.pending_.pop(0)
        return estimate
