"""Ranges of motion (ROM) of healthy adults for every DOF of the 19-DOF state.

The paper trims the particle filter's random walk "to retain the possible values of θ
within the ranges of motion of healthy adults" and cites the Washington State DSHS
*Range of Motion Evaluation Chart* (2003) and Soucie et al. (2011). This module holds
those ranges as data (:data:`HEALTHY_ADULT_ROM_DEG`, degrees, every bound with its source)
and the vectorised tests and projections the estimators call on thousands of states.

Sources
-------
``DSHS``
    Washington State Department of Social and Health Services, *Range of Joint Motion
    Evaluation Chart*, form DSHS 13-585A (2003). Values as printed on the form (read from
    its 03/2014 revision, the one available): back flexion 90, extension 25, lateral
    flexion 25 each side; hip flexion 100, extension 30, abduction 40, adduction 20; knee
    flexion 150; shoulder flexion 150, extension 50, abduction 150, adduction 30; elbow
    flexion 150, extension 0. The chart has no hip, shoulder or trunk axial rotation.
``Soucie``
    Soucie JM et al. (2011) Range of motion measurements: reference values and a
    database for comparison studies. *Haemophilia* 17(3):500-507. Passive goniometry of
    674 healthy subjects aged 2-69. It measured hip flexion/extension, knee
    flexion/extension, shoulder flexion and elbow flexion/extension, not abduction or
    axial rotations. Used here for the one bound where it is clearly wider than the chart:
    the mean hip flexion of adults is about 120-130 deg (DSHS: 100); its knee and elbow
    hyperextension of a few degrees and its knee flexion of about 140 deg lie inside the
    chart's ranges plus the margin. (These values are quoted from memory of the paper's
    tables for the 20-44 age groups, to the nearest few degrees; they were not re-checked
    against the paper here.)
``AAOS``
    American Academy of Orthopaedic Surgeons (1965) *Joint Motion: Method of Measuring and
    Recording*, the classic normative values both sources above compare against. Used
    where neither gives a value: hip internal/external rotation 35/45; shoulder flexion
    and abduction 180, extension 60, horizontal flexion/extension 135/45, internal and
    external rotation 70/90; thoraco-lumbar rotation 45.
``model``
    A modelling choice, explained next to the value.

Where sources differ the wider bound is kept, and every bound is then widened by a
margin (:data:`DEFAULT_MARGIN_DEG` = 10 deg by default): the sources are means or
typical values of *passive* ranges measured with a goniometer, and a trimmed filter must
not be stuck at a bound a healthy subject can exceed by a few degrees.

Angles and spaces
-----------------
Ranges are given per joint as anatomical angles (CONVENTIONS.md): the intrinsic Cardan
sequence Z-X'-Y'' of the joint rotation ``parentRchild`` in model axes, columns
``flexion`` (about z), ``abduction`` (holding adduction positive, about x') and
``rotation`` (internal rotation positive, about y''), the left side mirrored through the
sagittal plane first so that the same numbers serve both sides; elbows and knees have
their flexion angle only. Since the model's null is the T-posture, for the trunk and
the shoulders these are *model* terms, relative to the null:

* trunk: ``flexion`` positive tilts the trunk **backward** (extension), so anatomical
  trunk flexion of 90 deg is -90; ``abduction`` positive bends it to the right;
  ``rotation`` positive turns its front to the left;
* shoulders (right side; the left mirrored): ``abduction`` positive lowers the arm from
  horizontal (+90: hanging at the side, -90: overhead); ``rotation`` positive swings it
  forward (horizontal flexion: +90 points it forward); ``flexion``, about the arm's own
  long axis in the T-posture, is axial rotation, external rotation positive.

Two spaces are offered for :meth:`RangeOfMotion.within` and :meth:`RangeOfMotion.clamp`:

``"attitude"`` (default)
    A box on the components of each joint's rotation vector (the state itself, taken
    with its angle in [0, pi]): component z <-> flexion, x <-> adduction, y <-> internal
    rotation, with x and y sign-flipped on the left joints (a mirror through the sagittal
    plane maps the rotation vector (x, y, z) to (-x, -y, z)). Cheap, and free of
    singularities. On rotations about a single axis it equals the anatomical space.
``"anatomical"``
    The box on the anatomical angles themselves for the trunk and hips (the flexion angle
    for elbows and knees). The shoulders use their attitude box in this space too: the
    Z-X'-Y'' sequence relative to the T-posture is singular when the arm hangs at the
    side (adduction +90), the commonest arm posture, where a box on those angles either
    excludes normal postures or bounds nothing.

The shoulder is a ball joint with a cone-shaped range; a box on three angles cannot
describe it. The shoulder box here is the componentwise hull of the attitude vectors of
postures inside the AAOS ranges (elevation 0-180 deg in planes from 45 deg behind the
frontal plane to 135 deg across it, extension 60, adduction 30 across the front, axial
rotation from 70 internal to 90 external at every elevation), rounded outward to 5 deg.
That hull covers nearly the whole ball of rotations: the shoulders are barely trimmed.
The paper evaluates the lower limbs only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES, JOINTS, N_DOF
from jointbench.types.errors import RangeOfMotionError

#: Widening of every bound of the sources, degrees.
DEFAULT_MARGIN_DEG = 10.0
#: The two spaces a range can be checked in.
SPACES = ("attitude", "anatomical")
#: Columns of the ROM table of a 3-DOF and of a 1-DOF joint.
COLUMNS = {3: rotations.ANATOMICAL_COMPONENTS, 1: ("flexion",)}
#: What moves each state joint: its joint kind in the table and its side.
JOINT_KIND = {name: name.removeprefix("r_").removeprefix("l_") for name, _ in JOINTS}
JOINT_SIDE = {name: ("left" if name.startswith("l_") else "right") for name, _ in JOINTS}
#: Name of each element of the anatomical layout (columns per joint, state joint order).
ANATOMICAL_DOF_NAMES: tuple[str, ...] = tuple(
    (f"{name}.{col}" if n == 3 else name) for name, n in JOINTS for col in COLUMNS[n]
)
# Clamping in the anatomical space lands this far inside a bound so that the round trip
# angles -> matrix -> rotation vector -> angles stays inside.
_CLAMP_INSET = 1e-9


@dataclass(frozen=True)
class Bound:
    """One range: lower and upper angle in degrees, each with its source."""

    lower_deg: float
    upper_deg: float
    lower_source: str
    upper_source: str


#: Ranges of motion of healthy adults by joint kind and anatomical column, degrees, without
#: the margin (see the module docstring for the sources and the angle conventions).
HEALTHY_ADULT_ROM_DEG: Mapping[str, Mapping[str, Bound]] = MappingProxyType(
    {
        "trunk": {
            # Model terms: flexion column positive = backward tilt (extension).
            "flexion": Bound(-90.0, 25.0, "DSHS back flexion 90", "DSHS back extension 25"),
            "abduction": Bound(
                -25.0, 25.0, "DSHS lateral flexion left 25", "DSHS lateral flexion right 25"
            ),
            # The trunk is the root: its attitude is relative to the body frame fixed at
            # calibration, so its axial rotation includes turning of the whole body in
            # front of the sensor, not only the spine's 45 deg (AAOS).
            "rotation": Bound(
                -80.0,
                80.0,
                "model: AAOS spine 45 plus turning of the whole body",
                "model: AAOS spine 45 plus turning of the whole body",
            ),
        },
        "shoulder": {
            # Model terms relative to the T-posture; hull of the AAOS ranges (docstring).
            "flexion": Bound(-150.0, 150.0, "model: AAOS hull", "model: AAOS hull"),
            "abduction": Bound(-165.0, 170.0, "model: AAOS hull", "model: AAOS hull"),
            "rotation": Bound(-135.0, 140.0, "model: AAOS hull", "model: AAOS hull"),
        },
        "elbow": {
            "flexion": Bound(0.0, 150.0, "DSHS elbow extension 0", "DSHS elbow flexion 150"),
        },
        "hip": {
            "flexion": Bound(-30.0, 130.0, "DSHS hip extension 30", "Soucie hip flexion ~130"),
            "abduction": Bound(-40.0, 20.0, "DSHS hip abduction 40", "DSHS hip adduction 20"),
            "rotation": Bound(
                -45.0, 35.0, "AAOS hip external rotation 45", "AAOS hip internal rotation 35"
            ),
        },
        "knee": {
            "flexion": Bound(0.0, 150.0, "DSHS knee extension 0", "DSHS knee flexion 150"),
        },
    }
)


def range_centre(kind: str) -> np.ndarray:
    """The middle of a joint kind's range of motion, per anatomical column.

    Parameters
    ----------
    kind : str
        A key of :data:`HEALTHY_ADULT_ROM_DEG` (``"hip"``, ``"knee"``, ``"elbow"``...).

    Returns
    -------
    array, shape (3,)
        Radians, columns flexion, abduction, rotation; a column the table does not bound
        (a hinge's abduction and rotation) is centred on 0. The margin widens both bounds
        alike, so it does not move the centre.
    """
    try:
        bounds = HEALTHY_ADULT_ROM_DEG[kind]
    except KeyError:
        raise ValueError(
            f"no range of motion for joint kind {kind!r}; known: {', '.join(HEALTHY_ADULT_ROM_DEG)}"
        ) from None
    centre = np.zeros(3)
    for i, col in enumerate(rotations.ANATOMICAL_COMPONENTS):
        if col in bounds:
            centre[i] = np.deg2rad(0.5 * (bounds[col].lower_deg + bounds[col].upper_deg))
    return centre


def wrap_to_range(kind: str, angles: np.ndarray) -> np.ndarray:
    """Anatomical angles wrapped into the 360° window centred on the joint's range of motion.

    A knee flexed 179° then 181° reads 179°, 181° (not 179°, -179°): every angle that a
    joint can take lies inside its window, so a movement never jumps by 360° inside it.

    Parameters
    ----------
    kind : str
        Joint kind (:data:`HEALTHY_ADULT_ROM_DEG`).
    angles : array, shape (..., 3)
        Flexion, abduction, rotation, radians (jointbench's signs); NaN stays NaN.

    Returns
    -------
    array, shape (..., 3)
        Each column in ``[centre - pi, centre + pi)`` (:func:`range_centre`).
    """
    return rotations.wrap_about(angles, range_centre(kind))


def _anatomical_to_attitude_sign(side: str) -> np.ndarray:
    """Sign of attitude components (x, y, z) relative to (adduction, rotation, flexion)."""
    return np.array([-1.0, -1.0, 1.0]) if side == "left" else np.ones(3)


# Position of the (x, y, z) attitude components in the anatomical column order
# (flexion, abduction, rotation): x <-> abduction (1), y <-> rotation (2), z <-> flexion (0).
_COLUMN_OF_COMPONENT = np.array([1, 2, 0])


@dataclass(frozen=True)
class RangeOfMotion:
    """Immutable ranges of motion of the 19-DOF state, with vectorised checks.

    Parameters
    ----------
    table : mapping
        ``{joint kind: {column: Bound}}`` in degrees for the kinds ``trunk``, ``shoulder``,
        ``elbow``, ``hip``, ``knee`` (see :data:`HEALTHY_ADULT_ROM_DEG`).
    margin_deg : float
        Widening of every bound, degrees.

    Attributes
    ----------
    lower, upper : array, shape (19,)
        Bounds of the state's attitude-vector components (radians, margin included; the
        left joints' x and y mirrored), the ``"attitude"`` space.
    anatomical_lower, anatomical_upper : array, shape (19,)
        Bounds of the anatomical angles (radians, margin included) in the layout of
        :data:`ANATOMICAL_DOF_NAMES`: per 3-DOF joint (flexion, abduction, rotation),
        except the shoulders, whose entries are their attitude bounds (x, y, z), the box
        the ``"anatomical"`` space checks them with.
    """

    table: Mapping[str, Mapping[str, Bound]] = field(default_factory=lambda: HEALTHY_ADULT_ROM_DEG)
    margin_deg: float = DEFAULT_MARGIN_DEG
    lower: np.ndarray = field(init=False, repr=False, compare=False)
    upper: np.ndarray = field(init=False, repr=False, compare=False)
    anatomical_lower: np.ndarray = field(init=False, repr=False, compare=False)
    anatomical_upper: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        margin = float(self.margin_deg)
        if not np.isfinite(margin) or margin < 0:
            raise RangeOfMotionError(f"margin_deg must be finite and >= 0, got {margin}")
        table = {}
        for kind in sorted(set(JOINT_KIND.values())):
            if kind not in self.table:
                raise RangeOfMotionError(f"range of motion table lacks joint kind {kind!r}")
            n = 1 if kind in ("elbow", "knee") else 3
            row = dict(self.table[kind])
            if set(row) != set(COLUMNS[n]):
                raise RangeOfMotionError(
                    f"range of motion of {kind!r} must have columns {COLUMNS[n]}, got {tuple(row)}"
                )
            for col, b in row.items():
                lo, hi = float(b.lower_deg) - margin, float(b.upper_deg) + margin
                if not (lo <= 0.0 <= hi):
                    raise RangeOfMotionError(
                        f"range of motion {kind}.{col} = [{lo}, {hi}] deg must contain 0, "
                        "the null (T-) posture"
                    )
                if lo < -180.0 - margin or hi > 180.0 + margin:
                    raise RangeOfMotionError(
                        f"range of motion {kind}.{col} = [{lo}, {hi}] deg exceeds +-180"
                    )
            table[kind] = MappingProxyType(row)
        object.__setattr__(self, "table", MappingProxyType(table))
        object.__setattr__(self, "margin_deg", margin)

        anat_lo, anat_hi = np.empty(N_DOF), np.empty(N_DOF)
        att_lo, att_hi = np.empty(N_DOF), np.empty(N_DOF)
        for name, n in JOINTS:
            row = table[JOINT_KIND[name]]
            lo = np.radians([row[c].lower_deg - margin for c in COLUMNS[n]])
            hi = np.radians([row[c].upper_deg + margin for c in COLUMNS[n]])
            # Angles beyond +-pi are the same as +-pi for the attitude components.
            lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
            s = JOINT_SLICES[name]
            anat_lo[s], anat_hi[s] = lo, hi
            if n == 1:
                att_lo[s], att_hi[s] = lo, hi
            else:
                sign = _anatomical_to_attitude_sign(JOINT_SIDE[name])
                a, b = sign * lo[_COLUMN_OF_COMPONENT], sign * hi[_COLUMN_OF_COMPONENT]
                att_lo[s], att_hi[s] = np.minimum(a, b), np.maximum(a, b)
            if JOINT_KIND[name] == "shoulder":
                # The anatomical space checks the shoulders' attitude box (docstring).
                anat_lo[s], anat_hi[s] = att_lo[s], att_hi[s]
        for arr in (anat_lo, anat_hi, att_lo, att_hi):
            arr.setflags(write=False)
        object.__setattr__(self, "anatomical_lower", anat_lo)
        object.__setattr__(self, "anatomical_upper", anat_hi)
        object.__setattr__(self, "lower", att_lo)
        object.__setattr__(self, "upper", att_hi)

    @classmethod
    def healthy_adult(cls, margin_deg: float = DEFAULT_MARGIN_DEG) -> RangeOfMotion:
        """The ranges of :data:`HEALTHY_ADULT_ROM_DEG` widened by ``margin_deg`` degrees."""
        return cls(table=HEALTHY_ADULT_ROM_DEG, margin_deg=margin_deg)

    # --- per-DOF tests ---------------------------------------------------------------

    def inside_dof(self, thetas: np.ndarray, space: str = "attitude") -> np.ndarray:
        """Whether each DOF of each state is inside its range.

        Parameters
        ----------
        thetas : array, shape (..., 19)
            States (radians).
        space : {"attitude", "anatomical"}
            Where to check (module docstring).

        Returns
        -------
        array of bool, shape (..., 19)
            In the state layout for ``"attitude"``; in the layout of
            :data:`ANATOMICAL_DOF_NAMES` for ``"anatomical"`` (the shoulders' three
            entries there are their attitude components x, y, z). NaN is outside.
        """
        _check_space(space)
        thetas = _check_states(thetas)
        values = canonical_attitude(thetas)
        if space == "attitude":
            return (values >= self.lower) & (values <= self.upper)
        values = self._anatomical_values(values)
        return (values >= self.anatomical_lower) & (values <= self.anatomical_upper)

    def within(self, thetas: np.ndarray, space: str = "attitude") -> np.ndarray:
        """Whether each state is inside the ranges of motion, shape (...,) bool.

        Parameters
        ----------
        thetas : array, shape (..., 19)
        space : {"attitude", "anatomical"}
        """
        return np.all(self.inside_dof(thetas, space), axis=-1)

    def clamp(
        self, thetas: np.ndarray, space: str = "attitude", dofs: np.ndarray | None = None
    ) -> np.ndarray:
        """The nearest state inside the ranges, componentwise in ``space``.

        Joints already inside are returned unchanged (bit for bit). A joint outside has
        each of its components clipped to its range: the attitude components in the
        ``"attitude"`` space; in the ``"anatomical"`` space the anatomical angles (to the
        nearer bound around the circle for flexion and rotation, which wrap at +-180),
        rebuilt into a rotation vector.

        Parameters
        ----------
        thetas : array, shape (..., 19)
        space : {"attitude", "anatomical"}
        dofs : array of int, optional
            Clamp only the joints with a DOF among these (a partitioned stage's), the
            others copied as they are; their values are then the whole clamp's, bit for
            bit (each joint is clamped on its own). Default: every joint.

        Returns
        -------
        array, shape (..., 19)
        """
        _check_space(space)
        thetas = _check_states(thetas)
        out = thetas.copy()
        chosen = None if dofs is None else set(np.asarray(dofs).ravel().tolist())
        joints = None
        if chosen is not None:  # only the clamped joints' canonical vectors are read
            joints = [
                name
                for name, _n in JOINTS
                if not chosen.isdisjoint(range(JOINT_SLICES[name].start, JOINT_SLICES[name].stop))
            ]
        canon = canonical_attitude(thetas, joints)
        for name, n in JOINTS:
            s = JOINT_SLICES[name]
            if chosen is not None and chosen.isdisjoint(range(s.start, s.stop)):
                continue  # (issue 16: the scipy rebuild of unmoved joints was most of it)
            use_anatomical = space == "anatomical" and n == 3 and JOINT_KIND[name] != "shoulder"
            if not use_anatomical:
                v = canon[..., s]
                bad = np.any((v < self.lower[s]) | (v > self.upper[s]), axis=-1)
                out[bad, s] = np.clip(v[bad], self.lower[s], self.upper[s])
                continue
            side = JOINT_SIDE[name]
            angles = zxy_angles(canon[..., s], side)
            lo, hi = self.anatomical_lower[s], self.anatomical_upper[s]
            bad = np.any((angles < lo) | (angles > hi), axis=-1)
            if not np.any(bad):
                continue
            clipped = _clip_anatomical(angles[bad], lo, hi)
            out[bad, s] = rotations.log(rotations.from_anatomical(clipped, side))
        return out

    def _anatomical_values(self, canon: np.ndarray) -> np.ndarray:
        """Anatomical angles of canonical states; the shoulders keep their components."""
        values = canon.copy()
        for name, n in JOINTS:
            if n == 3 and JOINT_KIND[name] != "shoulder":
                s = JOINT_SLICES[name]
                values[..., s] = zxy_angles(canon[..., s], JOINT_SIDE[name])
        return values

    def anatomical(self, thetas: np.ndarray) -> np.ndarray:
        """Anatomical angles of states in the layout of :data:`ANATOMICAL_DOF_NAMES`.

        Parameters
        ----------
        thetas : array, shape (..., 19)

        Returns
        -------
        array, shape (..., 19)
            Radians: per 3-DOF joint (flexion, abduction, rotation) with the signs of
            CONVENTIONS.md (shoulders and trunk in model terms), per 1-DOF joint its angle.
        """
        thetas = _check_states(thetas)
        canon = canonical_attitude(thetas)
        out = np.empty_like(canon)
        for name, n in JOINTS:
            s = JOINT_SLICES[name]
            out[..., s] = canon[..., s] if n == 1 else zxy_angles(canon[..., s], JOINT_SIDE[name])
        return out


# --- vectorised helpers ---------------------------------------------------------------


def canonical_attitude(thetas: np.ndarray, joints: Sequence[str] | None = None) -> np.ndarray:
    """States with each 3-DOF attitude vector's angle wrapped into [0, pi], (..., 19).

    The same postures as :func:`jointbench.models.rotations.canonical`, in closed form
    (a rotation by ``t`` about ``n`` is a rotation by ``t - 2 pi`` about ``n``).

    ``joints``: wrap only these joints (names of ``JOINTS``), the others copied as they
    are; each joint's result is the same bit for bit (issue 16: a stage's clamp reads
    only its own joints). Default: every joint.
    """
    thetas = np.asarray(thetas, dtype=float)
    out = thetas.copy()
    for name, n in JOINTS:
        if n != 3 or (joints is not None and name not in joints):
            continue
        s = JOINT_SLICES[name]
        v = thetas[..., s]
        angle = np.linalg.norm(v, axis=-1)
        wrapped = rotations.wrap_angle(angle)  # in [-pi, pi): negative flips the axis
        needs = angle > np.pi
        scale = np.where(needs, wrapped / np.where(needs, angle, 1.0), 1.0)
        out[..., s] = v * scale[..., None]
    return out


def zxy_angles(rotvec: np.ndarray, side: str) -> np.ndarray:
    """Anatomical Z-X'-Y'' angles of rotation vectors, closed form, (..., 3) -> (..., 3).

    Equal to ``rotations.anatomical_angles(rotations.exp(rotvec), side)`` (flexion,
    adduction, internal rotation, radians) but computed from the few matrix entries it
    needs, for many particles at once. At gimbal lock (adduction +-90 deg) it follows
    scipy's choice: rotation 0.

    Parameters
    ----------
    rotvec : array, shape (..., 3)
    side : {"right", "left"}
    """
    v = np.asarray(rotvec, dtype=float)
    if side == "left":
        # The sagittal mirror M R M of exp(v) is exp((-vx, -vy, vz)).
        v = v * np.array([-1.0, -1.0, 1.0])
    elif side != "right":
        raise RangeOfMotionError(f"side must be 'right' or 'left', got {side!r}")
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    t2 = x * x + y * y + z * z
    t = np.sqrt(t2)
    small = t < 1e-6
    safe = np.where(small, 1.0, t)
    # Rodrigues R = I + a K + b v v^T - b t^2 I, with series below 1e-6 rad.
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / np.where(small, 1.0, t2))
    diag = 1.0 - b * t2
    r00 = diag + b * x * x
    r01 = -a * z + b * x * y
    r10 = a * z + b * x * y
    r11 = diag + b * y * y
    r20 = -a * y + b * z * x
    r21 = a * x + b * z * y
    r22 = diag + b * z * z
    # R = Rz(f) Rx(d) Ry(r): R21 = sin d, R01 = -sin f cos d, R11 = cos f cos d,
    # R20 = -cos d sin r, R22 = cos d cos r.
    cos_d = np.hypot(r01, r11)
    adduction = np.arctan2(r21, cos_d)
    locked = cos_d < 1e-9
    flexion = np.where(locked, np.arctan2(r10, r00), np.arctan2(-r01, r11))
    rotation = np.where(locked, 0.0, np.arctan2(-r20, r22))
    return np.stack([flexion, adduction, rotation], axis=-1)


def _clip_anatomical(angles: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Clip (flexion, adduction, rotation) into [lo, hi], flexion and rotation on the circle."""
    lo_in, hi_in = lo + _CLAMP_INSET, hi - _CLAMP_INSET
    out = np.clip(angles, lo_in, hi_in)
    for col in (0, 2):
        a = angles[..., col]
        outside = (a < lo[col]) | (a > hi[col])
        # Distances around the circle from a down to hi and up to lo.
        to_hi = np.mod(a - hi[col], 2 * np.pi)
        to_lo = np.mod(lo[col] - a, 2 * np.pi)
        nearest = np.where(to_hi <= to_lo, hi_in[col], lo_in[col])
        out[..., col] = np.where(outside, nearest, a)
    return out


def _check_space(space: str) -> None:
    if space not in SPACES:
        raise RangeOfMotionError(f"space must be one of {SPACES}, got {space!r}")


def _check_states(thetas: np.ndarray) -> np.ndarray:
    thetas = np.asarray(thetas, dtype=float)
    if thetas.shape[-1:] != (N_DOF,):
        raise RangeOfMotionError(f"states must have shape (..., {N_DOF}), got {thetas.shape}")
    return thetas
