"""The command line: help a newcomer can follow, and bad input ending in exit code 2."""

from __future__ import annotations

import subprocess
import sys
import types
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jointbench import cli
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.readers.nite_csv import write_gold_csv, write_nite_csv
from jointbench.evaluation.reporting import export

pytestmark = pytest.mark.usefixtures("standin_estimators")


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


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--help"], "jointbench study paper-synthetic"),
        (["study", "--help"], "--resume"),
        (["run", "--help"], "synthetic:back-knee"),
        (["report", "--help"], "Nothing is re-run"),
        (["train", "--help"], "[static]"),
    ],
)
def test_help(capsys, argv, fragment):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 0
    assert fragment in capsys.readouterr().out


def test_no_command_prints_help_and_exits_2(capsys):
    code, _, err = run_cli(capsys)
    assert code == 2 and "study" in err and "report" in err


def test_study_bad_config_exits_2_naming_the_key(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[data]\nsource = "synthetic"\nexercise = ["step"]\n')
    code, _, err = run_cli(capsys, "study", str(path))
    assert_clean_error(code, err, str(path), "data.exercise")


def test_study_missing_config_exits_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "study", str(tmp_path / "nope.toml"))
    assert_clean_error(code, err, "nope.toml", "no such study config")


def test_study_bad_override_exits_2(capsys):
    code, _, err = run_cli(capsys, "study", "paper-synthetic", "--set", "executor.workers=zero")
    assert_clean_error(code, err, "executor.workers must be an integer", "set on the command line")
    code, _, err = run_cli(capsys, "study", "paper-synthetic", "--executor", "cloud")
    assert_clean_error(code, err, "--executor 'cloud'")


def test_study_missing_data_root_exits_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "study", "ui-prmd", "--set", f"data.root={tmp_path / 'nowhere'}")
    assert_clean_error(code, err, "data.root: no such folder")


def test_study_with_failed_units_exits_1_with_a_summary(capsys, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        """
[study]
name = "broken"
[data]
source = "synthetic"
exercises = ["tandem"]
duration_s = 1.5
[[estimators]]
name = "test-still"
[[estimators]]
name = "test-broken"
[comparisons]
baselines = ["test-still"]
[executor]
name = "serial"
[output]
figures = false
"""
    )
    code, _, err = run_cli(capsys, "study", str(path), "--out", str(tmp_path / "out"), "--quiet")
    assert code == 1
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("study broken: 2 units, 1 failed")
    assert "deliberately broken" in (tmp_path / "out" / "report.md").read_text()


def test_run_writes_angles_csv_and_mot(capsys, tmp_path):
    code, out, err = run_cli(
        capsys, "run", "passthrough", "synthetic:step", "--duration", "2", "--out", str(tmp_path)
    )
    assert code == 0, err
    csv_path = next(tmp_path.glob("*.angles.csv"))
    mot_path = next(tmp_path.glob("*.mot"))
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "valid", "partial"]
    assert "r_knee_flexion_deg" in header and "r_hip.x_rad" in header
    names, data = export.read_mot(mot_path)
    assert names[0] == "time" and "knee_angle_r" in names and len(data) == 60
    assert "mean absolute error" in out and "r_knee" in out


@pytest.mark.parametrize(
    "argv, fragments",
    [
        (["run", "kalman", "synthetic:step"], ["unknown estimator 'kalman'"]),
        (["run", "pf", "synthetic:step", "--set", "particles=0"], ["particles"]),
        (["run", "pf", "synthetic:jump"], ["unknown synthetic exercise"]),
        (["run", "passthrough", "/no/such/recording.csv"], ["/no/such/recording.csv"]),
        (["report", "/no/such/study"], ["no such folder"]),
        (["train", "/no/such/train.toml", "--out", "n.toml"], ["no such study config"]),
    ],
)
def test_bad_input_exits_2(capsys, argv, fragments):
    code, _, err = run_cli(capsys, *argv)
    assert_clean_error(code, err, *fragments)


def _stream(exercise: str = "step"):
    return synthetic.make_trials([exercise], seed=1, duration=2.0)[0]


def test_run_on_a_recording_that_cannot_calibrate_exits_2(capsys, tmp_path):
    trial = _stream()
    tracked = trial.sensor.tracked.copy()
    positions = trial.sensor.positions.copy()
    hip = trial.sensor.layout.index("RIGHT_HIP")
    tracked[:, hip] = False
    positions[:, hip] = np.nan
    path = tmp_path / "nohip.csv"
    write_nite_csv(path, replace(trial.sensor, tracked=tracked, positions=positions))
    code, _, err = run_cli(capsys, "run", "passthrough", str(path), "--out", str(tmp_path))
    assert_clean_error(code, err, "static frames")


def test_run_on_a_malformed_recording_exits_2(capsys, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("# jointbench-nite-stream 1\ntime_s,HEAD_x_mm\n0,abc\n")
    code, _, err = run_cli(capsys, "run", "passthrough", str(path))
    assert_clean_error(code, err, "bad.csv")


def test_run_on_csv_with_gold(capsys, tmp_path):
    trial = _stream("back-knee")
    write_nite_csv(tmp_path / "s.csv", trial.sensor)
    write_gold_csv(tmp_path / "g.csv", trial.gold)
    code, out, err = run_cli(
        capsys,
        "run",
        "estimators/passthrough.toml",
        str(tmp_path / "s.csv"),
        "--gold",
        str(tmp_path / "g.csv"),
        "--out",
        str(tmp_path / "o"),
    )
    assert code == 0, err
    assert "r_hip: flexion" in out


def test_report_on_a_folder_without_tables_exits_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "report", str(tmp_path))
    assert_clean_error(code, err, "summary.csv")


