"""Alignment of a gold standard with a sensor recording: time base, lag and zero offset.

Real recordings are not synchronised (UI-PRMD's Kinect and Vicon files are cut
separately, at 30 and 100 Hz). Before any metric, the gold standard is

1. **resampled** onto the sensor's time base, shifted by a lag: the gold value scored
   against the sensor frame at time ``t`` is the gold standard at ``t + lag`` (linear
   interpolation for angles, geodesic interpolation for rotations; NaN outside the gold
   standard's span, never extrapolated);
2. the **lag** is estimated per trial as the maximum of the Pearson correlation between a
   reference angle of the sensor side and the same angle of the gold standard, over lags in
   a bounded window ``[-max_lag_s, max_lag_s]``, refined between grid points by a parabola;
3. an **offset** is removed for gold standards whose zero differs from the model's. For
   full rotations the offset is a constant rotation ``C``, ``R_gold <- R_gold C`` with
   ``C`` the chordal mean of the error rotations ``R_gold^T R_estimate`` over the
   calibration data; for angles it is the circular mean of the angle differences, per
   component. Policies:

   * ``none``: no offset;
   * ``first-frames``: the first ``offset_frames`` scored frames of the trial itself (where
     a subject stands still in the calibration posture). These frames are also scored;
   * ``scored-mean-shape-only``: the whole scored trial. It removes every constant error
     by construction, so what remains compares only the *shape* of the curves; it peeks at
     the scored data and is no calibration. ``trial-mean`` is its deprecated former name,
     still accepted by the study config with a warning;
   * ``calibration-repetition``: per subject x exercise (and estimator and seed), the
     repetition numbered ``calibration_repetition`` (default the first) sets the offset
     of every other repetition and is itself excluded from every table;
   * ``static-trial``: per subject, the trial(s) of exercise ``static_exercise`` (a static
     recording: the T-posture held) set the offset of every other trial of that subject
     and are excluded from every table. UI-PRMD has no static trial; CSV and synthetic
     sources can name one.

   The last two need other trials' results: a unit scores with no offset, and the study
   applies the calibration's offset to the stored per-frame scores when it builds its
   tables (:func:`calibration_offset`, :func:`apply_calibration`,
   :mod:`jointbench.evaluation.studies.calibration`). Nothing of a scored trial enters its
   own offset.

Every function is pure; the study runner reports the lag and offset of each trial.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from jointbench.evaluation.scoring import metrics
from jointbench.models import rotations
from jointbench.models.skeleton import POINTS
from jointbench.types.errors import ScoringError

# --- lag options -------------------------------------------------
#: ``none``: same clock; ``xcorr``: estimated by correlation; ``fixed``: ``lag_s`` for every
#: trial; ``file``: per trial, from a lag file (``read_lag_file``).
LAG_METHODS = ("none", "xcorr", "fixed", "file")
#: Default of ``AlignmentSettings.min_correlation``: a lag whose correlation is below this
#: is reported with a warning (a wrong sync, a reference angle that barely moves).
DEFAULT_MIN_CORRELATION = 0.8
# --- end lag options -----------------------------------------------------------------
LAG_REFERENCES = ("positions", "estimate")
OFFSET_POLICIES = (
    "none",
    "first-frames",
    "scored-mean-shape-only",
    "calibration-repetition",
    "static-trial",
)
#: Policies whose offset comes from other trials (applied when tables are built).
CROSS_TRIAL_POLICIES = ("calibration-repetition", "static-trial")
#: Former names still accepted (with a deprecation warning) by the study config.
DEPRECATED_OFFSET_POLICIES = {"trial-mean": "scored-mean-shape-only"}
#: Angles the positions reference can compute (``<joint>.<component>``).
POSITION_ANGLES = (
    "r_knee.flexion",
    "l_knee.flexion",
    "r_hip.flexion",
    "l_hip.flexion",
    "r_hip.abduction",
    "l_hip.abduction",
    # a lab's sync gesture is often an elbow flexion.
    "r_elbow.flexion",
    "l_elbow.flexion",
)
COMPONENTS = rotations.ANATOMICAL_COMPONENTS


@dataclass(frozen=True)
class AlignmentSettings:
    """How a trial's gold standard is aligned with its sensor recording.

    Attributes
    ----------
    lag : {"none", "xcorr"}
        ``none``: the two clocks are the same; ``xcorr``: estimate the lag by correlation.
    angle : str
        Reference angle for the lag, ``"<joint>.<component>"`` (e.g. ``"r_knee.flexion"``);
        without a side (``"hip.flexion"``), that of the side doing the exercise.
    reference : {"positions", "estimate"}
        Sensor side of the correlation: the angle computed geometrically from the raw
        tracked points (one lag per trial, the same for every estimator), or each
        estimator's own estimate.
    max_lag_s : float
        Half-width of the lag search window, seconds.
    offset : str
        Offset policy, one of :data:`OFFSET_POLICIES` (module docstring).
    offset_frames : int
        Number of scored frames averaged by ``first-frames``.
    min_overlap : float
        Smallest fraction of sensor frames a candidate lag must overlap the gold standard.
    calibration_repetition : int
        ``calibration-repetition``: the repetition number that calibrates (1 = first).
    static_exercise : str
        ``static-trial``: the exercise name of each subject's static recording.
    calibration_frames : int
        Cross-trial policies: how many of the calibration trial's first frames (with data)
        set the offset; 0 (default) means all of them.
    lag_s : float
        The lag (seconds, gold time minus sensor time) applied by ``lag = "fixed"``.
    lags : tuple of (str, float)
        Per trial id, the lag applied by ``lag = "file"`` (read once from the lag file by
        :func:`read_lag_file`, so a unit stays a pure function of its settings).
    lag_file : str
        Where ``lags`` came from (for the resolved config; not read again).
    min_correlation : float
        A lag whose correlation is below this gets a warning (:func:`lag_warnings`).
    """

    lag: str = "none"
    angle: str = "r_knee.flexion"
    reference: str = "positions"
    max_lag_s: float = 2.0
    offset: str = "none"
    offset_frames: int = 15
    min_overlap: float = 0.5
    calibration_repetition: int = 1
    static_exercise: str = "static"
    calibration_frames: int = 0
    lag_s: float = 0.0
    lags: tuple[tuple[str, float], ...] = ()
    lag_file: str = ""
    min_correlation: float = DEFAULT_MIN_CORRELATION


@dataclass(frozen=True)
class LagEstimate:
    """Result of :func:`estimate_lag`: ``lag_s`` (gold time minus sensor time), the peak
    correlation and the number of overlapping frames at the peak (0 when none qualified);
    ``at_edge`` is True when the peak is the search window's first or last lag (the true
    lag is probably outside the window)."""

    lag_s: float
    correlation: float
    n_overlap: int
    at_edge: bool = False


def resolve_angle(angle: str, side: str) -> str:
    """A reference angle for one trial: ``"hip.flexion"`` (no side) names the side doing the
    exercise (``"left"`` -> ``l_hip.flexion``, ``"right"`` or ``"both"`` -> ``r_...``);
    ``"r_knee.flexion"`` stays as it is."""
    joint = angle.partition(".")[0]
    if joint.startswith(("r_", "l_")):
        return angle
    return f"{'l' if side == 'left' else 'r'}_{angle}"


def parse_angle(angle: str) -> tuple[str, int]:
    """``"r_knee.flexion"`` -> ``("r_knee", 0)``; raises ValueError on anything else."""
    joint, _, component = angle.partition(".")
    if component not in COMPONENTS or not joint:
        raise ValueError(
            f"angle must be '<joint>.<component>' with component one of {', '.join(COMPONENTS)};"
            f" got {angle!r}"
        )
    return joint, COMPONENTS.index(component)


# --- resampling --------------------------------------------------------------------


def _bracket(time: np.ndarray, new_time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left neighbour index, interpolation weight and inside-span mask of each new time."""
    time = np.asarray(time, float)
    new_time = np.asarray(new_time, float)
    if len(time) < 2:
        inside = np.isclose(new_time, time[0]) if len(time) else np.zeros(len(new_time), bool)
        return np.zeros(len(new_time), int), np.zeros(len(new_time)), inside
    left = np.clip(np.searchsorted(time, new_time, side="right") - 1, 0, len(time) - 2)
    weight = (new_time - time[left]) / (time[left + 1] - time[left])
    inside = (new_time >= time[0]) & (new_time <= time[-1])
    return left, np.clip(weight, 0.0, 1.0), inside


