#!/bin/sh
# Alternating speed rounds for docs/issue-16/pf-ffbsi-backward.md: main's HEAD (extracted
# with `git archive` into $MAIN) against this branch, exact and MCMC backward kernels.
# Usage: sh docs/issue-16/pf-ffbsi-rounds.sh MAIN_TREE BRANCH_TREE ROUNDS
MAIN=$1; BRANCH=$2; ROUNDS=${3:-3}
PY=/work/main/.venv/bin/python
ARGS="bench --estimator pf --particles 512 --config configs/estimators/pf-ffbsi.toml configs/estimators/pf-real-ffbsi.toml --noise-model configs/noise/uiprmd-s01.toml --frames 600 --repeat 3"
for r in $(seq 1 "$ROUNDS"); do
  for case in main exact mcmc1 mcmc2 mcmc5; do
    case $case in
      main) tree=$MAIN; extra="" ;;
      exact) tree=$BRANCH; extra="" ;;
      mcmc*) tree=$BRANCH; extra="--set backward=\"mcmc\" --set mcmc_steps=${case#mcmc}" ;;
    esac
    echo "## round $r $case $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    (cd "$tree" && eval PYTHONPATH="$tree" $PY -m jointbench.cli $ARGS $extra 2>/dev/null \
      | grep -o '"estimator": "[^"]*"\|"frames_per_s": [0-9.]*' | paste -sd' ')
  done
done
