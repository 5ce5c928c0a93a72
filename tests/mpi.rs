//! MPI runs (built with `--features mpi`; needs `mpirun`): a small heap for a few hundred
//! steps on 1, 2 and 3 ranks gives the same state checksum and the same output files, and
//! a run checkpointed on 2 ranks resumes on 1 or 3 to the checksum of an uninterrupted run;
//! the benchmark's steady steps on 2 ranks allocate nothing, builds included.
#![cfg(feature = "mpi")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scenario() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/scenarios/tiny-heap.toml")
}

fn mpirun(np: usize, args: &[&str]) -> Output {
    let out = Command::new("mpirun")
        .args([
            "--allow-run-as-root",
            "--oversubscribe",
            "-np",
            &np.to_string(),
            env!("CARGO_BIN_EXE_talus"),
            "--threads",
            "1",
        ])
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("mpirun (install openmpi-bin)");
    assert!(
        out.status.success(),
        "mpirun -np {np} talus {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn checksum(out: &Output) -> String {
    let s = String::from_utf8_lossy(&out.stdout);
    s.lines()
        .rev()
        .find_map(|l| l.strip_prefix("state checksum: "))
        .unwrap_or_else(|| panic!("no checksum in {s}"))
        .to_string()
}

fn run(np: usize, dir: &Path, extra: &[&str]) -> String {
    let sc = scenario();
    let mut args = vec![
        "run",
        sc.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    checksum(&mpirun(np, &args))
}

#[test]
fn the_checksum_and_files_do_not_depend_on_the_rank_count() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs: Vec<PathBuf> = (1..=3).map(|n| tmp.path().join(format!("np{n}"))).collect();
    let sums: Vec<String> = (1..=3)
        .map(|n| run(n, &dirs[n - 1], &["--stop-after-steps", "600"]))
        .collect();
    assert_eq!(sums[0], sums[1], "1 and 2 ranks");
    assert_eq!(sums[0], sums[2], "1 and 3 ranks");
    for n in 2..=3 {
        let ckpt = "checkpoints/ckpt.000000000600.bin";
        assert_eq!(
            std::fs::read(dirs[0].join(ckpt)).unwrap(),
            std::fs::read(dirs[n - 1].join(ckpt)).unwrap(),
            "checkpoint on {n} ranks"
        );
    }
}

#[test]
fn a_checkpoint_of_two_ranks_resumes_on_one_or_three() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = run(1, &tmp.path().join("whole"), &["--stop-after-steps", "900"]);
    for n in [1, 3] {
        let d = tmp.path().join(format!("to{n}"));
        run(2, &d, &["--stop-after-steps", "400"]);
        let resumed = run(n, &d, &["--resume", "--stop-after-steps", "900"]);
        assert_eq!(whole, resumed, "2 ranks, then {n}");
    }
}

#[test]
fn the_benchmark_on_two_ranks_allocates_nothing_in_its_steady_steps() {
    // (its last 1000 steps hold about 28 builds, each with a migration and a ghost
    // exchange; the count is summed over the processes)
    let out = mpirun(2, &["bench", "heap"]);
    let s = String::from_utf8_lossy(&out.stdout);
    let line = s
        .lines()
        .find(|l| l.contains("allocations during the last 1000 steps"))
        .unwrap_or_else(|| panic!("no allocation count in {s}"));
    assert!(line.ends_with(": 0"), "{line}");
}
