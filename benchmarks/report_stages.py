"""CPU and wall seconds of each stage of ``jointbench report DIR``, and the frames file size.

What `jointbench report` runs (:func:`jointbench.evaluation.pipeline.report_folder`),
timed stage by stage: imports, reading the per-frame table (whichever format the folder
has), the analysis (derived tables) and the rendering (figures and report.md). It
re-renders DIR in place, as ``jointbench report DIR`` does.

Run from the repository root: python benchmarks/report_stages.py results/ui-prmd
"""

import sys
import time
from pathlib import Path


def _lap(label: str, cpu: float, wall: float) -> tuple[float, float]:
    print(
        f"{label:10s} cpu {time.process_time() - cpu:6.2f} s  wall {time.time() - wall:6.2f} s",
        flush=True,
    )
    return time.process_time(), time.time()


def main(out: Path) -> None:
    cpu0, wall0 = time.process_time(), time.time()
    from jointbench.evaluation.reporting import report
    from jointbench.evaluation.studies import analysis, frames_io

    cpu, wall = _lap("imports", cpu0, wall0)
    path = frames_io.find_frames(out)
    frames = analysis.read_tables(out)["frames"]
    cpu, wall = _lap("read", cpu, wall)
    analysis.analyse_folder(out, frames)
    cpu, wall = _lap("analysis", cpu, wall)
    report.render(out, frames)
    _lap("render", cpu, wall)
    _lap("total", cpu0, wall0)
    if path is not None:
        print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
