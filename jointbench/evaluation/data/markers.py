"""Segment frames, joint centres and gold joint rotations from Plug-in-Gait markers.

Pure functions of marker arrays (shape ``(T, 3)``, metres, any fixed lab frame: the joint
rotations are relative and do not depend on it). The output is the gold standard **in the
model's own terms** (CONVENTIONS.md): every segment frame has x forward, y up and z to the
subject's right in the model's null posture (the T-posture), so that a T-pose gives the
identity for every joint, and a joint rotation is ``parent_R_child``. The full write-up,
with the reasons for each choice, is ``docs/marker-gold.md``.

Markers (UI-PRMD's 39 Plug-in-Gait markers; ``L``/``R`` prefixes for the sides)
    C7, T10, CLAV, STRN (thorax); LASI, RASI, LPSI, RPSI (pelvis); THI, KNE, TIB, ANK
    (legs); SHO, ELB, WRA, WRB (arms).

Joint centres
    * **Hip**: Davis et al. (1991), as Plug-in-Gait uses it, in the pelvis frame
      (origin mid-ASIS)::

          C = 0.115 L - 15.3 mm,  theta = 28.4 deg,  beta = 18 deg,
          T = 0.1288 L - 48.56 mm (ASIS-trochanter distance),  r = marker radius
          anterior = C cos(theta) sin(beta) - (T + r) cos(beta)
          lateral  = C sin(theta) - a     (a = half the inter-ASIS distance; medial if < 0)
          superior = -C cos(theta) cos(beta) - (T + r) sin(beta)

      Davis R.B., Ounpuu S., Tyburski D., Gage J.R. "A gait analysis data collection and
      reduction technique." *Hum Mov Sci* 1991;10:575-587. UI-PRMD has no anthropometry:
      the leg length ``L`` is the median over frames of ``|ASIS-KNE| + |KNE-ANK|`` (a sum
      of two near-rigid distances, so knee flexion does not shorten it), averaged over
      both sides; the inter-ASIS distance is the median ``|LASI-RASI|``.
    * **Knee**: Plug-in-Gait's chord function: the knee centre lies in the plane of the
      hip centre, KNE and THI, at ``knee_width/2 + marker radius`` from KNE, with the
      angle hip centre-knee centre-KNE a right angle; of the two solutions, the one on
      the side of the hip-KNE line away from THI (medial).
    * **Ankle**: the same chord with the knee centre, ANK and TIB and the ankle width.
    * **Shoulder**: Rab et al. (2002): 17 % of the bi-acromial (LSHO-RSHO, median)
      distance below the SHO marker along the thorax's superior axis. Rab G., Petuskey
      K., Bagley A. "A method for determination of upper extremity kinematics." *Gait
      Posture* 2002;15:113-119.
    * **Elbow**: the point at ``elbow_width/2 + marker radius`` from ELB (on the lateral
      epicondyle, hence on the flexion axis) such that the flexion axis ELB-centre is
      perpendicular to both the upper arm (shoulder centre to elbow centre) and the
      forearm (elbow centre to wrist centre): exact for a hinge, unique for a straight
      arm. **Wrist**: the midpoint of WRA and WRB.

Segment frames (each built from a long axis and a second direction, orthogonalised;
the long axis maps to ``skeleton.BONE_DIRECTIONS`` of the segment)
    * **trunk** (``trunk="points"``, the default): y from the mid-hip centres to the
      mid-shoulder centres, z from the left to the right hip centre: the model's own trunk
      (CONVENTIONS.md "Body frame"), seen by the estimators through the same points.
      ``trunk="thorax"`` uses the ISB thorax instead.
    * **thorax** (ISB, Wu et al. 2005): y from mid(STRN, T10) to mid(CLAV, C7), x forward
      in the plane of CLAV, C7 and mid(STRN, T10), z to the right.
    * **pelvis** (ISB, Wu et al. 2002): z from LASI to RASI, x forward towards mid-ASIS
      from mid-PSIS, y up.
    * **thigh**: long axis hip centre to knee centre; z along the knee flexion axis
      (knee centre to KNE, lateral: +z on the right, -z on the left).
    * **shank**: long axis knee centre to ankle centre; z along the same knee axis (the
      model's knee is a hinge: the shank's axial orientation is the thigh's).
    * **upper arm**: long axis shoulder centre to elbow centre (+z right, -z left in the
      T-posture); y along the elbow flexion axis (elbow centre to ELB, lateral, which
      points up in the T-posture with the elbow flexing forward).
    * **forearm**: long axis elbow centre to wrist centre; y along the same elbow axis (the
      model's elbow is a hinge: pronation-supination is not a model DOF and no estimator
      can see it, so it is not put in the gold standard).

Joint rotations (``parent_R_child``)
    ``r_hip``/``l_hip`` trunk->thigh, ``r_knee``/``l_knee`` thigh->shank,
    ``r_shoulder``/``l_shoulder`` trunk->upper arm, ``r_elbow``/``l_elbow`` upper
    arm->forearm; and ``r_hip_pelvis``/``l_hip_pelvis`` pelvis->thigh, comparable with
    Plug-in-Gait's own hip angles.

Gaps
    A marker missing (NaN; the reader turns (0, 0, 0) into NaN) for at most
    ``max_gap_frames`` consecutive frames between two present frames is filled by
    shape-preserving cubic (PCHIP) interpolation per coordinate, from every present frame
    of that marker; longer gaps and gaps at either end stay NaN, and every frame needing
    a missing marker gives NaN rotations.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from jointbench.models import rotations
from jointbench.models.skeleton import BONE_DIRECTIONS
from jointbench.types.errors import RecordingError

#: Markers the model needs (without side prefix for the bilateral ones).
BILATERAL_MARKERS = ("ASI", "PSI", "THI", "KNE", "TIB", "ANK", "SHO", "ELB", "WRA", "WRB")
CENTRAL_MARKERS = ("C7", "T10", "CLAV", "STRN")
REQUIRED_MARKERS: tuple[str, ...] = CENTRAL_MARKERS + tuple(
    side + m for m in BILATERAL_MARKERS for side in ("L", "R")
)
#: Joints :func:`gold_rotations` returns.
GOLD_JOINTS = (
    "r_shoulder",
    "r_elbow",
    "l_shoulder",
    "l_elbow",
    "r_hip",
    "r_knee",
    "l_hip",
    "l_knee",
)
PELVIS_HIPS = ("r_hip_pelvis", "l_hip_pelvis")
TRUNK_MODES = ("points", "thorax")

_X, _Y, _Z = np.eye(3)
# Davis et al. (1991) angles, as Plug-in-Gait uses them.
_DAVIS_THETA = np.deg2rad(28.4)
_DAVIS_BETA = np.deg2rad(18.0)
_RAB_SHOULDER = 0.17


class MarkerError(RecordingError):
    """A marker set cannot give the gold standard (a marker is absent)."""


@dataclass(frozen=True)
class MarkerModel:
    """Subject dimensions and rules of the marker model (metres, frames).

    UI-PRMD gives no anthropometric measurements, so the widths are typical adult
    values (Plug-in-Gait measures them per subject); they only move each joint centre
    medially from its marker.

    Attributes
    ----------
    knee_width, ankle_width, elbow_width : float
        Metres (defaults 0.100, 0.070, 0.070).
    marker_radius : float
        Metres (0.007: 14 mm markers).
    max_gap_frames : int
        Longest interior gap filled (10 frames: 0.1 s at 100 Hz).
    trunk : {"points", "thorax"}
        Trunk frame for the hips and shoulders (see the module docstring).
    leg_length, asis_distance : float or None
        Metres, for the hip regression; None: estimated from the markers
        (:func:`leg_length_from_markers`, median LASI-RASI distance).
    """

    knee_width: float = 0.100
    ankle_width: float = 0.070
    elbow_width: float = 0.070
    marker_radius: float = 0.007
    max_gap_frames: int = 10
    trunk: str = "points"
    leg_length: float | None = None
    asis_distance: float | None = None

    def __post_init__(self) -> None:
        if self.trunk not in TRUNK_MODES:
            raise ValueError(f"trunk must be one of {TRUNK_MODES}, got {self.trunk!r}")
        if self.max_gap_frames < 0:
            raise ValueError(f"max_gap_frames must be >= 0, got {self.max_gap_frames}")


# --- gaps ------------------------------------------------------------------------------


def fill_gaps(x: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Fill short interior gaps of one marker trajectory by PCHIP interpolation.

    Parameters
    ----------
    x : array, shape (T, 3)
        Positions, NaN where the marker is missing (a frame is missing if any coordinate
        is NaN).
    max_gap : int
        Longest run of missing frames filled; longer runs and runs touching either end
        stay NaN.

    Returns
    -------
    filled : array, shape (T, 3)
    missing : array of bool, shape (T,)
        Frames still missing after filling.
    """
    x = np.array(x, dtype=float)
    bad = ~np.isfinite(x).all(axis=1)
    x[bad] = np.nan
    good = np.flatnonzero(~bad)
    if len(good) < 2 or not bad.any():
        return x, bad
    fill = np.zeros(len(x), bool)
    # Runs of missing frames strictly between the first and last present frame.
    start = None
    for t in range(good[0], good[-1] + 1):
        if bad[t] and start is None:
            start = t
        elif not bad[t] and start is not None:
            if t - start <= max_gap:
                fill[start:t] = True
            start = None
    if fill.any():
        x[fill] = PchipInterpolator(good, x[good], axis=0)(np.flatnonzero(fill))
    return x, bad & ~fill


