"""A dependency-free progress bar for long studies, on stderr.

On a terminal it redraws one line (``\\r``); elsewhere (a log file, CI) it prints a line
every tenth of the way, so logs stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from jointbench.evaluation.studies.runner import Progress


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
        self._first_done: int | None = None

    def __call__(self, p: Progress) -> None:
        if self._first_done is None:
            self._first_done = p.done  # units skipped by --resume do not count for the ETA
        elapsed = time.monotonic() - self.start
        new = p.done - self._first_done
        remaining = p.total - p.done
        eta = f", eta {_clock(elapsed / new * remaining)}" if new and remaining else ""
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
