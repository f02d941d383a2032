"""The shipped training config loads and selects what its comment says."""

from __future__ import annotations

from pathlib import Path

import pytest

from jointbench.evaluation.studies.config import load_training

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "jointbench" / "configs" / "training"
SAMPLE = REPO.parent / "shared" / "data" / "ui-prmd"

needs_sample = pytest.mark.skipif(
    not (SAMPLE / "Segmented Movements").is_dir(),
    reason=f"UI-PRMD sample not found at {SAMPLE} (expected next to the repository)",
)


@needs_sample
def test_shipped_uiprmd_training_config_loads() -> None:
    # The shipped root is relative to the current directory; point it at the sample so
    # that the test does not depend on where pytest runs from.
    overrides = [f"static.root={SAMPLE}", f"cyclic.root={SAMPLE}"]
    cfg = load_training(SHIPPED / "ui-prmd.toml", overrides)
    assert cfg.static is not None and cfg.cyclic is not None
    assert cfg.static.root == SAMPLE.resolve()
    assert tuple(cfg.cyclic.movements) == (2, 5, 6)
    assert cfg.static.movements is None
    assert cfg.n_static == 8
    assert cfg.symmetric is True
    assert cfg.prior.source == "paper"
