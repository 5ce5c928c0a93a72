//! The slit delivers its target mass flow rate within 1% over any 0.1 s window once
//! pouring has started (tests/data/scenarios/tiny-heap.toml: 3 g/s, sizes uniform in
//! 0.09..0.11 cm, at rest, under gravity).

use std::path::PathBuf;
use talus::insert::{self, InserterState};
use talus::placement::Placement;
use talus_engine::Simulation;

#[test]
fn mass_rate_is_delivered_within_one_percent_over_every_window() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/scenarios/tiny-heap.toml");
    let loaded = talus::scenario::load(&path).unwrap();
    let spec = &loaded.scenario.inserters[0];
    let rate = spec.mass_rate.unwrap();
    let mut sim = Simulation::new(loaded.resolve().config, &[]);
    let mut st = InserterState::new(spec);
    let mut placement = Placement::default();
    let mut next_id = 1;
    let mut mass = vec![0.0];
    let steps = 35_000; // 0.35 s
    for _ in 0..steps {
        insert::step(
            spec,
            &mut st,
            &mut sim,
            &loaded,
            &mut next_id,
            &mut placement,
        );
        sim.step();
        mass.push(sim.counters.inserted_mass);
    }
    let dt = sim.config.dt;
    let window = (0.1 / dt).round() as usize;
    let mut worst: f64 = 0.0;
    for start in (0..=steps - window).step_by(50) {
        let delivered = mass[start + window] - mass[start];
        let err = (delivered / (rate * 0.1) - 1.0).abs();
        worst = worst.max(err);
    }
    eprintln!(
        "worst relative error over 0.1 s windows: {worst:.2e}; {} particles, {} failed placements",
        st.inserted, st.failed_attempts
    );
    assert!(worst < 0.01, "inflow off by {worst}");
    assert!(st.inserted > 700, "{} inserted", st.inserted);
}