def test_train_writes_a_noise_model(capsys, tmp_path):
    config = tmp_path / "train.toml"
    config.write_text(
        "[static]\nsource = 'synthetic'\nexercises = ['static']\nduration_s = 3.0\n"
        "[cyclic]\nsource = 'synthetic'\nexercises = ['step']\nduration_s = 3.0\n"
    )
    code, out, err = run_cli(capsys, "train", str(config), "--out", str(tmp_path / "n.toml"))
    assert code == 0, err
    from jointbench.estimators.noise import NoiseModel

    model = NoiseModel.load(tmp_path / "n.toml")
    assert model.source.startswith("trained")
    assert "written to" in out


def test_bench_slot_passes_its_arguments(capsys, monkeypatch):
    seen = {}
    fake = types.ModuleType("jointbench.evaluation.benchmark")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 0
    monkeypatch.setitem(sys.modules, "jointbench.evaluation.benchmark", fake)
    code, _, _ = run_cli(capsys, "bench", "--estimator", "pf", "--frames", "10")
    assert code == 0 and seen["argv"] == ["--estimator", "pf", "--frames", "10"]


def test_console_script_shows_no_traceback(tmp_path):
    script = Path(sys.executable).with_name("jointbench")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "jointbench.cli"]
    proc = subprocess.run(
        [*cmd, "study", str(tmp_path / "missing.toml")], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "missing.toml" in proc.stderr


# --- one error hierarchy ----------------------------------------------------------------

ERROR_CLASSES = [
    ("jointbench.estimators.registry", "ConfigError"),
    ("jointbench.estimators.resampling", "UnknownNameError"),
    ("jointbench.estimators.noise", "NoiseModelError"),
    ("jointbench.types.recordings", "RecordingError"),
    ("jointbench.types.sensors", "SensorMappingError"),
    ("jointbench.models.calibration", "CalibrationError"),
    ("jointbench.models.fitting", "FittingError"),
    ("jointbench.models.limits", "RangeOfMotionError"),
    ("jointbench.evaluation.data.synthetic", "SyntheticError"),
    ("jointbench.evaluation.training.noise_model", "TrainingError"),
    ("jointbench.evaluation.scoring.score", "ScoringError"),
    ("jointbench.evaluation.reporting.report", "ReportError"),
    ("jointbench.evaluation.benchmark", "BenchmarkError"),
]


def _error_class(module: str, name: str) -> type[Exception]:
    import importlib

    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("module, name", ERROR_CLASSES, ids=[n for _, n in ERROR_CLASSES])
def test_every_error_class_derives_from_the_one_base(module, name):
    from jointbench.types.errors import JointbenchError

    cls = _error_class(module, name)
    # Still importable from where it used to be defined, and still a ValueError.
    assert issubclass(cls, JointbenchError) and issubclass(cls, ValueError)


@pytest.mark.parametrize("module, name", ERROR_CLASSES, ids=[n for _, n in ERROR_CLASSES])
def test_any_jointbench_error_exits_2_in_one_line(capsys, monkeypatch, module, name):
    cls = _error_class(module, name)

    def fail(args):
        raise cls(f"the {name} message")

    monkeypatch.setattr(cli, "_report", fail)
    code, _, err = run_cli(capsys, "report", "anywhere")
    assert_clean_error(code, err, f"the {name} message")


@pytest.mark.parametrize(
    "error",
    [
        PermissionError(13, "Permission denied", "/locked/file.toml"),
        FileExistsError(17, "File exists", "/already/there"),
        IsADirectoryError(21, "Is a directory", "/a/folder"),
        NotADirectoryError(20, "Not a directory", "/a/file/below"),
        FileNotFoundError(2, "No such file or directory", "/no/such/file"),
    ],
    ids=lambda e: type(e).__name__,
)
def test_file_system_errors_exit_2_naming_the_path(capsys, monkeypatch, error):
    def fail(args):
        raise error

    monkeypatch.setattr(cli, "_report", fail)
    code, _, err = run_cli(capsys, "report", "anywhere")
    assert_clean_error(code, err, f"{error.filename}: {error.strerror}")


def test_an_unexpected_error_is_still_internal(capsys, monkeypatch):
    def fail(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "_report", fail)
    code, _, err = run_cli(capsys, "report", "anywhere")
    assert code == 3 and "internal error: RuntimeError: a bug" in err


def _train_config(tmp_path: Path) -> Path:
    config = tmp_path / "train.toml"
    config.write_text("[static]\nsource = 'synthetic'\nexercises = ['static']\nduration_s = 3.0\n")
    return config


def test_train_out_is_a_folder_exits_2_naming_it(capsys, tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    code, _, err = run_cli(capsys, "train", str(_train_config(tmp_path)), "--out", str(folder))
    assert_clean_error(code, err, str(folder), "is a folder")


def test_train_out_below_a_file_exits_2_naming_it(capsys, tmp_path):
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "n.toml"
    code, _, err = run_cli(capsys, "train", str(_train_config(tmp_path)), "--out", str(out))
    assert_clean_error(code, err, str(tmp_path / "file"))
