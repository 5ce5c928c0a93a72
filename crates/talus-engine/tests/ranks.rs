//! Domain decomposition without MPI: ranks as threads ([`ThreadComm`]). The state checksum
//! after N steps must be the same on 1, 2 and 3 ranks, and a state saved on 2 ranks must
//! continue on 1 or 3 to the same checksum.

mod common;
use common::*;
use std::sync::Arc;
use talus_engine::{EngineState, SimConfig, Simulation, ThreadComm};
use talus_formats::lammps::LammpsData;

/// Fixture (c) with its x axis made non-periodic (walls of the box) so it can be cut.
fn settle_config() -> (SimConfig, Vec<talus_engine::ParticleInit>) {
    let data = LammpsData::read(&fixture("c_settle_rough_base").join("data.settle")).unwrap();
    let mut sim = simulation(&data, &[1], [false, true, false], vec![floor()], true);
    // the default rule, whose check merges the boxes of all ranks
    sim.config.neighbor_check = talus_engine::NeighborCheck::default();
    let parts: Vec<_> = (0..sim.particles.len())
        .map(|s| sim.particles.get(s))
        .collect();
    (sim.config.clone(), parts)
}

fn on_ranks<T: Send + 'static>(
    n: usize,
    f: impl Fn(Arc<ThreadComm>) -> T + Send + Sync + 'static,
) -> Vec<T> {
    let f = Arc::new(f);
    let handles: Vec<_> = ThreadComm::group(n)
        .into_iter()
        .map(|c| {
            let f = f.clone();
            std::thread::spawn(move || f(Arc::new(c)))
        })
        .collect();
    handles.into_iter().map(|h| h.join().unwrap()).collect()
}

fn run_on(n: usize, steps: u64) -> Vec<u64> {
    on_ranks(n, move |comm| {
        let (cfg, parts) = settle_config();
        let mut sim = Simulation::new_distributed(cfg, &parts, comm);
        sim.run(steps);
        sim.checksum()
    })
}

#[test]
fn checksum_is_independent_of_the_rank_count() {
    let one = run_on(1, 1500);
    for n in [2, 3] {
        let sums = run_on(n, 1500);
        assert!(
            sums.iter().all(|s| *s == one[0]),
            "{n} ranks: {sums:x?} vs {:x}",
            one[0]
        );
    }
}

#[test]
fn a_state_saved_on_two_ranks_continues_on_one_or_three() {
    let whole = run_on(1, 1500)[0];
    let saved: Vec<EngineState> = on_ranks(2, |comm| {
        let (cfg, parts) = settle_config();
        let mut sim = Simulation::new_distributed(cfg, &parts, comm);
        sim.run(700);
        sim.state()
    });
    assert_eq!(saved[0], saved[1], "every rank gets the whole state");
    for n in [1, 3] {
        let st = saved[0].clone();
        let sums = on_ranks(n, move |comm| {
            let (cfg, _) = settle_config();
            let mut sim = Simulation::from_state_distributed(cfg, &st, comm);
            sim.run(800);
            sim.checksum()
        });
        assert!(
            sums.iter().all(|s| *s == whole),
            "resumed on {n} ranks: {sums:x?} vs {whole:x}"
        );
    }
}

/// Two spheres on either side of the cut between two ranks, 0.116 cm apart at the build
/// (beyond the interaction range `2 R + skin` = 0.11 cm, so not listed): one at rest on the
/// right, 0.115 cm from the cut, the other 0.001 cm left of it moving towards it at 100
/// cm/s, so that they touch after it moved 1.6 skins. Only the moving one is searched by
/// the relative rule, on its rank, where only a ghost exchanged beyond the interaction
/// range shows it the other: 2 ranks must give the state of 1, and the resting one must
/// have been pushed. Ballast spheres far away put the cut at x = 2: a frozen one there
/// (away from the pair across the periodic y and z), 50 to its left and 49 to its right.
#[test]
fn a_contact_across_a_slab_cut_beyond_the_interaction_range_is_seen() {
    use talus_engine::{ContactParams, ContactTable, Domain, ParticleInit};
    const R: f64 = 0.05;
    let run = |n: usize| {
        on_ranks(n, move |comm| {
            let domain = Domain {
                lo: [0.0; 3],
                hi: [4.0, 1.0, 1.0],
                periodic: [false, true, true],
                walls: vec![],
                outflow: vec![],
            };
            let table = ContactTable::uniform(1, ContactParams::paper_cgs());
            let mut cfg = SimConfig::new(domain, table, 1e-5, 0.01);
            cfg.gravity = [0.0; 3];
            let mass = ParticleInit::lammps_mass(R, 2.5);
            let sphere = |id: u64, x: [f64; 3], vx: f64, frozen: bool| ParticleInit {
                id,
                kind: 0,
                radius: R,
                mass,
                x,
                v: [vx, 0.0, 0.0],
                omega: [0.0; 3],
                frozen,
            };
            let mut parts = vec![
                sphere(1, [1.999, 0.25, 0.25], 100.0, false),
                sphere(2, [2.115, 0.25, 0.25], 0.0, false),
                sphere(3, [2.0, 0.75, 0.75], 0.0, true),
            ];
            for k in 0..99u64 {
                let x = if k < 50 { 0.2 } else { 3.6 };
                let (a, b) = (k % 50 / 7, k % 50 % 7);
                let at = [
                    x + 0.01 * (k % 3) as f64,
                    0.07 + 0.14 * a as f64,
                    0.07 + 0.14 * b as f64,
                ];
                parts.push(sphere(10 + k, at, 0.0, true));
            }
            let mut sim = Simulation::new_distributed(cfg, &parts, comm);
            if let Some(d) = &sim.decomp {
                if d.comm.size() == 2 {
                    assert!((d.cuts[1] - 2.0).abs() < 1e-12, "cut at {}", d.cuts[1]);
                }
            }
            sim.run(40);
            let pushed = sim.particles.slot_of(2).map(|s| sim.particles.v[s][0]);
            (sim.checksum(), pushed)
        })
    };
    let one = run(1);
    let pushed = one[0].1.expect("one rank holds all");
    assert!(
        pushed > 1.0,
        "the resting sphere was not pushed: vx = {pushed}"
    );
    let two = run(2);
    for (sum, _) in &two {
        assert_eq!(*sum, one[0].0, "2 ranks against 1");
    }
}

/// Cuts balanced by the pair kernels' time (`Balance::Time`, at every build) move
/// elsewhere than by counts, and change no bit: the checksum is the one of a single rank.
#[test]
fn balancing_by_time_moves_the_cuts_and_changes_no_bit() {
    let one = run_on(1, 1500);
    for n in [2, 3] {
        let run = |balance: talus_engine::Balance| {
            on_ranks(n, move |comm| {
                let (mut cfg, parts) = settle_config();
                cfg.balance = balance;
                let mut sim = Simulation::new_distributed(cfg, &parts, comm);
                sim.decomp.as_mut().unwrap().balance_every = 1;
                sim.run(1500);
                let builds = sim.neighbor.builds;
                let cuts = sim.decomp.as_ref().unwrap().cuts.clone();
                (sim.checksum(), builds, cuts)
            })
        };
        let by_count = run(talus_engine::Balance::Count);
        for (k, (sum, builds, cuts)) in run(talus_engine::Balance::Time).iter().enumerate() {
            assert_eq!(*sum, one[0], "{n} ranks: {sum:x} vs {:x}", one[0]);
            assert!(*builds > 2, "{n} ranks: {builds} builds");
            assert_ne!(*cuts, by_count[k].2, "{n} ranks: the cuts are the counts'");
        }
    }
}
