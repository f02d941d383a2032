"""Peak Python memory of a streaming PF run against recording length (frames made on the fly).

Run from the repository root: python benchmarks/stream_memory.py
"""

import tracemalloc

import numpy as np

from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import ParticleFilter
from jointbench.testing import noiseless_recording

obs, cal, _ = noiseless_recording(100)
frames = list(obs.frames())


def endless(n):
    for i in range(n):
        yield frames[i % len(frames)]


for n in (1000, 4000, 16000):
    est = ParticleFilter(particles=512)
    for _ in stream(est, endless(5), cal, NoiseModel.paper(), np.random.default_rng(0)):
        pass  # warm-up: compile and fill the caches
    tracemalloc.start()
    last = None
    for e in stream(est, endless(n), cal, NoiseModel.paper(), np.random.default_rng(0)):
        last = e.state
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"frames={n} peak_traced_MiB={peak / 2**20:.2f}")
