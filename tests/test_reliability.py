"""Issue 17: nothing silently wrong, no orphaned workers, an output folder never mixed.

- An output folder is one study's: a lock while it is written (a second study fails at
  once, exit 2; a lock left by a dead process is stale), and a marker with the plan's
  hash, so that a folder jointbench did not write, or one of another plan, is refused
  unless ``--resume`` (same plan) or ``--force``.
- Workers die with their parent: SIGKILL or SIGTERM to ``jointbench study``, Ctrl-C once
  and twice, a worker crash; each test counts the processes left in the study's process
  group (``/proc``; psutil is not installed).
- Validation: ``n_static`` beyond the recording, non-positive SDs and a singular Σy in a
  noise file, a truncated table under ``jointbench report``, file-system errors (exit 2,
  one line naming the path, ``train`` before it trains).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jointbench import cli
from jointbench.evaluation.tables import Table
from jointbench.testing.processes import STUDY_TOML, start_study, wait_for_units, worker_doc

pytestmark = pytest.mark.usefixtures("standin_estimators", "self_killing_estimator")

REPO = Path(__file__).resolve().parents[1]

#: A small study whose units take a while (so that workers are busy when it is stopped).
SLOW_TOML = STUDY_TOML.replace("particles = 48", "particles = 400").replace(
    "duration_s = 1.5", "duration_s = 3.0"
)
TINY_TOML = """
[study]
name = "tiny"
seeds = [{seed}]
[data]
source = "synthetic"
seed = 4
exercises = ["back-knee"]
duration_s = 1.5
[[estimators]]
name = "passthrough"
[[estimators]]
name = "geometric"
[comparisons]
baselines = ["passthrough"]
[executor]
name = "serial"
[output]
dir = "{out}"
figures = false
timeseries = 0
"""


def _study(tmp_path: Path, out: Path, seed: int = 0, *extra: str) -> tuple[int, str]:
    config = tmp_path / f"tiny{seed}.toml"
    config.write_text(TINY_TOML.format(seed=seed, out=out))
    return _cli(["study", str(config), "--quiet", *extra])


def _cli(argv: list[str]) -> tuple[int, str]:
    """Exit code and stderr of ``jointbench ARGV`` run in this process."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, err.getvalue()


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert "Traceback" not in err
    assert lines and lines[-1].startswith("jointbench: error: "), err
    return lines[-1]


# --- processes ---------------------------------------------------------------------------