def resample_angles(time: np.ndarray, angles: np.ndarray, new_time: np.ndarray) -> np.ndarray:
    """Angles linearly interpolated (the short way round) at ``new_time``.

    Parameters
    ----------
    time : array, shape (Tg,)
        Strictly increasing, seconds.
    angles : array, shape (Tg,) or (Tg, K)
        Radians; NaN where missing.
    new_time : array, shape (T,)

    Returns
    -------
    array, shape (T,) or (T, K)
        NaN outside ``[time[0], time[-1]]`` and wherever a needed neighbour is NaN.
    """
    angles = np.asarray(angles, float)
    flat = angles.reshape(len(angles), -1)
    left, w, inside = _bracket(time, new_time)
    if len(time) < 2:
        out = np.where(inside[:, None], flat[left] if len(time) else np.nan, np.nan)
        return out.reshape((len(new_time), *angles.shape[1:]))
    a0, a1 = flat[left], flat[left + 1]
    w = w[:, None]
    out = rotations.wrap_angle(a0 + w * rotations.wrap_angle(a1 - a0))
    # On a sample exactly, the other neighbour does not matter (it may be missing).
    out = np.where(w == 0.0, a0, np.where(w == 1.0, a1, out))
    out[~inside] = np.nan
    return out.reshape((len(new_time), *angles.shape[1:]))


