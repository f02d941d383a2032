"""A Pinocchio model of the skeleton: the reference forward kinematics and the IK's model.

The model has the same kinematic tree as :mod:`jointbench.models.kinematics`:

* ``trunk``: the root, a spherical joint (``JointModelSpherical``) at the world origin,
  which is the trunk joint; the world frame is the body frame (x forward, y up, z right);
* ``r_shoulder``, ``l_shoulder``, ``r_hip``, ``l_hip``: spherical joints on the trunk at
  the skeleton's attachments;
* ``r_elbow``, ``l_elbow``, ``r_knee``, ``l_knee``: revolute joints
  (``JointModelRevoluteUnaligned``) about ``skeleton.REVOLUTE_AXES``, one bone length
  down the upper segment.

Joints are added in the state order of ``skeleton.JOINTS``, so Pinocchio's tangent vector
``v`` (``model.nv == 19``) has exactly the layout of the 19-DOF state and of the columns
of :func:`jointbench.models.kinematics.jacobian`. A spherical joint's tangent is the angular
velocity in its child (local) frame and ``pinocchio.integrate`` perturbs on the right,
as :func:`jointbench.models.rotations.integrate` does. Its configuration ``q``
(``model.nq == 24``) holds a unit quaternion ``(x, y, z, w)`` per spherical joint and an
angle per revolute joint.

Operational frames named as ``skeleton.MODEL_POINTS`` ("trunk" then ``POINTS``) sit at
the tracked points; each hand and foot frame is one bone length past its elbow or knee.

Following Pinocchio's design, the ``pinocchio.Model`` is immutable once built and every
user holds its own ``pinocchio.Data`` workspace: :class:`PinocchioKinematics` is one such
user, not safe to share between threads.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from jointbench.models import rotations
from jointbench.models.skeleton import (
    JOINT_SLICES,
    JOINTS,
    LIMB_SEGMENTS,
    LIMBS,
    MODEL_POINTS,
    N_DOF,
    N_OBS,
    POINTS,
    REVOLUTE_AXES,
    SEGMENTS,
    Skeleton,
)

#: Frame type of the tracked-point frames.
POINT_FRAME_TYPE = pin.FrameType.OP_FRAME


#: The tracked point at the distal end of each segment (hands and feet for the lower ones).
_DISTAL_POINT = {segment: distal for segment, _joint, distal in SEGMENTS}


def _translation(vector: np.ndarray) -> pin.SE3:
    return pin.SE3(np.eye(3), np.asarray(vector, dtype=float).copy())


def build_model(skeleton: Skeleton) -> pin.Model:
    """The Pinocchio model of ``skeleton``, with ``nv == 19`` in state order.

    Parameters
    ----------
    skeleton : Skeleton
        Segment lengths and trunk attachments (metres).

    Returns
    -------
    pinocchio.Model
        Joints named as ``skeleton.JOINT_NAMES``; operational frames named as
        ``skeleton.MODEL_POINTS`` at the trunk joint and the 12 tracked points.
    """
    model = pin.Model()
    model.name = "jointbench_skeleton"
    bones = dict(zip(LIMB_SEGMENTS, skeleton.bone_vectors, strict=True))
    # Each elbow or knee sits one upper-segment bone from its shoulder or hip.
    upper_bone_of = {rev: bones[upper] for _prox, rev, upper, _lower in LIMBS}
    parent_of = {prox: "trunk" for prox, _rev, _u, _l in LIMBS}
    parent_of.update({rev: prox for prox, rev, _u, _l in LIMBS})

    joint_ids: dict[str, int] = {}
    for name, n_dof in JOINTS:
        if name == "trunk":
            parent, placement = 0, pin.SE3.Identity()
        elif n_dof == 3:
            parent, placement = joint_ids["trunk"], _translation(skeleton.attachments[name])
        else:
            parent, placement = joint_ids[parent_of[name]], _translation(upper_bone_of[name])
        if n_dof == 3:
            joint_model = pin.JointModelSpherical()
        else:
            joint_model = pin.JointModelRevoluteUnaligned(REVOLUTE_AXES[name].astype(float))
        joint_ids[name] = model.addJoint(parent, joint_model, placement, name)

    # Tracked-point frames: each 3-DOF and 1-DOF joint carries a frame at its own origin;
    # the hands and feet are one bone past the elbow or knee.
    model.addFrame(pin.Frame("trunk", joint_ids["trunk"], pin.SE3.Identity(), POINT_FRAME_TYPE))
    for prox, rev, _upper, lower in LIMBS:
        distal = _DISTAL_POINT[lower]
        model.addFrame(pin.Frame(prox, joint_ids[prox], pin.SE3.Identity(), POINT_FRAME_TYPE))
        model.addFrame(pin.Frame(rev, joint_ids[rev], pin.SE3.Identity(), POINT_FRAME_TYPE))
        model.addFrame(
            pin.Frame(distal, joint_ids[rev], _translation(bones[lower]), POINT_FRAME_TYPE)
        )

    _check_layout(model)
    return model


def _check_layout(model: pin.Model) -> None:
    """Fail loudly if Pinocchio's tangent layout is not the state layout."""
    if model.nv != N_DOF:
        raise RuntimeError(f"Pinocchio model has nv={model.nv}, expected {N_DOF}")
    for name, _n in JOINTS:
        joint = model.joints[model.getJointId(name)]
        if joint.idx_v != JOINT_SLICES[name].start:
            raise RuntimeError(f"joint {name} has idx_v={joint.idx_v}, not its state index")
    missing = [p for p in MODEL_POINTS if not model.existFrame(p)]
    if missing:
        raise RuntimeError(f"Pinocchio model lacks frames for {missing}")


