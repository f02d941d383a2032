"""All rotation arithmetic of jointbench, in one place.

Built on :class:`scipy.spatial.transform.Rotation`. Attitude vectors are rotation
vectors (axis times angle, radians, Woltring 1994). Conventions (CONVENTIONS.md):

* ``aRb`` maps coordinates in frame b to frame a; a joint's rotation is
  ``parentRchild`` (the child's frame expressed in its parent's).
* The state manifold is the product of SO(3) for the 3-DOF joints and the real line for
  the 1-DOF joints. ``integrate`` and ``difference`` act on the right (in the child's
  local frame), like Pinocchio: ``integrate(q, difference(q, p)) == p``.
* Anatomical angles of a hip or knee are the intrinsic Cardan sequence Z-X'-Y''
  (flexion, adduction, internal rotation) of Wu et al. (2002), the same signs on both
  sides: the left side is mirrored through the sagittal plane first. Flexion is read in
  the hip's sense (about +z, the distal end forward). The knee flexes the other way
  (about -z, foot backward), so a knee's anatomical flexion is *minus* the first angle;
  its adduction and internal rotation read as named.

Nothing outside this module does ``a - b`` on attitude vectors.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from jointbench.models.skeleton import (
    JOINT_SLICES,
    JOINTS,
    N_DOF,
    REVOLUTE_AXES,
    REVOLUTE_INDEX,
    SPHERICAL_STARTS,
)

#: The ISB lower-limb Cardan sequence (intrinsic): flexion about z, adduction about
#: the floating x', internal rotation about the distal y''.
ANATOMICAL_SEQUENCE = "ZXY"
ANATOMICAL_COMPONENTS = ("flexion", "abduction", "rotation")
#: Mirror through the sagittal plane (z -> -z) that maps a left joint onto a right one.
_MIRROR = np.diag([1.0, 1.0, -1.0])


# --- SO(3) -----------------------------------------------------------------------


def exp(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors, shape (..., 3) -> (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    flat = rotvec.reshape(-1, 3)
    return Rotation.from_rotvec(flat).as_matrix().reshape(*rotvec.shape[:-1], 3, 3)


def log(matrix: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices, shape (..., 3, 3) -> (..., 3); angle in [0, pi]."""
    matrix = np.asarray(matrix, dtype=float)
    flat = matrix.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(*matrix.shape[:-2], 3)


