"""Estimator speed on one core: ``python benchmarks/bench.py [--help]``.

A thin script over :func:`jointbench.evaluation.benchmark.main` (also ``jointbench bench``). The
BLAS thread pools are set to one thread here, before numpy is imported, so that every
case runs on one core.
"""

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):  # fmt: skip
    os.environ[_var] = "1"

from jointbench.evaluation.benchmark import main  # noqa: E402 - after the environment above

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
