#!/usr/bin/env bash
# Alternates two talus binaries on `talus bench heap`, ROUNDS times each, and prints the
# minimum, lower quartile and median of the steps, the pair phase and the neighbour phase
# (seconds) of each: the A/B comparison of docs/performance.md on a shared, noisy machine.
#   tools/alternate_bench.sh A B [ROUNDS [THREADS [STEPS [extra bench args...]]]]
# e.g. cp target/release/talus /tmp/talus.new (and an older build as /tmp/talus.old), then
#   tools/alternate_bench.sh /tmp/talus.old /tmp/talus.new 15 2 300 --check lammps
set -euo pipefail
a=$1 b=$2 rounds=${3:-15} threads=${4:-2} steps=${5:-300}
shift $(( $# < 5 ? $# : 5 ))
out=$(mktemp)
for _ in $(seq "$rounds"); do
  for bin in "$a" "$b"; do
    r=$("$bin" --threads "$threads" bench heap --steps "$steps" "$@" 2>&1)
    s=$(grep '^setup' <<<"$r" | grep -o 'steps: [0-9.]*' | cut -d' ' -f2)
    p=$(grep '^phases' <<<"$r" | grep -o 'pair [0-9.]*' | cut -d' ' -f2)
    n=$(grep '^phases' <<<"$r" | grep -o 'neighbor [0-9.]*' | cut -d' ' -f2)
    echo "$bin $s $p $n" >>"$out"
  done
done
python3 - "$out" "$a" "$b" <<'P'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
for name in sys.argv[2:4]:
    for k, part in enumerate(["steps", "pair", "neighbor"], start=1):
        xs = sorted(float(r[k]) for r in rows if r[0] == name)
        print(f"{name} {part:8s} min {xs[0]:.4f} q25 {xs[len(xs) // 4]:.4f} median {statistics.median(xs):.4f}")
P
rm -f "$out"
