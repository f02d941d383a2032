"""Every derived table of a study output folder, computed before anything is rendered.

The study's primary tables (``frames``, ``summary``, ``comparisons``, ``trials``,
``diagnostics``) come from the unit files (:mod:`.runner`). Everything the report shows
beyond them is computed here and saved as CSV next to them, so that
:func:`jointbench.evaluation.reporting.report.render` only reads tables and draws:

    repetitions.csv         mean |error| per trial × estimator × seed × side × joint × component
    repetition_means.csv    per estimator, the mean over repetitions of hip and knee flexion MAE
    repetition_tests.csv    Wilcoxon signed-rank tests of per-repetition flexion MAE per pair
    figure2_points.csv      matched instants of each pair for the Figure 2 scatter (subsampled)
    ess.csv                 effective sample size over normalised time, per estimator label
    estimators.csv          per estimator: units, failures, speed, mean diagnostics, offsets
    repetition_metrics.csv  per unit × side × joint × component: MAE, RMSE, bias, SD,
                            precision, Pearson r, CMC, ROM and peak-angle errors
    subjects.csv            subject × estimator × joint × component: those metrics, seeds
                            averaged (Monte Carlo SE), sides and repetitions averaged
    agreement.csv           estimator × joint × component: mean and SD over subjects
    verdict.csv             pair × joint × component × method: the subject-level verdict
    effects.csv             pair × joint × component: mean Δ with CI, Cohen's dz,
                            rank-biserial correlation
    design.csv              subjects, exercises, repetitions, frames, estimators, seeds
    clinical_points.csv     per repetition × side: gold and estimated ROM and peak angle
    clinical.csv            Bland–Altman (repeated measures, subject-bootstrap CIs) and
                            ICC(A,1) of ROM and peak angle per estimator × angle
    curves.csv              flexion per repetition normalised to 101 points, seeds averaged
    ensemble.csv            mean ± SD of those curves per exercise × side × joint
    spm.csv, spm_statistic.csv  SPM1D paired t tests of |error| curves per pair × joint
    coverage.csv            per filter × joint × component × subject (and "all"): the
                            fraction of scored frames whose gold angle is inside the
                            filter's 90% interval, and the intervals' mean width

:func:`analyse_folder` rebuilds them from a folder's saved tables (and ``diagnostics.csv``
from its unit files when an older folder lacks it), which is what ``jointbench report
DIR`` runs before rendering.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from functools import partial
from pathlib import Path

from jointbench.evaluation.scoring import clinical, coverage, curves, stats, verdict
from jointbench.evaluation.studies import forkjoin, frames_io, outdir, results
from jointbench.evaluation.studies.outdir import DERIVED_FILES
from jointbench.evaluation.tables import Table, frozen_heap
from jointbench.types.errors import ReportError

#: Derived table name -> file name.
DIAGNOSTICS_FILE = "diagnostics.csv"
#: Per table, the columns that stay text when read back.
DERIVED_TEXT: dict[str, tuple[str, ...]] = {
    "repetitions": tuple(k for k in results.REPETITION_KEYS if k != "seed"),
    "repetition_means": ("estimator",),
    "repetition_tests": ("baseline", "estimator", "joint", "component"),
    "figure2_points": ("baseline", "estimator", "side", "joint", "component"),
    "ess": ("estimator", "params"),
    "estimators": ("estimator",),
    "repetition_metrics": (*results.REPETITION_KEYS[:6], "side", "joint", "component"),
    "subjects": ("subject", "estimator", "family", "params", "joint", "component"),
    "agreement": ("estimator", "family", "params", "joint", "component"),
    "verdict": ("baseline", "estimator", "joint", "component", "unit", "method"),
    "effects": ("baseline", "estimator", "joint", "component"),
    "design": (),
    "clinical_points": ("estimator", "subject", "trial", "side", "joint", "component", "parameter"),
    "clinical": ("estimator", "joint", "component", "parameter"),
    "curves": ("trial", "subject", "exercise", "estimator", "side", "joint", "component"),
    "ensemble": ("exercise", "side", "joint", "component", "estimator"),
    "spm": ("baseline", "estimator", "joint", "component", "unit", "clusters"),
    "spm_statistic": ("baseline", "estimator", "joint", "component"),
    "coverage": ("estimator", "joint", "component", "subject"),
}
DIAGNOSTICS_TEXT = ("trial", "estimator", "params", "key")

#: The primary tables every study folder holds (``frames`` only if ``output.frames``, and
#: in the file of its ``output.frames_format``: :data:`.frames_io.FRAMES_FILES`).
TABLE_FILES = {
    "frames": "frames.csv",
    "summary": "summary.csv",
    "comparisons": "comparisons.csv",
    "trials": "trials.csv",
}
_LABELS = ("trial", "subject", "exercise", "estimator", "family", "params")
#: Per table, the columns that stay text when it is read back (``error`` is a number in
#: frames.csv and a message in trials.csv).
TEXT_COLUMNS: dict[str, tuple[str, ...]] = {
    "frames": (*_LABELS, "side", "joint", "component"),
    "summary": (*_LABELS, "side", "joint", "component"),
    "comparisons": ("baseline", *_LABELS, "side", "joint", "component"),
    "trials": (
        "unit",
        *_LABELS,
        "exercise_side",
        "status",
        "error",
        "gold_kind",
        "gold_convention",
    ),
}


class StudyFolderError(ReportError):
    """A folder does not hold a study's saved tables; the message says what is missing."""


