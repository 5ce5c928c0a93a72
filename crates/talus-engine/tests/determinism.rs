//! Bit-reproducibility: the state after N steps (its checksum) does not depend on the
//! thread count, on how often particles are re-sorted, on insertion or deletion of
//! unrelated particles, or on a save and restore in the middle of the run.

mod common;
use common::*;
use talus_engine::{NeighborCheck, ParticleInit, Simulation};
use talus_formats::lammps::LammpsData;

/// Fixture (c) under the default rebuild rule (the relative one; the LAMMPS fixtures'
/// common set-up picks LAMMPS' rule).
fn settle(periodic: bool) -> Simulation {
    let data = LammpsData::read(&fixture("c_settle_rough_base").join("data.settle")).unwrap();
    let mut sim = simulation(
        &data,
        &[1],
        [periodic, periodic, false],
        vec![floor()],
        true,
    );
    sim.config.neighbor_check = NeighborCheck::default();
    sim
}

fn with_threads<T: Send>(n: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn checksum_is_independent_of_thread_count() {
    let sums: Vec<u64> = [1, 2, 3]
        .iter()
        .map(|&n| {
            with_threads(n, || {
                let mut sim = settle(true);
                sim.config.sort_every = 3;
                sim.run(1500);
                sim.checksum()
            })
        })
        .collect();
    eprintln!("checksums with 1, 2, 3 threads: {sums:x?}");
    assert_eq!(sums[0], sums[1]);
    assert_eq!(sums[0], sums[2]);
}

/// `run(n)` makes each step's next initial integration at the end of its force
/// computation; that must give the bits of `n` separate steps, also across builds and
/// when `run` is called in pieces.
#[test]
fn run_gives_the_bits_of_single_steps() {
    let mut one = settle(true);
    for _ in 0..700 {
        one.step();
    }
    let mut fused = settle(true);
    fused.run(300);
    fused.step();
    fused.run(399);
    assert!(
        fused.neighbor.builds > 3,
        "builds {}",
        fused.neighbor.builds
    );
    assert_eq!(one.checksum(), fused.checksum());
    assert_eq!(one.neighbor.builds, fused.neighbor.builds);
}

/// The same with the base's spheres mobile, so that mobile spheres rest on the floor: the
/// fused end of a step (gravity, the walls on the spheres near them, the kicks) gives the
/// bits of separate steps.
#[test]
fn run_gives_the_bits_of_single_steps_on_a_wall() {
    let make = || {
        let data = LammpsData::read(&fixture("c_settle_rough_base").join("data.settle")).unwrap();
        let mut sim = simulation(&data, &[], [true, true, false], vec![floor()], true);
        sim.config.neighbor_check = NeighborCheck::default();
        sim
    };
    let mut one = make();
    for _ in 0..400 {
        one.step();
    }
    let mut fused = make();
    fused.run(400);
    let p = &fused.particles;
    let on_floor = (0..p.len())
        .filter(|&s| !p.frozen[s] && p.x[s][2] < p.radius[s])
        .count();
    assert!(on_floor > 10, "{on_floor} mobile spheres touch the floor");
    assert_eq!(one.checksum(), fused.checksum());
}

#[test]
fn checksum_is_independent_of_sorting() {
    let sums: Vec<u64> = [0, 1, 5]
        .iter()
        .map(|&every| {
            let mut sim = settle(true);
            sim.config.sort_every = every;
            sim.run(1500);
            sim.checksum()
        })
        .collect();
    assert_eq!(sums[0], sums[1]);
    assert_eq!(sums[0], sums[2]);
}

#[test]
fn inserting_and_deleting_elsewhere_disturbs_nobody() {
    // Without periodic axes the rebuild schedule cannot change any coordinate, so an
    // extra particle far away (and the extra rebuilds it causes) must leave every other
    // particle bit-identical, contact histories included.
    let mut plain = settle(false);
    plain.run(1200);
    let mut other = settle(false);
    other.run(400);
    let far = ParticleInit {
        id: 100_000,
        kind: 1,
        radius: 0.05,
        mass: 1e-3,
        x: [0.5, 0.5, 1.9],
        v: [0.0; 3],
        omega: [0.0; 3],
        frozen: false,
    };
    other.insert(far);
    other.run(400);
    assert!(other.particles.slot_of(100_000).is_some());
    other.delete(100_000);
    other.run(400);
    assert!(other.particles.slot_of(100_000).is_none());
    assert_eq!(plain.checksum(), other.checksum());
}

#[test]
fn save_and_restore_continues_bit_for_bit() {
    let mut whole = settle(true);
    whole.run(1500);
    let mut first = settle(true);
    first.run(700);
    let state = first.state();
    let config = first.config.clone();
    drop(first);
    let mut second = Simulation::from_state(config, &state);
    second.run(800);
    assert_eq!(second.step, 1500);
    assert_eq!(whole.checksum(), second.checksum());
}

/// The pair loop's tally counts every pair and contact of every step once, whatever the
/// thread count,
/// puts each worker's busy time within the loops' wall time, and is zeroed by a reset.
#[test]
fn the_pair_tally_counts_every_pair_once() {
    for n in [1, 2, 3] {
        with_threads(n, || {
            let _awake = talus_engine::KeepAwake::new();
            let mut sim = settle(true);
            // (settled far enough for contacts)
            sim.run(800);
            sim.tally.reset();
            let (mut want, mut touching) = (0u64, 0u64);
            for _ in 0..60 {
                sim.step();
                want += sim.neighbor.n_pairs() as u64;
                touching += sim.stats.contacts as u64;
            }
            let shares = sim.tally.shares();
            assert!(
                !shares.is_empty() && shares.len() <= n,
                "{n} threads: {shares:?}"
            );
            let got: u64 = shares.iter().map(|s| s.pairs).sum();
            assert_eq!(got, want, "{n} threads: {shares:?}");
            let contacts: u64 = shares.iter().map(|s| s.contacts).sum();
            assert!(touching > 0);
            assert_eq!(contacts, touching, "{n} threads: {shares:?}");
            let busy: f64 = shares.iter().map(|s| s.busy).sum();
            assert!(sim.tally.loop_seconds() > 0.0);
            for s in &shares {
                // (a worker may take no chunk of a small loop)
                assert!(
                    s.busy >= 0.0 && s.busy <= 1.0 + 1e-3,
                    "{n} threads: {shares:?}"
                );
                assert!(s.pairs == 0 || s.busy > 0.0, "{n} threads: {shares:?}");
                assert!(
                    s.pairs == 0 || s.ns_per_pair() > 0.0,
                    "{n} threads: {shares:?}"
                );
            }
            assert!(busy <= n as f64 + 1e-3);
            sim.tally.reset();
            assert!(sim.tally.shares().is_empty());
            assert_eq!(sim.tally.loop_seconds(), 0.0);
        });
    }
}
