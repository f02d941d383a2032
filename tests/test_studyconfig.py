"""Study configs: every shipped one loads; bad keys and values fail naming them."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.studies import config as studyconfig
from jointbench.evaluation.studies.config import (
    STUDIES_DIR,
    apply_overrides,
    load_study,
    parse_study,
    parse_value,
)

SHIPPED = sorted(STUDIES_DIR.glob("*.toml"))
UIPRMD_SAMPLE = Path(__file__).resolve().parents[2] / "shared" / "data" / "ui-prmd"


def base_doc() -> dict:
    return {
        "study": {"name": "t", "seeds": [0]},
        "data": {"source": "synthetic", "seed": 1, "exercises": ["step"], "duration_s": 2.0},
        "estimators": [{"name": "passthrough"}, {"name": "pf", "sweep": {"particles": [8, 16]}}],
        "comparisons": {"baselines": ["passthrough"]},
    }


def parse(doc: dict, set_keys: set[str] | None = None):
    return parse_study(doc, "my-study.toml", set_keys)


def test_the_issue_configs_are_shipped():
    assert {p.stem for p in SHIPPED} >= {"paper-synthetic", "ui-prmd"}


def _overrides_for(path: Path) -> list[str]:
    """Point UI-PRMD configs at the shared sample (they default to a relative path)."""
    with path.open("rb") as f:
        source = tomllib.load(f).get("data", {}).get("source")
    if source != "ui-prmd":
        return []
    if not UIPRMD_SAMPLE.is_dir():
        pytest.skip(f"the UI-PRMD sample is not at {UIPRMD_SAMPLE}")
    return [f"data.root={UIPRMD_SAMPLE}"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_config_loads_and_round_trips(path):
    config = load_study(path, _overrides_for(path))
    assert config.name == path.stem
    assert config.comparisons and all(b != e for b, e in config.comparisons)
    # The resolved config, written back as TOML, is the same study.
    text = studyconfig.to_toml(config.resolved)
    again = parse_study(tomllib.loads(text), "resolved.toml")
    assert [e.label for e in again.estimators] == [e.label for e in config.estimators]
    assert [e.params for e in again.estimators] == [e.params for e in config.estimators]
    assert again.data == config.data and again.alignment == config.alignment
    assert again.comparisons == config.comparisons


@pytest.mark.parametrize("name", ["paper-synthetic", "ui-prmd"])
def test_issue_configs_run_every_estimator(name):
    config = load_study(name, _overrides_for(STUDIES_DIR / f"{name}.toml"))
    assert {e.name for e in config.estimators} >= {
        "pf",
        "ukf",
        "dls-ik",
        "passthrough",
        "geometric",
    }


def test_paper_synthetic_is_the_papers_design():
    config = load_study("paper-synthetic")
    assert config.data.exercises == ("back-knee", "sit-front-knee", "side-hip", "step", "tandem")
    pf = [e for e in config.estimators if e.family == "pf"]
    assert [e.label for e in pf] == [f"pf[particles={n}]" for n in (128, 512, 2048)]
    assert {b for b, _ in config.comparisons} == {"passthrough"}


def test_sweep_expands_into_labelled_entries():
    config = parse(base_doc())
    labels = [e.label for e in config.estimators]
    assert labels == ["passthrough", "pf[particles=8]", "pf[particles=16]"]
    assert [e.params_text for e in config.estimators] == ["", "particles=8", "particles=16"]
    assert config.comparisons == (
        ("passthrough", "pf[particles=8]"),
        ("passthrough", "pf[particles=16]"),
    )


def test_string_shorthand_for_estimators():
    doc = base_doc()
    doc["estimators"] = ["passthrough", "estimators/ukf.toml"]
    config = parse(doc)
    assert [e.name for e in config.estimators] == ["passthrough", "ukf"]
    assert config.estimators[1].source.endswith("ukf.toml")


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda d: d.update(colour="red"), "unknown key 'colour'; allowed at the top level"),
        (lambda d: d["study"].update(seed=3), "unknown key 'study.seed'; allowed in [study]"),
        (lambda d: d["data"].update(subject=[1]), "unknown key 'data.subject'"),
        (lambda d: d.update(alignment={"ofset": "none"}), "unknown key 'alignment.ofset'"),
        (lambda d: d["estimators"][0].update(parms={}), "unknown key 'estimators.0.parms'"),
    ],
)
def test_unknown_keys_fail_naming_file_and_key(edit, expected):
    doc = base_doc()
    edit(doc)
    with pytest.raises(ConfigError) as err:
        parse(doc)
    assert expected in str(err.value)
    assert str(err.value).startswith("my-study.toml: ")


def _set(table: str, **values):
    """An edit of a base document: update (or create) one of its tables."""
    return lambda d: d.setdefault(table, {}).update(values)


def _estimator(i: int, **values):
    return lambda d: d["estimators"][i].update(values)


BAD_VALUES = [
    (_set("data", source="kinect"), "data.source: 'kinect' is not allowed; allowed: synthetic,"),
    (_set("data", exercises=["jump"]), "data.exercises: 'jump' is not allowed"),
    (_set("data", duration_s=-1.0), "data.duration_s must be positive"),
    (_set("data", duration_s=0.5), "data.duration_s must exceed the generator's 1 s"),
    (_set("data", seed="x"), "data.seed must be an integer, got a string"),
    (_set("study", seeds=[1, 1]), "study.seeds must be distinct"),
    (_set("alignment", offset="mean"), "alignment.offset: 'mean' is not allowed; allowed: none,"),
    (_set("alignment", max_lag_s=0), "alignment.max_lag_s must be positive"),
    (_set("alignment", angle="r_elbow.rotation"), "alignment.angle"),
    (_set("alignment", angle="r_knee.rotation"), "cannot be computed from positions"),
    (_set("executor", workers=0), "executor.workers must be positive"),
    (_set("executor", name="cloud"), "executor.name: 'cloud' is not allowed"),
    (_set("scoring", joints=["r_ankle"]), "scoring.joints: 'r_ankle' is not allowed"),
    (_set("comparisons", baselines=["nite"]), "comparisons.baselines: 'nite' is not allowed"),
    (lambda d: d["estimators"].append({"name": "kalman"}), "unknown estimator 'kalman'"),
    (_estimator(1, sweep={"particles": [0]}), "particles"),
    (_estimator(1, sweep={"particles": 64}), "estimators.1.sweep.particles must be a non-empty"),
    (_estimator(1, sweep={}, params={"particles": [8, 16]}), "under 'sweep'"),
    (_estimator(0, config="estimators/pf.toml"), "exactly one of 'config'"),
    (lambda d: d["estimators"].append({"config": "nope.toml"}), "no such estimator config"),
    (lambda d: d["estimators"].append({"name": "passthrough"}), "two estimators are labelled"),
    (lambda d: d.pop("estimators"), "'estimators' is required"),
    (lambda d: d["data"].pop("source"), "data.source is required"),
    (_set("noise", model="no-such-noise.toml"), "noise.model"),
    (
        lambda d: d.update(data={"source": "ui-prmd", "root": "/no/such/folder"}),
        "data.root: no such folder '/no/such/folder'",
    ),
    (
        lambda d: d.update(data={"source": "ui-prmd", "subjects": ["s01"]}),
        "data.subjects must be an array of integers",
    ),
    (lambda d: d.update(data={"source": "csv"}), "data.trials must list at least one"),
]


@pytest.mark.parametrize("edit, expected", BAD_VALUES)
def test_bad_values_fail_naming_the_key(edit, expected):
    doc = copy.deepcopy(base_doc())
    edit(doc)
    with pytest.raises(ConfigError) as err:
        parse(doc)
    assert expected in str(err.value)


def test_parse_value_reads_toml_or_plain_strings():
    assert parse_value("[3, 4]") == [3, 4]
    assert parse_value("2.5") == 2.5
    assert parse_value("true") is True
    assert parse_value('"quoted"') == "quoted"
    assert parse_value("/data/ui-prmd") == "/data/ui-prmd"
    assert parse_value("paper") == "paper"


def test_overrides_set_nested_keys_and_array_elements():
    doc = base_doc()
    keys = apply_overrides(
        doc,
        ["data.duration_s=3", "estimators.1.sweep.particles=[4]", "alignment.lag=xcorr"],
    )
    assert doc["data"]["duration_s"] == 3
    assert doc["estimators"][1]["sweep"]["particles"] == [4]
    assert doc["alignment"] == {"lag": "xcorr"}
    assert keys == {"data.duration_s", "estimators.1.sweep.particles", "alignment.lag"}
    with pytest.raises(ConfigError, match="index below 2"):
        apply_overrides(doc, ["estimators.5.name=pf"])
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        apply_overrides(doc, ["data.seed"])


def test_errors_about_overridden_keys_say_so():
    doc = base_doc()
    keys = apply_overrides(doc, ["executor.workers=-2"])
    with pytest.raises(
        ConfigError, match=r"executor.workers must be positive.*\(set on the command line\)"
    ):
        parse(doc, keys)


def test_load_study_by_name_with_overrides_and_out(tmp_path):
    config = load_study("paper-synthetic", ["data.duration_s=4", "study.seeds=[1,2]"], out=tmp_path)
    assert config.data.duration_s == 4.0 and config.seeds == (1, 2)
    assert config.output.dir == tmp_path
    with pytest.raises(ConfigError, match="no such study config file.*paper-synthetic"):
        load_study("paper-synthetc")


def test_invalid_toml_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\nname = 1\n")
    with pytest.raises(ConfigError, match=r"bad.toml: not valid TOML"):
        load_study(bad)


def test_csv_source_checks_its_files(tmp_path):
    doc = base_doc()
    doc["data"] = {"source": "csv", "trials": [{"sensor": str(tmp_path / "missing.csv")}]}
    with pytest.raises(ConfigError, match="data.trials.0.sensor: no such file"):
        parse(doc)


def test_training_config(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text(
        "[static]\nsource = 'synthetic'\nexercises = ['static']\nduration_s = 2.0\n"
        "[cyclic]\nsource = 'synthetic'\nexercises = ['step']\n[training]\nsymmetric = false\n"
    )
    config = studyconfig.load_training(path)
    assert config.static.exercises == ("static",) and config.cyclic.exercises == ("step",)
    assert config.n_static is None and config.symmetric is False
    path.write_text("[training]\nn_static = 8\n")
    with pytest.raises(ConfigError, match=r"needs a \[static\] or a \[cyclic\] table"):
        studyconfig.load_training(path)
