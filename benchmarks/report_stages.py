"""CPU and wall seconds of each stage of ``jointbench report DIR``, and the frames file size.

What `jointbench report` runs (:func:`jointbench.evaluation.pipeline.report_folder`),
timed stage by stage: imports, reading the per-frame table (whichever format the folder
has), the analysis (derived tables) and the rendering (figures and report.md). It
re-renders DIR in place, as ``jointbench report DIR`` does.

With ``--steps``, also the wall seconds of the analysis' costliest steps and of each kind
of figure (summed over its figures; the wrapping costs microseconds a call). The steps are
those this process ran: with two workers, the forked helper's share is not in them (its
CPU is not in the stage's ``cpu`` either; ``wall`` is the stage's).

``--workers N`` sets the processes of the analysis and the rendering (default: as
``jointbench report``, the usable cores up to 2; ``--workers 1``: the serial path).

Run from the repository root:
python benchmarks/report_stages.py results/ui-prmd [--steps] [--workers N]
"""

import collections
import sys
import time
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
    cpu0, wall0 = time.process_time(), time.time()
    from jointbench.evaluation.reporting import report
    from jointbench.evaluation.studies import analysis, frames_io

    cpu, wall = _lap("imports", cpu0, wall0)
    spent, calls = _wrap_steps() if steps else ({}, collections.Counter())
    path = frames_io.find_frames(out)
    frames = analysis.read_tables(out)["frames"]
    cpu, wall = _lap("read", cpu, wall)
    analysis.analyse_folder(out, frames, workers=workers)
    cpu, wall = _lap("analysis", cpu, wall)
    report.render(out, frames, workers=workers)
    _lap("render", cpu, wall)
    _lap("total", cpu0, wall0)
    if path is not None:
        print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB")
    for name, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:30s} {calls[name]:3d} call(s)  wall {seconds:6.2f} s")


if __name__ == "__main__":
    rest = sys.argv[2:]
    n = int(rest[rest.index("--workers") + 1]) if "--workers" in rest else None
    main(Path(sys.argv[1]), "--steps" in rest, n)
