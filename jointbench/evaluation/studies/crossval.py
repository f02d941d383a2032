"""Cross-validated training for a study: one noise model per held-out subject.

With ``[training] scheme = "leave-subject-out"``, before any unit runs, each subject of
the study's data is held out in turn (:func:`.training.folds.leave_subject_out`):
the training selections (a training file's ``[static]`` / ``[cyclic]``, or the study's
``[data]`` for both) are cut down to the trials of the *other* subjects, the noise model
is trained on them (:func:`jointbench.evaluation.training.noise_model.train_noise_model`,
and with ``obs_source = "motion-markers"`` Σy from motion residuals), written to
``OUT/training/fold-<subject>/noise.toml`` with the list of its training trials, and the
estimators that ask for it (``noise = "trained"``) get it in every unit of the held-out
subject. The model's numbers are part of each unit's hash
(:func:`jointbench.evaluation.studies.units.make_unit_id`), so units stay independent and
a resumed study re-trains (deterministically) and finds its units done.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.studies import sources
from jointbench.evaluation.studies.config import (
    CSVData,
    DataSettings,
    NoiseSpec,
    StudyConfig,
    TrainingConfig,
    UIPRMDData,
)
from jointbench.evaluation.studies.sources import TrialKey
from jointbench.evaluation.training import folds as folds_mod
from jointbench.evaluation.training import motion_noise, noise_model
from jointbench.types.errors import ConfigError
from jointbench.types.recordings import Trial


def subject_of(data: DataSettings, key: TrialKey) -> str:
    """A trial's subject from its key, without loading it (``s01`` for UI-PRMD).

    Raises
    ------
    ConfigError
        The source has no subjects (synthetic data), or a CSV trial names none.
    """
    if isinstance(data, UIPRMDData):
        return f"s{int(key.locator[1]):02d}"
    if isinstance(data, CSVData):
        subject = data.trials[key.locator[0]].subject
        if not subject:
            raise ConfigError(f"leave-subject-out: CSV trial {key.id} names no subject")
        return subject
    raise ConfigError("leave-subject-out needs subjects; synthetic data have none")


@dataclass(frozen=True)
class FoldModel:
    """A fold's trained model and what trained it."""

    fold: folds_mod.Fold
    noise: NoiseSpec
    static_ids: tuple[str, ...]
    cyclic_ids: tuple[str, ...]


def _fold_keys(data: DataSettings | None, fold: folds_mod.Fold) -> list[tuple[TrialKey, str]]:
    if data is None:
        return []
    keyed = [(k, subject_of(data, k)) for k in sources.trial_keys(data)]
    return [(k, s) for k, s in keyed if s in fold.train_subjects]


def _subjects(data: DataSettings | None) -> list[str]:
    if data is None:
        return []
    return [subject_of(data, k) for k in sources.trial_keys(data)]


def train_fold(
    tcfg: TrainingConfig,
    fold: folds_mod.Fold,
    load: Callable[[DataSettings, TrialKey, bool], Trial] = sources.load_trial,
) -> FoldModel:
    """Train one fold's noise model on its training subjects' trials only.

    ``load`` reads a trial (``sources.load_trial``'s signature); :func:`train_folds`
    passes one that reads each trial once for all its folds.

    Raises
    ------
    TrainingError
        A held-out trial would reach training, or the trials do not inform the model.
    """
    motion = tcfg.obs_source == motion_noise.OBS_SOURCE
    # Motion-trained Σy comes from the cyclic trials: the static ones are not needed.
    static_keys = [] if motion else _fold_keys(tcfg.static, fold)
    cyclic_keys = _fold_keys(tcfg.cyclic, fold)
    folds_mod.check_disjoint(fold, {k.id: s for k, s in (*static_keys, *cyclic_keys)})
    static = [load(tcfg.static, k, False) for k, _ in static_keys]
    cyclic = [load(tcfg.cyclic, k, True) for k, _ in cyclic_keys]
    model = _train(tcfg, static, cyclic)
    model = NoiseModel(
        step_sd=model.step_sd,
        obs_cov=model.obs_cov,
        source=f"{fold.name} (trained on {', '.join(fold.train_subjects)}): {model.source}",
    )
    return FoldModel(
        fold=fold,
        noise=NoiseSpec(f"trained:{fold.name}", model),
        static_ids=tuple(k.id for k, _ in static_keys),
        cyclic_ids=tuple(k.id for k, _ in cyclic_keys),
    )


def _train(tcfg: TrainingConfig, static: list[Trial], cyclic: list[Trial]) -> NoiseModel:
    # Called through the module so a test can record exactly which trials train a fold.
    model = noise_model.train_noise_model(
        static,
        cyclic,
        prior=tcfg.prior.model,
        n_static=tcfg.n_static,
        symmetric=tcfg.symmetric,
        min_steps=tcfg.min_steps,
    )
    if tcfg.obs_source == motion_noise.OBS_SOURCE:
        model = motion_noise.with_motion_obs_cov(
            model, cyclic, n_static=tcfg.n_static, symmetric=tcfg.symmetric
        )
    return model


def train_folds(config: StudyConfig) -> dict[str, FoldModel]:
    """Every fold's model, by held-out subject (empty without a training scheme)."""
    if config.training.scheme == "none" or config.training.config is None:
        return {}
    tcfg = config.training.config
    scored = [subject_of(config.data, k) for k in sources.trial_keys(config.data)]
    pool = sorted(set(_subjects(tcfg.static)) | set(_subjects(tcfg.cyclic)))
    # Each trial trains every fold but the one holding its subject out: read once for
    # all folds (n - 1 reads of each file with n subjects cost ~3 minutes at eight; the
    # trials are immutable). Held only while training, then freed.
    load = functools.cache(sources.load_trial)
    return {
        fold.held_out: train_fold(tcfg, fold, load)
        for fold in folds_mod.leave_subject_out(scored, pool)
    }


def write_folds(models: dict[str, FoldModel], out_dir: str | Path) -> list[Path]:
    """``OUT/training/fold-<subject>/{noise.toml, trials.json}`` of every fold."""
    return [
        folds_mod.write_fold(out_dir, m.fold, m.noise.model, m.static_ids, m.cyclic_ids)
        for m in models.values()
    ]


__all__ = ["FoldModel", "subject_of", "train_fold", "train_folds", "write_folds"]
