"""Σy from motion residuals against the marker gold's joint centres (issue 15).

The paper trains ``Σy`` on static frames; Kinect v2's error in motion is larger. Here,
for each cyclic training trial with raw markers (UI-PRMD with ``gold = "markers"`` or
any reader that fills ``GoldStandard.markers``):

1. **Kinect side**: the trial's stream in model terms, exactly as a unit sees it
   (:func:`jointbench.models.calibration.calibrate_stream` on its first ``n_static``
   frames, ``theta0 = "null"``, then ``to_observations``): the 12 points relative to the
   trunk joint, in the calibration's fixed body frame, metres.
2. **Marker side**: the marker model's joint centres
   (:func:`jointbench.evaluation.data.markers.marker_kinematics`): shoulders, elbows,
   wrists (for the Kinect hands), hips, knees and ankles (for the Kinect feet). The
   Kinect trunk joint (SpineMid) has no marker counterpart: it is placed on the
   mid-hip to mid-shoulder line at the fraction ``α`` where the Kinect's own trunk joint
   sits in that trial's calibration frames (``α`` the projection of the trunk joint on
   that line). The points are expressed relative to it, in the marker trunk frame
   (``frames["trunk"]``: y mid-hips to mid-shoulders, z left to right hip, the body
   frame's own definition) averaged over the same calibration time, so both sides are
   "relative to the trunk joint, body axes, fixed at calibration".
3. **Time alignment**: the marker points are interpolated at the Kinect frame times
   plus a lag; the lag (within ``±max_lag_s``, on a 1/30 s grid) is the one that
   minimises the residual's variance about its mean over all complete frames: the two
   systems are cut separately and have no common clock.
4. **Residuals**: Kinect minus markers over every complete frame (all 12 points tracked
   and every centre finite); each trial's mean residual is removed (the constant part
   is the two skeletons' different definitions: Kinect's hand and foot are not the
   wrist and ankle centres, SpineMid is not on the hip-shoulder line, and the filters
   calibrate their segment lengths on the Kinect anyway), and the deviations are pooled
   over trials with ``sum(n_i) - n_trials`` degrees of freedom, then made left-right
   symmetric as the static estimate is (:func:`.noise_model.observation_mirror`).

Approximations to state next to any result: the hand and foot rows include the wrist-
to-hand and ankle-to-foot levers rotating with the segment (so they overstate the
sensor's error there); minimising the residual over the lag biases ``Σy`` slightly low;
the trunk joint's position on the hip-shoulder line is assumed fixed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import markers as marker_model
from jointbench.models import rotations
from jointbench.models.skeleton import N_OBS, POINTS
from jointbench.types.errors import TrainingError
from jointbench.types.recordings import SensorStream, Trial

#: The ``obs_source`` value that selects this estimate.
OBS_SOURCE = "motion-markers"
#: Marker-model centre standing for each observed Kinect point.
MARKER_POINTS = {
    "r_shoulder": "r_shoulder",
    "r_elbow": "r_elbow",
    "r_hand": "r_wrist",
    "l_shoulder": "l_shoulder",
    "l_elbow": "l_elbow",
    "l_hand": "l_wrist",
    "r_hip": "r_hip",
    "r_knee": "r_knee",
    "r_foot": "r_ankle",
    "l_hip": "l_hip",
    "l_knee": "l_knee",
    "l_foot": "l_ankle",
}
DEFAULT_N_STATIC = 8
DEFAULT_MAX_LAG_S = 1.5


@dataclass(frozen=True)
class MotionResiduals:
    """One trial's aligned residuals.

    Attributes
    ----------
    residuals : array, shape (K, 36)
        Kinect minus marker points (metres, body axes, ``POINTS`` order), complete frames.
    lag_s : float
        Seconds added to the Kinect times to read the marker clock.
    """

    residuals: np.ndarray
    lag_s: float


def _kinect_points(stream: SensorStream, n_static: int) -> tuple[np.ndarray, np.ndarray]:
    from jointbench.models.calibration import calibrate_stream, to_observations

    positions_only = SensorStream(
        stream.time, stream.positions, stream.tracked, None, stream.layout
    )
    calibration = calibrate_stream(positions_only, n_static=n_static, theta0="null")
    obs = to_observations(positions_only, calibration)
    return obs.points, obs.tracked


def _interp(t: np.ndarray, values: np.ndarray, new_t: np.ndarray) -> np.ndarray:
    """Linear interpolation of (Tg, ...) at new_t; NaN outside or next to a NaN."""
    flat = values.reshape(len(t), -1)
    k = np.searchsorted(t, new_t, side="right") - 1
    inside = (k >= 0) & (k < len(t) - 1)
    k = np.clip(k, 0, len(t) - 2)
    frac = ((new_t - t[k]) / (t[k + 1] - t[k]))[:, None]
    out = flat[k] * (1 - frac) + flat[k + 1] * frac
    out[~inside] = np.nan
    return out.reshape((len(new_t), *values.shape[1:]))


def trial_residuals(
    trial: Trial, n_static: int = DEFAULT_N_STATIC, max_lag_s: float = DEFAULT_MAX_LAG_S
) -> MotionResiduals:
    """Aligned Kinect-minus-marker residuals of one trial (module docstring).

    Raises
    ------
    TrainingError
        The trial has no raw markers, or no complete frame at any lag.
    """
    if trial.gold is None or not trial.gold.markers:
        raise TrainingError(
            f"trial {trial.id}: motion-trained Σy needs raw markers (UI-PRMD: gold = 'markers')"
        )
    points, tracked = _kinect_points(trial.sensor, n_static)
    kin = marker_model.marker_kinematics(trial.gold.markers)
    gold_t = trial.gold.time
    centres = np.stack([kin.centres[MARKER_POINTS[p]] for p in POINTS], axis=1)  # (Tg,12,3)
    idx = {p: i for i, p in enumerate(POINTS)}
    # α: where the Kinect trunk joint sits on its hip-to-shoulder line at calibration.
    cal = points[:n_static]
    mid_hips = 0.5 * (cal[:, idx["r_hip"]] + cal[:, idx["l_hip"]])
    mid_sh = 0.5 * (cal[:, idx["r_shoulder"]] + cal[:, idx["l_shoulder"]])
    axis = mid_sh - mid_hips
    alpha = float(np.nanmedian(np.sum(-mid_hips * axis, 1) / np.sum(axis * axis, 1)))
    m_hips = 0.5 * (centres[:, idx["r_hip"]] + centres[:, idx["l_hip"]])
    m_sh = 0.5 * (centres[:, idx["r_shoulder"]] + centres[:, idx["l_shoulder"]])
    trunk = m_hips + alpha * (m_sh - m_hips)
    # The marker body frame, fixed: the mean trunk frame over the calibration time.
    t_cal = trial.sensor.time[min(n_static, len(trial.sensor.time)) - 1] - trial.sensor.time[0]
    head = gold_t <= gold_t[0] + t_cal + 1e-9
    frames = kin.frames["trunk"][head]
    frames = frames[np.all(np.isfinite(frames), axis=(1, 2))]
    if not len(frames):
        raise TrainingError(f"trial {trial.id}: no marker trunk frame at calibration")
    lab_R_body = rotations.exp(rotations.mean_rotvec(rotations.log(frames)))
    marker_body = np.einsum("ji,tpj->tpi", lab_R_body, centres - trunk[:, None, :])
    marker_flat = marker_body.reshape(len(gold_t), N_OBS)
    complete = tracked.all(axis=1) & np.isfinite(points).all(axis=(1, 2))
    kin_flat = points.reshape(len(points), N_OBS)
    sensor_t = trial.sensor.time - trial.sensor.time[0]
    best = None
    for lag in np.arange(-max_lag_s, max_lag_s + 1e-9, 1.0 / 30.0):
        m = _interp(gold_t - gold_t[0], marker_flat, sensor_t + lag)
        ok = complete & np.isfinite(m).all(axis=1)
        if ok.sum() < max(10, len(sensor_t) // 2):
            continue
        r = kin_flat[ok] - m[ok]
        score = float(np.sum((r - r.mean(0)) ** 2) / ok.sum())
        if best is None or score < best[0]:
            best = (score, lag, r)
    if best is None:
        raise TrainingError(f"trial {trial.id}: no lag leaves enough complete frames")
    return MotionResiduals(residuals=best[2], lag_s=float(best[1]))


@dataclass(frozen=True)
class MotionObsCov:
    """Pooled motion-residual covariance.

    Attributes
    ----------
    cov : array, shape (36, 36)
        m², body axes, ``POINTS`` order.
    n_frames, n_trials : int
    lags_s : tuple of float
        Each trial's lag.
    """

    cov: np.ndarray
    n_frames: int
    n_trials: int
    lags_s: tuple[float, ...]


def estimate_motion_obs_cov(
    trials: Sequence[Trial],
    *,
    n_static: int = DEFAULT_N_STATIC,
    symmetric: bool = True,
    max_lag_s: float = DEFAULT_MAX_LAG_S,
) -> MotionObsCov:
    """Σy pooled from the trials' motion residuals about each trial's mean.

    Raises
    ------
    TrainingError
        A trial has no markers, or too few degrees of freedom overall.
    """
    from jointbench.evaluation.training.noise_model import observation_mirror

    scatter = np.zeros((N_OBS, N_OBS))
    n_frames = 0
    lags = []
    for trial in trials:
        res = trial_residuals(trial, n_static, max_lag_s)
        dev = res.residuals - res.residuals.mean(axis=0)
        scatter += dev.T @ dev
        n_frames += len(dev)
        lags.append(res.lag_s)
    dof = n_frames - len(lags)
    if dof <= N_OBS:
        raise TrainingError(
            f"motion-trained Σy needs more than {N_OBS} degrees of freedom; got {dof} "
            f"from {len(lags)} trial(s)"
        )
    cov = scatter / dof
    if symmetric:
        mirror = observation_mirror()
        cov = 0.5 * (cov + mirror @ cov @ mirror.T)
    return MotionObsCov(0.5 * (cov + cov.T), n_frames, len(lags), tuple(lags))


def with_motion_obs_cov(
    model: NoiseModel,
    cyclic_trials: Sequence[Trial],
    *,
    n_static: int | None = None,
    symmetric: bool = True,
) -> NoiseModel:
    """``model`` with Σy replaced by the motion-residual estimate of ``cyclic_trials``."""
    est = estimate_motion_obs_cov(
        cyclic_trials, n_static=n_static or DEFAULT_N_STATIC, symmetric=symmetric
    )
    # The static Σy note is replaced: say where this one came from.
    kept = "; ".join(
        part for part in model.source.split("; ") if not part.startswith("trained: Σy")
    )
    source = (
        f"trained: Σy from {est.n_frames} motion frames of {est.n_trials} trial(s) against "
        f"the marker joint centres (lags {min(est.lags_s):+.2f} to {max(est.lags_s):+.2f} s); "
        + kept.removeprefix("trained: ")
    )
    return NoiseModel(step_sd=model.step_sd, obs_cov=est.cov, source=source)


__all__ = [
    "MARKER_POINTS",
    "OBS_SOURCE",
    "MotionObsCov",
    "MotionResiduals",
    "estimate_motion_obs_cov",
    "trial_residuals",
    "with_motion_obs_cov",
]
