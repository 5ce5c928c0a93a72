//! The simulation box: bounds, periodic axes, walls and open boundaries.

use crate::vec3::Vec3;
use crate::wall::Wall;
use serde::{Deserialize, Serialize};

/// An axis-aligned region whose particles are deleted at neighbour rebuilds (an open
/// end of the box: the outflow).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutflowRegion {
    /// Axis the region is bounded on.
    pub axis: usize,
    /// Particles with coordinate `> above` (when set) are deleted.
    pub above: Option<f64>,
    /// Particles with coordinate `< below` (when set) are deleted.
    pub below: Option<f64>,
}

impl OutflowRegion {
    /// `true` when a particle at `x` is to be removed.
    pub fn contains(&self, x: Vec3) -> bool {
        let c = x[self.axis];
        self.above.is_some_and(|a| c > a) || self.below.is_some_and(|b| c < b)
    }
}

/// The box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Domain {
    /// Lower corner (length).
    pub lo: Vec3,
    /// Upper corner (length).
    pub hi: Vec3,
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Flat walls, in the order their forces are added.
    pub walls: Vec<Wall>,
    /// Regions whose particles leave the simulation (checked at every neighbour rebuild).
    pub outflow: Vec<OutflowRegion>,
}

impl Domain {
    /// Box length along each axis.
    pub fn length(&self) -> Vec3 {
        [
            self.hi[0] - self.lo[0],
            self.hi[1] - self.lo[1],
            self.hi[2] - self.lo[2],
        ]
    }

    /// Wraps a coordinate into `[lo, hi)` on periodic axes, as LAMMPS `Domain::pbc` does.
    #[allow(clippy::needless_range_loop)] // one axis of four arrays at a time
    pub fn wrap(&self, x: &mut Vec3) {
        for a in 0..3 {
            if !self.periodic[a] {
                continue;
            }
            let l = self.hi[a] - self.lo[a];
            if x[a] < self.lo[a] {
                x[a] += l;
            }
            if x[a] >= self.hi[a] {
                x[a] -= l;
                x[a] = x[a].max(self.lo[a]);
            }
        }
    }
}