def resample_rotations(time: np.ndarray, matrices: np.ndarray, new_time: np.ndarray) -> np.ndarray:
    """Rotations interpolated along the geodesic between neighbours at ``new_time``.

    ``R(t) = R0 exp(w log(R0^T R1))``, shape (Tg, 3, 3) -> (T, 3, 3); NaN outside the span
    or where a needed neighbour is NaN.
    """
    matrices = np.asarray(matrices, float)
    left, w, inside = _bracket(time, new_time)
    out = np.full((len(new_time), 3, 3), np.nan)
    if len(time) < 2:
        if len(time):
            out[inside] = matrices[0]
        return out
    r0, r1 = matrices[left], matrices[left + 1]
    ok0 = np.isfinite(r0).all(axis=(1, 2))
    ok1 = np.isfinite(r1).all(axis=(1, 2))
    exact0 = inside & ok0 & (w == 0.0)
    exact1 = inside & ok1 & (w == 1.0)
    between = inside & ok0 & ok1 & ~exact0 & ~exact1
    out[exact0] = r0[exact0]
    out[exact1] = r1[exact1]
    if between.any():
        step = rotations.log(rotations.error_attitude(r1[between], r0[between]))
        out[between] = r0[between] @ rotations.exp(w[between, None] * step)
    return out


# --- lag ---------------------------------------------------------------------------


#: Resampled values per block of candidate lags in :func:`estimate_lag` (8 MB of floats).
_LAG_BLOCK_VALUES = 1 << 20


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a @ a) * (b @ b))
    return float(a @ b / den) if den > 0 else np.nan


