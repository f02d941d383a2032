"""Joint angles straight from the raw joint positions (the ``geometric`` estimator)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal, get_args

import numpy as np

from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.params import Doc, Interval, documented
from jointbench.models.fitting import geometric_pose
from jointbench.models.skeleton import JOINT_NAMES, JOINT_SLICES, N_DOF, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

#: Choices for the axial rotation of a straight limb.
StraightAxial = Literal["previous", "zero"]
STRAIGHT_AXIAL = get_args(StraightAxial)


@documented
@dataclass(kw_only=True)
class GeometricAngles(Estimator):
    """Joint angles computed frame by frame from the raw joint positions.

    The baseline many labs use with depth cameras: segment frames built from the
    positions, no model fit, no filtering.

    Algorithm, per frame, on the points relative to the trunk joint in body axes
    (:func:`jointbench.models.fitting.geometric_pose`):

    1. Trunk frame from the shoulders and hips (y mid-hips → mid-shoulders, z left →
       right hip orthogonalised, x = y × z); the trunk's rotation is that frame times
       the transpose of the same frame built from the skeleton's attachments (identity
       for a calibrated skeleton standing as at calibration).
    2. Each limb, in the trunk frame: the upper segment's long axis is proximal → middle
       point (hip → knee, shoulder → elbow); the flexion of the 1-DOF joint is the angle
       between the upper and lower segments (``atan2(|d × s|, d · s)``, in [0, π]: a
       hyperextended knee reads as flexed). When that angle is at least
       ``straight_threshold_deg``, the plane of the three points fixes the upper
       segment's axial rotation: its 1-DOF joint axis is the plane's normal
       ``(d × s)/|d × s|``. Otherwise the limb is straight and the axial rotation
       undetermined: ``straight_axial = "previous"`` keeps the previous frame's (the
       previous joint rotation turned by the smallest rotation that brings its long axis
       onto the new one), ``"zero"`` takes the smallest rotation from the reference
       posture (no axial rotation, in the swing-twist sense); both start from zero.
    3. 3-DOF joints: the upper segment's frame relative to the trunk's, as a rotation
       vector; 1-DOF joints: the flexion angle.

    Missing points: a joint whose points are missing holds its last value
    (``partial=True``), all joints when a trunk point is missing; a missing distal
    point leaves the upper segment's axial rotation as for a straight limb. While some
    joint has never been computed the estimate is not valid (NaN state).

    {parameters}

    Notes
    -----
    Diagnostics, every frame (``Estimate.diagnostics``):

    straight_limbs : int
        Limbs whose axial rotation was not determined by their points at this frame.
    held_joints : int
        Joints that held their last value at this frame.

    References
    ----------
    Wu G. et al. (2002, 2005), ISB recommendations on joint coordinate systems, J.
    Biomech. 35(4), 38(5): the segment frames built from landmarks.

    Examples
    --------
    >>> import numpy as np
    >>> from jointbench.estimators.base import Observations, run
    >>> from jointbench.estimators.noise import NoiseModel
    >>> from jointbench.models.calibration import Calibration
    >>> from jointbench.models.kinematics import forward_kinematics, segment_rotations
    >>> from jointbench.models.skeleton import Skeleton
    >>> skeleton = Skeleton.default()
    >>> bent = np.zeros(19)
    >>> bent[[6, 10, 14, 18]] = np.deg2rad(30.0)  # elbows and knees
    >>> truth = np.tile(bent, (3, 1))
    >>> points = forward_kinematics(skeleton, truth).reshape(3, 12, 3)
    >>> obs = Observations(
    ...     np.arange(3) / 30, points, np.ones((3, 12), bool), segment_rotations(skeleton, truth)
    ... )
    >>> cal = Calibration(skeleton=skeleton, theta0=truth[0], body_R_sensor=np.eye(3))
    >>> traj = run(GeometricAngles(), obs, cal, NoiseModel.paper(), np.random.default_rng(0))
    >>> bool(np.allclose(traj.states, truth, atol=1e-9))
    True
    >>> GeometricAngles(straight_axial="keep").check_params()
    Traceback (most recent call last):
    ...
    ValueError: straight_axial: unknown value 'keep'; valid: 'previous', 'zero'
    """

    name: ClassVar[str] = "geometric"
    # Noiseless positions of bent limbs determine every angle exactly: only float error
    # in building and composing frames remains.
    recovery_tolerance: ClassVar[float] = 1e-6

    straight_threshold_deg: Annotated[
        float,
        Interval(0.0, 90.0, closed="left"),
        Doc(
            "Flexion (degrees) below which a limb counts as straight. Noise in the points\n"
            "turns the plane's normal by about (point noise / segment length) /\n"
            "sin(flexion): at 10° and 1 cm on 0.4 m segments, some 8°."
        ),
    ] = 10.0
    straight_axial: Annotated[
        StraightAxial, Doc("The axial rotation of a straight limb: the previous one, or none.")
    ] = "previous"

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        self.skeleton_ = model
        self.threshold_ = float(np.deg2rad(self.straight_threshold_deg))
        self.state_ = np.full(N_DOF, np.nan)
        self.limb_rotations_: dict[str, np.ndarray] = {}

    def step(self, frame: Frame) -> Estimate:
        tracked = np.asarray(frame.tracked, bool)
        pose = geometric_pose(
            self.skeleton_,
            frame.points,
            tracked,
            straight_threshold=self.threshold_,
            previous=self.limb_rotations_ if self.straight_axial == "previous" else None,
        )
        self.limb_rotations_.update(pose.limb_rotations)
        fresh = np.isfinite(pose.state)
        self.state_[fresh] = pose.state[fresh]
        held = sum(not fresh[JOINT_SLICES[j]].all() for j in JOINT_NAMES)
        diagnostics = {"straight_limbs": len(pose.straight), "held_joints": int(held)}
        partial = held > 0 or not bool(tracked.all())
        if np.any(np.isnan(self.state_)):
            return Estimate(
                state=np.full(N_DOF, np.nan), valid=False, partial=True, diagnostics=diagnostics
            )
        return Estimate(state=self.state_.copy(), partial=partial, diagnostics=diagnostics)
