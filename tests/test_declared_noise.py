"""An estimator config that declares ``noise = "trained"`` is refused the paper's noise model.

Refused, not warned: a study (or ``run``) that would give ``pf-real`` the paper's Table 1
noise would exit 0 with numbers of a configuration nobody asked for, and a warning in
trials.csv is read after the numbers, if at all.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from jointbench import cli
from jointbench.estimators import registry
from jointbench.evaluation.studies.config import CONFIGS_DIR, parse_study
from jointbench.types.errors import ConfigError

ESTIMATORS = CONFIGS_DIR / "estimators"
NOISE_FILE = CONFIGS_DIR / "noise" / "uiprmd-s01.toml"


def _doc(entry: dict, noise: str = "paper") -> dict:
    return {
        "study": {"name": "declared"},
        "data": {"source": "synthetic", "exercises": ["step"], "duration_s": 2.0},
        "noise": {"model": noise},
        "estimators": [{"name": "passthrough"}, entry],
        "executor": {"name": "serial"},
    }


def _clean_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jointbench: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


@pytest.mark.parametrize("name", ["pf-real", "pf-partitioned"])
def test_the_shipped_configs_that_ask_for_a_trained_model_declare_it(name):
    assert registry.read_config(ESTIMATORS / f"{name}.toml").noise == "trained"


def test_the_papers_configs_declare_nothing():
    for name in ("pf", "ukf", "dls-ik", "passthrough", "geometric"):
        assert registry.read_config(ESTIMATORS / f"{name}.toml").noise is None, name


@pytest.mark.parametrize("name", ["pf-real", "pf-partitioned"])
def test_a_study_giving_it_the_papers_model_is_refused(name):
    with pytest.raises(ConfigError) as info:
        parse_study(_doc({"config": f"estimators/{name}.toml"}), "s.toml")
    message = str(info.value)
    assert "\n" not in message
    for fragment in (
        "s.toml: estimators.1:",
        f"{name}.toml",
        'estimator.noise = "trained"',
        "noise.model = FILE",
        "estimators.1.noise = FILE",
        "jointbench train",
        "[training]",
    ):
        assert fragment in message, (fragment, message)


@pytest.mark.parametrize(
    "entry, noise",
    [
        ({"config": "estimators/pf-real.toml"}, str(NOISE_FILE)),  # the study's trained model
        ({"config": "estimators/pf-real.toml", "noise": str(NOISE_FILE)}, "paper"),
        ({"config": "estimators/pf-real.toml", "noise": "paper"}, "paper"),  # on purpose
        ({"config": "estimators/pf.toml"}, "paper"),  # the paper's filter: no declaration
    ],
)
def test_a_trained_model_or_a_deliberate_choice_is_accepted(entry, noise):
    config = parse_study(_doc(entry, noise), "s.toml")
    assert len(config.estimators) == 2


def test_the_refusal_is_one_line_exit_2_from_the_cli(capsys, tmp_path):
    study = tmp_path / "s.toml"
    study.write_text(
        'estimators = ["passthrough", "estimators/pf-real.toml"]\n'
        '[data]\nsource = "synthetic"\nexercises = ["step"]\nduration_s = 2.0\n'
    )
    code = cli.main(["study", str(study), "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    _clean_error(code, err, "pf-real.toml", 'estimator.noise = "trained"', "noise.model")
    assert not (tmp_path / "o").exists()  # refused before anything ran
    # The same study told on the command line which model to use runs the check again.
    code = cli.main(
        ["study", str(study), "--out", str(tmp_path / "o"), "--set", "noise.model=paper"]
    )
    _, err = capsys.readouterr()
    _clean_error(code, err, "(set on the command line)")


def test_run_refuses_it_without_noise(capsys):
    code = cli.main(["run", "pf-real", "synthetic:step", "--duration", "2"])
    _, err = capsys.readouterr()
    _clean_error(code, err, "pf-real.toml", 'estimator.noise = "trained"', "--noise FILE")


def test_run_accepts_it_with_a_trained_model(capsys, tmp_path):
    code = cli.main(
        [
            "run", "pf-real", "synthetic:step", "--duration", "2", "--set", "particles=16",
            "--noise", str(NOISE_FILE), "--out", str(tmp_path),
        ]
    )  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 0, err


@pytest.mark.parametrize("value", ["paper", "bogus", 1])
def test_the_declaration_is_validated(tmp_path, value):
    path = tmp_path / "e.toml"
    text = f'"{value}"' if isinstance(value, str) else str(value)
    path.write_text(f'[estimator]\nname = "pf"\nnoise = {text}\n')
    with pytest.raises(ConfigError, match=r"e\.toml.*estimator\.noise"):
        registry.read_config(Path(path))
