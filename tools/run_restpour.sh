#!/usr/bin/env bash
# The rest-pour set: the four reduced rates with grains placed at rest in the pour region
# (examples/heap-reduced-{57,73,88,93}-rest.toml), each resumed from its checkpoint when
# its run directory exists, then analysed and compared.
#   tools/run_restpour.sh [talus binary] [threads]     (cases: CASES="57 88", default all)
# Outputs in $RUNS (default runs/); wall times appended to $RUNS/walltimes.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
THREADS=${2:-2}
RUNS=${RUNS:-runs}
CASES=${CASES:-57 73 88 93}
mkdir -p "$RUNS"
for c in $CASES; do
  name=heap-reduced-$c-rest
  flags=(); [ -e "$RUNS/$name/scenario.toml" ] && flags=(--resume)
  start=$(date +%s)
  "$TALUS" run "examples/$name.toml" --out "$RUNS/$name" --threads "$THREADS" --no-progress "${flags[@]}"
  echo "$name $(( $(date +%s) - start )) s $(date -Is)" >> "$RUNS/walltimes.txt"
  "$TALUS" analyze "$RUNS/$name"
done
if [ "$CASES" = "57 73 88 93" ]; then
  "$TALUS" compare "$RUNS"/heap-reduced-{57,73,88,93}-rest --out "$RUNS/compare-rest"
  # against the fall-pour runs of tools/run_validation.sh at the lowest and highest rates
  # (or their analyses alone, copied to $RUNS/fall/<run>/analysis/ from docs/validation/)
  fall() { if [ -e "$RUNS/$1/analysis/summary.json" ]; then echo "$RUNS/$1"; else echo "$RUNS/fall/$1"; fi; }
  "$TALUS" compare "$(fall heap-reduced-57)" "$RUNS/heap-reduced-57-rest" \
    "$(fall heap-reduced-93)" "$RUNS/heap-reduced-93-rest" --out "$RUNS/compare-rest-fall"
fi
