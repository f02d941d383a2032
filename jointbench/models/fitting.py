"""Fitting the model's posture to one observation: the one pose solver of jointbench.

:func:`fit_pose` minimises the whitened residual of the observation model,

    F(θ) = 1/2 |W (f_o(θ) - y_o)|²,    W = L⁻¹,  L Lᵀ = Σy[o, o]  (Cholesky),

over the observed coordinates ``o`` only (rows of missing points are dropped), with
Levenberg–Marquardt steps and adaptive damping (Madsen, Nielsen & Tingleff 2004,
*Methods for non-linear least squares problems*, Algorithm 3.16, the damping update of
Nielsen 1999). Each step ``h`` solves ``(JᵀJ + μ I) h = -Jᵀe`` with the Jacobian of the
one observation model (:func:`jointbench.models.kinematics.jacobian`, w.r.t. the local
tangent), moves the state with :func:`jointbench.models.rotations.integrate` and, when a
``project`` callable is given, projects it onto the ranges of motion (projected
Levenberg–Marquardt: a step that the projection makes useless is rejected like any
step that does not lower ``F``).

An optional Gaussian prior adds ``1/2 |difference(prior, θ) / prior_sd|²`` to ``F``
(a maximum a posteriori fit). Its rows' Jacobian is taken as ``diag(1 / prior_sd)``:
the exact one is ``Jr⁻¹(r) / prior_sd`` per 3-DOF joint (SO(3)'s inverse right Jacobian),
but ``Jr⁻¹(r)ᵀ r = r`` exactly, so the gradient, hence the fitted posture, is exact; only
the Gauss–Newton curvature of the prior is approximated.

Calibration fits θ0 with it (:mod:`jointbench.models.calibration`) and the ``dls-ik``
estimator runs it every frame (:mod:`jointbench.estimators.dls_ik`).

:func:`geometric_pose` reads a posture straight off the points instead (segment frames
from the positions, no fit): the ``geometric`` estimator's per-frame computation, and the
calibration's first guess for θ0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from jointbench.models import rotations
from jointbench.models.kinematics import forward_kinematics, jacobian
from jointbench.models.skeleton import (
    BONE_DIRECTIONS,
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_OBS,
    POINTS,
    REVOLUTE_AXES,
    SEGMENTS,
    Skeleton,
)
from jointbench.models.whitening import BlockWhitening
from jointbench.types.errors import FittingError

#: Damping beyond which a step is numerically zero: the solver stops there.
_MAX_DAMPING = 1e16


class PoseKinematics(Protocol):
    """What the solver needs of a kinematics backend (one state at a time)."""

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """(19,) -> (36,) tracked points relative to the trunk joint, body frame."""
        ...

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """(19,) -> (36, 19) w.r.t. the local tangent."""
        ...

    def integrate(self, theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """(19,), (19,) -> (19,): ``theta`` moved by the tangent vector ``delta``."""
        ...


class NumpyKinematics:
    """The observation model of :mod:`jointbench.models.kinematics` as a :class:`PoseKinematics`.

    Parameters
    ----------
    skeleton : Skeleton
    """

    def __init__(self, skeleton: Skeleton) -> None:
        self.skeleton = skeleton

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """Tracked points, (19,) -> (36,), metres, body frame."""
        return forward_kinematics(self.skeleton, np.asarray(theta, float)[None])[0]

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`forward`, (19,) -> (36, 19)."""
        return jacobian(self.skeleton, np.asarray(theta, float)[None])[0]

    def integrate(self, theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """``rotations.integrate``, (19,), (19,) -> (19,)."""
        return rotations.integrate(theta, delta)


class Whitener:
    """``Σy^{-1/2}`` of the observed sub-block (the inverse of its Cholesky factor), cached.

    Parameters
    ----------
    obs_cov : array, shape (36, 36)
        ``Σy`` in square metres, symmetric positive definite.
    """

    def __init__(self, obs_cov: np.ndarray) -> None:
        cov = np.asarray(obs_cov, dtype=float)
        if cov.shape != (N_OBS, N_OBS) or not np.all(np.isfinite(cov)):
            raise FittingError(f"obs_cov must be a finite ({N_OBS}, {N_OBS}) matrix")
        self.obs_cov = cov
        self._cache = BlockWhitening(cov, max_masks=256)

    def factor(self, mask: np.ndarray) -> np.ndarray:
        """``W = L⁻¹`` for the lower Cholesky factor ``L`` of ``Σy[mask, mask]``, (m, m)."""
        try:
            return self._cache.factor(mask).whiten
        except ValueError:
            raise FittingError("obs_cov is not positive definite on the observed block") from None

    def factor_c(self, mask: np.ndarray) -> np.ndarray:
        """:meth:`factor`'s values, C-contiguous (for the compiled solver)."""
        try:
            return self._cache.factor(mask).whiten_c
        except ValueError:
            raise FittingError("obs_cov is not positive definite on the observed block") from None

    def whiten(self, mask: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``W @ values`` for values of shape (m,) or (m, k)."""
        return self.factor(mask) @ values


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit_pose` found.

    Attributes
    ----------
    state : array, shape (19,)
        The fitted posture (radians).
    iterations : int
        Levenberg–Marquardt iterations taken (accepted and rejected steps).
    residual_norm : float
        ``|W (f_o(θ) - y_o)|`` at ``state``: the whitened residual (dimensionless; about
        ``sqrt(m)`` for ``m`` observed coordinates when the residuals are at ``Σy``'s level).
    converged : bool
        True when a stopping test on the step or the gradient was met within the
        iterations allowed.
    n_observed : int
        Number of observed coordinates that were fitted.
    """

    state: np.ndarray
    iterations: int
    residual_norm: float
    converged: bool
    n_observed: int


def _checked_inputs(
    observation: np.ndarray,
    observed: np.ndarray,
    initial: np.ndarray,
    damping: float,
    max_iterations: int,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y (36,), observed mask without NaN coordinates (36,), initial state copy (19,))."""
    y = np.asarray(observation, dtype=float).reshape(N_OBS)
    mask = np.asarray(observed, bool).reshape(N_OBS) & np.isfinite(y)
    theta = np.array(initial, dtype=float).reshape(N_DOF)
    if not np.all(np.isfinite(theta)):
        raise FittingError("initial posture must be finite")
    if damping <= 0 or max_iterations < 0 or tolerance <= 0:
        raise FittingError(
            "damping and tolerance must be > 0 and max_iterations >= 0, got "
            f"{damping}, {tolerance}, {max_iterations}"
        )
    return y, mask, theta


def fit_pose(
    kinematics: PoseKinematics,
    observation: np.ndarray,
    observed: np.ndarray,
    initial: np.ndarray,
    whitener: Whitener,
    *,
    damping: float = 1e-3,
    max_iterations: int = 50,
    tolerance: float = 1e-8,
    project: Callable[[np.ndarray], np.ndarray] | None = None,
    prior: np.ndarray | None = None,
    prior_sd: float | np.ndarray = np.inf,
) -> FitResult:
    """Fit the posture to one observation by projected Levenberg–Marquardt.

    Parameters
    ----------
    kinematics : PoseKinematics
        Forward kinematics, Jacobian and ``integrate`` (:class:`NumpyKinematics` or
        :class:`jointbench.models.pinocchio_model.PinocchioKinematics`).
    observation : array, shape (36,)
        Points relative to the trunk joint, body frame, metres (NaN allowed where not
        observed).
    observed : array of bool, shape (36,)
        Which coordinates to fit; coordinates that are not finite are dropped too.
    initial : array, shape (19,)
        Starting posture (a warm start: the previous frame's estimate).
    whitener : Whitener
        ``Σy^{-1/2}`` of the observed block.
    damping : float
        Initial damping ``μ0 = damping * max(diag(JᵀJ))`` (Madsen et al.'s τ), > 0.
    max_iterations : int
        Most Levenberg–Marquardt iterations (accepted or rejected steps), >= 0.
    tolerance : float
        Stop when the step is below ``tolerance * (|θ| + tolerance)`` (radians) or the
        largest gradient component below ``tolerance``.
    project : callable, optional
        ``(19,) -> (19,)``, maps a posture into the ranges of motion. Applied to the
        initial posture and after every step.
    prior : array, shape (19,), optional
        Mean of a Gaussian prior on the posture (in the tangent space at it).
    prior_sd : float or array, shape (19,)
        Its standard deviation per DOF, radians, > 0 (``inf``: no prior on that DOF).

    Returns
    -------
    FitResult
        With nothing observed, the (projected) initial posture, 0 iterations,
        ``residual_norm = 0`` and ``converged = False``. ``residual_norm`` is the data
        term's alone, without the prior.
    """
    y, mask, theta = _checked_inputs(
        observation, observed, initial, damping, max_iterations, tolerance
    )
    if project is not None:
        theta = np.asarray(project(theta), float)
    m = int(mask.sum())
    if m == 0:
        return FitResult(theta, 0, 0.0, False, 0)
    y_o = y[mask]
    if prior is not None:
        prior = np.asarray(prior, dtype=float).reshape(N_DOF)
        prior_weight = 1.0 / np.broadcast_to(np.asarray(prior_sd, dtype=float), (N_DOF,))
        if not np.all(np.isfinite(prior)) or not np.all(
            np.isfinite(prior_weight) & (prior_weight >= 0)
        ):
            raise FittingError("prior must be finite and prior_sd positive")
        prior_jac = np.diag(prior_weight)

    def residual(state: np.ndarray) -> np.ndarray:
        data = whitener.whiten(mask, kinematics.forward(state)[mask] - y_o)
        if prior is None:
            return data
        return np.concatenate([data, prior_weight * rotations.difference(prior, state)])

    def jacobian_at(state: np.ndarray) -> np.ndarray:
        data = whitener.whiten(mask, kinematics.jacobian(state)[mask])
        return data if prior is None else np.vstack([data, prior_jac])

    e = residual(theta)
    jac = jacobian_at(theta)
    hessian, gradient = jac.T @ jac, jac.T @ e
    cost = 0.5 * float(e @ e)
    mu = damping * float(np.max(np.diag(hessian)))
    mu = mu if mu > 0 else damping
    nu = 2.0
    converged = bool(np.max(np.abs(gradient)) <= tolerance)
    iterations = 0
    eye = np.eye(N_DOF)
    while not converged and iterations < max_iterations:
        iterations += 1
        step = np.linalg.solve(hessian + mu * eye, -gradient)
        candidate = kinematics.integrate(theta, step)
        moved = step
        if project is not None:
            candidate = np.asarray(project(candidate), float)
            # Against a bound the step that counts is the one the projection lets through.
            moved = rotations.difference(theta, candidate)
        if np.linalg.norm(moved) <= tolerance * (np.linalg.norm(theta) + tolerance):
            converged = True
            break
        e_new = residual(candidate)
        cost_new = 0.5 * float(e_new @ e_new)
        predicted = 0.5 * float(step @ (mu * step - gradient))
        gain = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if cost_new < cost and gain > 0:
            theta, e, cost = candidate, e_new, cost_new
            jac = jacobian_at(theta)
            hessian, gradient = jac.T @ jac, jac.T @ e
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            nu = 2.0
            converged = bool(np.max(np.abs(gradient)) <= tolerance)
        else:
            mu *= nu
            nu *= 2.0
            if mu > _MAX_DAMPING:  # no step can lower the cost any more
                converged = True
                break
    return FitResult(theta, iterations, float(np.linalg.norm(e[:m])), converged, m)


class CompiledKinematics:
    """Numba single-state kinematics (:mod:`jointbench.models.kernels.pose`), a PoseKinematics.

    Tested equal to :class:`NumpyKinematics` (1e-12). Besides serving :func:`fit_pose`, it
    is what :func:`fit_pose_box` compiles the whole solver around.

    Parameters
    ----------
    skeleton : Skeleton
    """

    def __init__(self, skeleton: Skeleton) -> None:
        from jointbench.models.kernels import pose  # late: numba compiles on first use

        self.skeleton = skeleton
        self._kernels = pose
        self.chain = pose.chain_constants(skeleton)

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """Tracked points, (19,) -> (36,), metres, body frame."""
        points = np.empty(N_OBS)
        self._kernels.points_one(_one_state(theta), self.chain, points)
        return points

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`forward`, (19,) -> (36, 19)."""
        points, jac = np.empty(N_OBS), np.empty((N_OBS, N_DOF))
        self._kernels.pose_jacobian_kernel(_one_state(theta), self.chain, points, jac)
        return jac

    def integrate(self, theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """``rotations.integrate``, (19,), (19,) -> (19,)."""
        out = np.empty(N_DOF)
        self._kernels.integrate_one(_one_state(theta), _one_state(delta), out)
        return out


def _one_state(theta: np.ndarray) -> np.ndarray:
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (N_DOF,) or not theta.flags.c_contiguous:
        theta = np.ascontiguousarray(theta).reshape(N_DOF)
    return theta


def fit_pose_box(
    kinematics: CompiledKinematics,
    observation: np.ndarray,
    observed: np.ndarray,
    initial: np.ndarray,
    whitener: Whitener,
    *,
    damping: float = 1e-3,
    max_iterations: int = 50,
    tolerance: float = 1e-8,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> FitResult:
    """:func:`fit_pose` compiled whole: one call per fit, the projection a box clamp.

    The same iteration as :func:`fit_pose` (same damping, acceptance and stopping rules)
    with ``project`` the attitude-space clamp of the ranges of motion
    (``RangeOfMotion.clamp(θ, "attitude")``, reproduced by ``kernels.pose.clamp_box``) or none,
    and no prior. Tested to give the same states as :func:`fit_pose` (1e-6 rad or
    better) on noiseless and noisy frames.

    Parameters
    ----------
    kinematics : CompiledKinematics
    observation, observed, initial, whitener, damping, max_iterations, tolerance
        As :func:`fit_pose`.
    bounds : (array (19,), array (19,)), optional
        ``RangeOfMotion.lower`` and ``.upper`` (radians); None fits without limits.

    Returns
    -------
    FitResult
    """
    y, mask, theta = _checked_inputs(
        observation, observed, initial, damping, max_iterations, tolerance
    )
    kernels = kinematics._kernels
    if bounds is None:
        lower = upper = np.zeros(N_DOF)
    else:
        lower = np.ascontiguousarray(bounds[0], dtype=np.float64).reshape(N_DOF)
        upper = np.ascontiguousarray(bounds[1], dtype=np.float64).reshape(N_DOF)
    m = int(mask.sum())
    if m == 0:
        if bounds is not None:
            theta = kernels.clamp_box(theta, lower, upper)
        return FitResult(theta, 0, 0.0, False, 0)
    index = np.flatnonzero(mask)
    out = np.empty(N_DOF)
    iterations, residual_norm, converged = kernels.fit_pose_kernel(
        theta,
        kinematics.chain,
        np.ascontiguousarray(y[index]),
        index,
        whitener.factor_c(mask),
        float(damping),
        int(max_iterations),
        float(tolerance),
        bounds is not None,
        lower,
        upper,
        _MAX_DAMPING,
        out,
    )
    return FitResult(out, int(iterations), float(residual_norm), bool(converged), m)


# --- the posture read straight off the points (no fit) ---------------------------------

_POINT_INDEX = {name: i for i, name in enumerate(POINTS)}


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same arithmetic without its per-call overhead."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _log_rows(matrices: np.ndarray) -> np.ndarray:
    """``rotations.log`` of (k, 3, 3) rotations: the compiled twin (tested equal)."""
    from jointbench.models.kernels import matrices as kernels  # late: numba compiles

    return kernels.log_matrices(matrices)


_TRUNK_POINTS = [_POINT_INDEX[k] for k in ("r_shoulder", "l_shoulder", "r_hip", "l_hip")]
#: Per limb: (3-DOF joint, 1-DOF joint, upper segment, proximal, middle, distal point).
_LIMB_POINTS = tuple(
    (
        prox,
        rev,
        upper,
        _POINT_INDEX[prox],
        _POINT_INDEX[rev],
        _POINT_INDEX[next(d for s, _j, d in SEGMENTS if s == lower)],
    )
    for prox, rev, upper, lower in LIMBS
)


def _norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a vector, bit for bit (its ``sqrt(v.dot(v))``), without the
    dispatch that made it most of ``geometric_pose``'s calls (issue 16)."""
    return math.sqrt(v.dot(v))


#: The trunk frame of each skeleton's attachments (constant per skeleton), by id; the
#: skeleton is kept beside its frame so a reused id cannot return another's.
_REFERENCE_FRAMES: dict[int, tuple[Skeleton, np.ndarray | None]] = {}


def _reference_frame(skeleton: Skeleton) -> np.ndarray | None:
    """:func:`trunk_frame` of ``skeleton``'s attachments, computed once per skeleton."""
    hit = _REFERENCE_FRAMES.get(id(skeleton))
    if hit is not None and hit[0] is skeleton:
        return hit[1]
    a = skeleton.attachments
    frame = trunk_frame(a["r_shoulder"], a["l_shoulder"], a["r_hip"], a["l_hip"])
    if len(_REFERENCE_FRAMES) >= 64:  # bounded: a study builds one skeleton per trial
        _REFERENCE_FRAMES.clear()
    _REFERENCE_FRAMES[id(skeleton)] = (skeleton, frame)
    return frame


def trunk_frame(
    r_shoulder: np.ndarray, l_shoulder: np.ndarray, r_hip: np.ndarray, l_hip: np.ndarray
) -> np.ndarray | None:
    """Frame of the trunk from its four points (the body-frame rule of CONVENTIONS.md).

    y from mid-hips to mid-shoulders, z from the left to the right hip orthogonalised,
    x = y × z.

    Parameters
    ----------
    r_shoulder, l_shoulder, r_hip, l_hip : array, shape (3,)

    Returns
    -------
    array, shape (3, 3), or None
        Columns x, y, z; None when the points are degenerate.
    """
    up = 0.5 * (r_shoulder + l_shoulder) - 0.5 * (r_hip + l_hip)
    norm = _norm(up)
    if not norm > 1e-9:
        return None
    y = up / norm
    right = (r_hip - l_hip) - ((r_hip - l_hip) @ y) * y
    norm = _norm(right)
    if not norm > 1e-9:
        return None
    z = right / norm
    return np.column_stack([_cross(y, z), y, z])


def swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``u`` onto unit vector ``v``, shape (3, 3)."""
    axis = _cross(u, v)
    sin, cos = _norm(axis), float(u @ v)
    if sin < 1e-12:
        if cos > 0:
            return np.eye(3)
        # Opposite vectors: a half-turn about any axis perpendicular to u.
        axis = _cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
        return rotations.exp(axis / _norm(axis) * np.pi)
    return rotations.exp(axis / sin * np.arctan2(sin, cos))


def limb_rotation(direction: np.ndarray, normal: np.ndarray, upper: str, joint: str) -> np.ndarray:
    """Rotation of an upper limb segment from its long axis and its 1-DOF joint's axis.

    Parameters
    ----------
    direction : array, shape (3,)
        Unit vector proximal → middle point (where ``BONE_DIRECTIONS[upper]`` goes).
    normal : array, shape (3,)
        Unit vector perpendicular to it, where the joint axis ``REVOLUTE_AXES[joint]``
        goes: ``(d × s)/|d × s|`` for the upper and lower segment directions ``d``,
        ``s`` of a limb flexed by a positive angle.
    upper, joint : str
        The upper segment (``"r_thigh"``) and its distal 1-DOF joint (``"r_knee"``).

    Returns
    -------
    array, shape (3, 3)
        ``R`` with ``R @ bone = direction`` and ``R @ axis = normal``.
    """
    bone, axis = BONE_DIRECTIONS[upper], REVOLUTE_AXES[joint]
    target = np.column_stack([direction, normal, _cross(direction, normal)])
    return target @ np.column_stack([bone, axis, _cross(bone, axis)]).T


@dataclass(frozen=True)
class GeometricPose:
    """The posture read off one frame's points (:func:`geometric_pose`).

    Attributes
    ----------
    state : array, shape (19,)
        NaN for joints whose points are missing.
    limb_rotations : dict[str, array (3, 3)]
        Rotation (relative to the trunk) of each 3-DOF limb joint that was computed.
    straight : tuple of str
        3-DOF limb joints whose axial rotation the points did not determine.
    """

    state: np.ndarray
    limb_rotations: dict[str, np.ndarray]
    straight: tuple[str, ...]


def geometric_pose(
    skeleton: Skeleton,
    points: np.ndarray,
    tracked: np.ndarray,
    *,
    straight_threshold: float = np.deg2rad(10.0),
    previous: dict[str, np.ndarray] | None = None,
    compiled: bool = True,
) -> GeometricPose:
    """Joint angles computed directly from the points: segment frames, no fit.

    The trunk's rotation is the frame of :func:`trunk_frame` on the points times the
    transpose of the same frame on the skeleton's attachments. In the trunk's frame, an
    upper limb segment's long axis is proximal → middle point; the 1-DOF joint's flexion
    is the angle between the upper and lower segments, in [0, π]; when it is at least
    ``straight_threshold`` the plane of the three points fixes the segment's axial
    rotation (:func:`limb_rotation`), otherwise the axial rotation is that of
    ``previous[joint]`` turned by the smallest rotation onto the new long axis, or none
    (the :func:`swing` from the reference posture) without a previous one.

    Parameters
    ----------
    skeleton : Skeleton
        For the trunk's reference frame.
    points : array, shape (12, 3)
        ``skeleton.POINTS`` relative to the trunk joint, body axes, metres.
    tracked : array of bool, shape (12,)
    straight_threshold : float
        Radians.
    previous : dict[str, array (3, 3)], optional
        The limb rotations of an earlier frame (:attr:`GeometricPose.limb_rotations`).
    compiled : bool
        Convert the rotations with the compiled ``kernels.matrices.log_matrices`` (default) or
        with the numpy/scipy :func:`jointbench.models.rotations.log` (same to rounding).

    Returns
    -------
    GeometricPose
    """
    points = np.asarray(points, dtype=float).reshape(len(POINTS), 3)
    ok = np.asarray(tracked, bool) & np.all(np.isfinite(points), axis=1)
    state = np.full(N_DOF, np.nan)
    limbs: dict[str, np.ndarray] = {}
    straight: list[str] = []
    observed = trunk_frame(*points[_TRUNK_POINTS]) if ok[_TRUNK_POINTS].all() else None
    reference = _reference_frame(skeleton)
    if observed is None or reference is None:
        return GeometricPose(state, limbs, ())
    r_trunk = observed @ reference.T
    # One conversion for every joint's matrix at the end (per-call overhead dominates).
    slices, matrices = [JOINT_SLICES["trunk"]], [r_trunk]
    for prox, rev, upper, i_prox, i_mid, i_dist in _LIMB_POINTS:
        if not (ok[i_prox] and ok[i_mid]):
            continue
        d = r_trunk.T @ (points[i_mid] - points[i_prox])
        if not _norm(d) > 1e-9:
            continue
        d = d / _norm(d)
        normal = None
        s = r_trunk.T @ (points[i_dist] - points[i_mid]) if ok[i_dist] else np.zeros(3)
        if _norm(s) > 1e-9:
            s = s / _norm(s)
            cross = _cross(d, s)
            flexion = float(np.arctan2(_norm(cross), d @ s))
            state[JOINT_SLICES[rev]] = flexion
            if flexion >= straight_threshold and flexion > 0.0:
                normal = cross / _norm(cross)
        if normal is not None:
            joint = limb_rotation(d, normal, upper, rev)
        else:
            straight.append(prox)
            earlier = None if previous is None else previous.get(prox)
            bone = BONE_DIRECTIONS[upper]
            joint = swing(bone, d) if earlier is None else swing(earlier @ bone, d) @ earlier
        limbs[prox] = joint
        slices.append(JOINT_SLICES[prox])
        matrices.append(joint)
    for s, rotvec in zip(
        slices, (_log_rows if compiled else rotations.log)(np.stack(matrices)), strict=True
    ):
        state[s] = rotvec
    return GeometricPose(state, limbs, tuple(straight))


#: :func:`geometric_state`'s constant tables (the kernel's ``trunk``, ``limbs``, ``bones``
#: and ``axes``), built on first use.
_GEOMETRIC_TABLES: list[tuple[np.ndarray, ...]] = []


def _geometric_tables() -> tuple[np.ndarray, ...]:
    if not _GEOMETRIC_TABLES:
        limbs = np.array(
            [
                (i_prox, i_mid, i_dist, JOINT_SLICES[prox].start, JOINT_SLICES[rev].start)
                for prox, rev, _upper, i_prox, i_mid, i_dist in _LIMB_POINTS
            ],
            dtype=np.int64,
        )
        bones = np.array([BONE_DIRECTIONS[upper] for _p, _r, upper, *_ in _LIMB_POINTS], float)
        axes = np.array([REVOLUTE_AXES[rev] for _p, rev, *_ in _LIMB_POINTS], float)
        trunk = np.array(_TRUNK_POINTS, dtype=np.int64)
        _GEOMETRIC_TABLES.append((trunk, limbs, bones, axes))
    return _GEOMETRIC_TABLES[0]


def geometric_state(
    skeleton: Skeleton,
    points: np.ndarray,
    tracked: np.ndarray,
    *,
    straight_threshold: float = np.deg2rad(10.0),
) -> np.ndarray:
    """``geometric_pose(skeleton, points, tracked).state`` in one compiled call.

    Without a previous frame's limb rotations (a straight limb's axial rotation is
    then the smallest rotation from the reference posture), as the particle filter's
    fit proposal asks for it at every frame (issue 16). Equal to
    :func:`geometric_pose`'s state to rounding
    (:mod:`jointbench.models.kernels.geometric`; tested to 1e-12 rad).

    Parameters
    ----------
    skeleton : Skeleton
        For the trunk's reference frame.
    points : array, shape (12, 3)
        ``skeleton.POINTS`` relative to the trunk joint, body axes, metres.
    tracked : array of bool, shape (12,)
    straight_threshold : float
        Radians.

    Returns
    -------
    array, shape (19,)
        Radians; NaN for joints whose points are missing.
    """
    from jointbench.models.kernels import geometric  # late: numba compiles on first use

    points = np.asarray(points, dtype=float).reshape(len(POINTS), 3)
    ok = np.asarray(tracked, bool) & np.isfinite(points).all(axis=1)
    reference = _reference_frame(skeleton)
    if reference is None:
        return np.full(N_DOF, np.nan)
    trunk, limbs, bones, axes = _geometric_tables()
    return geometric.geometric_state(
        points, ok, reference, trunk, limbs, bones, axes, straight_threshold
    )
