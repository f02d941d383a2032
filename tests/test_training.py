"""Model training: recovering a known noise model from synthetic data, and UI-PRMD."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jointbench import cli
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.training import noise_model as training
from jointbench.models import kinematics
from jointbench.models.skeleton import DOF_NAMES, JOINT_SLICES, N_DOF, N_OBS, Skeleton
from jointbench.types.recordings import GoldStandard, SensorStream, Trial, TrialMeta
from jointbench.types.sensors import NITE

SAMPLE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ui-prmd"
needs_sample = pytest.mark.skipif(
    not (SAMPLE / "Segmented Movements").is_dir(),
    reason=f"UI-PRMD sample not found at {SAMPLE} (expected next to the repository)",
)
QUIET = synthetic.SensorArtefacts.none()


def _symmetric_sqrt_inv(cov: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(cov)
    return (v / np.sqrt(w)) @ v.T


# --- Σy ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def static_trials():
    """The paper's protocol: two 10 s static recordings, here with a known full Σy."""
    model = synthetic.default_noise_model()
    return model, [
        synthetic.make_trial("static", seed, duration=10.0, sway=0.0, noise_model=model)
        for seed in (1, 2)
    ]


def test_obs_cov_recovers_the_generating_covariance(static_trials) -> None:
    model, trials = static_trials
    est = training.estimate_obs_cov(trials)
    n = est.n_frames - est.n_trials  # degrees of freedom of the pooled estimate
    assert est.n_trials == 2 and 400 < est.n_frames <= 600  # lost joints drop frames
    # SDs: the relative SE of a sample SD is 1/sqrt(2n) (3 % here); allow 4 SE.
    np.testing.assert_allclose(np.sqrt(np.diag(est.cov)), model.obs_sd, rtol=4 / np.sqrt(2 * n))
    # The whole matrix: whitened by the truth, a sample covariance S of n dof deviates
    # from I by E||S - I||_F^2 = p(p+1)/n (Wishart); symmetrising (with the symmetric
    # root, which commutes with the mirror) can only shrink it. Allow 1.5x.
    w = _symmetric_sqrt_inv(model.obs_cov)
    frob = np.linalg.norm(w @ est.cov @ w - np.eye(N_OBS))
    assert frob < 1.5 * np.sqrt(N_OBS * (N_OBS + 1) / n)
    # A diagonal estimate would fail that bound: the correlations are recovered.
    diag = np.diag(np.diag(est.cov))
    assert np.linalg.norm(w @ diag @ w - np.eye(N_OBS)) > 3 * np.sqrt(N_OBS * (N_OBS + 1) / n)


def test_obs_cov_is_mirror_symmetric_and_first_frames_option(static_trials) -> None:
    _, trials = static_trials
    m = training.observation_mirror()
    est = training.estimate_obs_cov(trials)
    np.testing.assert_allclose(m @ est.cov @ m.T, est.cov, atol=1e-18)
    raw = training.estimate_obs_cov(trials, symmetric=False)
    assert not np.allclose(m @ raw.cov @ m.T, raw.cov, atol=1e-9)
    head = training.estimate_obs_cov(trials, n_static=100)
    assert head.n_frames <= 200 < est.n_frames
    with pytest.raises(training.TrainingError, match="degrees of freedom"):
        training.estimate_obs_cov(trials[:1], n_static=20)
    with pytest.raises(training.TrainingError, match="n_static"):
        training.estimate_obs_cov(trials, n_static=1)


def test_observation_mirror_is_the_sagittal_mirror_of_the_kinematics() -> None:
    """FK of the mirrored posture == mirror of the FK: swaps and signs are right."""
    rng = np.random.default_rng(0)
    theta = rng.normal(0, 0.4, size=N_DOF)
    mirrored = np.empty(N_DOF)
    for i, name in enumerate(DOF_NAMES):
        joint, _, comp = name.partition(".")
        twin = {"r": "l", "l": "r"}.get(joint[0], "") + joint[1:] if joint != "trunk" else joint
        j = DOF_NAMES.index(twin + (f".{comp}" if comp else ""))
        # A mirror maps a rotation vector (x, y, z) to (-x, -y, z); 1-DOF angles stay.
        mirrored[j] = -theta[i] if comp in ("x", "y") else theta[i]
    skeleton = Skeleton.default()  # left-right symmetric
    y = kinematics.forward_kinematics(skeleton, theta[None])[0]
    y_m = kinematics.forward_kinematics(skeleton, mirrored[None])[0]
    np.testing.assert_allclose(training.observation_mirror() @ y, y_m, atol=1e-12)


# --- Σθ ------------------------------------------------------------------------------


