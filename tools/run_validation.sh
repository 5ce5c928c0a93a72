#!/usr/bin/env bash
# Runs the paper's four flow rates and the side-wall case at the reduced scale, each to its
# end (resuming from its last checkpoint if it was interrupted), then analyses each and
# compares them. Outputs in $RUNS (default runs/). Wall times go to $RUNS/walltimes.txt.
#   tools/run_validation.sh [talus binary]
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
RUNS=${RUNS:-runs}
TALUS=$TALUS RUNS=$RUNS tools/run_cases.sh heap-reduced-{88,93,73,57,88-sidewalls}
"$TALUS" compare "$RUNS"/heap-reduced-{57,73,88,93} --out "$RUNS/compare-rates"
"$TALUS" compare "$RUNS"/heap-reduced-{73,88,88-sidewalls} --out "$RUNS/compare-sidewalls"
