"""CPU seconds of each kind of the report's figures, drawn one after another (issue 16).

    PYTHONPATH=. python docs/issue-16/report-figure-cpu.py DIR

Draws the figures of DIR's report (from its saved tables; the folder must have been
rendered once) in this process, in report order, with the report's reuse and
collection contexts, and prints the CPU seconds per kind. DIR's figures are rewritten.
"""

import collections
import sys
import time
from pathlib import Path

from jointbench.evaluation.reporting import figures, report
from jointbench.evaluation.studies import analysis


def main(folder: Path) -> None:
    frames = analysis.read_tables(folder)["frames"]
    derived = analysis.SavedDerived(folder)
    comparisons = analysis.read_tables(folder, with_frames=False)["comparisons"]
    output = report.read_provenance(folder).get("resolved_config", {}).get("output", {})
    spent: dict[str, float] = collections.defaultdict(float)
    count: collections.Counter = collections.Counter()
    with figures.collected_per_figure(), figures.reusing_figures():
        for job in report.figure_jobs(folder, frames, derived, comparisons, output):
            kind = job.title.split(":")[0]
            cpu = time.process_time()
            job.draw()
            spent[kind] += time.process_time() - cpu
            count[kind] += 1
    for kind, seconds in spent.items():
        each = seconds / count[kind]
        print(f"{kind:30s} {count[kind]:3d}  {seconds:6.2f} CPU-s  {each:.3f} each")
    print(f"{'all':30s} {sum(count.values()):3d}  {sum(spent.values()):6.2f} CPU-s")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
