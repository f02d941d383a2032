"""One state at a time: forward kinematics with its Jacobian, the box clamp and the
compiled Levenberg-Marquardt pose solver (``fitting.fit_pose_box``'s loop; used by the
``dls-ik`` estimator and the calibration).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jointbench.models.kernels.kinematics import (
    chain_constants,
    limb_constants,
    limb_points,
)
from jointbench.models.kernels.scalar import CACHE, REV, SPH, compose_rotvec, mv, rotmat
from jointbench.models.skeleton import (
    N_DOF,
    N_OBS,
    Skeleton,
)

# --- one state at a time: forward kinematics with its Jacobian, and the pose solver ------
#
# The per-frame solvers (``dls-ik``, calibration) work on one state, where the cost is
# Python overhead, not arithmetic: the whole Levenberg-Marquardt loop of
# ``fitting.fit_pose`` is compiled here so a frame is one call. Scalar math as above
# (polynomial trig, scipy's quaternion formulas); no blocks (one state has nothing to
# vectorise across).


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def pose_jacobian_kernel(theta, chain, points, jac) -> None:
    """FK ``points`` (36,) and its Jacobian ``jac`` (36, 19) of one state (zeroed here).

    The math of ``kinematics.jacobian``: a 3-DOF joint's column ``i`` moves every point
    downstream of it by ``w × (p - p_joint)`` with ``w`` the ``i``-th axis of the joint's
    child frame; the 1-DOF joint's column uses its axis in the upper segment's frame.
    """
    jac[:, :] = 0.0
    rt = rotmat(theta[0], theta[1], theta[2])
    for k in range(4):
        c = limb_constants(chain, k)
        s = 3 + 4 * k
        r = s + 3
        p = limb_points(rt, c, theta[s], theta[s + 1], theta[s + 2], theta[r])
        for j in range(9):
            points[9 * k + j] = p[j]
        rp = rotmat(theta[s], theta[s + 1], theta[s + 2])
        # Columns of R_upper = R_trunk R_prox: R_trunk times the columns of R_prox.
        for i in range(3):
            w0, w1, w2 = mv(rt, rp[i], rp[3 + i], rp[6 + i])
            for q in range(1, 3):
                d0 = p[3 * q] - p[0]
                d1 = p[3 * q + 1] - p[1]
                d2 = p[3 * q + 2] - p[2]
                o = 9 * k + 3 * q
                jac[o, s + i] = w1 * d2 - w2 * d1
                jac[o + 1, s + i] = w2 * d0 - w0 * d2
                jac[o + 2, s + i] = w0 * d1 - w1 * d0
        a0, a1, a2 = mv(rp, c[9], c[10], c[11])
        w0, w1, w2 = mv(rt, a0, a1, a2)
        d0 = p[6] - p[3]
        d1 = p[7] - p[4]
        d2 = p[8] - p[5]
        o = 9 * k + 6
        jac[o, r] = w1 * d2 - w2 * d1
        jac[o + 1, r] = w2 * d0 - w0 * d2
        jac[o + 2, r] = w0 * d1 - w1 * d0
    # Trunk: rotating about its own axes (its joint at the origin) moves every point.
    for i in range(3):
        w0 = rt[i]
        w1 = rt[3 + i]
        w2 = rt[6 + i]
        for n in range(12):
            x0 = points[3 * n]
            x1 = points[3 * n + 1]
            x2 = points[3 * n + 2]
            jac[3 * n, i] = w1 * x2 - w2 * x1
            jac[3 * n + 1, i] = w2 * x0 - w0 * x2
            jac[3 * n + 2, i] = w0 * x1 - w1 * x0


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def integrate_one(theta, delta, out) -> None:
    """``rotations.integrate`` of one state (scipy's quaternion composition per joint)."""
    for s in SPH:
        r0, r1, r2 = compose_rotvec(
            theta[s], theta[s + 1], theta[s + 2], delta[s], delta[s + 1], delta[s + 2]
        )
        out[s] = r0
        out[s + 1] = r1
        out[s + 2] = r2
    for r in REV:
        out[r] = theta[r] + delta[r]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _difference_norm(theta0, theta1) -> float:
    """``|rotations.difference(theta0, theta1)|`` of one pair of states."""
    total = 0.0
    for s in SPH:
        r0, r1, r2 = compose_rotvec(
            -theta0[s], -theta0[s + 1], -theta0[s + 2], theta1[s], theta1[s + 1], theta1[s + 2]
        )
        total += r0 * r0 + r1 * r1 + r2 * r2
    for r in REV:
        d = theta1[r] - theta0[r]
        total += d * d
    return math.sqrt(total)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _clamp_box_one(theta, lower, upper, out) -> None:
    """``RangeOfMotion.clamp(θ, "attitude")`` of one state, into ``out``.

    As the reference: each attitude vector is first canonicalised (angle wrapped into
    [0, pi]); a joint inside its box keeps its input components bit for bit, a joint
    outside gets its canonical components clipped. 1-DOF joints are clipped as they are.
    """
    for j in range(N_DOF):
        out[j] = theta[j]
    for s in SPH:
        v0 = theta[s]
        v1 = theta[s + 1]
        v2 = theta[s + 2]
        angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if angle > math.pi:
            # rotations.wrap_angle: (x + pi) % 2 pi - pi (Python's float modulo)
            wrapped = ((angle + math.pi) % (2 * math.pi)) - math.pi
            scale = wrapped / angle
            v0 *= scale
            v1 *= scale
            v2 *= scale
        bad = (
            (v0 < lower[s])
            or (v0 > upper[s])
            or (v1 < lower[s + 1])
            or (v1 > upper[s + 1])
            or (v2 < lower[s + 2])
            or (v2 > upper[s + 2])
        )
        if bad:
            out[s] = min(max(v0, lower[s]), upper[s])
            out[s + 1] = min(max(v1, lower[s + 1]), upper[s + 1])
            out[s + 2] = min(max(v2, lower[s + 2]), upper[s + 2])
    for r in REV:
        v = theta[r]
        if v < lower[r] or v > upper[r]:
            out[r] = min(max(v, lower[r]), upper[r])


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac):
    """``e = W (f_o(θ) - y_o)`` and ``jac = W J_o(θ)`` (the fit's residual and Jacobian)."""
    pose_jacobian_kernel(theta, chain, points, jac_full)
    m = obs_index.shape[0]
    for a in range(m):
        raw[a] = points[obs_index[a]] - y_o[a]
        raw_jac[a, :] = jac_full[obs_index[a], :]
    np.dot(whiten, raw, e)
    np.dot(whiten, raw_jac, jac)


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def solve_spd(system, rhs, chol, out) -> None:
    """``out = system⁻¹ rhs`` for a symmetric positive definite (19, 19) ``system``.

    Cholesky and two triangular substitutions in loops: the damped normal matrix
    ``JᵀJ + μ I`` (μ > 0) is SPD, and LAPACK's general solver costs more in call
    overhead than the arithmetic at this size. Falls back to LU when the factorisation
    meets a non-positive pivot (rounding on a numerically singular system).
    """
    n = system.shape[0]
    for j in range(n):
        d = system[j, j]
        for k in range(j):
            d -= chol[j, k] * chol[j, k]
        if not d > 0.0:
            out[:] = np.linalg.solve(system, rhs)
            return
        d = math.sqrt(d)
        chol[j, j] = d
        for i in range(j + 1, n):
            v = system[i, j]
            for k in range(j):
                v -= chol[i, k] * chol[j, k]
            chol[i, j] = v / d
    for i in range(n):
        v = rhs[i]
        for k in range(i):
            v -= chol[i, k] * out[k]
        out[i] = v / chol[i, i]
    for i in range(n - 1, -1, -1):
        v = out[i]
        for k in range(i + 1, n):
            v -= chol[k, i] * out[k]
        out[i] = v / chol[i, i]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def points_one(theta, chain, points) -> None:
    """Forward kinematics of one state into ``points`` (36,)."""
    rt = rotmat(theta[0], theta[1], theta[2])
    for k in range(4):
        s = 3 + 4 * k
        c = limb_constants(chain, k)
        p = limb_points(rt, c, theta[s], theta[s + 1], theta[s + 2], theta[s + 3])
        for j in range(9):
            points[9 * k + j] = p[j]


