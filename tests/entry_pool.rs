//! The pairs' force entries in the engine's pool (`Simulation::set_keep_pair_forces(false)`,
//! the run driver's and the benchmarks' setting) give the bits of the lists' layout: on
//! 1, 2 and 3 threads, on ranks as threads (whose ghosts' pairs write to a sink, and
//! whose cells are numbered with the cut axis slowest), with a
//! pool so small that chunks find no slot free (and use the lists' layout in the same
//! loop), across neighbour builds; and a step asked to keep the forces gives the contacts
//! of the lists' layout.

use std::sync::Arc;
use talus::bench::{distribute, heap_bench_simulation, BENCH_SKIN};
use talus_engine::{Contact, Simulation, ThreadComm};

/// Steps of each run: about three neighbour builds of the benchmark heap.
const STEPS: u64 = 120;

fn with_threads<T: Send>(n: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
        .install(f)
}

/// The benchmark heap (35,506 spheres, 69 chunks of locals) with its entries in a pool
/// of `slots` slots (0: the default; `None`: the lists' layout).
fn heap(slots: Option<usize>) -> Simulation {
    let mut sim = heap_bench_simulation(1, BENCH_SKIN);
    if let Some(s) = slots {
        sim.set_keep_pair_forces(false);
        sim.set_entry_pool_slots(s);
    }
    sim
}

#[test]
fn pooled_entries_give_the_bits_of_the_lists_layout() {
    let want = with_threads(2, || {
        let mut sim = heap(None);
        sim.run(STEPS);
        assert_eq!(
            sim.entry_pool_counts()[0],
            0,
            "the lists' layout used a pool"
        );
        sim.checksum()
    });
    let (mut got_slot, mut found_none) = (0, 0);
    for slots in [0, 2, 8, 24] {
        for threads in [1, 2, 3] {
            let (sum, counts) = with_threads(threads, || {
                let mut sim = heap(Some(slots));
                sim.run(STEPS);
                (sim.checksum(), sim.entry_pool_counts())
            });
            assert_eq!(
                sum, want,
                "{slots} slots, {threads} threads: {sum:x} against {want:x}"
            );
            // every evaluation (set-up's among them) used the pool
            assert_eq!(counts[0], STEPS + 1, "{slots} slots, {threads} threads");
            got_slot += counts[1];
            found_none += counts[2];
        }
    }
    // the slots changed between two steps of one build's lists
    let sum = with_threads(2, || {
        let mut sim = heap(Some(8));
        sim.run(STEPS / 2);
        sim.set_entry_pool_slots(2);
        sim.run(STEPS - STEPS / 2);
        sim.checksum()
    });
    assert_eq!(sum, want, "slots changed: {sum:x} against {want:x}");
    // both places were used
    assert!(
        got_slot > 0 && found_none > 0,
        "slots taken {got_slot}, none free {found_none}"
    );
}

#[test]
fn pooled_entries_on_ranks_give_the_bits_of_one_process() {
    let want = {
        let mut sim = heap(None);
        sim.run(STEPS);
        sim.checksum()
    };
    for n in [2, 3] {
        let handles: Vec<_> = ThreadComm::group(n)
            .into_iter()
            .map(|c| {
                std::thread::spawn(move || {
                    let mut sim = distribute(heap(None), Arc::new(c));
                    sim.set_keep_pair_forces(false);
                    sim.set_entry_pool_slots(4);
                    sim.run(STEPS);
                    (sim.checksum(), sim.entry_pool_counts())
                })
            })
            .collect();
        for h in handles {
            let (sum, counts) = h.join().unwrap();
            assert_eq!(sum, want, "{n} ranks: {sum:x} against {want:x}");
            // every evaluation used the pool, and on every rank chunks took slots (their
            // cells numbered with the cut axis slowest, most chunks are written by the
            // rank's own chunks only) and others found none free
            assert_eq!(counts[0], STEPS + 1, "{n} ranks: {counts:?}");
            assert!(counts[1] > 0 && counts[2] > 0, "{n} ranks: {counts:?}");
        }
    }
}

