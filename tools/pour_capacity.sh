#!/usr/bin/env bash
# How much of the asked mass rate a pour region takes with 50 and with 1000 placement
# attempts per grain: the first 0.3 s of the reduced 92.9 g/s preset (the highest rate),
# one stage, nothing else changed. Prints each run's insertion report.
#   tools/pour_capacity.sh [talus binary] [preset]
set -euo pipefail
cd "$(dirname "$0")/.."
TALUS=${1:-target/release/talus}
PRESET=${2:-examples/heap-reduced-93.toml}
tmp=$(mktemp -d)
for a in 50 1000; do
  python3 - "$PRESET" "$a" "$tmp/pour-$a.toml" <<'PY'
import re, sys
src, attempts, out = sys.argv[1], sys.argv[2], sys.argv[3]
s = open(src).read()
s = re.sub(r"\nattempts = \d+\n", "\n", s)
s = s.replace("\nseed = 5\n", f"\nseed = 5\nattempts = {attempts}\n", 1)
i, j = s.index("[[stages]]"), s.index("[output]")
s = s[:i] + '[[stages]]\nname = "pour"\ninserters = ["slit"]\nmax_time = 0.3\n\n' + s[j:]
s = re.sub(r'\nname = "[^"]*"\n', f'\nname = "pour-capacity-{attempts}"\n', s, count=1)
open(out, "w").write(s)
PY
  echo "attempts = $a:"
  "$TALUS" run "$tmp/pour-$a.toml" --out "$tmp/run-$a" --no-progress 2>&1 | grep "inserter '"
done
rm -rf "$tmp"
