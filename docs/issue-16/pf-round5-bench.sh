#!/bin/bash
# Issue 16, round 5: the bench on two git-archive trees, alternating, two rounds.
# Usage: docs/issue-16/pf-round5-bench.sh /tmp/pf8/main /tmp/pf8/after
# (each tree's own numba cache: NUMBA_CACHE_DIR unset; one core, as the bench pins it)
set -u
PY=${PY:-/work/main/.venv/bin/python}
for r in 1 2; do
  for tree in "$@"; do
    echo "== round $r tree $tree $(date -u +%H:%M:%S) $(uptime | sed 's/.*load/load/')"
    (cd "$tree" && env -u NUMBA_CACHE_DIR PYTHONPATH="$tree" timeout 600 "$PY" -m jointbench.cli bench \
      --estimator pf --particles 512 \
      --config configs/estimators/pf-real.toml configs/estimators/pf-real-ffbsi.toml \
      --noise-model configs/noise/uiprmd-s01.toml --frames 600 --repeat 3 --reference 2>&1 \
      | grep -v -e Warning -e check_params)
  done
done
echo "== end $(date -u +%H:%M:%S) $(uptime | sed 's/.*load/load/')"