#: The columns each saved primary table must have to be read, and the tables whose
#: completeness a study records in its folder's marker (``outdir.record_tables``).
REQUIRED_COLUMNS: dict[str, tuple[str, ...]] = {
    # The per-frame table, in whichever format the folder has it.
    **{
        file: ("estimator", "side", "joint", "component", "error")
        for file in frames_io.FRAMES_FILES.values()
    },
    "summary.csv": ("estimator", "side", "joint", "component"),
    "comparisons.csv": ("baseline", "estimator", "side", "joint", "component"),
    "trials.csv": ("unit", "estimator", "status", "error"),
    DIAGNOSTICS_FILE: ("estimator", "key", "value"),
}
STUDY_TABLE_FILES = tuple(REQUIRED_COLUMNS)
_FRAMES_FILE_NAMES = frozenset(frames_io.FRAMES_FILES.values())


def read_tables(out_dir: Path, with_frames: bool = True) -> dict[str, Table | None]:
    """The saved primary tables of a study folder (``frames`` None if it was not written).

    ``frames`` holds its scored rows only (:func:`.results.scored_frames`): estimate-only
    rows are in ``frames.csv`` for the user, not for any statistic.
    ``with_frames=False`` leaves the per-frame table unread (``frames`` None), for a
    caller that has it in memory already: it is by far the largest.

    Raises
    ------
    StudyFolderError
        No such folder, a required table missing or unreadable.
    OutputFolderError
        A table is incomplete (truncated, rows missing: :func:`.outdir.check_tables`).
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise StudyFolderError(f"{out_dir}: no such folder")
    # Without the per-frame table, its file is not checked either: the caller that has
    # it in memory checked it when it read it (reading 88 MB to count its lines again
    # cost 0.4 s a call).
    required = (
        REQUIRED_COLUMNS
        if with_frames
        else {k: v for k, v in REQUIRED_COLUMNS.items() if k not in _FRAMES_FILE_NAMES}
    )
    outdir.check_tables(out_dir, required)
    found: dict[str, Table | None] = {}
    frames_path = None
    for name, file in TABLE_FILES.items():
        if name == "frames":  # frames.csv, .csv.gz or .parquet: the one reader for all
            path = frames_path = frames_io.find_frames(out_dir) if with_frames else None
            found[name] = None if path is None else frames_io.read_frames(path, TEXT_COLUMNS[name])
            continue
        path = out_dir / file
        if not path.is_file():
            raise StudyFolderError(f"{out_dir}: no {file} (not a study output folder?)")
        try:
            found[name] = Table.read_csv(path, text=TEXT_COLUMNS[name])
        except ValueError as e:
            raise StudyFolderError(str(e)) from None
    if found.get("frames") is not None:
        # Estimate-only rows (joints the gold does not score) stop here: nothing read
        # for analysis or rendering sees them.
        try:
            found["frames"] = results.scored_frames(found["frames"])
        except ValueError as e:
            raise StudyFolderError(f"{frames_path}: {e}") from None
    return found


def comparison_pairs(comparisons: Table) -> list[tuple[str, str]]:
    """The (baseline, estimator) pairs of a comparisons table, in order of first appearance."""
    if len(comparisons) == 0:
        return []
    return list(
        dict.fromkeys(
            zip(comparisons["baseline"].tolist(), comparisons["estimator"].tolist(), strict=True)
        )
    )


def analyse(
    frames: Table | None,
    trials: Table,
    comparisons: Table,
    diagnostics: Table | None,
    correction: str = "holm",
    seed: int = 0,
    particles: dict[str, float] | None = None,
    workers: int | None = None,
) -> dict[str, Table]:
    """The derived tables of a study (see the module doc); absent inputs give no table.

    Parameters
    ----------
    frames : Table or None
        The per-frame table (None: ``output.frames = false``, no per-frame tables); its
        estimate-only rows (``scored = false``) are dropped first
        (:func:`.results.scored_frames`).
    trials, comparisons : Table
    diagnostics : Table or None
        The per-frame diagnostics (None: no ESS table).
    correction : {"holm", "fdr_bh"}
        Multiplicity correction of the verdict (``comparisons.correction``).
    seed : int
        Seed of the subject bootstrap (the study's first seed).
    particles : dict, optional
        Estimator label -> particle count from its config, for labels whose ``params``
        text (overrides and sweeps only) does not name it.
    workers : int, optional
        Processes computing the tables, this one included (default
        :func:`.forkjoin.default_workers`); 1 computes them one after another here.
        The tables are the same either way: the steps run in parallel draw nothing at
        random, or draw from generators of their own.
    """
    with frozen_heap():  # the per-frame table's cells are not revisited by each collection
        tables, _alongside = _analyse(
            frames, trials, comparisons, diagnostics, correction, seed, particles, workers
        )
    return tables


def _analyse(
    frames: Table | None,
    trials: Table,
    comparisons: Table,
    diagnostics: Table | None,
    correction: str,
    seed: int,
    particles: dict[str, float] | None,
    workers: int | None,
    out_dir: Path | None = None,
    alongside: Sequence[Callable[[], object]] = (),
) -> tuple[dict[str, Table], list]:
    """The derived tables, and the results of the ``alongside`` jobs (see
    :func:`analyse_and_write`); with ``out_dir``, every table is also saved there."""
    pairs = comparison_pairs(comparisons)
    if frames is not None:
        frames = results.scored_frames(frames)  # no statistic sees estimate-only rows
    out: dict[str, Table] = {
        "estimators": results.estimator_units_table(trials),
        "design": results.design_table(trials),
    }
    if diagnostics is not None:
        out["ess"] = results.ess_table(diagnostics, trials, particles=particles)
    extra: list = []
    if frames is not None:
        frame_tables, extra = _frame_tables(
            frames, pairs, correction, seed, workers, out_dir, dict(out), alongside
        )
        out.update(frame_tables)
    elif alongside:
        extra = forkjoin.run_jobs(list(alongside), workers)
    out = {name: out[name] for name in _TABLE_ORDER if name in out}
    if out_dir is not None:
        # With the per-frame table, all but the last few were written during the fits.
        rest = out if frames is None else {k: out[k] for k in _AFTER_FITS if k in out}
        _remove_stale(out_dir, out)
        # The last few are small (kB): written here, not worth a fork.
        forkjoin.run_jobs(_write_jobs(out_dir, rest), workers if frames is None else 1)
    return out, extra


def _frame_tables(
    frames: Table,
    pairs: list[tuple[str, str]],
    correction: str,
    seed: int,
    workers: int | None,
    out_dir: Path | None = None,
    ready: Mapping[str, Table] | None = None,
    alongside: Sequence[Callable[[], object]] = (),
) -> tuple[dict[str, Table], list]:
    """The tables derived from the per-frame table, in two rounds of independent steps.

    First the steps that read the per-frame table (each a few tenths of a second to two
    seconds), beside the caller's ``alongside`` jobs; then the statistics on their
    results: the verdict's mixed-model fits (most of the time) with the clinical
    table's bootstrap and ICCs beside them and, with ``out_dir``, the writing of every
    table known by then (the first round's and ``ready``'s). Returns the tables and the
    ``alongside`` results. The tables left to write (:data:`_AFTER_FITS`) are small.
    """
    first = forkjoin.run_jobs(
        [
            partial(_repetition_chain, frames),
            partial(_curve_tables, frames, pairs),
            partial(_repetition_tables, frames, pairs),
            partial(stats.paired_points, frames, pairs),
            partial(coverage.coverage_from_frames, frames),
            *alongside,
        ],
        workers,
        # This process imports the mixed model while the helpers start the round: each
        # process of the next round needs it, and each would import it otherwise.
        first_here=_import_fitting,
    )
    (per_seed, points, pooled_sides), curve_tables, repetition_tables, figure2, cover = first[:5]
    out: dict[str, Table] = dict(repetition_tables)
    out["figure2_points"] = figure2
    out["repetition_metrics"] = per_seed
    out["clinical_points"] = points
    out.update(curve_tables)
    if len(cover):  # no filter in the study: no coverage table
        out["coverage"] = cover
    # Written during the fits, largest first after the clinical table (the longest job).
    writes = [] if out_dir is None else _write_jobs(out_dir, {**(ready or {}), **out})
    # The verdict's fits and the clinical table are independent: one round for both,
    # the clinical table first (its job is the longest).
    clinical_table: list[Table] = []

    def run_fits(fits: list) -> list:
        jobs = [partial(clinical.clinical_table, points, seed), *writes, *fits]
        done = forkjoin.run_jobs(jobs, workers)
        clinical_table.append(done[0])
        return done[1 + len(writes) :]

    out["subjects"] = verdict.subjects_table(pooled_sides)
    out["agreement"] = verdict.pooled_table(out["subjects"])
    out["verdict"], out["effects"] = verdict.verdict_tables(
        pooled_sides, pairs, correction, seed, run=run_fits
    )
    if not clinical_table:  # verdict_tables calls run_fits even with no fit; if it did not
        forkjoin.run_jobs(writes, workers)
        clinical_table.append(clinical.clinical_table(points, seed))
    out["clinical"] = clinical_table[0]
    return out, first[5:]


#: The tables computed after the fits' round (so written after it): all small.
_AFTER_FITS = ("clinical", "subjects", "agreement", "verdict", "effects")

#: The order of :func:`_analyse`'s tables (as they were computed one after another).
_TABLE_ORDER = (
    "estimators",
    "design",
    "repetitions",
    "repetition_means",
    "repetition_tests",
    "figure2_points",
    "repetition_metrics",
    "clinical_points",
    "clinical",
    "subjects",
    "agreement",
    "verdict",
    "effects",
    "curves",
    "ensemble",
    "spm",
    "spm_statistic",
    "coverage",
    "ess",
)


def _import_fitting() -> None:
    """Import the mixed model's module before the fits' fork: each process would, otherwise."""
    import statsmodels.regression.mixed_linear_model  # noqa: F401


def _repetition_chain(frames: Table) -> tuple[Table, Table, Table]:
    """Per-seed repetition metrics, the clinical points and the side-pooled values."""
    per_seed = verdict.repetition_metrics(frames)
    values = verdict.repetition_values(per_seed)
    return per_seed, clinical.clinical_points(values), verdict.side_pooled(values)


def _repetition_tables(frames: Table, pairs: list[tuple[str, str]]) -> dict[str, Table]:
    repetitions = results.repetitions_table(frames)
    return {
        "repetitions": repetitions,
        "repetition_means": stats.repetition_flexion_means(repetitions),
        "repetition_tests": stats.repetition_tests(repetitions, pairs),
    }


def _curve_tables(frames: Table, pairs: list[tuple[str, str]]) -> dict[str, Table]:
    table = curves.curves_table(frames)
    spm, statistic = curves.spm_tables(table, verdict.one_direction(pairs))
    return {
        "curves": table,
        "ensemble": curves.ensemble_table(table),
        "spm": spm,
        "spm_statistic": statistic,
    }


def write_derived(out_dir: Path, tables: dict[str, Table], workers: int | None = None) -> None:
    """Save derived tables; a table not given has its stale file removed.

    ``workers``: processes writing the files, this one included (default
    :func:`.forkjoin.default_workers`); each file is written by one of them, whole.
    """
    _remove_stale(Path(out_dir), tables)
    forkjoin.run_jobs(_write_jobs(out_dir, tables), workers)


def _remove_stale(out_dir: Path, tables: Mapping[str, Table]) -> None:
    """Remove the file of every derived table not in ``tables``."""
    for name, file in DERIVED_FILES.items():
        path = out_dir / file
        if name not in tables and path.is_file():
            path.unlink()  # e.g. frames.csv gone: no per-repetition table from old frames


def _write_jobs(out_dir: Path, tables: Mapping[str, Table]) -> list[Callable[[], None]]:
    """One job per derived table, writing its file; the largest tables first.

    Formatting millions of cells is most of the cost; the largest come first so that
    the small ones fill in around them.
    """
    jobs = [
        partial(tables[name].to_csv, Path(out_dir) / file)
        for name, file in DERIVED_FILES.items()
        if name in tables
    ]
    jobs.sort(key=lambda job: -len(job.func.__self__))
    return jobs


def read_derived(out_dir: Path) -> dict[str, Table]:
    """The derived tables present in a folder (a missing file is simply absent)."""
    return dict(SavedDerived(out_dir))


class SavedDerived(Mapping[str, Table]):
    """The derived tables present in a folder, each read from its file when first asked.

    What :func:`read_derived` returns, for a reader that looks at a few of them: the
    report never reads ``curves.csv`` or ``repetition_metrics.csv``, the largest.

    Raises
    ------
    StudyFolderError
        On access, a table that does not parse.
    """

    def __init__(self, out_dir: Path) -> None:
        self._dir = Path(out_dir)
        self._names = [n for n, f in DERIVED_FILES.items() if (self._dir / f).is_file()]
        self._read: dict[str, Table] = {}

    def __getitem__(self, name: str) -> Table:
        if name not in self._names:
            raise KeyError(name)
        if name not in self._read:
            try:
                self._read[name] = Table.read_csv(
                    self._dir / DERIVED_FILES[name], text=DERIVED_TEXT[name]
                )
            except ValueError as e:
                raise StudyFolderError(str(e)) from None
        return self._read[name]

    def __contains__(self, name: object) -> bool:
        return name in self._names  # without reading the file (Mapping's would)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def read_diagnostics(out_dir: Path) -> Table | None:
    """``diagnostics.csv`` of a study folder, built from its unit files if missing.

    A folder written before the table existed has only ``units/*.npz``: the table is then
    built from those (in the order of ``plan.json`` when present) and saved. None when
    there is neither; unreadable unit files are left out rather than failing the analysis.
    """
    out_dir = Path(out_dir)
    path = out_dir / DIAGNOSTICS_FILE
    if path.is_file():
        try:
            return Table.read_csv(path, text=DIAGNOSTICS_TEXT)
        except ValueError:
            pass  # a damaged file is rebuilt from the units below, if they exist
    units_dir = out_dir / "units"
    if not units_dir.is_dir():
        return None
    from jointbench.evaluation.studies.units import UNIT_SUFFIX, load_unit

    loaded = []
    for file in _unit_files_in_plan_order(out_dir, units_dir, UNIT_SUFFIX):
        try:
            loaded.append(load_unit(file))
        except Exception:  # noqa: BLE001 - a bad unit file must not fail the analysis
            continue
    if not loaded:
        return None
    table = results.diagnostics_table(loaded)
    table.to_csv(path)
    return table


def _unit_files_in_plan_order(out_dir: Path, units_dir: Path, suffix: str) -> list[Path]:
    plan_path = out_dir / "plan.json"
    if plan_path.is_file():
        try:
            ids = [entry["unit"] for entry in json.loads(plan_path.read_text())]
            return [p for p in (units_dir / f"{u}{suffix}" for u in ids) if p.is_file()]
        except (json.JSONDecodeError, KeyError, TypeError):
            pass
    return sorted(units_dir.glob(f"*{suffix}"))


def analyse_folder(
    out_dir: Path, frames: Table | None = None, workers: int | None = None
) -> dict[str, Table]:
    """Compute and save the derived tables of a folder from its saved primary tables.

    Parameters
    ----------
    out_dir : Path
    frames : Table, optional
        The per-frame table if already in memory (else read from the folder's per-frame
        file, whichever its format).
    workers : int, optional
        Processes to use, this one included (:func:`analyse`); 1: this one only.

    Raises
    ------
    StudyFolderError
        The folder lacks a primary table or one does not parse.
    """
    return analyse_and_write(out_dir, frames, workers)[0]


def analyse_and_write(
    out_dir: Path,
    frames: Table | None = None,
    workers: int | None = None,
    alongside: Sequence[Callable[[], object]] = (),
) -> tuple[dict[str, Table], list]:
    """:func:`analyse_folder`, with other jobs run beside the analysis' first round.

    The derived tables are computed and written as :func:`analyse_folder` does, each
    file as soon as its table is known: the first round's during the fits' round.
    ``alongside`` are argument-free jobs that need none of the derived tables (the
    report's time-series figures, which read the per-frame table only): they run in the
    first round's processes (:func:`.forkjoin.run_jobs`), so the cores stay busy while
    the analysis' longest steps end.

    Returns
    -------
    tables : dict
        The derived tables, as :func:`analyse_folder`.
    alongside_results : list
        The ``alongside`` jobs' results, in their order.

    Raises
    ------
    StudyFolderError
        The folder lacks a primary table or one does not parse.
    BaseException
        The first failing ``alongside`` job's error (after any failing analysis step's).
    """
    out_dir = Path(out_dir)
    primary = read_tables(out_dir, with_frames=frames is None)
    with frozen_heap():  # the per-frame table's cells are not revisited by each collection
        return _analyse(
            frames if frames is not None else primary.get("frames"),
            primary["trials"],
            primary["comparisons"],
            read_diagnostics(out_dir),
            *settings(_resolved_config(out_dir)),
            workers=workers,
            out_dir=out_dir,
            alongside=alongside,
        )


def settings(resolved: dict) -> tuple[str, int, dict[str, float]]:
    """(multiplicity correction, bootstrap seed, particle count per label) of a resolved
    study config (the arguments of :func:`analyse` after its tables)."""
    correction = resolved.get("comparisons", {}).get("correction", "holm")
    seeds = resolved.get("study", {}).get("seeds", [0]) or [0]
    particles = {}
    for entry in resolved.get("estimators", []):
        value = entry.get("params", {}).get("particles") if isinstance(entry, dict) else None
        if isinstance(value, int | float) and not isinstance(value, bool):
            particles[str(entry.get("label", entry.get("name", "")))] = float(value)
    return str(correction), int(seeds[0]), particles


def _resolved_config(out_dir: Path) -> dict:
    path = Path(out_dir) / "provenance.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text()).get("resolved_config", {})
    except (json.JSONDecodeError, AttributeError):
        return {}
