"""First use of the exact FFBSi backward pass: compile time with a cold numba cache.

Times the first :func:`jointbench.estimators.pf.ffbsi.backward_simulation` call (the exact,
deduplicated pass: ``kernels/backward._exact_logits`` and ``_exact_draws``), then the
first per-path pass (``deduplicate=False``: ``kernels/manifold._transition_kernel``),
on 3 frames of 512 random particles.

Usage::

    NUMBA_CACHE_DIR=$(mktemp -d) python docs/issue-16/pf-ffbsi-round3-cold.py
"""

from __future__ import annotations

import time

import numpy as np

from jointbench.estimators.pf.ffbsi import backward_simulation

rng = np.random.default_rng(0)
particles = [rng.normal(0.0, 0.3, (512, 19)) for _ in range(3)]
log_weights = [np.full(512, -np.log(512.0)) for _ in range(3)]
step_sd = np.full(19, 0.05)
start = time.perf_counter()
backward_simulation(particles, log_weights, step_sd, 64, rng)
print(f"first exact pass {time.perf_counter() - start:.2f} s")
start = time.perf_counter()
backward_simulation(particles, log_weights, step_sd, 64, rng, deduplicate=False)
print(f"first per-path pass (transition kernel) {time.perf_counter() - start:.2f} s")
