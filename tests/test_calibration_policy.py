"""Cross-trial offset policies: a calibration trial sets the offset, and is never scored."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.evaluation import pipeline
from jointbench.evaluation.scoring import alignment, metrics
from jointbench.evaluation.scoring.alignment import AlignmentSettings
from jointbench.evaluation.scoring.stats import summary_table
from jointbench.evaluation.studies.calibration import apply_offset_policy
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.studies.results import frames_table, trials_table
from jointbench.evaluation.studies.units import UnitResult
from jointbench.models import rotations

C = rotations.exp(np.array([0.10, -0.15, 0.25]))  # the sensor's constant offset
JOINTS = ("r_hip", "r_knee", "l_shoulder", "r_elbow")


def _unit(rng, subject: str, exercise: str, repetition: int, kind: str = "rotations"):
    """A unit whose estimate is its gold standard times the constant offset C."""
    t = 30
    scores = {}
    for joint in JOINTS:
        gold = rotations.exp(rng.normal(0, 0.4, (t, 3)))
        scores[joint] = metrics.score_rotations(joint, gold @ C, gold)
    trial = f"{subject}-{exercise}-{repetition:02d}"
    meta = {
        "trial": trial,
        "subject": subject,
        "exercise": exercise,
        "repetition": repetition,
        "exercise_side": "right",
        "estimator": "offset-sensor",
        "family": "offset-sensor",
        "params": "",
        "seed": 0,
        "error": "",
        "gold_kind": kind,
    }
    return UnitResult(
        unit_id=trial, status="ok", meta=meta, time=np.arange(t) / 30.0, scores=scores
    )


def test_calibration_repetition_recovers_and_removes_a_constant_offset() -> None:
    rng = np.random.default_rng(0)
    units = [_unit(rng, s, "squat", e) for s in ("s1", "s2") for e in (1, 2, 3)]
    units.append(_unit(rng, "s1", "lunge", 2))  # its exercise has no repetition 1
    settings = AlignmentSettings(offset="calibration-repetition")
    out = apply_offset_policy(units, settings)

    roles = [r.meta["role"] for r in out]
    assert roles == ["calibration", "scored", "scored"] * 2 + ["scored"]
    for r in out[:6]:
        if r.meta["role"] == "scored":
            assert r.meta["calibration_trial"].endswith("-squat-01")
            for joint in JOINTS:
                np.testing.assert_allclose(r.scores[joint].error, 0.0, atol=1e-8)
                # The offset recorded is C's anatomical angles.
                expected = metrics.joint_angles(joint, C[None])[0]
                np.testing.assert_allclose(r.offsets[joint], expected, atol=1e-9)
    lunge = out[-1]
    assert lunge.status == "failed" and "CalibrationMissing" in lunge.meta["error"]

    frames = frames_table(out)
    assert not any(t.endswith("-01") for t in frames["trial"])  # never in a table
    assert "s1-lunge-02" not in set(frames["trial"])
    assert np.nanmax(np.abs(frames["error"].astype(float))) < 1e-6
    summary = summary_table(frames)
    assert np.nanmax(summary["mean"].astype(float)) < 1e-6
    trials = trials_table(out)
    assert list(trials["role"]) == roles


def test_without_calibration_the_offset_stays() -> None:
    rng = np.random.default_rng(1)
    units = [_unit(rng, "s1", "squat", e) for e in (1, 2)]
    out = apply_offset_policy(units, AlignmentSettings(offset="none"))
    assert [r.meta["role"] for r in out] == ["scored", "scored"]
    module = np.rad2deg(rotations.rotation_angle(C))
    errors = frames_table(out)
    mod = errors["error"][errors["component"] == "module"].astype(float)
    np.testing.assert_allclose(mod, module, atol=1e-9)


def test_calibration_uses_no_scored_frame() -> None:
    """Changing a scored trial's data changes nothing in another trial's calibration."""
    rng = np.random.default_rng(2)
    units = [_unit(rng, "s1", "squat", e) for e in (1, 2, 3)]
    before = apply_offset_policy(units, AlignmentSettings(offset="calibration-repetition"))
    wild = rotations.exp(np.array([1.0, 0.5, -0.3]))
    for joint, s in units[2].scores.items():
        gold = metrics.rotations_from_angles(joint, s.gold)
        units[2].scores[joint] = metrics.score_rotations(joint, gold @ wild, gold)
    after = apply_offset_policy(units, AlignmentSettings(offset="calibration-repetition"))
    assert before[1].offsets == after[1].offsets
    for joint in JOINTS:
        np.testing.assert_array_equal(before[1].scores[joint].error, after[1].scores[joint].error)


def _study(tmp_path, offset: str, exercises: list[str], repetitions: int):
    doc = {
        "study": {"name": "cal", "seeds": [0]},
        "data": {
            "source": "synthetic",
            "seed": 3,
            "exercises": exercises,
            "duration_s": 2.0,
            "repetitions": repetitions,
        },
        "estimators": [{"name": "passthrough"}],
        "alignment": {"offset": offset},
        "scoring": {"joints": ["r_hip", "l_hip", "r_knee", "r_elbow", "l_shoulder"]},
        "executor": {"name": "serial"},
        "output": {"dir": str(tmp_path / offset), "timeseries": 0, "figures": False},
    }
    return pipeline.run_study(parse_study(doc, "cal.toml"))


def test_study_runs_calibration_repetition_end_to_end(tmp_path) -> None:
    none = _study(tmp_path, "none", ["back-knee"], 3)
    cal = _study(tmp_path, "calibration-repetition", ["back-knee"], 3)
    trials = cal.tables.trials
    assert list(trials["role"]) == ["calibration", "scored", "scored"]
    assert set(cal.tables.frames["trial"]) == set(trials["trial"][1:])
    assert set(none.tables.frames["joint"]) == {"hip", "knee", "elbow", "shoulder"}
    # The scored errors are the uncalibrated ones with repetition 1's offset removed.
    from jointbench.evaluation.studies.units import load_unit, unit_path

    raw = [load_unit(unit_path(none.out_dir / "units", s.unit_id)) for s in none.specs]
    for joint in ("r_hip", "r_elbow"):
        offset = alignment.calibration_offset(joint, raw[0].scores[joint], "rotations")
        fixed = alignment.apply_calibration(joint, raw[2].scores[joint], offset)
        f = cal.tables.frames
        rows = (f["trial"] == raw[2].meta["trial"]) & (f["component"] == "module")
        rows &= (f["joint"] == metrics.joint_kind(joint)[1]) & (f["side"] == "right")
        np.testing.assert_allclose(
            f["error"][rows].astype(float), np.rad2deg(fixed.error[:, 3]), atol=1e-9
        )


def test_study_static_trial_policy_on_synthetic(tmp_path) -> None:
    out = _study(tmp_path, "static-trial", ["static", "back-knee", "side-hip"], 1)
    roles = dict(zip(out.tables.trials["exercise"], out.tables.trials["role"], strict=True))
    assert roles == {"static": "calibration", "back-knee": "scored", "side-hip": "scored"}
    assert "static" not in set(out.tables.frames["exercise"])
    report = (out.out_dir / "report.md").read_text()
    assert "static trial" in report


def test_trial_mean_is_a_deprecated_alias(tmp_path) -> None:
    doc = {
        "study": {"name": "x"},
        "data": {"source": "synthetic", "exercises": ["back-knee"], "duration_s": 2.0},
        "estimators": ["passthrough"],
        "alignment": {"offset": "trial-mean"},
        "output": {"dir": str(tmp_path)},
    }
    with pytest.warns(FutureWarning, match="scored-mean-shape-only"):
        config = parse_study(doc, "x.toml")
    assert config.alignment.offset == "scored-mean-shape-only"


def test_every_model_joint_is_scored_from_a_gold_csv(tmp_path) -> None:
    """A NITE-style gold CSV with elbows and shoulders: scoring.joints accepts them and
    the study scores all eight joints with full rotations."""
    from jointbench.evaluation.data import synthetic
    from jointbench.evaluation.data.readers.nite_csv import write_gold_csv, write_nite_csv

    trial = synthetic.make_trial("side-hip", 4, duration=2.0)
    write_nite_csv(tmp_path / "a.csv", trial.sensor)
    write_gold_csv(tmp_path / "a_gold.csv", trial.gold)
    joints = [
        "r_hip",
        "l_hip",
        "r_knee",
        "l_knee",
        "r_shoulder",
        "l_shoulder",
        "r_elbow",
        "l_elbow",
    ]
    doc = {
        "study": {"name": "csv8"},
        "data": {
            "source": "csv",
            "trials": [{"sensor": str(tmp_path / "a.csv"), "gold": str(tmp_path / "a_gold.csv")}],
        },
        "estimators": ["passthrough"],
        "scoring": {"joints": joints},
        "executor": {"name": "serial"},
        "output": {"dir": str(tmp_path / "out"), "timeseries": 0, "figures": False},
    }
    out = pipeline.run_study(parse_study(doc, "csv8.toml"))
    f = out.tables.frames
    assert set(zip(f["side"], f["joint"], strict=True)) == {
        (s, j) for s in ("right", "left") for j in ("hip", "knee", "shoulder", "elbow")
    }
    assert list(out.tables.trials["gold_kind"]) == ["rotations"]
    module = f["error"][(f["joint"] == "elbow") & (f["component"] == "module")].astype(float)
    assert np.isfinite(module).mean() > 0.9
