"""The study's figures (PNG), drawn from its tables with matplotlib's object API.

* :func:`error_scatter` — the paper's Figure 2 analogue: per component, each instant's
  absolute error of the baseline (x) against the estimator's (y), log-log; points below
  the diagonal are instants where the estimator was better.
* :func:`delta_vs_parameter` — Figure 3 analogue: mean Δ of |ε| with its subject-bootstrap
  95% CI against a swept numeric hyperparameter such as the particle count.
* :func:`bland_altman` — Bland–Altman plot of a joint's flexion range of motion.
* :func:`trial_timeseries` — a trial's estimated angles against the gold standard.

No pyplot: figures never open a window and need no display.
"""

from __future__ import annotations

import contextlib
import gc
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from jointbench.evaluation.tables import Table, frozen_heap

#: Panels of the Figure 2 analogue: (joint, component) as in the paper's Table 2.
SCATTER_PANELS = (
    ("hip", "flexion"),
    ("hip", "abduction"),
    ("hip", "rotation"),
    ("knee", "flexion"),
)
SIDE_COLOURS = {"right": "tab:red", "left": "tab:blue"}
#: Largest number of points drawn per panel and side (a deterministic, even subsample).
MAX_POINTS = 3000
#: Floor of the log axes, degrees (an error of exactly 0 has no logarithm).
LOG_FLOOR = 0.01
DPI = 110
#: zlib level of the PNG files (Pillow's default is 6). Level 1 encodes a report's 37
#: figures in 0.66 CPU-s instead of 1.12 s, for files 5% larger (6.81 MB instead of
#: 6.48 MB on the UI-PRMD study); the decoded pixels are the same (lossless either way).
PNG_COMPRESS_LEVEL = 1