def _walk_trial(rng, n_gold: int, gold_per_frame: int, step_sd: np.ndarray) -> Trial:
    """A random walk at the gold rate (30 x gold_per_frame Hz), sensor at 30 Hz."""
    gold_states = synthetic.random_walk(n_gold, step_sd / np.sqrt(gold_per_frame), rng)
    gold_time = np.arange(n_gold) / (30.0 * gold_per_frame)
    return synthetic.render_trial(
        gold_time[::gold_per_frame],
        gold_states[::gold_per_frame],
        rng,
        skeleton=Skeleton.default(),
        gold_time=gold_time,
        gold_states=gold_states,
        artefacts=QUIET,
        anchor=None,
    )


def test_step_sd_recovers_the_random_walk_of_full_rotations() -> None:
    truth = NoiseModel.paper().step_sd
    rng = np.random.default_rng(3)
    trials = [_walk_trial(rng, 1200, 1, truth) for _ in range(2)]
    est = training.estimate_step_sd(trials)
    assert np.all(est.n_steps == 2 * 1199)
    # RMS of n normal steps: relative SE 1/sqrt(2n); twins pooled double n. Allow 4 SE.
    assert np.all(np.abs(est.sd / truth - 1) < 4 / np.sqrt(2 * est.n_steps))


def test_step_sd_is_per_sensor_frame_when_the_gold_is_faster() -> None:
    """Gold at 90 Hz, sensor at 30 Hz: three gold steps make one filter step."""
    truth = NoiseModel.paper().step_sd
    rng = np.random.default_rng(4)
    trials = [_walk_trial(rng, 3000, 3, truth)]
    est = training.estimate_step_sd(trials)
    assert np.all(est.n_steps == 999)
    # For the knees exact in law; for the 3-DOF joints composition is not a sum, but
    # at these step sizes the difference is far below sampling error. Allow 4 SE.
    assert np.all(np.abs(est.sd / truth - 1) < 4 / np.sqrt(2 * est.n_steps))
    # Using the gold's own rate would make every SD sqrt(3) too small: it is not that.
    assert np.all(est.sd > truth / np.sqrt(3) * 1.3)


def _angles_only_trial(rng, sd_deg: dict[str, tuple[float, ...]], n_gold: int) -> Trial:
    """UI-PRMD-like: Plug-in-Gait style angles of hips and knees at 90 Hz, sensor 30 Hz."""
    gold_time = np.arange(n_gold) / 90.0
    angles = {}
    for joint, sds in sd_deg.items():
        a = np.full((n_gold, 3), np.nan)
        walk = np.cumsum(rng.normal(0, np.deg2rad(sds) / np.sqrt(3), (n_gold, len(sds))), 0)
        a[:, : len(sds)] = walk
        angles[joint] = a
    gold = GoldStandard(time=gold_time, angles=angles, convention="plug-in-gait")
    t = gold_time[::3]
    nj = len(NITE.joints)
    sensor = SensorStream(t, np.zeros((len(t), nj, 3)), np.ones((len(t), nj), bool), None, NITE)
    return Trial("angles-only", sensor, gold, TrialMeta("s", "cyclic"))


def test_step_sd_from_anatomical_angles_informs_hips_and_knees_only() -> None:
    sd_deg = {
        "r_hip": (2.0, 1.0, 1.5),
        "l_hip": (2.0, 1.0, 1.5),
        "r_knee": (3.0,),
        "l_knee": (3.0,),
    }
    rng = np.random.default_rng(5)
    trials = [_angles_only_trial(rng, sd_deg, 3000) for _ in range(2)]
    est = training.estimate_step_sd(trials)
    informed = {DOF_NAMES[i] for i in np.flatnonzero(est.informed)}
    assert informed == {f"{s}_hip.{a}" for s in "rl" for a in "xyz"} | {"r_knee", "l_knee"}
    sd = np.rad2deg(est.sd)
    tol = 4 / np.sqrt(2 * 2 * 1998)  # 4 SE, twins pooled
    for side in ("r", "l"):
        hip = JOINT_SLICES[f"{side}_hip"].start
        # flexion -> z, adduction -> x, internal rotation -> y
        np.testing.assert_allclose(sd[[hip + 2, hip, hip + 1]], [2.0, 1.0, 1.5], rtol=tol)
        assert sd[JOINT_SLICES[f"{side}_knee"].start] == pytest.approx(3.0, rel=tol)
    prior = NoiseModel.paper()
    model = training.train_noise_model([], trials, prior=prior)
    keep = ~est.informed
    np.testing.assert_array_equal(model.step_sd[keep], prior.step_sd[keep])
    np.testing.assert_array_equal(model.obs_cov, prior.obs_cov)
    assert "prior for trunk.x" in model.source


