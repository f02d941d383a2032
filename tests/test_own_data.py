"""A new lab's own recordings (issue 14): alignment it can steer, and bad input that says so.

Every trial here is synthetic, written to disk with the documented writers and read back,
so each test knows the true lag, the true units and the true sides.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jointbench import cli
from jointbench.evaluation.data import sanity, synthetic
from jointbench.evaluation.data.readers.nite_csv import (
    read_gold_csv,
    read_nite_csv,
    write_gold_csv,
    write_nite_csv,
)
from jointbench.evaluation.scoring import alignment, metrics
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES
from jointbench.types.recordings import GoldStandard, RecordingError, Trial
from jointbench.types.sensors import NITE

TRUE_LAG = 2.5  # s: outside run's default window of +-1.5 s, as the lab had


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_clean_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jointbench: error: "), err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


def angles_only(gold: GoldStandard) -> GoldStandard:
    """A lab's gold standard: anatomical angles, no rotations; elbows as flexion only."""
    angles = {j: metrics.joint_angles(j, r) for j, r in gold.rotations.items() if j in
              metrics.SCORABLE_JOINTS}  # fmt: skip
    for joint, sign in (("r_elbow", 1.0), ("l_elbow", -1.0)):
        r = gold.rotations[joint]
        a = np.full((len(r), 3), np.nan)
        a[:, 0] = sign * rotations.log(r)[:, 1]  # 1-DOF about +y (right), -y (left)
        angles[joint] = a
    return replace(gold, rotations={}, angles=angles)


def sync_motion(t: np.ndarray) -> np.ndarray:
    """States (T, 19): T-posture, a right-elbow sync gesture (two flexions, 1-3 s), then
    steps (hip and knee flexion, 3.5 s on), as a lab's protocol would record."""
    states = np.zeros((len(t), 19))
    gesture = (t > 1.0) & (t < 3.0)
    states[gesture, JOINT_SLICES["r_elbow"].start] = 1.3 * np.sin(np.pi * (t[gesture] - 1.0)) ** 2
    moving = t > 3.5
    phase = 2 * np.pi * 0.45 * (t[moving] - 3.5)
    lift = 0.5 * (1 - np.cos(phase)) * (1 + 0.3 * np.sin(0.37 * phase))
    states[moving, JOINT_SLICES["r_hip"].start + 2] = 0.8 * lift  # flexion about +z
    states[moving, JOINT_SLICES["r_knee"].start] = 1.1 * lift
    return states


@pytest.fixture(scope="module")
def lab_trial() -> Trial:
    rng = np.random.default_rng(14)
    time = np.arange(0, 10.0, 1 / 30)
    gold_time = np.arange(0, 10.0, 1 / 100)
    return synthetic.render_trial(
        time, sync_motion(time), rng, skeleton=synthetic.random_skeleton(rng),
        gold_time=gold_time, gold_states=sync_motion(gold_time), gold_lag=TRUE_LAG,
        artefact_start=1.0, trunk_position=(0.05, 0.1, 2.5), exercise="step",
    )  # fmt: skip


@pytest.fixture()
def lab_files(tmp_path, lab_trial) -> tuple[Path, Path]:
    sensor, gold = tmp_path / "s.csv", tmp_path / "g.csv"
    write_nite_csv(sensor, lab_trial.sensor)
    write_gold_csv(gold, angles_only(lab_trial.gold))
    return sensor, gold


def _lag_line(out: str) -> str:
    return next(line for line in out.splitlines() if line.startswith("lag "))


def _lag_of(out: str) -> float:
    return float(_lag_line(out).split()[1])


# --- alignment in run ---------------------------------------------------------------


def test_run_warns_when_the_true_lag_is_outside_the_default_window(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    code, out, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path)
    )
    assert code == 0, err
    assert abs(_lag_of(out) - TRUE_LAG) > 0.5  # the lag it found is wrong...
    assert "jointbench: warning:" in err  # ...and it says so
    assert "correlation" in _lag_line(out)


def test_run_finds_the_lag_in_a_wider_window(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    code, out, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path),
        "--max-lag", "3",
    )  # fmt: skip
    assert code == 0, err
    assert abs(_lag_of(out) - TRUE_LAG) < 0.02
    assert "warning" not in err


