//! Conversions between LAMMPS files and engine particles.

use talus_engine::ParticleInit;
use talus_formats::lammps::{DataAtom, LammpsData};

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

/// Whether data files are decompressed on a second thread while they are parsed
/// (`LammpsData::from_bytes`): when the command's pool has more than one thread, so that a
/// 1-thread run stays on one core.
pub fn overlap_reads() -> bool {
    rayon::current_num_threads() > 1
}
