"""The study's output folder: tables, provenance, figures and ``report.md``.

:func:`write_study` writes what a finished study produced; :func:`render` (re)draws the
figures and ``report.md`` from the saved tables alone, so ``jointbench report DIR``
re-renders a study without running anything.

Output folder::

    frames.csv          per-frame long form (trial, estimator, params, seed, side, joint,
                        component, frame, time, scored, estimate, gold, error, lower,
                        upper; degrees; full precision). ``scored = false`` rows are
                        estimate-only angles of joints the gold does not score (gold and
                        error empty); no statistic reads them
                        (:func:`jointbench.evaluation.studies.results.scored_frames`).
                        Angles wrapped to each joint's anatomical range.
                        frames.csv.gz or frames.parquet instead, by
                        output.frames_format (:mod:`jointbench.evaluation.studies.frames_io`)
    summary.csv         mean, p25, p75, n of |error| per estimator × exercise × side ×
                        joint × component (exercise "all" = all measures)
    comparisons.csv     Δ per (baseline, estimator) × exercise × side × joint × component,
                        with the Wilcoxon statistic (z) and p-value
    trials.csv          one row per unit: status, error, lag, offsets, timing, diagnostics
    diagnostics.csv     per-frame numeric estimator diagnostics, long form (trial,
                        estimator, params, seed, frame, time, key, value)
    repetitions.csv     mean |error| per trial × estimator × seed × side × joint ×
                        component (degrees)
    verdict.csv, subjects.csv, agreement.csv, effects.csv, clinical.csv, spm.csv ...
                        the derived tables of :mod:`jointbench.evaluation.studies.analysis`
                        (computed before rendering; ``jointbench report DIR`` recomputes
                        them from the saved tables)
    provenance.json     resolved config, seeds, package versions, git commit
    config.resolved.toml  the config as run (re-runnable)
    figures/*.png       Figure 2 and 3 analogues, timeseries/<trial>.png
    mot/<unit>.mot      OpenSim motion files of every estimated angle (output.mot)
    units/<unit>.npz    each unit's result (what --resume reuses)
    report.md
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from jointbench.evaluation.reporting import coverage_md, provenance, verdict_md
from jointbench.evaluation.reporting import figures as plots
from jointbench.evaluation.reporting.verdict_md import num, pval
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.studies import analysis, forkjoin, frames_io, results
from jointbench.evaluation.studies.analysis import (
    DIAGNOSTICS_FILE,
    DIAGNOSTICS_TEXT,
    TABLE_FILES,
    TEXT_COLUMNS,
    read_tables,
)
from jointbench.evaluation.tables import Table
from jointbench.types.errors import ReportError

if TYPE_CHECKING:
    from jointbench.evaluation.studies.config import StudyConfig
    from jointbench.evaluation.studies.runner import StudyTables
    from jointbench.evaluation.studies.units import UnitSpec

#: The paper's Table 2 columns: (joint, component, who) with who = baseline, estimator or delta.
TABLE2_COLUMNS = (
    ("hip", "flexion", "Hip flex."),
    ("hip", "abduction", "Hip abd."),
    ("hip", "rotation", "Hip rot."),
    ("hip", "module", "Δε hip"),
    ("knee", "flexion", "Knee flex."),
    ("knee", "module", "Δε knee"),
)


REPETITIONS_FILE = analysis.DERIVED_FILES["repetitions"]
REPETITIONS_TEXT = analysis.DERIVED_TEXT["repetitions"]
__all__ = ["DIAGNOSTICS_FILE", "DIAGNOSTICS_TEXT", "TABLE_FILES", "TEXT_COLUMNS", "read_tables"]


# --- writing a finished study --------------------------------------------------------------


def write_study(
    out_dir: Path, config: StudyConfig, tables: StudyTables, specs: Sequence[UnitSpec]
) -> Path:
    """Write tables, provenance, .mot files, figures and report of a finished study."""
    from jointbench.evaluation.studies.config import to_toml

    out_dir.mkdir(parents=True, exist_ok=True)
    if config.output.frames:
        frames_io.write_frames(tables.frames, out_dir, config.output.frames_format)
    for name in ("summary", "comparisons", "trials"):
        getattr(tables, name).to_csv(out_dir / TABLE_FILES[name])
    if tables.diagnostics is not None:
        tables.diagnostics.to_csv(out_dir / DIAGNOSTICS_FILE)
    prov = provenance.collect(config.path, config.seeds)
    prov["study"] = config.name
    prov["resolved_config"] = config.resolved
    prov["alignment_note"] = _alignment_note(config)
    prov["gold_kinds"] = _gold_kinds(tables.trials)
    prov["gold_conventions"] = _gold_conventions(tables.trials)
    (out_dir / "provenance.json").write_text(json.dumps(prov, indent=1, default=str) + "\n")
    (out_dir / "config.resolved.toml").write_text(
        f"# {config.name}: the study config as run (jointbench study this-file)\n"
        + to_toml(config.resolved)
    )
    if config.output.mot:
        _write_mot_files(out_dir, specs)
    # Analysis and figures see the scored rows only (frames.csv keeps every estimate).
    frames = results.scored_frames(tables.frames) if len(tables.frames) else None
    # The small tables as saved (6 significant digits), as `jointbench report DIR` reads
    # them: the study's derived tables are then the ones a re-render writes (from memory,
    # a mean diagnostic in estimators.csv differed in its last digit).
    saved = {
        name: Table.read_csv(out_dir / TABLE_FILES[name], text=analysis.TEXT_COLUMNS[name])
        for name in ("trials", "comparisons")
    }
    derived = analysis.analyse(
        frames,
        saved["trials"],
        saved["comparisons"],
        analysis.read_diagnostics(out_dir) if tables.diagnostics is not None else None,
        *analysis.settings(config.resolved),
    )
    analysis.write_derived(out_dir, derived)
    return render(out_dir, frames)


def _write_mot_files(out_dir: Path, specs: Sequence[UnitSpec]) -> None:
    from jointbench.evaluation.reporting.export import write_mot
    from jointbench.evaluation.studies.units import load_unit, unit_path

    for spec in specs:
        path = unit_path(out_dir / "units", spec.unit_id)
        if not path.is_file():
            continue
        result = load_unit(path)
        if result.ok:
            write_mot(
                out_dir / "mot" / f"{spec.unit_id}.mot",
                result.time,
                result.states,
                name=f"{spec.trial.id} {spec.estimator.label}",
            )


def _alignment_note(config: StudyConfig) -> str:
    a = config.alignment
    lag = (
        "no lag estimated (one clock)"
        if a.lag == "none"
        else f"lag by cross-correlation of {a.angle} ({a.reference} reference) within "
        f"±{a.max_lag_s:g} s"
    )
    cal_frames = (
        f"its first {a.calibration_frames} frames" if a.calibration_frames else "all frames"
    )
    offset = {
        "none": "no offset removed",
        "first-frames": f"offset: mean error over the first {a.offset_frames} scored frames",
        "scored-mean-shape-only": "offset: mean error over the whole scored trial (shapes only)",
        "calibration-repetition": (
            f"offset: set per subject × exercise by repetition {a.calibration_repetition}"
            f" ({cal_frames}), which is excluded from every table"
        ),
        "static-trial": (
            f"offset: set per subject by its static trial (exercise {a.static_exercise!r}),"
            " excluded from every table"
        ),
    }[a.offset]
    return f"{lag}; {offset}"


def _gold_kinds(trials: Table) -> list[str]:
    """What the gold standards gave: ``rotations`` and/or ``angles``."""
    kinds = set(trials["gold_kind"].tolist()) if "gold_kind" in trials else set()
    return sorted(k for k in kinds if isinstance(k, str) and k)


def _gold_conventions(trials: Table) -> list[str]:
    """The angle conventions the scored units' gold standards declared, sorted."""
    if "gold_convention" not in trials or len(trials) == 0:
        return []
    ok = trials["status"] == "ok"
    names = set(trials["gold_convention"][ok].tolist())
    return sorted(n for n in names if isinstance(n, str) and n)