def fill_marker_gaps(
    markers: Mapping[str, np.ndarray], max_gap: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """:func:`fill_gaps` over a marker set: (filled markers, still-missing masks)."""
    filled, missing = {}, {}
    for name, x in markers.items():
        filled[name], missing[name] = fill_gaps(x, max_gap)
    return filled, missing


# --- geometry --------------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, v / n, np.nan)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1, keepdims=True)


def frame_from_axes(
    long_lab: np.ndarray, long_body: np.ndarray, second_lab: np.ndarray, second_body: np.ndarray
) -> np.ndarray:
    """The rotation ``lab_R_segment`` mapping two body directions onto two lab directions.

    Parameters
    ----------
    long_lab : array, shape (T, 3)
        The primary direction in the lab (any length), kept exactly.
    long_body : array, shape (3,)
        Its coordinates in the segment frame (a unit axis, e.g. ``BONE_DIRECTIONS``).
    second_lab : array, shape (T, 3)
        A second lab direction, orthogonalised against the first.
    second_body : array, shape (3,)
        Its coordinates in the segment frame, orthogonal to ``long_body``.

    Returns
    -------
    array, shape (T, 3, 3)
        Proper rotations; NaN rows where a direction is missing or degenerate.
    """
    l1 = _unit(np.asarray(long_lab, float))
    s = np.asarray(second_lab, float)
    l2 = _unit(s - _dot(s, l1) * l1)
    lab = np.stack([l1, l2, np.cross(l1, l2)], axis=-1)  # columns
    b1, b2 = np.asarray(long_body, float), np.asarray(second_body, float)
    body = np.stack([b1, b2, np.cross(b1, b2)], axis=-1)
    return lab @ body.T


def chord_centre(proximal: np.ndarray, marker: np.ndarray, wand: np.ndarray, offset: float):
    """Plug-in-Gait's chord function: a joint centre from three points.

    The centre ``J`` lies in the plane of ``proximal``, ``marker`` and ``wand``, at
    ``offset`` from ``marker``, with ``(proximal - J) . (marker - J) = 0``; of the two
    such points, the one on the side of the line proximal-marker away from ``wand``.

    Parameters
    ----------
    proximal, marker, wand : array, shape (T, 3)
        E.g. hip centre, KNE, THI (metres).
    offset : float
        ``width / 2 + marker radius``, metres.

    Returns
    -------
    array, shape (T, 3)
    """
    u = np.asarray(proximal, float) - marker
    length = np.linalg.norm(u, axis=-1, keepdims=True)
    e1 = _unit(u)
    w = np.asarray(wand, float) - marker
    e2 = -_unit(w - _dot(w, e1) * e1)
    a = np.minimum(offset**2 / length, offset)
    b = np.sqrt(np.maximum(offset**2 - a**2, 0.0))
    return marker + a * e1 + b * e2


def hinge_centre(
    proximal: np.ndarray, marker: np.ndarray, distal: np.ndarray, offset: float, side: str
) -> np.ndarray:
    """A hinge's centre from a marker on its axis and the two neighbouring joint centres.

    ``J = marker + u`` with ``|u| = offset`` and ``u`` perpendicular to both
    ``J - proximal`` and ``distal - J`` (the axis is perpendicular to both segments).

    Parameters
    ----------
    proximal, marker, distal : array, shape (T, 3)
        E.g. shoulder centre, ELB, wrist centre (metres).
    offset : float
        ``width / 2 + marker radius``, metres.
    side : {"right", "left"}
        Chooses between the two solutions (mirror images through the plane of the
        proximal-distal line and the marker): the one for which the distal segment is
        flexed forward (not hyperextended) about the model's elbow axis, the marker
        being lateral.

    Returns
    -------
    array, shape (T, 3)
    """
    a = _unit(np.asarray(distal, float) - proximal)
    s = np.asarray(proximal, float) - marker
    b = s - _dot(s, a) * a  # u . (proximal - marker) = offset**2 and u . a = 0
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    alpha = np.minimum(offset**2 / nb, offset)
    beta = np.sqrt(np.maximum(offset**2 - alpha**2, 0.0))
    b_hat = _unit(b)
    c_hat = np.cross(a, b_hat)
    plus = marker + alpha * b_hat + beta * c_hat
    minus = marker + alpha * b_hat - beta * c_hat

    def flexion_sign(j: np.ndarray) -> np.ndarray:
        # Right arm in the T-posture: upper arm +z, axis (to the marker) +y, flexion
        # brings the forearm towards axis x upper arm = +x; the left arm mirrors it.
        forward = np.cross(marker - j, j - proximal)
        return _dot(np.asarray(distal, float) - j, forward)

    mirror = 1.0 if side == "right" else -1.0
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return np.where(mirror * flexion_sign(plus) >= mirror * flexion_sign(minus), plus, minus)


def pelvis_frame(lasi, rasi, lpsi, rpsi) -> tuple[np.ndarray, np.ndarray]:
    """ISB pelvis (Wu et al. 2002): origin mid-ASIS and ``lab_R_pelvis`` (T, 3) / (T, 3, 3)."""
    origin = 0.5 * (np.asarray(lasi, float) + rasi)
    forward = origin - 0.5 * (np.asarray(lpsi, float) + rpsi)
    return origin, frame_from_axes(np.asarray(rasi) - lasi, _Z, forward, _X)


def thorax_frame(c7, t10, clav, strn) -> np.ndarray:
    """ISB thorax (Wu et al. 2005) ``lab_R_thorax``, shape (T, 3, 3)."""
    up = 0.5 * (np.asarray(clav, float) + c7) - 0.5 * (np.asarray(strn, float) + t10)
    return frame_from_axes(up, _Y, np.asarray(clav, float) - c7, _X)


def davis_hip_centres(
    origin: np.ndarray,
    lab_R_pelvis: np.ndarray,
    leg_length: float,
    asis_distance: float,
    marker_radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Hip joint centres by Davis et al. (1991) (see module docstring), in the lab.

    Parameters
    ----------
    origin : array, shape (T, 3)
        Mid-ASIS.
    lab_R_pelvis : array, shape (T, 3, 3)
        Pelvis frame (x forward, y up, z right).
    leg_length, asis_distance, marker_radius : float
        Metres.

    Returns
    -------
    (right, left) : arrays, shape (T, 3)
    """
    leg_mm, r_mm = 1000.0 * leg_length, 1000.0 * marker_radius
    c = 0.115 * leg_mm - 15.3
    troc = 0.1288 * leg_mm - 48.56
    anterior = c * np.cos(_DAVIS_THETA) * np.sin(_DAVIS_BETA) - (troc + r_mm) * np.cos(_DAVIS_BETA)
    lateral = c * np.sin(_DAVIS_THETA) - 500.0 * asis_distance
    superior = -c * np.cos(_DAVIS_THETA) * np.cos(_DAVIS_BETA) - (troc + r_mm) * np.sin(_DAVIS_BETA)
    out = []
    for z_sign in (1.0, -1.0):  # right (+z), left (-z); lateral < 0 is medial of the ASIS
        local = np.array([anterior, superior, -z_sign * lateral]) / 1000.0
        out.append(origin + np.einsum("tij,j->ti", lab_R_pelvis, local))
    return out[0], out[1]


def _median_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = np.linalg.norm(np.asarray(a, float) - b, axis=-1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if len(d) else np.nan


def leg_length_from_markers(markers: Mapping[str, np.ndarray]) -> float:
    """Leg length (metres) for the hip regression: the median over frames of
    ``|ASIS-KNE| + |KNE-ANK|`` per side, averaged over the sides present (NaN if none)."""
    sides = [
        _median_distance(markers[s + "ASI"], markers[s + "KNE"])
        + _median_distance(markers[s + "KNE"], markers[s + "ANK"])
        for s in "LR"
    ]
    sides = [v for v in sides if np.isfinite(v)]
    return float(np.mean(sides)) if sides else np.nan


# --- the marker model ------------------------------------------------------------------


@dataclass(frozen=True)
class MarkerKinematics:
    """What :func:`marker_kinematics` computes.

    Attributes
    ----------
    centres : dict[str, array (T, 3)]
        Joint centres in the lab (``r_hip``, ``r_knee``, ``r_ankle``, ``r_shoulder``,
        ``r_elbow``, ``r_wrist`` and the ``l_`` ones), metres.
    frames : dict[str, array (T, 3, 3)]
        ``lab_R_segment`` of ``trunk``, ``thorax``, ``pelvis`` and the model's limb
        segments (``r_thigh``...).
    rotations : dict[str, array (T, 3, 3)]
        Joint rotations ``parent_R_child`` (:data:`GOLD_JOINTS` and :data:`PELVIS_HIPS`).
    missing : array of bool, shape (T,)
        Frames where some required marker is missing after gap filling.
    """

    centres: dict[str, np.ndarray]
    frames: dict[str, np.ndarray]
    rotations: dict[str, np.ndarray]
    missing: np.ndarray


def marker_kinematics(
    markers: Mapping[str, np.ndarray], model: MarkerModel | None = None
) -> MarkerKinematics:
    """Joint centres, segment frames and gold joint rotations from a marker set.

    Parameters
    ----------
    markers : mapping str -> array, shape (T, 3)
        At least :data:`REQUIRED_MARKERS`, metres, NaN where missing.
    model : MarkerModel, optional
        Dimensions and rules; defaults otherwise.

    Returns
    -------
    MarkerKinematics

    Raises
    ------
    MarkerError
        A required marker is absent from the set.
    """
    model = model or MarkerModel()
    absent = [m for m in REQUIRED_MARKERS if m not in markers]
    if absent:
        raise MarkerError(f"marker set lacks {', '.join(absent)}")
    m, gone = fill_marker_gaps({k: markers[k] for k in REQUIRED_MARKERS}, model.max_gap_frames)
    missing = np.any(np.stack(list(gone.values())), axis=0)

    origin, lab_R_pelvis = pelvis_frame(m["LASI"], m["RASI"], m["LPSI"], m["RPSI"])
    leg = model.leg_length if model.leg_length is not None else leg_length_from_markers(m)
    asis = model.asis_distance
    if asis is None:
        asis = _median_distance(m["LASI"], m["RASI"])
    right_hip, left_hip = davis_hip_centres(origin, lab_R_pelvis, leg, asis, model.marker_radius)
    hjc = {"R": right_hip, "L": left_hip}
    lab_R_thorax = thorax_frame(m["C7"], m["T10"], m["CLAV"], m["STRN"])
    biacromial = _median_distance(m["LSHO"], m["RSHO"])
    up = lab_R_thorax[..., :, 1]
    r = model.marker_radius
    centres, frames = {}, {"pelvis": lab_R_pelvis, "thorax": lab_R_thorax}
    for s, side in (("R", "right"), ("L", "left")):
        p = s.lower() + "_"
        lateral = _Z if side == "right" else -_Z
        hip = hjc[s]
        knee = chord_centre(hip, m[s + "KNE"], m[s + "THI"], model.knee_width / 2 + r)
        ankle = chord_centre(knee, m[s + "ANK"], m[s + "TIB"], model.ankle_width / 2 + r)
        shoulder = m[s + "SHO"] - _RAB_SHOULDER * biacromial * up
        wrist = 0.5 * (m[s + "WRA"] + m[s + "WRB"])
        elbow = hinge_centre(shoulder, m[s + "ELB"], wrist, model.elbow_width / 2 + r, side)
        knee_axis = m[s + "KNE"] - knee
        elbow_axis = m[s + "ELB"] - elbow
        bones = {
            "thigh": (knee - hip, knee_axis, lateral),
            "shank": (ankle - knee, knee_axis, lateral),
            "upper_arm": (elbow - shoulder, elbow_axis, _Y),
            "forearm": (wrist - elbow, elbow_axis, _Y),
        }
        for seg, (long_lab, second_lab, second_body) in bones.items():
            frames[p + seg] = frame_from_axes(
                long_lab, BONE_DIRECTIONS[p + seg], second_lab, second_body
            )
        centres.update(
            {p + "hip": hip, p + "knee": knee, p + "ankle": ankle}
            | {p + "shoulder": shoulder, p + "elbow": elbow, p + "wrist": wrist}
        )
    if model.trunk == "points":
        mid_hips = 0.5 * (centres["r_hip"] + centres["l_hip"])
        mid_shoulders = 0.5 * (centres["r_shoulder"] + centres["l_shoulder"])
        frames["trunk"] = frame_from_axes(
            mid_shoulders - mid_hips, _Y, centres["r_hip"] - centres["l_hip"], _Z
        )
    else:
        frames["trunk"] = lab_R_thorax

    def rel(parent: str, child: str) -> np.ndarray:
        # parent_R_child = lab_R_parent^T lab_R_child
        return rotations.error_attitude(frames[child], frames[parent])

    joint_rotations = {}
    for p in ("r_", "l_"):
        joint_rotations[p + "shoulder"] = rel("trunk", p + "upper_arm")
        joint_rotations[p + "elbow"] = rel(p + "upper_arm", p + "forearm")
        joint_rotations[p + "hip"] = rel("trunk", p + "thigh")
        joint_rotations[p + "knee"] = rel(p + "thigh", p + "shank")
        joint_rotations[p + "hip_pelvis"] = rel("pelvis", p + "thigh")
    # Missing markers propagate as NaN to exactly the joints that need them.
    return MarkerKinematics(
        centres=centres, frames=frames, rotations=joint_rotations, missing=missing
    )
