#!/usr/bin/env bash
# The rest-pour set: the four reduced rates with grains placed at rest in the pour region
# (examples/heap-reduced-{57,73,88,93}-rest.toml), run by tools/run_cases.sh (resumed
# from their checkpoints when their directories exist, analysed), then compared.
#   tools/run_restpour.sh [talus binary] [threads]     (cases: CASES="57 88", default all)
# Outputs in $RUNS (default runs/); wall times appended to $RUNS/walltimes.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
THREADS=${2:-2}
RUNS=${RUNS:-runs}
CASES=${CASES:-57 73 88 93}
names=(); for c in $CASES; do names+=("heap-reduced-$c-rest"); done
TALUS=$TALUS THREADS=$THREADS RUNS=$RUNS tools/run_cases.sh "${names[@]}"
if [ "$CASES" = "57 73 88 93" ]; then
  "$TALUS" compare "$RUNS"/heap-reduced-{57,73,88,93}-rest --out "$RUNS/compare-rest"
  # against the fall-pour runs of tools/run_validation.sh at the lowest and highest rates
  # (or their analyses alone, copied to $RUNS/fall/<run>/analysis/ from docs/validation/)
  fall() { if [ -e "$RUNS/$1/analysis/summary.json" ]; then echo "$RUNS/$1"; else echo "$RUNS/fall/$1"; fi; }
  "$TALUS" compare "$(fall heap-reduced-57)" "$RUNS/heap-reduced-57-rest" \
    "$(fall heap-reduced-93)" "$RUNS/heap-reduced-93-rest" --out "$RUNS/compare-rest-fall"
fi