# --- reading back -----------------------------------------------------------------


def read_provenance(out_dir: Path) -> dict[str, Any]:
    path = Path(out_dir) / "provenance.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ReportError(f"{path}: not valid JSON ({e})") from None


# --- rendering ----------------------------------------------------------------------


def render_folder(out_dir: Path, workers: int | None = None) -> Path:
    """Re-render a study folder: its derived tables from the saved ones, then its figures
    and ``report.md`` (what ``jointbench report DIR`` runs).

    The analysis (:func:`~jointbench.evaluation.studies.analysis.analyse_and_write`)
    comes first and writes every table the report shows; the time-series figures, which
    need only the per-frame table, are drawn beside its first round rather than after
    it, so that both cores stay busy (the same files either way: :func:`render` draws
    them otherwise).

    Parameters
    ----------
    out_dir : Path
    workers : int, optional
        Processes in all, this one included (as :func:`render`); 1: this one only.

    Returns
    -------
    Path
        The report written.

    Raises
    ------
    jointbench.evaluation.studies.analysis.StudyFolderError
        The folder lacks a saved table or one does not parse.
    """
    out_dir = Path(out_dir)
    # The per-frame table is read once, for the analysis and the figures alike.
    frames = analysis.read_tables(out_dir)["frames"]
    try:
        output = read_provenance(out_dir).get("resolved_config", {}).get("output", {})
    except ReportError:
        output = {"figures": False}  # render reports the broken file, after the analysis
    early = timeseries_jobs(out_dir, frames, output) if output.get("figures", True) else []
    with plots.reusing_figures():  # each process draws its next time series on the last
        _tables, paths = analysis.analyse_and_write(
            out_dir, frames, workers, alongside=[partial(_collected, job.draw) for job in early]
        )
    drawn = {job.title: path for job, path in zip(early, paths, strict=True)}
    return render(out_dir, frames, workers, drawn=drawn)


def _collected(job: Callable[[], Path | None]) -> Path | None:
    """A figure job with one young-generation collection (:func:`plots.collected_per_figure`)."""
    with plots.collected_per_figure():
        return job()


