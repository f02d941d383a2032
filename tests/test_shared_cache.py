"""A study's workers compute a shared value (a trial's calibration) once, through a folder."""

import multiprocessing
import pickle
import time
from pathlib import Path

import pytest

from jointbench.evaluation.studies import shared_cache
from jointbench.evaluation.studies.shared_cache import computed_once


def _slow_compute_logged(folder: str, log: str) -> list[int]:
    def compute():
        with open(log, "a") as f:
            f.write("computed\n")
        time.sleep(0.5)  # long enough that the other process asks meanwhile
        return [1, 2, 3]

    return computed_once(Path(folder), ("calibration", "trial-1"), compute)


def _worker(folder: str, log: str, out: str) -> None:
    value = _slow_compute_logged(folder, log)
    Path(out).write_bytes(pickle.dumps(value))


def test_two_processes_asking_at_once_compute_it_once(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    log = tmp_path / "log"
    ctx = multiprocessing.get_context("spawn")
    procs = [
        ctx.Process(target=_worker, args=(str(shared), str(log), str(tmp_path / f"out{i}")))
        for i in range(2)
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    assert log.read_text().splitlines() == ["computed"]
    values = [pickle.loads((tmp_path / f"out{i}").read_bytes()) for i in range(2)]
    assert values == [[1, 2, 3], [1, 2, 3]]


def test_without_a_folder_each_call_computes(tmp_path):
    calls = []
    for folder in (None, tmp_path / "not-there"):
        assert computed_once(folder, "k", lambda: calls.append(1) or "v") == "v"
    assert len(calls) == 2


def test_a_value_that_fails_is_not_cached(tmp_path):
    def boom():
        raise ValueError("no static frames")

    with pytest.raises(ValueError, match="no static frames"):
        computed_once(tmp_path, "k", boom)
    assert computed_once(tmp_path, "k", lambda: 7) == 7
    assert computed_once(tmp_path, "k", lambda: 8) == 7  # now cached


def test_a_damaged_file_is_recomputed_not_trusted(tmp_path):
    (tmp_path / f"{shared_cache.cache_name('k')}.pkl").write_bytes(b"\x80\x05 truncated")
    assert computed_once(tmp_path, "k", lambda: "fresh") == "fresh"
    assert computed_once(tmp_path, "k", lambda: "again") == "fresh"
