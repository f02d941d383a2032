#!/bin/sh
# Alternating speed rounds for "Round 2" of docs/issue-16/pf-ffbsi-backward.md: main's HEAD
# (extracted with `git archive` into MAIN_TREE) against this branch, the two shipped FFBSi
# configs as shipped (exact backward kernel), with `pf` at 512 particles in the same run.
# Usage: sh docs/issue-16/pf-ffbsi-rounds2.sh MAIN_TREE BRANCH_TREE ROUNDS
MAIN=$1; BRANCH=$2; ROUNDS=${3:-3}
PY=/work/main/.venv/bin/python
COMMON="bench --estimator pf --particles 512 --noise-model configs/noise/uiprmd-s01.toml --frames 600 --repeat 3"
CFGS="configs/estimators/pf-ffbsi.toml configs/estimators/pf-real-ffbsi.toml"
for r in $(seq 1 "$ROUNDS"); do
  for case in main branch; do
    if [ "$case" = main ]; then tree=$MAIN; else tree=$BRANCH; fi
    echo "## round $r $case $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    (cd "$tree" && PYTHONPATH="$tree" $PY -m jointbench.cli $COMMON --config $CFGS 2>/dev/null \
      | grep -o '"estimator": "[^"]*"\|"frames_per_s": [0-9.]*' | paste -sd' ')
  done
done
echo "## done $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