def render(
    out_dir: Path,
    frames: Table | None = None,
    workers: int | None = None,
    drawn: Mapping[str, Path | None] | None = None,
) -> Path:
    """Draw the figures and write ``report.md`` from the saved tables of ``out_dir``.

    Reads tables and draws, nothing else: every number shown is in a table of the
    folder, computed beforehand (:mod:`jointbench.evaluation.studies.analysis`;
    ``jointbench report DIR`` runs that analysis first).

    Parameters
    ----------
    out_dir : Path
    frames : Table, optional
        The per-frame table if already in memory (else read from the folder's per-frame
        file, whichever its format); only the time-series figures use it.
    workers : int, optional
        Processes drawing the figures, this one included (default
        :func:`~jointbench.evaluation.studies.forkjoin.default_workers`: the usable
        cores, at most 2); 1 draws them one after another here. The files are the same
        either way.
    drawn : mapping, optional
        Figures drawn already, by their title in ``report.md``: the path each job
        returned (None: nothing to draw). Their jobs are not run again.
    """
    out_dir = Path(out_dir)
    saved = read_tables(out_dir, with_frames=frames is None)
    if frames is None:
        frames = saved["frames"]
    summary, comparisons, trials = saved["summary"], saved["comparisons"], saved["trials"]
    derived = analysis.SavedDerived(out_dir)  # each table read when first drawn
    prov = read_provenance(out_dir)
    output = prov.get("resolved_config", {}).get("output", {})
    draw = output.get("figures", True)
    ess = derived.get("ess")
    jobs = figure_jobs(out_dir, frames, derived, comparisons, output) if draw else []
    if ess is not None and len(ess) and draw:
        jobs.append(
            _figure_job(
                "Effective sample size over time",
                out_dir / "figures" / "ess_over_time.png",
                plots.ess_over_time,
                _ess_series(ess),
            )
        )
    drawn = drawn or {}

    def markdown(paths: Sequence[Path | None]) -> str:
        figures = [
            (job.title, str(Path(path).relative_to(out_dir)))
            for job, path in zip(jobs, paths, strict=True)
            if path
        ]
        extra = _repetitions_md(derived, bool(_pairs(comparisons)))
        extra += _diagnostics_md(ess)
        tables = (summary, comparisons, trials)
        return _markdown(prov, frames, *tables, figures, out_dir, extra, derived)

    # report.md's text is composed here while the helpers draw, listing the file each job
    # is to write; composed again after them if one drew nothing.
    intended = [drawn.get(job.title, job.path) for job in jobs]
    early: list[str] = []
    with plots.collected_per_figure(), plots.reusing_figures():
        # Each figure is drawn from tables alone into its own file: independent jobs,
        # spread over the cores by forked processes (the tables stay in memory).
        done = iter(
            forkjoin.run_jobs(
                [job.draw for job in jobs if job.title not in drawn],
                workers,
                first_here=lambda: early.append(markdown(intended)),
            )
        )
    paths = [drawn[job.title] if job.title in drawn else next(done) for job in jobs]
    text = early[0] if early and paths == intended else markdown(paths)
    path = out_dir / "report.md"
    tmp = path.with_name(".report.md.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def _ess_bins(ess: Table) -> list[str]:
    return [c for c in ess.columns if c.startswith("bin_")]


def _ess_series(ess: Table) -> dict[str, np.ndarray]:
    bins = _ess_bins(ess)
    return {r["estimator"]: np.array([r[b] for b in bins], float) for r in ess.rows()}


def _pairs(comparisons: Table) -> list[tuple[str, str]]:
    return analysis.comparison_pairs(comparisons)


class FigureJob(NamedTuple):
    """A figure to draw, not yet drawn.

    Attributes
    ----------
    title : str
        Its title in report.md.
    path : Path
        The file it writes when it draws (report.md lists it while the job runs).
    draw : callable
        ``() -> Path | None``: draws it into ``path`` and returns ``path``, or returns None
        when there is nothing to draw.
    """

    title: str
    path: Path
    draw: Callable[[], Path | None]


def _figure_job(title: str, path: Path, plot: Callable[..., Path | None], *args: Any) -> FigureJob:
    """The job that draws ``plot(*args, path)``."""
    return FigureJob(title, path, partial(plot, *args, path))


def figure_jobs(
    out_dir: Path,
    frames: Table | None,
    derived: Mapping[str, Table],
    comparisons: Table,
    output: dict,
) -> list[FigureJob]:
    """Every figure of the report, in report order, as jobs not yet run.

    What a figure needs beyond the small tables (its rows of a large table, the large
    derived tables themselves) is selected or read within its job, so that it runs on
    whichever core draws the figure.
    """
    fig_dir = out_dir / "figures"
    jobs: list[FigureJob] = []
    if frames is not None and len(frames) and "figure2_points" in derived:
        # Read here, once, rather than by each process that draws one of these figures.
        derived["figure2_points"]
        for baseline, estimator in _pairs(comparisons):
            jobs.append(
                _figure_job(
                    f"Figure 2 analogue: {estimator} against {baseline}",
                    fig_dir / f"figure2_{plots.slug(estimator)}_vs_{plots.slug(baseline)}.png",
                    _error_scatter,
                    derived,
                    baseline,
                    estimator,
                )
            )
    verdict = derived.get("verdict")
    sweeps = plots.numeric_sweeps(comparisons) if verdict is not None else []
    for baseline, family, parameter in sweeps:
        name = f"figure3_{plots.slug(family)}_{plots.slug(parameter)}_vs_{plots.slug(baseline)}"
        jobs.append(
            _figure_job(
                f"Figure 3 analogue: Δε of {family} against {baseline} by {parameter}",
                fig_dir / f"{name}.png",
                plots.delta_vs_parameter,
                comparisons,
                verdict,
                baseline,
                family,
                parameter,
            )
        )
    points, limits = derived.get("clinical_points"), derived.get("clinical")
    if points is not None and limits is not None and len(points):
        for joint in points.unique("joint"):
            jobs.append(
                _figure_job(
                    f"Bland–Altman: {joint} flexion range of motion",
                    fig_dir / f"bland_altman_{plots.slug(joint)}.png",
                    plots.bland_altman,
                    points,
                    limits,
                    joint,
                )
            )
    ens = derived.get("ensemble")
    for exercise in ens.unique("exercise") if ens is not None and len(ens) else []:
        jobs.append(
            _figure_job(
                f"Ensemble curves: {exercise}",
                fig_dir / f"ensemble_{plots.slug(exercise)}.png",
                plots.ensemble,
                ens,
                exercise,
            )
        )
    spm = derived.get("spm_statistic")
    if spm is not None and len(spm):
        pairs = list(
            dict.fromkeys(zip(spm["baseline"].tolist(), spm["estimator"].tolist(), strict=True))
        )
        for baseline, estimator in pairs:
            jobs.append(
                _figure_job(
                    f"SPM: {estimator} against {baseline}",
                    fig_dir / f"spm_{plots.slug(estimator)}_vs_{plots.slug(baseline)}.png",
                    plots.spm_statistic,
                    spm,
                    baseline,
                    estimator,
                )
            )
    return jobs + timeseries_jobs(out_dir, frames, output)


def timeseries_jobs(out_dir: Path, frames: Table | None, output: dict) -> list[FigureJob]:
    """The report's time-series figures (``output.timeseries`` of them), as jobs not yet
    run: the only figures drawn from the per-frame table alone, none of the derived
    tables (so :func:`render_folder` draws them beside the analysis)."""
    n_series = int(output.get("timeseries", 12))
    if frames is None or not len(frames) or n_series <= 0:
        return []
    jobs: list[FigureJob] = []
    estimators = frames.unique("estimator")
    by_trial = _trial_rows(frames)
    for trial in _spread_trials(frames, by_trial)[:n_series]:
        jobs.append(
            _figure_job(
                f"Time series: {trial}",
                Path(out_dir) / "figures" / "timeseries" / f"{plots.slug(trial)}.png",
                _trial_timeseries,
                frames,
                by_trial[trial],
                trial,
                estimators,
            )
        )
    return jobs


def _error_scatter(
    derived: Mapping[str, Table], baseline: str, estimator: str, path: Path
) -> Path | None:
    """The Figure 2 analogue of one pair, from ``figure2_points.csv`` (read on first use)."""
    points = derived["figure2_points"]
    rows = points.take((points["baseline"] == baseline) & (points["estimator"] == estimator))
    pairs = {
        key: (
            rows["baseline_error"][idx].astype(float),
            rows["estimator_error"][idx].astype(float),
        )
        for key, idx in rows.groups(["side", "joint", "component"])
    }
    return plots.error_scatter(pairs, baseline, estimator, path)


def _trial_timeseries(
    frames: Table, rows: np.ndarray, trial: str, estimators: Sequence[str], path: Path
) -> Path | None:
    """One trial's time-series figure from its rows of the per-frame table."""
    # Each figure gets its trial's rows only: selecting from the whole per-frame table
    # (millions of rows) once per figure cost more than drawing it.
    return plots.trial_timeseries(frames.take(rows), trial, estimators, path)


def _trial_rows(frames: Table) -> dict[str, np.ndarray]:
    """Row indices of each trial (ascending), keyed in order of first appearance.

    One factorisation of the trial column instead of a comparison of every row per trial.
    """
    code = frames.codes(["trial"])
    order = np.argsort(code, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(code[order])) + 1) if len(order) else []
    groups.sort(key=lambda idx: idx[0])
    return {frames["trial"][idx[0]]: idx for idx in groups}


