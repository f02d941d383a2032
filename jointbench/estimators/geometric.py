"""Joint angles straight from the raw joint positions (the ``geometric`` estimator)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np

from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.models.fitting import geometric_pose
from jointbench.models.skeleton import JOINT_NAMES, JOINT_SLICES, N_DOF, Skeleton

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

#: Choices for the axial rotation of a straight limb.
STRAIGHT_AXIAL = ("previous", "zero")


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

    Hyperparameters
    ---------------
    straight_threshold_deg : float
        Flexion (degrees) below which a limb counts as straight, in [0, 90). Noise in the
        points turns the plane's normal by about (point noise / segment length) /
        sin(flexion): at 10° and 1 cm on 0.4 m segments, some 8°.
    straight_axial : str
        ``"previous"`` or ``"zero"``: the axial rotation of a straight limb.

    Diagnostics (every frame)
    -------------------------
    straight_limbs : int
        Limbs whose axial rotation was not determined by their points at this frame.
    held_joints : int
        Joints that held their last value at this frame.
    """

    name: ClassVar[str] = "geometric"
    # Noiseless positions of bent limbs determine every angle exactly: only float error
    # in building and composing frames remains.
    recovery_tolerance: ClassVar[float] = 1e-6

    straight_threshold_deg: float = 10.0
    straight_axial: Literal["previous", "zero"] = "previous"

    def check_params(self) -> None:
        if not isinstance(self.straight_threshold_deg, int | float) or not (
            0.0 <= self.straight_threshold_deg < 90.0
        ):
            raise ValueError(
                "straight_threshold_deg must be in [0, 90) degrees, got "
                f"{self.straight_threshold_deg!r}"
            )
        if self.straight_axial not in STRAIGHT_AXIAL:
            raise ValueError(
                f"straight_axial must be one of {', '.join(map(repr, STRAIGHT_AXIAL))}, "
                f"got {self.straight_axial!r}"
            )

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
