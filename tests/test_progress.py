"""The progress bar's ETA does not extrapolate the first units' compilation."""

import io

import pytest

from jointbench.evaluation.studies import progress
from jointbench.evaluation.studies.progress import ProgressBar, eta_seconds
from jointbench.evaluation.studies.runner import Progress


def test_no_eta_before_a_few_completions() -> None:
    assert eta_seconds([0.0, 30.0], 10) is None
    assert eta_seconds([0.0, 30.0, 31.0, 32.0], 0) is None


def test_compilation_outliers_do_not_set_the_eta() -> None:
    # Two workers each pay 30 s of compilation in their first unit, then 1 s a unit.
    times = [0.0, 30.0, 30.5, 31.5, 32.0, 33.0, 33.5]
    eta = eta_seconds(times, remaining=20)
    assert eta is not None and 5.0 <= eta <= 20.0  # the mean-rate ETA would say 109 s
    assert 33.5 / 6 * 20 > 100


def test_bar_line_shows_the_median_eta() -> None:
    out = io.StringIO()
    bar = ProgressBar(stream=out, label="s ")
    bar._completions = [0.0, 30.0, 31.0, 32.0]  # as if three units had completed
    bar._work = [True, True, True]
    bar._seen = 3
    bar(Progress(done=4, total=10, failed=0, skipped=0, result=None))
    line = out.getvalue().strip()
    assert line.startswith("s [") and "4/10 units" in line and "eta" in line, line


class _Unit:
    def __init__(self, estimator: str) -> None:
        self.meta = {"estimator": estimator}


def test_the_first_units_of_each_estimator_do_not_set_the_eta(monkeypatch) -> None:
    # A fresh install's first trial: 7 estimators, 2 workers; each worker's first unit of
    # an estimator compiles (8 s), later units take 0.5 s (two at a time: 0.25 s apart).
    order = [f"e{i}" for i in range(7)] * 5  # trial-major, 5 trials
    compiling = [8.0 * (i // 2 + 1) + 0.5 * (i % 2) for i in range(14)]
    clock = iter([0.0, *compiling, *(56.5 + 0.25 * k for k in range(1, 22))])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    bar = ProgressBar(stream=io.StringIO(), label="s ", warmup=2)
    etas = []
    for done, name in enumerate(order, start=1):
        bar(Progress(done=done, total=35, failed=0, skipped=0, result=_Unit(name)))
        etas.append(eta_seconds(bar._completions, 35 - done, bar._work))
    assert all(eta is None for eta in etas[:16])  # only compiling units, then 2 of work
    assert etas[19] == pytest.approx(0.25 * 15)  # 20 done, 15 left at 0.25 s
    # Counting every interval, as before, extrapolated the compilation: at 4 of 35 done,
    # 31 units x the median 4 s of (8, 0.5, 7.5, 0.5).
    assert eta_seconds(bar._completions[:5], 31) == pytest.approx(124.0)
