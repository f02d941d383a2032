#!/bin/bash
# `jointbench report DIR` wall and CPU, alternating two trees in one command (issue 16).
#
#   docs/issue-16/report-rounds.sh BEFORE_TREE AFTER_TREE STUDY_DIR [ROUNDS]
#
# Each run re-renders a fresh copy of STUDY_DIR (report rewrites the folder), under
# /usr/bin/time -v, with the interpreter of $PYTHON (default: the repository's .venv).
# Per run: wall, user and system CPU (children included: the forked helpers), peak RSS,
# the 1-minute load before it, and others_cpu_s, the CPU seconds the rest of the machine
# used during the run (/proc/stat's busy time minus this run's), which says how much of
# the 2 cores the run really had.
set -eu
before=$1
after=$2
study=$3
rounds=${4:-3}
python=${PYTHON:-/work/main/.venv/bin/python}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
busy() { awk '/^cpu /{print $2+$3+$4+$7+$8+$9}' /proc/stat; }
ticks=$(getconf CLK_TCK)
for r in $(seq 1 "$rounds"); do
  for who in before after; do
    if [ "$who" = before ]; then tree=$before; else tree=$after; fi
    copy=$scratch/$who
    rm -rf "$copy"
    cp -r "$study" "$copy"
    load=$(cut -d' ' -f1 /proc/loadavg)
    b0=$(busy)
    (cd "$tree" && PYTHONPATH=$tree /usr/bin/time -v "$python" -m jointbench.cli report "$copy") \
      >"$scratch/time.txt" 2>&1
    b1=$(busy)
    field() { grep "$1" "$scratch/time.txt" | awk '{print $NF}'; }
    user=$(field "User time")
    sys=$(field "System time")
    others=$(echo "($b1 - $b0) / $ticks - $user - $sys" | bc -l)
    printf "round %d %-6s wall %s user %s sys %s maxrss_kB %s load1 %s others_cpu_s %.1f\n" \
      "$r" "$who" "$(field 'Elapsed (wall')" "$user" "$sys" "$(field 'Maximum resident')" \
      "$load" "$others"
  done
done
