"""Model training: the noise model of the particle filter and the UKF, from recordings.

De Rosario et al. (2014), "Model training": ``Σy`` (full) from static Kinect recordings,
``Σθ`` (diagonal) from the frame-to-frame differences of the gold standard's joint
rotations during cyclic movements, both made left-right symmetric by averaging.

``Σy`` (:func:`estimate_obs_cov`)
    Each static trial's sensor stream (its first ``n_static`` frames, or all) is put in
    model terms with :func:`jointbench.models.calibration.calibrate_stream` (its body
    frame, from that trial's own static frames; ``theta0="null"``: no pose fit is needed)
    and :func:`jointbench.models.calibration.to_observations`: the 12 points relative to the
    trunk joint, body axes (x forward, y up, z right). Frames with every point tracked
    are kept; their deviations about the trial's own mean are pooled over trials, with
    ``sum(n_i) - n_trials`` degrees of freedom (each trial's mean costs one).

``Σθ`` (:func:`estimate_step_sd`)
    Each cyclic trial's gold standard is resampled at the trial's *sensor* frame rate
    (the filter's step is one sensor frame), starting at its first sample. With full
    rotations (``GoldStandard.rotations``): geodesic interpolation between samples, and
    the step of a 3-DOF joint is the rotation vector of ``R_k^T R_{k+1}`` (the local,
    right-side perturbation that ``rotations.integrate`` applies), of a 1-DOF joint the
    change of ``rotations.revolute_angle``. With anatomical angles only (UI-PRMD's
    Plug-in-Gait): linear interpolation per component, and the step of each component
    stands for one DOF: hip flexion -> ``hip.z``, adduction -> ``hip.x``, internal
    rotation -> ``hip.y`` (their axes in the null posture), knee flexion -> ``knee``; this
    informs only the hips and knees, every other DOF keeps the prior's SD. The SD of a
    DOF is the root mean square of its steps (the random walk's steps have mean zero).

Symmetry (both)
    The paper "forced" symmetry "by averaging the variances of the left and right joints
    for both covariance matrices". Here ``Σy <- (Σy + M Σy M) / 2`` with ``M`` the mirror
    through the sagittal plane on the 36 coordinates (swap each right point with its left
    twin and negate the z coordinates): variances of twin coordinates are averaged and
    every covariance between mirrored coordinates too, with the sign the mirror gives
    (e.g. the x-z covariance of the left hand is the negated x-z covariance of the right
    hand). For the diagonal ``Σθ``, the variances of twin DOFs are averaged (a mirror
    flips the signs of some rotation-vector components, which does not change a
    variance); if only one twin is informed, its variance serves both.

CLI: ``jointbench train CONFIG --out FILE`` (a training config, ``configs/training/``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jointbench.estimators.noise import NoiseModel
from jointbench.models import rotations
from jointbench.models.skeleton import (
    DOF_NAMES,
    JOINT_SLICES,
    JOINTS,
    N_DOF,
    N_OBS,
    POINTS,
)
from jointbench.types.errors import TrainingError
from jointbench.types.recordings import SensorStream, Trial

#: Fewest finite steps for a DOF's SD to be estimated rather than taken from the prior.
MIN_STEPS = 10
#: Anatomical component -> hip rotation-vector component it stands for (null posture).
_HIP_COMPONENT_TO_AXIS = {0: 2, 1: 0, 2: 1}  # flexion -> z, adduction -> x, rotation -> y


@dataclass(frozen=True)
class ObsCovEstimate:
    """Pooled observation covariance.

    Attributes
    ----------
    cov : array, shape (36, 36)
        m^2, body axes, ``skeleton.POINTS`` order.
    n_frames : int
        Complete static frames used.
    n_trials : int
        Static trials that contributed.
    """

    cov: np.ndarray
    n_frames: int
    n_trials: int


@dataclass(frozen=True)
class StepEstimate:
    """Random-walk step SDs per DOF.

    Attributes
    ----------
    sd : array, shape (19,)
        Radians per sensor frame; NaN where not informed.
    n_steps : array of int, shape (19,)
        Finite steps behind each SD (before symmetrisation).
    """

    sd: np.ndarray
    n_steps: np.ndarray

    @property
    def informed(self) -> np.ndarray:
        return np.isfinite(self.sd)


# --- mirrors ---------------------------------------------------------------------


def observation_mirror() -> np.ndarray:
    """The sagittal mirror on the 36 observed coordinates, shape (36, 36).

    Swaps every right point with its left twin and negates z (body z is to the right).
    """
    m = np.zeros((N_OBS, N_OBS))
    for i, p in enumerate(POINTS):
        twin = POINTS.index(_twin(p))
        for a, sign in enumerate((1.0, 1.0, -1.0)):
            m[3 * twin + a, 3 * i + a] = sign
    return m


def _twin(name: str) -> str:
    if name.startswith("r_"):
        return "l_" + name[2:]
    if name.startswith("l_"):
        return "r_" + name[2:]
    return name


def _dof_twins() -> np.ndarray:
    """Index of each DOF's mirror twin (itself for the trunk), shape (19,)."""
    out = np.arange(N_DOF)
    for i, name in enumerate(DOF_NAMES):
        joint, _, comp = name.partition(".")
        twin = _twin(joint) + (f".{comp}" if comp else "")
        out[i] = DOF_NAMES.index(twin)
    return out


