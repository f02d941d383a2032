#!/bin/bash
# Run `report-rounds.sh BEFORE AFTER STUDY 1` only in idle windows of a shared machine.
#
#   docs/issue-16/report-idle-pairs.sh BEFORE_TREE AFTER_TREE STUDY_DIR [PAIRS] [SECONDS]
#
# Polls /proc/stat every 3 s; when the machine's busy time over the last 3 s is below
# 0.3 of a core, runs one before/after pair. Stops after PAIRS pairs (default 2) or
# SECONDS seconds (default 900). Each pair's others_cpu_s says whether the window held.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
pairs=${4:-2}
limit=${5:-900}
start=$(date +%s)
done_pairs=0
busy() { awk '/^cpu /{print $2+$3+$4+$7+$8+$9}' /proc/stat; }
ticks=$(getconf CLK_TCK)
while [ "$done_pairs" -lt "$pairs" ] && [ $(($(date +%s) - start)) -lt "$limit" ]; do
  a=$(busy)
  sleep 3
  b=$(busy)
  if [ $((b - a)) -lt $((ticks * 9 / 10)) ]; then
    echo "idle window at $(date +%T): $((b - a)) ticks busy over 3 s"
    "$here/report-rounds.sh" "$1" "$2" "$3" 1
    done_pairs=$((done_pairs + 1))
  fi
done
echo "end at $(date +%T), $done_pairs pair(s)"
