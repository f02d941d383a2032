"""The report on every core gives what it gives on one (issue 16: report ≤ 15 s).

* :func:`forkjoin.run_jobs` returns the serial results in job order, raises the serial
  error (the first failing job's), and leaves no process behind (an error, Ctrl-C, a
  helper that dies);
* the derived tables, figures and ``report.md`` of a re-render are the same bytes with
  ``workers=1`` (this process only) and ``workers=2`` (forked helpers);
* a time-series figure drawn on the reused axes of the previous one has the pixels of a
  new figure.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jointbench.evaluation.reporting import figures as plots
from jointbench.evaluation.reporting import report
from jointbench.evaluation.studies import analysis, forkjoin
from jointbench.evaluation.tables import Table
from jointbench.testing.standins import tiny_study_doc
from jointbench.types.errors import ReportError

pytestmark = pytest.mark.usefixtures("standin_estimators")
needs_fork = pytest.mark.skipif(not forkjoin.can_fork(), reason="no fork on this platform")


def _no_helpers_left() -> bool:
    return multiprocessing.active_children() == []


# --- run_jobs ---------------------------------------------------------------------------


def _busy(i: int, seconds: float = 0.05):
    def job():
        end = time.time() + seconds
        while time.time() < end:
            pass
        return i, os.getpid()

    return job


@pytest.mark.parametrize("workers", [1, 2])
def test_first_here_runs_once_here_before_this_process_takes_a_job(workers):
    events: list = []  # this process's memory: a helper's appends stay in the helper

    def job(i):
        def run():
            events.append(("job", i))
            return _busy(i)()

        return run

    out = forkjoin.run_jobs(
        [job(i) for i in range(8)], workers, first_here=lambda: events.append("first")
    )
    assert [i for i, _pid in out] == list(range(8))
    assert events[0] == "first" and events.count("first") == 1
    here = [i for i, pid in out if pid == os.getpid()]
    assert [e for e in events[1:]] == [("job", i) for i in here]
    if workers == 2 and forkjoin.can_fork():
        assert len(here) < 8  # the helper ran the others: first_here was not run there


@needs_fork
def test_an_error_in_first_here_is_raised_and_ends_the_helpers():
    def fail():
        raise RuntimeError("prelude failed")

    with pytest.raises(RuntimeError, match="prelude failed"):
        forkjoin.run_jobs([_busy(i, 0.2) for i in range(6)], workers=2, first_here=fail)
    assert _no_helpers_left()


@needs_fork
def test_results_come_in_job_order_from_both_processes():
    out = forkjoin.run_jobs([_busy(i) for i in range(12)], workers=2)
    assert [i for i, _pid in out] == list(range(12))
    assert len({pid for _i, pid in out}) == 2  # the helper took some: the forked path ran
    assert _no_helpers_left()


def test_one_worker_runs_every_job_here():
    out = forkjoin.run_jobs([_busy(i, 0.0) for i in range(5)], workers=1)
    assert out == [(i, os.getpid()) for i in range(5)]
    with pytest.raises(ValueError, match="at least 1"):
        forkjoin.run_jobs([_busy(0)], workers=0)


def _failing(i: int, bad: set[int], delay: float = 0.02):
    def job():
        time.sleep(delay * (10 - i) if i in bad else delay)  # later failures fail sooner
        if i in bad:
            raise ReportError(f"figure {i}: cannot be drawn")
        return i

    return job


@pytest.mark.parametrize("workers", [1, 2])
def test_the_first_failing_job_is_the_error_as_in_the_serial_loop(workers):
    jobs = [_failing(i, {3, 5}) for i in range(8)]
    with pytest.raises(ReportError) as caught:
        forkjoin.run_jobs(jobs, workers=workers)
    assert str(caught.value) == "figure 3: cannot be drawn"
    assert _no_helpers_left()


class _Unpicklable(Exception):
    def __init__(self, message: str, handle) -> None:  # two arguments: no round trip
        super().__init__(message)
        self.handle = handle

    def __reduce__(self):
        raise TypeError("not picklable")


@needs_fork
def test_an_error_that_cannot_be_sent_back_keeps_its_message():
    parent = os.getpid()

    def job():
        if os.getpid() != parent:
            raise _Unpicklable("the helper's message", threading.Lock())
        time.sleep(0.3)  # the parent waits here: the helper takes the other job
        return 0

    with pytest.raises(forkjoin.JobError, match="the helper's message"):
        forkjoin.run_jobs([job, job], workers=2)
    assert _no_helpers_left()


@needs_fork
def test_a_helper_that_dies_is_an_error_not_a_hang():
    parent = os.getpid()

    def job():
        if os.getpid() != parent:
            os._exit(3)  # the helper dies mid-job
        time.sleep(0.3)
        return 0

    with pytest.raises(forkjoin.JobError, match="ended unexpectedly"):
        forkjoin.run_jobs([job, job, job], workers=2)
    assert _no_helpers_left()


@needs_fork
def test_ctrl_c_ends_the_helpers_at_once():
    parent = os.getpid()

    def job():
        if os.getpid() == parent:
            raise KeyboardInterrupt
        time.sleep(60)  # a helper in a long job: terminated, not waited for

    start = time.time()
    with pytest.raises(KeyboardInterrupt):
        forkjoin.run_jobs([job, job], workers=2)
    assert time.time() - start < 10
    assert _no_helpers_left()


_KILLED_PARENT = """
import os, sys, time
from jointbench.evaluation.studies import forkjoin

