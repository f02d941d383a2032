"""Nothing lost: a study killed for real, a worker that dies, a failing unit.

- The ``jointbench study`` command runs as a subprocess (its own process group, with its
  pool workers) and is SIGKILLed once some unit files exist, or interrupted with SIGINT
  as Ctrl-C would; ``--resume`` then gives exactly the tables of an uninterrupted run.
- With the local executor, a unit whose estimator kills its own worker process
  (``os._exit``) on the first attempt only is retried and the study completes as if
  nothing had happened; one that kills its worker every time is recorded as failed, and
  the rest of the study completes.
- A unit whose recording the reader rejects is recorded with the reader's message.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from jointbench import cli
from jointbench.evaluation import pipeline
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.readers.nite_csv import write_gold_csv, write_nite_csv
from jointbench.evaluation.studies.config import load_study, parse_study
from jointbench.evaluation.studies.executors import ExecutorSettings
from jointbench.evaluation.studies.units import load_unit
from jointbench.evaluation.tables import Table
from jointbench.testing.processes import STUDY_TOML, start_study, wait_for_units, worker_doc
from jointbench.testing.study_outputs import assert_same_study_tables

pytestmark = pytest.mark.usefixtures("standin_estimators", "self_killing_estimator")

N_UNITS = 2 * 2 * 3


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The study run once, uninterrupted, in this process."""
    out = tmp_path_factory.mktemp("uninterrupted")
    path = out / "killme.toml"
    path.write_text(STUDY_TOML.format(out=out))
    outcome = pipeline.run_study(load_study(path, ["executor.name=serial"]))
    assert outcome.total == N_UNITS and outcome.failed == 0
    return out


def _saved(units: Path) -> list[Path]:
    return sorted(units.glob("*.npz"))


def test_sigkilled_study_resumes_to_the_uninterrupted_tables(reference, tmp_path):
    config = tmp_path / "killme.toml"
    config.write_text(STUDY_TOML.format(out=tmp_path))
    proc = start_study(config)
    try:
        wait_for_units(tmp_path / "units", proc, at_least=3)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the study and its workers, no clean-up
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    saved = _saved(tmp_path / "units")
    assert 3 <= len(saved) < N_UNITS, "the kill must land midway"
    for path in saved:  # every visible unit file is complete (written atomically)
        assert load_unit(path).ok
    assert not (tmp_path / "summary.csv").exists()

    before = {path: path.stat().st_mtime_ns for path in saved}
    code = cli.main(["study", str(config), "--resume", "--quiet"])
    assert code == 0
    assert_same_study_tables(reference, tmp_path)
    # The units saved before the kill were kept, not redone.
    assert {path: path.stat().st_mtime_ns for path in saved} == before
    trials = Table.read_csv(tmp_path / "trials.csv")
    assert list(trials["status"]) == ["ok"] * N_UNITS


def test_ctrl_c_exits_130_with_a_resume_hint_and_resumes(reference, tmp_path):
    config = tmp_path / "killme.toml"
    config.write_text(STUDY_TOML.format(out=tmp_path))
    proc = start_study(config)
    try:
        wait_for_units(tmp_path / "units", proc, at_least=2)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "--resume" in err.strip().splitlines()[-1]
    n_saved = len(_saved(tmp_path / "units"))
    assert 2 <= n_saved < N_UNITS
    resumed = pipeline.run_study(load_study(config, ["executor.name=serial"]), resume=True)
    assert resumed.skipped == n_saved and resumed.ran == N_UNITS - n_saved
    assert_same_study_tables(reference, tmp_path)


# --- a worker process that dies ------------------------------------------------------


def test_a_worker_dying_once_is_retried_and_loses_nothing(tmp_path):
    marker = tmp_path / "marker"
    marker.write_text("")  # the reference run never dies
    ref = tmp_path / "ref"
    doc = worker_doc(ref, marker)
    pipeline.run_study(parse_study(doc, "dying.toml"), executor=ExecutorSettings(name="serial"))
    marker.unlink()  # now the first unit of the self-killing estimator kills its worker
    out = tmp_path / "out"
    outcome = pipeline.run_study(parse_study(worker_doc(out, marker), "dying.toml"))
    assert marker.read_text() == "died once\n"  # a worker really died
    assert (outcome.total, outcome.ran, outcome.failed) == (12, 12, 0)
    assert_same_study_tables(ref, out)


def test_a_unit_that_always_kills_its_worker_is_recorded_and_the_rest_completes(tmp_path):
    out = tmp_path / "out"
    doc = worker_doc(out, tmp_path / "marker", always=True)
    outcome = pipeline.run_study(parse_study(doc, "dying.toml"))
    trials = Table.read_csv(out / "trials.csv")
    dying = trials["estimator"] == "test-self-killing"
    assert outcome.failed == 4 and dying.sum() == 4
    assert set(trials.take(dying)["status"]) == {"failed"}
    assert all(e.startswith("WorkerDied: ") for e in trials.take(dying)["error"])
    assert set(trials.take(~dying)["status"]) == {"ok"}
    report = (out / "report.md").read_text()
    assert "## Failures" in report and "WorkerDied" in report
    # A resume redoes only the failed units (which fail again, the same way).
    again = pipeline.run_study(parse_study(doc, "dying.toml"), resume=True)
    assert (again.skipped, again.ran, again.failed) == (8, 4, 4)


# --- a failing unit: the reader rejects one recording -----------------------------------


def test_a_rejected_recording_is_a_failed_unit_and_the_rest_completes(tmp_path, capsys):
    trials = synthetic.make_trials(["back-knee", "side-hip"], seed=2, duration=1.5)
    entries = []
    for trial in trials:
        sensor, gold = tmp_path / f"{trial.id}.csv", tmp_path / f"{trial.id}_gold.csv"
        write_nite_csv(sensor, trial.sensor)
        write_gold_csv(gold, trial.gold)
        entries.append({"sensor": str(sensor), "gold": str(gold), "id": trial.id})
    # Corrupt the second recording after its header: a non-numeric cell on line 5.
    bad = Path(entries[1]["sensor"])
    lines = bad.read_text().splitlines()
    cells = lines[4].split(",")
    cells[1] = "oops"
    lines[4] = ",".join(cells)
    bad.write_text("\n".join(lines) + "\n")
    config = tmp_path / "csv.toml"
    config.write_text(
        "[study]\nname = 'csv'\n[data]\nsource = 'csv'\n"
        + "".join(
            f"[[data.trials]]\nsensor = '{e['sensor']}'\ngold = '{e['gold']}'\nid = '{e['id']}'\n"
            for e in entries
        )
        + "[[estimators]]\nname = 'test-still'\n[[estimators]]\nname = 'passthrough'\n"
        + "[comparisons]\nbaselines = ['test-still']\n[executor]\nname = 'serial'\n"
        + f"[output]\ndir = '{tmp_path / 'out'}'\nfigures = false\n"
    )
    code = cli.main(["study", str(config), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("study csv: 4 units, 2 failed (see trials.csv)")
    table = Table.read_csv(tmp_path / "out" / "trials.csv")
    rejected = table["trial"] == entries[1]["id"]
    assert set(table.take(rejected)["status"]) == {"failed"}
    for message in table.take(rejected)["error"]:
        assert message.startswith("RecordingError: ")
        assert f"{bad}, line 5, column 2" in message and "'oops' is not a number" in message
    assert set(table.take(~rejected)["status"]) == {"ok"}
    assert "'oops' is not a number" in (tmp_path / "out" / "report.md").read_text()