def estimate_lag(
    sensor_time: np.ndarray,
    sensor_signal: np.ndarray,
    gold_time: np.ndarray,
    gold_signal: np.ndarray,
    max_lag_s: float,
    step_s: float | None = None,
    min_overlap: float = 0.5,
) -> LagEstimate:
    """The lag maximising the correlation of two signals of one angle.

    Parameters
    ----------
    sensor_time, sensor_signal : array, shape (T,)
        The sensor side (NaN where missing).
    gold_time, gold_signal : array, shape (Tg,)
        The gold standard on its own clock.
    max_lag_s : float
        Lags searched in ``[-max_lag_s, max_lag_s]``.
    step_s : float, optional
        Grid step; default half the finer of the two sampling intervals.
    min_overlap : float
        A lag counts only if at least this fraction of the sensor frames overlap.

    Returns
    -------
    LagEstimate
        ``lag_s`` such that ``gold(t + lag_s)`` matches ``sensor(t)``; lag 0 with a NaN
        correlation when no candidate has enough overlap or variance.
    """
    sensor_time = np.asarray(sensor_time, float)
    sensor_signal = np.asarray(sensor_signal, float)
    gold_time = np.asarray(gold_time, float)
    gold_signal = np.asarray(gold_signal, float)
    if step_s is None:
        dts = [np.median(np.diff(t)) for t in (sensor_time, gold_time) if len(t) > 1]
        step_s = 0.5 * min(dts) if dts else 0.01
    n_steps = int(np.floor(max_lag_s / step_s + 1e-9))
    lags = np.arange(-n_steps, n_steps + 1) * step_s
    need = max(3, int(np.ceil(min_overlap * len(sensor_time))))
    corr = np.full(len(lags), np.nan)
    overlap = np.zeros(len(lags), int)
    sensor_ok = np.isfinite(sensor_signal)
    # The gold resampled at every candidate lag in a few calls (a block of lags at a
    # time, bounded memory): the same elementwise arithmetic as one call per lag, ~600
    # calls a trial before. The correlations stay one per lag, on each lag's overlap.
    block = max(1, _LAG_BLOCK_VALUES // max(1, len(sensor_time)))
    for start in range(0, len(lags), block):
        chunk = lags[start : start + block]
        shifted = (sensor_time[None, :] + chunk[:, None]).ravel()
        resampled = resample_angles(gold_time, gold_signal, shifted).reshape(len(chunk), -1)
        for offset, g in enumerate(resampled):
            i = start + offset
            ok = np.isfinite(g) & sensor_ok
            overlap[i] = int(ok.sum())
            if overlap[i] >= need:
                corr[i] = _correlation(sensor_signal[ok], g[ok])
    if not np.isfinite(corr).any():
        return LagEstimate(0.0, np.nan, 0)
    best = int(np.nanargmax(corr))
    lag = float(lags[best])
    # The window's first or last candidate that qualified: the peak may lie beyond it.
    qualified = np.flatnonzero(np.isfinite(corr))
    at_edge = best in (int(qualified[0]), int(qualified[-1])) and len(lags) > 1
    if 0 < best < len(lags) - 1 and np.isfinite(corr[best - 1 : best + 2]).all():
        c0, c1, c2 = corr[best - 1 : best + 2]
        curvature = c0 - 2 * c1 + c2
        if curvature < 0:
            lag += float(0.5 * (c0 - c2) / curvature * step_s)
    return LagEstimate(lag, float(corr[best]), int(overlap[best]), bool(at_edge))


# --- lag options -------------------------------------------------


def correlation_at_lag(
    sensor_time: np.ndarray,
    sensor_signal: np.ndarray,
    gold_time: np.ndarray,
    gold_signal: np.ndarray,
    lag_s: float,
) -> LagEstimate:
    """The correlation of the two signals at a given lag (for a fixed or file lag).

    Shapes as :func:`estimate_lag`; the correlation is NaN with fewer than 3 overlapping
    frames or without variance.
    """
    g = resample_angles(gold_time, gold_signal, np.asarray(sensor_time, float) + lag_s)
    s = np.asarray(sensor_signal, float)
    ok = np.isfinite(g) & np.isfinite(s)
    corr = _correlation(s[ok], g[ok]) if ok.sum() >= 3 else np.nan
    return LagEstimate(float(lag_s), float(corr), int(ok.sum()))


def settings_for_trial(settings: AlignmentSettings, trial_id: str) -> AlignmentSettings:
    """The settings of one trial: ``lag = "file"`` becomes ``"fixed"`` at that trial's lag.

    Raises
    ------
    ValueError
        The lag file has no line for the trial.
    """
    if settings.lag != "file":
        return settings
    lags = dict(settings.lags)
    if trial_id not in lags:
        known = ", ".join(sorted(lags)[:8]) or "none"
        raise ValueError(f"the lag file has no lag for trial {trial_id!r} (it has: {known})")
    return replace(settings, lag="fixed", lag_s=float(lags[trial_id]))


def read_lag_file(path: str | Path) -> tuple[tuple[str, float], ...]:
    """Read a lag file: CSV with a header ``trial,lag_s`` then one line per trial.

    ``lag_s`` is seconds, gold time minus sensor time (the gold value scored at sensor
    time ``t`` is the gold standard's at ``t + lag_s``). ``#`` lines are comments.

    Raises
    ------
    ValueError
        A missing file, a bad header, a non-numeric lag or a duplicate trial, naming the
        file and the line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise ValueError(f"{path}: cannot read the lag file ({err.strerror or err})") from None
    out: dict[str, float] = {}
    header_seen = False
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if not header_seen:
            if cells != ["trial", "lag_s"]:
                raise ValueError(f"{path}, line {lineno}: the header must be 'trial,lag_s'")
            header_seen = True
            continue
        if len(cells) != 2:
            raise ValueError(f"{path}, line {lineno}: expected 'trial,lag_s', got {line!r}")
        try:
            lag = float(cells[1])
        except ValueError:
            lag = np.nan
        if not np.isfinite(lag):
            raise ValueError(f"{path}, line {lineno}: lag {cells[1]!r} is not a number")
        if cells[0] in out:
            raise ValueError(f"{path}, line {lineno}: trial {cells[0]!r} listed twice")
        out[cells[0]] = lag
    if not out:
        raise ValueError(f"{path}: no lag lines (header 'trial,lag_s', then one per trial)")
    return tuple(out.items())


def lag_warnings(lag: LagEstimate, settings: AlignmentSettings) -> list[str]:
    """Why a trial's lag should not be trusted, one message each (empty: none).

    At the search window's edge (``xcorr`` only: the true lag is probably outside
    ``max_lag_s``) and a correlation below ``settings.min_correlation`` or undefined.
    """
    if settings.lag == "none":
        return []
    out = []
    if settings.lag == "xcorr" and lag.at_edge:
        out.append(
            f"lag {lag.lag_s:+.3f} s is at the edge of the search window "
            f"(+-{settings.max_lag_s:g} s): the true lag is probably outside it; widen "
            "alignment.max_lag_s (run: --max-lag) or give the lag (alignment.lag = 'fixed')"
        )
    if not np.isfinite(lag.correlation):
        out.append(
            f"lag {lag.lag_s:+.3f} s: no correlation could be computed for {settings.angle} "
            "(no overlap or no motion); check the sync reference"
        )
    elif lag.correlation < settings.min_correlation:
        out.append(
            f"lag {lag.lag_s:+.3f} s has correlation {lag.correlation:.2f} < "
            f"{settings.min_correlation:g} on {settings.angle}: the sync may be wrong; choose "
            "a reference angle that moves in the trial (alignment.angle) or give the lag"
        )
    return out


def elbow_flexion(points: np.ndarray, side: str) -> np.ndarray:
    """Elbow flexion (T,) radians from tracked points (T, 12, 3): 0 straight, the angle
    between upper arm and forearm; NaN where a point is missing."""
    p = {name: np.asarray(points, float)[:, i] for i, name in enumerate(POINTS)}
    upper = p[f"{side}_elbow"] - p[f"{side}_shoulder"]
    fore = p[f"{side}_hand"] - p[f"{side}_elbow"]
    norms = np.linalg.norm(upper, axis=-1) * np.linalg.norm(fore, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(upper * fore, -1) / norms
    return np.arccos(np.clip(cos, -1.0, 1.0))


# --- end lag options -----------------------------------------------------------------


def positions_angle(points: np.ndarray, angle: str) -> np.ndarray:
    """A hip, knee or elbow angle computed geometrically from tracked points, for lag estimation.

    Parameters
    ----------
    points : array, shape (T, 12, 3)
        Tracked points (``skeleton.POINTS``) relative to the trunk joint, body frame.
    angle : str
        One of :data:`POSITION_ANGLES`.

    Returns
    -------
    array, shape (T,)
        Radians; knee (elbow) flexion is the angle between thigh and shank (upper arm
        and forearm); hip angles are the
        thigh's direction in a trunk frame built from the shoulders and hips (y from
        mid-hips to mid-shoulders, z from the left to the right hip). NaN where a point is
        missing.
    """
    if angle not in POSITION_ANGLES:
        raise ValueError(
            f"positions reference cannot compute {angle!r}; allowed: {POSITION_ANGLES}"
        )
    joint, comp = parse_angle(angle)
    side = joint[0]
    if joint.endswith("elbow"):
        return elbow_flexion(points, side)
    p = {name: np.asarray(points, float)[:, i] for i, name in enumerate(POINTS)}
    thigh = p[f"{side}_knee"] - p[f"{side}_hip"]
    if joint.endswith("knee"):
        shank = p[f"{side}_foot"] - p[f"{side}_knee"]
        cos = np.sum(thigh * shank, -1) / (
            np.linalg.norm(thigh, axis=-1) * np.linalg.norm(shank, axis=-1)
        )
        return np.arccos(np.clip(cos, -1.0, 1.0))
    up = 0.5 * (p["r_shoulder"] + p["l_shoulder"]) - 0.5 * (p["r_hip"] + p["l_hip"])
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    right = p["r_hip"] - p["l_hip"]
    right -= np.sum(right * up, -1, keepdims=True) * up
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    forward = np.cross(up, right)
    down = -np.sum(thigh * up, -1)
    if comp == 0:
        return np.arctan2(np.sum(thigh * forward, -1), down)
    lateral = np.sum(thigh * right, -1)  # medial is -z on the right, +z on the left
    return np.arctan2(-lateral if side == "r" else lateral, down)


# --- offsets -----------------------------------------------------------------------


def _window(ok: np.ndarray, policy: str, n_frames: int) -> np.ndarray:
    if policy not in OFFSET_POLICIES:
        raise ValueError(f"offset policy must be one of {OFFSET_POLICIES}, got {policy!r}")
    if policy == "none" or policy in CROSS_TRIAL_POLICIES:
        # Cross-trial policies: no offset within the unit (applied at table time).
        return np.zeros_like(ok)
    if policy == "scored-mean-shape-only":
        return ok
    with_data = np.flatnonzero(ok)
    if 0 < len(with_data) < n_frames:
        # Taking them all would silently be the scored-data mean, movement included
        # (a component with no data at all gives NaN, as documented).
        raise ScoringError(
            f"alignment.offset_frames = {n_frames}, but only {len(with_data)} frames have "
            "data: lower offset_frames or choose another offset policy"
        )
    window = np.zeros_like(ok)
    window[with_data[:n_frames]] = True
    return window


def angle_offset(
    estimate: np.ndarray, gold: np.ndarray, policy: str, n_frames: int = 15
) -> np.ndarray:
    """Offset to add to angle gold standards, shape (T, 3) x 2 -> (3,) radians.

    The circular mean of ``estimate - gold`` per component over the policy's window (rows
    where both are finite); zeros for ``none`` or an empty window, NaN for a component
    with no data in the window.
    """
    estimate = np.asarray(estimate, float)
    gold = np.asarray(gold, float)
    out = np.zeros(estimate.shape[1])
    for k in range(estimate.shape[1]):
        ok = np.isfinite(estimate[:, k]) & np.isfinite(gold[:, k])
        window = _window(ok, policy, n_frames)
        if policy == "none" or policy in CROSS_TRIAL_POLICIES:
            continue
        if not window.any():
            out[k] = np.nan
            continue
        d = rotations.wrap_angle(estimate[window, k] - gold[window, k])
        out[k] = np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d)))
    return out


def rotation_offset(
    estimate: np.ndarray, gold: np.ndarray, policy: str, n_frames: int = 15
) -> np.ndarray:
    """Constant rotation ``C`` with ``R_gold C`` the offset-corrected gold, (T,3,3) x 2 -> (3,3).

    ``C`` is the chordal mean of the error rotations ``R_gold^T R_estimate`` over the
    policy's window; the identity for ``none``; NaN when the window is empty.
    """
    estimate = np.asarray(estimate, float)
    gold = np.asarray(gold, float)
    ok = np.isfinite(estimate).all(axis=(1, 2)) & np.isfinite(gold).all(axis=(1, 2))
    window = _window(ok, policy, n_frames)
    if policy == "none" or policy in CROSS_TRIAL_POLICIES:
        return np.eye(3)
    if not window.any():
        return np.full((3, 3), np.nan)
    errors = rotations.log(rotations.error_attitude(estimate[window], gold[window]))
    return rotations.exp(rotations.mean_rotvec(errors))


def apply_angle_offset(gold: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Gold angles (T, 3) shifted by an offset (3,); a NaN offset leaves that component as is."""
    return rotations.wrap_angle(np.asarray(gold, float) + np.nan_to_num(offset))


