//! Read-only views of a simulation for outputs and analysis samples, and edits between
//! steps that change per-pair constants.

use crate::simulation::Simulation;
use crate::vec3::Vec3;

/// One contact: particles `a` (the lower id) and `b`, or a wall (`b = None`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Id of particle `a`.
    pub a: u64,
    /// Id of particle `b`, or `None` for wall `wall`.
    pub b: Option<u64>,
    /// Wall index when `b` is `None`.
    pub wall: usize,
    /// Force on `a` (`b` receives the opposite).
    pub force: Vec3,
    /// Branch vector: centre of `b` (or the wall's contact point) to centre of `a`.
    pub branch: Vec3,
}

impl Simulation {
    /// Every touching pair and wall contact of the last force evaluation, pairs by owner
    /// then partner id.
    pub fn contacts(&self) -> Vec<Contact> {
        let p = &self.particles;
        let nl = &self.neighbor;
        let mut out = Vec::new();
        if nl.pair_start.len() != p.n_local + 1 {
            return out;
        }
        for i in 0..p.n_local {
            for q in nl.pair_start[i] as usize..nl.pair_start[i + 1] as usize {
                let j = nl.partner[q] as usize;
                let d = crate::neighbor::separation(p, i, j);
                let rs = p.radius[i] + p.radius[j];
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= rs * rs {
                    continue;
                }
                let f = nl.lower_force[nl.partner_pos[q] as usize].force;
                out.push(Contact {
                    a: p.id[i],
                    b: Some(nl.partner_id[q]),
                    wall: 0,
                    force: f,
                    branch: d,
                });
            }
        }
        for i in 0..p.n_local {
            if p.frozen[i] {
                continue;
            }
            for (w, wall) in self.config.domain.walls.iter().enumerate() {
                let d = wall.separation(p.x[i]);
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > p.radius[i] * p.radius[i] {
                    continue;
                }
                // recompute the wall force without touching the history
                let mut h = p.wall_history[i * p.n_walls + w];
                let (mut f, mut t) = ([0.0; 3], [0.0; 3]);
                wall.apply(
                    p.x[i],
                    p.v[i],
                    p.omega[i],
                    p.radius[i],
                    p.mass[i],
                    &mut h,
                    &mut f,
                    &mut t,
                    false,
                    self.config.dt,
                );
                out.push(Contact {
                    a: p.id[i],
                    b: None,
                    wall: w,
                    force: f,
                    branch: d,
                });
            }
        }
        out
    }

    /// Makes the next step rebuild the neighbour lists (needed after changing the frozen
    /// flag, mass or radius of particles, which per-pair constants depend on).
    pub fn request_rebuild(&mut self) {
        self.rebuild_requested = true;
    }

    /// Freezes every mobile particle for which `pred(position)` holds: it stops, and
    /// never moves again. Returns how many were frozen.
    pub fn freeze_where(&mut self, mut pred: impl FnMut(Vec3) -> bool) -> usize {
        let p = &mut self.particles;
        let mut n = 0;
        for s in 0..p.n_local {
            if !p.frozen[s] && pred(p.x[s]) {
                p.frozen[s] = true;
                p.v[s] = [0.0; 3];
                p.omega[s] = [0.0; 3];
                n += 1;
            }
        }
        if n > 0 {
            self.request_rebuild();
        }
        n
    }
}
