"""An independent fused particle-filter step: the yardstick ``jointbench bench --reference`` times.

One numba function does, per frame and particle, what a bootstrap particle filter over
the 19-DOF skeleton must do at the least, with nothing shared with the estimators' code:

1. the random walk in the tangent space: a spherical joint's rotation vector ``r``
   becomes ``log(exp(r) exp(sd * z))``, a revolute angle ``a + sd * z``;
2. forward kinematics to the 12 tracked points relative to the trunk joint;
3. the Gaussian log-likelihood with the full observation covariance (whitened by its
   Cholesky factor, every point observed);
4. log-weights normalised by log-sum-exp, and systematic resampling every frame.

No range-of-motion trimming, missing points or diagnostics: it is a floor on the work,
to say how close jointbench's ``pf`` comes to a hand-fused kernel
(``jointbench bench --reference``). Only the skeleton's geometry (bone vectors, trunk
attachments, revolute axes) is read from
:mod:`jointbench.models.skeleton`; the rotation arithmetic is written out here on purpose.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_OBS,
    REVOLUTE_AXES,
    SPHERICAL_STARTS,
    TRUNK_ATTACHMENTS,
    Skeleton,
)

_ATTACH = {name: i for i, name in enumerate(TRUNK_ATTACHMENTS)}
#: Per limb: start of the proximal 3-DOF joint, index of the revolute joint, attachment row.
_LIMB_TABLE = np.array(
    [[JOINT_SLICES[p].start, JOINT_SLICES[r].start, _ATTACH[p]] for p, r, _u, _l in LIMBS],
    dtype=np.int64,
)
_AXES = np.stack([REVOLUTE_AXES[r] for _p, r, _u, _l in LIMBS])


@numba.njit(cache=True, inline="always")
def _exp(r0: float, r1: float, r2: float, out: np.ndarray) -> None:
    th = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if th < 1e-8:
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    out[0, 0] = 1.0 - b * (r1 * r1 + r2 * r2)
    out[0, 1] = -a * r2 + b * r0 * r1
    out[0, 2] = a * r1 + b * r0 * r2
    out[1, 0] = a * r2 + b * r0 * r1
    out[1, 1] = 1.0 - b * (r0 * r0 + r2 * r2)
    out[1, 2] = -a * r0 + b * r1 * r2
    out[2, 0] = -a * r1 + b * r0 * r2
    out[2, 1] = a * r0 + b * r1 * r2
    out[2, 2] = 1.0 - b * (r0 * r0 + r1 * r1)


@numba.njit(cache=True, inline="always")
def _mm(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    # Written out: numba's ``@`` calls BLAS, slow for 3x3.
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(cache=True, inline="always")
def _mv_add(a: np.ndarray, v: np.ndarray, base: np.ndarray, out: np.ndarray, k: int) -> None:
    """out[k:k+3] = base + a @ v."""
    for i in range(3):
        out[k + i] = base[i] + a[i, 0] * v[0] + a[i, 1] * v[1] + a[i, 2] * v[2]


@numba.njit(cache=True, inline="always")
def _log(m: np.ndarray, out: np.ndarray, k: int) -> None:
    c = min(1.0, max(-1.0, 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)))
    th = np.arccos(c)
    v0, v1, v2 = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]
    if th < 1e-6:
        f = 0.5 + th * th / 12.0
    elif th > np.pi - 1e-6:
        # Near pi: the axis from the symmetric part (its largest diagonal).
        d = np.array([m[0, 0], m[1, 1], m[2, 2]])
        i = int(np.argmax(d))
        axis = np.empty(3)
        axis[i] = np.sqrt(max(0.0, (d[i] + 1.0) / 2.0))
        for j in range(3):
            if j != i:
                axis[j] = (m[i, j] + m[j, i]) / (4.0 * axis[i])
        out[k], out[k + 1], out[k + 2] = th * axis[0], th * axis[1], th * axis[2]
        return
    else:
        f = th / (2.0 * np.sin(th))
    out[k], out[k + 1], out[k + 2] = f * v0, f * v1, f * v2


@numba.njit(cache=True)
def _filter(
    particles: np.ndarray,
    observations: np.ndarray,
    step_sd: np.ndarray,
    chol: np.ndarray,
    bones: np.ndarray,
    attach: np.ndarray,
    limb_table: np.ndarray,
    axes: np.ndarray,
    spherical_starts: np.ndarray,
    noise: np.ndarray,
    uniforms: np.ndarray,
) -> np.ndarray:
    n = particles.shape[0]
    n_frames = observations.shape[0]
    means = np.empty((n_frames, particles.shape[1]))
    logw = np.empty(n)
    pts = np.empty(N_OBS)
    resid = np.empty(N_OBS)
    ra, rb, rc = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    rt, ru, rl = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    new = np.empty_like(particles)
    zero3 = np.zeros(3)
    for t in range(n_frames):
        y = observations[t]
        for p in range(n):
            x = particles[p]
            z = noise[t, p]
            # 1. random walk (right perturbation on SO(3), additive on the revolute angles)
            for s in spherical_starts:
                _exp(x[s], x[s + 1], x[s + 2], ra)
                _exp(step_sd[s] * z[s], step_sd[s + 1] * z[s + 1], step_sd[s + 2] * z[s + 2], rb)
                _mm(ra, rb, rc)
                _log(rc, x, s)
            for k in range(limb_table.shape[0]):
                r = limb_table[k, 1]
                x[r] += step_sd[r] * z[r]
            # 2. forward kinematics
            _exp(x[0], x[1], x[2], rt)
            for k in range(limb_table.shape[0]):
                s, r, a = limb_table[k, 0], limb_table[k, 1], limb_table[k, 2]
                _exp(x[s], x[s + 1], x[s + 2], ra)
                _mm(rt, ra, ru)
                _exp(x[r] * axes[k, 0], x[r] * axes[k, 1], x[r] * axes[k, 2], rb)
                _mm(ru, rb, rl)
                _mv_add(rt, attach[a], zero3, pts, 9 * k)
                _mv_add(ru, bones[2 * k], pts[9 * k : 9 * k + 3], pts, 9 * k + 3)
                _mv_add(rl, bones[2 * k + 1], pts[9 * k + 3 : 9 * k + 6], pts, 9 * k + 6)
            # 3. Gaussian log-likelihood, full covariance: forward substitution L w = y - h(x)
            for i in range(N_OBS):
                acc = y[i] - pts[i]
                for j in range(i):
                    acc -= chol[i, j] * resid[j]
                resid[i] = acc / chol[i, i]
            acc = 0.0
            for i in range(N_OBS):
                acc += resid[i] * resid[i]
            logw[p] = -0.5 * acc
        # 4. normalise, estimate (weighted mean of the tangent coordinates), resample
        mx = logw.max()
        w = np.exp(logw - mx)
        w /= w.sum()
        for d in range(particles.shape[1]):
            acc = 0.0
            for i in range(n):
                acc += w[i] * particles[i, d]
            means[t, d] = acc
        cdf = np.cumsum(w)
        u = uniforms[t] / n
        j = 0
        for i in range(n):
            ui = u + i / n
            while j < n - 1 and cdf[j] < ui:
                j += 1
            new[i] = particles[j]
        particles[:] = new
    return means


def run_reference(
    skeleton: Skeleton,
    start: np.ndarray,
    observations: np.ndarray,
    step_sd: np.ndarray,
    obs_cov: np.ndarray,
    n_particles: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Filter a whole recording with the fused reference kernel.

    Parameters
    ----------
    skeleton : Skeleton
    start : array, shape (19,)
        Every particle's initial state.
    observations : array, shape (T, 36)
        Body-frame points relative to the trunk joint, all observed.
    step_sd : array, shape (19,)
        Random-walk SD per tangent coordinate, rad per frame.
    obs_cov : array, shape (36, 36)
        Observation covariance, m².
    n_particles : int
    rng : numpy.random.Generator
        Draws every normal and uniform before the loop (so the kernel is pure).

    Returns
    -------
    array, shape (T, 19)
        The weighted mean of the tangent coordinates per frame (a crude estimate: the
        kernel exists to be timed, not to be scored).
    """
    observations = np.ascontiguousarray(observations, dtype=float)
    n_frames = len(observations)
    particles = np.tile(np.asarray(start, float), (n_particles, 1))
    noise = rng.standard_normal((n_frames, n_particles, N_DOF))
    uniforms = rng.random(n_frames)
    return _filter(
        particles,
        observations,
        np.asarray(step_sd, float),
        np.linalg.cholesky(np.asarray(obs_cov, float)),
        np.ascontiguousarray(skeleton.bone_vectors),
        np.ascontiguousarray(skeleton.attachment_array),
        _LIMB_TABLE,
        _AXES,
        SPHERICAL_STARTS.astype(np.int64),
        noise,
        uniforms,
    )


def time_reference(
    skeleton: Skeleton,
    start: np.ndarray,
    observations: np.ndarray,
    step_sd: np.ndarray,
    obs_cov: np.ndarray,
    n_particles: int,
    repeats: int = 3,
    seed: int = 0,
) -> float:
    """Frames per second of :func:`run_reference` (best of ``repeats``, compiled first)."""
    rng = np.random.default_rng(seed)
    run_reference(skeleton, start, observations[:2], step_sd, obs_cov, n_particles, rng)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_reference(skeleton, start, observations, step_sd, obs_cov, n_particles, rng)
        best = min(best, time.perf_counter() - t0)
    return len(observations) / best