# --- Σy ----------------------------------------------------------------------------


def static_observations(stream: SensorStream) -> tuple[np.ndarray, np.ndarray]:
    """A static stream in model terms (its own body frame), points and tracked.

    Returns
    -------
    points : array, shape (T, 12, 3)
        Metres, body axes, relative to the trunk joint; NaN where not tracked.
    tracked : array of bool, shape (T, 12)
    """
    from jointbench.models.calibration import calibrate_stream, to_observations

    # Positions only: the orientations' segment alignment is not needed here (and costly).
    positions_only = SensorStream(
        stream.time, stream.positions, stream.tracked, None, stream.layout
    )
    calibration = calibrate_stream(positions_only, n_static=len(stream.time), theta0="null")
    obs = to_observations(positions_only, calibration)
    return obs.points, obs.tracked


def estimate_obs_cov(
    static_trials: Sequence[Trial],
    *,
    n_static: int | None = None,
    symmetric: bool = True,
) -> ObsCovEstimate:
    """Pooled covariance of the observed points about each static trial's mean.

    Parameters
    ----------
    static_trials : sequence of Trial
    n_static : int, optional
        Use each trial's first ``n_static`` frames (None: all).
    symmetric : bool
        Average with its left-right mirror (module docstring).

    Returns
    -------
    ObsCovEstimate
    """
    if n_static is not None and n_static < 2:
        raise TrainingError(f"n_static must be at least 2, got {n_static}")
    scatter = np.zeros((N_OBS, N_OBS))
    n_frames = n_trials = 0
    for trial in static_trials:
        stream = _head(trial.sensor, n_static)
        points, tracked = static_observations(stream)
        complete = tracked.all(axis=1)
        y = points[complete].reshape(-1, N_OBS)
        if len(y) < 2:
            continue
        dev = y - y.mean(axis=0)
        scatter += dev.T @ dev
        n_frames += len(y)
        n_trials += 1
    dof = n_frames - n_trials
    if dof <= N_OBS:
        raise TrainingError(
            f"Σy needs more than {N_OBS} degrees of freedom of complete static frames "
            f"(frames minus trials); got {dof} from {n_trials} trial(s)"
        )
    cov = scatter / dof
    if symmetric:
        m = observation_mirror()
        cov = 0.5 * (cov + m @ cov @ m.T)
    return ObsCovEstimate(cov=0.5 * (cov + cov.T), n_frames=n_frames, n_trials=n_trials)


def _head(stream: SensorStream, n: int | None) -> SensorStream:
    if n is None or n >= len(stream.time):
        return stream
    return SensorStream(
        time=stream.time[:n],
        positions=stream.positions[:n],
        tracked=stream.tracked[:n],
        orientations=None if stream.orientations is None else stream.orientations[:n],
        layout=stream.layout,
    )


# --- Σθ ----------------------------------------------------------------------------


def estimate_step_sd(
    cyclic_trials: Sequence[Trial],
    *,
    symmetric: bool = True,
    min_steps: int = MIN_STEPS,
) -> StepEstimate:
    """RMS frame-to-frame step of every DOF the gold standards inform.

    Parameters
    ----------
    cyclic_trials : sequence of Trial
        Each with a gold standard and a sensor stream (whose rate sets the step).
    symmetric : bool
        Average the variances of twin DOFs (module docstring).
    min_steps : int
        Fewest finite steps for a DOF to count as informed.

    Returns
    -------
    StepEstimate
        NaN SDs where not informed.
    """
    sum_sq = np.zeros(N_DOF)
    count = np.zeros(N_DOF, int)
    for trial in cyclic_trials:
        if trial.gold is None:
            raise TrainingError(f"cyclic trial {trial.id} has no gold standard")
        rate = trial.sensor.rate
        if rate <= 0:
            raise TrainingError(f"cyclic trial {trial.id}: its sensor has no frame rate")
        steps = gold_steps(trial.gold, 1.0 / rate)
        ok = np.isfinite(steps)
        sum_sq += np.where(ok, steps**2, 0.0).sum(axis=0)
        count += ok.sum(axis=0)
    n_steps = count.copy()
    var = np.where(count >= min_steps, sum_sq / np.maximum(count, 1), np.nan)
    if symmetric:
        twins = _dof_twins()
        paired = var[twins]
        var = np.where(
            np.isfinite(var) & np.isfinite(paired),
            0.5 * (var + paired),
            np.where(np.isfinite(var), var, paired),
        )
    return StepEstimate(sd=np.sqrt(var), n_steps=n_steps)