def _spread_trials(frames: Table, by_trial: dict[str, np.ndarray] | None = None) -> list[str]:
    """Trials in round-robin order over exercises (the first of each, then the second...),
    so that a few time-series figures show every exercise.

    ``by_trial`` is :func:`_trial_rows` of ``frames`` if already computed.
    """
    by_trial = _trial_rows(frames) if by_trial is None else by_trial
    by_exercise: dict[str, list[str]] = {}
    exercise = frames["exercise"]
    for trial, idx in by_trial.items():
        by_exercise.setdefault(exercise[idx[0]], []).append(trial)
    out = []
    for k in range(max((len(v) for v in by_exercise.values()), default=0)):
        out += [v[k] for v in by_exercise.values() if k < len(v)]
    return out


# --- markdown ---------------------------------------------------------------------------


def _index(table: Table, keys: Sequence[str]) -> dict[tuple, dict]:
    return {tuple(r[k] for k in keys): r for r in table.rows()}


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def table2(summary: Table, comparisons: Table, baseline: str, estimator: str) -> list[str]:
    """The paper's Table 2 layout for one (baseline, estimator) pair, as markdown lines."""
    s = _index(summary, ["estimator", "exercise", "side", "joint", "component"])
    c = _index(comparisons, ["baseline", "estimator", "exercise", "side", "joint", "component"])
    exercises = [e for e in summary.unique("exercise") if e != "all"] + ["all"]
    header = [""]
    for _joint, comp, title in TABLE2_COLUMNS:
        header += [title] if comp == "module" else [f"{title} {baseline}", f"{title} {estimator}"]
    rows: list[list[str]] = []
    for side in ("right", "left"):
        present = any(k[2] == side for k in s)
        if not present:
            continue
        rows.append([f"**{side.capitalize()}-hand side**"] + [""] * (len(header) - 1))
        for exercise in exercises:
            if not any(k[1] == exercise and k[2] == side for k in s):
                continue
            name = "All measures" if exercise == "all" else exercise
            rows.append([f"*{name}*"] + [""] * (len(header) - 1))
            for stat, delta_stat in (("mean", "mean_delta"), ("p25", "p25"), ("p75", "p75")):
                row = [stat]
                for joint, comp, _title in TABLE2_COLUMNS:
                    if comp == "module":
                        r = c.get((baseline, estimator, exercise, side, joint, comp))
                        row.append(num(r[delta_stat]) if r else "—")
                    else:
                        for who in (baseline, estimator):
                            r = s.get((who, exercise, side, joint, comp))
                            row.append(num(r[stat]) if r else "—")
                rows.append(row)
    return _md_table(header, rows)


