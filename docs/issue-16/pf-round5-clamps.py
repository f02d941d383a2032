"""How often pf-real clamps and decides in numpy, and what it costs (issue 16, round 5).

Runs pf-real (512 particles, the trained noise model) on the bench's recording
(``make_recording(600, 2014)``) once to warm up, then once with ``StageBox.clamp`` and
``StageBox.decide`` wrapped: prints the run's CPU µs a frame and, per stage DOFs, the
calls, the rows and the CPU µs a call and a frame. Run from the repository root::

    PYTHONPATH=$PWD python docs/issue-16/pf-round5-clamps.py
"""

import collections
import time
import warnings

import numpy as np

from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import backend
from jointbench.evaluation.benchmark import make_recording

FRAMES = 600


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    recording = make_recording(FRAMES, 2014)
    noise = NoiseModel.load("configs/noise/uiprmd-s01.toml")
    name, _label, params = registry.load_config("configs/estimators/pf-real.toml")

    def once() -> None:
        base.run(registry.build(name, params), recording.observations, recording.calibration,
                 noise, np.random.default_rng(0))  # fmt: skip

    once()
    stats: dict = collections.defaultdict(lambda: [0, 0, 0.0])
    for method in ("clamp", "decide"):
        original = getattr(backend.StageBox, method)

        def wrapped(self, thetas, *a, _original=original, _method=method, **k):
            t0 = time.process_time()
            out = _original(self, thetas, *a, **k)
            entry = stats[(_method, tuple(self.dofs.tolist()))]
            entry[0] += 1
            entry[1] += len(thetas)
            entry[2] += time.process_time() - t0
            return out

        setattr(backend.StageBox, method, wrapped)
    t0 = time.process_time()
    once()
    total = time.process_time() - t0
    print(f"run: {total / FRAMES * 1e6:.0f} µs a frame (CPU)")
    for key, (calls, rows, spent) in sorted(stats.items()):
        print(key, f"calls {calls}, rows {rows}, {spent / calls * 1e6:.0f} µs a call, "
              f"{spent / FRAMES * 1e6:.1f} µs a frame")  # fmt: skip


if __name__ == "__main__":
    main()
