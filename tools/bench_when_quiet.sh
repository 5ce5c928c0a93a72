#!/bin/bash
# Usage: tools/bench_when_quiet.sh LIMIT_S TRIES OUT
# Waits until the steps of a 1000-step 1-thread `talus bench heap` take under LIMIT_S
# seconds (at most TRIES probes, each appended to OUT.probes), then runs the LAMMPS
# comparison (tools/bench_vs_lammps.py, with the 2-thread variants and the MPI build in
# target-mpi) into OUT. For a shared, noisy host: see docs/performance.md.
set -euo pipefail
cd "$(dirname "$0")/.."
limit=$1 tries=$2 out=$3
export OMPI_ALLOW_RUN_AS_ROOT=${OMPI_ALLOW_RUN_AS_ROOT:-1}
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=${OMPI_ALLOW_RUN_AS_ROOT_CONFIRM:-1}
for i in $(seq 1 "$tries"); do
  t=$(target/release/talus --threads 1 bench heap --steps 1000 2>&1 | awk '/^setup/ {print $5}')
  echo "probe $i: $t s" >> "$out.probes"
  if python3 -c "import sys; sys.exit(0 if float('$t') < float('$limit') else 1)"; then
    python3 tools/bench_vs_lammps.py --repeats 3 --lammps-rule --skin 0.02 \
      --talus-mpi "$PWD/target-mpi/release/talus" > "$out" 2>&1
    exit 0
  fi
done
echo "not quiet in $tries probes" >&2
exit 1
