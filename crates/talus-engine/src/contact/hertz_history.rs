//! LAMMPS `pair_style gran/hertz/history` (Hertz normal force, tangential spring with shear
//! history, both scaled by the Hertz factor; source: LAMMPS `pair_gran_hertz_history.cpp`,
//! Silbert et al., Phys. Rev. E 64, 051302 (2001)).

use super::{history_contact, ContactGeometry, ContactParams};
use crate::vec3::Vec3;

/// Force on `i` and torque vector of a Hertz contact with history.
#[inline(always)]
pub(super) fn force(
    p: &ContactParams,
    g: &ContactGeometry,
    polyhertz: f64,
    shear: &mut Vec3,
    update: bool,
    dt: f64,
) -> (Vec3, Vec3) {
    // normal force = Hertzian contact + normal velocity damping:
    // ccel = [kn (R_sum - r)/r - meff gamma_n (v_r.dx)/r^2] * sqrt(overlap R_i R_j / R_sum)
    let damp = g.meff * p.gamma_n * g.vnnr * g.rsqinv;
    let mut ccel = p.kn * g.overlap * g.rinv - damp;
    ccel *= polyhertz;
    if p.limit_damping && ccel < 0.0 {
        ccel = 0.0;
    }
    history_contact(p, g, polyhertz, ccel, shear, update, dt)
}
