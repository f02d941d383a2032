"""The study runner: a grid of units, each a pure function, results saved as they finish.

A study is the grid trial × estimator (× params, sweeps expanded) × seed. Each unit is
:func:`run_unit`, a pure function of its :class:`~jointbench.evaluation.studies.units.UnitSpec`:
load the trial, calibrate on its first static frames, map the sensor stream to model
observations, build the estimator from the registry, :func:`jointbench.estimators.base.run`
it with a generator spawned from the study seed and the unit's identity, and score the
trajectory against the gold standard after alignment. Any exception inside becomes a
failed :class:`~jointbench.evaluation.studies.units.UnitResult` carrying its message: the rest of
the study goes on.

:func:`run_study` runs the units through an executor (:mod:`executors`), writes each
result to ``OUT/units/<unit-id>.npz`` atomically as it arrives, and with ``resume=True``
skips units whose file already holds a successful result. The tables are then built only
from the unit files, in plan order, so an interrupted and resumed study gives exactly the
tables of an uninterrupted one, on any executor.
"""

from __future__ import annotations

import functools
import json
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jointbench.estimators import base, registry
from jointbench.evaluation.data import sanity
from jointbench.evaluation.scoring import alignment
from jointbench.evaluation.scoring.score import interval_map, score_trajectory, scored_joints
from jointbench.evaluation.scoring.stats import comparison_table, summary_table
from jointbench.evaluation.studies import crossval, outdir, sources
from jointbench.evaluation.studies.calibration import apply_offset_policy
from jointbench.evaluation.studies.config import DataSettings, StudyConfig
from jointbench.evaluation.studies.executors import (
    Executor,
    ExecutorSettings,
    UnitLost,
    make_executor,
)
from jointbench.evaluation.studies.results import (
    diagnostics_table,
    frames_table,
    scored_frames,
    trials_table,
)
from jointbench.evaluation.studies.shared_cache import computed_once
from jointbench.evaluation.studies.sources import TrialKey
from jointbench.evaluation.studies.units import (
    UnitResult,
    UnitSpec,
    load_unit,
    make_unit_id,
    save_unit,
    unit_path,
    unit_rng,
)
from jointbench.evaluation.tables import Table
from jointbench.types.recordings import Trial

UNITS_DIR = "units"


def plan(
    config: StudyConfig, fold_models: dict[str, crossval.FoldModel] | None = None
) -> list[UnitSpec]:
    """Every unit of a study, trial-major (trial, then estimator, then seed).

    Parameters
    ----------
    config : StudyConfig
    fold_models : dict, optional
        With ``[training] scheme = "leave-subject-out"``: each held-out subject's trained
        model (:func:`crossval.train_folds`); trained here, in memory, when not given.
        An estimator with ``noise = "trained"`` gets, on each trial, the model of the
        fold that holds that trial's subject out.

    Raises
    ------
    ConfigError
        The data selection is empty or names something that does not exist.
    TrainingError
        A fold's model cannot be trained.
    """
    if fold_models is None and config.training.scheme != "none":
        fold_models = crossval.train_folds(config)
    specs = []
    for key in sources.trial_keys(config.data):
        trial_identity = sources.identity(config.data, key)
        for entry in config.estimators:
            noise = entry.noise or config.noise
            if entry.trained:
                noise = fold_models[crossval.subject_of(config.data, key)].noise
            for seed in config.seeds:
                uid = make_unit_id(
                    key,
                    trial_identity,
                    entry,
                    seed,
                    noise,
                    config.calibration,
                    config.alignment,
                    config.joints,
                    config.unverified,
                )
                specs.append(
                    UnitSpec(
                        unit_id=uid,
                        trial=key,
                        data=config.data,
                        estimator=entry,
                        seed=seed,
                        noise=noise,
                        calibration=config.calibration,
                        alignment=config.alignment,
                        joints=config.joints,
                        unverified=config.unverified,
                    )
                )
    return specs


def _identity_meta(spec: UnitSpec) -> dict:
    return {
        "trial": spec.trial.id,
        "subject": "",
        "exercise": "",
        "repetition": 0,
        "exercise_side": "",
        "estimator": spec.estimator.label,
        "family": spec.estimator.family,
        "params": spec.estimator.params_text,
        "seed": spec.seed,
    }


@functools.lru_cache(maxsize=8)
def _trial(data: DataSettings, key: TrialKey) -> Trial:
    """A trial, cached per process: a trial's units run one after another (plan order)."""
    return sources.load_trial(data, key)


def _calibrate(data: DataSettings, key: TrialKey, n_static: int, theta0: str):
    from jointbench.models.calibration import calibrate_stream, to_observations

    trial = _trial(data, key)
    calibration = calibrate_stream(trial.sensor, n_static=n_static, theta0=theta0)
    return calibration, to_observations(trial.sensor, calibration)


@functools.lru_cache(maxsize=4)
def _calibrated(
    data: DataSettings, key: TrialKey, n_static: int, theta0: str, shared: str | None = None
):
    """(calibration, observations) of a trial: deterministic and the same for every
    estimator and seed of the trial, so computed once per process, and once per run of a
    study's units when the runner gives a ``shared`` folder (:mod:`.shared_cache`)."""
    return computed_once(
        Path(shared) if shared else None,
        ("calibration", key, n_static, theta0),
        lambda: _calibrate(data, key, n_static, theta0),
    )