def overview_md(summary: Table, side: str) -> list[str]:
    """Per estimator, each shown joint component's mean (p25–p75), then per joint its n.

    ``n`` is per joint (``n hip``, ``n knee``...): frames differ between joints (a joint
    lost by the sensor, a gold standard that lacks one), so one shared count would show
    one joint's number for all. A joint's n is the largest of its shown components'
    (summary.csv has each one's).
    """
    rows = summary.take((summary["exercise"] == "all") & (summary["side"] == side))
    if len(rows) == 0:
        return []
    cols = [(j, c) for j in ("hip", "knee", "shoulder", "elbow") for c in metrics.ERROR_COMPONENTS]
    cols = [jc for jc in cols if not _identically_zero(rows, *jc)]
    joints = list(dict.fromkeys(j for j, _c in cols))
    idx = _index(rows, ["estimator", "joint", "component"])
    out = []
    for est in rows.unique("estimator"):
        cells = [est]
        for joint, comp in cols:
            r = idx.get((est, joint, comp))
            cells.append(f"{num(r['mean'])} ({num(r['p25'])}–{num(r['p75'])})" if r else "—")
        for joint in joints:
            counts = [
                int(idx[(est, j, c)]["n"]) for j, c in cols if j == joint and (est, j, c) in idx
            ]
            cells.append(str(max(counts)) if counts else "—")
        out.append(cells)
    header = ["estimator", *[f"{j} {c}" for j, c in cols], *[f"n {j}" for j in joints]]
    return _md_table(header, out)


def _identically_zero(rows: Table, joint: str, component: str) -> bool:
    """Whether a joint component has nothing to show: absent, never computed (NaN), or an
    error of exactly 0 everywhere (a knee scored against a hinge gold standard has no
    abduction or rotation error)."""
    sel = (rows["joint"] == joint) & (rows["component"] == component)
    if not np.any(sel):
        return True
    cols = [c for c in ("mean", "p25", "p75", "mean_delta") if c in rows.columns]
    values = np.concatenate([rows[c][sel].astype(float) for c in cols])
    values = values[np.isfinite(values)]
    return bool(np.all(values == 0.0))


def _comparisons_md(comparisons: Table) -> list[str]:
    rows = comparisons.take(comparisons["exercise"] == "all") if len(comparisons) else comparisons
    if len(rows):
        keep = np.array(
            [
                not _identically_zero(rows.take(np.array([i])), r["joint"], r["component"])
                for i, r in enumerate(rows.rows())
            ],
            dtype=bool,
        )
        rows = rows.take(keep)
    body = [
        [
            r["baseline"],
            r["estimator"],
            r["side"],
            r["joint"],
            r["component"],
            num(r["mean_delta"]),
            num(r["p25"]),
            num(r["p75"]),
            num(r["se"], 2),
            num(r["statistic"], 2),
            pval(r["p_value"]),
            str(r["n"]),
        ]
        for r in rows.rows()
    ]
    header = [
        "baseline",
        "estimator",
        "side",
        "joint",
        "component",
        "mean Δ",
        "p25",
        "p75",
        "SE",
        "W (z)",
        "P",
        "n",
    ]
    return _md_table(header, body)


