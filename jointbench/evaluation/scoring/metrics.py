"""Scoring: joint angles and errors of an estimate against a gold standard, as pure functions.

As in De Rosario et al. (2014), "Comparison of joint rotations": the estimate is modelled
as the gold standard plus a motion artefact, ``R_estimate = R_gold E``. The **error
attitude vector** ε is the rotation vector of ``E = R_gold^T R_estimate``; its
**components** are the anatomical (Cardan Z-X'-Y'') angles of ``E`` (flexion, abduction,
rotation) and its **module** ``|ε|`` is the angle of ``E``.

Where the gold standard gives only anatomical angles (UI-PRMD's Plug-in-Gait), the
components are compared angle by angle (estimate angle minus gold angle, wrapped), after
mapping the gold standard's convention onto jointbench's in :data:`GOLD_CONVENTIONS`, the
one place where conventions are mapped; components whose meaning the convention has not
verified are left out (NaN) unless asked for. The module is then that of the rotation
rebuilt from the three gold angles, and undefined (NaN) when a component is missing.

Angle signs (CONVENTIONS.md): flexion, adduction ("abduction" column) and internal
rotation positive on both sides; knee flexion positive with the foot going backward.

Elbows flex about the body's y axis (+y right, -y left), not z: their angles are the
same Z-X'-Y'' sequence read in elbow axes (z' the flexion axis, y' the forearm's long
axis pointing proximally, x' = y' x z'), so that the ``flexion`` column is the hinge
angle (positive: hand forward from the T-posture), ``abduction`` the rotation about the
floating axis (the carrying angle) and ``rotation`` the axial rotation of the forearm.
Every array is radians; the study converts to degrees for its tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jointbench.models import rotations

if TYPE_CHECKING:
    from jointbench.models.kernels.anatomical import AnatomicalMap

#: Joints the harness can score, with their side and anatomical name.
SCORABLE_JOINTS: dict[str, tuple[str, str]] = {
    "r_hip": ("right", "hip"),
    "l_hip": ("left", "hip"),
    "r_knee": ("right", "knee"),
    "l_knee": ("left", "knee"),
    "r_shoulder": ("right", "shoulder"),
    "l_shoulder": ("left", "shoulder"),
    "r_elbow": ("right", "elbow"),
    "l_elbow": ("left", "elbow"),
}
#: The paper's analysis: hips and knees.
DEFAULT_JOINTS: tuple[str, ...] = ("r_hip", "l_hip", "r_knee", "l_knee")
COMPONENTS: tuple[str, ...] = rotations.ANATOMICAL_COMPONENTS  # flexion, abduction, rotation
ERROR_COMPONENTS: tuple[str, ...] = (*COMPONENTS, "module")

# rotations.anatomical_angles reads flexion about +z (thigh forward); the knee flexes about
# -z (foot backward, CONVENTIONS.md), so its flexion is the negated z angle.
_ANATOMICAL_SIGNS = {
    "hip": np.array([1.0, 1.0, 1.0]),
    "knee": np.array([-1.0, 1.0, 1.0]),
    "shoulder": np.array([1.0, 1.0, 1.0]),
    "elbow": np.array([1.0, 1.0, 1.0]),
}
# Change of axes ``elbow_axes = P body_axes`` that puts an elbow's flexion axis on z'
# (see the module docstring): a pure flexion about +y (right) or -y (left) becomes a
# rotation about +z'. Proper rotations, so P R P^T is again a rotation.
_ELBOW_AXES = {
    "right": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
    "left": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]),
}


def _anatomical(kind: str, side: str, matrices: np.ndarray) -> np.ndarray:
    """Anatomical angles of joint rotations (N, 3, 3) -> (N, 3), jointbench signs."""
    if kind == "elbow":
        p = _ELBOW_AXES[side]
        return rotations.anatomical_angles(p @ matrices @ p.T, "right") * _ANATOMICAL_SIGNS[kind]
    return rotations.anatomical_angles(matrices, side) * _ANATOMICAL_SIGNS[kind]


def anatomical_frame(joint: str) -> tuple[np.ndarray, np.ndarray]:
    """A joint's convention as numbers: its change of axes and its signs.

    :func:`joint_angles` reads a joint rotation ``R`` as the right-side Z-X'-Y'' angles
    of ``T R Tᵀ`` times ``signs``; this returns that ``T`` and ``signs`` from the same
    definitions (:data:`_ELBOW_AXES`, the sagittal mirror of
    :func:`jointbench.models.rotations.anatomical_angles`, :data:`_ANATOMICAL_SIGNS`),
    for the compiled map (:func:`anatomical_map`), which takes them as arguments.

    Parameters
    ----------
    joint : str
        A key of :data:`SCORABLE_JOINTS`.

    Returns
    -------
    frame : array, shape (3, 3)
        ``T``: entries 0 and ±1.
    signs : array, shape (3,)
        Factor of flexion, abduction, rotation.
    """
    side, kind = joint_kind(joint)
    frame = _ELBOW_AXES[side] if kind == "elbow" else rotations.mirror_matrix(side)
    return frame.copy(), _ANATOMICAL_SIGNS[kind].copy()


def anatomical_map(joints: tuple[str, ...]) -> AnatomicalMap:
    """The compiled :func:`estimated_angles` of several joints at once.

    Parameters
    ----------
    joints : tuple of str
        Keys of :data:`SCORABLE_JOINTS`.

    Returns
    -------
    AnatomicalMap
        Callable, states (N, 19) -> (N, J, 3) radians, equal to stacking
        ``estimated_angles(states, joint)`` over ``joints`` (to 1e-12 rad, tested);
        NaN rows for non-finite states.
    """
    # Imported here: its module loads numba (0.1-0.3 s), which the tables' readers (the
    # report) never need; the scoring that calls this compiles the map anyway.
    from jointbench.models.kernels.anatomical import AnatomicalMap

    joints = tuple(joints)
    pairs = [anatomical_frame(j) for j in joints]
    frames = np.array([f for f, _ in pairs]).reshape(len(joints), 3, 3)
    signs = np.array([s for _, s in pairs]).reshape(len(joints), 3)
    return AnatomicalMap(joints, frames, signs)


def _from_anatomical(kind: str, side: str, angles: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_anatomical`, (N, 3) -> (N, 3, 3)."""
    if kind == "elbow":
        p = _ELBOW_AXES[side]
        return p.T @ rotations.from_anatomical(angles * _ANATOMICAL_SIGNS[kind], "right") @ p
    return rotations.from_anatomical(angles * _ANATOMICAL_SIGNS[kind], side)


