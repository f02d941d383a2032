"""Leave-subject-out folds and the artefacts each fold keeps.

A fold holds one subject out: what an estimator learns (its noise model) is trained on
the other subjects' recordings only, and the held-out subject's trials are scored with
it. This module knows subjects and trial ids, not where recordings come from (that is
the study's side, :mod:`jointbench.evaluation.studies.crossval`), so the rule "no
held-out recording reaches training" is checked here, once, on the ids the trainer is
actually given.

Artefacts (``OUT/training/fold-<subject>/``)
    ``noise.toml``: the fold's noise model (the file the PF and UKF read);
    ``trials.json``: the held-out subject, the training subjects and the ids of the
    static and cyclic trials that trained it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from jointbench.estimators.noise import NoiseModel
from jointbench.types.errors import TrainingError

TRAINING_DIR = "training"


@dataclass(frozen=True)
class Fold:
    """One leave-subject-out fold.

    Attributes
    ----------
    held_out : str
        The subject scored with this fold's model.
    train_subjects : tuple of str
        Every other subject, sorted: the only ones whose recordings may train it.
    """

    held_out: str
    train_subjects: tuple[str, ...]

    @property
    def name(self) -> str:
        """``fold-<subject>``: the fold's folder name."""
        return f"fold-{self.held_out}"


def leave_subject_out(subjects: Sequence[str], pool: Sequence[str] | None = None) -> list[Fold]:
    """One fold per distinct scored subject, in sorted order.

    Parameters
    ----------
    subjects : sequence of str
        The subjects scored (one fold each).
    pool : sequence of str, optional
        The subjects the training recordings come from (default ``subjects``); each fold
        trains on all of them but its held-out one.

    Raises
    ------
    TrainingError
        An empty subject name, or a fold with no subject left to train on.
    """
    distinct = sorted(set(subjects))
    pool_set = sorted(set(subjects if pool is None else pool))
    if any(not s for s in (*distinct, *pool_set)):
        raise TrainingError("leave-subject-out: a trial has no subject")
    folds = [Fold(s, tuple(o for o in pool_set if o != s)) for s in distinct]
    for fold in folds:
        if not fold.train_subjects:
            raise TrainingError(
                f"leave-subject-out: holding out {fold.held_out!r} leaves no subject to "
                f"train on (training subjects: {pool_set or 'none'})"
            )
    return folds


def check_disjoint(fold: Fold, trial_subjects: Mapping[str, str]) -> None:
    """Refuse training trials of the held-out subject (or of a subject outside the fold).

    Parameters
    ----------
    fold : Fold
    trial_subjects : mapping trial id -> subject
        Every trial about to be given to the trainer.

    Raises
    ------
    TrainingError
        Naming the first offending trial.
    """
    for trial_id, subject in trial_subjects.items():
        if subject == fold.held_out or subject not in fold.train_subjects:
            raise TrainingError(
                f"{fold.name}: trial {trial_id} (subject {subject!r}) may not train the model "
                f"that scores subject {fold.held_out!r}"
            )


def write_fold(
    out_dir: str | Path,
    fold: Fold,
    model: NoiseModel,
    static_ids: Sequence[str],
    cyclic_ids: Sequence[str],
) -> Path:
    """Write a fold's ``noise.toml`` and ``trials.json``; returns the noise file's path."""
    folder = Path(out_dir) / TRAINING_DIR / fold.name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "noise.toml"
    model.save(path)
    doc = {
        "held_out": fold.held_out,
        "train_subjects": list(fold.train_subjects),
        "static_trials": list(static_ids),
        "cyclic_trials": list(cyclic_ids),
        "source": model.source,
    }
    (folder / "trials.json").write_text(json.dumps(doc, indent=1) + "\n")
    return path


__all__ = ["TRAINING_DIR", "Fold", "check_disjoint", "leave_subject_out", "write_fold"]