def _group(pgid: int) -> list[int]:
    """Live (non-zombie) processes of process group ``pgid``, from /proc."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(entry.name))
    return pids


def _wait_group_empty(pgid: int, seconds: float) -> list[int]:
    """Poll until the group is empty or ``seconds`` pass; the processes left."""
    deadline = time.monotonic() + seconds
    while (left := _group(pgid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _busy_study(tmp_path: Path) -> subprocess.Popen:
    """``jointbench study`` (2 local workers) started and running its units."""
    config = tmp_path / "slow.toml"
    config.write_text(SLOW_TOML.format(out=tmp_path / "out"))
    proc = start_study(config)
    wait_for_units(tmp_path / "out" / "units", proc, at_least=1)
    assert len(_group(proc.pid)) >= 3, "the study and its two workers"
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_die_with_the_main_process(tmp_path, sig):
    proc = _busy_study(tmp_path)
    try:
        os.kill(proc.pid, sig)  # the main process only, as `timeout` or a scheduler
        _, err = proc.communicate(timeout=20)
        left = _wait_group_empty(proc.pid, 5.0)
    finally:
        _kill_group(proc.pid)
    assert left == [], f"orphaned workers after {sig!r}: {left}"
    if sig == signal.SIGTERM:  # a clean stop: one line, resumable
        assert proc.returncode == 130, err
        assert "--resume" in _one_error_line(err)


@pytest.mark.slow
@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_once_or_twice_leaves_no_process_and_never_hangs(tmp_path, presses):
    # A double Ctrl-C hung once in 25 tries in the issue: repeat it, each bounded.
    for attempt in range(2 if presses == 2 else 1):
        run = tmp_path / f"try{attempt}"
        run.mkdir()
        proc = _busy_study(run)
        try:
            for _ in range(presses):
                os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole group
                time.sleep(0.05)
            _, err = proc.communicate(timeout=15)
            left = _wait_group_empty(proc.pid, 5.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"Ctrl-C x{presses} hung (attempt {attempt})")
        finally:
            _kill_group(proc.pid)
            proc.communicate()
        assert proc.returncode == 130, err
        assert "Traceback" not in err
        assert left == []


def _children() -> set[int]:
    me = os.getpid()
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rpartition(")")[2].split()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z":
                out.add(int(entry.name))
    return out


@pytest.mark.slow
def test_a_crashing_worker_leaves_no_process(tmp_path):

    from jointbench.evaluation import pipeline
    from jointbench.evaluation.studies.config import parse_study

    before = _children()
    doc = worker_doc(tmp_path / "out", tmp_path / "marker", always=True)
    outcome = pipeline.run_study(parse_study(doc, "dying.toml"))
    assert outcome.failed == 4  # the self-killing units, recorded
    deadline = time.monotonic() + 5
    while _children() - before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _children() - before == set()


# --- an output folder owned by one study --------------------------------------------------


def test_a_second_study_on_a_busy_folder_fails_at_once(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom jointbench.evaluation.studies import outdir\n"
            f"with outdir.locked({str(out)!r}):\n    print('held', flush=True)\n"
            "    time.sleep(30)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        started = time.monotonic()
        code, err = _study(tmp_path, out)
        assert time.monotonic() - started < 5
    finally:
        holder.kill()
        holder.communicate()
    assert code == 2
    line = _one_error_line(err)
    assert f"{out}: this output folder is in use" in line and f"pid {holder.pid}" in line
    assert not (out / "units").exists()


def test_a_stale_lock_of_a_dead_process_is_taken(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".jointbench.lock").write_text(
        f'{{"pid": {dead.pid}, "host": "{os.uname().nodename}", "time": 0, "command": "x"}}'
    )
    code, err = _study(tmp_path, out)
    assert code == 0, err
    assert not (out / ".jointbench.lock").exists()  # released after the study


@pytest.mark.slow
def test_the_loser_of_two_identical_concurrent_studies_gets_the_lock_message(tmp_path):
    config = tmp_path / "slow.toml"
    config.write_text(SLOW_TOML.format(out=tmp_path / "out"))
    first = start_study(config)
    try:
        wait_for_units(tmp_path / "out" / "units", first, at_least=1)
        second = start_study(config)
        _, err = second.communicate(timeout=60)
    finally:
        _kill_group(first.pid)
        first.communicate()
    assert second.returncode == 2, err
    line = _one_error_line(err)
    assert "in use by another jointbench" in line and ".tmp" not in line


def test_out_dot_with_the_users_own_report_is_refused(tmp_path, monkeypatch):
    (tmp_path / "report.md").write_text("my own notes\n")
    (tmp_path / "summary.csv").write_text("mine\n")
    monkeypatch.chdir(tmp_path)
    code, err = _study(tmp_path, Path("."))
    assert code == 2
    assert "not a jointbench study folder" in _one_error_line(err)
    assert (tmp_path / "report.md").read_text() == "my own notes\n"
    assert (tmp_path / "summary.csv").read_text() == "mine\n"


def test_another_seed_on_the_same_folder_is_refused_or_replaced_with_force(tmp_path):
    out = tmp_path / "out"
    assert _study(tmp_path, out, seed=0)[0] == 0
    code, err = _study(tmp_path, out, 1)
    assert code == 2
    assert "another study plan" in _one_error_line(err)
    assert set(Table.read_csv(out / "trials.csv")["seed"]) == {0}  # untouched
    code, err = _study(tmp_path, out, 1, "--force")
    assert code == 0, err
    # Every table comes from the seed-1 run.
    for name in ("trials.csv", "frames.csv", "repetitions.csv"):
        assert set(Table.read_csv(out / name)["seed"]) == {1}, name
    assert list((out / "units").glob("*__s0__*")) == []
    assert f"report: {out / 'report.md'}" in err


def test_the_same_study_again_needs_resume_and_resume_of_another_plan_is_refused(tmp_path):
    out = tmp_path / "out"
    assert _study(tmp_path, out)[0] == 0
    code, err = _study(tmp_path, out)
    assert code == 2 and "--resume" in _one_error_line(err)
    code, err = _study(tmp_path, out, 0, "--resume")
    assert code == 0, err
    code, err = _study(tmp_path, out, 3, "--resume")
    assert code == 2 and "another study plan" in _one_error_line(err)


@pytest.mark.slow
def test_staggered_studies_report_line_points_at_its_own_run(tmp_path):
    config = tmp_path / "slow.toml"
    config.write_text(SLOW_TOML.format(out=tmp_path / "out").replace("[0, 1, 2]", "[0]"))
    first = start_study(config)
    try:
        wait_for_units(tmp_path / "out" / "units", first, at_least=1)
        code, err = _study(tmp_path, tmp_path / "out", 7)  # the second, meanwhile
        _, first_err = first.communicate(timeout=120)
    finally:
        _kill_group(first.pid)
    assert code == 2 and "in use" in _one_error_line(err)
    assert first.returncode == 0, first_err
    report = tmp_path / "out" / "report.md"
    assert f"report: {report}" in first_err
    assert set(Table.read_csv(tmp_path / "out" / "trials.csv")["seed"]) == {0}


# --- report reads complete tables only -----------------------------------------------------


@pytest.fixture()
def finished(tmp_path) -> Path:
    out = tmp_path / "done"
    code, err = _study(tmp_path, out)
    assert code == 0, err
    return out


def test_report_refuses_a_truncated_summary(finished):
    path = finished / "summary.csv"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # cut mid-line
    code, err = _cli(["report", str(finished)])
    assert code == 2
    assert f"{path}: truncated" in _one_error_line(err)


def test_report_refuses_a_summary_missing_rows(finished):
    path = finished / "summary.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-3]))  # whole lines gone: only the counts tell
    code, err = _cli(["report", str(finished)])
    assert code == 2
    assert f"{path}:" in _one_error_line(err) and "rows" in _one_error_line(err)


def test_report_refuses_trials_short_of_the_plan(finished):
    path = finished / "trials.csv"
    (finished / ".jointbench-study.json").unlink()  # an older folder: no recorded counts
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))
    code, err = _cli(["report", str(finished)])
    assert code == 2
    assert "units of plan.json" in _one_error_line(err)


def test_report_of_a_complete_folder_still_works(finished):
    code, err = _cli(["report", str(finished)])
    assert code == 0, err


# --- file-system errors: exit 2, one line naming the path ---------------------------------


#: As root, permission bits bind only without these capabilities (setpriv drops them).
_NO_DAC = "-dac_override,-dac_read_search"


def _as_unprivileged(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``jointbench ARGV`` in a subprocess for which permission bits hold (even as root)."""
    prefix = []
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.fail("running as root without setpriv: cannot make a folder read-only")
        prefix = ["setpriv", f"--inh-caps={_NO_DAC}", f"--bounding-set={_NO_DAC}"]
    return subprocess.run(
        [*prefix, sys.executable, "-m", "jointbench.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )


@pytest.fixture()
def read_only(tmp_path):
    """``tmp_path`` holding a read-only folder ``ro``."""
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    yield tmp_path
    (tmp_path / "ro").chmod(0o755)


@pytest.mark.parametrize("sub", ["", "new/sub"])
def test_study_on_a_read_only_out_exits_2_naming_it(read_only, sub):
    config = read_only / "tiny.toml"
    config.write_text(TINY_TOML.format(seed=0, out=read_only / "x"))
    out = read_only / "ro" / sub if sub else read_only / "ro"
    done = _as_unprivileged(["study", str(config), "--quiet", "--out", str(out)], read_only)
    assert done.returncode == 2, done.stderr
    line = _one_error_line(done.stderr)
    assert str(read_only / "ro") in line and "internal error" not in line


def test_run_on_a_read_only_out_exits_2_naming_it(read_only):
    out = read_only / "ro"
    done = _as_unprivileged(
        ["run", "passthrough", "synthetic:back-knee", "--out", str(out)], read_only
    )
    assert done.returncode == 2, done.stderr
    assert str(out) in _one_error_line(done.stderr)


@pytest.mark.parametrize("command", ["study", "run"])
def test_an_existing_file_as_out_exits_2(tmp_path, command):
    file = tmp_path / "a-file"
    file.write_text("x")
    if command == "study":
        code, err = _study(tmp_path, file)
    else:
        code, err = _cli(["run", "passthrough", "synthetic:back-knee", "--out", str(file)])
    assert code == 2
    line = _one_error_line(err)
    assert f"{file}: exists and is not a folder" in line
    assert file.read_text() == "x"


def test_train_checks_its_out_before_training(tmp_path):
    config = tmp_path / "train.toml"
    root = REPO / "tests" / "data" / "uiprmd_tiny"
    config.write_text(f'[static]\nsource = "ui-prmd"\nroot = "{root}"\n')
    out_dir = tmp_path / "a-folder"
    out_dir.mkdir()
    started = time.monotonic()
    code, err = _cli(["train", str(config), "--out", str(out_dir)])
    assert time.monotonic() - started < 2.0  # no training first
    assert code == 2
    assert f"{out_dir}: is a folder" in _one_error_line(err)


# --- validation ---------------------------------------------------------------------------


def test_n_static_beyond_the_recording_is_an_error_not_a_clamp(tmp_path):
    code, err = _cli(
        ["run", "passthrough", "synthetic:back-knee", "--duration", "2", "--n-static", "500"]
        + ["--out", str(tmp_path)]
    )
    assert code == 2
    line = _one_error_line(err)
    assert "n_static = 500" in line and "only 60 frames" in line


def test_n_static_beyond_the_trials_fails_the_study_units_with_the_reason(tmp_path):
    out = tmp_path / "out"
    code, err = _study(tmp_path, out, 0)
    assert code == 0
    config = tmp_path / "big.toml"
    config.write_text(
        TINY_TOML.format(seed=0, out=tmp_path / "big") + "[calibration]\nn_static = 500\n"
    )
    code, err = _cli(["study", str(config), "--quiet"])
    assert code == 1  # every unit failed, recorded: not exit 0 with clamped numbers
    trials = Table.read_csv(tmp_path / "big" / "trials.csv")
    assert set(trials["status"]) == {"failed"}
    assert all("n_static = 500" in e for e in trials["error"])


def _noise_file(path: Path, step_deg=None, obs_mm=None, corr=None) -> Path:
    from jointbench.estimators.noise import NoiseModel

    paper = NoiseModel.paper()
    step = np.rad2deg(paper.step_sd) if step_deg is None else np.asarray(step_deg, float)
    obs = paper.obs_sd * 1000 if obs_mm is None else np.asarray(obs_mm, float)
    lines = [
        "[noise]",
        f"step_sd_deg = {list(map(float, step))}",
        f"obs_sd_mm = {list(map(float, obs))}",
    ]
    if corr is not None:
        lines.append("obs_corr = [" + ", ".join(str(list(map(float, r))) for r in corr) + "]")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    "case",
    ["zero-steps", "one-zero-step", "negative-step", "corr-one", "corr-minus-one", "non-pd"],
)
def test_a_bad_noise_file_is_rejected_naming_it(tmp_path, case):
    n_dof, n_obs = 19, 36
    step, corr = None, None
    if case == "zero-steps":
        step = np.zeros(n_dof)
    elif case == "one-zero-step":
        step = np.full(n_dof, 2.0)
        step[14] = 0.0
    elif case == "negative-step":
        step = np.full(n_dof, 2.0)
        step[3] = -1.0
    elif case in ("corr-one", "corr-minus-one"):
        corr = np.eye(n_obs)
        corr[0, 3] = corr[3, 0] = 1.0 if case == "corr-one" else -1.0
    else:  # unit diagonal, |r| <= 1, but not positive definite
        corr = np.eye(n_obs)
        corr[0, 1] = corr[1, 0] = corr[1, 2] = corr[2, 1] = 0.9
        corr[0, 2] = corr[2, 0] = -0.9
    path = _noise_file(tmp_path / "noise.toml", step_deg=step, corr=corr)
    code, err = _cli(
        ["run", "ukf", "synthetic:back-knee", "--noise", str(path), "--out", str(tmp_path)]
    )
    assert code == 2
    line = _one_error_line(err)
    assert str(path) in line
    assert ("step_sd_deg" in line) if "step" in case else ("obs_corr" in line)


def test_without_flock_a_live_holder_blocks_and_a_dead_one_is_stale(tmp_path):
    """The fallback for file systems without flock: the lock file's pid decides."""
    import json

    from jointbench.evaluation.studies import outdir

    lock = tmp_path / outdir.LOCK_FILE
    host = os.uname().nodename
    lock.write_text(json.dumps({"pid": os.getppid(), "host": host, "time": 0, "command": "c"}))
    with pytest.raises(outdir.OutputFolderError, match=f"in use .*pid {os.getppid()}"):
        outdir._acquire_exclusive(tmp_path, lock)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(json.dumps({"pid": dead.pid, "host": host, "time": 0, "command": "c"}))
    outdir._acquire_exclusive(tmp_path, lock)
    assert json.loads(lock.read_text())["pid"] == os.getpid()


def test_an_interrupted_exit_is_bounded_even_if_a_thread_never_ends(tmp_path):
    # The interpreter joins non-daemon threads at exit: one that never ends would hang
    # the process forever, as a wedged pool thread did once after Ctrl-C's message.
    script = (
        "import sys, threading\n"
        "from jointbench import cli\n"
        "threading.Thread(target=threading.Event().wait).start()\n"
        "cli.bounded_exit(cli.EXIT_INTERRUPTED, 0.5)\n"
        "sys.exit(cli.EXIT_INTERRUPTED)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], timeout=30, capture_output=True)
    assert proc.returncode == 130, proc.stderr
