"""A dependency-free progress bar for long studies, on stderr.

On a terminal it redraws one line (``\\r``); elsewhere (a log file, CI) it prints a line
every tenth of the way, so logs stay short.

The ETA is the remaining units times the median interval between recent completions. The
first units of a fresh install also compile the numba kernels (tens of seconds, once per
machine): those few long intervals are outliers to a median, so compilation is not
extrapolated as if every unit paid it. No ETA is shown before a few completions.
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


def eta_seconds(completion_times: list[float], remaining: int) -> float | None:
    """Remaining units times the median of the recent intervals between completions.

    ``completion_times`` are monotonic clock readings, one per unit completed in this run
    (resumed units excluded), the first being the run's start. None until
    :data:`MIN_INTERVALS` intervals are known.
    """
    intervals = list(np.diff(completion_times))
    if len(intervals) < MIN_INTERVALS or remaining <= 0:
        return None
    return statistics.median(intervals[-RECENT_INTERVALS:]) * remaining


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class ProgressBar:
    """Callable progress reporter for :func:`jointbench.evaluation.studies.runner.run_study`."""

    def __init__(self, stream: TextIO | None = None, width: int = 30, label: str = "") -> None:
        self.stream = stream or sys.stderr
        self.width = width
        self.label = label
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_decile = -1
        self._completions = [self.start]
        self._seen = 0

    def __call__(self, p: Progress) -> None:
        now = time.monotonic()
        elapsed = now - self.start
        # Units skipped by --resume arrive at once and do not count for the ETA.
        ran = p.done - p.skipped
        if ran > self._seen:
            self._completions.extend([now] * (ran - self._seen))
            self._seen = ran
        left = eta_seconds(self._completions, p.total - p.done)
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