parent = os.getpid()

def job():
    if os.getpid() != parent:
        with open(sys.argv[1], "w") as f:
            f.write(str(os.getpid()))
    time.sleep(60)

forkjoin.run_jobs([job, job], workers=2)
"""


@needs_fork
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_helpers_end_when_their_parent_is_killed(tmp_path):
    pid_file = tmp_path / "helper.pid"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_PARENT, str(pid_file)])
    try:
        deadline = time.time() + 30
        while not (pid_file.is_file() and pid_file.read_text()) and time.time() < deadline:
            time.sleep(0.05)
        helper = int(pid_file.read_text())
        proc.kill()  # SIGKILL: no clean-up in the parent at all
        proc.wait()
        deadline = time.time() + 10
        while _alive(helper) and time.time() < deadline:
            time.sleep(0.05)
        assert not _alive(helper)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, ended but not yet reaped, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


# --- the report, serial and forked -------------------------------------------------------


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A tiny study with every figure kind the stand-ins give, and 2 time series."""
    from jointbench.evaluation import pipeline
    from jointbench.evaluation.studies.config import parse_study

    out = tmp_path_factory.mktemp("workers")
    doc = tiny_study_doc(
        out,
        estimators=[{"name": "test-still"}, {"name": "passthrough"}, {"name": "test-jitter"}],
        output={"dir": str(out), "timeseries": 2, "figures": True},
    )
    doc["study"]["seeds"] = [0]
    outcome = pipeline.run_study(parse_study(doc, "tiny.toml"))
    assert outcome.failed == 0
    return out


def _rerender(source, target, workers: int) -> None:
    shutil.copytree(source, target)
    shutil.rmtree(target / "figures")
    frames = analysis.read_tables(target)["frames"]
    analysis.analyse_folder(target, frames, workers=workers)
    report.render(target, frames, workers=workers)


def _outputs(folder) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.suffix in (".csv", ".md", ".png")
    }


@needs_fork
def test_one_and_two_workers_write_the_same_bytes(study, tmp_path):
    _rerender(study, tmp_path / "serial", workers=1)
    _rerender(study, tmp_path / "forked", workers=2)
    serial, forked = _outputs(tmp_path / "serial"), _outputs(tmp_path / "forked")
    assert sum(name.endswith(".png") for name in serial) >= 5
    assert any(name.startswith("figures/timeseries/") for name in serial)
    assert serial.keys() == forked.keys()
    assert [n for n in serial if serial[n] != forked[n]] == []
    assert _no_helpers_left()


