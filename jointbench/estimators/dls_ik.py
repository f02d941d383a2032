"""Damped least-squares inverse kinematics, frame by frame (the ``dls-ik`` estimator)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal, get_args

import numpy as np

from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.params import AppliesWhen, Doc, Interval, documented
from jointbench.models.fitting import (
    CompiledKinematics,
    NumpyKinematics,
    PoseKinematics,
    Whitener,
    fit_pose,
    fit_pose_box,
)
from jointbench.models.skeleton import N_OBS, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

#: Kinematics backends of the solver (the ``backend`` choices).
BackendName = Literal["compiled", "pinocchio", "numpy"]
BACKENDS = get_args(BackendName)
#: Where the ranges of motion are enforced (``models/limits.py``).
ROM_SPACES = ("attitude", "anatomical")

_BACKEND_DOC = """\
``"compiled"`` (default): the whole Levenberg–Marquardt loop compiled
(:func:`jointbench.models.fitting.fit_pose_box` over the numba single-state
kinematics of :mod:`jointbench.models.kernels`), one call per frame; with
``rom_space="anatomical"`` the compiled kinematics under the Python loop of
:func:`~jointbench.models.fitting.fit_pose`. ``"pinocchio"``: the reference,
:func:`~jointbench.models.fitting.fit_pose` over
:class:`jointbench.models.pinocchio_model.PinocchioKinematics`; ``"numpy"``: over
:mod:`jointbench.models.kinematics` (the batched kernel of the filters). All three
give the same states and iterations where the fit converges (tested to 1e-6 rad;
the kinematics agree to 1e-9 m). A frame that stops at ``max_iterations`` in a
flat valley (a nearly straight limb's axial rotation) ends where rounding took
it, for Pinocchio against numpy as much as for either against the compiled
solver (up to 0.04 rad on the benchmark's recording, with residuals equal to
1e-9), and warm starts carry that on. The compiled one is the default because it
is about 100 times faster than Pinocchio's (whose 0.1 ms per FK or Jacobian is
mostly Python overhead, times 13-30 iterations a frame on noisy data): above
1,000 frames/s on one core."""


@documented
@dataclass(kw_only=True)
class DampedLeastSquaresIK(Estimator):
    """Per-frame inverse kinematics by damped least squares (Levenberg–Marquardt).

    Algorithm: every frame, :func:`jointbench.models.fitting.fit_pose` minimises
    ``1/2 |Σy^{-1/2} (K(θ) - y)|²`` over the tracked coordinates (``Σy^{-1/2}`` from the
    Cholesky factor of the observed block of the noise model's ``Σy``) by
    Levenberg–Marquardt steps with adaptive damping (Madsen, Nielsen & Tingleff 2004,
    Algorithm 3.16), warm-started from the previous frame's estimate (``θ0`` on the first
    frame), each step projected onto the ranges of motion (``joint_limits``). This is
    the classic inverse-kinematics alternative the paper argues against: no motion
    model, so unobservable directions (the axial rotation of a straight limb) and noise
    go straight into the angles.

    Missing points: the fit uses the tracked ones only. A frame with no tracked point
    holds the previous estimate (``partial=True``).

    {parameters}

    Notes
    -----
    Diagnostics, every frame (``Estimate.diagnostics``):

    iterations : int
        Levenberg–Marquardt iterations taken (0 when nothing was tracked).
    residual : float
        Final whitened residual norm ``|Σy^{-1/2} (K(θ) - y)|`` (dimensionless; NaN when
        nothing was tracked).
    converged : bool
        Whether a stopping test was met within ``max_iterations``.
    observed : int
        Tracked points fitted.

    References
    ----------
    Madsen K., Nielsen H. B., Tingleff O. (2004), "Methods for non-linear least squares
    problems", 2nd ed., IMM, DTU: Algorithm 3.16.

    Examples
    --------
    >>> import numpy as np
    >>> from jointbench.estimators.base import Observations, run
    >>> from jointbench.estimators.noise import NoiseModel
    >>> from jointbench.models.calibration import Calibration
    >>> from jointbench.models.kinematics import forward_kinematics
    >>> from jointbench.models.skeleton import Skeleton
    >>> skeleton = Skeleton.default()
    >>> truth = np.tile(np.deg2rad(np.r_[np.zeros(6), 30, np.zeros(12)]), (3, 1))
    >>> points = forward_kinematics(skeleton, truth).reshape(3, 12, 3)
    >>> obs = Observations(np.arange(3) / 30, points, np.ones((3, 12), bool))
    >>> cal = Calibration(skeleton=skeleton, theta0=truth[0], body_R_sensor=np.eye(3))
    >>> ik = DampedLeastSquaresIK(backend="numpy")
    >>> traj = run(ik, obs, cal, NoiseModel.paper(), np.random.default_rng(0))
    >>> bool(np.allclose(traj.states, truth, atol=1e-6))
    True
    >>> DampedLeastSquaresIK(max_iterations=0).check_params()
    Traceback (most recent call last):
    ...
    ValueError: max_iterations must be an integer >= 1, got 0
    """

    name: ClassVar[str] = "dls-ik"
    # On noiseless data with bent limbs the least-squares optimum is the true state, and
    # the warm start keeps each frame's fit in its basin: only the solver's tolerance
    # remains, so the allowance is tight (0.5 deg RMS).
    recovery_tolerance: ClassVar[float] = float(np.deg2rad(0.5))

    damping: Annotated[
        float,
        Interval(0.0, None, closed="neither"),
        Doc(
            "Initial Levenberg–Marquardt damping, relative to the largest diagonal entry of\n"
            "the whitened ``JᵀJ`` (Madsen et al.'s τ; dimensionless). Adapted per step."
        ),
    ] = 1e-3
    max_iterations: Annotated[
        int, Interval(1, None, integer=True), Doc("Most iterations per frame.")
    ] = 50
    tolerance: Annotated[
        float,
        Interval(0.0, None, closed="neither"),
        Doc(
            "Stop when the step is below ``tolerance * (|θ| + tolerance)`` radians or the\n"
            "largest gradient component below ``tolerance``."
        ),
    ] = 1e-6
    joint_limits: Annotated[
        bool, Doc("Project every step onto the healthy-adult ranges of motion.")
    ] = True
    rom_space: Annotated[
        Literal["attitude", "anatomical"],
        AppliesWhen("joint_limits", (True,)),
        Doc(
            "Where the ranges are enforced\n(:meth:`jointbench.models.limits.RangeOfMotion.clamp`)."
        ),
    ] = "attitude"
    backend: Annotated[
        BackendName,
        Doc(_BACKEND_DOC),
    ] = "compiled"

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        self.kinematics_ = _backend(self.backend, model)
        self.whitener_ = Whitener(noise_model.obs_cov)
        self.project_ = _projection(self.rom_space) if self.joint_limits else None
        # The compiled solver takes the attitude-space projection as its box's bounds.
        self.compiled_ = self.backend == "compiled" and (
            not self.joint_limits or self.rom_space == "attitude"
        )
        self.bounds_ = _box_bounds() if self.joint_limits else None
        self.state_ = np.array(calibration.theta0, dtype=float)

    def step(self, frame: Frame) -> Estimate:
        y = np.asarray(frame.observation, dtype=float).reshape(N_OBS)
        tracked = np.asarray(frame.tracked, bool)
        observed = np.repeat(tracked, 3) & np.isfinite(y)
        partial = not bool(observed.all())
        if not observed.any():
            return Estimate(
                state=self.state_.copy(),
                partial=True,
                diagnostics=_diagnostics(0, np.nan, False, 0),
            )
        if self.compiled_:
            fit = fit_pose_box(
                self.kinematics_,
                y,
                observed,
                self.state_,
                self.whitener_,
                damping=self.damping,
                max_iterations=self.max_iterations,
                tolerance=self.tolerance,
                bounds=self.bounds_,
            )
        else:
            fit = fit_pose(
                self.kinematics_,
                y,
                observed,
                self.state_,
                self.whitener_,
                damping=self.damping,
                max_iterations=self.max_iterations,
                tolerance=self.tolerance,
                project=self.project_,
            )
        self.state_ = fit.state
        return Estimate(
            state=fit.state.copy(),
            partial=partial,
            diagnostics=_diagnostics(
                fit.iterations, fit.residual_norm, fit.converged, fit.n_observed // 3
            ),
        )


def _diagnostics(iterations: int, residual: float, converged: bool, observed: int) -> dict:
    return {
        "iterations": int(iterations),
        "residual": float(residual),
        "converged": bool(converged),
        "observed": int(observed),
    }


def _backend(name: str, skeleton: Skeleton) -> PoseKinematics:
    if name == "compiled":
        return CompiledKinematics(skeleton)
    if name == "numpy":
        return NumpyKinematics(skeleton)
    from jointbench.models.pinocchio_model import PinocchioKinematics

    return PinocchioKinematics(skeleton)


def _projection(space: str) -> Callable[[np.ndarray], np.ndarray]:
    from jointbench.models.calibration import range_of_motion_projection

    return range_of_motion_projection(space)


def _box_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the attitude-space ranges of motion (``range_of_motion_projection``'s)."""
    from jointbench.models import limits

    rom = limits.RangeOfMotion.healthy_adult()
    return rom.lower, rom.upper
