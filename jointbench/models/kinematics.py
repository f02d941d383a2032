"""The observation model: batched forward kinematics and its Jacobian.

``forward_kinematics(skeleton, thetas)`` maps states (N, 19) to the 12 tracked points
relative to the trunk joint, (N, 36), in the body frame. It is the one observation
model of jointbench: the particle filter's likelihood, the UKF's measurement function
and the IK residual all call it (or :mod:`jointbench.models.fast`, its compiled twin,
tested equal to it). Pinocchio (:mod:`jointbench.models.pinocchio_model`) is the
reference it is tested against.
"""

from __future__ import annotations

import numpy as np

from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    N_OBS,
    REVOLUTE_AXES,
    TRUNK_ATTACHMENTS,
    Skeleton,
)

_ATTACH_INDEX = {name: i for i, name in enumerate(TRUNK_ATTACHMENTS)}


def rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors, (..., 3) -> (..., 3, 3), vectorised numpy.

    Equal to :func:`jointbench.models.rotations.exp`; faster for the many small batches
    of the kinematics, and exact near zero (second-order series below 1e-8 rad).
    """
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1)
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    x, y, z = rotvec[..., 0], rotvec[..., 1], rotvec[..., 2]
    zero = np.zeros_like(x)
    k = np.stack(
        [
            np.stack([zero, -z, y], -1),
            np.stack([z, zero, -x], -1),
            np.stack([-y, x, zero], -1),
        ],
        -2,
    )
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _chain(skeleton: Skeleton, thetas: np.ndarray):
    """Joint positions, joint axes and segment rotations for a batch of states."""
    thetas = np.asarray(thetas, dtype=float)
    if thetas.ndim != 2 or thetas.shape[1] != N_DOF:
        raise ValueError(f"states must have shape (N, {N_DOF}), got {thetas.shape}")
    bones = skeleton.bone_vectors
    attach = skeleton.attachment_array
    r_trunk = rodrigues(thetas[:, JOINT_SLICES["trunk"]])
    limbs = []
    for k, (prox, rev, _upper, _lower) in enumerate(LIMBS):
        p_prox = r_trunk @ attach[_ATTACH_INDEX[prox]]
        r_upper = r_trunk @ rodrigues(thetas[:, JOINT_SLICES[prox]])
        p_mid = p_prox + r_upper @ bones[2 * k]
        axis = REVOLUTE_AXES[rev]
        r_lower = r_upper @ rodrigues(thetas[:, JOINT_SLICES[rev]] * axis)
        p_dist = p_mid + r_lower @ bones[2 * k + 1]
        limbs.append((p_prox, p_mid, p_dist, r_upper, r_lower))
    return r_trunk, limbs


def forward_kinematics(skeleton: Skeleton, thetas: np.ndarray) -> np.ndarray:
    """Tracked points relative to the trunk joint, (N, 19) -> (N, 36), metres, body frame."""
    _, limbs = _chain(skeleton, thetas)
    pts = [p for (p_prox, p_mid, p_dist, _, _) in limbs for p in (p_prox, p_mid, p_dist)]
    return np.stack(pts, axis=1).reshape(len(pts[0]), N_OBS)


def segment_rotations(skeleton: Skeleton, thetas: np.ndarray) -> np.ndarray:
    """Body-frame rotation of every segment in ``SEGMENT_NAMES`` order, (N, 9, 3, 3)."""
    r_trunk, limbs = _chain(skeleton, thetas)
    mats = [r_trunk]
    for *_, r_upper, r_lower in limbs:
        mats += [r_upper, r_lower]
    return np.stack(mats, axis=1)


def jacobian(skeleton: Skeleton, thetas: np.ndarray) -> np.ndarray:
    """Jacobian of :func:`forward_kinematics` w.r.t. the local tangent, (N, 36, 19).

    Column ``i`` is ``d y / d delta_i`` at ``delta = 0`` for the state
    ``integrate(theta, delta)`` (Pinocchio's convention for spherical joints).
    """
    r_trunk, limbs = _chain(skeleton, thetas)
    n = r_trunk.shape[0]
    jac = np.zeros((n, 12, 3, N_DOF))
    all_points = np.stack([p for limb in limbs for p in limb[:3]], axis=1)  # (N, 12, 3)
    # Trunk: rotating about its own axes (trunk joint at the origin) moves every point.
    for i in range(3):
        w = r_trunk[:, :, i]
        jac[:, :, :, i] = np.cross(w[:, None, :], all_points)
    for k, (prox, rev, _u, _l) in enumerate(LIMBS):
        p_prox, p_mid, p_dist, r_upper, _ = limbs[k]
        downstream = np.stack([p_mid, p_dist], axis=1) - p_prox[:, None, :]
        s = JOINT_SLICES[prox].start
        for i in range(3):
            w = r_upper[:, :, i]
            jac[:, 3 * k + 1 : 3 * k + 3, :, s + i] = np.cross(w[:, None, :], downstream)
        w = r_upper @ REVOLUTE_AXES[rev]
        jac[:, 3 * k + 2, :, JOINT_SLICES[rev].start] = np.cross(w, p_dist - p_mid)
    return jac.reshape(n, N_OBS, N_DOF)