@pytest.mark.parametrize("workers", [1, 2])
def test_the_pipelined_report_writes_the_two_step_bytes(study, tmp_path, monkeypatch, workers):
    """``render_folder`` (time series drawn beside the analysis, tables written during
    the fits) writes what the analysis then the rendering wrote, one process each."""
    _rerender(study, tmp_path / "two-step", workers=1)
    target = tmp_path / "pipelined"
    shutil.copytree(study, target)
    shutil.rmtree(target / "figures")
    (target / "ensemble.csv").unlink()  # rewritten, as every derived table
    stale = target / analysis.DERIVED_FILES["coverage"]
    stale.write_text("a,b\n1,2\n")  # the study has no filter: no coverage table
    alongside: list[int] = []
    original = analysis.analyse_and_write

    def spy(*args, **kwargs):
        alongside.append(len(kwargs.get("alongside", ())))
        return original(*args, **kwargs)

    monkeypatch.setattr(analysis, "analyse_and_write", spy)
    report.render_folder(target, workers=workers)
    assert alongside == [2]  # the 2 time series went with the analysis' first round
    assert not stale.exists()
    two_step, pipelined = _outputs(tmp_path / "two-step"), _outputs(target)
    assert two_step.keys() == pipelined.keys()
    assert [n for n in two_step if two_step[n] != pipelined[n]] == []
    assert _no_helpers_left()