@dataclass(frozen=True)
class AngleConvention:
    """How a gold standard's anatomical angles map onto jointbench's.

    Attributes
    ----------
    name : str
        One of :data:`jointbench.types.recordings.GOLD_CONVENTIONS`.
    signs : dict[str, tuple of 3 floats]
        Per joint kind (hip, knee...), the factor taking each gold component (flexion,
        abduction, rotation, in the gold's column order) to jointbench's sign.
    verified : dict[str, tuple of 3 bool]
        Whether each component's meaning and sign has been checked against the data;
        reports flag the others.
    note : str
        Where the mapping comes from.
    """

    name: str
    signs: dict[str, tuple[float, float, float]]
    verified: dict[str, tuple[bool, bool, bool]]
    note: str


#: Every gold-standard angle convention, mapped onto jointbench's in one place.
GOLD_CONVENTIONS: dict[str, AngleConvention] = {
    "jointbench": AngleConvention(
        name="jointbench",
        signs={k: (1.0, 1.0, 1.0) for k in ("hip", "knee", "shoulder", "elbow")},
        verified={k: (True, True, True) for k in ("hip", "knee", "shoulder", "elbow")},
        note="CONVENTIONS.md: ISB Z-X'-Y'', flexion/adduction/internal rotation positive.",
    ),
    # Vicon Plug-in-Gait's clinical angles: hip and knee flexion, adduction (knee: varus)
    # and internal rotation positive, on both sides, in the order flexion, ab/adduction,
    # rotation: the same meanings and signs as jointbench's, hence factors of one. Their
    # zero is the Plug-in-Gait anatomical frames' (hip relative to the pelvis, not to the
    # trunk). The UI-PRMD reader checked the hip's three components and the knee's
    # flexion against the raw markers (jointbench/evaluation/data/readers/uiprmd.py); the
    # knee's abduction and rotation are unverified.
    "plug-in-gait": AngleConvention(
        name="plug-in-gait",
        signs={k: (1.0, 1.0, 1.0) for k in ("hip", "knee", "elbow")},
        # ElbowAngles' x is flexion by Vicon's documentation, not
        # checked against data: compared only with scoring.unverified.
        verified={
            "hip": (True, True, True),
            "knee": (True, False, False),
            "elbow": (False, False, False),
        },
        note=(
            "Vicon Plug-in-Gait: flexion, adduction (knee varus) and internal rotation "
            "positive on both sides, the same signs as jointbench's; hips relative to the "
            "pelvis, not the trunk (expect a constant flexion offset). Checked against the "
            "markers by the UI-PRMD reader: the hip's three components and knee flexion; "
            "knee abduction and rotation are compared as given, unverified."
        ),
    ),
}