def _q_slices(model: pin.Model) -> dict[str, slice]:
    out = {}
    for name, _n in JOINTS:
        joint = model.joints[model.getJointId(name)]
        out[name] = slice(joint.idx_q, joint.idx_q + joint.nq)
    return out


def state_to_q(theta: np.ndarray, model: pin.Model | None = None) -> np.ndarray:
    """Pinocchio configuration of a state, (19,) -> (24,).

    Parameters
    ----------
    theta : array, shape (19,)
        The state (attitude vectors, radians).
    model : pinocchio.Model, optional
        The model whose ``idx_q`` to follow; any model from :func:`build_model` has the
        same layout, which is used when omitted.

    Returns
    -------
    array, shape (24,)
        A unit quaternion ``(x, y, z, w)`` per spherical joint, an angle per revolute joint.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (N_DOF,):
        raise ValueError(f"a state has shape ({N_DOF},), got {theta.shape}")
    slices = _q_slices(model) if model is not None else _DEFAULT_Q_SLICES
    q = np.empty(_NQ)
    for name, n_dof in JOINTS:
        part = theta[JOINT_SLICES[name]]
        q[slices[name]] = rotations.rotvec_to_quaternion(part) if n_dof == 3 else part
    return q


def q_to_state(q: np.ndarray, model: pin.Model | None = None) -> np.ndarray:
    """State of a Pinocchio configuration, (24,) -> (19,); rotation angles in [0, pi].

    Inverse of :func:`state_to_q` up to the choice of the rotation vector of each
    spherical joint (the canonical one is returned).
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (_NQ,):
        raise ValueError(f"a configuration has shape ({_NQ},), got {q.shape}")
    slices = _q_slices(model) if model is not None else _DEFAULT_Q_SLICES
    theta = np.empty(N_DOF)
    for name, n_dof in JOINTS:
        part = q[slices[name]]
        theta[JOINT_SLICES[name]] = rotations.quaternion_to_rotvec(part) if n_dof == 3 else part
    return theta


class PinocchioKinematics:
    """Forward kinematics, Jacobian and configuration algebra through Pinocchio.

    Holds the immutable model of one skeleton and its own ``pinocchio.Data`` workspace
    (one instance per thread).

    Parameters
    ----------
    skeleton : Skeleton
        The subject's body model.

    Attributes
    ----------
    model : pinocchio.Model
        The model from :func:`build_model` (do not modify it).
    data : pinocchio.Data
        This instance's workspace.
    point_frame_ids : array, shape (12,)
        Frame index of each of ``skeleton.POINTS``.
    """

    def __init__(self, skeleton: Skeleton) -> None:
        self.skeleton = skeleton
        self.model = build_model(skeleton)
        self.data = self.model.createData()
        self.point_frame_ids = np.array([self.model.getFrameId(p) for p in POINTS])
        self.trunk_frame_id = self.model.getFrameId("trunk")

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """Tracked points relative to the trunk joint, body frame, metres.

        Parameters
        ----------
        theta : array, shape (19,) or (N, 19)

        Returns
        -------
        array, shape (36,) or (N, 36)
            Flattened point-major as ``skeleton.POINTS`` (the observation layout).
        """
        theta = np.asarray(theta, dtype=float)
        if theta.ndim == 2:
            return (
                np.stack([self.forward(t) for t in theta]) if len(theta) else np.empty((0, N_OBS))
            )
        pin.framesForwardKinematics(self.model, self.data, state_to_q(theta, self.model))
        origin = self.data.oMf[self.trunk_frame_id].translation
        return np.concatenate(
            [self.data.oMf[int(f)].translation - origin for f in self.point_frame_ids]
        )

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`forward` w.r.t. the local tangent ``v``.

        The linear rows of each point frame's Jacobian in ``LOCAL_WORLD_ALIGNED``: the
        body-frame velocity of the point per unit tangent component (the trunk joint is the
        world origin and does not move).

        Parameters
        ----------
        theta : array, shape (19,) or (N, 19)

        Returns
        -------
        array, shape (36, 19) or (N, 36, 19)
        """
        theta = np.asarray(theta, dtype=float)
        if theta.ndim == 2:
            return (
                np.stack([self.jacobian(t) for t in theta])
                if len(theta)
                else np.empty((0, N_OBS, N_DOF))
            )
        pin.computeJointJacobians(self.model, self.data, state_to_q(theta, self.model))
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        rows = [
            pin.getFrameJacobian(self.model, self.data, int(f), frame)[:3]
            for f in self.point_frame_ids
        ]
        return np.concatenate(rows, axis=0)

    def integrate(self, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``theta`` moved by the tangent vector ``v`` (``pinocchio.integrate``), (19,)."""
        q = pin.integrate(self.model, state_to_q(theta, self.model), _tangent(v))
        return q_to_state(q, self.model)

    def difference(self, theta0: np.ndarray, theta1: np.ndarray) -> np.ndarray:
        """Tangent vector taking ``theta0`` to ``theta1`` (``pinocchio.difference``), (19,)."""
        return np.asarray(
            pin.difference(
                self.model, state_to_q(theta0, self.model), state_to_q(theta1, self.model)
            )
        )


def _tangent(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (N_DOF,):
        raise ValueError(f"a tangent vector has shape ({N_DOF},), got {v.shape}")
    return v


# The configuration layout is the same for every skeleton: compute it once.
_LAYOUT_MODEL = build_model(Skeleton.default())
_NQ: int = _LAYOUT_MODEL.nq
_DEFAULT_Q_SLICES = _q_slices(_LAYOUT_MODEL)
