"""Where one ``jointbench report DIR`` run's time goes, round of jobs by round (issue 16).

    PYTHONPATH=. python docs/issue-16/report-trace.py DIR

Re-renders DIR (as ``jointbench report DIR``) with a timing wrapper around
:func:`jointbench.evaluation.studies.forkjoin.run_jobs`: per round, its number of jobs,
its start and end (seconds since this script started) and each process's busy time
(wall seconds inside jobs). The gaps between rounds are this process alone. The last
line is the end of the report and the CPU of the run, helpers included.
"""

import os
import sys
import time
from pathlib import Path

T0 = time.time()

from jointbench.evaluation.studies import forkjoin  # noqa: E402

_run_jobs = forkjoin.run_jobs


def _timed(job):
    def run():
        start = time.time()
        return job(), os.getpid(), time.time() - start

    return run


def _traced(jobs, workers=None, first_here=None):
    jobs = list(jobs)
    start = time.time()
    out = _run_jobs([_timed(j) for j in jobs], workers, first_here)
    busy: dict[int, float] = {}
    for _result, pid, seconds in out:
        busy[pid] = busy.get(pid, 0.0) + seconds
    print(
        f"round {len(jobs):3d} jobs {start - T0:6.2f} -> {time.time() - T0:6.2f} s  busy "
        + " / ".join(f"{v:.2f}" for v in busy.values()),
        flush=True,
    )
    return [result for result, _pid, _s in out]


if __name__ == "__main__":
    forkjoin.run_jobs = _traced
    from jointbench.evaluation import pipeline

    print(f"imports done {time.time() - T0:.2f} s", flush=True)
    pipeline.report_folder(Path(sys.argv[1]))
    cpu = sum(os.times()[:4])
    print(f"report written {time.time() - T0:.2f} s, cpu {cpu:.2f} s (helpers included)")
