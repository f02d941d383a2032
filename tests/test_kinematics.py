"""The batched forward kinematics, its Jacobian and the Rodrigues kernel."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.models import kinematics, rotations
from jointbench.models.skeleton import (
    JOINT_SLICES,
    LIMB_SEGMENTS,
    LIMBS,
    N_DOF,
    N_OBS,
    POINTS,
    SEGMENT_NAMES,
    SEGMENTS,
    Skeleton,
)

SKELETON = Skeleton.default()


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States with attitude vectors of every size up to just below pi."""
    thetas = rotations.canonical(rng.normal(size=(n, N_DOF)) * 1.5)
    # A few joints right at the wrap, where attitude-vector arithmetic is fragile.
    near_pi = rng.normal(size=(n, 3))
    near_pi *= (np.pi - 1e-6) / np.linalg.norm(near_pi, axis=1, keepdims=True)
    thetas[: n // 4, JOINT_SLICES["r_hip"]] = near_pi[: n // 4]
    return thetas


def other_skeleton() -> Skeleton:
    return Skeleton(
        segment_lengths=dict(zip(LIMB_SEGMENTS, np.linspace(0.23, 0.47, 8), strict=True)),
        attachments={
            "r_shoulder": [0.03, 0.25, 0.2],
            "l_shoulder": [-0.02, 0.24, -0.17],
            "r_hip": [0.01, -0.22, 0.1],
            "l_hip": [0.0, -0.23, -0.08],
        },
    )


# --- Rodrigues -----------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 1e-14, 1e-9, 1e-8, 1.1e-8, 1e-6, 1e-3, 1.0, 3.0])
def test_rodrigues_equals_exp(angle: float) -> None:
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    v = axes * angle
    np.testing.assert_allclose(kinematics.rodrigues(v), rotations.exp(v), atol=1e-15)


@pytest.mark.parametrize("gap", [0.0, 1e-12, 1e-7, 1e-3])
def test_rodrigues_near_pi(gap: float) -> None:
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    v = axes * (np.pi - gap)
    m = kinematics.rodrigues(v)
    np.testing.assert_allclose(m, rotations.exp(v), atol=1e-14)
    np.testing.assert_allclose(
        m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-14)


def test_rodrigues_keeps_leading_shape() -> None:
    v = np.random.default_rng(2).normal(size=(4, 5, 3))
    m = kinematics.rodrigues(v)
    assert m.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(m[2, 3], rotations.exp(v[2, 3]), atol=1e-15)


# --- the null state ---------------------------------------------------------------------


def test_null_state_is_the_t_posture() -> None:
    sk = other_skeleton()
    y = kinematics.forward_kinematics(sk, np.zeros((1, N_DOF)))[0].reshape(-1, 3)
    p = dict(zip(POINTS, y, strict=True))
    L = sk.segment_lengths
    for side, lateral in (("r", 1.0), ("l", -1.0)):
        shoulder = sk.attachments[f"{side}_shoulder"]
        hip = sk.attachments[f"{side}_hip"]
        np.testing.assert_allclose(p[f"{side}_shoulder"], shoulder)
        # Arms horizontal to the sides...
        np.testing.assert_allclose(
            p[f"{side}_elbow"], shoulder + [0, 0, lateral * L[f"{side}_upper_arm"]]
        )
        np.testing.assert_allclose(
            p[f"{side}_hand"],
            shoulder + [0, 0, lateral * (L[f"{side}_upper_arm"] + L[f"{side}_forearm"])],
        )
        # ...legs straight down.
        np.testing.assert_allclose(p[f"{side}_hip"], hip)
        np.testing.assert_allclose(p[f"{side}_knee"], hip - [0, L[f"{side}_thigh"], 0])
        np.testing.assert_allclose(
            p[f"{side}_foot"], hip - [0, L[f"{side}_thigh"] + L[f"{side}_shank"], 0]
        )
    rot = kinematics.segment_rotations(sk, np.zeros((1, N_DOF)))[0]
    np.testing.assert_allclose(rot, np.broadcast_to(np.eye(3), (9, 3, 3)))


# --- segment rotations and forward kinematics -------------------------------------------


def test_segment_rotations_are_consistent_with_forward_kinematics() -> None:
    rng = np.random.default_rng(3)
    sk = other_skeleton()
    thetas = random_states(rng, 40)
    y = kinematics.forward_kinematics(sk, thetas).reshape(-1, 12, 3)
    rot = kinematics.segment_rotations(sk, thetas)
    assert rot.shape == (40, 9, 3, 3)
    p = {name: y[:, i] for i, name in enumerate(POINTS)}
    seg = {name: rot[:, i] for i, name in enumerate(SEGMENT_NAMES)}
    bones = dict(zip(LIMB_SEGMENTS, sk.bone_vectors, strict=True))
    # The trunk carries the attachments.
    for prox, _rev, _u, _l in LIMBS:
        np.testing.assert_allclose(p[prox], seg["trunk"] @ sk.attachments[prox], atol=1e-14)
    # Distal point = proximal point + R_segment @ bone vector, for every limb segment.
    for segment, joint, distal in SEGMENTS[1:]:
        np.testing.assert_allclose(p[distal], p[joint] + seg[segment] @ bones[segment], atol=1e-14)
    # Segment rotations are the products of the joint rotations down the chain.
    joints = rotations.joint_matrices(thetas)
    np.testing.assert_allclose(seg["trunk"], joints["trunk"], atol=1e-14)
    for prox, rev, upper, lower in LIMBS:
        np.testing.assert_allclose(seg[upper], joints["trunk"] @ joints[prox], atol=1e-14)
        np.testing.assert_allclose(seg[lower], seg[upper] @ joints[rev], atol=1e-14)


def test_forward_kinematics_is_invariant_to_the_wrap() -> None:
    # theta and the same posture with an attitude vector of angle beyond pi agree.
    rng = np.random.default_rng(4)
    thetas = random_states(rng, 10)
    wrapped = thetas.copy()
    v = wrapped[:, JOINT_SLICES["l_shoulder"]]
    n = np.linalg.norm(v, axis=1, keepdims=True)
    wrapped[:, JOINT_SLICES["l_shoulder"]] = v / n * (n - 2 * np.pi)
    np.testing.assert_allclose(
        kinematics.forward_kinematics(SKELETON, wrapped),
        kinematics.forward_kinematics(SKELETON, thetas),
        atol=1e-12,
    )


def test_forward_kinematics_validates_its_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        kinematics.forward_kinematics(SKELETON, np.zeros(N_DOF))
    with pytest.raises(ValueError, match="shape"):
        kinematics.forward_kinematics(SKELETON, np.zeros((3, 18)))


# --- the Jacobian ---------------------------------------------------------------------


def finite_difference_jacobian(sk: Skeleton, theta: np.ndarray, eps: float) -> np.ndarray:
    """Central differences of FK along each tangent direction, through rotations.integrate."""
    steps = np.eye(N_DOF) * eps
    plus = rotations.integrate(np.broadcast_to(theta, (N_DOF, N_DOF)), steps)
    minus = rotations.integrate(np.broadcast_to(theta, (N_DOF, N_DOF)), -steps)
    diff = kinematics.forward_kinematics(sk, plus) - kinematics.forward_kinematics(sk, minus)
    return diff.T / (2 * eps)  # (36, 19)


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(5)
    sk = other_skeleton()
    thetas = random_states(rng, 24)
    jac = kinematics.jacobian(sk, thetas)
    assert jac.shape == (24, N_OBS, N_DOF)
    for theta, j in zip(thetas, jac, strict=True):
        fd = finite_difference_jacobian(sk, theta, 1e-6)
        np.testing.assert_allclose(j, fd, atol=1e-8)


def test_jacobian_at_the_null_state_has_the_expected_structure() -> None:
    jac = kinematics.jacobian(SKELETON, np.zeros((1, N_DOF)))[0].reshape(12, 3, N_DOF)
    fd = finite_difference_jacobian(SKELETON, np.zeros(N_DOF), 1e-6).reshape(12, 3, N_DOF)
    np.testing.assert_allclose(jac, fd, atol=1e-9)
    # A knee moves only the foot, and at the T-posture only in the sagittal plane.
    knee = JOINT_SLICES["r_knee"].start
    moving = np.flatnonzero(np.abs(jac[:, :, knee]).sum(axis=1) > 0)
    assert [POINTS[i] for i in moving] == ["r_foot"]
    assert jac[POINTS.index("r_foot"), 0, knee] < 0  # flexion moves the foot backward
    # The right hip does not move the arms or the left leg.
    hip = JOINT_SLICES["r_hip"]
    moving = np.flatnonzero(np.abs(jac[:, :, hip]).sum(axis=(1, 2)) > 0)
    assert [POINTS[i] for i in moving] == ["r_knee", "r_foot"]
