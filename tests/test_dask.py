"""The Dask executor: the same study on a real Dask cluster gives the local run's tables.

The cluster is real: a scheduler and worker processes on loopback (127.0.0.1), the
workers importing jointbench from this installation. The estimators are real ones
(passthrough and a small PF, which draws from the unit's generator so that the seeds
matter): stand-ins registered in this process would not exist in the spawned workers.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

from jointbench import cli  # noqa: E402
from jointbench.estimators.registry import ConfigError  # noqa: E402
from jointbench.evaluation import pipeline  # noqa: E402
from jointbench.evaluation.reporting import report  # noqa: E402
from jointbench.evaluation.studies import executors  # noqa: E402
from jointbench.evaluation.studies import runner as study  # noqa: E402
from jointbench.evaluation.studies.config import parse_study  # noqa: E402
from jointbench.evaluation.studies.executors import ExecutorSettings  # noqa: E402
from jointbench.testing.study_outputs import assert_same_study_tables  # noqa: E402


def small_doc(out: Path, executor: dict) -> dict:
    """2 synthetic trials x 2 estimators x 2 seeds."""
    return {
        "study": {"name": "dask-small", "seeds": [0, 1]},
        "data": {
            "source": "synthetic",
            "seed": 3,
            "exercises": ["back-knee", "side-hip"],
            "duration_s": 1.5,
        },
        "estimators": [{"name": "passthrough"}, {"name": "pf", "params": {"particles": 32}}],
        "comparisons": {"baselines": ["passthrough"]},
        "executor": executor,
        "output": {"dir": str(out), "figures": False, "timeseries": 0},
    }


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    """The study on the local process pool: the reference."""
    out = tmp_path_factory.mktemp("local")
    outcome = pipeline.run_study(parse_study(small_doc(out, {"name": "local"}), "small.toml"))
    assert outcome.total == 8 and outcome.failed == 0
    return out


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster started here: scheduler and 2 worker processes on loopback."""
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as c:
        yield c


def test_dask_on_an_existing_cluster_gives_the_local_tables(local_run, cluster, tmp_path):
    address = cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    config = parse_study(small_doc(tmp_path, {"name": "dask", "scheduler": address}), "small.toml")
    assert config.executor == ExecutorSettings(name="dask", workers=2, scheduler=address)
    outcome = pipeline.run_study(config)
    assert (outcome.total, outcome.ran, outcome.failed) == (8, 8, 0)
    assert_same_study_tables(local_run, tmp_path)
    # The units really ran in the cluster's worker processes, not in this one.
    with distributed.Client(address, set_as_default=False) as client:
        pids = set(client.run(lambda: __import__("os").getpid()).values())
    assert len(pids) == 2 and __import__("os").getpid() not in pids


@pytest.mark.slow  # 7.0 s measured (--durations): starts and stops a local Dask cluster
def test_dask_without_an_address_starts_a_local_cluster(local_run, tmp_path):
    config = parse_study(small_doc(tmp_path, {"name": "dask", "workers": 2}), "small.toml")
    ex = executors.make_executor(config.executor)
    try:
        info = ex.client.scheduler_info()
        workers = info["workers"]
        assert len(workers) == 2
        assert all(w["nthreads"] == 1 for w in workers.values())
        assert info["address"].startswith("tcp://127.0.0.1:")
        assert all(addr.startswith("tcp://127.0.0.1:") for addr in workers)
    except BaseException:
        ex.close()
        raise
    specs = study.plan(config)
    ran, skipped = study.run_units(specs, tmp_path, ex)  # closes ex
    assert (ran, skipped) == (8, 0)
    assert ex._cluster is None  # the cluster it started is stopped
    report.write_study(tmp_path, config, study.build_tables(specs, tmp_path, config), specs)
    assert_same_study_tables(local_run, tmp_path)


def test_cli_dask_executor_gives_the_local_tables(local_run, cluster, tmp_path, capsys):
    path = tmp_path / "small.toml"
    doc = small_doc(tmp_path / "out", {"name": "local"})
    path.write_text(_toml(doc))
    code = cli.main(
        [
            "study",
            str(path),
            "--executor",
            "dask",
            "--scheduler",
            cluster.scheduler_address,
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert "8 units, none failed" in err
    assert_same_study_tables(local_run, tmp_path / "out")


def test_unreachable_scheduler_is_bad_input(capsys, tmp_path, monkeypatch):
    from jointbench.evaluation.studies import dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 1)
    path = tmp_path / "small.toml"
    path.write_text(_toml(small_doc(tmp_path / "out", {"name": "local"})))
    # A port on loopback nobody listens on (the discard port, never served here).
    code = cli.main(
        ["study", str(path), "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9", "--quiet"]
    )
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'" in err
    assert not (tmp_path / "out" / "units").exists()  # nothing written before it failed


def test_missing_dask_names_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    monkeypatch.delitem(sys.modules, "jointbench.evaluation.studies.dask_executor", raising=False)
    monkeypatch.delitem(executors._FACTORIES, "dask", raising=False)
    with pytest.raises(ConfigError, match=r"pip install 'jointbench\[dask\]'"):
        executors.make_executor(ExecutorSettings(name="dask"))
    path = tmp_path / "small.toml"
    path.write_text(_toml(small_doc(tmp_path / "out", {"name": "dask"})))
    code = cli.main(["study", str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "needs distributed, which is not installed: pip install 'jointbench[dask]'" in err


def _toml(doc: dict) -> str:
    """A study document as TOML (tables of scalars and lists, and arrays of tables)."""
    lines = []

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)

    for section, body in doc.items():
        if isinstance(body, list):
            for entry in body:
                lines.append(f"[[{section}]]")
                lines += [f"{k} = {value(v)}" for k, v in entry.items()]
        else:
            lines.append(f"[{section}]")
            lines += [f"{k} = {value(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


def test_a_unit_whose_worker_dies_is_yielded_as_lost(cluster):
    """Dask reschedules a unit whose worker died; once it has killed workers more than
    ``allowed-failures`` times it comes back as UnitLost (recorded as failed), and the
    other units still give their results. (Last in this module: it costs a worker.)"""
    from jointbench.evaluation.studies import dask_executor
    from jointbench.evaluation.studies.executors import UnitLost

    cluster.scheduler.allowed_failures = 0  # give up on the first death (default 3)
    ex = dask_executor.DaskExecutor(workers=1, scheduler=cluster.scheduler_address)
    with ex:
        # The killer is submitted last and waits before dying, so that no other unit is
        # still queued on its worker (Dask counts those as suspects too). The workers
        # import this module: LocalCluster's spawned processes inherit our sys.path.
        out = dict(ex.imap_unordered(_kill_worker_on_3, [0, 1, 2, 3]))
    assert set(out) == {0, 1, 2, 3}
    assert [out[i] for i in (0, 1, 2)] == [0, 10, 20]
    assert isinstance(out[3], UnitLost) and "worker processes died" in out[3].message


def _kill_worker_on_3(x: int) -> int:
    import os
    import time

    if x == 3:
        time.sleep(0.5)
        os._exit(7)
    return 10 * x