def gold_steps(gold, dt: float) -> np.ndarray:
    """Frame-to-frame steps of a gold standard resampled every ``dt`` seconds.

    Parameters
    ----------
    gold : GoldStandard
    dt : float
        The sensor's frame interval, seconds.

    Returns
    -------
    array, shape (K, 19)
        Tangent steps per DOF (radians); NaN where the gold standard does not say.
    """
    t = gold.time
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1) * dt
    steps = np.full((max(len(grid) - 1, 0), N_DOF), np.nan)
    if len(grid) < 2:
        return steps
    done = set()
    for name, n in JOINTS:
        s = JOINT_SLICES[name]
        if name in gold.rotations:
            mats = _resample_rotations(t, gold.rotations[name], grid)
            if n == 3:
                vec = _log_or_nan(mats)
                steps[:, s] = rotations.relative_rotvec(vec[:-1], vec[1:])
            else:
                angle = _revolute_or_nan(name, mats)
                steps[:, s.start] = rotations.wrap_angle(np.diff(angle))
            done.add(name)
    for name, n in JOINTS:
        if name in done or name not in gold.angles or not name.endswith(("hip", "knee")):
            continue
        s = JOINT_SLICES[name]
        angles = _resample_linear(t, gold.angles[name], grid)
        d = rotations.wrap_angle(np.diff(angles, axis=0))
        if n == 3:
            for comp, axis in _HIP_COMPONENT_TO_AXIS.items():
                steps[:, s.start + axis] = d[:, comp]
        else:
            steps[:, s.start] = d[:, 0]
    return steps


def _log_or_nan(mats: np.ndarray) -> np.ndarray:
    out = np.full((len(mats), 3), np.nan)
    ok = np.all(np.isfinite(mats), axis=(-2, -1))
    if ok.any():
        out[ok] = rotations.log(mats[ok])
    return out


def _revolute_or_nan(name: str, mats: np.ndarray) -> np.ndarray:
    out = np.full(len(mats), np.nan)
    ok = np.all(np.isfinite(mats), axis=(-2, -1))
    if ok.any():
        out[ok] = rotations.revolute_angle(name, mats[ok])
    return out