def joint_kind(joint: str) -> tuple[str, str]:
    """(side, kind) of a scorable joint: ``"r_knee"`` -> ``("right", "knee")``."""
    try:
        return SCORABLE_JOINTS[joint]
    except KeyError:
        raise ValueError(
            f"cannot score joint {joint!r}; scorable: {', '.join(SCORABLE_JOINTS)}"
        ) from None


def _finite_rows(matrices: np.ndarray) -> np.ndarray:
    return np.isfinite(matrices).all(axis=(-1, -2))


def joint_angles(joint: str, matrices: np.ndarray) -> np.ndarray:
    """Anatomical angles (flexion, abduction, rotation) of a joint's rotations.

    Parameters
    ----------
    joint : str
        A key of :data:`SCORABLE_JOINTS`.
    matrices : array, shape (T, 3, 3)
        ``proximalRdistal`` in body axes; NaN rows allowed.

    Returns
    -------
    array, shape (T, 3)
        Radians, jointbench's signs; NaN where the rotation is missing.
    """
    side, kind = joint_kind(joint)
    matrices = np.asarray(matrices, float)
    out = np.full((len(matrices), 3), np.nan)
    ok = _finite_rows(matrices)
    if ok.any():
        out[ok] = _anatomical(kind, side, matrices[ok])
    return out


def rotations_from_angles(joint: str, angles: np.ndarray) -> np.ndarray:
    """Inverse of :func:`joint_angles`, (T, 3) -> (T, 3, 3); NaN where any angle is NaN."""
    side, kind = joint_kind(joint)
    angles = np.asarray(angles, float)
    out = np.full((len(angles), 3, 3), np.nan)
    ok = np.isfinite(angles).all(axis=1)
    if ok.any():
        out[ok] = _from_anatomical(kind, side, angles[ok])
    return out


def estimated_rotations(states: np.ndarray, joint: str) -> np.ndarray:
    """A joint's rotation in each estimated state, (T, 19) -> (T, 3, 3); NaN for NaN states."""
    states = np.asarray(states, float)
    joint_kind(joint)
    out = np.full((len(states), 3, 3), np.nan)
    ok = np.isfinite(states).all(axis=1)
    if ok.any():
        # Only this joint's rotation (the same exp as joint_matrices, not all nine).
        out[ok] = rotations.exp(rotations.joint_rotvecs(states[ok])[joint])
    return out


def estimated_angles(states: np.ndarray, joint: str) -> np.ndarray:
    """A joint's anatomical angles in each estimated state, (T, 19) -> (T, 3) radians.

    Flexion, abduction, rotation in jointbench's convention (:func:`joint_angles` of
    :func:`estimated_rotations`); NaN for NaN states. Scoring, intervals and the exports
    all read an estimate's angles through this.
    """
    return joint_angles(joint, estimated_rotations(states, joint))