def test_run_with_an_elbow_as_sync_reference(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    code, out, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path),
        "--max-lag", "3", "--lag-angle", "r_elbow.flexion",
    )  # fmt: skip
    assert code == 0, err
    assert "on r_elbow.flexion" in out
    assert abs(_lag_of(out) - TRUE_LAG) < 0.05


def test_run_with_a_fixed_lag(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    code, out, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path),
        "--lag", "2.5",
    )  # fmt: skip
    assert code == 0, err
    assert _lag_line(out).startswith("lag +2.500 s (fixed")
    corr = float(_lag_line(out).split("correlation ")[1].rstrip(")"))
    assert corr > 0.9


@pytest.mark.parametrize(
    "flags, fragment",
    [
        (["--lag", "soon"], "--lag"),
        (["--max-lag", "0"], "--max-lag"),
        (["--lag-angle", "r_shoulder.flexion"], "cannot be computed from positions"),
        (["--min-correlation", "2"], "--min-correlation"),
        (["--lag-reference", "estimate", "--lag-angle", "r_elbow.rotation"], "flexion only"),
    ],
)
def test_run_bad_alignment_flags_exit_2(capsys, lab_files, tmp_path, flags, fragment):
    sensor, gold = lab_files
    code, _, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path),
        *flags,
    )  # fmt: skip
    assert_clean_error(code, err, fragment)


def test_lag_warnings_at_the_edge_and_below_the_threshold():
    t = np.arange(0, 6, 1 / 30)
    gold_t = np.arange(-3, 10, 1 / 100)
    signal = np.sin(2.1 * t) + 0.3 * np.sin(5.3 * t)
    gold = np.sin(2.1 * (gold_t - 1.2)) + 0.3 * np.sin(5.3 * (gold_t - 1.2))
    settings = alignment.AlignmentSettings(lag="xcorr", max_lag_s=0.5)
    est = alignment.estimate_lag(t, signal, gold_t, gold, max_lag_s=0.5)
    assert est.at_edge
    assert any("edge" in w for w in alignment.lag_warnings(est, settings))
    est = alignment.estimate_lag(t, signal, gold_t, gold, max_lag_s=2.0)
    assert not est.at_edge and abs(est.lag_s - 1.2) < 0.01
    assert alignment.lag_warnings(est, replace(settings, max_lag_s=2.0)) == []
    low = alignment.LagEstimate(0.1, 0.3, 100)
    assert any("0.30 < 0.8" in w for w in alignment.lag_warnings(low, settings))


def test_lag_file_is_read_and_checked(tmp_path):
    path = tmp_path / "lags.csv"
    path.write_text("# lags\ntrial,lag_s\na,0.25\nb,-1.5\n")
    lags = alignment.read_lag_file(path)
    assert lags == (("a", 0.25), ("b", -1.5))
    settings = alignment.AlignmentSettings(lag="file", lags=lags)
    assert alignment.settings_for_trial(settings, "b").lag_s == -1.5
    with pytest.raises(ValueError, match="no lag for trial 'c'"):
        alignment.settings_for_trial(settings, "c")
    path.write_text("trial,lag_s\na,soon\n")
    with pytest.raises(ValueError, match="line 2"):
        alignment.read_lag_file(path)


# --- alignment in a study -------------------------------------------------------------


def _study(tmp_path: Path, sensor: Path, gold: Path, alignment_toml: str) -> Path:
    config = tmp_path / "lab.toml"
    config.write_text(
        f"""
[study]
name = "lab"
[data]
source = "csv"
[[data.trials]]
sensor = "{sensor}"
gold = "{gold}"
id = "t1"
exercise = "step"
[[estimators]]
name = "geometric"
[comparisons]
baselines = ["geometric"]
[alignment]
{alignment_toml}
[executor]
name = "serial"
[output]
figures = false
"""
    )
    return config


def _trials_row(out: Path) -> dict[str, str]:
    with (out / "trials.csv").open() as f:
        return next(csv.DictReader(row for row in f if not row.startswith("#")))