def _trials_md(trials: Table, estimators: Table | None) -> list[str]:
    """Per estimator: units, failures, frames/s, mean diagnostics; per trial: lag."""
    lines: list[str] = []
    rows = []
    if estimators is not None:
        diag_cols = [c for c in estimators.columns if c.startswith("diag_")]
        for r in estimators.rows():
            diags = [
                f"{c.removeprefix('diag_').removesuffix('_mean')} {float(r[c]):.3g}"
                for c in diag_cols
                if math.isfinite(float(r[c]))
            ]
            rows.append(
                [
                    r["estimator"],
                    str(r["units"]),
                    str(r["failed"]),
                    num(r["median_frames_per_s"], 0),
                    ", ".join(diags) or "—",
                ]
            )
    lines += _md_table(
        ["estimator", "units", "failed", "median frames/s", "diagnostics (mean per frame)"], rows
    )
    ok = trials.take(trials["status"] == "ok")
    if len(ok) and np.isfinite(ok["lag_corr"].astype(float)).any():
        lines += ["", "Lag of the gold standard per trial (first unit of each trial):", ""]
        lag_rows = []
        for trial in ok.unique("trial"):
            r = ok.take(ok["trial"] == trial)
            lag_rows.append(
                [trial, r["exercise"][0], num(r["lag_s"][0], 3), num(r["lag_corr"][0], 2)]
            )
        lines += _md_table(["trial", "exercise", "lag (s)", "correlation"], lag_rows)
    offset_cols = (
        [c for c in estimators.columns if c.startswith("offset_")] if estimators is not None else []
    )
    if len(ok) and offset_cols:
        means = np.column_stack([estimators[c].astype(float) for c in offset_cols])
        if np.any(np.nan_to_num(means) != 0):
            lines += ["", "Mean offset removed per estimator (degrees):", ""]
            orows = [
                [est, *[num(v) for v in means[i]]]
                for i, est in enumerate(estimators["estimator"].tolist())
                if np.any(estimators["estimator"][i] == ok["estimator"])
            ]
            names = [c.removeprefix("offset_").removesuffix("_deg") for c in offset_cols]
            lines += _md_table(["estimator", *names], orows)
    return lines


def _failures_md(trials: Table) -> list[str]:
    bad = trials.take(trials["status"] != "ok") if len(trials) else trials
    if len(bad) == 0:
        return []
    rows = [
        [r["trial"], r["estimator"], str(r["seed"]), r["status"], str(r["error"]).replace("|", "/")]
        for r in bad.rows()
    ]
    return [
        "## Failures",
        "",
        f"{len(bad)} of {len(trials)} units did not complete:",
        "",
        *_md_table(["trial", "estimator", "seed", "status", "error"], rows),
        "",
    ]


def _markdown(
    prov: dict,
    frames: Table | None,
    summary: Table,
    comparisons: Table,
    trials: Table,
    figures: list[tuple[str, str]],
    out_dir: Path,
    extra: Sequence[str] = (),
    derived: dict[str, Table] | None = None,
) -> str:
    name = prov.get("study", out_dir.name)
    resolved = prov.get("resolved_config", {})
    description = resolved.get("study", {}).get("description", "")
    n_units = len(trials)
    n_failed = int(np.sum(trials["status"] != "ok")) if n_units else 0
    git = prov.get("git", {})
    lines = [f"# Study: {name}", ""]
    if description:
        lines += [description, ""]
    lines += [
        f"{n_units} units (trial × estimator × params × seed), {n_failed} failed. "
        "All angles in degrees. Errors are the error attitude vectors of each estimate "
        "against the gold standard (R_estimate = R_gold·E), as Euler angles of E in the "
        "lower-limb sequence (flexion, abduction, axial rotation) and its module |ε|; "
        "Δε = |ε_baseline| − |ε_estimator| (positive: the estimator is better).",
        "",
    ]
    lines += _failures_md(trials)
    derived = derived or {}
    correction = resolved.get("comparisons", {}).get("correction", "holm")
    lines += verdict_md.verdict_md(derived, correction)
    pairs = _pairs(comparisons)
    if pairs:
        lines += [
            "## Table 2 layout",
            "",
            "Mean, 25th and 75th percentile of the absolute errors, and of Δε, per "
            "exercise and for all measures together, as in De Rosario et al. (2014), "
            "Table 2. One table per (baseline, estimator) pair.",
            "",
        ]
        for baseline, estimator in pairs:
            lines += [f"### {estimator} against {baseline}", ""]
            lines += table2(summary, comparisons, baseline, estimator) + [""]
    lines += [
        "## All estimators, all measures",
        "",
        "Mean absolute error (25th–75th percentile) over every exercise; n: scored "
        "frames of each joint.",
        "",
    ]
    for side in ("right", "left"):
        overview = overview_md(summary, side)
        if overview:
            lines += [f"**{side.capitalize()}-hand side**", "", *overview, ""]
    if pairs:
        lines += [
            "## Per-frame comparisons, as in the paper (frames are not independent)",
            "",
            "Not the verdict: kept to reproduce De Rosario et al. (2014). "
            "Δ of the absolute error per instant (component `module`: the paper's Δε), "
            "its mean, quartiles and standard error, and the Wilcoxon signed-rank test "
            "on it. W is the normal-approximation z of the sum of positive ranks "
            '(`scipy.stats.wilcoxon(delta, method="approx")`, zeros dropped, no '
            "continuity correction), positive when the estimator is better; P is "
            "two-sided. Instants of one trial are not independent, so P, like the "
            "paper's, overstates the evidence. Per exercise: comparisons.csv.",
            "",
        ]
        lines += _comparisons_md(comparisons) + [""]
    lines += verdict_md.methods_md(derived)
    lines += verdict_md.agreement_md(derived)
    lines += verdict_md.clinical_md(derived)
    lines += verdict_md.spm_md(derived)
    lines += coverage_md.coverage_md(derived)
    if figures:
        lines += ["## Figures", ""]
        for title, rel in figures:
            lines += [f"**{title}**", "", f"![{title}]({rel})", ""]
    elif frames is None:
        lines += [
            "## Figures",
            "",
            "frames.csv was not written (output.frames = false): no per-frame figures.",
            "",
        ]
    lines += list(extra)
    estimators = derived.get("estimators")
    lines += ["## Trials", "", *_trials_md(trials, estimators), ""] if n_units else []
    lines += method_md(prov)
    lines += ["## Provenance", ""]
    lines += [
        f"- config file: `{prov.get('config_file', '?')}`",
        f"- command: `{prov.get('command', '?')}`",
        f"- created: {prov.get('created', '?')}",
        f"- seeds: {prov.get('seeds', '?')}",
        f"- git commit: `{git.get('commit', 'unknown')}`"
        + (" (with local changes)" if git.get("dirty") else ""),
        "- versions: " + ", ".join(f"{k} {v}" for k, v in prov.get("versions", {}).items()),
        f"- machine: {prov.get('machine', {}).get('platform', '?')}",
        "",
    ]
    if resolved:
        from jointbench.evaluation.studies.config import to_toml

        lines += ["Config as resolved:", "", "```toml", to_toml(resolved).rstrip(), "```", ""]
    return "\n".join(lines)


