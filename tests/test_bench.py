"""``jointbench bench --config`` times shipped configurations; ``--reference`` the fused kernel."""

import json
import os
from pathlib import Path

import pytest

from jointbench.evaluation import benchmark

CONFIGS = Path(__file__).resolve().parents[1] / "jointbench" / "configs"


@pytest.fixture
def one_core(monkeypatch):
    """The thread variables set, so that the benchmark runs in this process; affinity restored."""
    for var in benchmark.THREAD_VARIABLES:
        monkeypatch.setenv(var, "1")
    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    yield
    if affinity is not None:
        os.sched_setaffinity(0, affinity)


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def test_config_and_reference_cases(one_core, capsys) -> None:
    argv = ["--estimator", "pf", "--particles", "16", "--frames", "20", "--warmup", "2",
            "--repeat", "3", "--reference",
            "--config", str(CONFIGS / "estimators" / "pf-real.toml"),
            str(CONFIGS / "estimators" / "pf-partitioned.toml"),
            "--noise-model", str(CONFIGS / "noise" / "uiprmd-s01.toml")]  # fmt: skip
    assert benchmark.main(argv) == 0
    ref, pf, real, partitioned = _lines(capsys.readouterr().out)
    assert (ref["estimator"], ref["params"]) == ("reference", {"particles": 16})
    assert 0 < ref["frames"] <= 20 and ref["frames_per_s"] > 0
    assert (pf["estimator"], pf["params"]) == ("pf", {"particles": 16})
    # Paired rounds, one per --repeat: the ratio is their median; the
    # best-of ratio is kept beside it.
    rounds = pf["vs_reference_rounds"]
    assert len(rounds) == 3 and all(r > 0 for r in rounds)
    assert pf["vs_reference"] == pytest.approx(sorted(rounds)[1], abs=1e-3)
    best = pf["frames_per_s"] / ref["frames_per_s"]
    assert pf["vs_reference_best"] == pytest.approx(best, abs=1e-3)
    # The shipped config, as configured: its label, its own particle count (512), no
    # reference at that count in this run, so no ratio.
    assert real["estimator"] == "pf-real" and real["params"]["particles"] == 512
    assert real["params"]["sampling"] == "partitioned"
    assert not any(key.startswith("vs_reference") for key in real)
    # A file with no label of its own is named by the file, not as the registry's "pf".
    assert partitioned["estimator"] == "pf-partitioned"


def test_a_bad_config_path_is_one_clean_error(one_core, capsys) -> None:
    assert benchmark.main(["--estimator", "none", "--config", "no/such.toml"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jointbench bench: error: ") and "no/such.toml" in err


def test_set_reaches_config_cases(one_core, capsys) -> None:
    """``--set`` changes a --config case's hyperparameter as it does a registered one's;
    a key no timed case has is one clean error naming the cases."""
    argv = ["--estimator", "none", "--frames", "6", "--warmup", "0",
            "--config", str(CONFIGS / "estimators" / "pf-real.toml"),
            "--noise-model", str(CONFIGS / "noise" / "uiprmd-s01.toml"),
            "--set", "particles=24"]  # fmt: skip
    assert benchmark.main(argv) == 0
    (real,) = _lines(capsys.readouterr().out)
    assert real["estimator"] == "pf-real" and real["params"]["particles"] == 24
    assert real["params"]["sampling"] == "partitioned"  # the file's others kept

    argv[-1] = "no_such_key=1"
    assert benchmark.main(argv) == 2
    err = capsys.readouterr().err
    assert "--set no_such_key" in err and "pf-real" in err


def test_a_bad_set_value_on_a_config_case_names_the_case(one_core, capsys) -> None:
    argv = ["--estimator", "none", "--frames", "6",
            "--config", str(CONFIGS / "estimators" / "pf-real.toml"),
            "--noise-model", str(CONFIGS / "noise" / "uiprmd-s01.toml"),
            "--set", "particles=-3"]  # fmt: skip
    assert benchmark.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("jointbench bench: error: ") and "pf-real" in err and "particles" in err
