"""First-call (compile) time of the MCMC backward kernels; run with an empty
``NUMBA_CACHE_DIR`` for the cold figure, again for the cached one.

Usage: ``NUMBA_CACHE_DIR=$(mktemp -d) python docs/issue-16/pf-ffbsi-cold.py``
"""

from __future__ import annotations

import time

import numpy as np


def main() -> None:
    t0 = time.perf_counter()
    from jointbench.estimators.pf import ffbsi
    from jointbench.models.kernels import backward

    print(f"import {time.perf_counter() - t0:.2f} s")
    rng = np.random.default_rng(0)
    t, n, m, k = 5, 64, 8, 2
    particles = rng.normal(size=(t, n, 19))
    cdfs = np.cumsum(rng.random((t, n)), axis=1)
    ancestors = rng.integers(0, n, (t, n))
    calls = {
        "ancestor_index": lambda: ffbsi.ancestor_index(particles[1], particles[0]),
        "mcmc_backward_pass": lambda: backward.mcmc_backward_pass(
            particles,
            cdfs,
            ancestors,
            np.ones(19),
            np.zeros(m, int),
            rng.random((t - 1, m)),
            rng.random((t - 1, m, k)),
            np.log(rng.random((t - 1, m, k))),
        ),
        "mh_backward_indices": lambda: backward.mh_backward_indices(
            particles[1][:m],
            particles[0],
            np.ones(19),
            np.zeros(m, int),
            np.ones((m, k), int),
            np.zeros((m, k)),
        ),
    }
    for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        call()
        print(f"{name}: first call {first:.2f} s, second {1e3 * (time.perf_counter() - t0):.2f} ms")


if __name__ == "__main__":
    main()
