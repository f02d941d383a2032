"""Issue 17, property-based: the numeric spaces where silent nonsense hides.

- **Noise-model file**: step SDs and observation SDs drawn around the edges (0, negative,
  tiny, huge, infinite, NaN) and correlations at exactly +-1. Every file is either
  rejected with a :class:`NoiseModelError` naming the file, or gives a model whose step
  SDs are positive and finite and whose Σy is finite and positive definite; nothing else.
- **Calibration** against the recordings it meets: any ``n_static`` either calibrates on
  exactly that many frames or is a :class:`CalibrationError`, never a clamp.
- **Scoring** against the trials it meets: any lag window and offset policy either scores
  every sensor frame, with a lag inside the window, or is a :class:`ScoringError`.
"""

from __future__ import annotations

import functools

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jointbench.estimators.noise import NoiseModel, NoiseModelError
from jointbench.models.calibration import CalibrationError, calibrate_stream, to_observations
from jointbench.models.skeleton import N_DOF, N_OBS

EDGE = [0.0, -0.0, -1.0, -1e-300, 1e-300, 1e-12, 1e6, 1e150, 1e300, np.inf, -np.inf, np.nan]
#: SDs mostly ordinary, sometimes at an edge.
SD = st.one_of(st.floats(0.1, 50.0), st.sampled_from(EDGE))
FEW = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _paper_doc() -> dict:
    paper = NoiseModel.paper()
    return {
        "noise": {
            "step_sd_deg": [float(v) for v in np.rad2deg(paper.step_sd)],
            "obs_sd_mm": [float(v) for v in paper.obs_sd * 1000.0],
        }
    }


def _check_noise(doc: dict) -> NoiseModel | None:
    """The property: a clean rejection naming the file, or a usable model."""
    try:
        model = NoiseModel.from_mapping(doc, where="edge.toml")
    except NoiseModelError as e:
        assert str(e).startswith("edge.toml: "), e
        return None
    assert np.all(np.isfinite(model.step_sd)) and np.all(model.step_sd > 0)
    assert np.all(np.isfinite(model.obs_cov))
    assert np.linalg.eigvalsh(model.obs_cov)[0] > 0
    return model


@FEW
@given(
    data=st.data(),
    which=st.sampled_from(["step_sd_deg", "obs_sd_mm"]),
    n_edges=st.integers(1, 4),
)
def test_noise_sds_at_the_edges_are_rejected_or_usable(data, which, n_edges):
    doc = _paper_doc()
    values = doc["noise"][which]
    for _ in range(n_edges):
        i = data.draw(st.integers(0, len(values) - 1))
        values[i] = data.draw(SD)
    model = _check_noise(doc)
    arr = np.asarray(values, float)
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        assert model is None, f"accepted {which} = {arr}"


@FEW
@given(
    i=st.integers(0, N_OBS - 1),
    j=st.integers(0, N_OBS - 1),
    r=st.sampled_from([1.0, -1.0, 1.0 - 1e-15, -1.0 + 1e-15, 1.0 + 1e-6, 2.0, np.nan]),
)
def test_noise_correlations_at_plus_minus_one_are_rejected(i, j, r):
    if i == j:
        j = (i + 1) % N_OBS
    corr = np.eye(N_OBS)
    corr[i, j] = corr[j, i] = r
    doc = _paper_doc()
    doc["noise"]["obs_corr"] = corr.tolist()
    assert _check_noise(doc) is None, f"accepted obs_corr[{i}, {j}] = {r!r}"


@FEW
@given(seed=st.integers(0, 2**32 - 1), rank=st.integers(1, N_OBS))
def test_noise_correlations_of_any_rank_are_accepted_only_when_full(seed, rank):
    rng = np.random.default_rng(seed)
    factor = rng.normal(size=(N_OBS, rank))
    cov = factor @ factor.T + (1e-3 * np.eye(N_OBS) if rank == N_OBS else 0.0)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    doc = _paper_doc()
    doc["noise"]["obs_corr"] = corr.tolist()
    model = _check_noise(doc)
    if rank < N_OBS:  # rank-deficient: singular, whatever the rounding
        assert model is None
    else:
        assert model is not None


