"""How many of a frame's normalised weights are negligible (< 1e-200), 0, or < 1e-30.

Counted with the flush switched off (NEGLIGIBLE_WEIGHT = 0), on the bench's recording
(300 frames) with the trained noise model. Usage:
``python docs/issue-16/pf-subnormal-count.py configs/estimators/pf.toml``
"""

import sys
from dataclasses import replace

import numpy as np

import jointbench.models.kernels.estimate as est
from jointbench.estimators import base, registry
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.benchmark import make_recording

stats = []
orig = est._estimate_kernel


def spy(th, w, c, m, cov):
    stats.append(
        (
            np.count_nonzero((w > 0) & (w < 1e-200)),
            np.count_nonzero(w == 0),
            np.count_nonzero(w < 1e-30),
        )
    )
    return orig(th, w, c, m, cov)


est._estimate_kernel = spy
# the flush off, so that the kernel sees the weights as they come
est.NEGLIGIBLE_WEIGHT = 0.0
rec = make_recording(300, 2014)
rec = replace(rec, noise_model=NoiseModel.load("configs/noise/uiprmd-s01.toml"))
name, label, params = registry.load_config(sys.argv[1])
base.run(
    registry.build(name, params),
    rec.observations,
    rec.calibration,
    rec.noise_model,
    np.random.default_rng(1),
)
a = np.array(stats)
print(
    label,
    "frames",
    len(a),
    "mean tiny(<1e-200)",
    a[:, 0].mean(),
    "zero",
    a[:, 1].mean(),
    "<1e-30",
    a[:, 2].mean(),
)
