//! Shared helpers of the LAMMPS comparison tests: loading a fixture's data file into a
//! simulation and comparing our state with a LAMMPS dump frame.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use talus_engine::{
    ContactParams, ContactTable, Domain, NeighborCheck, ParticleInit, SimConfig, Simulation, Wall,
    WallSide,
};
use talus_formats::lammps::{read_dump, DumpFrame, LammpsData};

/// `tests/data/lammps/<name>` of the workspace.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/lammps")
        .join(name)
}

/// Particles of a data file; types in `frozen_types` (1-based) are frozen.
pub fn particles(data: &LammpsData, frozen_types: &[u32]) -> Vec<ParticleInit> {
    data.atoms
        .iter()
        .map(|a| {
            let radius = 0.5 * a.diameter;
            ParticleInit {
                id: a.id,
                kind: a.kind - 1,
                radius,
                mass: ParticleInit::lammps_mass(radius, a.density),
                x: a.x,
                v: a.v,
                omega: a.omega,
                frozen: frozen_types.contains(&a.kind),
            }
        })
        .collect()
}

/// A floor wall `zplane 0.0 NULL` with the paper's law.
pub fn floor() -> Wall {
    Wall {
        axis: 2,
        position: 0.0,
        side: WallSide::Above,
        params: ContactParams::paper_cgs(),
    }
}

/// A simulation of a fixture with the paper's `gran/hertz/history` law, dt = 1e-5, skin 0.01.
pub fn simulation(
    data: &LammpsData,
    frozen: &[u32],
    periodic: [bool; 3],
    walls: Vec<Wall>,
    gravity: bool,
) -> Simulation {
    let domain = Domain {
        lo: data.lo,
        hi: data.hi,
        periodic,
        walls,
        outflow: vec![],
    };
    let table = ContactTable::uniform(data.n_types.max(1), ContactParams::paper_cgs());
    let mut cfg = SimConfig::new(domain, table, 1e-5, 0.01);
    // LAMMPS' rebuild schedule, so that positions are wrapped into the periodic box at the
    // same steps as in the dumps
    cfg.neighbor_check = NeighborCheck::Lammps;
    if gravity {
        cfg.gravity = [0.0, 0.0, -981.0];
    }
    Simulation::new(cfg, &particles(data, frozen))
}

/// All frames of the given dump files of a fixture, by step (later files add atoms).
pub fn frames(dir: &str, files: &[&str]) -> BTreeMap<u64, DumpFrame> {
    let mut out: BTreeMap<u64, DumpFrame> = BTreeMap::new();
    for f in files {
        for fr in read_dump(&fixture(dir).join(f)).unwrap() {
            out.insert(fr.step, fr);
        }
    }
    out
}

/// Largest deviation of each quantity (x, v, omega, f, tq) in a frame, as
/// `|ours - lammps| / max(|lammps|, floor / rel)` so that a deviation passes at <= rel.
#[derive(Default, Debug, Clone, Copy)]
pub struct Deviation {
    /// Largest relative deviation per quantity: x, v, omega, f, tq.
    pub rel: [f64; 5],
    /// Largest absolute deviation per quantity.
    pub abs: [f64; 5],
}

/// Compares every particle of a frame with the simulation.
pub fn compare(sim: &Simulation, frame: &DumpFrame, abs_floor: f64) -> Deviation {
    let p = &sim.particles;
    let names = [
        ["x", "y", "z"],
        ["vx", "vy", "vz"],
        ["omegax", "omegay", "omegaz"],
        ["fx", "fy", "fz"],
        ["tqx", "tqy", "tqz"],
    ];
    let cols: Vec<[usize; 3]> = names
        .iter()
        .map(|n| n.map(|c| frame.column(c).expect(c)))
        .collect();
    let id_col = frame.column("id").unwrap();
    let mut d = Deviation::default();
    for row in &frame.rows {
        let id = row[id_col] as u64;
        let s = p.slot_of(id).expect("particle in dump");
        let ours = [p.x[s], p.v[s], p.omega[s], p.force[s], p.torque[s]];
        for q in 0..5 {
            for c in 0..3 {
                let r = row[cols[q][c]];
                let diff = (ours[q][c] - r).abs();
                d.abs[q] = d.abs[q].max(diff);
                let scale = r.abs().max(abs_floor);
                d.rel[q] = d.rel[q].max(diff / scale);
            }
        }
    }
    d
}
