"""The estimate kernel with and without subnormal weights (issue 16, round 4 addendum).

Usage: ``OPENBLAS_NUM_THREADS=1 python docs/issue-16/pf-subnormal-estimate.py``
"""

import time

import numpy as np

from jointbench.models.kernels.estimate import weighted_mean_covariance

rng = np.random.default_rng(0)
th = rng.normal(0, 0.3, (512, 19))
for label, logw in (("normal", rng.normal(0, 1, 512)), ("sharp", rng.normal(0, 1, 512) * 300)):
    w = np.exp(logw - logw.max())
    w /= w.sum()
    sub = np.count_nonzero((w > 0) & (w < np.finfo(float).tiny))
    wf = np.where(w < np.finfo(float).tiny, 0.0, w)
    for name, ww in (("as is", w), ("flushed", wf)):
        weighted_mean_covariance(th, ww)
        t = time.perf_counter()
        for _ in range(300):
            m, c = weighted_mean_covariance(th, ww)
        print(label, name, f"subnormal {sub}", f"{(time.perf_counter() - t) / 300 * 1e6:.0f} us")
    m1, c1 = weighted_mean_covariance(th, w)
    m2, c2 = weighted_mean_covariance(th, wf)
    print(" identical:", np.array_equal(m1, m2), np.array_equal(c1, c2))
