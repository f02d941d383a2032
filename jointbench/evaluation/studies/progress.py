"""A dependency-free progress bar for long studies, on stderr.

On a terminal it redraws one line (``\\r``); elsewhere (a log file, CI) it prints a line
every tenth of the way, so logs stay short.

The ETA is the remaining units times the median interval between recent completions. On
a fresh install a worker's first unit of each estimator also compiles that estimator's
numba kernels (seconds to tens of seconds, once per machine), and the study's first
trial is such a unit for every estimator at once: a median over those intervals still
extrapolated compilation (a fresh README job at 4 of 35 units said "eta 3:09" with 20 s
left). So the intervals that end in one of a worker's first units of an estimator (its
first ``warmup`` completions, one per worker) are not counted as work, and no ETA is
shown before a few intervals of work are known.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import TextIO

import numpy as np

from jointbench.evaluation.studies.runner import Progress

#: Completions needed before an ETA is shown, and how many recent intervals it uses.
MIN_INTERVALS = 3
RECENT_INTERVALS = 50


def eta_seconds(
    completion_times: list[float], remaining: int, work: list[bool] | None = None
) -> float | None:
    """Remaining units times the median of the recent intervals between completions.

    ``completion_times`` are monotonic clock readings, one per unit completed in this run
    (resumed units excluded), the first being the run's start. ``work`` flags, per
    completion, whether its interval counts as work (False: a unit that also compiled;
    default: all count). None until :data:`MIN_INTERVALS` intervals of work are known.
    """
    intervals = list(np.diff(completion_times))
    if work is not None:
        intervals = [t for t, counted in zip(intervals, work, strict=True) if counted]
    if len(intervals) < MIN_INTERVALS or remaining <= 0:
        return None
    return statistics.median(intervals[-RECENT_INTERVALS:]) * remaining


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class ProgressBar:
    """Callable progress reporter for :func:`jointbench.evaluation.studies.runner.run_study`."""

    def __init__(
        self, stream: TextIO | None = None, width: int = 30, label: str = "", warmup: int = 1
    ) -> None:
        """``warmup``: completions per estimator that may carry compilation (the workers)."""
        self.stream = stream or sys.stderr
        self.width = width
        self.label = label
        self.warmup = max(int(warmup), 0)
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_decile = -1
        self._completions = [self.start]
        self._work: list[bool] = []
        self._per_estimator: dict[str, int] = {}
        self._seen = 0

    def __call__(self, p: Progress) -> None:
        now = time.monotonic()
        elapsed = now - self.start
        # Units skipped by --resume arrive at once and do not count for the ETA.
        ran = p.done - p.skipped
        if ran > self._seen:
            new = ran - self._seen
            self._completions.extend([now] * new)
            self._work.extend([self._counts_as_work(p)] * new)
            self._seen = ran
        left = eta_seconds(self._completions, p.total - p.done, self._work)
        eta = f", eta {_clock(left)}" if left is not None else ""
        frac = p.done / p.total if p.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        extra = f", {p.failed} failed" if p.failed else ""
        extra += f", {p.skipped} resumed" if p.skipped else ""
        line = f"{self.label}[{bar}] {p.done}/{p.total} units{extra} ({_clock(elapsed)}{eta})"
        if self.tty:
            self.stream.write("\r" + line + ("\n" if p.done >= p.total else ""))
            self.stream.flush()
            return
        decile = int(frac * 10)
        if decile != self._last_decile or p.done >= p.total:
            self._last_decile = decile
            self.stream.write(line + "\n")
            self.stream.flush()

    def _counts_as_work(self, p: Progress) -> bool:
        """Whether the unit just completed is past its estimator's first ``warmup``."""
        label = str(p.result.meta.get("estimator", "")) if p.result is not None else ""
        seen = self._per_estimator[label] = self._per_estimator.get(label, 0) + 1
        return seen > self.warmup