@njit(cache=CACHE, fastmath=False, error_model="numpy")
def _residual_only(theta, chain, y_o, obs_index, whiten, points, raw, e) -> None:
    """``e = W (f_o(θ) - y_o)``."""
    points_one(theta, chain, points)
    m = obs_index.shape[0]
    for a in range(m):
        raw[a] = points[obs_index[a]] - y_o[a]
    np.dot(whiten, raw, e)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def fit_pose_kernel(
    initial,
    chain,
    y_o,
    obs_index,
    whiten,
    damping,
    max_iterations,
    tolerance,
    use_box,
    lower,
    upper,
    max_damping,
    theta_out,
):
    """``fitting.fit_pose`` without a prior, the projection a box: one compiled call.

    The same Levenberg-Marquardt iteration, step for step (see that function). Returns
    ``(iterations, residual_norm, converged)``; the state goes into ``theta_out``.
    """
    m = obs_index.shape[0]
    theta = np.empty(N_DOF)
    if use_box:
        _clamp_box_one(initial, lower, upper, theta)
    else:
        theta[:] = initial
    points = np.empty(N_OBS)
    jac_full = np.empty((N_OBS, N_DOF))
    e = np.empty(m)
    e_new = np.empty(m)
    jac = np.empty((m, N_DOF))
    raw = np.empty(m)
    raw_jac = np.empty((m, N_DOF))
    hessian = np.empty((N_DOF, N_DOF))
    gradient = np.empty(N_DOF)
    _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac)
    jac_t = np.ascontiguousarray(jac.T)
    np.dot(jac_t, jac, hessian)
    np.dot(jac_t, e, gradient)
    cost = 0.5 * np.dot(e, e)
    mu = 0.0
    for j in range(N_DOF):
        mu = max(mu, hessian[j, j])
    mu = damping * mu
    if not mu > 0:
        mu = damping
    nu = 2.0
    converged = np.max(np.abs(gradient)) <= tolerance
    iterations = 0
    candidate = np.empty(N_DOF)
    moved_state = np.empty(N_DOF)
    system = np.empty((N_DOF, N_DOF))
    chol = np.zeros((N_DOF, N_DOF))
    step = np.empty(N_DOF)
    minus_gradient = np.empty(N_DOF)
    while not converged and iterations < max_iterations:
        iterations += 1
        system[:, :] = hessian
        for j in range(N_DOF):
            system[j, j] += mu
            minus_gradient[j] = -gradient[j]
        solve_spd(system, minus_gradient, chol, step)
        if use_box:
            integrate_one(theta, step, moved_state)
            _clamp_box_one(moved_state, lower, upper, candidate)
            moved = _difference_norm(theta, candidate)
        else:
            integrate_one(theta, step, candidate)
            moved = math.sqrt(np.dot(step, step))
        if moved <= tolerance * (math.sqrt(np.dot(theta, theta)) + tolerance):
            converged = True
            break
        _residual_only(candidate, chain, y_o, obs_index, whiten, points, raw, e_new)
        cost_new = 0.5 * np.dot(e_new, e_new)
        predicted = 0.5 * np.dot(step, mu * step - gradient)
        gain = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if cost_new < cost and gain > 0:
            theta[:] = candidate
            cost = cost_new
            _whitened(theta, chain, y_o, obs_index, whiten, points, jac_full, raw, raw_jac, e, jac)
            jac_t[:, :] = jac.T
            np.dot(jac_t, jac, hessian)
            np.dot(jac_t, e, gradient)
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            nu = 2.0
            converged = np.max(np.abs(gradient)) <= tolerance
        else:
            mu *= nu
            nu *= 2.0
            if mu > max_damping:
                converged = True
                break
    theta_out[:] = theta
    return iterations, math.sqrt(np.dot(e, e)), converged


def pose_jacobian(skeleton: Skeleton, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics and its Jacobian of one state: compiled ``kinematics.jacobian``.

    Parameters
    ----------
    skeleton : Skeleton
    theta : array, shape (19,)

    Returns
    -------
    points : array, shape (36,)
        As :func:`forward_kinematics` (metres, body frame).
    jacobian : array, shape (36, 19)
        W.r.t. the local tangent, as :func:`jointbench.models.kinematics.jacobian`.
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(N_DOF)
    points = np.empty(N_OBS)
    jac = np.empty((N_OBS, N_DOF))
    pose_jacobian_kernel(theta, chain_constants(skeleton), points, jac)
    return points, jac


def clamp_box(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``RangeOfMotion.clamp(θ, "attitude")`` of one state, given the box's bounds.

    Parameters
    ----------
    theta : array, shape (19,)
    lower, upper : array, shape (19,)
        ``RangeOfMotion.lower`` and ``.upper`` (radians).

    Returns
    -------
    array, shape (19,)
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(N_DOF)
    out = np.empty(N_DOF)
    _clamp_box_one(
        theta,
        np.ascontiguousarray(lower, dtype=np.float64),
        np.ascontiguousarray(upper, dtype=np.float64),
        out,
    )
    return out
