"""The Pinocchio model: the reference the batched kinematics is tested against."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from jointbench.models import kinematics, rotations
from jointbench.models.pinocchio_model import (
    PinocchioKinematics,
    build_model,
    q_to_state,
    state_to_q,
)
from jointbench.models.skeleton import (
    JOINT_SLICES,
    JOINTS,
    LIMB_SEGMENTS,
    MODEL_POINTS,
    N_DOF,
    N_OBS,
    REVOLUTE_AXES,
    Skeleton,
)


def other_skeleton() -> Skeleton:
    return Skeleton(
        segment_lengths=dict(zip(LIMB_SEGMENTS, np.linspace(0.25, 0.45, 8), strict=True)),
        attachments={
            "r_shoulder": [0.02, 0.21, 0.19],
            "l_shoulder": [-0.01, 0.23, -0.16],
            "r_hip": [0.015, -0.24, 0.095],
            "l_hip": [-0.01, -0.26, -0.085],
        },
    )


SKELETONS = {"default": Skeleton.default(), "asymmetric": other_skeleton()}


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Attitude vectors of every size, a quarter of each joint right below pi."""
    thetas = rotations.canonical(rng.normal(size=(n, N_DOF)) * 1.7)
    for name, k in JOINTS:
        rows = rng.choice(n, size=n // 4, replace=False)
        if k == 3:
            v = rng.normal(size=(len(rows), 3))
            gap = 10.0 ** rng.uniform(-9, -2, size=(len(rows), 1))
            thetas[rows, JOINT_SLICES[name]] = (
                v / np.linalg.norm(v, axis=1, keepdims=True) * (np.pi - gap)
            )
        else:
            thetas[rows, JOINT_SLICES[name]] = rng.uniform(-np.pi, np.pi, size=(len(rows), 1))
    return thetas


@pytest.fixture(scope="module", params=sorted(SKELETONS))
def pk(request) -> PinocchioKinematics:
    return PinocchioKinematics(SKELETONS[request.param])


# --- structure ----------------------------------------------------------------------


def test_model_layout_is_the_state_layout() -> None:
    model = build_model(Skeleton.default())
    assert (model.nq, model.nv) == (24, N_DOF)
    assert [model.names[i] for i in range(1, model.njoints)] == [n for n, _ in JOINTS]
    for name, k in JOINTS:
        joint = model.joints[model.getJointId(name)]
        assert joint.idx_v == JOINT_SLICES[name].start
        assert joint.nv == k
        assert joint.shortname() == (
            "JointModelSpherical" if k == 3 else "JointModelRevoluteUnaligned"
        )
    for name, axis in REVOLUTE_AXES.items():
        np.testing.assert_array_equal(model.joints[model.getJointId(name)].extract().axis, axis)
    frames = [f.name for f in model.frames if f.type == pin.FrameType.OP_FRAME]
    assert frames == list(MODEL_POINTS)
    # The root is at the world origin: the trunk joint is the body frame's origin.
    assert np.allclose(model.jointPlacements[model.getJointId("trunk")].homogeneous, np.eye(4))


def test_neutral_configuration_is_the_null_state() -> None:
    model = build_model(Skeleton.default())
    np.testing.assert_allclose(q_to_state(pin.neutral(model)), np.zeros(N_DOF))
    np.testing.assert_allclose(state_to_q(np.zeros(N_DOF)), pin.neutral(model))


def test_state_q_round_trip() -> None:
    model = build_model(Skeleton.default())
    rng = np.random.default_rng(0)
    for theta in random_states(rng, 50):
        q = state_to_q(theta, model)
        assert pin.isNormalized(model, q)
        for name, k in JOINTS:
            joint = model.joints[model.getJointId(name)]
            part = q[joint.idx_q : joint.idx_q + joint.nq]
            if k == 3:  # (x, y, z, w) of the joint's rotation
                np.testing.assert_allclose(
                    rotations.exp(rotations.quaternion_to_rotvec(part)),
                    rotations.exp(theta[JOINT_SLICES[name]]),
                    atol=1e-12,
                )
            else:
                assert part[0] == theta[JOINT_SLICES[name]][0]
        back = q_to_state(q, model)
        np.testing.assert_allclose(rotations.difference(theta, back), 0, atol=1e-9)
        np.testing.assert_allclose(q_to_state(q), back)


def test_conversions_validate_shapes() -> None:
    with pytest.raises(ValueError, match="shape"):
        state_to_q(np.zeros(18))
    with pytest.raises(ValueError, match="shape"):
        q_to_state(np.zeros(19))


# --- forward kinematics and Jacobian -------------------------------------------------


def test_forward_kinematics_agrees_with_pinocchio(pk: PinocchioKinematics) -> None:
    rng = np.random.default_rng(1)
    thetas = random_states(rng, 200)
    ours = kinematics.forward_kinematics(pk.skeleton, thetas)
    theirs = pk.forward(thetas)
    assert theirs.shape == (200, N_OBS)
    assert np.max(np.abs(ours - theirs)) < 1e-9


def test_forward_of_one_state(pk: PinocchioKinematics) -> None:
    theta = random_states(np.random.default_rng(2), 4)[0]
    y = pk.forward(theta)
    assert y.shape == (N_OBS,)
    np.testing.assert_allclose(
        y, kinematics.forward_kinematics(pk.skeleton, theta[None])[0], atol=1e-12
    )


def test_jacobian_agrees_with_pinocchio(pk: PinocchioKinematics) -> None:
    rng = np.random.default_rng(3)
    thetas = random_states(rng, 60)
    ours = kinematics.jacobian(pk.skeleton, thetas)
    theirs = pk.jacobian(thetas)
    assert theirs.shape == (60, N_OBS, N_DOF)
    assert np.max(np.abs(ours - theirs)) < 1e-9


def test_pinocchio_jacobian_matches_finite_differences(pk: PinocchioKinematics) -> None:
    rng = np.random.default_rng(4)
    eps = 1e-6
    for theta in random_states(rng, 8):
        steps = np.eye(N_DOF) * eps
        plus = rotations.integrate(np.broadcast_to(theta, (N_DOF, N_DOF)), steps)
        minus = rotations.integrate(np.broadcast_to(theta, (N_DOF, N_DOF)), -steps)
        fd = (pk.forward(plus) - pk.forward(minus)).T / (2 * eps)
        np.testing.assert_allclose(pk.jacobian(theta), fd, atol=1e-8)


# --- configuration algebra -------------------------------------------------------------


def test_integrate_agrees_with_rotations(pk: PinocchioKinematics) -> None:
    rng = np.random.default_rng(5)
    thetas = random_states(rng, 40)
    tangents = rng.normal(size=(40, N_DOF)) * 0.8
    for theta, v in zip(thetas, tangents, strict=True):
        ours = rotations.integrate(theta, v)
        theirs = pk.integrate(theta, v)
        np.testing.assert_allclose(rotations.difference(ours, theirs), 0, atol=1e-9)


def test_difference_agrees_with_rotations(pk: PinocchioKinematics) -> None:
    rng = np.random.default_rng(6)
    a, b = random_states(rng, 40), random_states(rng, 40)
    for t0, t1 in zip(a, b, strict=True):
        ours = rotations.difference(t0, t1)
        theirs = pk.difference(t0, t1)
        sph_ours, rev_ours = rotations._split(ours)
        sph_theirs, rev_theirs = rotations._split(theirs)
        # Equal as rotations (at exactly pi the sign of a rotation vector is a free choice).
        np.testing.assert_allclose(rotations.exp(sph_ours), rotations.exp(sph_theirs), atol=1e-9)
        np.testing.assert_allclose(rev_ours, rev_theirs, atol=1e-12)
        # And Pinocchio's difference integrates back to the target.
        np.testing.assert_allclose(rotations.difference(t1, pk.integrate(t0, theirs)), 0, atol=1e-8)


def test_each_instance_has_its_own_workspace() -> None:
    a = PinocchioKinematics(Skeleton.default())
    b = PinocchioKinematics(Skeleton.default())
    assert a.data is not b.data
    theta = random_states(np.random.default_rng(7), 2)
    ya = a.forward(theta[0])
    b.forward(theta[1])
    np.testing.assert_array_equal(a.forward(theta[0]), ya)