def test_the_report_never_imports_numba(study, tmp_path):
    """``jointbench report`` compiles nothing: numba (0.1-0.3 s to import) stays unloaded."""
    target = tmp_path / "copy"
    shutil.copytree(study, target)
    code = (
        "import sys; from pathlib import Path\n"
        "from jointbench.evaluation.pipeline import report_folder\n"
        f"report_folder(Path({str(target)!r}))\n"
        "print(sorted(m for m in sys.modules if m == 'numba' or m.startswith('numba.')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_report_stages_has_a_command_line_and_renders_as_the_report(study, tmp_path):
    """``benchmarks/report_stages.py``: --help is help (not a folder), a bad folder is one
    error line (exit 2), and a run writes what ``jointbench report`` writes."""
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "report_stages.py"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, str(script), *args], capture_output=True, text=True, timeout=300
        )

    help_ = run("--help")
    assert help_.returncode == 0 and "--workers" in help_.stdout and "--steps" in help_.stdout
    missing = run(str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "no such folder" in missing.stderr
    assert "Traceback" not in missing.stderr
    _rerender(study, tmp_path / "two-step", workers=1)
    target = tmp_path / "stages"
    shutil.copytree(study, target)
    shutil.rmtree(target / "figures")
    done = run(str(target), "--steps", "--workers", "2")
    assert done.returncode == 0, done.stderr
    stages = [line.split()[0] for line in done.stdout.splitlines() if " cpu " in line]
    assert stages == ["imports", "read", "analysis", "render", "total"]
    expected, got = _outputs(tmp_path / "two-step"), _outputs(target)
    assert expected.keys() == got.keys()
    assert [n for n in expected if expected[n] != got[n]] == []


@pytest.mark.parametrize("workers", [1, 2])
def test_report_md_lists_only_the_figures_drawn(study, tmp_path, monkeypatch, workers):
    """report.md is composed while the figures are drawn, listing the files they are to
    write: a figure that draws nothing after all is not listed (the text is recomposed)."""
    _rerender(study, tmp_path / "plain", workers=1)
    plain = (tmp_path / "plain" / "report.md").read_text()
    assert "**Bland–Altman" in plain
    monkeypatch.setattr(plots, "bland_altman", lambda *args: None)
    _rerender(study, tmp_path / "none", workers=workers)
    text = (tmp_path / "none" / "report.md").read_text()
    assert "**Bland–Altman" not in text
    # Each figure's entry is its title, a blank line, its image and a blank line.
    entry = re.compile(r"\*\*Bland–Altman[^\n]*\*\*\n\n!\[[^\n]*\n\n")
    assert len(entry.findall(plain)) >= 1
    assert text == entry.sub("", plain)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_figure_gives_the_serial_error(study, tmp_path, monkeypatch, workers):
    """Every Figure 2 fails, each with its own message: the first one's is raised."""

    def broken(pairs, baseline, estimator, path):
        raise ReportError(f"{estimator} against {baseline}: cannot be drawn")

    monkeypatch.setattr(plots, "error_scatter", broken)
    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    comparisons = analysis.read_tables(copy, with_frames=False)["comparisons"]
    pairs = analysis.comparison_pairs(comparisons)
    assert len(pairs) >= 2 and "figure2_points" in analysis.SavedDerived(copy)
    baseline, estimator = pairs[0]
    with pytest.raises(ReportError) as caught:
        report.render(copy, workers=workers)
    assert str(caught.value) == f"{estimator} against {baseline}: cannot be drawn"
    assert _no_helpers_left()


def test_a_reused_time_series_figure_has_the_pixels_of_a_new_one(study, tmp_path, monkeypatch):
    frames = analysis.read_tables(study)["frames"]
    trials = report._spread_trials(frames)[:2]
    assert len(trials) == 2
    estimators = frames.unique("estimator")
    made = []
    new_figure = plots.Figure

    def counted(*args, **kwargs):
        made.append(1)
        return new_figure(*args, **kwargs)

    monkeypatch.setattr(plots, "Figure", counted)
    with plots.reusing_figures():
        for trial in trials:
            plots.trial_timeseries(frames, trial, estimators, tmp_path / "reused" / f"{trial}.png")
    assert len(made) == 1  # the second figure was drawn on the first one's axes
    plots.trial_timeseries(frames, trials[1], estimators, tmp_path / "new.png")
    assert len(made) == 2
    reused = (tmp_path / "reused" / f"{trials[1]}.png").read_bytes()
    assert reused == (tmp_path / "new.png").read_bytes()
    # The first trial's figure is not what the second shows (the comparison can fail).
    assert (tmp_path / "reused" / f"{trials[0]}.png").read_bytes() != reused


def test_a_reused_figure_2_has_the_pixels_of_a_new_one(study, tmp_path, monkeypatch):
    derived = analysis.SavedDerived(study)
    comparisons = analysis.read_tables(study, with_frames=False)["comparisons"]
    pairs = analysis.comparison_pairs(comparisons)[:2]
    assert len(pairs) == 2
    made = []
    new_figure = plots.Figure

    def counted(*args, **kwargs):
        made.append(1)
        return new_figure(*args, **kwargs)

    monkeypatch.setattr(plots, "Figure", counted)
    with plots.reusing_figures():
        for k, (baseline, estimator) in enumerate(pairs):
            report._error_scatter(derived, baseline, estimator, tmp_path / f"reused{k}.png")
    assert len(made) == 1  # the second was drawn on the first one's panels
    report._error_scatter(derived, *pairs[1], tmp_path / "new.png")
    reused = (tmp_path / "reused1.png").read_bytes()
    assert reused == (tmp_path / "new.png").read_bytes()
    assert (tmp_path / "reused0.png").read_bytes() != reused


def test_the_verdict_is_the_same_whatever_order_its_fits_run_in(study):
    """verdict_tables' ``run``: the fits, run in another order, give the same tables."""
    from jointbench.evaluation.scoring import verdict

    pooled = Table.read_csv(
        study / "repetition_metrics.csv", text=analysis.DERIVED_TEXT["repetition_metrics"]
    )
    pooled = verdict.side_pooled(verdict.repetition_values(pooled))
    pairs = analysis.comparison_pairs(
        Table.read_csv(study / "comparisons.csv", text=analysis.TEXT_COLUMNS["comparisons"])
    )
    calls = []

    def reversed_runner(jobs):
        calls.append(len(jobs))
        return list(reversed([job() for job in reversed(jobs)]))

    plain = verdict.verdict_tables(pooled, pairs)
    other = verdict.verdict_tables(pooled, pairs, run=reversed_runner)
    assert calls and calls[0] > 0
    for a, b in zip(plain, other, strict=True):
        assert a.columns == b.columns
        for name in a.columns:
            x, y = a[name], b[name]
            if x.dtype.kind == "f":
                np.testing.assert_array_equal(x, y, err_msg=name)
            else:
                assert list(x) == list(y), name
