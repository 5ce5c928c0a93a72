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
    ///
    /// # Panics
    /// If that evaluation did not keep the pairs' forces (see
    /// [`Simulation::set_keep_pair_forces`]).
    pub fn contacts(&self) -> Vec<Contact> {
        assert!(
            self.pair_forces_kept(),
            "contacts(): the last force evaluation did not keep the pairs' forces \
             (call keep_pair_forces_once() before the step)"
        );
        let p = &self.particles;
        let nl = &self.neighbor;
        let mut out = Vec::new();
        if nl.pair_start.len() < p.n_local + 1 {
            return out;
        }
        for i in 0..p.n_local {
            for q in nl.pair_start[i] as usize..nl.pair_start[i + 1] as usize {
                let j = nl.partner_image[q] as usize;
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
                // the force of the last evaluation; after a restore (before any) the force
                // recomputed without touching the history, from the velocities at the end
                // of the step instead of the half-step ones the evaluation used
                let k = i * p.n_walls + w;
                let f = if self.wall_force_fresh && k < self.wall_force.len() {
                    self.wall_force[k]
                } else {
                    let mut h = p.wall_history[k];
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
                    f
                };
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

/// One particle of the whole simulation, gathered from every process.
#[derive(Clone, Debug, PartialEq)]
pub struct ParticleRecord {
    /// The particle.
    pub p: crate::particles::ParticleInit,
    /// Its force in the last evaluation.
    pub force: Vec3,
    /// Its torque in the last evaluation.
    pub torque: Vec3,
}

/// The whole simulation in id order, the same on every process: what outputs read.
#[derive(Clone, Debug)]
pub struct GlobalView {
    /// Step.
    pub step: u64,
    /// Time.
    pub time: f64,
    /// Particles in id order.
    pub particles: Vec<ParticleRecord>,
    /// Contacts (each once), when asked for.
    pub contacts: Vec<Contact>,
}

impl GlobalView {
    /// [`Simulation::checksum`] of the whole simulation.
    pub fn checksum(&self) -> u64 {
        let mut h = crate::simulation::Fnv1a::new();
        for r in &self.particles {
            h.write(&r.p.id.to_le_bytes());
            for v in [r.p.x, r.p.v, r.p.omega] {
                for c in v {
                    h.write(&c.to_le_bytes());
                }
            }
        }
        h.finish()
    }

    /// Translational and rotational kinetic energy of the mobile particles, in id order.
    pub fn kinetic_energy(&self) -> (f64, f64) {
        let (mut kt, mut kr) = (0.0, 0.0);
        for r in &self.particles {
            let q = &r.p;
            if q.frozen {
                continue;
            }
            let (v, w) = (q.v, q.omega);
            kt += q.mass * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            kr += (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * q.radius * q.radius * q.mass;
        }
        (0.5 * kt, 0.5 * 0.4 * kr)
    }
}

impl Simulation {
    /// The whole simulation, gathered from every process (every process must call it).
    pub fn global_view(&self, with_contacts: bool) -> GlobalView {
        use crate::comm::{Reader, Writer};
        let p = &self.particles;
        let mut w = Writer::default();
        for s in 0..p.n_local {
            crate::decomp::put_particle(&mut w, &p.get(s));
            w.vec3(p.force[s]);
            w.vec3(p.torque[s]);
        }
        let mut cw = Writer::default();
        if with_contacts {
            for c in self.contacts() {
                cw.u64(c.a);
                cw.u64(c.b.unwrap_or(u64::MAX));
                cw.u64(c.wall as u64);
                cw.vec3(c.force);
                cw.vec3(c.branch);
            }
        }
        let (parts, conts) = match &self.decomp {
            Some(d) => (d.comm.all_gather(&w.0), d.comm.all_gather(&cw.0)),
            None => (vec![w.0], vec![cw.0]),
        };
        let mut particles = Vec::with_capacity(p.n_local);
        for b in &parts {
            let mut r = Reader::new(b);
            while !r.done() {
                let q = crate::decomp::get_particle(&mut r);
                particles.push(ParticleRecord {
                    p: q,
                    force: r.vec3(),
                    torque: r.vec3(),
                });
            }
        }
        particles.sort_unstable_by_key(|r| r.p.id);
        let mut contacts = Vec::new();
        for b in &conts {
            let mut r = Reader::new(b);
            while !r.done() {
                let (a, b, wall) = (r.u64(), r.u64(), r.u64() as usize);
                contacts.push(Contact {
                    a,
                    b: (b != u64::MAX).then_some(b),
                    wall,
                    force: r.vec3(),
                    branch: r.vec3(),
                });
            }
        }
        contacts.sort_by_key(|c| (c.a, c.b.unwrap_or(u64::MAX), c.wall));
        GlobalView {
            step: self.step,
            time: self.time(),
            particles,
            contacts,
        }
    }
}

impl Simulation {
    /// Centres and radii of all particles (on every process) with centres inside
    /// `[lo, hi]`, in id order; every process must call it.
    pub fn gather_near(&self, lo: Vec3, hi: Vec3) -> Vec<(Vec3, f64)> {
        use crate::comm::{Reader, Writer};
        let p = &self.particles;
        let inside = |x: Vec3| (0..3).all(|a| x[a] >= lo[a] && x[a] <= hi[a]);
        let mut mine: Vec<(u64, Vec3, f64)> = (0..p.n_local)
            .filter(|&s| inside(p.x[s]))
            .map(|s| (p.id[s], p.x[s], p.radius[s]))
            .collect();
        if let Some(d) = &self.decomp {
            let mut w = Writer::default();
            for (id, x, r) in &mine {
                w.u64(*id);
                w.vec3(*x);
                w.f64(*r);
            }
            mine.clear();
            for b in d.comm.all_gather(&w.0) {
                let mut r = Reader::new(&b);
                while !r.done() {
                    mine.push((r.u64(), r.vec3(), r.f64()));
                }
            }
        }
        mine.sort_unstable_by_key(|e| e.0);
        mine.into_iter().map(|(_, x, r)| (x, r)).collect()
    }

    /// The processes of this simulation (a single one unless decomposed).
    pub fn comm(&self) -> crate::comm::CommRef {
        match &self.decomp {
            Some(d) => d.comm.clone(),
            None => crate::comm::serial(),
        }
    }
}
