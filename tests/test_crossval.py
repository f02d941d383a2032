"""Leave-subject-out training (issue 15): folds, config checks, and no held-out leakage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.studies import crossval, runner
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.training import folds, noise_model
from jointbench.types.errors import ConfigError, TrainingError

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO.parent / "shared" / "data" / "ui-prmd"

needs_sample = pytest.mark.skipif(
    not (SAMPLE / "Segmented Movements").is_dir(),
    reason=f"UI-PRMD sample not found at {SAMPLE} (expected next to the repository)",
)


def test_each_fold_holds_out_one_subject_and_trains_on_the_others() -> None:
    got = folds.leave_subject_out(["s02", "s01", "s02", "s03"])
    assert [f.held_out for f in got] == ["s01", "s02", "s03"]
    assert got[0].train_subjects == ("s02", "s03")
    for f in got:
        assert f.held_out not in f.train_subjects
    assert got[1].name == "fold-s02"


def test_a_fold_with_nothing_left_to_train_on_is_refused() -> None:
    with pytest.raises(TrainingError, match="no subject to train on"):
        folds.leave_subject_out(["s01"])
    # A training pool of other subjects makes a single scored subject possible.
    (only,) = folds.leave_subject_out(["s01"], pool=["s01", "s07"])
    assert only.train_subjects == ("s07",)


def test_a_held_out_trial_may_not_train() -> None:
    fold = folds.Fold("s01", ("s02",))
    folds.check_disjoint(fold, {"a": "s02"})
    with pytest.raises(TrainingError, match="trial b"):
        folds.check_disjoint(fold, {"a": "s02", "b": "s01"})
    with pytest.raises(TrainingError, match="trial c"):
        folds.check_disjoint(fold, {"c": "s09"})  # not a training subject of this fold


def test_fold_files_hold_the_model_and_its_training_trials(tmp_path: Path) -> None:
    fold = folds.Fold("s01", ("s02",))
    model = NoiseModel.paper().scaled(obs=2.0)
    path = folds.write_fold(tmp_path, fold, model, ["st1"], ["cy1", "cy2"])
    assert path == tmp_path / "training" / "fold-s01" / "noise.toml"
    back = NoiseModel.load(path)
    np.testing.assert_allclose(back.obs_cov, model.obs_cov)
    np.testing.assert_allclose(back.step_sd, model.step_sd)
    doc = json.loads((path.parent / "trials.json").read_text())
    assert doc["held_out"] == "s01"
    assert doc["static_trials"] == ["st1"] and doc["cyclic_trials"] == ["cy1", "cy2"]


def _doc(root: Path = SAMPLE) -> dict:
    return {
        "study": {"name": "lso"},
        "data": {"source": "ui-prmd", "root": str(root), "movements": [2], "gold": "markers"},
        "training": {"scheme": "leave-subject-out"},
        "estimators": [
            {"name": "passthrough"},
            {"name": "geometric", "label": "trained-geometric", "noise": "trained"},
        ],
    }


def test_trained_noise_needs_a_scheme_and_a_scheme_needs_a_trained_estimator() -> None:
    doc = _doc()
    doc["training"] = {}
    with pytest.raises(ConfigError, match="needs \\[training\\] scheme"):
        parse_study(doc, "lso.toml")
    doc = _doc()
    doc["estimators"][1].pop("noise")
    with pytest.raises(ConfigError, match="no estimator asks for the trained model"):
        parse_study(doc, "lso.toml")
    doc = _doc()
    doc["data"] = {"source": "synthetic"}
    with pytest.raises(ConfigError, match="synthetic data have none"):
        parse_study(doc, "lso.toml")
    doc = _doc()
    doc["training"]["scheme"] = "k-fold"
    with pytest.raises(ConfigError, match="training.scheme"):
        parse_study(doc, "lso.toml")


@needs_sample
def test_no_held_out_recording_reaches_training(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[list[str], list[str]]] = []
    real = noise_model.train_noise_model

    def recording(static, cyclic, **kwargs):
        calls.append(([t.id for t in static], [t.id for t in cyclic]))
        return real(static, cyclic, **kwargs)

    monkeypatch.setattr(noise_model, "train_noise_model", recording)
    config = parse_study(_doc(), "lso.toml")
    models = crossval.train_folds(config)
    assert sorted(models) == ["s01", "s02"]
    assert len(calls) == 2
    for (static_ids, cyclic_ids), held_out in zip(calls, ["s01", "s02"], strict=True):
        other = "s02" if held_out == "s01" else "s01"
        assert static_ids and cyclic_ids  # something trained it
        for trial_id in (*static_ids, *cyclic_ids):
            assert f"_{held_out}_" not in trial_id
            assert f"_{other}_" in trial_id
        assert models[held_out].cyclic_ids == tuple(cyclic_ids)

    specs = runner.plan(config, models)
    trained = [s for s in specs if s.estimator.trained]
    assert trained
    for spec in trained:
        subject = crossval.subject_of(config.data, spec.trial)
        assert spec.noise.model.source.startswith(f"fold-{subject} ")
        assert spec.noise is models[subject].noise
    # The folds' models differ, and unit ids hash the model's numbers.
    assert not np.allclose(models["s01"].noise.model.obs_cov, models["s02"].noise.model.obs_cov)
    plain = [s for s in specs if not s.estimator.trained]
    assert all(s.noise.source == "paper" for s in plain)
    assert len({s.unit_id for s in specs}) == len(specs)


@needs_sample
def test_a_study_writes_each_fold_before_its_units_and_resumes(tmp_path: Path) -> None:
    from jointbench.evaluation.studies.executors import ExecutorSettings

    doc = _doc()
    doc["data"]["repetitions"] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    doc["estimators"] = [{"name": "passthrough", "noise": "trained"}]
    doc["output"] = {"dir": str(tmp_path / "out")}
    config = parse_study(doc, "lso.toml")
    serial = ExecutorSettings(name="serial", workers=1)
    outcome = runner.run_study(config, executor=serial)
    assert outcome.failed == 0 and outcome.ran == outcome.total == 20
    for held_out, other in (("s01", "s02"), ("s02", "s01")):
        folder = tmp_path / "out" / "training" / f"fold-{held_out}"
        model = NoiseModel.load(folder / "noise.toml")
        assert model.source.startswith(f"fold-{held_out} (trained on {other})")
        doc_trials = json.loads((folder / "trials.json").read_text())
        ids = doc_trials["static_trials"] + doc_trials["cyclic_trials"]
        assert len(ids) == 20 and all(f"_{other}_" in t for t in ids)
    again = runner.run_study(config, resume=True, executor=serial)
    assert again.ran == 0 and again.skipped == 20


@needs_sample
def test_train_folds_reads_each_trial_once_and_trains_the_same_models(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Three subjects (s03 a copy of s01's hurdle steps 1-4): each trial trains two of the
    # three folds, and is read once for both; each fold's model is the one train_fold
    # gives reading every trial itself.
    root = tmp_path / "ui-prmd"
    for path in (SAMPLE / "Segmented Movements").rglob("m02_s0[12]_e0[1-4]_*"):
        rel = path.relative_to(SAMPLE)
        for name in {path.name, path.name.replace("_s01_", "_s03_")}:
            (root / rel.parent).mkdir(parents=True, exist_ok=True)
            (root / rel.parent / name).symlink_to(path)
    doc = _doc(root)
    doc["data"]["repetitions"] = [1, 2, 3, 4]
    config = parse_study(doc, "lso.toml")
    reads: list[tuple[str, bool]] = []
    real = crossval.sources.load_trial

    def counting(data, key, require_gold=True):
        reads.append((key.id, require_gold))
        return real(data, key, require_gold)

    monkeypatch.setattr(crossval.sources, "load_trial", counting)
    models = crossval.train_folds(config)
    assert sorted(models) == ["s01", "s02", "s03"]
    assert len(reads) == len(set(reads)) == 24  # 12 trials, as static and as cyclic
    for subject, fold_model in models.items():
        alone = crossval.train_fold(config.training.config, fold_model.fold, real)
        np.testing.assert_array_equal(alone.noise.model.obs_cov, fold_model.noise.model.obs_cov)
        np.testing.assert_array_equal(alone.noise.model.step_sd, fold_model.noise.model.step_sd)
        assert alone.cyclic_ids == fold_model.cyclic_ids and subject == fold_model.fold.held_out


@needs_sample
def test_a_study_pointed_at_another_copy_trains_on_that_copy(tmp_path: Path) -> None:
    # --set data.root=/data/UI-PRMD must move the training file's selections too: its own
    # roots (the shared sample) would otherwise train every fold on the sample, silently.
    training = tmp_path / "training.toml"
    training.write_text(
        f'[static]\nsource = "ui-prmd"\nroot = "{SAMPLE}"\n\n'
        f'[cyclic]\nsource = "ui-prmd"\nroot = "{SAMPLE}"\nmovements = [2]\n'
    )
    elsewhere = tmp_path / "full-copy"
    elsewhere.mkdir()
    (elsewhere / "Segmented Movements").symlink_to(SAMPLE / "Segmented Movements", True)
    doc = _doc(elsewhere)
    doc["training"]["config"] = str(training)
    # (resolved: the sample may be reached through a symbolic link)
    tcfg = parse_study(doc, "lso.toml").training.config
    roots = {Path(tcfg.static.root).resolve(), Path(tcfg.cyclic.root).resolve()}
    assert roots == {elsewhere.resolve()}
    doc["training"]["data_root"] = "file"  # the roots the file gives, on purpose
    tcfg = parse_study(doc, "lso.toml").training.config
    roots = {Path(tcfg.static.root).resolve(), Path(tcfg.cyclic.root).resolve()}
    assert roots == {SAMPLE.resolve()}
    doc["training"]["data_root"] = "mine"
    with pytest.raises(ConfigError, match="training.data_root"):
        parse_study(doc, "lso.toml")