@pytest.mark.parametrize(
    "alignment_toml, lag, warned",
    [
        ('lag = "xcorr"\nangle = "hip.flexion"\nmax_lag_s = 1.0', None, True),
        # Kinect-like hand noise makes the elbow angle from positions noisy (r ~ 0.57 here):
        # the lag is still right; the threshold is lowered to say so.
        ('lag = "xcorr"\nangle = "r_elbow.flexion"\nmax_lag_s = 3.0', TRUE_LAG, True),
        (
            'lag = "xcorr"\nangle = "r_elbow.flexion"\nmax_lag_s = 3.0\nmin_correlation = 0.5',
            TRUE_LAG,
            False,
        ),
        ('lag = "fixed"\nlag_s = 2.5', TRUE_LAG, False),
        ('lag = "file"\nlag_file = "LAGS"', TRUE_LAG, False),
    ],
)
def test_study_alignment_is_steerable_and_listed(
    capsys, lab_files, tmp_path, alignment_toml, lag, warned
):
    sensor, gold = lab_files
    lags = tmp_path / "lags.csv"
    lags.write_text("trial,lag_s\nt1,2.5\n")
    config = _study(tmp_path, sensor, gold, alignment_toml.replace("LAGS", str(lags)))
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "study", str(config), "--out", str(out), "--quiet")
    assert code == 0, err
    assert ("doubtful lag (t1)" in err) == warned, err
    row = _trials_row(out)
    assert row["status"] == "ok"
    if lag is not None:
        assert abs(float(row["lag_s"]) - lag) < 0.05
        assert float(row["lag_corr"]) > 0.5
    assert bool(row["warnings"]) == warned, row["warnings"]


def test_study_lag_file_without_the_trial_fails_the_unit(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    lags = tmp_path / "lags.csv"
    lags.write_text("trial,lag_s\nother,2.5\n")
    config = _study(tmp_path, sensor, gold, f'lag = "file"\nlag_file = "{lags}"')
    code, _, err = run_cli(capsys, "study", str(config), "--out", str(tmp_path / "o"), "--quiet")
    assert code == 1
    assert "no lag for trial 't1'" in _trials_row(tmp_path / "o")["error"]


# --- bad input: one line, exit 2 --------------------------------------------------------


def test_milliseconds_as_seconds_exit_2(capsys, lab_trial, tmp_path):
    path = tmp_path / "ms.csv"
    write_nite_csv(path, replace(lab_trial.sensor, time=lab_trial.sensor.time * 1000.0))
    code, _, err = run_cli(capsys, "run", "geometric", str(path), "--out", str(tmp_path))
    assert_clean_error(code, err, "frame rate", "milliseconds")


def test_gold_in_milliseconds_exit_2(capsys, lab_trial, lab_files, tmp_path):
    sensor, _ = lab_files
    gold = tmp_path / "g_ms.csv"
    g = angles_only(lab_trial.gold)
    write_gold_csv(gold, replace(g, time=g.time * 1000.0))
    code, _, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(gold), "--out", str(tmp_path)
    )
    assert_clean_error(code, err, "g_ms.csv", "milliseconds")


def test_metres_declared_as_mm_exit_2_with_a_units_hint(capsys, lab_trial, tmp_path):
    path = tmp_path / "m.csv"
    write_nite_csv(path, replace(lab_trial.sensor, positions=lab_trial.sensor.positions / 1000.0))
    code, _, err = run_cli(capsys, "run", "geometric", str(path), "--out", str(tmp_path))
    assert_clean_error(code, err, "segment lengths", "1000 times too small")


def _mirrored(stream):
    """Negate x (a left-handed frame), keep the labels; orientations dropped."""
    pos = stream.positions.copy()
    pos[..., 0] *= -1
    return replace(stream, positions=pos, orientations=None)


def _swapped(stream):
    """LEFT_ and RIGHT_ columns exchanged."""
    names = list(NITE.joints)
    order = [
        names.index(n.replace("LEFT_", "@").replace("RIGHT_", "LEFT_").replace("@", "RIGHT_"))
        for n in names
    ]
    return replace(
        stream,
        positions=stream.positions[:, order],
        tracked=stream.tracked[:, order],
        orientations=None,
    )


@pytest.mark.parametrize("transform", [_mirrored, _swapped], ids=["mirrored", "lr-swapped"])
def test_mirrored_or_swapped_stream_exit_2(capsys, lab_trial, tmp_path, transform):
    path = tmp_path / "x.csv"
    write_nite_csv(path, transform(lab_trial.sensor))
    code, _, err = run_cli(capsys, "run", "geometric", str(path), "--out", str(tmp_path))
    assert_clean_error(code, err, "mirrored", "LEFT/RIGHT")