def _bracket(t: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each grid time, the sample index before it and the fraction to the next."""
    k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    frac = np.clip((grid - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)
    return k, frac


def _resample_linear(t: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation (N, C) -> (G, C); NaN where either neighbour is NaN."""
    if len(t) == 1:
        return np.repeat(values[:1], len(grid), axis=0)
    k, frac = _bracket(t, grid)
    return values[k] * (1 - frac)[:, None] + values[k + 1] * frac[:, None]


def _resample_rotations(t: np.ndarray, mats: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Geodesic interpolation (N, 3, 3) -> (G, 3, 3); NaN where a neighbour is NaN."""
    if len(t) == 1:
        return np.repeat(mats[:1], len(grid), axis=0)
    k, frac = _bracket(t, grid)
    a, b = _log_or_nan(mats[k]), _log_or_nan(mats[k + 1])
    out = np.full((len(grid), 3, 3), np.nan)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if ok.any():
        rel = rotations.relative_rotvec(a[ok], b[ok])
        out[ok] = rotations.exp(rotations.compose_rotvec(a[ok], frac[ok, None] * rel))
    return out


# --- the noise model ----------------------------------------------------------------


def train_noise_model(
    static_trials: Sequence[Trial],
    cyclic_trials: Sequence[Trial],
    *,
    prior: NoiseModel | None = None,
    n_static: int | None = None,
    symmetric: bool = True,
    min_steps: int = MIN_STEPS,
) -> NoiseModel:
    """The paper's model training: ``Σy`` from static trials, ``Σθ`` from cyclic ones.

    Parameters
    ----------
    static_trials : sequence of Trial
        Static recordings of the sensor (empty: keep the prior's ``Σy``).
    cyclic_trials : sequence of Trial
        Movements with a gold standard (empty: keep the prior's ``Σθ``).
    prior : NoiseModel, optional
        Supplies what the recordings do not inform. Default ``NoiseModel.paper()``.
    n_static : int, optional
        Frames used from the start of each static trial (None: all).
    symmetric : bool
        Make both left-right symmetric (the paper does).
    min_steps : int
        Fewest steps for a DOF's SD to be estimated.

    Returns
    -------
    NoiseModel
        ``source`` says what was trained from what; ``.save(path)`` writes the file the
        PF and UKF read.
    """
    prior = NoiseModel.paper() if prior is None else prior
    notes = []
    obs_cov = prior.obs_cov
    if static_trials:
        est = estimate_obs_cov(static_trials, n_static=n_static, symmetric=symmetric)
        obs_cov = est.cov
        notes.append(f"Σy from {est.n_frames} static frames of {est.n_trials} trial(s)")
    else:
        notes.append("Σy from the prior")
    step_sd = prior.step_sd
    if cyclic_trials:
        steps = estimate_step_sd(cyclic_trials, symmetric=symmetric, min_steps=min_steps)
        step_sd = np.where(steps.informed, steps.sd, prior.step_sd)
        kept = [DOF_NAMES[i] for i in np.flatnonzero(~steps.informed)]
        notes.append(
            f"Σθ from {len(cyclic_trials)} cyclic trial(s)"
            + (f"; prior for {', '.join(kept)}" if kept else "")
        )
    else:
        notes.append("Σθ from the prior")
    prior_source = f" (prior: {prior.source})" if prior.source else ""
    return NoiseModel(
        step_sd=step_sd,
        obs_cov=obs_cov,
        source="trained: " + "; ".join(notes) + prior_source,
    )


# --- reporting ------------------------------------------------------------------------

_TABLE_ROWS = ("trunk", "shoulder", "elbow", "hand", "hip", "knee", "foot")


def table1(model: NoiseModel, side: str = "r") -> dict[str, dict[str, tuple[float, ...]]]:
    """A noise model in the layout of the paper's Table 1 (one side).

    Returns
    -------
    dict
        ``{"step_sd_deg": {row: (x, y, z) or (x,)}, "obs_sd_mm": {row: (x, y, z)}}`` with
        the observation axes as the paper's camera axes: x lateral (body z), y up, z
        depth (body x).
    """
    step = np.rad2deg(model.step_sd)
    obs = model.obs_sd * 1000.0
    out: dict[str, dict[str, tuple[float, ...]]] = {"step_sd_deg": {}, "obs_sd_mm": {}}
    for row in _TABLE_ROWS:
        joint = row if row == "trunk" else f"{side}_{row}"
        if joint in JOINT_SLICES:
            out["step_sd_deg"][row] = tuple(float(v) for v in step[JOINT_SLICES[joint]])
        if joint in POINTS:
            i = POINTS.index(joint)
            x, y, z = obs[3 * i : 3 * i + 3]
            out["obs_sd_mm"][row] = (float(z), float(y), float(x))
    return out


def format_comparison(trained: NoiseModel, reference: NoiseModel | None = None) -> str:
    """Trained SDs next to a reference's (default the paper's Table 1), as text."""
    reference = NoiseModel.paper() if reference is None else reference
    a, b = table1(trained), table1(reference)
    w = 7

    def cells(values: tuple[float, ...] | None) -> str:
        padded = list(values or ()) + [np.nan] * (3 - len(values or ()))
        return "".join(("-" if np.isnan(v) else f"{v:.2f}").rjust(w) for v in padded)

    axes = "".join(c.rjust(w) for c in "xyz")
    lines = [
        "Right side (left-right symmetric). Step SD per sensor frame; observation axes as",
        "the paper's Table 1: x lateral, y up, z depth.",
        f"{'':10}{'step SD (deg)':^{6 * w}}  {'observation SD (mm)':^{6 * w}}",
        f"{'':10}{'trained':^{3 * w}}{'paper':^{3 * w}}  {'trained':^{3 * w}}{'paper':^{3 * w}}",
        f"{'':10}{axes}{axes}  {axes}{axes}",
    ]
    for row in _TABLE_ROWS:
        lines.append(
            f"{row:10}{cells(a['step_sd_deg'].get(row))}{cells(b['step_sd_deg'].get(row))}  "
            f"{cells(a['obs_sd_mm'].get(row))}{cells(b['obs_sd_mm'].get(row))}"
        )
    return "\n".join(lines)


__all__ = [
    "ObsCovEstimate",
    "StepEstimate",
    "TrainingError",
    "estimate_obs_cov",
    "estimate_step_sd",
    "format_comparison",
    "gold_steps",
    "observation_mirror",
    "static_observations",
    "table1",
    "train_noise_model",
]
