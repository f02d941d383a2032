"""The study's output folder: tables, provenance, figures and ``report.md``.

:func:`write_study` writes what a finished study produced; :func:`render` (re)draws the
figures and ``report.md`` from the saved tables alone, so ``jointbench report DIR``
re-renders a study without running anything.

Output folder::

    frames.csv          per-frame long form (trial, estimator, params, seed, side, joint,
                        component, frame, time, estimate, gold, error; degrees)
    summary.csv         mean, p25, p75, n of |error| per estimator × exercise × side ×
                        joint × component (exercise "all" = all measures)
    comparisons.csv     Δ per (baseline, estimator) × exercise × side × joint × component,
                        with the Wilcoxon statistic (z) and p-value
    trials.csv          one row per unit: status, error, lag, offsets, timing, diagnostics
    diagnostics.csv     per-frame numeric estimator diagnostics, long form (trial,
                        estimator, params, seed, frame, time, key, value)
    repetitions.csv     mean |error| per trial × estimator × seed × side × joint ×
                        component (degrees; re-derived from frames.csv on every render)
    provenance.json     resolved config, seeds, package versions, git commit
    config.resolved.toml  the config as run (re-runnable)
    figures/*.png       Figure 2 and 3 analogues, timeseries/<trial>.png
    mot/<unit>.mot      OpenSim motion files of the estimated angles (output.mot)
    units/<unit>.npz    each unit's result (what --resume reuses)
    report.md
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jointbench.evaluation.reporting import figures as plots
from jointbench.evaluation.reporting import provenance
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.scoring.stats import pair_errors
from jointbench.evaluation.studies import outdir, results
from jointbench.evaluation.tables import Table
from jointbench.types.errors import ReportError

if TYPE_CHECKING:
    from jointbench.evaluation.studies.config import StudyConfig
    from jointbench.evaluation.studies.runner import StudyTables
    from jointbench.evaluation.studies.units import UnitSpec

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
    "trials": ("unit", *_LABELS, "exercise_side", "status", "error", "gold_kind"),
}
#: The paper's Table 2 columns: (joint, component, who) with who = baseline, estimator or delta.
TABLE2_COLUMNS = (
    ("hip", "flexion", "Hip flex."),
    ("hip", "abduction", "Hip abd."),
    ("hip", "rotation", "Hip rot."),
    ("hip", "module", "Δε hip"),
    ("knee", "flexion", "Knee flex."),
    ("knee", "module", "Δε knee"),
)


#: Tables beyond :data:`TABLE_FILES` that older study folders may lack (never required).
DIAGNOSTICS_FILE = "diagnostics.csv"
REPETITIONS_FILE = "repetitions.csv"
DIAGNOSTICS_TEXT = ("trial", "estimator", "params", "key")
REPETITIONS_TEXT = tuple(k for k in results.REPETITION_KEYS if k != "seed")


# --- writing a finished study --------------------------------------------------------------


def write_study(
    out_dir: Path, config: StudyConfig, tables: StudyTables, specs: Sequence[UnitSpec]
) -> Path:
    """Write tables, provenance, .mot files, figures and report of a finished study."""
    from jointbench.evaluation.studies.config import to_toml

    out_dir.mkdir(parents=True, exist_ok=True)
    if config.output.frames:
        tables.frames.to_csv(out_dir / TABLE_FILES["frames"])
    for name in ("summary", "comparisons", "trials"):
        getattr(tables, name).to_csv(out_dir / TABLE_FILES[name])
    if tables.diagnostics is not None:
        tables.diagnostics.to_csv(out_dir / DIAGNOSTICS_FILE)
    prov = provenance.collect(config.path, config.seeds)
    prov["study"] = config.name
    prov["resolved_config"] = config.resolved
    prov["alignment_note"] = _alignment_note(config)
    prov["gold_kinds"] = _gold_kinds(tables.trials)
    (out_dir / "provenance.json").write_text(json.dumps(prov, indent=1, default=str) + "\n")
    (out_dir / "config.resolved.toml").write_text(
        f"# {config.name}: the study config as run (jointbench study this-file)\n"
        + to_toml(config.resolved)
    )
    if config.output.mot:
        _write_mot_files(out_dir, specs)
    return render(out_dir, tables.frames if len(tables.frames) else None)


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


# --- reading back -----------------------------------------------------------------


#: Issue 17: the columns each saved table must have for the report to read it, and every
#: table whose completeness the study records (``outdir.record_tables``).
REQUIRED_COLUMNS: dict[str, tuple[str, ...]] = {
    "frames.csv": ("estimator", "side", "joint", "component", "error"),
    "summary.csv": ("estimator", "side", "joint", "component"),
    "comparisons.csv": ("baseline", "estimator", "side", "joint", "component"),
    "trials.csv": ("unit", "estimator", "status", "error"),
    DIAGNOSTICS_FILE: ("estimator", "key", "value"),
}
STUDY_TABLE_FILES = tuple(REQUIRED_COLUMNS)


def read_tables(out_dir: Path) -> dict[str, Table | None]:
    """The saved tables of a study folder (``frames`` None if it was not written).

    Raises
    ------
    ReportError
        No such folder, a required table missing or unreadable.
    OutputFolderError
        A table is incomplete (truncated, rows missing; :func:`.outdir.check_tables`).
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ReportError(f"{out_dir}: no such folder")
    outdir.check_tables(out_dir, REQUIRED_COLUMNS)  # issue 17: complete tables only
    found: dict[str, Table | None] = {}
    for name, file in TABLE_FILES.items():
        path = out_dir / file
        if not path.is_file():
            if name == "frames":
                found[name] = None
                continue
            raise ReportError(f"{out_dir}: no {file} (not a study output folder?)")
        try:
            found[name] = Table.read_csv(path, text=TEXT_COLUMNS[name])
        except ValueError as e:
            raise ReportError(str(e)) from None
    return found