#: What each gold kind is, as the Method section says it.
_GOLD_KIND_TEXT = {
    "rotations": (
        "full joint rotations: error components are the Z-X'-Y'' Cardan angles of "
        "E = R_goldᵀ R_estimate (left side mirrored), the module |ε| its angle"
    ),
    "angles": (
        "anatomical angles only: each component is the estimated angle minus the gold "
        "angle (shortest difference), the module that of the rotation rebuilt from the "
        "three gold angles"
    ),
}


def gold_source(resolved: dict) -> str:
    """Where a study's gold standard came from, in words, from its resolved config."""
    data = resolved.get("data", {})
    source = data.get("source")
    if source == "ui-prmd":
        if data.get("gold", "plug-in-gait") == "markers":
            return (
                "UI-PRMD's Vicon markers through the model's own kinematic chain "
                "(data.gold = markers; docs/marker-gold.md)"
            )
        return "UI-PRMD's Vicon Plug-in-Gait angle files (data.gold = plug-in-gait)"
    if source == "csv":
        return (
            "the lab's own gold files (data.trials), each in the convention it declares "
            "(a CSV's `# convention:` line, `jointbench` if none; docs/own-data.md)"
        )
    if source == "synthetic":
        return "the synthetic generator's true joint rotations"
    return "not recorded"


def gold_conventions(prov: dict) -> list[str]:
    """The angle conventions the gold standards declared (``provenance.json``).

    A folder written before they were recorded falls back on what its config implies:
    UI-PRMD's Plug-in-Gait files declare ``plug-in-gait``; otherwise none is known (empty).
    """
    if "gold_conventions" in prov:
        return [str(c) for c in prov["gold_conventions"]]
    data = prov.get("resolved_config", {}).get("data", {})
    if data.get("source") == "ui-prmd" and data.get("gold", "plug-in-gait") == "plug-in-gait":
        return ["plug-in-gait"]
    return []


def method_md(prov: dict) -> list[str]:
    """The report's Method section, from what the data declared (``provenance.json``).

    The gold standard's kind (rotations or angles), its source and the angle convention
    its files declared (``gold_conventions``: a trial's ``GoldStandard.convention``, listed
    per unit in trials.csv) decide the text: a convention is described only when the data
    declared it, so Plug-in-Gait is never described for gold that is not Plug-in-Gait.
    """
    resolved = prov.get("resolved_config", {})
    lines = ["## Method", ""]
    if prov.get("alignment_note"):
        lines += [f"- Alignment: {prov['alignment_note']}."]
    kinds = [k for k in prov.get("gold_kinds", []) if k in _GOLD_KIND_TEXT]
    lines.append(f"- Gold standard: {gold_source(resolved)}.")
    for kind in kinds:
        lines.append(f"- Gold {_GOLD_KIND_TEXT[kind]}.")
    if "angles" in kinds:
        declared = gold_conventions(prov)
        for name in declared:
            conv = metrics.GOLD_CONVENTIONS.get(name)
            if conv is None:
                lines.append(f"- Gold convention `{name}` (declared by the data): unknown.")
            elif name == "jointbench":
                lines.append(
                    "- Gold convention `jointbench` (declared by the data): the angles are "
                    f"in jointbench's own convention and compared as given ({conv.note})"
                )
            else:
                lines.append(f"- Gold convention `{name}` (declared by the data): {conv.note}")
        if not declared:
            lines.append(
                "- Gold convention: not recorded in this folder (written before it was); "
                "see the gold files."
            )
        partial = [
            n
            for n in declared
            if n in metrics.GOLD_CONVENTIONS
            and not all(all(v) for v in metrics.GOLD_CONVENTIONS[n].verified.values())
        ]
        if partial:
            unverified = resolved.get("scoring", {}).get("unverified")
            lines.append(
                f"- Unverified gold components ({', '.join(f'`{n}`' for n in partial)}) were "
                + ("compared as given." if unverified else "left out (scoring.unverified = false).")
            )
    lines += _noise_md(resolved)
    lines.append(
        "- Summaries: mean and percentiles (linear interpolation) over finite values; "
        "frames without an estimate or a gold value are left out (n counts the rest)."
    )
    return [*lines, ""]