def test_symmetrisation_averages_twin_variances() -> None:
    sd_deg = {"r_hip": (4.0, 1.0, 1.0), "l_hip": (2.0, 1.0, 1.0), "r_knee": (3.0,)}
    trials = [_angles_only_trial(np.random.default_rng(6), sd_deg, 3000)]
    est = training.estimate_step_sd(trials)
    r, ell = JOINT_SLICES["r_hip"].start + 2, JOINT_SLICES["l_hip"].start + 2
    assert est.sd[r] == est.sd[ell]
    assert np.rad2deg(est.sd[r]) == pytest.approx(np.sqrt((16 + 4) / 2), rel=0.1)
    knees = [JOINT_SLICES[k].start for k in ("r_knee", "l_knee")]
    assert est.sd[knees[0]] == est.sd[knees[1]]  # one informed twin serves both
    raw = training.estimate_step_sd(trials, symmetric=False)
    assert np.rad2deg(raw.sd[r]) == pytest.approx(4.0, rel=0.1) and np.isnan(raw.sd[knees[1]])


# --- the whole model ---------------------------------------------------------------------


def test_train_noise_model_writes_the_file_the_filters_read(tmp_path: Path, static_trials) -> None:
    _, static = static_trials
    cyclic = synthetic.make_trials(["back-knee", "side-hip"], seed=2, duration=6.0)
    model = training.train_noise_model(static, cyclic)
    assert np.all(np.isfinite(model.step_sd)) and np.all(model.step_sd > 0)
    # The exercises move the right leg: the right knee's step is large, the left's not,
    # and symmetrising averages them.
    k = JOINT_SLICES["r_knee"].start
    assert model.step_sd[k] == model.step_sd[JOINT_SLICES["l_knee"].start] > np.deg2rad(0.5)
    path = tmp_path / "noise.toml"
    model.save(path)
    back = NoiseModel.load(path)
    np.testing.assert_allclose(back.step_sd, model.step_sd, rtol=1e-12)
    np.testing.assert_allclose(back.obs_cov, model.obs_cov, rtol=1e-9, atol=1e-15)
    assert back.source.startswith("trained: Σy from")
    with pytest.raises(training.TrainingError, match="no gold standard"):
        training.train_noise_model([], [Trial("x", cyclic[0].sensor, None, cyclic[0].meta)])


def test_table1_layout_and_comparison_text() -> None:
    table = training.table1(NoiseModel.paper())
    assert table["step_sd_deg"]["hip"] == pytest.approx((2.76, 3.28, 3.36))
    assert table["obs_sd_mm"]["hand"] == pytest.approx((151.5, 181.7, 14.5))  # camera axes
    assert table["step_sd_deg"]["knee"] == pytest.approx((1.31,))
    text = training.format_comparison(NoiseModel.paper())
    assert "151.50" in text and "hip" in text


# --- UI-PRMD ---------------------------------------------------------------------------


def _training_file(tmp_path: Path, root: Path) -> Path:
    """A training config: s01, static from m01 and m07, cyclic from m02 and m05."""
    path = tmp_path / "train.toml"
    path.write_text(
        f"""
[static]
source = "ui-prmd"
root = "{root}"
subjects = [1]
movements = [1, 7]

[cyclic]
source = "ui-prmd"
root = "{root}"
subjects = [1]
movements = [2, 5]

[training]
n_static = 8
prior = "paper"
"""
    )
    return path


@needs_sample
def test_trains_on_the_uiprmd_sample(tmp_path: Path, capsys) -> None:
    out = tmp_path / "uiprmd.toml"
    code = cli.main(["train", str(_training_file(tmp_path, SAMPLE)), "--out", str(out)])
    assert code == 0
    model = NoiseModel.load(out)
    paper = NoiseModel.paper()
    hips_knees = np.array(["hip" in n or "knee" in n for n in DOF_NAMES])
    np.testing.assert_array_equal(model.step_sd[~hips_knees], paper.step_sd[~hips_knees])
    step_deg = np.rad2deg(model.step_sd[hips_knees])
    assert np.all((step_deg > 0.1) & (step_deg < 10))  # degrees per 1/30 s
    obs_mm = model.obs_sd * 1000
    assert np.all((obs_mm > 0.3) & (obs_mm < 60))  # Kinect v2 at rest: mm, not m
    assert "Σy from 160 static frames of 20 trial(s)" in model.source  # 8 frames x 20
    assert "observation SD (mm)" in capsys.readouterr().out


@needs_sample
def test_cli_reports_bad_input_without_a_traceback(tmp_path: Path, capsys) -> None:
    config = _training_file(tmp_path, tmp_path / "none")
    code = cli.main(["train", str(config), "--out", str(tmp_path / "x.toml")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("jointbench: error:") and "no such folder" in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "x.toml").exists()
