//! Conversions between LAMMPS files and engine particles.

use talus_engine::{ParticleInit, Simulation};
use talus_formats::lammps::{DataAtom, DumpAtom, LammpsData};

/// Engine particles of a data file (`atom_style sphere`); types listed in `frozen_types`
/// (1-based, as in the file) are frozen. Masses follow LAMMPS `read_data` bit for bit.
pub fn particles_from_data(data: &LammpsData, frozen_types: &[u32]) -> Vec<ParticleInit> {
    data.atoms
        .iter()
        .map(|a| particle_from_atom(a, frozen_types.contains(&a.kind)))
        .collect()
}

/// One data-file atom as an engine particle.
pub fn particle_from_atom(a: &DataAtom, frozen: bool) -> ParticleInit {
    let radius = 0.5 * a.diameter;
    ParticleInit {
        id: a.id,
        kind: a.kind - 1,
        radius,
        mass: ParticleInit::lammps_mass(radius, a.density),
        x: a.x,
        v: a.v,
        omega: a.omega,
        frozen,
    }
}

/// The locals of a simulation as dump rows, in id order.
pub fn dump_atoms(sim: &Simulation) -> Vec<DumpAtom> {
    let p = &sim.particles;
    sim.slots_by_id()
        .into_iter()
        .map(|s| {
            let s = s as usize;
            DumpAtom {
                id: p.id[s],
                kind: p.kind[s] + 1,
                radius: p.radius[s],
                x: p.x[s],
                v: p.v[s],
                omega: p.omega[s],
                f: p.force[s],
                tq: p.torque[s],
            }
        })
        .collect()
}

/// The locals of a simulation as a data file (diameter and density per atom), in id order.
pub fn data_from_simulation(sim: &Simulation, title: &str) -> LammpsData {
    let p = &sim.particles;
    let d = &sim.config.domain;
    LammpsData {
        title: title.to_string(),
        n_types: sim.config.contacts.n_types,
        lo: d.lo,
        hi: d.hi,
        atoms: sim
            .slots_by_id()
            .into_iter()
            .map(|s| {
                let s = s as usize;
                let r = p.radius[s];
                DataAtom {
                    id: p.id[s],
                    kind: p.kind[s] + 1,
                    diameter: 2.0 * r,
                    density: p.mass[s] / (4.0 * std::f64::consts::PI / 3.0 * r * r * r),
                    x: p.x[s],
                    image: [0; 3],
                    v: p.v[s],
                    omega: p.omega[s],
                }
            })
            .collect(),
    }
}