def test_mirrored_and_swapped_is_a_proper_stream(lab_trial, tmp_path):
    # Negating x and swapping the sides (the documented un-mirroring) is a real body again.
    path = tmp_path / "ok.csv"
    write_nite_csv(path, _swapped(_mirrored(lab_trial.sensor)))
    read_nite_csv(path)


def test_passthrough_without_orientations_exit_2(capsys, lab_trial, tmp_path):
    path = tmp_path / "p.csv"
    write_nite_csv(path, replace(lab_trial.sensor, orientations=None))
    code, _, err = run_cli(capsys, "run", "passthrough", str(path), "--out", str(tmp_path))
    assert_clean_error(code, err, "passthrough", "needs the sensor's joint orientations")


def test_passthrough_without_orientations_fails_its_study_unit(capsys, lab_trial, tmp_path):
    sensor, gold = tmp_path / "p.csv", tmp_path / "g.csv"
    write_nite_csv(sensor, replace(lab_trial.sensor, orientations=None))
    write_gold_csv(gold, angles_only(lab_trial.gold))
    config = _study(tmp_path, sensor, gold, 'lag = "fixed"\nlag_s = 2.5')
    text = config.read_text().replace('name = "geometric"\n[comp', 'name = "passthrough"\n[comp')
    config.write_text(text.replace('baselines = ["geometric"]', 'baselines = ["passthrough"]'))
    code, _, _ = run_cli(capsys, "study", str(config), "--out", str(tmp_path / "o"), "--quiet")
    assert code == 1
    assert "needs the sensor's joint orientations" in _trials_row(tmp_path / "o")["error"]


def test_header_less_gold_file_exit_2_naming_line_1(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    lines = [line for line in gold.read_text().splitlines() if not line.startswith("#")]
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(lines[1:]) + "\n")  # the header dropped
    code, _, err = run_cli(
        capsys, "run", "geometric", str(sensor), "--gold", str(bare), "--out", str(tmp_path)
    )
    assert_clean_error(code, err, "bare.csv, line 1", "header")


def test_sanity_checks_pass_the_shipped_synthetic_trials():
    # The checks must not reject what jointbench itself generates (5 exercises, 2 seeds).
    for seed in (0, 1):
        for trial in synthetic.make_trials(seed=seed, duration=2.0):
            sanity.check_stream(trial.sensor, trial.id)


def test_frame_rate_check_guesses_frame_numbers():
    with pytest.raises(RecordingError, match="frame numbers"):
        sanity.check_frame_rate(np.arange(10.0), "f.csv")
    sanity.check_frame_rate(np.arange(10) / 30.0, "f.csv")  # 30 Hz passes


def test_read_gold_csv_still_reads_a_proper_file(lab_trial, tmp_path):
    path = tmp_path / "g.csv"
    write_gold_csv(path, angles_only(lab_trial.gold))
    gold = read_gold_csv(path)
    assert "r_elbow" in gold.angles and np.isfinite(gold.angles["r_elbow"][:, 0]).all()


# --- docs/own-data.md runs as written ---------------------------------------------------

DOC = Path(__file__).resolve().parents[1] / "docs" / "own-data.md"


