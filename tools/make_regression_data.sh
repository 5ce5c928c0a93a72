#!/usr/bin/env bash
# Writes tests/data/regression/expected.json: the state checksum and analysis summary of
# a fresh run of tests/data/scenarios/tiny-heap.toml, and the analysis summary of the
# committed samples crates/talus-analysis/tests/data/heap-quick-4. tests/regression.rs
# checks that both still come out the same. Rerun only when a change of the engine or of
# the analysis is meant to change results, and say why in the commit.
#   tools/make_regression_data.sh [talus binary]
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
tmp=$(mktemp -d)
sum=$("$TALUS" run tests/data/scenarios/tiny-heap.toml --out "$tmp/tiny" --quiet | sed -n 's/^state checksum: //p')
"$TALUS" analyze "$tmp/tiny" --no-figures > /dev/null
cp -r crates/talus-analysis/tests/data/heap-quick-4 "$tmp/hq4"
"$TALUS" analyze "$tmp/hq4" --no-figures > /dev/null
python3 - "$sum" "$tmp" > tests/data/regression/expected.json <<'PY'
import json, sys
checksum, tmp = sys.argv[1], sys.argv[2]
out = {
    "tiny_heap_checksum": checksum,
    "tiny_heap_summary": json.load(open(f"{tmp}/tiny/analysis/summary.json")),
    "heap_quick_4_summary": json.load(open(f"{tmp}/hq4/analysis/summary.json")),
}
print(json.dumps(out, indent=2))
PY
rm -rf "$tmp"
echo "wrote tests/data/regression/expected.json (checksum $sum)"
