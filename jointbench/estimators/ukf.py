"""Unscented Kalman filter on the joint-attitude manifold, on filterpy's implementation.

Two layers, kept apart (as in cuthbert and dynamax):

* the **model** (:class:`StateSpaceModel`): batched transition and observation
  functions, ``Q`` and ``R``, the state's ``add``/``residual``/``mean`` and a
  projection onto the constraints. :func:`kinematic_model` builds the jointbench one
  (random walk, forward kinematics, rotation arithmetic, ranges of motion);
  :func:`linear_model` a linear-Gaussian toy, on which the UKF is exact (the oracle test
  compares it with a hand-written Kalman filter).
* the **inference core** (:func:`make_filter`, :func:`filter_step`): filterpy's
  ``UnscentedKalmanFilter`` with Van der Merwe's scaled sigma points, fed through its
  hooks (``state_add``, ``residual_x``, ``x_mean_fn``, ``z_mean_fn``, ``UT``, ``hx``,
  ``R``). Subclasses only batch what filterpy loops over per sigma point (generating
  the points, the transition, the cross covariance); the predict and update equations
  are filterpy's own.

Missing observations are handled exactly: the update uses the observed rows of ``h``
and the observed block of ``R`` (filterpy's ``update(z, R=..., hx=...)``). A
covariance that stops being positive definite is symmetrised and its eigenvalues
floored, and the repair is counted, never raised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal, NamedTuple

import numpy as np
import scipy.linalg
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from jointbench.estimators import motion as motion_models
from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.intervals import covariance_interval
from jointbench.estimators.params import AppliesWhen, Doc, Interval, check_params, documented
from jointbench.models import limits, rotations
from jointbench.models.kernels import kinematics as fk_kernels
from jointbench.models.kernels import manifold
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import N_DOF, N_OBS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

#: Smallest eigenvalue a repaired covariance keeps (rad², i.e. an SD of 1e-5 rad).
EIGENVALUE_FLOOR = 1e-10
#: SD (rad) of the initial covariance: θ0 is taken as known, but a Cholesky factor
#: needs a positive definite matrix.
INITIAL_SD = 1e-6


# --- the model ------------------------------------------------------------------


class StateSpaceModel(NamedTuple):
    """A state-space model for the UKF, apart from any inference state.

    Attributes
    ----------
    dim_x, dim_z : int
        State (tangent) and full observation dimensions.
    transition : callable, (n, dim_x) -> (n, dim_x)
        Batched process function ``f``.
    observe : callable, ((n, dim_x), mask (dim_z,)) -> (n, m)
        Batched measurement function, the observed rows only.
    process_cov : array, shape (dim_x, dim_x)
        ``Q``, in the tangent space.
    obs_cov : array, shape (dim_z, dim_z)
        ``R`` of the full observation.
    state_add : callable, ((..., dim_x), (..., dim_x)) -> (..., dim_x)
        ``x ⊕ δ``, broadcasting.
    state_residual : callable, ((..., dim_x), (..., dim_x)) -> (..., dim_x)
        ``a ⊖ b`` (filterpy's ``residual_x(a, b)``: the tangent at ``b`` towards ``a``),
        broadcasting.
    state_mean : callable, ((n, dim_x), (n,)) -> (dim_x,)
        Mean of sigma points under weights that may be negative.
    project : callable, (dim_x,) -> (dim_x,)
        Constraint applied to the state after each update (identity when none).
    """

    dim_x: int
    dim_z: int
    transition: Callable[[np.ndarray], np.ndarray]
    observe: Callable[[np.ndarray, np.ndarray], np.ndarray]
    process_cov: np.ndarray
    obs_cov: np.ndarray
    state_add: Callable[[np.ndarray, np.ndarray], np.ndarray]
    state_residual: Callable[[np.ndarray, np.ndarray], np.ndarray]
    state_mean: Callable[[np.ndarray, np.ndarray], np.ndarray]
    project: Callable[[np.ndarray], np.ndarray]


def _identity(x: np.ndarray) -> np.ndarray:
    return x


def _euclidean_mean(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    return weights @ points


def linear_model(
    transition_matrix: np.ndarray,
    observation_matrix: np.ndarray,
    process_cov: np.ndarray,
    obs_cov: np.ndarray,
) -> StateSpaceModel:
    """A linear-Gaussian model ``x_t = A x_{t-1} + q``, ``z_t = H x_t + r`` (Euclidean).

    Parameters
    ----------
    transition_matrix : array, shape (dx, dx)
    observation_matrix : array, shape (dz, dx)
    process_cov : array, shape (dx, dx)
    obs_cov : array, shape (dz, dz)
    """
    a = np.asarray(transition_matrix, float)
    h = np.asarray(observation_matrix, float)
    return StateSpaceModel(
        dim_x=a.shape[0],
        dim_z=h.shape[0],
        transition=lambda xs: xs @ a.T,
        observe=lambda xs, mask: xs @ h[mask].T,
        process_cov=np.asarray(process_cov, float),
        obs_cov=np.asarray(obs_cov, float),
        state_add=np.add,
        state_residual=np.subtract,
        state_mean=_euclidean_mean,
        project=_identity,
    )


def state_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ⊖ b`` on the 19-DOF manifold: ``difference(b, a)`` (filterpy's ``a - b``)."""
    return rotations.difference(b, a)


def compiled_state_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`state_residual` on the compiled kernels (equal to rounding)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    if b.ndim == 2 and b.shape[0] == 1 and a.ndim == 2:
        # One origin as a row (the unscented transform's ``mean[None, :]``): the
        # compiled path, not the reference's per-row scipy rotations (issue 16).
        b = b[0]
    if b.ndim != 1:  # many origins: the reference handles every broadcast
        return state_residual(a, b)
    return manifold.difference(b, np.atleast_2d(a)).reshape(a.shape)


def _compiled_integrate(theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
    theta = np.asarray(theta, float)
    delta = np.asarray(delta, float)
    shape = np.broadcast_shapes(theta.shape, delta.shape)
    return manifold.integrate(theta, delta).reshape(shape)


def manifold_mean(
    sigmas: np.ndarray,
    weights: np.ndarray,
    reference: np.ndarray | None = None,
    tol: float = 1e-12,
    max_iter: int = 50,
    compiled: bool = False,
) -> np.ndarray:
    """Weighted mean of states with signed weights, iterated in the tangent space.

    Gauss-Newton on ``Σ_i w_i (σ_i ⊖ m) = 0`` from ``reference``: ``m ← m ⊕ Σ_i w_i
    (σ_i ⊖ m)``. Unlike a chordal mean it accepts Van der Merwe's negative weights; on
    a concentrated cloud with positive weights it agrees with
    :func:`rotations.weighted_mean` to second order in the spread.

    Parameters
    ----------
    sigmas : array, shape (n, 19)
    weights : array, shape (n,)
        Normalised to sum 1 here (they must not sum to 0).
    reference : array, shape (19,), optional
        Starting point; ``sigmas[0]`` (the centre sigma point) by default.

    Returns
    -------
    array, shape (19,)
    """
    weights = np.asarray(weights, float) / np.sum(weights)
    mean = np.array(sigmas[0] if reference is None else reference, dtype=float)
    for _ in range(max_iter):
        if compiled:
            step = weights @ manifold.difference(mean, np.atleast_2d(sigmas))
            mean = manifold.integrate(mean, step).reshape(mean.shape)
        else:
            step = weights @ rotations.difference(mean, sigmas)
            mean = rotations.integrate(mean, step)
        if np.max(np.abs(step)) < tol:
            break
    return mean


def kinematic_model(
    skeleton: Skeleton,
    noise_model: NoiseModel,
    rom: motion_models.RangeOfMotionLike | None,
    rom_space: str,
    compiled: bool = False,
) -> StateSpaceModel:
    """The jointbench model: random walk, forward kinematics, ranges of motion.

    Parameters
    ----------
    skeleton : Skeleton
    noise_model : NoiseModel
        ``Q = diag(step_sd²)`` (rad² per frame), ``R = Σy`` (m²).
    rom : RangeOfMotion or None
        Clamped onto after each update; None for no constraint.
    rom_space : {"attitude", "anatomical"}
    compiled : bool
        Forward kinematics, ``⊕``, ``⊖`` and the mean on the compiled kernels of
        :mod:`jointbench.models.kernels` (equal to the numpy references to rounding).
    """
    fk = fk_kernels.forward_kinematics if compiled else forward_kinematics

    def observe(thetas: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return fk(skeleton, np.atleast_2d(thetas))[:, mask]

    def mean(sigmas: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return manifold_mean(sigmas, weights, compiled=compiled)

    inside = _compiled_within(rom, rom_space) if compiled else None

    def project(theta: np.ndarray) -> np.ndarray:
        # ``clamp`` returns a state inside the ranges bit for bit, so the compiled check
        # (the same decisions) spares the numpy clamp on the usual, inside, frame.
        if inside is not None and inside(theta[None])[0]:
            return theta
        return rom.clamp(theta[None], rom_space)[0]

    return StateSpaceModel(
        dim_x=N_DOF,
        dim_z=N_OBS,
        transition=_identity,  # the random walk's mean: θ_t = θ_{t-1}
        observe=observe,
        process_cov=np.diag(noise_model.step_sd**2),
        obs_cov=np.asarray(noise_model.obs_cov, float),
        state_add=_compiled_integrate if compiled else rotations.integrate,
        state_residual=compiled_state_residual if compiled else state_residual,
        state_mean=mean,
        project=_identity if rom is None else project,
    )


def _compiled_within(
    rom: motion_models.RangeOfMotionLike | None, space: str
) -> Callable[[np.ndarray], np.ndarray] | None:
    """The compiled ``rom.within(thetas, space)`` ((n, 19) -> (n,) bool), or None when
    ``rom`` is not a :class:`jointbench.models.limits.RangeOfMotion` (no kernel for it)."""
    if not isinstance(rom, limits.RangeOfMotion):
        return None
    if space == "attitude":
        return lambda thetas: manifold.within_box(thetas, rom.lower, rom.upper)
    if space == "anatomical":
        from jointbench.models.kernels import rom as rom_kernels

        return lambda thetas: rom_kernels.within_anatomical(thetas, rom)
    return None


# --- the inference core ---------------------------------------------------------


def repair_covariance(cov: np.ndarray, floor: float = EIGENVALUE_FLOOR) -> tuple[np.ndarray, bool]:
    """``cov`` made symmetric, and positive definite if it was not.

    Parameters
    ----------
    cov : array, shape (n, n)
    floor : float
        Smallest eigenvalue kept when a repair is needed.

    Returns
    -------
    (array, shape (n, n); bool)
        The matrix, and whether its eigenvalues had to be floored.
    """
    sym = 0.5 * (cov + cov.T)
    if np.all(np.isfinite(sym)):
        try:
            np.linalg.cholesky(sym)
            return sym, False
        except np.linalg.LinAlgError:
            pass
        values, vectors = np.linalg.eigh(sym)
        fixed = (vectors * np.maximum(values, floor)) @ vectors.T
        return 0.5 * (fixed + fixed.T), True
    # Non-finite entries: nothing to save but the scale of the finite diagonal.
    diag = np.where(np.isfinite(np.diag(sym)), np.abs(np.diag(sym)), 1.0)
    return np.diag(np.maximum(diag, floor)), True


class _RepairingSqrt:
    """Upper Cholesky factor (filterpy's convention) that repairs instead of raising."""

    def __init__(self) -> None:
        self.repairs = 0

    def __call__(self, matrix: np.ndarray) -> np.ndarray:
        try:
            return scipy.linalg.cholesky(matrix)
        except (np.linalg.LinAlgError, ValueError):
            self.repairs += 1
            fixed, _ = repair_covariance(matrix)
            return scipy.linalg.cholesky(fixed)


class BatchedMerweSigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Van der Merwe sigma points with one batched ``state_add`` call.

    ``MerweScaledSigmaPoints`` builds point ``k`` as ``subtract(x, -U[k])`` one at a
    time; here all 2n offsets go through ``state_add`` at once (same points).
    """

    def __init__(
        self,
        n: int,
        alpha: float,
        beta: float,
        kappa: float,
        state_add: Callable[[np.ndarray, np.ndarray], np.ndarray],
        sqrt_method: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        super().__init__(
            n, alpha, beta, kappa, sqrt_method=sqrt_method, subtract=lambda x, d: state_add(x, -d)
        )
        self.state_add = state_add

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        n = self.n
        x = np.asarray(x, float).reshape(n)
        lambda_ = self.alpha**2 * (n + self.kappa) - n
        u = self.sqrt((lambda_ + n) * np.atleast_2d(P))
        sigmas = np.empty((2 * n + 1, n))
        sigmas[0] = x
        sigmas[1:] = self.state_add(np.broadcast_to(x, (2 * n, n)), np.concatenate([u, -u]))
        return sigmas


def batched_unscented_transform(
    sigmas: np.ndarray,
    Wm: np.ndarray,
    Wc: np.ndarray,
    noise_cov: np.ndarray | None = None,
    mean_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    residual_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's ``unscented_transform`` with the residuals taken in one batched call.

    Parameters
    ----------
    sigmas : array, shape (2n+1, d)
    Wm, Wc : array, shape (2n+1,)
        Mean and covariance weights.
    noise_cov : array, shape (d, d), optional
        Added to the covariance.
    mean_fn : callable, optional
        ``mean_fn(sigmas, Wm) -> (d,)``; the weighted sum when None.
    residual_fn : callable, optional
        ``residual_fn(a, b) = a - b``, broadcasting over leading axes (as
        ``np.subtract``); ``np.subtract`` when None.

    Returns
    -------
    (array, shape (d,); array, shape (d, d))
        Mean and covariance.
    """
    mean = Wm @ sigmas if mean_fn is None else mean_fn(sigmas, Wm)
    residual_fn = np.subtract if residual_fn is None else residual_fn
    deviations = residual_fn(sigmas, mean[None, :])
    cov = (deviations.T * Wc) @ deviations
    if noise_cov is not None:
        cov = cov + noise_cov
    return mean, cov


class BatchedUnscentedKalmanFilter(UnscentedKalmanFilter):
    """filterpy's UKF with the per-sigma-point loops of the transition and the cross
    covariance batched. ``transition`` maps (n, dim_x) -> (n, dim_x); ``residual_x``
    and ``residual_z`` must broadcast."""

    def __init__(self, *, transition: Callable[[np.ndarray], np.ndarray], **kwargs) -> None:
        super().__init__(**kwargs)
        self.transition = transition

    def compute_process_sigmas(self, dt, fx=None, **fx_args) -> None:
        # One batched transition instead of filterpy's fx(s) per sigma point.
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.transition(sigmas)

    def cross_variance(self, x, z, sigmas_f, sigmas_h) -> np.ndarray:
        dx = self.residual_x(sigmas_f, x[None, :])
        dz = self.residual_z(sigmas_h, z[None, :])
        return (dx.T * self.Wc) @ dz


class _PrecomputedRows:
    """``hx`` for filterpy's per-sigma-point loop, served from one batched evaluation.

    filterpy calls ``hx(s)`` for ``s`` in ``sigmas_f``, in order; each call returns the
    precomputed row when ``s`` is the expected sigma point, and evaluates ``s`` on its
    own otherwise (so correctness never rests on the call order).
    """

    def __init__(self, sigmas: np.ndarray, rows: np.ndarray, single: Callable) -> None:
        self.sigmas, self.rows, self.single, self.next = sigmas, rows, single, 0

    def __call__(self, s: np.ndarray) -> np.ndarray:
        i = self.next
        # ``not (s != row).any()`` is ``np.array_equal`` for same-shaped float rows (NaN
        # unequal) at a fifth of its overhead, paid once per sigma point.
        if (
            i < len(self.sigmas)
            and s.shape == self.sigmas[i].shape
            and not (s != self.sigmas[i]).any()
        ):
            self.next += 1
            return self.rows[i]
        return self.single(s)


def make_filter(
    model: StateSpaceModel,
    x0: np.ndarray,
    P0: np.ndarray,
    alpha: float,
    beta: float,
    kappa: float,
) -> BatchedUnscentedKalmanFilter:
    """A filterpy UKF for ``model``, at ``x0`` (dim_x,) with covariance ``P0``."""
    sqrt = _RepairingSqrt()
    points = BatchedMerweSigmaPoints(
        model.dim_x, alpha, beta, kappa, state_add=model.state_add, sqrt_method=sqrt
    )
    full = np.ones(model.dim_z, bool)
    kf = BatchedUnscentedKalmanFilter(
        transition=model.transition,
        dim_x=model.dim_x,
        dim_z=model.dim_z,
        dt=1.0,  # one frame: the noise model is per frame
        hx=lambda x: model.observe(x[None, :], full)[0],
        fx=lambda x, dt: model.transition(x[None, :])[0],
        points=points,
        sqrt_fn=sqrt,
        x_mean_fn=model.state_mean,
        z_mean_fn=_euclidean_mean,
        residual_x=model.state_residual,
        residual_z=np.subtract,
        state_add=model.state_add,
    )
    kf.x = np.array(x0, dtype=float)
    kf.P = np.array(P0, dtype=float)
    kf.Q = np.array(model.process_cov, dtype=float)
    kf.R = np.array(model.obs_cov, dtype=float)
    return kf


class StepResult(NamedTuple):
    """What one filter step says besides the state.

    Attributes
    ----------
    log_likelihood : float
        ``log N(z_obs; ẑ, S)`` of the observed rows (0 when nothing is observed).
    nis : float
        Normalised innovation squared ``νᵀ S⁻¹ ν`` (0 when nothing is observed).
    observed : int
        Number of observation rows used.
    repaired : int
        Covariance repairs made at this step.
    """

    log_likelihood: float
    nis: float
    observed: int
    repaired: int


def filter_step(
    kf: BatchedUnscentedKalmanFilter,
    model: StateSpaceModel,
    z: np.ndarray,
    observed_mask: np.ndarray,
) -> StepResult:
    """One predict-update cycle of ``kf``, updating with the observed rows only.

    Parameters
    ----------
    kf : from :func:`make_filter`, updated in place.
    model : StateSpaceModel
    z : array, shape (dim_z,)
        Full observation; entries outside ``observed_mask`` are never read.
    observed_mask : array of bool, shape (dim_z,)

    Returns
    -------
    StepResult
    """
    sqrt = kf.points_fn.sqrt
    before = sqrt.repairs
    repaired = 0
    kf.predict(UT=batched_unscented_transform)
    kf.P, fixed = repair_covariance(kf.P)
    repaired += fixed
    observed = int(np.count_nonzero(observed_mask))
    log_likelihood = nis = 0.0
    if observed == 0:
        kf.update(None)
    else:
        rows = model.observe(kf.sigmas_f, observed_mask)
        hx = _PrecomputedRows(
            kf.sigmas_f, rows, lambda s: model.observe(s[None, :], observed_mask)[0]
        )
        r_block = model.obs_cov[np.ix_(observed_mask, observed_mask)]
        kf.update(z[observed_mask], R=r_block, UT=batched_unscented_transform, hx=hx)
        kf.P, fixed = repair_covariance(kf.P)
        repaired += fixed
        kf.x = model.project(kf.x)
        kf.x_post, kf.P_post = kf.x.copy(), kf.P.copy()
        log_likelihood, nis = _gaussian_terms(kf.y, kf.S)
    return StepResult(log_likelihood, nis, observed, repaired + sqrt.repairs - before)


def _gaussian_terms(innovation: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """(log N(ν; 0, S), νᵀ S⁻¹ ν), NaN when S is not positive definite."""
    try:
        chol = np.linalg.cholesky(0.5 * (cov + cov.T))
    except np.linalg.LinAlgError:
        return float("nan"), float("nan")
    white = scipy.linalg.solve_triangular(chol, innovation, lower=True)
    nis = float(white @ white)
    log_det = 2.0 * float(np.sum(np.log(np.diag(chol))))
    return -0.5 * (nis + log_det + len(innovation) * np.log(2 * np.pi)), nis


# --- the estimator --------------------------------------------------------------


@documented
@dataclass(kw_only=True)
class UnscentedKalman(Estimator):
    """Unscented Kalman filter on the 19-DOF joint attitudes (Julier & Uhlmann 1997).

    Process model: the paper's random walk, ``θ_t = θ_{t-1} ⊕ q``, ``Q = diag(step_sd²)``
    (per frame). Measurement: the forward kinematics with ``R = Σy``, over the tracked
    points only. Sigma points: Van der Merwe's scaled set (Wan & van der Merwe 2000) on
    the manifold through ``rotations.integrate``; means by an iterative tangent-space
    mean that accepts negative weights; residuals through ``rotations.difference``
    (Larsen, Hauberg & Pedersen 2011 apply a UKF to articulated tracking; the paper
    suggests it). Starts at ``calibration.theta0`` with a negligible covariance. After
    each update the state is clamped onto the ranges of motion.

    A frame with no tracked point is predicted only (``partial=True``); NaN coordinates
    are treated as not tracked. A covariance that stops being positive definite is
    repaired (symmetrised, eigenvalues floored at 1e-10 rad²) and counted.

    {parameters}

    Notes
    -----
    Diagnostics, every frame (``Estimate.diagnostics``):

    log_likelihood : float
        Log-density of the observed coordinates under the predicted measurement
        distribution (0 with no tracked point).
    nis : float
        Normalised innovation squared (chi-square with ``observed`` DOF if consistent).
    observed : int
        Observation coordinates used (0-36).
    repaired : int
        Covariance repairs at this frame.

    References
    ----------
    Julier S. J., Uhlmann J. K. (1997), "A new extension of the Kalman filter to
    nonlinear systems", Proc. SPIE 3068. Wan E. A., van der Merwe R. (2000), "The
    unscented Kalman filter for nonlinear estimation", IEEE AS-SPCC.

    Examples
    --------
    >>> import numpy as np
    >>> from jointbench.estimators.base import Observations, run
    >>> from jointbench.estimators.noise import NoiseModel
    >>> from jointbench.models.calibration import Calibration
    >>> from jointbench.models.kinematics import forward_kinematics, segment_rotations
    >>> from jointbench.models.skeleton import Skeleton
    >>> skeleton = Skeleton.default()
    >>> bent = np.zeros(19)
    >>> bent[[6, 10, 14, 18]] = np.deg2rad(30.0)  # elbows and knees
    >>> truth = np.tile(bent, (3, 1))
    >>> points = forward_kinematics(skeleton, truth).reshape(3, 12, 3)
    >>> obs = Observations(
    ...     np.arange(3) / 30, points, np.ones((3, 12), bool), segment_rotations(skeleton, truth)
    ... )
    >>> cal = Calibration(skeleton=skeleton, theta0=truth[0], body_R_sensor=np.eye(3))
    >>> traj = run(UnscentedKalman(), obs, cal, NoiseModel.paper(), np.random.default_rng(0))
    >>> traj.states.shape, traj.covariances.shape
    ((3, 19), (3, 19, 19))
    >>> UnscentedKalman(alpha=1.5).check_params()
    Traceback (most recent call last):
    ...
    ValueError: alpha must be a finite number in (0, 1], got 1.5
    """

    name: ClassVar[str] = "ukf"
    # Deterministic; on noiseless smooth motion it lags where the motion outpaces the
    # random walk's gain (elbows, knees): 2.05 deg RMS on the conformance motion, 1.4 deg
    # on the slower one of tests/test_ukf.py. 3 deg bounds that with a margin.
    recovery_tolerance: ClassVar[float] = float(np.deg2rad(3.0))

    alpha: Annotated[
        float,
        Interval(0.0, 1.0, closed="right"),
        Doc(
            "Spread of the sigma points. Default 1 with ``kappa = 0``: the points sit\n"
            "sqrt(19) SDs out and every weight is non-negative (Wm0 = 0, Wc0 = 2), so the\n"
            "predicted covariance cannot lose definiteness. Small ``alpha`` (1e-3,\n"
            "filterpy's examples) gives large negative centre weights."
        ),
    ] = 1.0
    beta: Annotated[
        float,
        Interval(0.0, None),
        Doc("Prior knowledge of the distribution; 2 is optimal for a Gaussian."),
    ] = 2.0
    kappa: Annotated[
        float,
        Interval(),
        Doc("Secondary scaling; 0 (or 3 - n). Must keep alpha² (n + kappa) > 0, n = 19."),
    ] = 0.0
    enforce_rom: Annotated[
        bool, Doc("Clamp the state onto the ranges of motion after each update.")
    ] = True
    rom_space: Annotated[
        Literal["attitude", "anatomical"],
        AppliesWhen("enforce_rom", (True,)),
        Doc("Where the ranges are applied."),
    ] = "attitude"
    compiled: Annotated[
        bool,
        Doc(
            "Run the model's kinematics and manifold steps on :mod:`jointbench.models.kernels`\n"
            "(default; equal to the numpy references to rounding, tested)."
        ),
    ] = True

    def check_params(self) -> None:
        """Raise ``ValueError`` naming the first hyperparameter out of its declaration."""
        check_params(self)
        # The one constraint across fields: the sigma points' scaling must be positive.
        if self.alpha**2 * (N_DOF + self.kappa) <= 0:
            raise ValueError(
                f"kappa must keep alpha² (n + kappa) > 0 with n = {N_DOF}, got {self.kappa!r}"
            )

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        rom = motion_models.load_range_of_motion() if self.enforce_rom else None
        self.model_ = kinematic_model(
            model, noise_model, rom, self.rom_space, compiled=self.compiled
        )
        self.filter_ = make_filter(
            self.model_,
            x0=calibration.theta0,
            P0=np.eye(N_DOF) * INITIAL_SD**2,
            alpha=self.alpha,
            beta=self.beta,
            kappa=self.kappa,
        )

    def step(self, frame: Frame) -> Estimate:
        y = np.asarray(frame.observation, dtype=float).reshape(N_OBS)
        mask = np.repeat(np.asarray(frame.tracked, bool), 3) & np.isfinite(y)
        result = filter_step(self.filter_, self.model_, y, mask)
        # --- interval hook (issue 15): the covariance mapped to anatomical angles.
        imap = self.interval_map_
        intervals = (
            None if imap is None else covariance_interval(self.filter_.x, self.filter_.P, imap)
        )
        # --- end interval hook
        return Estimate(
            state=self.filter_.x.copy(),
            covariance=self.filter_.P.copy(),
            intervals=intervals,
            interval_joints=() if imap is None else imap.joints,
            valid=bool(np.all(np.isfinite(self.filter_.x))),
            partial=not bool(mask.all()),
            diagnostics={
                "log_likelihood": result.log_likelihood,
                "nis": result.nis,
                "observed": result.observed,
                "repaired": result.repaired,
            },
        )
