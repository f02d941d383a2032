"""CPU and wall seconds of each stage of ``jointbench report DIR``, and the frames file size.

What `jointbench report` runs (:func:`jointbench.evaluation.reporting.report.render_folder`),
timed stage by stage: imports, reading the per-frame table (whichever format the folder
has), the analysis (derived tables, written as they are known, with the time-series
figures drawn beside its first round) and the rendering (the other figures and
report.md). It re-renders DIR in place, as ``jointbench report DIR`` does.

With ``--steps``, also the wall seconds of the analysis' costliest steps and of each kind
of figure (summed over its figures; the wrapping costs microseconds a call). The steps are
those this process ran: with two workers, the forked helper's share is not in them (its
CPU is not in the stage's ``cpu`` either; ``wall`` is the stage's).

``--workers N`` sets the processes of the analysis and the rendering (default: as
``jointbench report``, the usable cores up to 2; ``--workers 1``: the serial path).

Run from the repository root:
python benchmarks/report_stages.py results/ui-prmd [--steps] [--workers N]
"""

import argparse
import collections
import sys
import time
from functools import partial
from pathlib import Path


def _lap(label: str, cpu: float, wall: float) -> tuple[float, float]:
    print(
        f"{label:10s} cpu {time.process_time() - cpu:6.2f} s  wall {time.time() - wall:6.2f} s",
        flush=True,
    )
    return time.process_time(), time.time()


def _wrap_steps() -> tuple[dict[str, float], collections.Counter]:
    """Replace the timed functions by timing wrappers (module attributes, as called)."""
    from jointbench.evaluation.reporting import figures
    from jointbench.evaluation.scoring import clinical, curves, stats, verdict

    spent: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()
    targets = [
        (verdict, "verdict_tables"),
        (verdict, "repetition_metrics"),
        (clinical, "clinical_table"),
        (stats, "paired_points"),
        (curves, "curves_table"),
        (curves, "spm_tables"),
        (figures, "error_scatter"),
        (figures, "trial_timeseries"),
        (figures, "spm_statistic"),
        (figures, "ensemble"),
        (figures, "bland_altman"),
        (figures, "delta_vs_parameter"),
        (figures, "ess_over_time"),
    ]
    for module, name in targets:
        original = getattr(module, name)
        label = f"{module.__name__.rsplit('.', 1)[1]}.{name}"

        def timed(*args, _f=original, _n=label, **kw):
            t = time.time()
            try:
                return _f(*args, **kw)
            finally:
                spent[_n] += time.time() - t
                calls[_n] += 1

        setattr(module, name, timed)
    return spent, calls


def main(out: Path, steps: bool = False, workers: int | None = None) -> None:
    """Re-render ``out`` as ``jointbench report`` does, printing each stage's seconds."""
    cpu0, wall0 = time.process_time(), time.time()
    from jointbench.evaluation.reporting import figures as plots
    from jointbench.evaluation.reporting import report
    from jointbench.evaluation.studies import analysis, frames_io

    cpu, wall = _lap("imports", cpu0, wall0)
    spent, calls = _wrap_steps() if steps else ({}, collections.Counter())
    path = frames_io.find_frames(out)
    frames = analysis.read_tables(out)["frames"]
    cpu, wall = _lap("read", cpu, wall)
    # As report.render_folder: the time series beside the analysis, the rest after it.
    output = report.read_provenance(out).get("resolved_config", {}).get("output", {})
    early = report.timeseries_jobs(out, frames, output) if output.get("figures", True) else []
    with plots.reusing_figures():
        _tables, paths = analysis.analyse_and_write(
            out, frames, workers, alongside=[partial(_collected, plots, job.draw) for job in early]
        )
    cpu, wall = _lap("analysis", cpu, wall)
    drawn = {job.title: p for job, p in zip(early, paths, strict=True)}
    report.render(out, frames, workers=workers, drawn=drawn)
    _lap("render", cpu, wall)
    _lap("total", cpu0, wall0)
    if path is not None:
        print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB")
    for name, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:30s} {calls[name]:3d} call(s)  wall {seconds:6.2f} s")


def _collected(plots, job):
    """A time-series job as render_folder runs it (one young collection per figure)."""
    with plots.collected_per_figure():
        return job()


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="report_stages.py",
        description="Seconds of each stage of `jointbench report DIR` (re-renders DIR).",
    )
    parser.add_argument("dir", type=Path, help="a study output folder (rewritten in place)")
    parser.add_argument(
        "--steps", action="store_true", help="also the costliest steps and figure kinds"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes, this one included (default: the usable cores, at most 2)",
    )
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        parser.error(f"{args.dir}: no such folder")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    return args


if __name__ == "__main__":
    args = _parse(sys.argv[1:])
    main(args.dir, args.steps, args.workers)
