//! Flat walls (LAMMPS `fix wall/gran` with `xplane`/`yplane`/`zplane`, PHYSICS.md section 3).
//!
//! A wall is a plane normal to one axis at `position`; particles live on one side of it.
//! It acts like a sphere of infinite radius and mass: `m_eff = m_i`, the Hertz factor is
//! `sqrt((R_i - r) R_i)` and the rotational term is `R_i w_i / r`. Each wall keeps its own
//! shear history per particle. A smooth wall is a frictional one with `mu = 0`.

use crate::contact::{ContactGeometry, ContactParams};
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// Which side of the plane the particles are on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallSide {
    /// Particles have coordinate >= position (a floor, a left wall).
    Above,
    /// Particles have coordinate <= position (a ceiling, a right wall).
    Below,
}

/// A flat wall.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Axis of the plane normal: 0 = x, 1 = y, 2 = z.
    pub axis: usize,
    /// Plane coordinate along `axis` (length).
    pub position: f64,
    /// Side the particles are on.
    pub side: WallSide,
    /// Contact law of this wall (use `mu = 0` for a smooth wall).
    pub params: ContactParams,
}

impl Wall {
    /// Signed distance vector from the closest wall point to a particle at `x`, as LAMMPS
    /// computes it (`x - lo` for a lower wall, `-(hi - x)` for an upper one).
    #[inline(always)]
    pub fn separation(&self, x: Vec3) -> Vec3 {
        let mut d = [0.0; 3];
        d[self.axis] = self.distance(x);
        d
    }

    /// The component of [`Wall::separation`] along the wall's axis (the other two are
    /// zero).
    #[inline(always)]
    pub fn distance(&self, x: Vec3) -> f64 {
        match self.side {
            WallSide::Above => x[self.axis] - self.position,
            WallSide::Below => -(self.position - x[self.axis]),
        }
    }

    /// Adds this wall's force and torque on one particle to `force`, `torque`. The shear
    /// history is zeroed when the particle does not touch the wall. Returns the overlap
    /// and the wall's force when it touches (a touch may have a zero overlap), `None` when
    /// it does not.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn apply(
        &self,
        x: Vec3,
        v: Vec3,
        omega: Vec3,
        radius: f64,
        mass: f64,
        history: &mut Vec3,
        force: &mut Vec3,
        torque: &mut Vec3,
        update: bool,
        dt: f64,
    ) -> Option<(f64, Vec3)> {
        // |separation|^2 is d^2 + (+0) + (+0) in some order, and adding +0 to d^2 (which
        // is >= +0 or NaN) changes no bit: it is d^2 itself, without building the vector
        let d = self.distance(x);
        let rsq = d * d;
        // LAMMPS fix_wall_gran.cpp: no contact when rsq > radius^2
        if rsq > radius * radius {
            // the history is zeroed; most particles are far from most walls, whose
            // history is then zero already and is not written again
            if history.iter().any(|c| c.to_bits() != 0) {
                *history = [0.0; 3];
            }
            return None;
        }
        let dx = self.separation(x);
        let g = ContactGeometry::wall(dx, rsq, radius, v, omega, mass);
        let polyhertz = (g.overlap * radius).sqrt();
        let (f, tor) = self.params.force(&g, polyhertz, history, update, dt);
        force[0] += f[0];
        force[1] += f[1];
        force[2] += f[2];
        torque[0] -= radius * tor[0];
        torque[1] -= radius * tor[1];
        torque[2] -= radius * tor[2];
        Some((g.overlap, f))
    }
}
