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
