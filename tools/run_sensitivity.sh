#!/usr/bin/env bash
# After tools/run_validation.sh: the pour sensitivity case (the reduced 88.3 g/s heap with
# grains placed at rest anywhere in the pour region), analysed; and a partial run of the
# paper-scale 88.3 g/s heap (its first 40,000 steps) to time it on this machine.
#   tools/run_sensitivity.sh [talus binary]
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
RUNS=${RUNS:-runs}
name=heap-reduced-88-restpour
TALUS=$TALUS RUNS=$RUNS tools/run_cases.sh "$name"
"$TALUS" compare "$RUNS"/heap-reduced-{73,88} "$RUNS/$name" --out "$RUNS/compare-pour"
name=heap-paper-88
flags=(); [ -e "$RUNS/$name/scenario.toml" ] && flags=(--resume)
start=$(date +%s)
"$TALUS" run "examples/$name.toml" --out "$RUNS/$name" --no-progress --stop-after-steps 40000 "${flags[@]}"
echo "$name (first 40000 steps) $(( $(date +%s) - start )) s $(date -Is)" >> "$RUNS/walltimes.txt"