def slug(text: str) -> str:
    """A file-name-safe version of a label (``pf[particles=512]`` -> ``pf-particles=512``)."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "-", str(text)).strip("-") or "x"


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG at :data:`DPI`, laid out once, zlib level :data:`PNG_COMPRESS_LEVEL`.

    ``savefig`` on a figure with a layout engine first draws it without rendering, only
    to run the engine, then draws it again to render: as costly as the rendering itself.
    The engine is run here instead (at the dpi of the file, as ``savefig`` would) and
    then switched off, so the one draw is the rendering one; the pixels are the same.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    _agg_canvas(fig)  # one renderer for the layout and the file (and the next reuse)
    engine = fig.get_layout_engine()
    if engine is not None and fig.axes:
        fig.set_dpi(DPI)
        engine.execute(fig)
        fig.set_layout_engine("none")
    for ax in fig.axes:
        _pin_title(ax)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    if not gc.isenabled():  # within collected_per_figure: free this figure's cycles now
        gc.collect(0)
    return path


def _agg_canvas(fig: Figure) -> FigureCanvasAgg:
    """The figure's Agg canvas, attached first if it has none.

    Without one, matplotlib makes a new Agg canvas, and so a new renderer, for each
    layout pass and again for ``savefig``; text measurements (tick labels, titles: most
    of a figure's cost) are cached per renderer, so each started cold. Attached, the
    layout and the rendering share one, and a reused figure (:func:`reusing_figures`)
    keeps it for the next: the same pixels (a renderer is cleared before each draw).
    """
    canvas = fig.canvas
    return canvas if isinstance(canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)


@contextlib.contextmanager
def collected_per_figure() -> Iterator[None]:
    """Draw many figures with one young-generation garbage collection per figure.

    A figure is thousands of objects in reference cycles. Drawn one after another with
    the tables in memory, they set off full collections that visit every cell of the
    tables' object columns (2-3 s over a report's 37 figures). Within, automatic
    collection is off, the older objects are frozen (:func:`~jointbench.evaluation.
    tables.frozen_heap`), and :func:`save` collects the young generation, which then
    holds little more than the figure just written.
    """
    with frozen_heap():
        enabled = gc.isenabled()
        gc.disable()
        try:
            yield
        finally:
            if enabled:
                gc.enable()


def _pin_title(ax) -> None:
    """Fix an axes' title where matplotlib would place it by itself, at the top (y = 1).

    Before drawing a titled axes, matplotlib works out its y tick labels only to see
    whether a y offset text (``1e3``) would collide with the title and lift it; that
    costs as much as drawing the axis. Without an offset text the title stays at y = 1
    (with its pad), so it is set there and the search is skipped: the same pixels.
    Called once the layout is final (the ticks depend on the axes' size).
    """
    if not ax.get_title() or not ax.get_visible() or ax.child_axes:
        return
    axis = ax.yaxis
    formatter = axis.get_major_formatter()
    formatter.format_ticks(axis.get_majorticklocs())  # as drawing does: sets the offset
    if axis.offsetText.get_visible() and formatter.get_offset():
        return  # matplotlib may lift the title above it: left to matplotlib
    ax.set_title(ax.get_title(), fontsize=ax.title.get_fontsize(), y=1.0)


def _subsample(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_POINTS else np.linspace(0, n - 1, MAX_POINTS).astype(int)


def error_scatter(
    pairs: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]],
    baseline: str,
    estimator: str,
    path: Path,
) -> Path | None:
    """Figure 2 analogue.

    Parameters
    ----------
    pairs : dict
        ``(side, joint, component) -> (baseline |error|, estimator |error|)`` in degrees,
        matched instants.
    baseline, estimator : str
        Labels, for the axes.
    path : Path
        PNG to write.

    Returns
    -------
    Path or None
        None when there is nothing to draw.
    """
    panels = [p for p in SCATTER_PANELS if any((s, *p) in pairs for s in SIDE_COLOURS)]
    if not panels:
        return None
    fig, axes = _scatter_grid(len(panels))
    for ax, (joint, component) in zip(axes, panels, strict=True):
        top = 1.0
        for side, colour in SIDE_COLOURS.items():
            if (side, joint, component) not in pairs:
                continue
            xb, ye = pairs[(side, joint, component)]
            ok = np.isfinite(xb) & np.isfinite(ye)
            xb, ye = xb[ok], ye[ok]
            idx = _subsample(len(xb))
            x = np.maximum(np.abs(xb[idx]), LOG_FLOOR)
            y = np.maximum(np.abs(ye[idx]), LOG_FLOOR)
            ax.scatter(x, y, s=3, alpha=0.35, color=colour, label=side, rasterized=True)
            if len(x):
                top = max(top, float(x.max()), float(y.max()))
        lims = (LOG_FLOOR, top * 1.5)
        ax.plot(lims, lims, color="0.3", lw=0.8)
        ax.set(xscale="log", yscale="log", xlim=lims, ylim=lims)
        # Minor ticks on log axes cost most of the drawing time and add nothing here.
        ax.xaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_title(f"{joint} {component}")
        ax.set_xlabel(f"{baseline} |error| (deg)")
        ax.set_ylabel(f"{estimator} |error| (deg)")
    axes[0].legend(loc="upper left", markerscale=3, fontsize="small")
    title = fig.suptitle(f"{estimator} vs {baseline}: below the diagonal, {estimator} is better")
    fixed = _labels_fit(fig, title)
    if not fixed:
        fig.set_layout_engine("constrained")  # long labels: the margins they need
    save(fig, path)
    if fixed:  # a figure laid out by constrained layout keeps its own margins: not reused
        _keep_for_reuse(("scatter", len(panels)), fig, axes)
    return path


def _scatter_grid(n_panels: int) -> tuple[Figure, np.ndarray]:
    """The Figure 2 analogue's panels: new, or the last one of that width cleared."""
    kept = _REUSABLE.pop(("scatter", n_panels), None) if _REUSABLE is not None else None
    if kept is not None:
        fig, axes = kept
        for ax in axes:
            for artist in [*ax.collections, *ax.lines]:
                artist.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.relim()
        return fig, axes
    fig = Figure(figsize=(3.2 * n_panels, SCATTER_HEIGHT), dpi=DPI)
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    _scatter_margins(fig, n_panels)
    return fig, axes


#: Height of the Figure 2 analogue (inches).
SCATTER_HEIGHT = 3.4
#: Its margins (inches): what constrained layout gives it with matplotlib's default
#: style, whatever the labels (the widest y tick label is always the floor's 10^-2).
#: Fixed, they spare a layout pass that cost 40% of the figure; the axes sit within
#: 0.01 in (1 pixel) of where constrained layout put them on the UI-PRMD study.
SCATTER_MARGINS = {"left": 0.664, "right": 0.042, "bottom": 0.506, "top": 0.503, "gap": 0.758}


def _scatter_margins(fig: Figure, n_panels: int) -> None:
    width = fig.get_figwidth()
    m = SCATTER_MARGINS
    panel = (width - m["left"] - m["right"] - (n_panels - 1) * m["gap"]) / n_panels
    fig.subplots_adjust(
        left=m["left"] / width,
        right=1 - m["right"] / width,
        bottom=m["bottom"] / SCATTER_HEIGHT,
        top=1 - m["top"] / SCATTER_HEIGHT,
        wspace=m["gap"] / panel,
    )


def _labels_fit(fig: Figure, suptitle) -> bool:
    """Whether every axis label and title fits along its axes, and the figure's title
    across the figure (else fixed margins would let them overrun their neighbours)."""
    renderer = _agg_canvas(fig).get_renderer()
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        if ax.xaxis.label.get_window_extent(renderer).width > box.width:
            return False
        if ax.yaxis.label.get_window_extent(renderer).height > box.height:
            return False
        if ax.title.get_window_extent(renderer).width > box.width:
            return False
    return suptitle.get_window_extent(renderer).width <= fig.bbox.width


def delta_vs_parameter(
    comparisons: Table,
    verdict: Table,
    baseline: str,
    family: str,
    parameter: str,
    path: Path,
) -> Path | None:
    """Figure 3 analogue: Δ of |ε| against a swept parameter, with subject-bootstrap CIs.

    The points are the verdict's ``subject bootstrap`` rows (component ``module``, sides
    pooled): the mean over subjects of the per-subject mean Δ, with its 95% CI from
    resampling subjects as error bars (none with fewer than 2 subjects). The parameter
    value of each estimator label is read from the ``params`` column of ``comparisons``
    (``particles=512``). Returns None when fewer than two values are present.
    """
    rows = comparisons.take(
        (comparisons["baseline"] == baseline) & (comparisons["family"] == family)
    )
    value_of = {
        label: _param_value(params, parameter)
        for label, params in zip(rows["estimator"].tolist(), rows["params"].tolist(), strict=True)
    }
    boot = verdict.take(
        (verdict["baseline"] == baseline)
        & np.char.startswith(verdict["method"].astype(str), "subject bootstrap")
        & (verdict["component"] == "module")
        & np.isin(verdict["estimator"], list(value_of))
    )
    values = np.array([value_of[e] for e in boot["estimator"].tolist()], dtype=float)
    if len(np.unique(values[np.isfinite(values)])) < 2:
        return None
    fig = Figure(figsize=(5.0, 3.6), layout="constrained")
    ax = fig.subplots()
    no_ci = False
    for joint, marker in zip(("hip", "knee", "shoulder"), "osD", strict=True):
        sel = (boot["joint"] == joint) & np.isfinite(values)
        if not sel.any():
            continue
        order = np.argsort(values[sel])
        x = values[sel][order]
        y = boot["mean_delta"][sel][order].astype(float)
        low = boot["ci_low"][sel][order].astype(float)
        high = boot["ci_high"][sel][order].astype(float)
        no_ci |= bool(np.any(~np.isfinite(low)))
        yerr = np.vstack([y - low, high - y]) if np.all(np.isfinite(low)) else None
        ax.errorbar(x, y, yerr=yerr, marker=marker, capsize=3, label=joint)
    ax.axhline(0.0, color="0.5", lw=0.8)
    if np.all(values[np.isfinite(values)] > 0):
        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
        ticks = np.unique(values[np.isfinite(values)])
        ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
    ax.set_xlabel(parameter)
    ax.set_ylabel(f"Δ = MAE |ε| {baseline} − {family} (deg)")
    n_subjects = int(boot["n_subjects"].max()) if len(boot) else 0
    bars = (
        f"no CI ({n_subjects} subject)"
        if no_ci
        else f"95% CI, bootstrap over {n_subjects} subjects"
        + (" (unreliable below 5)" if n_subjects < 5 else "")
    )
    ax.set_title(f"{family} against {baseline}: mean Δ, {bars}", fontsize="small")
    ax.legend(fontsize="small")
    return save(fig, path)


def _param_value(params: str, parameter: str) -> float:
    for item in str(params).split(","):
        key, _, value = item.partition("=")
        if key == parameter:
            try:
                return float(value)
            except ValueError:
                return np.nan
    return np.nan


def numeric_sweeps(comparisons: Table) -> list[tuple[str, str, str]]:
    """(baseline, family, parameter) triples swept over two or more numeric values."""
    out = []
    if len(comparisons) == 0:
        return out
    for (baseline, family), idx in comparisons.groups(["baseline", "family"]):
        params = set(comparisons["params"][idx].tolist())
        names = {
            item.partition("=")[0] for p in params for item in str(p).split(",") if "=" in item
        }
        for name in sorted(names):
            values = {_param_value(p, name) for p in params}
            if len({v for v in values if np.isfinite(v)}) >= 2:
                out.append((baseline, family, name))
    return out


def trial_timeseries(
    frames: Table, trial: str, estimators: Sequence[str], path: Path
) -> Path | None:
    """Estimated against gold angles of one trial (its first seed).

    One row per side, one column per angle of the paper's Table 2 (hip flexion,
    abduction, rotation; knee flexion), where the gold standard has it.
    """
    rows = frames.take(frames["trial"] == trial)
    if len(rows) == 0:
        return None
    rows = rows.take((rows["seed"] == rows["seed"].min()) & (rows["component"] != "module"))
    gold = rows["gold"].astype(float)
    sides = [s for s in SIDE_COLOURS if np.isfinite(gold[rows["side"] == s]).any()]
    panels = [
        (joint, comp)
        for joint, comp in SCATTER_PANELS
        if np.isfinite(gold[(rows["joint"] == joint) & (rows["component"] == comp)]).any()
    ]
    if not sides or not panels:
        return None
    fig, axes = _timeseries_grid(len(sides), len(panels))
    colours = {e: f"C{i % 10}" for i, e in enumerate(estimators)}
    for r, side in enumerate(sides):
        for c, (joint, comp) in enumerate(panels):
            ax = axes[r][c]
            sel = rows.take(
                (rows["side"] == side) & (rows["joint"] == joint) & (rows["component"] == comp)
            )
            if len(sel) == 0:
                ax.set_visible(False)
                continue
            first = sel.take(sel["estimator"] == sel["estimator"][0])
            ax.plot(first["time"], first["gold"], color="k", lw=2.0, label="gold")
            for est in estimators:
                e = sel.take(sel["estimator"] == est)
                if len(e):
                    ax.plot(e["time"], e["estimate"], lw=0.9, color=colours[est], label=est)
            ax.set_title(f"{side} {joint} {comp} (deg)", fontsize="small")
            if r == len(sides) - 1:
                ax.set_xlabel("time (s)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(8, len(labels)), fontsize="small")
    fig.suptitle(f"{trial}: estimated and gold-standard angles")
    save(fig, path)
    _keep_for_reuse(("timeseries", len(sides), len(panels)), fig, axes)
    return path


#: Within :func:`reusing_figures`: grid key -> a drawn figure and its axes, to draw the
#: next figure of that grid on.
_REUSABLE: dict[tuple, tuple[Figure, np.ndarray]] | None = None


@contextlib.contextmanager
def reusing_figures() -> Iterator[None]:
    """Within, a time-series or Figure 2 figure is drawn on the axes of the last one of
    its grid.

    Making a figure's axes (their axis, ticks and labels: thousands of objects) cost a
    fifth to a third of drawing one of these figures. Within, the previous figure of the
    same grid is cleared of its lines, points, legend and titles instead, and drawn
    again: the same pixels as a new figure (tested). Outside (the default), every
    figure is new.
    """
    global _REUSABLE
    previous, _REUSABLE = _REUSABLE, {}
    try:
        yield
    finally:
        _REUSABLE = previous


def _timeseries_grid(n_rows: int, n_cols: int) -> tuple[Figure, np.ndarray]:
    """The time-series figure's grid: new, or the last one of that grid cleared."""
    kept = _REUSABLE.pop(("timeseries", n_rows, n_cols), None) if _REUSABLE is not None else None
    if kept is not None:
        fig, axes = kept
        for legend in list(fig.legends):
            legend.remove()
        for ax in axes.flat:
            for line in list(ax.lines):
                line.remove()
            ax.relim()  # no data left: the next lines set the limits, as on a new axes
            ax.set_visible(True)
            ax.set_title("")
            ax.set_xlabel("")
        return fig, axes
    fig = Figure(figsize=(3.1 * n_cols, 2.3 * n_rows + 0.9))
    axes = fig.subplots(n_rows, n_cols, squeeze=False, sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.86, bottom=0.2, wspace=0.3, hspace=0.35)
    return fig, axes


def _keep_for_reuse(key: tuple, fig: Figure, axes: np.ndarray) -> None:
    """Keep a drawn figure for the next of its grid, if within :func:`reusing_figures`
    and if its titles were pinned (:func:`_pin_title`): a title matplotlib placed itself
    (above an offset text) would keep that placement on the next figure."""
    if _REUSABLE is None:
        return
    offsets = [ax.yaxis.get_major_formatter().get_offset() for ax in axes.flat if ax.get_visible()]
    if not any(offsets):
        _REUSABLE[key] = (fig, axes)


def ess_over_time(series: dict[str, np.ndarray], path: Path) -> Path | None:
    """Mean effective sample size over normalised trial time, one line per estimator.

    Parameters
    ----------
    series : dict
        ``label -> mean ESS per time bin, shape (B,)`` (bin centres are drawn at
        ``(b + 0.5) / B`` of the trial).
    path : Path
        PNG to write.

    Returns
    -------
    Path or None
        None when no label has a finite positive value (a log axis needs one).
    """
    drawable = {
        k: np.asarray(v, float)
        for k, v in series.items()
        if np.any(np.isfinite(v) & (np.asarray(v, float) > 0))
    }
    if not drawable:
        return None
    fig = Figure(figsize=(6.0, 3.8), layout="constrained")
    ax = fig.subplots()
    for i, (label, values) in enumerate(drawable.items()):
        x = (np.arange(len(values)) + 0.5) / len(values)
        shown = np.where(values > 0, values, np.nan)  # a log axis has no zero
        ax.plot(x, shown, marker="o", ms=3, color=f"C{i % 10}", label=label)
    ax.set_yscale("log")
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("normalised trial time")
    ax.set_ylabel("mean ESS (particles)")
    ax.set_title("Effective sample size over the trial (mean over trials)")
    ax.legend(fontsize="small")
    return save(fig, path)


def bland_altman(points: Table, limits: Table, joint: str, path: Path) -> Path | None:
    """Bland–Altman plots of one joint's flexion range of motion, one panel per estimator.

    Parameters
    ----------
    points : Table
        ``clinical_points.csv`` (mean and difference per repetition × side, degrees).
    limits : Table
        ``clinical.csv`` (bias and limits of agreement with repeated measures).
    joint : str
    path : Path

    Returns
    -------
    Path or None
        None when the joint has no flexion ROM.
    """
    sel = (points["joint"] == joint) & (points["component"] == "flexion")
    rows = points.take(sel & (points["parameter"] == "rom"))
    if len(rows) == 0:
        return None
    estimators = rows.unique("estimator")
    fig = Figure(figsize=(3.0 * len(estimators), 3.2), layout="constrained")
    axes = fig.subplots(1, len(estimators), squeeze=False, sharey=True)[0]
    for ax, est in zip(axes, estimators, strict=True):
        r = rows.take(rows["estimator"] == est)
        for i, subject in enumerate(r.unique("subject")):
            s = r.take(r["subject"] == subject)
            ax.scatter(s["mean"], s["difference"], s=6, color=f"C{i % 10}", label=subject)
        lim = limits.take(
            (limits["estimator"] == est)
            & (limits["joint"] == joint)
            & (limits["component"] == "flexion")
            & (limits["parameter"] == "rom")
        )
        if len(lim):
            for col, style in (("bias", "-"), ("loa_low", "--"), ("loa_high", "--")):
                ax.axhline(float(lim[col][0]), color="0.3", ls=style, lw=0.9)
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_title(est, fontsize="small")
        ax.set_xlabel("mean of estimate and gold ROM (deg)")
    axes[0].set_ylabel("estimate − gold ROM (deg)")
    axes[0].legend(fontsize="x-small", markerscale=2)
    fig.suptitle(f"{joint} flexion range of motion: bias and 95% limits (repeated measures)")
    return save(fig, path)


def ensemble(table: Table, exercise: str, path: Path) -> Path | None:
    """Ensemble curves of one exercise: gold and each estimator, mean ± SD over
    repetitions against % of the movement; rows sides, columns joints (``ensemble.csv``)."""
    rows = table.take(table["exercise"] == exercise)
    if len(rows) == 0:
        return None
    sides = [s for s in SIDE_COLOURS if np.any(rows["side"] == s)]
    joints = rows.unique("joint")
    fig = Figure(figsize=(3.4 * len(joints), 2.6 * len(sides) + 0.8), layout="constrained")
    axes = fig.subplots(len(sides), len(joints), squeeze=False, sharex=True)
    labels = rows.unique("estimator")
    colours = {e: ("k" if e == "gold" else f"C{i % 10}") for i, e in enumerate(labels)}
    for r, side in enumerate(sides):
        for c, joint in enumerate(joints):
            ax = axes[r][c]
            sel = rows.take((rows["side"] == side) & (rows["joint"] == joint))
            for label in labels:
                e = sel.take(sel["estimator"] == label)
                if len(e) == 0:
                    continue
                x = e["point"].astype(float)
                m, sd = e["mean"].astype(float), e["sd"].astype(float)
                lw = 2.0 if label == "gold" else 0.9
                ax.plot(x, m, color=colours[label], lw=lw, label=label)
                ax.fill_between(x, m - sd, m + sd, color=colours[label], alpha=0.12, lw=0)
            ax.set_title(
                f"{side} {joint} {sel['component'][0] if len(sel) else ''} (deg)", fontsize="small"
            )
            if r == len(sides) - 1:
                ax.set_xlabel("% of the movement")
    axes[0][0].legend(fontsize="x-small")
    fig.suptitle(f"{exercise}: mean ± SD over repetitions")
    return save(fig, path)


def spm_statistic(stat: Table, baseline: str, estimator: str, path: Path) -> Path | None:
    """SPM{t} of one pair's |error| curves per joint, with the RFT threshold (α = 0.05)."""
    rows = stat.take((stat["baseline"] == baseline) & (stat["estimator"] == estimator))
    if len(rows) == 0:
        return None
    joints = rows.unique("joint")
    fig = Figure(figsize=(3.6 * len(joints), 3.0), layout="constrained")
    axes = fig.subplots(1, len(joints), squeeze=False)[0]
    for ax, joint in zip(axes, joints, strict=True):
        r = rows.take(rows["joint"] == joint)
        x, t = r["point"].astype(float), r["t"].astype(float)
        z = float(r["zstar"][0])
        ax.plot(x, t, color="k", lw=1.2)
        ax.axhline(z, color="tab:red", ls="--", lw=0.9)
        ax.axhline(-z, color="tab:red", ls="--", lw=0.9)
        ax.fill_between(x, z, t, where=t > z, color="tab:red", alpha=0.3)
        ax.fill_between(x, -z, t, where=t < -z, color="tab:blue", alpha=0.3)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(f"{joint} {r['component'][0]}", fontsize="small")
        ax.set_xlabel("% of the movement")
    axes[0].set_ylabel("SPM{t}")
    fig.suptitle(f"|error| {baseline} − {estimator}: SPM paired t (positive: {estimator} better)")
    return save(fig, path)