def run_unit(spec: UnitSpec, shared: str | None = None) -> UnitResult:
    """Run and score one unit; never raises for a bad trial or estimator (see module doc).

    ``shared`` is the run's folder for results its workers compute once
    (:func:`run_units` makes it); the unit's result does not depend on it.
    """
    meta = _identity_meta(spec)
    started = time.perf_counter()
    cpu_started = time.process_time()
    try:
        trial = _trial(spec.data, spec.trial)
        meta.update(
            subject=trial.meta.subject,
            exercise=trial.meta.exercise,
            repetition=int(trial.meta.repetition),
            exercise_side=trial.meta.side,
        )
        if trial.gold is None:
            raise ValueError(f"trial {trial.id} has no gold standard to score against")
        calibration, observations = _calibrated(
            spec.data, spec.trial, spec.calibration.n_static, spec.calibration.theta0, shared
        )
        estimator = registry.build(spec.estimator.name, spec.estimator.params)
        sanity.check_estimator_inputs(  # fail, never score empty lines
            spec.estimator.label,
            type(estimator).needs_orientations,
            observations.segment_rotations is not None,
            f"trial {trial.id}",
        )
        rng = unit_rng(spec)
        # Intervals only for the joints that will be scored (UI-PRMD's Plug-in-Gait has
        # 4 of the 8): the filters' per-frame intervals cost in proportion to the joints.
        imap = interval_map(scored_joints(trial.gold, spec.joints) or spec.joints)
        run_started = time.perf_counter()
        trajectory = base.run(estimator, observations, calibration, spec.noise.model, rng, imap)
        run_s = time.perf_counter() - run_started
        # a lag file's lag for this trial; lag warnings recorded.
        settings = alignment.settings_for_trial(spec.alignment, trial.id)
        scored = score_trajectory(
            trajectory,
            observations,
            trial.gold,
            settings,
            spec.joints,
            trial.meta.side,
            spec.unverified,
        )
        warnings = alignment.lag_warnings(scored.lag, settings)
    except Exception as e:  # noqa: BLE001 - a failed unit is recorded, the study goes on
        meta.update(
            error=f"{type(e).__name__}: {e}",
            traceback=traceback.format_exc(),
            total_s=time.perf_counter() - started,
        )
        return UnitResult(unit_id=spec.unit_id, status="failed", meta=meta)
    meta.update(
        error="",
        gold_kind=scored.kind,
        gold_convention=trial.gold.convention,  # what the data declared (report's Method)
        lag_s=scored.lag.lag_s,
        lag_corr=scored.lag.correlation,
        warnings="; ".join(warnings),
        n_frames=len(trajectory),
        n_valid=int(trajectory.valid.sum()),
        n_partial=int(trajectory.partial.sum()),
        run_s=run_s,
        total_s=time.perf_counter() - started,
        cpu_s=time.process_time() - cpu_started,  # this worker's CPU, for benchmarks
    )
    return UnitResult(
        unit_id=spec.unit_id,
        status="ok",
        meta=meta,
        offsets={j: [float(v) for v in off] for j, off in scored.offsets.items()},
        diagnostics_mean={
            k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
            for k, v in trajectory.diagnostics.items()
        },
        time=scored.time,
        states=trajectory.states,
        valid=trajectory.valid,
        partial=trajectory.partial,
        diagnostics=dict(trajectory.diagnostics),
        scores=scored.scores,
        intervals=scored.intervals,
    )


@dataclass(frozen=True)
class Progress:
    """What a progress callback is told after each unit."""

    done: int
    total: int
    failed: int
    skipped: int
    result: UnitResult | None


@dataclass(frozen=True)
class StudyTables:
    """The study's tables, built from its unit files."""

    frames: Table
    trials: Table
    summary: Table
    comparisons: Table
    #: Per-frame numeric diagnostics, long form (``diagnostics.csv``); None: not built.
    diagnostics: Table | None = None


@dataclass(frozen=True)
class StudyOutcome:
    """How a run went: units in the plan, run now, skipped (resumed), failed."""

    total: int
    ran: int
    skipped: int
    failed: int
    out_dir: Path
    tables: StudyTables
    specs: list[UnitSpec]