#: How a fold's Σy was trained (``[training] obs_source``).
_OBS_SOURCE_TEXT = {
    "static": "Σy from static frames, as the paper",
    "motion-markers": "Σy from motion residuals against the marker joint centres",
}


def _noise_md(resolved: dict) -> list[str]:
    """Which noise model (Σθ, Σy) each estimator ran with: a reviewer asks what was
    trained on which subjects."""
    model = resolved.get("noise", {}).get("model", "paper")
    default = "De Rosario et al. (2014), Table 1" if model == "paper" else f"`{model}`"
    own = {
        e.get("label", e.get("name")): e["noise"]
        for e in resolved.get("estimators", [])
        if e.get("noise") and e.get("noise") != model
    }
    if not own:
        return [f"- Noise model of every filter: {default}."]
    lines = [f"- Noise model: {default}, except:"]
    training = resolved.get("training", {})
    for label, noise in own.items():
        if noise == "trained":
            source = _OBS_SOURCE_TEXT.get(training.get("obs_source"), training.get("obs_source"))
            lines.append(
                f"  - {label}: trained {training.get('scheme', '?')}: on each trial, the model "
                f"trained on the other subjects' recordings only ({source}; "
                "training/fold-<subject>/noise.toml)."
            )
        else:
            lines.append(f"  - {label}: `{noise}`.")
    return lines


# --- per-repetition errors and particle-filter diagnostics -------------------------------


def _repetitions_md(derived: dict[str, Table], has_pairs: bool) -> list[str]:
    lines = ["## Per-repetition errors", ""]
    means = derived.get("repetition_means")
    if derived.get("repetitions") is None or means is None or len(derived["repetitions"]) == 0:
        return [*lines, "frames.csv was not written: no per-repetition errors.", ""]
    lines += [
        "Mean absolute flexion error (degrees) per repetition (trial), both sides and all "
        "seeds pooled within a repetition, then averaged over repetitions; the rest of "
        "the components per side: repetitions.csv. Superseded by the verdict above: "
        "the Wilcoxon test below pools trials of every subject and exercise as if they "
        "were independent repetitions (with one trial per exercise, its n counts "
        "exercises).",
        "",
    ]
    rows = [
        [r["estimator"], num(r["hip_flexion"]), num(r["knee_flexion"]), str(r["repetitions"])]
        for r in means.rows()
    ]
    lines += _md_table(["estimator", "hip flexion", "knee flexion", "repetitions"], rows)
    tests = derived.get("repetition_tests")
    if has_pairs and tests is not None:
        lines += [
            "",
            "Paired Wilcoxon signed-rank test of the per-repetition flexion MAE "
            "(`scipy.stats.wilcoxon(baseline, estimator)`, two-sided; n = repetitions, "
            "not frames, so unlike the per-instant test above it does not treat the "
            "frames of a trial as independent). Δ = mean baseline MAE − mean estimator "
            "MAE (positive: the estimator is better).",
            "",
        ]
        body = [
            [
                r["baseline"],
                r["estimator"],
                f"{r['joint']} {r['component']}",
                num(r["mae_baseline"]),
                num(r["mae_estimator"]),
                num(r["delta"]),
                num(r["statistic"], 1),
                pval(r["p_value"]),
                str(r["n"]),
            ]
            for r in tests.rows()
        ]
        header = ["baseline", "estimator", "angle", "MAE baseline", "MAE estimator", "Δ"]
        lines += _md_table([*header, "W", "P", "n"], body)
    return [*lines, ""]


def _diagnostics_md(ess: Table | None) -> list[str]:
    lines = ["## Particle filter diagnostics", ""]
    if ess is None:
        return [
            *lines,
            "No diagnostics.csv and no unit files in this folder: no per-frame diagnostics.",
            "",
        ]
    if len(ess) == 0:
        return [*lines, "No estimator in this study reports an effective sample size.", ""]
    bins = _ess_bins(ess)
    lines += [
        f"Mean effective sample size (ESS) per tenth of the trial (each unit's frames cut "
        f"into {len(bins)} equal parts, averaged within each, then over units), its mean over "
        "the whole trial, and the run speed (frames per second of the estimator's run, "
        "mean over its successful units in trials.csv).",
        "",
    ]
    rows = [
        [
            r["estimator"],
            *[num(r[b]) for b in bins],
            num(r["mean"]),
            num(r["particles"], 0),
            num(100 * float(r["ess_fraction"]), 1) if "ess_fraction" in ess else "—",
            num(r["frames_per_s"], 0),
            str(r["units"]),
        ]
        for r in ess.rows()
    ]
    header = [
        "estimator",
        *[f"{b + 1}/{len(bins)}" for b in range(len(bins))],
        "mean",
        "particles",
        "ESS % of particles",
        "frames/s",
        "units",
    ]
    lines += _md_table(header, rows)
    if "ess_fraction" in ess:
        low = [
            r["estimator"]
            for r in ess.rows()
            if math.isfinite(float(r["ess_fraction"])) and float(r["ess_fraction"]) < 0.1
        ]
        if low:
            lines += [
                "",
                f"**Note:** the mean ESS is below 10% of the particle count for "
                f"{', '.join(low)}: the weights are degenerate and the filter's estimate "
                "rests on a few particles.",
            ]
    return [*lines, ""]
