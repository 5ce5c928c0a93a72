#!/usr/bin/env python3
"""Whole-process timing of LAMMPS and Talus on the heap benchmark, side by side.

Runs LAMMPS (1 rank; 2 MPI ranks with the balanced x split, `-var bal 1`) and
`talus bench heap` (1 and 2 threads) alternately, `--repeats` times, and prints each
wall time, the medians, and the ratios of particle-steps per second. The machine is shared:
compare only ratios from one invocation.

usage: python3 tools/bench_vs_lammps.py [--repeats 3] [--talus target/release/talus]
needs: lmp and mpirun on PATH (apt-get install lammps openmpi-bin)
"""
import argparse, os, re, shutil, statistics, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "tests", "data", "lammps", "bench")
N, STEPS = 35506, 2000


def timed(cmd, cwd):
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if out.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{out.stderr[-2000:]}")
    return dt, out.stdout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--talus", default=os.path.join(ROOT, "target", "release", "talus"))
    ap.add_argument("--skip-lammps", action="store_true")
    ap.add_argument("--skin", type=float, help="also time Talus on 2 threads with this skin")
    ap.add_argument("--lammps-rule", action="store_true", help="also time Talus on 2 threads with LAMMPS' rebuild rule (--check lammps)")
    ap.add_argument("--talus-mpi", help="also time this (mpi-feature) Talus on 1 and 2 MPI ranks, 1 thread each")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp()
    for f in ("in.bench", "heap_snapshot.data.gz"):
        shutil.copy(os.path.join(BENCH, f), tmp)
    configs = []
    if not a.skip_lammps:
        configs += [
            ("LAMMPS 1 rank", ["lmp", "-in", "in.bench", "-var", "bal", "0", "-log", "log.np1"]),
            ("LAMMPS 2 ranks", ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", "2", "lmp", "-in", "in.bench", "-var", "bal", "1", "-log", "log.np2"]),
        ]
    configs += [
        ("Talus 1 thread", [a.talus, "--threads", "1", "bench", "heap"]),
        ("Talus 2 threads", [a.talus, "--threads", "2", "bench", "heap"]),
    ]
    if a.lammps_rule:
        configs.append(("Talus 2 threads LAMMPS rule", [a.talus, "--threads", "2", "bench", "heap", "--check", "lammps"]))
    if a.skin:
        configs.append((f"Talus 2 threads skin {a.skin}", [a.talus, "--threads", "2", "bench", "heap", "--skin", str(a.skin)]))
    if a.talus_mpi:
        mpirun = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np"]
        configs.append(("Talus MPI 1 rank", mpirun + ["1", a.talus_mpi, "--threads", "1", "bench", "heap"]))
        configs.append(("Talus MPI 2 ranks", mpirun + ["2", a.talus_mpi, "--threads", "1", "bench", "heap"]))
    times = {name: [] for name, _ in configs}
    extra = {}
    for r in range(a.repeats):
        for name, cmd in configs:
            dt, out = timed(cmd, tmp)
            times[name].append(dt)
            print(f"{name:28s} run {r + 1}: {dt:7.2f} s", flush=True)
            if name.startswith("Talus") and out.strip():
                extra[name] = out
            else:
                log = open(os.path.join(tmp, "log.np1" if "1 rank" in name else "log.np2")).read()
                m = re.findall(r"^\s+2000\s+35506\s+(\S+)", log, re.M)
                if m:
                    extra[name] = f"mobile KE at step 2000: {m[-1]}"
    print("\nmedians (whole process), particle-steps per second:")
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"  {k:28s} {v:7.2f} s  {N * STEPS / v:.3e}")
    def ratio(a_, b_):
        if a_ in med and b_ in med:
            print(f"  {a_} / {b_} speed: {med[b_] / med[a_]:.2f}x")
    print("ratios:")
    ratio("Talus 2 threads", "LAMMPS 2 ranks")
    ratio("Talus 1 thread", "LAMMPS 1 rank")
    ratio("Talus 2 threads", "Talus 1 thread")
    ratio("LAMMPS 2 ranks", "LAMMPS 1 rank")
    if a.lammps_rule:
        ratio("Talus 2 threads LAMMPS rule", "LAMMPS 2 ranks")
    if a.skin:
        ratio(f"Talus 2 threads skin {a.skin}", "LAMMPS 2 ranks")
    if a.talus_mpi:
        ratio("Talus MPI 2 ranks", "LAMMPS 2 ranks")
        ratio("Talus MPI 1 rank", "LAMMPS 1 rank")
        ratio("Talus MPI 2 ranks", "Talus MPI 1 rank")
    for k, v in extra.items():
        last = [l for l in v.splitlines() if "kinetic" in l or "checksum" in l or "phases" in l or "builds" in l or "pair loop threads" in l]
        print(f"{k}: " + " | ".join(last))


if __name__ == "__main__":
    main()
