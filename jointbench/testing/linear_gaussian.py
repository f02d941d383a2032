"""A random linear-Gaussian state-space problem and its textbook Kalman filter and smoother.

The oracle of the UKF tests: on a linear model the unscented filter and its RTS smoother
are exact, so they must equal these closed-form recursions (Kalman 1960; Rauch, Tung &
Striebel 1965). Missing observations update with the observed rows only.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class LinearGaussian(NamedTuple):
    """``x_t = a x_{t-1} + N(0, q)``, ``z_t = h x_t + N(0, r)`` on the ``masks`` rows."""

    a: np.ndarray  # (dx, dx)
    h: np.ndarray  # (dz, dx)
    q: np.ndarray  # (dx, dx)
    r: np.ndarray  # (dz, dz)
    x0: np.ndarray  # (dx,)
    p0: np.ndarray  # (dx, dx)
    zs: np.ndarray  # (steps, dz)
    masks: np.ndarray  # (steps, dz) bool


class KalmanRun(NamedTuple):
    """Per step: the predicted and filtered means and covariances, and log p(z_t | z_<t)."""

    predicted_x: np.ndarray  # (steps, dx)
    predicted_p: np.ndarray  # (steps, dx, dx)
    filtered_x: np.ndarray  # (steps, dx)
    filtered_p: np.ndarray  # (steps, dx, dx)
    log_likelihood: np.ndarray  # (steps,)


def random_spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """A random symmetric positive-definite (n, n) matrix, eigenvalues >= scale / 2."""
    a = rng.standard_normal((n, n))
    return scale * (a @ a.T / n + 0.5 * np.eye(n))


def random_problem(
    rng: np.random.Generator, steps: int, dx: int = 4, dz: int = 5
) -> LinearGaussian:
    """A random problem with frame 3 partly and frame 6 wholly unobserved (``steps > 6``)."""
    a = np.eye(dx) + 0.1 * rng.standard_normal((dx, dx))
    h = rng.standard_normal((dz, dx))
    q = random_spd(rng, dx, 0.05)
    r = random_spd(rng, dz, 0.2)
    x0 = rng.standard_normal(dx)
    p0 = random_spd(rng, dx, 1.0)
    zs = rng.standard_normal((steps, dz))
    masks = np.ones((steps, dz), bool)
    masks[3, [1, 4]] = False  # partial
    masks[6] = False  # nothing observed: predict only
    return LinearGaussian(a, h, q, r, x0, p0, zs, masks)


def kalman_filter(problem: LinearGaussian) -> KalmanRun:
    """The textbook Kalman filter, updating with the observed rows only."""
    a, h, q, r = problem.a, problem.h, problem.q, problem.r
    x, p = problem.x0.copy(), problem.p0.copy()
    px, pp, fx, fp, ll = [], [], [], [], []
    for z, m in zip(problem.zs, problem.masks, strict=True):
        x = a @ x
        p = a @ p @ a.T + q
        px.append(x.copy())
        pp.append(p.copy())
        loglik = 0.0
        if m.any():
            hm, rm = h[m], r[np.ix_(m, m)]
            s = hm @ p @ hm.T + rm
            k = p @ hm.T @ np.linalg.inv(s)
            nu = z[m] - hm @ x
            x = x + k @ nu
            p = p - k @ s @ k.T
            _, logdet = np.linalg.slogdet(2 * np.pi * s)
            loglik = -0.5 * (nu @ np.linalg.solve(s, nu) + logdet)
        fx.append(x.copy())
        fp.append(p.copy())
        ll.append(loglik)
    return KalmanRun(np.array(px), np.array(pp), np.array(fx), np.array(fp), np.array(ll))


def rts_smoother(problem: LinearGaussian, run: KalmanRun) -> tuple[np.ndarray, np.ndarray]:
    """The RTS smoother of a :func:`kalman_filter` run: smoothed means and covariances."""
    xs, ps = run.filtered_x, run.filtered_p
    sx, sp = [xs[-1]], [ps[-1]]
    for k in range(len(xs) - 2, -1, -1):
        g = ps[k] @ problem.a.T @ np.linalg.inv(run.predicted_p[k + 1])
        sx.insert(0, xs[k] + g @ (sx[0] - run.predicted_x[k + 1]))
        sp.insert(0, ps[k] + g @ (sp[0] - run.predicted_p[k + 1]) @ g.T)
    return np.array(sx), np.array(sp)
