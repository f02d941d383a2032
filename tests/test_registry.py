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