def error_components(joint: str, estimate: np.ndarray, gold: np.ndarray) -> np.ndarray:
    """Error attitude components against full gold rotations.

    Parameters
    ----------
    joint : str
        A key of :data:`SCORABLE_JOINTS`.
    estimate, gold : array, shape (T, 3, 3)
        Joint rotations; NaN rows allowed in either.

    Returns
    -------
    array, shape (T, 4)
        Flexion, abduction and rotation of ``E = R_gold^T R_estimate`` (jointbench signs)
        and its module ``|ε|`` in [0, pi]; radians; NaN where either rotation is missing.
    """
    side, kind = joint_kind(joint)
    estimate = np.asarray(estimate, float)
    gold = np.asarray(gold, float)
    out = np.full((len(estimate), 4), np.nan)
    ok = _finite_rows(estimate) & _finite_rows(gold)
    if ok.any():
        err = rotations.error_attitude(estimate[ok], gold[ok])
        out[ok, :3] = _anatomical(kind, side, err)
        out[ok, 3] = rotations.rotation_angle(err)
    return out


def map_gold_angles(
    joint: str, angles: np.ndarray, convention: str, unverified: bool = False
) -> np.ndarray:
    """Gold angles in a named convention mapped to jointbench's, (T, 3) -> (T, 3) radians.

    A joint kind the convention does not define gives NaN (it cannot be compared), and so
    do the components it has not verified unless ``unverified`` is True.
    """
    _side, kind = joint_kind(joint)
    try:
        conv = GOLD_CONVENTIONS[convention]
    except KeyError:
        raise ValueError(
            f"unknown gold-standard convention {convention!r}; known: {', '.join(GOLD_CONVENTIONS)}"
        ) from None
    angles = np.asarray(angles, float)
    if kind not in conv.signs:
        return np.full_like(angles, np.nan)
    mapped = angles * np.asarray(conv.signs[kind])
    if not unverified:
        mapped[..., ~np.asarray(conv.verified[kind])] = np.nan
    return mapped


def angle_errors(joint: str, estimate: np.ndarray, gold_angles: np.ndarray) -> np.ndarray:
    """Errors against gold anatomical angles (already in jointbench's convention).

    Parameters
    ----------
    joint : str
    estimate : array, shape (T, 3, 3)
        Estimated joint rotations.
    gold_angles : array, shape (T, 3)
        Flexion, abduction, rotation, radians; NaN where missing.

    Returns
    -------
    array, shape (T, 4)
        Per component, the estimated angle minus the gold angle, wrapped to [-pi, pi);
        then the module of ``R_gold^T R_estimate`` with ``R_gold`` rebuilt from the three
        gold angles (NaN unless all three are given).
    """
    est_angles = joint_angles(joint, estimate)
    gold_angles = np.asarray(gold_angles, float)
    out = np.full((len(est_angles), 4), np.nan)
    out[:, :3] = rotations.wrap_angle(est_angles - gold_angles)
    gold_r = rotations_from_angles(joint, gold_angles)
    ok = _finite_rows(gold_r) & _finite_rows(np.asarray(estimate, float))
    if ok.any():
        out[ok, 3] = rotations.rotation_angle(rotations.error_attitude(estimate[ok], gold_r[ok]))
    return out


@dataclass(frozen=True)
class JointScore:
    """One joint's per-frame result, all radians.

    Attributes
    ----------
    estimate : array, shape (T, 3)
        Estimated flexion, abduction, rotation.
    gold : array, shape (T, 3)
        Gold-standard flexion, abduction, rotation (after alignment and offset).
    error : array, shape (T, 4)
        Error components (flexion, abduction, rotation) and module.
    """

    estimate: np.ndarray
    gold: np.ndarray
    error: np.ndarray


def score_rotations(joint: str, estimate: np.ndarray, gold: np.ndarray) -> JointScore:
    """Score estimated rotations (T, 3, 3) against full gold rotations (T, 3, 3)."""
    return JointScore(
        estimate=joint_angles(joint, estimate),
        gold=joint_angles(joint, gold),
        error=error_components(joint, estimate, gold),
    )


def score_angles(joint: str, estimate: np.ndarray, gold_angles: np.ndarray) -> JointScore:
    """Score estimated rotations (T, 3, 3) against gold angles (T, 3), jointbench convention."""
    return JointScore(
        estimate=joint_angles(joint, estimate),
        gold=np.asarray(gold_angles, float),
        error=angle_errors(joint, estimate, gold_angles),
    )
