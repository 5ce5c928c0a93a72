#!/usr/bin/env bash
# Times talus binaries on a developed heap: the final state of a finished run of a heap
# preset (its final.data) restarted for STEPS steps, with the preset's slit pouring every
# EVERY steps, or without a pour for EVERY = 0 (a heap draining). The binaries alternate,
# ROUNDS times each, and each line prints the binary, the case, its state checksum and
# the engine time with its phases (from the run's log.txt): the heap-run comparison of
# docs/performance.md, beside `talus bench heap`'s snapshot.
#   tools/heap_restart_bench.sh RUN PRESET "A B ..." [ROUNDS [THREADS [STEPS [EVERY...]]]]
# e.g. after tools/run_restpour.sh:
#   tools/heap_restart_bench.sh runs/heap-reduced-88-rest examples/heap-reduced-88-rest.toml \
#     "/tmp/talus.old target/release/talus" 3 2 3000 0 10 50
set -euo pipefail
run=$1 preset=$2 bins=$3 rounds=${4:-3} threads=${5:-2} steps=${6:-3000}
shift $(( $# < 6 ? $# : 6 ))
cases=("$@")
[ ${#cases[@]} -gt 0 ] || cases=(0 10)
[ -f "$run/final.data" ] || { echo "error: $run/final.data: no such file (a finished run)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$run/final.data" "$work/final.data"
for e in "${cases[@]}"; do
  python3 - "$preset" "$e" "$steps" "$work/every$e.toml" <<'P'
import re, sys
preset, every, steps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
s = open(preset).read()
dt = float(re.search(r"^dt = (.*)$", s, re.M).group(1))
# the run's particles (its base frozen: the base is the second material, LAMMPS type 2)
# instead of a base and a fill
s = s[: s.index("[base]")] + s[s.index("[[inserters]]") :]
s = s.replace("[[inserters]]", '[particles]\ndata_file = "final.data"\nfrozen_types = [2]\n\n[[inserters]]', 1)
s = re.sub(r'^name = ".*"$', f'name = "restart-every{every}"', s, count=1, flags=re.M)
if every > 0:
    s = re.sub(r"^(attempts = .*)$", rf"\1\nevery = {every}", s, count=1, flags=re.M)
stage = '[[stages]]\nname = "flow"\ninserters = [%s]\nmax_time = %r\n\n' % (
    '"slit"' if every > 0 else "", steps * dt)
s = s[: s.index("[[stages]]")] + stage + "[output]\nthermo_every = 1000\n"
open(out, "w").write(s)
P
done
for _ in $(seq "$rounds"); do
  for e in "${cases[@]}"; do
    for bin in $bins; do
      sum=$("$bin" --threads "$threads" run "$work/every$e.toml" --out "$work/r" --force --quiet 2>&1 \
        | grep -o 'state checksum: [0-9a-f]*' | cut -d' ' -f3)
      echo "$bin every=$e $sum $(grep -o 'engine time this session: .*' "$work/r/log.txt" | cut -d: -f2-)"
    done
  done
done