def read_provenance(out_dir: Path) -> dict[str, Any]:
    path = Path(out_dir) / "provenance.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ReportError(f"{path}: not valid JSON ({e})") from None


# --- rendering ----------------------------------------------------------------------


def render(out_dir: Path, frames: Table | None = None) -> Path:
    """Draw the figures and write ``report.md`` from the saved tables of ``out_dir``.

    Parameters
    ----------
    out_dir : Path
    frames : Table, optional
        The per-frame table if already in memory (else read from ``frames.csv``).
    """
    out_dir = Path(out_dir)
    saved = read_tables(out_dir)
    if frames is None:
        frames = saved["frames"]
    summary, comparisons, trials = saved["summary"], saved["comparisons"], saved["trials"]
    prov = read_provenance(out_dir)
    output = prov.get("resolved_config", {}).get("output", {})
    figures = (
        _figures(out_dir, frames, comparisons, trials, output)
        if output.get("figures", True)
        else []
    )
    diagnostics = read_diagnostics(out_dir)
    ess = results.diagnostic_over_time(diagnostics, "ess") if diagnostics is not None else {}
    if ess and output.get("figures", True):
        path = plots.ess_over_time(
            {k: v[0] for k, v in ess.items()}, out_dir / "figures" / "ess_over_time.png"
        )
        if path:
            figures.append(("Effective sample size over time", str(path.relative_to(out_dir))))
    repetitions = None
    if frames is not None:
        repetitions = results.repetitions_table(frames)
        repetitions.to_csv(out_dir / REPETITIONS_FILE)
    extra = _repetitions_md(repetitions, _pairs(comparisons))
    extra += _diagnostics_md(diagnostics, ess, trials)
    text = _markdown(prov, frames, summary, comparisons, trials, figures, out_dir, extra)
    path = out_dir / "report.md"
    tmp = path.with_name(".report.md.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def _pairs(comparisons: Table) -> list[tuple[str, str]]:
    if len(comparisons) == 0:
        return []
    return list(
        dict.fromkeys(
            zip(comparisons["baseline"].tolist(), comparisons["estimator"].tolist(), strict=True)
        )
    )


def _figures(
    out_dir: Path, frames: Table | None, comparisons: Table, trials: Table, output: dict
) -> list[tuple[str, str]]:
    """Draw every figure; returns (title, relative path) pairs."""
    fig_dir = out_dir / "figures"
    made: list[tuple[str, str]] = []
    if frames is not None and len(frames):
        for baseline, estimator in _pairs(comparisons):
            pairs = {}
            err_b, err_e, rows = pair_errors(frames, baseline, estimator)
            for key, idx in rows.groups(["side", "joint", "component"]):
                pairs[key] = (err_b[idx], err_e[idx])
            path = plots.error_scatter(
                pairs,
                baseline,
                estimator,
                fig_dir / f"figure2_{plots.slug(estimator)}_vs_{plots.slug(baseline)}.png",
            )
            if path:
                made.append((f"Figure 2 analogue: {estimator} against {baseline}", path))
    for baseline, family, parameter in plots.numeric_sweeps(comparisons):
        path = plots.delta_vs_parameter(
            comparisons,
            baseline,
            family,
            parameter,
            fig_dir
            / f"figure3_{plots.slug(family)}_{plots.slug(parameter)}_vs_{plots.slug(baseline)}.png",
        )
        if path:
            made.append(
                (f"Figure 3 analogue: Δε of {family} against {baseline} by {parameter}", path)
            )
    n_series = int(output.get("timeseries", 12))
    if frames is not None and len(frames) and n_series > 0:
        estimators = frames.unique("estimator")
        for trial in _spread_trials(frames)[:n_series]:
            path = plots.trial_timeseries(
                frames, trial, estimators, fig_dir / "timeseries" / f"{plots.slug(trial)}.png"
            )
            if path:
                made.append((f"Time series: {trial}", path))
    return [(title, str(Path(p).relative_to(out_dir))) for title, p in made]


def _spread_trials(frames: Table) -> list[str]:
    """Trials in round-robin order over exercises (the first of each, then the second...),
    so that a few time-series figures show every exercise."""
    by_exercise: dict[str, list[str]] = {}
    first = frames.take(np.unique(frames["trial"], return_index=True)[1])
    order = np.argsort([frames.unique("trial").index(t) for t in first["trial"]])
    for trial, exercise in zip(first["trial"][order], first["exercise"][order], strict=True):
        by_exercise.setdefault(exercise, []).append(trial)
    out = []
    for k in range(max((len(v) for v in by_exercise.values()), default=0)):
        out += [v[k] for v in by_exercise.values() if k < len(v)]
    return out


# --- markdown ---------------------------------------------------------------------------


def _num(value: Any, digits: int = 1) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    return "—" if not math.isfinite(v) else f"{v:.{digits}f}"


def _p(value: Any) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    if not math.isfinite(v):
        return "—"
    return "<1e-300" if v == 0 else (f"{v:.3f}" if v >= 0.001 else f"{v:.1e}")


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
                        row.append(_num(r[delta_stat]) if r else "—")
                    else:
                        for who in (baseline, estimator):
                            r = s.get((who, exercise, side, joint, comp))
                            row.append(_num(r[stat]) if r else "—")
                rows.append(row)
    return _md_table(header, rows)


def _overview(summary: Table, side: str) -> list[str]:
    rows = summary.take((summary["exercise"] == "all") & (summary["side"] == side))
    if len(rows) == 0:
        return []
    cols = [(j, c) for j in ("hip", "knee", "shoulder", "elbow") for c in metrics.ERROR_COMPONENTS]
    cols = [jc for jc in cols if not _identically_zero(rows, *jc)]
    idx = _index(rows, ["estimator", "joint", "component"])
    out = []
    for est in rows.unique("estimator"):
        cells = [est]
        for joint, comp in cols:
            r = idx.get((est, joint, comp))
            cells.append(f"{_num(r['mean'])} ({_num(r['p25'])}–{_num(r['p75'])})" if r else "—")
        n = max((idx[(est, j, c)]["n"] for j, c in cols if (est, j, c) in idx), default=0)
        out.append([*cells, str(n)])
    return _md_table(["estimator", *[f"{j} {c}" for j, c in cols], "n"], out)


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
            _num(r["mean_delta"]),
            _num(r["p25"]),
            _num(r["p75"]),
            _num(r["se"], 2),
            _num(r["statistic"], 2),
            _p(r["p_value"]),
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


def _trials_md(trials: Table) -> list[str]:
    """Per estimator: units, failures, frames/s, mean diagnostics; per trial: lag."""
    lines: list[str] = []
    diag_cols = [c for c in trials.columns if c.startswith("diag_")]
    rows = []
    for est in trials.unique("estimator"):
        t = trials.take(trials["estimator"] == est)
        ok = t["status"] == "ok"
        fps = t["frames_per_s"][ok].astype(float)
        fps = fps[np.isfinite(fps)] if len(fps) else fps
        diags = []
        for c in diag_cols:
            v = t[c][ok].astype(float)
            if np.isfinite(v).any():
                name = c.removeprefix("diag_").removesuffix("_mean")
                diags.append(f"{name} {np.nanmean(v):.3g}")
        rows.append(
            [
                est,
                str(len(t)),
                str(int((~ok).sum())),
                _num(np.median(fps) if len(fps) else np.nan, 0),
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
                [trial, r["exercise"][0], _num(r["lag_s"][0], 3), _num(r["lag_corr"][0], 2)]
            )
        lines += _md_table(["trial", "exercise", "lag (s)", "correlation"], lag_rows)
    offset_cols = [c for c in trials.columns if c.startswith("offset_")]
    if len(ok) and offset_cols:
        values = np.column_stack([ok[c].astype(float) for c in offset_cols])
        if np.any(np.nan_to_num(values) != 0):
            lines += ["", "Mean offset removed per estimator (degrees):", ""]
            orows = []
            for est in ok.unique("estimator"):
                sel = ok["estimator"] == est
                orows.append(
                    [est, *[_num(np.nanmean(values[sel, i])) for i in range(len(offset_cols))]]
                )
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
        "Mean absolute error (25th–75th percentile) over every exercise.",
        "",
    ]
    for side in ("right", "left"):
        overview = _overview(summary, side)
        if overview:
            lines += [f"**{side.capitalize()}-hand side**", "", *overview, ""]
    if pairs:
        lines += [
            "## Comparisons, all measures",
            "",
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
    lines += ["## Trials", "", *_trials_md(trials), ""] if n_units else []
    lines += _method_md(prov)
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


def _method_md(prov: dict) -> list[str]:
    lines = ["## Method", ""]
    if prov.get("alignment_note"):
        lines += [f"- Alignment: {prov['alignment_note']}."]
    lines += [
        "- Full gold rotations: error components are the Z-X'-Y'' Cardan angles of "
        "E = R_goldᵀ R_estimate (left side mirrored). Gold anatomical angles only: each "
        "component is the estimated angle minus the gold angle (wrapped), the module that "
        "of the rotation rebuilt from the three gold angles.",
        "- Summaries: mean and percentiles (linear interpolation) over finite values; "
        "frames without an estimate or a gold value are left out (n counts the rest).",
    ]
    kinds = prov.get("gold_kinds", [])
    if "angles" in kinds:
        unverified = prov.get("resolved_config", {}).get("scoring", {}).get("unverified")
        for conv in metrics.GOLD_CONVENTIONS.values():
            if conv.name != "jointbench":
                lines.append(f"- Gold convention `{conv.name}`: {conv.note}")
        lines.append(
            "- Unverified gold components were "
            + ("compared as given." if unverified else "left out (scoring.unverified = false).")
        )
    return [*lines, ""]


# --- per-repetition errors and particle-filter diagnostics -------------------------------


def read_diagnostics(out_dir: Path) -> Table | None:
    """``diagnostics.csv`` of a study folder, built from its unit files if missing.

    A folder written before the table existed has only ``units/*.npz``: the table is then
    built from those (in the order of ``plan.json`` when present) and saved. None when
    there is neither; unreadable unit files are left out rather than failing the report.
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

    files = _unit_files_in_plan_order(out_dir, units_dir, UNIT_SUFFIX)
    loaded = []
    for file in files:
        try:
            loaded.append(load_unit(file))
        except Exception:  # noqa: BLE001 - a bad unit file must not fail the report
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


def per_repetition_flexion(repetitions: Table, estimator: str, joint: str) -> dict[str, float]:
    """Flexion MAE of one estimator per trial (repetition), sides and seeds pooled.

    Returns
    -------
    dict
        ``trial -> mean of the trial's per-side, per-seed MAE`` (degrees), in table order.
    """
    rows = repetitions.take(
        (repetitions["estimator"] == estimator)
        & (repetitions["joint"] == joint)
        & (repetitions["component"] == "flexion")
    )
    values: dict[str, list[float]] = {}
    for trial, mae in zip(rows["trial"].tolist(), rows["mae"].astype(float), strict=True):
        values.setdefault(trial, []).append(mae)
    out = {}
    for trial, v in values.items():
        finite = [x for x in v if math.isfinite(x)]
        out[trial] = float(np.mean(finite)) if finite else float("nan")
    return out


def repetition_wilcoxon(
    repetitions: Table, baseline: str, estimator: str, joint: str
) -> tuple[float, float, int, np.ndarray, np.ndarray]:
    """Paired two-sided Wilcoxon signed-rank test of per-repetition flexion MAE.

    Returns
    -------
    statistic, p_value : float
        ``scipy.stats.wilcoxon(baseline, estimator)`` (NaN when it cannot be computed).
    n : int
        Repetitions with a finite value for both.
    baseline_mae, estimator_mae : array, shape (n,)
    """
    import scipy.stats

    b = per_repetition_flexion(repetitions, baseline, joint)
    e = per_repetition_flexion(repetitions, estimator, joint)
    trials = [t for t in b if t in e and math.isfinite(b[t]) and math.isfinite(e[t])]
    xb = np.array([b[t] for t in trials], float)
    xe = np.array([e[t] for t in trials], float)
    stat = p = float("nan")
    if len(trials) >= 2 and np.any(xb != xe):
        res = scipy.stats.wilcoxon(xb, xe, alternative="two-sided")
        stat, p = float(res.statistic), float(res.pvalue)
    return stat, p, len(trials), xb, xe


def _repetitions_md(repetitions: Table | None, pairs: list[tuple[str, str]]) -> list[str]:
    lines = ["## Per-repetition errors", ""]
    if repetitions is None or len(repetitions) == 0:
        return [*lines, "frames.csv was not written: no per-repetition errors.", ""]
    lines += [
        "Mean absolute flexion error (degrees) per repetition (trial), both sides and all "
        "seeds pooled within a repetition, then averaged over repetitions; the rest of "
        "the components per side: repetitions.csv.",
        "",
    ]
    rows = []
    for est in repetitions.unique("estimator"):
        hip = per_repetition_flexion(repetitions, est, "hip")
        knee = per_repetition_flexion(repetitions, est, "knee")
        cells = []
        for values in (hip, knee):
            v = np.array([x for x in values.values() if math.isfinite(x)])
            cells.append(_num(v.mean()) if len(v) else "—")
        rows.append([est, *cells, str(max(len(hip), len(knee)))])
    lines += _md_table(["estimator", "hip flexion", "knee flexion", "repetitions"], rows)
    if pairs:
        lines += [
            "",
            "Paired Wilcoxon signed-rank test of the per-repetition flexion MAE "
            "(`scipy.stats.wilcoxon(baseline, estimator)`, two-sided; n = repetitions, "
            "not frames, so unlike the per-instant test above it does not treat the "
            "frames of a trial as independent). Δ = mean baseline MAE − mean estimator "
            "MAE (positive: the estimator is better).",
            "",
        ]
        body = []
        for baseline, estimator in pairs:
            for joint in ("hip", "knee"):
                stat, p, n, xb, xe = repetition_wilcoxon(repetitions, baseline, estimator, joint)
                if n == 0:
                    continue
                body.append(
                    [
                        baseline,
                        estimator,
                        f"{joint} flexion",
                        _num(xb.mean()),
                        _num(xe.mean()),
                        _num(xb.mean() - xe.mean()),
                        _num(stat, 1),
                        _p(p),
                        str(n),
                    ]
                )
        header = ["baseline", "estimator", "angle", "MAE baseline", "MAE estimator", "Δ"]
        lines += _md_table([*header, "W", "P", "n"], body)
    return [*lines, ""]


def _diagnostics_md(
    diagnostics: Table | None, ess: dict[str, tuple[np.ndarray, float, int]], trials: Table
) -> list[str]:
    lines = ["## Particle filter diagnostics", ""]
    if diagnostics is None:
        return [
            *lines,
            "No diagnostics.csv and no unit files in this folder: no per-frame diagnostics.",
            "",
        ]
    if not ess:
        return [*lines, "No estimator in this study reports an effective sample size.", ""]
    bins = len(next(iter(ess.values()))[0])
    lines += [
        f"Mean effective sample size (ESS) per tenth of the trial (each unit's frames cut "
        f"into {bins} equal parts, averaged within each, then over units), its mean over "
        "the whole trial, and the run speed (frames per second of the estimator's run, "
        "mean over its successful units in trials.csv).",
        "",
    ]
    rows = []
    for label, (tenths, overall, n_units) in ess.items():
        t = trials.take((trials["estimator"] == label) & (trials["status"] == "ok"))
        fps = t["frames_per_s"].astype(float) if len(t) else np.zeros(0)
        fps = fps[np.isfinite(fps)]
        rows.append(
            [
                label,
                *[_num(v) for v in tenths],
                _num(overall),
                _num(fps.mean() if len(fps) else np.nan, 0),
                str(n_units),
            ]
        )
    header = ["estimator", *[f"{b + 1}/{bins}" for b in range(bins)], "mean", "frames/s", "units"]
    return [*lines, *_md_table(header, rows), ""]
