"""Stand-ins and documents for tests that stop, kill and resume real study processes.

:class:`SelfKillingEstimator` kills the worker process it runs in; :data:`STUDY_TOML` is a
small study whose units take long enough to be interrupted; :func:`start_study` starts
``jointbench study`` as a process group to stop; :func:`wait_for_units` waits for a
running study to save some units; :func:`worker_doc` is a study with the stand-ins and a
self-killing estimator.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Estimator

#: A study of 12 units (2 exercises x 2 estimators x 3 seeds); ``{out}`` is its folder.
STUDY_TOML = """
[study]
name = "killme"
seeds = [0, 1, 2]
[data]
source = "synthetic"
seed = 4
exercises = ["back-knee", "tandem"]
duration_s = 1.5
[[estimators]]
name = "passthrough"
[[estimators]]
name = "pf"
params = {{ particles = 48 }}
[comparisons]
baselines = ["passthrough"]
[executor]
name = "local"
workers = 2
[output]
dir = "{out}"
figures = false
timeseries = 0
"""


@dataclass(kw_only=True)
class SelfKillingEstimator(Estimator):
    """Test stand-in: kills the process it runs in (no exception, no clean-up).

    With ``always`` false it dies only while ``marker`` does not exist (creating it
    first), so the first attempt dies and a retry runs; otherwise it dies every time,
    by SIGKILL (a crash from outside the interpreter).
    """

    name = "test-self-killing"
    marker: str = ""
    always: bool = False

    def reset(self, model, calibration, noise_model, rng) -> None:
        if self.always:
            os.kill(os.getpid(), signal.SIGKILL)
        marker = Path(self.marker)
        if not marker.exists():
            marker.write_text("died once\n")
            os._exit(3)
        self.theta_ = np.array(calibration.theta0, float)

    def step(self, frame) -> Estimate:
        return Estimate(state=self.theta_.copy())


@contextmanager
def self_killing_registered() -> Iterator[None]:
    """Register :class:`SelfKillingEstimator` for a block (before a pool forks its workers)."""
    registry.register(SelfKillingEstimator)
    try:
        yield
    finally:
        registry.unregister(SelfKillingEstimator.name)


def start_study(config: Path, *extra: str) -> subprocess.Popen:
    """``jointbench study`` in a new session (its group: it and its workers), with Ctrl-C
    live: a shell's background job ignores SIGINT, and Python keeps an inherited SIG_IGN."""
    return subprocess.Popen(
        [sys.executable, "-m", "jointbench.cli", "study", str(config), "--quiet", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def wait_for_units(units: Path, proc: subprocess.Popen, at_least: int) -> None:
    """Until ``units`` holds ``at_least`` unit files; fails if ``proc`` ends or 60 s pass."""
    deadline = time.monotonic() + 60
    while len(list(units.glob("*.npz"))) < at_least:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the study saved no units in 60 s"
        time.sleep(0.02)


def worker_doc(out: Path, marker: Path, always: bool = False) -> dict:
    """A study of the stand-ins and a self-killing estimator (which dies once, or always)."""
    return {
        "study": {"name": "dying", "seeds": [0, 1]},
        "data": {
            "source": "synthetic",
            "seed": 5,
            "exercises": ["back-knee", "side-hip"],
            "duration_s": 1.5,
        },
        "estimators": [
            {"name": "test-still"},
            {"name": "test-jitter", "params": {"sd": 0.05}},
            {
                "name": "test-self-killing",
                "params": {"marker": str(marker), "always": always},
            },
        ],
        "comparisons": {"baselines": ["test-still"]},
        "executor": {"name": "local", "workers": 2},
        "output": {"dir": str(out), "figures": False, "timeseries": 0},
    }