def test_own_data_doc_example_runs_as_written(capsys, tmp_path, monkeypatch):
    import re

    text = DOC.read_text()
    (make_lab,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    study_toml, train_toml = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    monkeypatch.chdir(tmp_path)
    exec(compile(make_lab, str(DOC), "exec"), {})  # noqa: S102 - our own docs
    Path("my-lab.toml").write_text(study_toml)
    Path("train.toml").write_text(train_toml)
    code, _, err = run_cli(capsys, "study", "my-lab.toml", "--out", "results/my-lab", "--quiet")
    assert code == 0, err
    with open("results/my-lab/trials.csv") as f:
        rows = list(csv.DictReader(r for r in f if not r.startswith("#")))
    assert {r["trial"] for r in rows} == {"s1-step", "s1-back-knee"}
    for r in rows:  # the doc's claim: the true 0.8 s lag is found, with no warning
        assert abs(float(r["lag_s"]) - 0.8) < 0.03 and r["warnings"] == "", r
    code, _, err = run_cli(capsys, "train", "train.toml", "--out", "noise-my-lab.toml")
    assert code == 0, err
    assert Path("noise-my-lab.toml").is_file()


# --- the "new lab" test: every supported format, through a study -------------------------


def _direct_errors(stream, gold) -> dict[str, np.ndarray]:
    """The in-memory pipeline a study unit runs: calibrate, observe, estimate, score."""
    from jointbench.estimators import base, registry
    from jointbench.estimators.noise import NoiseModel
    from jointbench.evaluation.scoring.score import score_trajectory
    from jointbench.models.calibration import calibrate_stream, to_observations

    calibration = calibrate_stream(stream)
    observations = to_observations(stream, calibration)
    estimator = registry.build("geometric", {})
    traj = base.run(estimator, observations, calibration, NoiseModel.paper(),
                    np.random.default_rng(0))  # fmt: skip
    scored = score_trajectory(
        traj, observations, gold, alignment.AlignmentSettings(), metrics.DEFAULT_JOINTS
    )
    return {j: s.error for j, s in scored.scores.items()}


def test_new_lab_every_format_through_a_study(capsys, tmp_path):
    from jointbench.evaluation.data.joint_centres import angles_from_joint_centres
    from jointbench.evaluation.data.readers.opensim import POSE2SIM_NAMES
    from jointbench.evaluation.studies.units import load_unit
    from jointbench.testing import lab_formats as lf

    artefacts = synthetic.SensorArtefacts(lost_rate_per_min=0.0)  # Kinect v1: every bone
    trial = synthetic.make_trial("step", 21, duration=4.0, artefacts=artefacts)
    d = tmp_path
    write_nite_csv(d / "nite.csv", trial.sensor)
    streams = {
        "nite": (d / "nite.csv", trial.sensor),
        "kinect-v1": (d / "v1.csv", lf.write_kinect_v1_csv(d / "v1.csv", trial.sensor)),
        "kinect-v2": (d / "v2.csv", lf.write_kinect_v2_csv(d / "v2.csv", trial.sensor)),
        # The device clock starts at 0 here, so that the gold (same clock) lines up as NITE's.
        "azure": (d / "azure.json", lf.write_azure_json(d / "azure.json", trial.sensor, 0)),
        "mediapipe": (d / "mp.csv", lf.write_mediapipe_csv(d / "mp.csv", trial.sensor)),
    }
    angles = lf.gold_angles(trial.gold)
    # What a .mot holds: a knee has flexion only.
    mot_angles = {j: a.copy() for j, a in angles.items()}
    for j in ("r_knee", "l_knee"):
        mot_angles[j][:, 1:] = np.nan
    centres = lf.joint_centres_of(trial)
    write_gold_csv(d / "gold.csv", trial.gold)
    lf.write_mot(d / "gold.mot", trial.gold, angles)
    lf.write_trc(
        d / "gold.trc", trial.gold.time, {POSE2SIM_NAMES[k]: v for k, v in centres.items()}
    )
    pig = replace(trial.gold, rotations={}, angles=angles, convention="plug-in-gait")
    lf.write_c3d(d / "gold.c3d", pig)
    golds = {
        "csv": (d / "gold.csv", trial.gold),
        "mot": (d / "gold.mot", replace(trial.gold, rotations={}, angles=mot_angles)),
        "trc": (d / "gold.trc", angles_from_joint_centres(trial.gold.time, centres).gold),
        "c3d": (d / "gold.c3d", pig),
    }
    pairs = [(s, "csv") for s in streams] + [("nite", g) for g in golds if g != "csv"]
    trials_toml = "".join(
        f'[[data.trials]]\nid = "{s}-{g}"\nsensor = "{streams[s][0]}"\ngold = "{golds[g][0]}"\n'
        for s, g in pairs
    )
    config = d / "lab.toml"
    config.write_text(
        'estimators = ["geometric"]\n[study]\nname = "new-lab"\n[data]\nsource = "csv"\n'
        + trials_toml
        + '[comparisons]\nbaselines = ["geometric"]\n[executor]\nname = "serial"\n'
        "[output]\nfigures = false\n"
    )
    code, _, err = run_cli(capsys, "study", str(config), "--out", str(d / "out"), "--quiet")
    assert code == 0, err
    # The Method section describes the conventions the files declared, and only those:
    # the C3D's Plug-in-Gait and the other files' jointbench.
    report_md = (d / "out" / "report.md").read_text()
    method = report_md.split("## Method")[1].split("## Provenance")[0]
    assert "the lab's own gold files" in method
    assert "`jointbench` (declared by the data)" in method
    assert "`plug-in-gait` (declared by the data)" in method
    with (d / "out" / "trials.csv").open() as f:
        declared = {r["trial"]: r["gold_convention"] for r in csv.DictReader(f)}
    assert {t for t, c in declared.items() if c == "plug-in-gait"} == {"nite-c3d"}
    # Unscored joints' estimates are in frames.csv too, as estimate-only rows.
    with (d / "out" / "frames.csv").open() as f:
        unscored = {r["joint"] for r in csv.DictReader(f) if r["scored"] == "false"}
    assert unscored == {"shoulder", "elbow"}
    units = {u.meta["trial"]: u for u in map(load_unit, (d / "out" / "units").glob("*.npz"))}
    assert set(units) == {f"{s}-{g}" for s, g in pairs}
    reference = _direct_errors(trial.sensor, trial.gold)  # the in-memory trial
    for s, g in pairs:
        unit = units[f"{s}-{g}"]
        assert unit.ok, unit.meta.get("error")
        expected = _direct_errors(streams[s][1], golds[g][1])
        assert set(unit.scores) == set(expected)
        for joint, error in expected.items():
            # C3D stores float32 (1e-5 deg); the CSV files 10 significant digits.
            atol = 1e-6 if g == "c3d" else 1e-7
            np.testing.assert_allclose(
                unit.scores[joint].error, error, atol=atol, equal_nan=True, err_msg=f"{s}-{g}"
            )
            if s in ("kinect-v1", "kinect-v2", "azure") and g == "csv":
                # Same model points and orientations as NITE's: the in-memory trial's numbers.
                np.testing.assert_allclose(error, reference[joint], atol=1e-6, equal_nan=True)


# --- elbows are scored too ------------------------------------------------------------


@pytest.mark.parametrize("joint", ["r_elbow", "l_elbow"])
def test_elbow_angles_are_the_state_flexion(joint):
    states = np.zeros((4, 19))
    states[:, JOINT_SLICES[joint].start] = [0.0, 0.3, 1.9, -0.2]  # rad, hand forward +
    rot = metrics.estimated_rotations(states, joint)
    angles = metrics.joint_angles(joint, rot)
    np.testing.assert_allclose(angles[:, 0], states[:, JOINT_SLICES[joint].start], atol=1e-12)
    np.testing.assert_allclose(angles[:, 1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(metrics.rotations_from_angles(joint, angles), rot, atol=1e-12)
    err = metrics.error_components(joint, rot[1:], rot[:-1])  # estimate minus previous
    np.testing.assert_allclose(err[:, 0], np.diff(states[:, JOINT_SLICES[joint].start]))


def test_study_scores_elbows_against_gold_angles(capsys, lab_files, tmp_path):
    sensor, gold = lab_files
    config = _study(tmp_path, sensor, gold, 'lag = "fixed"\nlag_s = 2.5')
    config.write_text(
        config.read_text().replace("[alignment]", '[scoring]\njoints = ["r_elbow", "r_knee"]\n'
                                   "[alignment]")
    )  # fmt: skip
    code, _, err = run_cli(capsys, "study", str(config), "--out", str(tmp_path / "o"), "--quiet")
    assert code == 0, err
    with (tmp_path / "o" / "summary.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["joint"] == "elbow" and r["side"] == "right"]
    flexion = next(r for r in rows if r["component"] == "flexion" and r["exercise"] == "step")
    # The same number as the in-memory pipeline on the files read back.
    from jointbench.estimators import base, registry
    from jointbench.estimators.noise import NoiseModel
    from jointbench.evaluation.scoring.score import score_trajectory
    from jointbench.models.calibration import calibrate_stream, to_observations

    stream, gold_std = read_nite_csv(sensor), read_gold_csv(gold)
    calibration = calibrate_stream(stream)
    obs = to_observations(stream, calibration)
    traj = base.run(registry.build("geometric", {}), obs, calibration, NoiseModel.paper(),
                    np.random.default_rng(0))  # fmt: skip
    settings = alignment.AlignmentSettings(lag="fixed", lag_s=2.5)
    scored = score_trajectory(traj, obs, gold_std, settings, ("r_elbow", "r_knee"))
    error = np.rad2deg(scored.scores["r_elbow"].error[:, 0])
    assert float(flexion["mean"]) == pytest.approx(np.nanmean(np.abs(error)), abs=1e-3)
    assert int(flexion["n"]) == int(np.isfinite(error).sum()) > 0
