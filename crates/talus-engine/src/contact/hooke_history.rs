//! LAMMPS `pair_style gran/hooke/history` (linear spring-dashpot with shear history;
//! LAMMPS `pair_gran_hooke_history.cpp`, Cundall and Strack, Geotechnique 29 (1979)).

use super::{history_contact, ContactGeometry, ContactParams};
use crate::vec3::Vec3;

/// Force on `i` and torque vector of a Hooke contact with history.
#[inline(always)]
pub(super) fn force(
    p: &ContactParams,
    g: &ContactGeometry,
    shear: &mut Vec3,
    update: bool,
    dt: f64,
) -> (Vec3, Vec3) {
    let damp = g.meff * p.gamma_n * g.vnnr * g.rsqinv;
    let mut ccel = p.kn * g.overlap * g.rinv - damp;
    if p.limit_damping && ccel < 0.0 {
        ccel = 0.0;
    }
    // Hooke is the Hertz law with the factor 1: multiplying by 1.0 is exact, so the shared
    // tangential part gives LAMMPS' `fs = -(kt s + meff gamma_t v_tr)` bit for bit.
    history_contact(p, g, 1.0, ccel, shear, update, dt)
}
