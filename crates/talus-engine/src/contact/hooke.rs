//! LAMMPS `pair_style gran/hooke` (linear spring-dashpot without history: the tangential
//! force is the damping force `meff gamma_t |v_tr|`, capped at `mu |F_n|`;
//! LAMMPS `pair_gran_hooke.cpp`).

use super::{ContactGeometry, ContactParams};
use crate::vec3::Vec3;

/// Force on `i` and torque vector of a history-free Hooke contact.
#[inline(always)]
pub(super) fn force(p: &ContactParams, g: &ContactGeometry) -> (Vec3, Vec3) {
    let dx = g.dx;
    let vtr = g.vtr;
    let damp = g.meff * p.gamma_n * g.vnnr * g.rsqinv;
    let mut ccel = p.kn * g.overlap * g.rinv - damp;
    if p.limit_damping && ccel < 0.0 {
        ccel = 0.0;
    }
    let vrel = (vtr[0] * vtr[0] + vtr[1] * vtr[1] + vtr[2] * vtr[2]).sqrt();
    // force normalisation: ft = min(fn, fs) / |v_tr|
    let fn_ = p.mu * (ccel * g.r).abs();
    let fs = g.meff * p.gamma_t * vrel;
    let ft = if vrel != 0.0 { fn_.min(fs) / vrel } else { 0.0 };
    let fsv = [-ft * vtr[0], -ft * vtr[1], -ft * vtr[2]];
    let f = [
        dx[0] * ccel + fsv[0],
        dx[1] * ccel + fsv[1],
        dx[2] * ccel + fsv[2],
    ];
    let tor = [
        g.rinv * (dx[1] * fsv[2] - dx[2] * fsv[1]),
        g.rinv * (dx[2] * fsv[0] - dx[0] * fsv[2]),
        g.rinv * (dx[0] * fsv[1] - dx[1] * fsv[0]),
    ];
    (f, tor)
}
