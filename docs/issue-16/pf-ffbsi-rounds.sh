#!/bin/sh
# Alternating speed rounds for docs/issue-16/pf-ffbsi-backward.md: main's HEAD (extracted
# with `git archive` into MAIN_TREE) against this branch, the shipped FFBSi configs with
# the exact backward kernel and copies of them with `backward = "mcmc"`, K = 1, 2, 5
# (written to CFG_DIR: `bench --set` applies to --estimator's estimators only).
# Usage: sh docs/issue-16/pf-ffbsi-rounds.sh MAIN_TREE BRANCH_TREE CFG_DIR ROUNDS
MAIN=$1; BRANCH=$2; CFG=$3; ROUNDS=${4:-3}
PY=/work/main/.venv/bin/python
mkdir -p "$CFG"
for k in 1 2 5; do
  for c in pf-ffbsi pf-real-ffbsi; do
    (cat "$BRANCH/configs/estimators/$c.toml"; printf 'backward = "mcmc"\nmcmc_steps = %s\n' "$k") \
      > "$CFG/$c-mcmc$k.toml"
  done
done
COMMON="bench --estimator pf --particles 512 --noise-model configs/noise/uiprmd-s01.toml --frames 600 --repeat 3"
for r in $(seq 1 "$ROUNDS"); do
  for case in main exact mcmc1 mcmc2 mcmc5; do
    case $case in
      main) tree=$MAIN; cfgs="configs/estimators/pf-ffbsi.toml configs/estimators/pf-real-ffbsi.toml" ;;
      exact) tree=$BRANCH; cfgs="configs/estimators/pf-ffbsi.toml configs/estimators/pf-real-ffbsi.toml" ;;
      mcmc*) tree=$BRANCH; cfgs="$CFG/pf-ffbsi-$case.toml $CFG/pf-real-ffbsi-$case.toml" ;;
    esac
    echo "## round $r $case $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    (cd "$tree" && PYTHONPATH="$tree" $PY -m jointbench.cli $COMMON --config $cfgs 2>/dev/null \
      | grep -o '"estimator": "[^"]*"\|"frames_per_s": [0-9.]*' | paste -sd' ')
  done
done
