"""A partitioned stage's proposal by one compiled call a step: the random walk with its
range-of-motion check (a round of redraws), and the fit's draws with theirs.

The bootstrap proposal of a partitioned stage (``motion.trim_reject`` of the restricted
random walk, with the stage's joints judged in anatomical angles) was, per stage, a
walk call, a check call and the Python between them, then the same again for every
round of redraws (issue 16). :func:`walk_codes` does one round's walk and check in one
call, on every particle or on the rows to redraw: the restricted walk's
``manifold._integrate_some_kernel`` and the check's ``rom._anatomical_codes_some_kernel``
themselves, so the same numbers bit for bit and the same random stream (the caller draws
the normals as the walk did, ``rng.standard_normal((rows, len(dofs)))``).
:func:`fit_draws` does the fit proposal's draw of rows, its draws around the fit and
their check in one call the same way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jointbench.models.kernels.manifold import (
    _draws_around_kernel,
    _integrate_some_kernel,
    _moved_flags,
)
from jointbench.models.kernels.resampling import _without_replacement_kernel
from jointbench.models.kernels.rom import _anatomical_codes_some_kernel
from jointbench.models.kernels.scalar import CACHE, as_states
from jointbench.models.limits import RangeOfMotion


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _walk_codes_kernel(
    previous, normals, rows, all_rows, dofs, scale, moved, lower, upper, joints, out, codes
) -> int:
    """Walk ``previous``'s rows (all, or ``rows``) into ``out``'s and code them."""
    if all_rows:
        _integrate_some_kernel(previous, normals, dofs, scale, moved, out)
        return _anatomical_codes_some_kernel(out, lower, upper, joints, codes)
    m = rows.shape[0]
    walked = np.empty((m, 19))
    for i in range(m):
        for j in range(19):
            walked[i, j] = previous[rows[i], j]
    _integrate_some_kernel(walked, normals, dofs, scale, moved, walked)
    undecided = _anatomical_codes_some_kernel(walked, lower, upper, joints, codes)
    for i in range(m):
        for j in range(19):
            out[rows[i], j] = walked[i, j]
    return undecided


def walk_codes(
    previous: np.ndarray,
    normals: np.ndarray,
    rows: np.ndarray | None,
    dofs: np.ndarray,
    step_sd: np.ndarray,
    rom: RangeOfMotion,
    joints: np.ndarray,
    out: np.ndarray,
) -> tuple[np.ndarray, int]:
    """One round of a stage's walk with its anatomical check, in one call.

    ``out[r] = random_walk(previous[r], dofs)`` for the rows ``r`` walked (the restricted
    walk: ``dofs`` move by ``step_sd * normals``, the other DOFs copied), and the
    check's code of each walked row (``rom.INSIDE``, ``OUTSIDE`` or ``UNDECIDED``, the
    codes of :func:`jointbench.models.kernels.rom.within_anatomical_joints`, which
    decides the undecided ones in numpy).

    Parameters
    ----------
    previous : array, shape (N, 19)
        The particles before the stage, radians.
    normals : array, shape (M, len(dofs))
        Standard normal draws, row i for the i-th walked row, column k for ``dofs[k]``.
    rows : array of int, shape (M,), or None
        The rows to walk (a round of redraws); None: all N (then M = N).
    dofs : array of int
        The stage's DOFs, whole joints.
    step_sd : array, shape (19,)
        The walk's SD per DOF, radians.
    rom : RangeOfMotion
    joints : array of int, shape (9,)
        ``rom.joint_flags`` of the joints judged.
    out : array, shape (N, 19)
        Written in the walked rows only.

    Returns
    -------
    codes : array of int8, shape (M,)
    undecided : int
        How many codes are ``UNDECIDED``.
    """
    previous = as_states(previous, "previous")
    dofs = np.asarray(dofs, dtype=np.int64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    all_rows = rows is None
    m = previous.shape[0] if all_rows else len(rows)
    if normals.shape != (m, len(dofs)):
        raise ValueError(f"normals must have shape {(m, len(dofs))}, got {normals.shape}")
    if out.shape != previous.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape {previous.shape}")
    rows = _NO_ROWS if all_rows else np.asarray(rows, dtype=np.int64)
    codes = np.empty(m, dtype=np.int8)
    undecided = _walk_codes_kernel(
        previous,
        normals,
        rows,
        all_rows,
        dofs,
        np.ascontiguousarray(step_sd, dtype=np.float64),
        _moved_flags(dofs),
        rom.anatomical_lower,
        rom.anatomical_upper,
        joints,
        out,
        codes,
    )
    return codes, undecided


_NO_ROWS = np.empty(0, dtype=np.int64)


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _fit_draws_kernel(
    thetas, uniforms, centre, normals, dofs, scale, moved, lower, upper, joints, out, index, codes
) -> int:
    """``out = thetas`` with rows ``index`` (drawn without replacement) redrawn around
    ``centre`` on ``dofs``, and the codes of those rows."""
    n = thetas.shape[0]
    for i in range(n):
        for j in range(19):
            out[i, j] = thetas[i, j]
    _without_replacement_kernel(n, uniforms, index)
    m = index.shape[0]
    drawn = np.empty((m, 19))
    _draws_around_kernel(thetas, index, centre, normals, dofs, scale, moved, drawn)
    undecided = _anatomical_codes_some_kernel(drawn, lower, upper, joints, codes)
    for i in range(m):
        for j in range(19):
            out[index[i], j] = drawn[i, j]
    return undecided


def fit_draws(
    thetas: np.ndarray,
    uniforms: np.ndarray,
    centre: np.ndarray,
    normals: np.ndarray,
    dofs: np.ndarray,
    scale: np.ndarray,
    rom: RangeOfMotion,
    joints: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The fit proposal's draws on a partitioned stage, with their check, in one call.

    ``resampling.without_replacement(N, uniforms)`` picks the rows, ``draws_around``
    redraws their ``dofs`` around ``centre``, and the stage's anatomical check codes
    them: the kernels of those steps themselves (the same numbers bit for bit).

    Parameters
    ----------
    thetas : array, shape (N, 19)
        The stage's bootstrap proposal, radians.
    uniforms : array, shape (M,)
        ``rng.random(M)``, M the fit's share of the particles.
    centre : array, shape (19,)
        The frame's fitted posture, radians.
    normals : array, shape (M, len(dofs))
        Standard normal draws, column k for ``dofs[k]``.
    dofs : array of int
        The stage's DOFs, whole joints.
    scale : array, shape (19,)
        SD of the draws per DOF, radians.
    rom : RangeOfMotion
    joints : array of int, shape (9,)
        ``rom.joint_flags`` of the stage's joints.

    Returns
    -------
    out : array, shape (N, 19)
        ``thetas`` with the rows ``index`` redrawn.
    index : array of int, shape (M,)
    codes : array of int8, shape (M,)
        The redrawn rows' check codes (``rom.INSIDE``, ``OUTSIDE``, ``UNDECIDED``).
    undecided : int
    """
    thetas = as_states(thetas)
    n = thetas.shape[0]
    dofs = np.asarray(dofs, dtype=np.int64)
    uniforms = np.ascontiguousarray(uniforms, dtype=np.float64)
    m = len(uniforms)
    if uniforms.ndim != 1 or m > n:
        raise ValueError(f"uniforms must have shape (M,) with M <= {n}, got {uniforms.shape}")
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    if normals.shape != (m, len(dofs)):
        raise ValueError(f"normals must have shape {(m, len(dofs))}, got {normals.shape}")
    out = np.empty((n, 19))
    index = np.empty(m, dtype=np.int64)
    codes = np.empty(m, dtype=np.int8)
    undecided = _fit_draws_kernel(
        thetas,
        uniforms,
        np.ascontiguousarray(centre, dtype=np.float64),
        normals,
        dofs,
        np.ascontiguousarray(scale, dtype=np.float64),
        _moved_flags(dofs),
        rom.anatomical_lower,
        rom.anatomical_upper,
        joints,
        out,
        index,
        codes,
    )
    return out, index, codes, undecided