@FEW
@given(step=st.lists(SD, min_size=N_DOF, max_size=N_DOF))
def test_noise_files_round_trip_through_toml_or_are_rejected(tmp_path_factory, step):
    doc = _paper_doc()
    doc["noise"]["step_sd_deg"] = step
    model = _check_noise(doc)
    if model is not None:
        path = tmp_path_factory.mktemp("noise") / "n.toml"
        model.save(path)
        again = NoiseModel.load(path)
        np.testing.assert_allclose(again.step_sd, model.step_sd, rtol=1e-12)


# --- calibration and scoring against the trials they meet --------------------------------


@functools.lru_cache(maxsize=1)
def _trial():
    from jointbench.evaluation.data import synthetic

    return synthetic.make_trials(["back-knee"], seed=3, duration=1.5)[0]


@settings(max_examples=25, deadline=None)
@given(n_static=st.integers(-3, 200))
def test_calibration_uses_exactly_n_static_frames_or_refuses(n_static):
    trial = _trial()
    n_frames = len(trial.sensor.time)
    try:
        calibration = calibrate_stream(trial.sensor, n_static=n_static)
    except CalibrationError as e:
        assert n_static < 1 or n_static > n_frames, e
        assert "n_static" in str(e)
        return
    assert 1 <= n_static <= n_frames
    assert calibration.n_static == n_static  # never clamped


@functools.lru_cache(maxsize=1)
def _scored_inputs():
    from jointbench.estimators import base, registry

    trial = _trial()
    calibration = calibrate_stream(trial.sensor)
    observations = to_observations(trial.sensor, calibration)
    trajectory = base.run(
        registry.build("passthrough", {}),
        observations,
        calibration,
        NoiseModel.paper(),
        np.random.default_rng(0),
    )
    return trial, observations, trajectory


SCORING = st.builds(
    dict,
    lag=st.sampled_from(["none", "xcorr"]),
    max_lag_s=st.one_of(st.floats(0.0, 5.0), st.sampled_from([0.0, 1e-9, 100.0])),
    offset=st.sampled_from(["none", "first-frames", "scored-mean-shape-only"]),
    offset_frames=st.integers(1, 80),
    min_overlap=st.floats(0.05, 1.0),
)


@settings(max_examples=30, deadline=None)
@given(values=SCORING)
def test_scoring_scores_every_frame_within_the_lag_window_or_refuses(values):
    from jointbench.evaluation.scoring import metrics
    from jointbench.evaluation.scoring.alignment import AlignmentSettings
    from jointbench.evaluation.scoring.score import ScoringError, score_trajectory

    trial, observations, trajectory = _scored_inputs()
    settings_ = AlignmentSettings(angle="knee.flexion", **values)
    try:
        scored = score_trajectory(
            trajectory, observations, trial.gold, settings_, metrics.DEFAULT_JOINTS, "right"
        )
    except ScoringError as e:
        assert str(e)
        return
    n = len(observations.time)
    assert len(scored.time) == n
    assert abs(scored.lag.lag_s) <= values["max_lag_s"] + 1e-9
    for joint, score in scored.scores.items():
        assert score.error.shape[0] == n, joint
        assert not np.any(np.isinf(score.error)), joint


def test_first_frames_offset_longer_than_the_trial_is_not_silently_the_trial_mean():
    from jointbench.evaluation.scoring import metrics
    from jointbench.evaluation.scoring.alignment import AlignmentSettings
    from jointbench.evaluation.scoring.score import ScoringError, score_trajectory

    trial, observations, trajectory = _scored_inputs()
    n = len(observations.time)
    args = (trajectory, observations, trial.gold)
    mean = score_trajectory(
        *args, AlignmentSettings(offset="scored-mean-shape-only"), metrics.DEFAULT_JOINTS, "right"
    )
    try:
        long = score_trajectory(
            *args,
            AlignmentSettings(offset="first-frames", offset_frames=10 * n),
            metrics.DEFAULT_JOINTS,
            "right",
        )
    except ScoringError:
        return  # refused: what a fix would do
    same = all(np.allclose(mean.offsets[j], long.offsets[j], equal_nan=True) for j in mean.offsets)
    assert not same, "offset_frames beyond the trial was silently the trial mean"