def run_units(
    specs: list[UnitSpec],
    out_dir: Path,
    executor: ExecutorSettings | Executor,
    resume: bool = False,
    progress: Callable[[Progress], None] | None = None,
) -> tuple[int, int]:
    """Run the units not already done, saving each result as it arrives.

    Parameters
    ----------
    specs : list of UnitSpec
    out_dir : Path
        Unit files go to ``out_dir / "units"``.
    executor : ExecutorSettings or Executor
        Which executor (closed when done).
    resume : bool
        Skip units whose file holds a successful result.
    progress : callable, optional

    Returns
    -------
    (ran, skipped)
    """
    units_dir = out_dir / UNITS_DIR
    units_dir.mkdir(parents=True, exist_ok=True)
    todo, skipped = [], 0
    for spec in specs:
        if resume and _done(unit_path(units_dir, spec.unit_id)):
            skipped += 1
        else:
            todo.append(spec)
    failed = 0
    if progress:
        progress(Progress(skipped, len(specs), 0, skipped, None))
    # Trials and calibrations cached by key must not outlive a run in this process (a
    # file may change between runs; forked workers inherit this process's caches).
    _trial.cache_clear()
    _calibrated.cache_clear()
    ex = make_executor(executor) if isinstance(executor, ExecutorSettings) else executor
    # Calibrations computed once for all workers (removed with the run; not an output).
    shared = tempfile.TemporaryDirectory(prefix="jointbench-shared-")
    with shared, ex:  # the workers stop before the folder goes
        unit = functools.partial(run_unit, shared=shared.name)
        for n, (i, result) in enumerate(ex.imap_unordered(unit, todo), start=1):
            if isinstance(result, UnitLost):
                result = _lost_unit(todo[i], result.message)
            save_unit(units_dir, result)
            failed += not result.ok
            if progress:
                progress(Progress(skipped + n, len(specs), failed, skipped, result))
    return len(todo), skipped


def _lost_unit(spec: UnitSpec, message: str) -> UnitResult:
    """The failed result of a unit whose worker process died (no result came back)."""
    meta = _identity_meta(spec)
    meta.update(error=f"WorkerDied: {message}", traceback="")
    return UnitResult(unit_id=spec.unit_id, status="failed", meta=meta)


def _done(path: Path) -> bool:
    """Whether a unit file exists and holds a successful result (failed units re-run)."""
    if not path.is_file():
        return False
    try:
        return load_unit(path).ok
    except Exception:  # noqa: BLE001 - an unreadable file is a unit to redo
        return False


def build_tables(specs: list[UnitSpec], out_dir: Path, config: StudyConfig) -> StudyTables:
    """The study's tables from its unit files (plan order), not from memory."""
    units_dir = out_dir / UNITS_DIR
    results = []
    for spec in specs:
        path = unit_path(units_dir, spec.unit_id)
        if path.is_file():
            results.append(load_unit(path))
        else:
            meta = _identity_meta(spec)
            meta["error"] = "not run (the study was interrupted; run again with --resume)"
            results.append(UnitResult(unit_id=spec.unit_id, status="missing", meta=meta))
    # Cross-trial offset policies: calibration units set the others' offsets.
    results = apply_offset_policy(results, config.alignment)
    frames = frames_table(results)
    scored = scored_frames(frames)  # statistics never see the estimate-only rows
    return StudyTables(
        frames=frames,
        trials=trials_table(results),
        summary=summary_table(scored),
        comparisons=comparison_table(scored, list(config.comparisons)),
        diagnostics=diagnostics_table(results),
    )


def write_plan(specs: list[UnitSpec], out_dir: Path) -> None:
    """``OUT/plan.json``: every unit id with its trial, estimator and seed."""
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = [
        {"unit": s.unit_id, "trial": s.trial.id, "estimator": s.estimator.label, "seed": s.seed}
        for s in specs
    ]
    (out_dir / "plan.json").write_text(json.dumps(doc, indent=1) + "\n")


def run_study(
    config: StudyConfig,
    resume: bool = False,
    executor: ExecutorSettings | None = None,
    progress: Callable[[Progress], None] | None = None,
    force: bool = False,
) -> StudyOutcome:
    """Run a study's units and build its tables (plan, units, tables; nothing rendered).

    :func:`jointbench.evaluation.pipeline.run_study` also writes the tables, figures and
    report.

    Parameters
    ----------
    config : StudyConfig
    resume : bool
        Skip units whose files already hold a successful result.
    executor : ExecutorSettings, optional
        Overrides the config's.
    progress : callable, optional
        Called with a :class:`Progress` after each unit.
    force : bool
        Take the output folder even if it holds something else (its jointbench outputs
        are removed first); see :mod:`.outdir`.

    Raises
    ------
    OutputFolderError
        The output folder is in use, or holds something else (:func:`.outdir.claim`).
    """

    out_dir = Path(config.output.dir)
    fold_models = crossval.train_folds(config)  # [training]: one model per held-out subject
    specs = plan(config, fold_models)
    # the folder is this study's (lock + marker) while it is written
    with outdir.study_folder(
        out_dir,
        [s.unit_id for s in specs],
        config.name,
        resume=resume,
        force=force,
        own=[config.path] if config.path else [],
    ):
        ex = make_executor(executor or config.executor)  # fails before anything is written
        # Each fold's model file is written before any unit runs.
        crossval.write_folds(fold_models, out_dir)
        write_plan(specs, out_dir)
        ran, skipped = run_units(specs, out_dir, ex, resume, progress)
        tables = build_tables(specs, out_dir, config)
    failed = int(np.sum(tables.trials["status"] != "ok")) if len(tables.trials) else 0
    return StudyOutcome(
        total=len(specs),
        ran=ran,
        skipped=skipped,
        failed=failed,
        out_dir=out_dir,
        tables=tables,
        specs=specs,
    )
