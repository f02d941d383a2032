"""The README's "Adding an estimator" example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import run
from jointbench.estimators.noise import NoiseModel
from jointbench.testing import noiseless_recording

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    # The README indents the block inside a list item: undo that.
    return [re.sub(r"(?m)^   ", "", b) for b in blocks]


def test_readme_estimator_example_registers_and_runs() -> None:
    (block,) = _python_blocks()
    namespace: dict = {}
    exec(compile(block, str(README), "exec"), namespace)  # noqa: S102 - our own README
    cls = namespace["MyFilter"]
    registry.register(cls)
    try:
        est = registry.build("my-filter", {"gain": 0.25})
        obs, cal, _truth = noiseless_recording(10)
        traj = run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(0))
        assert traj.states.shape == (10, 19)
        np.testing.assert_array_equal(traj.states, np.tile(cal.theta0, (10, 1)))
        with np.testing.assert_raises(registry.ConfigError):
            registry.build("my-filter", {"gain": 2.0})
    finally:
        registry.unregister("my-filter")