/// A contact with its force and branch as bits: ids, wall, force, branch.
type ContactBits = (u64, Option<u64>, usize, [u64; 3], [u64; 3]);

/// The contacts of a step, with the forces as bits.
fn contact_bits(sim: &Simulation) -> Vec<ContactBits> {
    sim.contacts()
        .iter()
        .map(|c: &Contact| {
            (
                c.a,
                c.b,
                c.wall,
                c.force.map(f64::to_bits),
                c.branch.map(f64::to_bits),
            )
        })
        .collect()
}

#[test]
fn a_step_that_keeps_the_forces_gives_the_contacts_of_the_lists_layout() {
    with_threads(2, || {
        let mut lists = heap(None);
        let mut pooled = heap(Some(8));
        for step in 1..=70u64 {
            let sample = step % 35 == 0;
            if sample {
                pooled.keep_pair_forces_once();
            }
            lists.step();
            pooled.step();
            assert_eq!(pooled.pair_forces_kept(), sample, "step {step}");
            if sample {
                let want = contact_bits(&lists);
                assert!(want.len() > 80_000, "{} contacts", want.len());
                assert_eq!(contact_bits(&pooled), want, "step {step}");
            }
        }
        assert_eq!(pooled.checksum(), lists.checksum());
        // a step that did not keep them has no contacts to give
        pooled.step();
        let asked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| pooled.contacts()));
        assert!(asked.is_err(), "contacts() of a pooled step");
    });
}

/// `talus run` keeps the pairs' forces for the steps that write a sample, and lets the
/// others use the pool: the benchmark heap as a scenario (`tests/data/scenarios/
/// bench-heap.toml`: 35,506 spheres from its data file, 69 chunks, a pool by default;
/// 2000 steps sampled every 1000) ends with the checksum of `talus bench heap` and of the
/// same run without a pool (`TALUS_POOL_SLOTS=1000`: more slots than half the chunks, so
/// none), and its samples are those of the run without a pool, byte for byte.
#[test]
fn the_run_driver_samples_contacts_with_the_pool_in_use() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/scenarios/bench-heap.toml");
    let run = |name: &str, slots: Option<&str>| {
        let out = dir.path().join(name);
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_talus"));
        cmd.args([
            "--threads",
            "2",
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        match slots {
            Some(s) => cmd.env("TALUS_POOL_SLOTS", s),
            None => cmd.env_remove("TALUS_POOL_SLOTS"),
        };
        let o = cmd.output().unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let info: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("run_info.json")).unwrap())
                .unwrap();
        let log = std::fs::read_to_string(out.join("log.txt")).unwrap();
        (info["checksum"].as_str().unwrap().to_string(), log, out)
    };
    let pool_line = |log: &str| -> u64 {
        log.lines()
            .find_map(|l| l.split("the engine's pool in ").nth(1))
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .expect("the pool's line in the log")
    };
    let (want, log, lists) = run("lists", Some("1000"));
    assert_eq!(want, "af39095da9c51c7f");
    assert_eq!(pool_line(&log), 0, "{log}");
    let (got, log, pool) = run("pool", None);
    assert_eq!(got, want);
    // every evaluation (set-up's among them) but the two of the samples' steps
    assert_eq!(pool_line(&log), 2001 - 2, "{log}");
    let a = talus_formats::samples::list_samples(&lists).unwrap();
    let b = talus_formats::samples::list_samples(&pool).unwrap();
    assert_eq!((a.len(), b.len()), (2, 2));
    for (fa, fb) in a.iter().zip(&b) {
        let (sa, sb) = (std::fs::read(fa).unwrap(), std::fs::read(fb).unwrap());
        assert!(
            sa == sb,
            "{} differs from the lists' layout's",
            fb.display()
        );
        let s = talus_formats::samples::Sample::read(fb).unwrap();
        assert!(s.contact_a.len() > 80_000, "{} contacts", s.contact_a.len());
    }
}
