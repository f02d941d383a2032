"""The registry, the estimator config files shipped, and their validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from jointbench.estimators import registry

CONFIGS = Path(__file__).resolve().parents[1] / "jointbench" / "configs" / "estimators"


def test_every_registered_estimator_has_a_config_file() -> None:
    shipped = {registry.load_config(p)[0] for p in CONFIGS.glob("*.toml")}
    assert set(registry.names()) <= shipped


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_estimator_config_loads(path: Path) -> None:
    name, label, params = registry.load_config(path)
    est = registry.build(name, params)
    assert est.name == name
    assert label
    for key, value in params.items():
        got = est.get_params()[key]
        assert got == (tuple(value) if isinstance(value, list) else value)


def test_unknown_estimator_names_the_registered_ones() -> None:
    with pytest.raises(registry.ConfigError, match="unknown estimator 'kalman'.*pf"):
        registry.build("kalman")


def test_unknown_parameter_is_named_with_the_allowed_ones(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[estimator]\nname = "pf"\n[params]\nparticle = 10\n')
    with pytest.raises(registry.ConfigError) as e:
        registry.load_config(f)
    msg = str(e.value)
    assert str(f) in msg and "'particle'" in msg and "particles" in msg


def test_wrong_type_is_named(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[estimator]\nname = "pf"\n[params]\nparticles = "many"\n')
    with pytest.raises(registry.ConfigError, match="'particles'.*'many'"):
        registry.load_config(f)


def test_out_of_range_value_is_named(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[estimator]\nname = "pf"\n[params]\nparticles = 0\n')
    with pytest.raises(registry.ConfigError, match=f"{f}.*particles"):
        registry.load_config(f)


def test_unknown_top_level_key_and_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[estimator]\nname = "ukf"\ncolour = "red"\n')
    with pytest.raises(registry.ConfigError, match="colour"):
        registry.load_config(f)
    with pytest.raises(registry.ConfigError, match="no such estimator config"):
        registry.load_config(tmp_path / "absent.toml")
    g = tmp_path / "broken.toml"
    g.write_text("[estimator\n")
    with pytest.raises(registry.ConfigError, match="not valid TOML"):
        registry.load_config(g)


# --- declared hyperparameters (issue 11) -------------------------------------------------

ESTIMATOR_MODULES = {
    "pf": "jointbench.estimators.pf.facade",
    "ukf": "jointbench.estimators.ukf",
    "dls-ik": "jointbench.estimators.dls_ik",
    "passthrough": "jointbench.estimators.passthrough",
    "geometric": "jointbench.estimators.geometric",
}


@pytest.mark.parametrize("name", sorted(ESTIMATOR_MODULES))
def test_each_estimator_docstring_example_runs(name) -> None:
    """The Examples section of every built-in estimator is a doctest that passes."""
    import doctest
    import importlib

    module = importlib.import_module(ESTIMATOR_MODULES[name])
    assert registry.get(name).__module__ == module.__name__
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 5 and result.failed == 0


@pytest.mark.parametrize("name", sorted(ESTIMATOR_MODULES))
def test_every_field_is_declared_and_documented(name) -> None:
    """Each hyperparameter has its doc next to it, rendered into the Parameters section;
    every str field is a Literal choice."""
    from jointbench.estimators.params import Doc, choices, declarations

    cls = registry.get(name)
    for field, (hint, meta) in declarations(cls).items():
        assert any(isinstance(m, Doc) for m in meta), field
        assert hint is not str, f"{field} should be a Literal choice"
        assert f"\n    {field} : " in cls.__doc__
        if choices(hint):
            assert all(repr(v) in cls.__doc__ for v in choices(hint))
    assert "\n    Parameters\n    ----------\n" in cls.__doc__
    assert "{parameters}" not in cls.__doc__


@pytest.mark.parametrize(
    ("name", "params", "message"),
    [
        ("pf", {"resampling": "bogus"}, "resampling: unknown value 'bogus'; valid: 'multinomial'"),
        ("pf", {"particles": 0}, "particles must be an integer >= 1, got 0"),
        ("ukf", {"rom_space": "euler"}, "rom_space: unknown value 'euler'"),
        ("dls-ik", {"tolerance": -1.0}, r"tolerance must be a finite number > 0, got -1.0"),
        ("geometric", {"straight_threshold_deg": 90.0}, r"in \[0, 90\), got 90.0"),
        ("passthrough", {"correct_flips": False, "flip_threshold_deg": 45.0}, "does not apply"),
    ],
)
def test_build_errors_come_from_the_declarations(name, params, message) -> None:
    with pytest.raises(registry.ConfigError, match=message):
        registry.build(name, params)


def test_every_shipped_study_builds_its_estimators() -> None:
    """Sweeps included: no shipped study sets a parameter its variant refuses."""
    from jointbench.evaluation.studies.config import load_study

    studies = sorted((Path(registry.__file__).parents[1] / "configs" / "studies").glob("*.toml"))
    assert studies
    for path in studies:
        for entry in load_study(path).estimators:
            registry.build(entry.name, entry.params, str(path))


@pytest.mark.parametrize(
    ("interval", "inside", "outside"),
    [
        ("(0, 1]", [1e-9, 1.0], [0.0, 1.5, float("nan"), float("inf"), True]),
        ("[0, 1)", [0.0, 0.999], [1.0, -1e-9]),
        ("int >= 1", [1, 7], [0, 1.0, True]),
    ],
)
def test_interval_ends_and_kinds(interval, inside, outside) -> None:
    from jointbench.estimators.params import Interval

    declared = {
        "(0, 1]": Interval(0.0, 1.0, closed="right"),
        "[0, 1)": Interval(0.0, 1.0, closed="left"),
        "int >= 1": Interval(1, None, integer=True),
    }[interval]
    assert all(declared.admits(v) for v in inside)
    assert not any(declared.admits(v) for v in outside)


def test_the_generic_check_passes_undeclared_and_unresolvable_fields() -> None:
    """A stand-in estimator without declarations (or with a local annotation) is not
    refused by the base class's generic check."""
    import dataclasses

    from jointbench.estimators.base import Estimator

    class Local:
        pass

    @dataclasses.dataclass(kw_only=True)
    class StandIn(Estimator):
        name = "stand-in"
        helper: Local | None = None
        count: int = 3

        def reset(self, model, calibration, noise_model, rng) -> None: ...

        def step(self, frame): ...

    StandIn().check_params()
