"""The particle filter's flat facade: the hyperparameters the registry and TOML files see.

:class:`ParticleFilter` declares its hyperparameters (:mod:`jointbench.estimators.params`)
and, in ``reset``, builds the components by role (:mod:`jointbench.estimators.pf.smc`):
the stages and motion model, the range-of-motion trimming, the proposal (bootstrap or
fit mixture), the likelihood, the weighting (one pass or adaptive annealing), the
resampler, the smoother (an output stage) and the backend. The run state is one
:class:`~jointbench.estimators.pf.state.Cloud`.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal

import numpy as np

from jointbench.estimators import motion as motion_models
from jointbench.estimators import resampling
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.intervals import cloud_intervals
from jointbench.estimators.likelihoods import Partition, body_partitions
from jointbench.estimators.params import (
    AppliesAbove,
    AppliesWhen,
    Doc,
    Interval,
    check_params,
    documented,
)
from jointbench.estimators.pf.backend import CompiledBox, numba_backend, numpy_backend
from jointbench.estimators.pf.fused_joint import FusedJoint
from jointbench.estimators.pf.fused_stage import FusedStage
from jointbench.estimators.pf.likelihood import Pointwise, WholeBodyGaussian, build_likelihood
from jointbench.estimators.pf.proposals import (
    Bootstrap,
    Diffusion,
    FitMixture,
    RomTrimming,
    Stage,
)
from jointbench.estimators.pf.resampler import Resampler
from jointbench.estimators.pf.smc import Components, smc_step
from jointbench.estimators.pf.smoothing import FixedLagSmoother, NoSmoothing
from jointbench.estimators.pf.state import Cloud
from jointbench.estimators.pf.weighting import AdaptiveAnnealing, CompiledOnePass, OnePass
from jointbench.models.fitting import NumpyKinematics, Whitener
from jointbench.models.skeleton import N_DOF, N_OBS, N_POINTS, Skeleton


def _in_kernel_draws() -> bool:
    """Whether the compiled kernels can draw from a Generator inside
    (:func:`jointbench.models.kernels.draws.supported`, checked once)."""
    from jointbench.models.kernels import draws  # late: numba compiles on first use

    return draws.supported()


def _is_compiled_likelihood(log_likelihood: object) -> bool:
    """Whether ``log_likelihood`` is the compiled full-Σy Gaussian (its kernel fusable)."""
    from jointbench.models.kernels import likelihood  # late: numba compiles on first use

    return isinstance(log_likelihood, likelihood.Likelihood)


if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

_POSITIVE = Interval(0.0, None, closed="neither")
_NON_NEGATIVE = Interval(0.0, None)


@documented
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

    Variants (each off by default; see the Notes for the components they choose):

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
        own points. The point-wise likelihood (``"gaussian-blockdiag"``) factorises
        over the partitions, so the weights' product is the full likelihood with the
        point blocks of ``Σy``.
    Annealing (``anneal_layers > 1``)
        Deutscher, Blake & Reid (2000), "Articulated body motion capture by annealed
        particle filtering", CVPR, with the ESS-adaptive exponents of
        :func:`tempering_increment`: each stage's likelihood is applied in layers
        ``g^Δβ_1, g^Δβ_2, ...`` with ``Σ Δβ = 1``, each ``Δβ`` the largest keeping the ESS
        at ``anneal_ess`` × particles; between layers the particles are resampled and
        diffused by ``anneal_jitter`` × ``step_sd`` × ``sqrt(1 - β)`` on the stage's DOFs
        (clamped to the ranges), the layer diffusion of Deutscher et al. The last layer
        takes whatever exponent remains. One layer is the plain filter.
    Point-wise Gaussian (``likelihood="gaussian-blockdiag"``)
        Each tracked point's Gaussian under its 3×3 block of ``Σy``: the covariances
        between points are dropped, which is what partitioned sampling needs (the
        likelihood must factorise over the partitions). ``likelihood="gaussian"`` with
        ``sampling="partitioned"`` is read as this one, with a warning saying so (the
        shipped configs spell it that way); the full ``Σy`` is used only with joint
        sampling.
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
        filtered one, never modified; the smoothed estimates are new objects, handed
        out by :meth:`revisions` (:mod:`jointbench.estimators.pf.smoothing`), from which
        :func:`jointbench.estimators.base.run` assembles the trajectory. The covariance
        and diagnostics stay the filtered ones.

    {parameters}

    Notes
    -----
    Components, built by ``reset``, one per role:

    ``motion``, ``rom_trimming``
        :mod:`jointbench.estimators.motion` (restricted per stage with partitioned
        sampling) inside :class:`~jointbench.estimators.pf.proposals.RomTrimming`.
    proposal
        :class:`~jointbench.estimators.pf.proposals.Bootstrap`, or ``FitMixture`` when
        ``fit_fraction > 0``.
    likelihood
        :func:`~jointbench.estimators.pf.likelihood.build_likelihood`.
    weighting
        :class:`~jointbench.estimators.pf.weighting.OnePass`, or ``AdaptiveAnnealing``
        when ``anneal_layers > 1``, or ``CompiledOnePass`` (weighing and resampling each
        stage in one call) for compiled partitioned sampling resampling systematically
        at every stage.
    resampler
        :class:`~jointbench.estimators.pf.resampler.Resampler` (``resampling``,
        ``trigger``, ``ess_threshold``).
    smoother
        :mod:`jointbench.estimators.pf.smoothing` (``smoothing_lag``).
    backend
        :mod:`jointbench.estimators.pf.backend`: ``compiled=True`` the numba kernels,
        ``False`` plain numpy (nothing compiled is called).

    A hyperparameter that does not apply to the chosen components (``damping`` without
    the constant-velocity model, ``dof`` without the Student t, the annealing, fit and
    ESS-trigger settings without their variant, ``rom_space``/``rom_redraws`` without
    the trimming that reads them) raises ``ValueError`` when it differs from its
    default.

    Diagnostics, every frame (``Estimate.diagnostics``):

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

    Attributes
    ----------
    components_ : Components
        The run's components (after ``reset``).
    cloud_ : Cloud
        The particles, log-weights and ancestry after the last frame.

    References
    ----------
    De Rosario H., Belda-Lois J. M., Fos F., Medina E., Poveda-Puente R., Kroll M.
    (2014), "Correction of joint angles from Kinect for balance exercising and
    assessment", J. Appl. Biomech. 30(2). Gordon, Salmond & Smith (1993), IEE Proc. F
    140(2). Kitagawa (1996), JCGS 5(1). MacCormick & Isard (2000), ECCV. Deutscher,
    Blake & Reid (2000), CVPR.

    Examples
    --------
    >>> import numpy as np
    >>> from jointbench.estimators.base import Observations, run
    >>> from jointbench.estimators.noise import NoiseModel
    >>> from jointbench.models.calibration import Calibration
    >>> from jointbench.models.kinematics import forward_kinematics
    >>> from jointbench.models.skeleton import Skeleton
    >>> skeleton = Skeleton.default()
    >>> truth = np.zeros((5, 19))
    >>> points = forward_kinematics(skeleton, truth).reshape(5, 12, 3)
    >>> obs = Observations(np.arange(5) / 30, points, np.ones((5, 12), bool))
    >>> cal = Calibration(skeleton=skeleton, theta0=truth[0], body_R_sensor=np.eye(3))
    >>> pf = ParticleFilter(particles=64, compiled=False)
    >>> traj = run(pf, obs, cal, NoiseModel.paper(), np.random.default_rng(0))
    >>> traj.states.shape, bool(np.all(traj.diagnostics["ess"] >= 1))
    ((5, 19), True)
    >>> ParticleFilter(damping=0.5).check_params()  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: damping=0.5 does not apply with motion='random-walk' (only with motion ...
    """

    name: ClassVar[str] = "pf"
    # As published (512 particles, Table 1) the filter is degenerate on noiseless data:
    # Table 1's Σy is tight against the 19-D random walk, the ESS is 1-5 and the estimate
    # is close to one posterior draw. Along weakly observed directions (the elbow against
    # the shoulder's axial rotation: Table 1 gives the hand 150-180 mm SDs on two axes) it
    # wanders by the posterior's width. Measured on the conformance motion: 7-10 deg RMS
    # over 5 seeds (hips and knees 2-6 deg). 0.2 rad (11.5 deg) bounds that, no tighter.
    recovery_tolerance: ClassVar[float] = 0.2

    particles: Annotated[
        int, Interval(1, None, integer=True), Doc("Number of particles (the paper: 512).")
    ] = 512
    resampling: Annotated[
        Literal["multinomial", "systematic", "stratified", "residual"],
        Doc("Resampling scheme (:mod:`jointbench.estimators.resampling`); the paper: multinomial."),
    ] = "multinomial"
    trigger: Annotated[
        Literal["always", "ess"],
        Doc("When to resample: every frame (the paper) or when the ESS is low."),
    ] = "always"
    ess_threshold: Annotated[
        float,
        Interval(0.0, 1.0, closed="right"),
        AppliesWhen("trigger", ("ess",)),
        Doc("Resample when ESS < ``ess_threshold`` × particles."),
    ] = 0.5
    rom_trimming: Annotated[
        Literal["reject", "clamp", "none"],
        Doc("Range-of-motion trimming: redraw then clamp, clamp, or none."),
    ] = "reject"
    rom_space: Annotated[
        Literal["attitude", "anatomical"],
        AppliesWhen("rom_trimming", ("reject", "clamp")),
        Doc("Where the ranges are checked: attitude-vector components or joint angles."),
    ] = "attitude"
    rom_redraws: Annotated[
        int,
        Interval(0, None, integer=True),
        AppliesWhen("rom_trimming", ("reject",)),
        Doc("Redraws of an out-of-range particle before it is clamped."),
    ] = 5
    motion: Annotated[
        Literal["random-walk", "constant-velocity"],
        Doc("Motion model (:mod:`jointbench.estimators.motion`); the paper's random walk."),
    ] = "random-walk"
    damping: Annotated[
        float,
        Interval(0.0, 1.0, closed="left"),
        AppliesWhen("motion", ("constant-velocity",)),
        Doc("Velocity kept per frame by the constant-velocity model."),
    ] = 0.9
    likelihood: Annotated[
        Literal["gaussian", "gaussian-blockdiag", "student-t"],
        Doc(
            "Observation likelihood (:mod:`jointbench.estimators.pf.likelihood`): the full-Σy\n"
            "Gaussian, the point-wise Gaussian on Σy's 3×3 blocks, or a point-wise Student t."
        ),
    ] = "gaussian"
    covariance: Annotated[
        bool, Doc("Report the estimate's tangent covariance, rad² (one difference per particle).")
    ] = True
    dof: Annotated[
        float,
        _POSITIVE,
        AppliesWhen("likelihood", ("student-t",)),
        Doc("Student t degrees of freedom."),
    ] = 4.0
    step_scale: Annotated[float, _POSITIVE, Doc("Factor on the noise model's step SDs.")] = 1.0
    obs_scale: Annotated[float, _POSITIVE, Doc("Factor on the noise model's observation SDs.")] = (
        1.0
    )
    sampling: Annotated[
        Literal["joint", "partitioned"],
        Doc("All DOFs at once (the paper) or trunk then each limb (MacCormick & Isard 2000)."),
    ] = "joint"
    anneal_layers: Annotated[
        int,
        Interval(1, None, integer=True),
        Doc("Most likelihood layers per stage (1: no annealing)."),
    ] = 1
    anneal_ess: Annotated[
        float,
        Interval(0.0, 1.0, closed="neither"),
        AppliesAbove("anneal_layers", 1),
        Doc("Target ESS of each layer as a fraction of the particles."),
    ] = 0.5
    anneal_jitter: Annotated[
        float,
        _NON_NEGATIVE,
        AppliesAbove("anneal_layers", 1),
        Doc("Layer diffusion as a multiple of the step SDs."),
    ] = 0.5
    fit_fraction: Annotated[
        float,
        Interval(0.0, 1.0, closed="left"),
        Doc("Fraction of the particles drawn around the frame's fit (0: bootstrap only)."),
    ] = 0.0
    fit_source: Annotated[
        Literal["dls", "geometric"],
        AppliesAbove("fit_fraction", 0.0),
        Doc("What is fitted: damped least squares or the geometric posture."),
    ] = "dls"
    fit_spread: Annotated[
        float,
        _NON_NEGATIVE,
        AppliesAbove("fit_fraction", 0.0),
        Doc("SD of the draws around the fit as a multiple of the step SDs."),
    ] = 1.0
    fit_iterations: Annotated[
        int,
        Interval(1, None, integer=True),
        AppliesAbove("fit_fraction", 0.0),
        # Not refused with fit_source="geometric": a study sweeps fit_source with the
        # dls iterations fixed (configs/studies/ui-prmd-pf.toml), and that must load.
        Doc('Levenberg–Marquardt iterations of the ``"dls"`` fit per frame (read by it only).'),
    ] = 10
    smoothing_lag: Annotated[
        int,
        Interval(0, None, integer=True),
        Doc("Frames of fixed-lag smoothing (0: the filter)."),
    ] = 0
    compiled: Annotated[
        bool,
        Doc(
            "The backend: the numba kernels of :mod:`jointbench.models.kernels` (True) or\n"
            "plain numpy (False, nothing compiled called); the same math to rounding."
        ),
    ] = True

    @property
    def is_online(self) -> bool:
        """Fixed-lag smoothing (``smoothing_lag > 0``) revises the last frames: offline."""
        return type(self).online and self.smoothing_lag == 0

    def check_params(self) -> None:
        """Raise ``ValueError`` naming the first hyperparameter out of its declaration.

        Warns (``UserWarning``) when ``likelihood="gaussian"`` is read as the point-wise
        ``"gaussian-blockdiag"`` under partitioned sampling.
        """
        check_params(self)
        if self.likelihood != self.resolved_likelihood():
            warnings.warn(
                'likelihood="gaussian" with sampling="partitioned" uses the point-wise '
                "Gaussian on Σy's 3×3 blocks (covariances between points dropped); say "
                'likelihood="gaussian-blockdiag" to choose it explicitly',
                UserWarning,
                stacklevel=2,
            )

    def resolved_likelihood(self) -> str:
        """The likelihood component's name: ``"gaussian"`` under partitioned sampling is
        the point-wise ``"gaussian-blockdiag"`` (the full Σy does not factorise)."""
        if self.likelihood == "gaussian" and self.sampling == "partitioned":
            return "gaussian-blockdiag"
        return self.likelihood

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
        backend = numba_backend() if self.compiled else numpy_backend()
        motion = motion_models.get_motion_model(self.motion)
        motion_params = motion_models.MotionParams(damping=self.damping, compiled=self.compiled)
        rom = None if self.rom_trimming == "none" else motion_models.load_range_of_motion()
        if rom is not None:  # the compiled backend checks either space compiled
            rom = backend.attitude_box(rom)
        trimming = RomTrimming(
            motion_models.get_trimming(self.rom_trimming),
            rom,
            self.rom_space,
            self.rom_redraws,
            # a stage's walk, check and redraws in one compiled call, drawing inside
            fused_walk=(
                self.compiled
                and self.motion == "random-walk"
                and self.rom_trimming == "reject"
                and _in_kernel_draws()
            ),
        )
        if self.sampling == "joint":
            everything = Partition("body", np.arange(N_DOF), np.arange(N_POINTS))
            stages: tuple[Stage, ...] = (Stage(everything, motion),)
        else:
            stages = tuple(
                Stage(p, motion_models.restricted(motion, p.dofs)) for p in body_partitions()
            )
        if self.fit_fraction > 0:
            proposal: Bootstrap = FitMixture(
                trimming,
                noise_model,
                motion_params,
                fraction=self.fit_fraction,
                source=self.fit_source,
                spread=self.fit_spread,
                iterations=self.fit_iterations,
                skeleton=model,
                backend=backend,
                kinematics=NumpyKinematics(model),
                whitener=Whitener(noise_model.obs_cov),
            )
        else:
            proposal = Bootstrap(trimming, noise_model, motion_params)
        # The numba backend resamples systematically by the compiled kernel (same indices).
        scheme = (
            resampling.compiled_systematic
            if self.compiled and self.resampling == "systematic"
            else resampling.get_scheme(self.resampling)
        )
        resampler = Resampler(scheme, resampling.get_trigger(self.trigger), self.ess_threshold)
        # Partitioned sampling resampling systematically after every stage: each stage's
        # weighing and resampling in one compiled call (issue 16; equal to rounding, so
        # these configs' streams are not the numpy path's: see CompiledOnePass).
        fused = (
            self.compiled
            and self.sampling != "joint"
            and self.resampling == "systematic"
            and self.trigger == "always"
            and self.anneal_layers <= 1
        )
        # The paper's filter keeps its four diagnostics; the variants report more.
        report_stages = self.sampling != "joint" or self.anneal_layers > 1 or self.fit_fraction > 0
        if self.anneal_layers > 1:
            weighting: OnePass | CompiledOnePass | AdaptiveAnnealing = AdaptiveAnnealing(
                self.anneal_layers,
                self.anneal_ess,
                self.anneal_jitter,
                resampler,
                Diffusion(trimming, backend, noise_model),
            )
        elif fused:
            weighting = CompiledOnePass()
        else:
            weighting = OnePass(track_ess=report_stages)
        smoother = (
            FixedLagSmoother(self.smoothing_lag, backend.weighted_mean)
            if self.smoothing_lag > 0
            else NoSmoothing()
        )
        likelihood = build_likelihood(
            self.resolved_likelihood(), model, noise_model, backend, self.dof
        )
        # Each partitioned stage in one compiled call (issue 16; the same numbers): the
        # compiled walk and its rejection in anatomical angles, the point-wise likelihood
        # and the compiled weighing with systematic resampling after every stage.
        fused_stage = None
        if fused and trimming.fused_walk and self.rom_space == "anatomical":
            if isinstance(likelihood, Pointwise):
                fused_stage = FusedStage(proposal, likelihood)
        # The paper's filter's walk, redraws and full-Σy weighing in one call of its kernels
        # (issue 16, round 4; the same numbers).
        fused_joint = None
        if (
            self.sampling == "joint"
            and isinstance(weighting, OnePass)
            and trimming.fused_walk
            and self.rom_space == "attitude"
            and isinstance(trimming.rom, CompiledBox)
            and type(proposal) is Bootstrap
            and isinstance(likelihood, WholeBodyGaussian)
            and _is_compiled_likelihood(likelihood.log_likelihood)
        ):
            fused_joint = FusedJoint(proposal, likelihood.log_likelihood, weighting)
        self.components_ = Components(
            stages=stages,
            proposal=proposal,
            likelihood=likelihood,
            weighting=weighting,
            resampler=resampler,
            smoother=smoother,
            backend=backend,
            covariance=self.covariance,
            fused_stages=fused,
            fused_stage=fused_stage,
            fused_joint=fused_joint,
            report_stages=report_stages,
        )
        self.rng_ = rng
        self.frame_ = 0
        self.last_estimate_ = np.array(calibration.theta0, dtype=float)
        self.cloud_ = Cloud.uniform(motion.initial(calibration.theta0, self.particles))

    def step(self, frame: Frame) -> Estimate:
        y = np.asarray(frame.observation, dtype=float).reshape(N_OBS)
        mask = np.repeat(np.asarray(frame.tracked, bool), 3) & np.isfinite(y)
        result = smc_step(
            self.components_, self.cloud_, self.frame_, y, mask, self.last_estimate_, self.rng_
        )
        self.cloud_ = result.cloud
        self.last_estimate_ = result.mean
        # --- interval hook (issue 15): weighted quantiles of the particles' angles.
        imap = self.interval_map_
        intervals = (
            None
            if imap is None
            else cloud_intervals(result.weighted.particles.thetas, result.weighted.weights(), imap)
        )
        # --- end interval hook
        estimate = Estimate(
            state=np.array(result.mean, dtype=float),
            covariance=result.covariance,
            valid=True,
            partial=not bool(mask.all()),
            diagnostics=result.diagnostics,
            intervals=intervals,
            interval_joints=() if imap is None else imap.joints,
        )
        self.components_.smoother.emitted(self.frame_, estimate)
        self.frame_ += 1
        return estimate

    def revisions(self) -> Mapping[int, Estimate]:
        """The fixed-lag smoothed estimates (new objects) by frame index; empty at lag 0."""
        return self.components_.smoother.revisions()
