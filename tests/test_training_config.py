"""The shipped training config loads and selects what its comment says."""

from __future__ import annotations

from pathlib import Path

from jointbench.evaluation.studies.config import load_training

SHIPPED = Path(__file__).resolve().parents[1] / "jointbench" / "configs" / "training"


def test_shipped_uiprmd_training_config_loads() -> None:
    cfg = load_training(SHIPPED / "ui-prmd.toml")
    assert cfg.static is not None and cfg.cyclic is not None
    assert tuple(cfg.cyclic.movements) == (2, 5, 6)
    assert cfg.n_static == 8
    assert cfg.symmetric is True
    assert cfg.prior.source == "paper"
