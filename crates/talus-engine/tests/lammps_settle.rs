//! Validation against LAMMPS fixture (c): 768 spheres settling on a frozen rough base of 72
//! spheres between periodic sides, onto a `wall/gran` floor (`tests/data/lammps/
//! c_settle_rough_base/README.md`). Many-body contacts make round-off grow with the
//! collisions, and our per-particle summation order (partners in id order) differs from
//! LAMMPS' neighbour-list order, so per-particle agreement is tested with tolerances that
//! grow with the step; the bed statistics (kinetic energies, contacts with the floor) are
//! tested over the whole run.

mod common;
use common::*;
use talus_formats::lammps::LammpsData;

/// Deviations per dumped step; energies (ours, LAMMPS) per thermo step; mean heights.
type Outcome = (
    Vec<(u64, Deviation)>,
    Vec<(u64, [f64; 2], [f64; 2])>,
    Vec<(u64, f64, f64)>,
);

fn run_c() -> Outcome {
    let data = LammpsData::read(&fixture("c_settle_rough_base").join("data.settle")).unwrap();
    let mut sim = simulation(&data, &[1], [true, true, false], vec![floor()], true);
    let frames = frames("c_settle_rough_base", &["dump.snapshots.txt"]);
    let log = std::fs::read_to_string(fixture("c_settle_rough_base").join("log.lammps")).unwrap();
    // thermo lines: step atoms tke rke frz1 frz2 frz3 nfloor
    let thermo: Vec<Vec<f64>> = log
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(|w| w.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
        })
        .filter_map(|r| r.ok())
        .filter(|r| r.len() == 8)
        .collect();
    assert_eq!(thermo.len(), 201, "thermo every 10 steps, 0..2000");
    sim.setup();
    let mut devs = Vec::new();
    let mut energies = Vec::new();
    let mut heights = Vec::new();
    for step in 0..=2000u64 {
        if step > 0 {
            sim.step();
        }
        if let Some(fr) = frames.get(&step) {
            devs.push((step, compare(&sim, fr, 1e-3)));
            let (z, ty) = (fr.column("z").unwrap(), fr.column("type").unwrap());
            let lmp: Vec<f64> = fr
                .rows
                .iter()
                .filter(|r| r[ty] == 2.0)
                .map(|r| r[z])
                .collect();
            let ours = mean_mobile_height(&sim);
            heights.push((step, ours, lmp.iter().sum::<f64>() / lmp.len() as f64));
        }
        if step % 10 == 0 {
            let t = &thermo[(step / 10) as usize];
            assert_eq!(t[0] as u64, step);
            let (kt, kr) = sim.kinetic_energy();
            energies.push((step, [kt, kr], [t[2], t[3]]));
            let p = &sim.particles;
            let on_floor = (0..p.len())
                .filter(|&s| !p.frozen[s] && p.x[s][2] < 0.05)
                .count();
            assert_eq!(
                on_floor as f64, t[7],
                "step {step}: spheres touching the floor"
            );
        }
    }
    (devs, energies, heights)
}

fn mean_mobile_height(sim: &talus_engine::Simulation) -> f64 {
    let p = &sim.particles;
    let z: Vec<f64> = (0..p.len())
        .filter(|&s| !p.frozen[s])
        .map(|s| p.x[s][2])
        .collect();
    z.iter().sum::<f64>() / z.len() as f64
}

#[test]
fn c_settling_bed_follows_lammps() {
    let (devs, energies, heights) = run_c();
    // Absolute per-particle tolerances (cgs) on x, v, omega, f, tq by step: ten times what
    // an independent implementation with another summation order shows
    // (tests/data/lammps/README.md), and measured for Talus in docs/validation/engine.md.
    // Steps 0 and 1 are bit-identical (before the first contact nothing is summed).
    let tol = |step: u64| -> [f64; 5] {
        match step {
            0..=1 => [0.0; 5],
            2..=300 => [7e-15, 1.1e-12, 5e-11, 2e-11, 3.4e-13],
            301..=500 => [3e-14, 1e-10, 2.4e-9, 5e-10, 9e-12],
            501..=1000 => [3.3e-13, 9.2e-10, 1.9e-8, 1.1e-8, 2.2e-10],
            _ => [3.1e-10, 1.4e-6, 2.8e-5, 8.7e-6, 1.5e-7],
        }
    };
    for (step, d) in &devs {
        eprintln!(
            "step {step:5}: max |diff| x {:.2e} v {:.2e} w {:.2e} f {:.2e} tq {:.2e}",
            d.abs[0], d.abs[1], d.abs[2], d.abs[3], d.abs[4]
        );
    }
    for (step, d) in &devs {
        let t = tol(*step);
        #[allow(clippy::needless_range_loop)]
        for q in 0..5 {
            assert!(
                d.abs[q] <= t[q],
                "step {step}: quantity {q} deviates by {:e} > {:e}",
                d.abs[q],
                t[q]
            );
        }
    }
    // bed statistics over the whole run: kinetic energies within 1e-6 relative (of the
    // initial energy) at every thermo step
    let e0 = energies[0].2[0];
    let mut worst: f64 = 0.0;
    for (step, ours, lmp) in &energies {
        for k in 0..2 {
            let d = (ours[k] - lmp[k]).abs() / e0;
            worst = worst.max(d);
            assert!(
                d < 1e-6,
                "step {step}: kinetic energy {k} {} vs LAMMPS {}",
                ours[k],
                lmp[k]
            );
        }
    }
    eprintln!("worst kinetic-energy deviation / E0 over 2000 steps: {worst:.2e}");
    for (step, ours, lmp) in heights {
        eprintln!("step {step:5}: mean height {ours:.15} (LAMMPS {lmp:.15})");
        assert!(
            (ours - lmp).abs() < 1e-12,
            "step {step}: mean height {ours} vs {lmp}"
        );
    }
}
