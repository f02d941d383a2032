"""The sensor's own joint orientations as joint angles (the ``passthrough`` estimator)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar

import numpy as np

from jointbench.estimators.base import Estimate, Estimator, Frame
from jointbench.estimators.params import AppliesWhen, Doc, Interval, documented
from jointbench.estimators.passthrough_kernels import passthrough_kernel
from jointbench.models import rotations
from jointbench.models.kinematics import segment_rotations
from jointbench.models.skeleton import (
    BONE_DIRECTIONS,
    JOINT_SLICES,
    LIMBS,
    N_DOF,
    REVOLUTE_AXES,
    SEGMENT_NAMES,
    Skeleton,
)

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration

SEGMENT_INDEX = {name: i for i, name in enumerate(SEGMENT_NAMES)}
#: Indices (in SEGMENT_NAMES) of the limb segments, the ones whose flips are corrected.
LIMB_INDEX = np.array([SEGMENT_INDEX[s] for s in SEGMENT_NAMES[1:]])
#: Half-turn about each limb segment's long axis, in its own frame (9, 3, 3); identity
#: for the trunk, whose flips are not corrected.
HALF_TURNS = np.stack(
    [np.eye(3)]
    + [rotations.axis_angle(BONE_DIRECTIONS[s], np.array(np.pi)) for s in SEGMENT_NAMES[1:]]
)
#: How far from orthonormal a sensor matrix may be (float32 middleware output is ~1e-7);
#: anything worse is not an orientation and counts as missing.
ORTHONORMAL_TOLERANCE = 1e-3
#: (joint, parent segment or None, child segment) for every joint, in state order.
JOINT_SEGMENTS: tuple[tuple[str, str | None, str], ...] = (
    ("trunk", None, "trunk"),
    *(
        pair
        for prox, rev, upper, lower in LIMBS
        for pair in ((prox, "trunk", upper), (rev, upper, lower))
    ),
)

# The joint table of the compiled step (passthrough_kernel), in JOINT_SEGMENTS order:
# parent segment (-1: none), child segment, first state index, 1-DOF axis (zero: 3-DOF).
_JOINT_PARENT = np.array([-1 if p is None else SEGMENT_INDEX[p] for _, p, _ in JOINT_SEGMENTS])
_JOINT_CHILD = np.array([SEGMENT_INDEX[c] for _, _, c in JOINT_SEGMENTS])
_JOINT_START = np.array([JOINT_SLICES[j].start for j, _, _ in JOINT_SEGMENTS])
_JOINT_AXIS = np.stack(
    [
        REVOLUTE_AXES[j] if JOINT_SLICES[j].stop - JOINT_SLICES[j].start == 1 else np.zeros(3)
        for j, _, _ in JOINT_SEGMENTS
    ]
).astype(float)
_HALF_TURNS_C = np.ascontiguousarray(HALF_TURNS, dtype=float)


@documented
@dataclass(kw_only=True)
class SensorPassthrough(Estimator):
    """The sensor middleware's segment orientations turned into joint attitude vectors.

    The paper's "NITE" baseline (De Rosario et al. 2014): "the output of NITE, given as
    rotation matrices, was transformed into attitude vectors"; "as data analysis
    revealed frequent axial flips of the limbs, as if an axial rotation of 180° along
    their long axes had been added, an opposite rotation was introduced at such
    discontinuities".

    Algorithm, per frame, from ``Frame.segment_rotations`` (the sensor's global
    orientations mapped to body axes and the model's segment frames by the calibration's
    ``segment_alignment``; readers turn NITE's global matrices and Kinect v2's
    hierarchical orientations alike into global ones):

    1. Flip correction (``correct_flips``), per limb segment: a half-turn ``H`` about
       the segment's long axis is kept on or off. With ``R`` the orientation with the
       current ``H`` applied and ``P`` the last corrected orientation (at the start: the
       model's at ``θ0``), when ``angle(Pᵀ R) > flip_threshold_deg`` and
       ``angle(Pᵀ R H) < 180° - flip_threshold_deg`` (the jump is, to within the
       threshold, a half-turn about the long axis: a jump of the long axis itself is
       not a flip), the flip is toggled: the half-turn is undone and stays undone until
       the sensor flips back. The trunk is not corrected (the paper corrects the limbs).
       On the 140 UI-PRMD Kinect v2 repetitions of s01–s02 the default threshold toggles
       35 times (thighs and shanks of m02, m03, m06), 150° toggles 16 times.
    2. Joints: trunk ``log(R_trunk)``; a 3-DOF joint ``log(R_parentᵀ R_child)``; a 1-DOF
       joint the twist of ``R_parentᵀ R_child`` about its axis
       (:func:`jointbench.models.rotations.revolute_angle`).

    A joint whose segments' orientations are missing (NaN, or not a rotation matrix)
    holds its last value
    (``partial=True``); while some joint has never been seen the estimate is not valid
    (NaN state). ``partial`` is also set when the frame has untracked points: the
    sensor's orientations of those joints rest on the same failed tracking. Positions
    are not used otherwise.

    Speed: a frame is one compiled call
    (``jointbench.estimators.passthrough_kernels.passthrough_kernel``:
    the orthonormality check, the flip correction and scipy's matrix-to-quaternion
    conversion reproduced, orthonormalisation included), tested equal, frame by frame,
    to the numpy step it replaces (``reference_step`` in ``tests/test_passthrough.py``).

    {parameters}

    Notes
    -----
    Diagnostics, every frame (``Estimate.diagnostics``):

    flips : int
        Flips toggled at this frame.
    flipped_segments : int
        Limb segments whose half-turn correction is on after this frame.
    missing_segments : int
        Segments without an orientation in this frame.

    References
    ----------
    De Rosario H. et al. (2014), "Correction of joint angles from Kinect for balance
    exercising and assessment", J. Appl. Biomech. 30(2).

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
    >>> est = SensorPassthrough()
    >>> traj = run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(0))
    >>> bool(np.allclose(traj.states, truth, atol=1e-9))
    True
    >>> SensorPassthrough(flip_threshold_deg=180.0).check_params()
    Traceback (most recent call last):
    ...
    ValueError: flip_threshold_deg must be a finite number in (0, 180), got 180.0
    """

    name: ClassVar[str] = "passthrough"
    needs_orientations: ClassVar[bool] = True
    # Exact orientations give the exact state: only the round trip through rotation
    # vectors and matrices remains (1e-6 rad leaves room for float error, nothing else).
    recovery_tolerance: ClassVar[float] = 1e-6

    correct_flips: Annotated[bool, Doc("Undo the axial flips (the paper's correction).")] = True
    flip_threshold_deg: Annotated[
        float,
        Interval(0.0, 180.0, closed="neither"),
        AppliesWhen("correct_flips", (True,)),
        Doc(
            "Smallest frame-to-frame rotation of a segment, degrees, taken for a\n"
            "discontinuity. At 30 Hz real segments turn a few degrees per frame."
        ),
    ] = 90.0

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        self.check_params()
        theta0 = np.asarray(calibration.theta0, float)
        self.previous_ = segment_rotations(model, theta0[None])[0]
        self.flipped_ = np.zeros(len(SEGMENT_NAMES), bool)
        self.state_ = np.full(N_DOF, np.nan)
        self.seen_ = np.zeros(len(JOINT_SEGMENTS), bool)
        self.threshold_ = float(np.deg2rad(self.flip_threshold_deg))
        self.present_ = np.zeros(len(SEGMENT_NAMES), bool)

    def step(self, frame: Frame) -> Estimate:
        n_seg = len(SEGMENT_NAMES)
        if frame.segment_rotations is None:
            rots = np.full((n_seg, 3, 3), np.nan)
        else:
            rots = np.array(frame.segment_rotations, dtype=float).reshape(n_seg, 3, 3)
        present = self.present_
        flips, computed, n_present, n_flipped, all_seen = passthrough_kernel(
            rots,
            self.flipped_,
            self.previous_,
            _HALF_TURNS_C,
            LIMB_INDEX,
            self.threshold_,
            bool(self.correct_flips),
            ORTHONORMAL_TOLERANCE,
            _JOINT_PARENT,
            _JOINT_CHILD,
            _JOINT_START,
            _JOINT_AXIS,
            self.state_,
            self.seen_,
            present,
        )
        return self.estimate_from(frame, flips, computed, n_present, n_flipped, all_seen)

    def estimate_from(
        self,
        frame: Frame,
        flips: int,
        computed: int,
        n_present: int,
        n_flipped: int,
        all_seen: bool,
    ) -> Estimate:
        """The frame's :class:`Estimate` from the compiled step's counts (run state read)."""
        untracked = not bool(np.asarray(frame.tracked).all())
        partial = computed < len(JOINT_SEGMENTS) or untracked
        diagnostics = {
            "flips": int(flips),
            "flipped_segments": int(n_flipped),
            "missing_segments": int(len(SEGMENT_NAMES) - n_present),
        }
        if not all_seen:
            return Estimate(
                state=np.full(N_DOF, np.nan), valid=False, partial=True, diagnostics=diagnostics
            )
        return Estimate(state=self.state_.copy(), partial=partial, diagnostics=diagnostics)