def apply_rotation_offset(gold: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Gold rotations (T, 3, 3) times a constant offset rotation (3, 3) on the right."""
    if not np.isfinite(offset).all():
        return np.asarray(gold, float)
    return np.asarray(gold, float) @ offset


# --- offsets from a calibration trial ----------------------------------------------------


@dataclass(frozen=True)
class CalibrationOffset:
    """A joint's offset measured on a calibration trial.

    Attributes
    ----------
    kind : {"rotations", "angles"}
        The gold standard's kind, as scored.
    rotation : array, shape (3, 3)
        ``C`` with ``R_gold C`` the corrected gold (``rotations``; identity for angles).
    angles : array, shape (3,)
        Per component, radians: the anatomical angles of ``C`` (``rotations``) or the
        offset added to the gold angles (``angles``); NaN where the calibration had no data.
    n_frames : int
        Calibration frames used.
    """

    kind: str
    rotation: np.ndarray
    angles: np.ndarray
    n_frames: int


def calibration_offset(
    joint: str, score: metrics.JointScore, kind: str, n_frames: int = 0
) -> CalibrationOffset:
    """The offset of one joint from its scored calibration trial (scored with no offset).

    Parameters
    ----------
    joint : str
        A key of :data:`metrics.SCORABLE_JOINTS`.
    score : JointScore
        The calibration trial's per-frame score, radians.
    kind : {"rotations", "angles"}
        ``rotations``: ``C`` is the chordal mean of the error rotations (rebuilt from the
        error components, which are the anatomical angles of ``E``); ``angles``: the
        circular mean of each error component.
    n_frames : int
        Use only the first ``n_frames`` frames with data (0: all).

    Returns
    -------
    CalibrationOffset
    """
    error = np.asarray(score.error, float)
    if kind == "rotations":
        e = metrics.rotations_from_angles(joint, error[:, :3])
        ok = np.isfinite(e).all(axis=(1, 2))
        if n_frames:
            ok[np.flatnonzero(ok)[n_frames:]] = False
        if not ok.any():
            return CalibrationOffset(kind, np.full((3, 3), np.nan), np.full(3, np.nan), 0)
        c = rotations.exp(rotations.mean_rotvec(rotations.log(e[ok])))
        return CalibrationOffset(kind, c, metrics.joint_angles(joint, c[None])[0], int(ok.sum()))
    if kind != "angles":
        raise ValueError(f"gold kind must be 'rotations' or 'angles', got {kind!r}")
    off = np.full(3, np.nan)
    n = 0
    for k in range(3):
        d = error[np.isfinite(error[:, k]), k]
        if n_frames:
            d = d[:n_frames]
        n = max(n, len(d))
        if len(d):
            off[k] = np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d)))
    return CalibrationOffset(kind, np.eye(3), off, n)


def apply_calibration(
    joint: str, score: metrics.JointScore, offset: CalibrationOffset
) -> metrics.JointScore:
    """A scored trial's per-frame score with a calibration offset removed.

    The estimate is unchanged; the gold standard becomes ``R_gold C`` (rotations) or
    ``gold + offset`` (angles), and the errors are recomputed from both exactly as
    :func:`metrics.score_rotations` / :func:`metrics.score_angles` do. A component whose
    offset is NaN (no calibration data) becomes NaN: no offset is no calibration.
    """
    estimate = metrics.rotations_from_angles(joint, score.estimate)
    if offset.kind == "rotations":
        gold = metrics.rotations_from_angles(joint, score.gold)
        if not np.isfinite(offset.rotation).all():
            gold = np.full_like(gold, np.nan)
        return metrics.score_rotations(joint, estimate, gold @ offset.rotation)
    gold = rotations.wrap_angle(np.asarray(score.gold, float) + offset.angles)
    return metrics.score_angles(joint, estimate, gold)
