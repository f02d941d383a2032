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
    # No default data root: the key to set is named.
    (
        lambda d: d.update(data={"source": "ui-prmd"}),
        "data.root is required (the folder of a UI-PRMD copy, e.g. --set data.root=PATH)",
    ),
    (_set("data", duration_s=float("nan")), "data.duration_s must be a finite number, got nan"),
    (_set("data", duration_s=float("inf")), "data.duration_s must be a finite number, got inf"),
    (_set("alignment", max_lag_s=float("nan")), "alignment.max_lag_s must be a finite number"),
    (_set("alignment", min_overlap=1.5), "alignment.min_overlap must be at most 1, got 1.5"),
    (_set("data", repetitions=True), "data.repetitions must be an integer, got a boolean"),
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


MULTILINE_STUDY = '''\
[study]
name = "multi-line"
description = """First line,
second line with "quotes", a backslash \\\\ and a tab\\t."""
[data]
source = "synthetic"
exercises = ["step"]
duration_s = 2.0
[[estimators]]
name = "passthrough"
[[estimators]]
name = "geometric"
[executor]
name = "serial"
[output]
frames = false
figures = false
timeseries = 0
'''


def test_multiline_description_round_trips_through_config_resolved_toml(tmp_path):
    """A study writes config.resolved.toml; that file parses and is the same study."""
    from jointbench import cli

    path = tmp_path / "multi-line.toml"
    path.write_text(MULTILINE_STUDY)
    config = load_study(path)
    assert "\n" in config.description and '"quotes"' in config.description
    out = tmp_path / "out"
    assert cli.main(["study", str(path), "--out", str(out), "--quiet"]) == 0
    written = out / "config.resolved.toml"
    with written.open("rb") as f:
        doc = tomllib.load(f)
    assert doc["study"]["description"] == config.description
    again = load_study(written)
    assert again.description == config.description
    # The same study, written into the same folder (--out was given the first time).
    assert again.resolved == {
        **config.resolved,
        "output": {**config.resolved["output"], "dir": str(out)},
    }


def test_to_toml_writes_any_string(tmp_path):
    doc = base_doc()
    doc["study"]["description"] = 'tab\there, "quoted", back\\slash, new\nline, \U0001f600'
    doc["estimators"].append({"name": "ukf", "label": 'odd "label"\nwith a newline'})
    config = parse(doc)
    again = parse_study(tomllib.loads(studyconfig.to_toml(config.resolved)), "resolved.toml")
    assert again.description == config.description
    assert [e.label for e in again.estimators] == [e.label for e in config.estimators]


def test_training_sections_are_named_in_messages(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text("[static]\nexercises = ['step']\n")
    with pytest.raises(ConfigError, match=r"train.toml: static.source is required; allowed: synth"):
        studyconfig.load_training(path)
    path.write_text("[cyclic]\nsource = 'ui-prmd'\n")
    with pytest.raises(ConfigError, match=r"cyclic.root is required .*--set cyclic.root=PATH"):
        studyconfig.load_training(path)
    path.write_text("[static]\nsource = 'synthetic'\nduration_s = 0.5\n")
    with pytest.raises(ConfigError, match=r"static.duration_s must exceed"):
        studyconfig.load_training(path)


def test_no_code_default_points_into_a_development_checkout():
    """Paths like ../shared/data exist next to a checkout only: configs may name them,
    code may not."""
    package = Path(studyconfig.__file__).resolve().parents[2]
    offenders = [
        str(p.relative_to(package))
        for p in package.rglob("*.py")
        if "shared/data" in p.read_text() or "shared\\data" in p.read_text()
    ]
    assert offenders == []


def test_constants_are_the_owners_not_copies():
    from jointbench.evaluation.data import synthetic
    from jointbench.models import calibration

    assert studyconfig.SYNTHETIC_EXERCISES == (*synthetic.EXERCISES, synthetic.STATIC)
    assert studyconfig.CalibrationSettings().n_static == calibration.DEFAULT_N_STATIC


def _declared_tables():
    from jointbench.estimators import noise, registry
    from jointbench.evaluation.studies import schema

    models = [
        m
        for m in vars(schema).values()
        if isinstance(m, type) and issubclass(m, schema.Schema) and m is not schema.Schema
    ]
    models += [noise.NoiseTable, registry.EstimatorHead, registry.EstimatorFile]
    return [(m, f) for m in models for f in m.model_fields]


@pytest.mark.parametrize(
    "model, field", _declared_tables(), ids=lambda x: x if isinstance(x, str) else x.__name__
)
def test_every_declared_key_with_a_wrong_type_fails_in_one_line_naming_it(model, field):
    from jointbench.types.schema import validate

    annotation = str(model.model_fields[field].annotation)
    # A value of the wrong TOML kind: a number where strings (or tables) go, else a string.
    wrong = 3 if ("str" in annotation or "Literal" in annotation) else "x"
    with pytest.raises(ConfigError) as e:
        validate(model, {field: wrong}, file="f.toml", prefix="t")
    message = str(e.value)
    assert "\n" not in message
    assert message.startswith(f"f.toml: t.{field} must be ") or message.startswith(
        f"f.toml: 't.{field}' must be a table"
    ), message
    assert repr(wrong) in message
