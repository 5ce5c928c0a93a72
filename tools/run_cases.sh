#!/usr/bin/env bash
# Runs presets examples/<name>.toml into $RUNS/<name>, each to its end (resumed from its
# last checkpoint when its directory exists), then analyses it; wall times are appended
# to $RUNS/walltimes.txt. Used by run_validation.sh, run_sensitivity.sh, run_restpour.sh.
#   tools/run_cases.sh NAME...
# TALUS: the binary (default target/release/talus); THREADS: passed as --threads when
# set; RUNS: the runs' directory (default runs/).
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${TALUS:-target/release/talus}
RUNS=${RUNS:-runs}
threads=(); [ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
mkdir -p "$RUNS"
for name in "$@"; do
  dir=$RUNS/$name
  flags=(); [ -e "$dir/scenario.toml" ] && flags=(--resume)
  start=$(date +%s)
  "$TALUS" run "examples/$name.toml" --out "$dir" "${threads[@]}" --no-progress "${flags[@]}"
  echo "$name $(( $(date +%s) - start )) s $(date -Is)" >> "$RUNS/walltimes.txt"
  "$TALUS" analyze "$dir"
done