def rotvec_to_quaternion(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions, scalar last ``(x, y, z, w)`` as Pinocchio and scipy, (..., 3) -> (..., 4).

    The sign is chosen with ``w >= 0``.
    """
    rotvec = np.asarray(rotvec, dtype=float)
    flat = rotvec.reshape(-1, 3)
    quat = Rotation.from_rotvec(flat).as_quat(canonical=True)
    return quat.reshape(*rotvec.shape[:-1], 4)


def quaternion_to_rotvec(quat: np.ndarray) -> np.ndarray:
    """Rotation vectors (angle in [0, pi]) of quaternions ``(x, y, z, w)``, (..., 4) -> (..., 3).

    The quaternions are normalised first; ``q`` and ``-q`` give the same rotation vector.
    """
    quat = np.asarray(quat, dtype=float)
    flat = quat.reshape(-1, 4)
    return Rotation.from_quat(flat).as_rotvec().reshape(*quat.shape[:-1], 3)


def compose_rotvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector of ``exp(a) @ exp(b)``, broadcasting over leading axes."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    # Copies: broadcast views share memory, which scipy must not see as writable input.
    ra = Rotation.from_rotvec(np.array(a.reshape(-1, 3)))
    rb = Rotation.from_rotvec(np.array(b.reshape(-1, 3)))
    return (ra * rb).as_rotvec().reshape(a.shape)


def relative_rotvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector of ``exp(a).T @ exp(b)``: b seen from a (right difference)."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    ra = Rotation.from_rotvec(np.array(a.reshape(-1, 3)))
    rb = Rotation.from_rotvec(np.array(b.reshape(-1, 3)))
    return (ra.inv() * rb).as_rotvec().reshape(a.shape)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, float) + np.pi) % (2 * np.pi) - np.pi


def wrap_about(angle: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Angles wrapped into the 360° window centred on ``centre``: [centre - pi, centre + pi).

    Parameters
    ----------
    angle : array, shape (...)
        Radians; NaN stays NaN.
    centre : array, broadcastable to ``angle``
        Radians, e.g. the middle of a joint's range of motion.

    Returns
    -------
    array, shape of the broadcast
        ``angle`` plus the multiple of 2π that brings it into the window: the same
        rotation, only its branch changes.
    """
    angle = np.asarray(angle, float)
    centre = np.asarray(centre, float)
    # Whole turns to remove; an angle already inside is returned bit for bit (no
    # centre + (angle - centre) rounding), so wrapping never perturbs the tables.
    turns = np.floor((angle - centre + np.pi) / (2 * np.pi))
    return angle - turns * (2 * np.pi)


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about one fixed unit axis, shape (...,) -> (..., 3, 3)."""
    angle = np.asarray(angle, float)
    return exp(angle[..., None] * np.asarray(axis, float))


def mean_rotvec(rotvecs: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted (chordal L2) mean of rotation vectors, shape (N, 3) -> (3,).

    Respects the wrap at pi: two rotations of +179 deg and -179 deg about one axis
    average to 180 deg, not to 0.
    """
    return Rotation.from_rotvec(np.asarray(rotvecs, float)).mean(weights=weights).as_rotvec()


# --- the 19-DOF state manifold ---------------------------------------------------


def _split(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    theta = np.asarray(theta, dtype=float)
    if theta.shape[-1] != N_DOF:
        raise ValueError(f"a state has {N_DOF} elements, got shape {theta.shape}")
    idx = SPHERICAL_STARTS[:, None] + np.arange(3)
    return theta[..., idx], theta[..., REVOLUTE_INDEX]


def _join(spherical: np.ndarray, revolute: np.ndarray) -> np.ndarray:
    out = np.empty((*spherical.shape[:-2], N_DOF))
    out[..., SPHERICAL_STARTS[:, None] + np.arange(3)] = spherical
    out[..., REVOLUTE_INDEX] = revolute
    return out


def integrate(theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``theta`` moved by the tangent vector ``delta`` (local frame), shape (..., 19)."""
    sph, rev = _split(theta)
    dsph, drev = _split(delta)
    return _join(compose_rotvec(sph, dsph), rev + drev)


def difference(theta0: np.ndarray, theta1: np.ndarray) -> np.ndarray:
    """Tangent vector ``delta`` with ``integrate(theta0, delta) == theta1``, shape (..., 19).

    For 3-DOF joints this is the rotation vector of ``exp(a0).T @ exp(a1)``, so it never
    jumps at the +-pi wrap of the attitude vectors themselves.
    """
    sph0, rev0 = _split(theta0)
    sph1, rev1 = _split(theta1)
    return _join(relative_rotvec(sph0, sph1), rev1 - rev0)


def canonical(theta: np.ndarray) -> np.ndarray:
    """The same posture with every attitude vector's angle in [0, pi], shape (..., 19)."""
    sph, rev = _split(theta)
    return _join(log(exp(sph)), rev)


def weighted_mean(thetas: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean posture of states (N, 19) with weights (N,) summing to anything positive."""
    thetas = np.asarray(thetas, dtype=float)
    if weights is None:
        weights = np.full(len(thetas), 1.0 / len(thetas))
    weights = np.asarray(weights, float) / np.sum(weights)
    sph, rev = _split(thetas)
    out_sph = np.stack([mean_rotvec(sph[:, j], weights) for j in range(sph.shape[1])])
    return _join(out_sph, weights @ rev)


def tangent_covariance(
    thetas: np.ndarray, mean: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Weighted covariance (19, 19) of states around ``mean`` in its tangent space."""
    d = difference(mean, thetas)
    if weights is None:
        weights = np.full(len(thetas), 1.0 / len(thetas))
    weights = np.asarray(weights, float) / np.sum(weights)
    return (d * weights[:, None]).T @ d


def joint_rotvecs(theta: np.ndarray) -> dict[str, np.ndarray]:
    """Each joint's attitude vector ``parentRchild`` as a rotation vector, shape (..., 3)."""
    theta = np.asarray(theta, dtype=float)
    out = {}
    for name, n in JOINTS:
        s = JOINT_SLICES[name]
        if n == 3:
            out[name] = theta[..., s]
        else:
            out[name] = theta[..., s] * REVOLUTE_AXES[name]
    return out


def joint_matrices(theta: np.ndarray) -> dict[str, np.ndarray]:
    """Each joint's rotation ``parentRchild``, shape (..., 3, 3)."""
    return {name: exp(v) for name, v in joint_rotvecs(theta).items()}


def revolute_angle(name: str, matrix: np.ndarray) -> np.ndarray:
    """Best 1-DOF angle of joint ``name`` for a full rotation (projection on its axis)."""
    # Swing-twist decomposition: the twist about the joint axis, exact for pure axis
    # rotations and the closest 1-DOF rotation otherwise.
    matrix = np.asarray(matrix, float)
    q = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat()
    angle = 2.0 * np.arctan2(q[:, :3] @ REVOLUTE_AXES[name], q[:, 3])
    return wrap_angle(angle).reshape(matrix.shape[:-2])


# --- anatomical angles -----------------------------------------------------------


def anatomical_angles(matrix: np.ndarray, side: str) -> np.ndarray:
    """Flexion, adduction, internal rotation (radians) of a joint rotation.

    Parameters
    ----------
    matrix : array, shape (..., 3, 3)
        ``proximalRdistal`` in body axes (x forward, y up, z right).
    side : {"right", "left"}
        Left joints are mirrored first so that the signs read the same on both sides.

    Returns
    -------
    array, shape (..., 3)
        Intrinsic Z-X'-Y'' Cardan angles: flexion (+), adduction (+), internal rotation (+).
        Flexion in the hip's sense (distal end forward): negate it for a knee.
    """
    m = _mirror(np.asarray(matrix, float), side)
    flat = m.reshape(-1, 3, 3)
    angles = Rotation.from_matrix(flat).as_euler(ANATOMICAL_SEQUENCE)
    return angles.reshape(*m.shape[:-2], 3)


def from_anatomical(angles: np.ndarray, side: str) -> np.ndarray:
    """Inverse of :func:`anatomical_angles`: (..., 3) radians -> (..., 3, 3)."""
    angles = np.asarray(angles, float)
    m = Rotation.from_euler(ANATOMICAL_SEQUENCE, angles.reshape(-1, 3)).as_matrix()
    return _mirror(m.reshape(*angles.shape[:-1], 3, 3), side)


def mirror_matrix(side: str) -> np.ndarray:
    """The change of axes :func:`anatomical_angles` applies to a ``side`` joint, (3, 3).

    ``M R M`` is what the angles are read from: the sagittal mirror (z -> -z) that
    :func:`_mirror` applies on the left, the identity on the right. For compiled kernels
    that take the convention as an argument instead of repeating it.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return _MIRROR.copy() if side == "left" else np.eye(3)


def _mirror(matrix: np.ndarray, side: str) -> np.ndarray:
    if side == "right":
        return matrix
    if side == "left":
        return _MIRROR @ matrix @ _MIRROR
    raise ValueError(f"side must be 'right' or 'left', got {side!r}")


def error_attitude(estimate: np.ndarray, gold: np.ndarray) -> np.ndarray:
    """Error attitude matrices: the rotation taking the gold standard to the estimate.

    The estimate is modelled as a motion artefact on the correct movement,
    ``R_estimate = R_gold @ E``; returns ``E = R_gold.T @ R_estimate``, shape (..., 3, 3).
    """
    return np.swapaxes(np.asarray(gold, float), -1, -2) @ np.asarray(estimate, float)


def rotation_angle(matrix: np.ndarray) -> np.ndarray:
    """Angle in [0, pi] of rotation matrices: the module of their attitude vectors."""
    # arccos of the trace is ill-conditioned near 0 and pi: the rotation vector is not.
    return np.linalg.norm(log(matrix), axis=-1)
