//! Spatial domain decomposition: slabs along one non-periodic axis, one per process.
//!
//! * **Cuts** are placed so that every slab holds about the same number of particles,
//!   from a histogram summed over all processes (integers, so every process computes the
//!   same cuts), and moved every `balance_every` neighbour builds as the heap grows.
//! * **Migration** (at neighbour builds): a local whose centre left the slab goes to the
//!   process that owns its position, with its forces, position at the last build, wall
//!   histories and *every* pair history it takes part in.
//! * **Ghosts**: at builds, each process sends the neighbouring slabs its locals within
//!   one interaction range of the shared cut; at every step it sends their positions,
//!   velocities and spins again. Periodic images are made afterwards, of locals and ghosts.
//! * A pair whose particles live on two processes is computed on both, from identical
//!   data and with the lower id as owner, so both copies of its history stay identical and
//!   every particle's force is summed in the same order as on one process.

use crate::comm::{CommRef, Reader, Writer};
use crate::neighbor::NeighborList;
use crate::particles::{ParticleInit, Particles, NONE};
use crate::vec3::Vec3;
use std::collections::{HashMap, HashSet};

/// One process's share of space and its ghost plan.
pub struct Decomposition {
    /// The processes.
    pub comm: CommRef,
    /// Axis cut into slabs.
    pub axis: usize,
    /// `cuts[r]..cuts[r + 1]` is process `r`'s slab (`-inf` and `+inf` at the ends).
    pub cuts: Vec<f64>,
    /// Re-balance every this many neighbour builds.
    pub balance_every: u64,
    /// Box extent along the axis (for the histogram).
    pub extent: (f64, f64),
    send: Vec<(usize, Vec<u32>)>,
    recv: Vec<(usize, usize, usize)>,
    send_buf: Vec<Vec<f64>>,
    recv_buf: Vec<Vec<f64>>,
    /// Seconds spent communicating.
    pub comm_seconds: f64,
}

impl std::fmt::Debug for Decomposition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Decomposition(rank {} of {}, axis {}, cuts {:?})",
            self.comm.rank(),
            self.comm.size(),
            self.axis,
            self.cuts
        )
    }
}

/// Writes a particle record.
pub(crate) fn put_particle(w: &mut Writer, q: &ParticleInit) {
    w.u64(q.id);
    w.u32(q.kind);
    w.f64(q.radius);
    w.f64(q.mass);
    w.vec3(q.x);
    w.vec3(q.v);
    w.vec3(q.omega);
    w.bool(q.frozen);
}

/// Reads a particle record.
pub(crate) fn get_particle(r: &mut Reader) -> ParticleInit {
    ParticleInit {
        id: r.u64(),
        kind: r.u32(),
        radius: r.f64(),
        mass: r.f64(),
        x: r.vec3(),
        v: r.vec3(),
        omega: r.vec3(),
        frozen: r.bool(),
    }
}

impl Decomposition {
    /// A decomposition over `comm` along `axis` of a box spanning `extent` on that axis.
    pub fn new(comm: CommRef, axis: usize, extent: (f64, f64)) -> Self {
        let n = comm.size();
        let mut cuts = vec![f64::NEG_INFINITY; n + 1];
        cuts[n] = f64::INFINITY;
        let (lo, hi) = extent;
        for (r, c) in cuts.iter_mut().enumerate().take(n).skip(1) {
            *c = lo + (hi - lo) * r as f64 / n as f64;
        }
        Decomposition {
            comm,
            axis,
            cuts,
            balance_every: 10,
            extent,
            send: Vec::new(),
            recv: Vec::new(),
            send_buf: Vec::new(),
            recv_buf: Vec::new(),
            comm_seconds: 0.0,
        }
    }

    /// This process.
    pub fn rank(&self) -> usize {
        self.comm.rank()
    }

    /// The process owning coordinate `c` along the axis.
    pub fn owner_of(&self, c: f64) -> usize {
        // cuts[0] = -inf, so the partition point is at least 1
        (self.cuts.partition_point(|&k| k <= c) - 1).min(self.comm.size() - 1)
    }

    /// `true` when coordinate `c` is in this process's slab.
    pub fn mine(&self, c: f64) -> bool {
        self.owner_of(c) == self.rank()
    }

    /// Cuts at equal particle counts from a histogram of coordinates (already summed over
    /// processes); no slab thinner than `min_width`.
    pub fn cuts_from_histogram(&self, hist: &[u64], min_width: f64) -> Vec<f64> {
        let n = self.comm.size();
        let (lo, hi) = self.extent;
        let bins = hist.len();
        let w = (hi - lo) / bins as f64;
        let total: u64 = hist.iter().sum();
        let mut cuts = vec![f64::NEG_INFINITY; n + 1];
        cuts[n] = f64::INFINITY;
        let mut acc = 0u64;
        let mut b = 0usize;
        for (r, cut) in cuts.iter_mut().enumerate().take(n).skip(1) {
            let target = (total as u128 * r as u128 / n as u128) as u64;
            while b < bins && acc + hist[b] <= target {
                acc += hist[b];
                b += 1;
            }
            *cut = lo + w * b as f64;
        }
        // keep every slab at least min_width wide (from the left, then from the right)
        for r in 1..n {
            let prev = if r == 1 { lo } else { cuts[r - 1] };
            if cuts[r] < prev + min_width {
                cuts[r] = prev + min_width;
            }
        }
        for r in (1..n).rev() {
            let next = if r == n - 1 { hi } else { cuts[r + 1] };
            if cuts[r] > next - min_width {
                cuts[r] = next - min_width;
            }
        }
        cuts
    }

    /// Histogram (`bins` bins over the box extent) of the coordinates of `xs`.
    pub fn histogram(&self, xs: impl Iterator<Item = f64>, bins: usize) -> Vec<u64> {
        let (lo, hi) = self.extent;
        let mut h = vec![0u64; bins];
        for c in xs {
            let b = (((c - lo) / (hi - lo)) * bins as f64).floor();
            h[(b.max(0.0) as usize).min(bins - 1)] += 1;
        }
        h
    }

    /// Re-balances the cuts over the locals of every process.
    pub fn balance(&mut self, p: &Particles, min_width: f64) {
        let bins = 4096;
        let mut h = self.histogram((0..p.n_local).map(|s| p.x[s][self.axis]), bins);
        self.comm.sum_u64s(&mut h);
        self.cuts = self.cuts_from_histogram(&h, min_width);
    }

    /// Sends every local outside this slab to its owner, with its state and all pair
    /// histories it takes part in; receives the particles that arrive. Histories of the
    /// arrivals (and the rows of the particles that left) are handed to `nl` for the next
    /// build. Ghosts must have been cleared.
    pub fn migrate(&mut self, p: &mut Particles, nl: &mut NeighborList) {
        let t0 = std::time::Instant::now();
        let n = self.comm.size();
        let me = self.rank();
        let nw = p.n_walls;
        let leaving: Vec<usize> = (0..p.n_local)
            .filter(|&s| !self.mine(p.x[s][self.axis]))
            .collect();
        let mut out: Vec<Writer> = (0..n).map(|_| Writer::default()).collect();
        let any_leaving = self.comm.any(!leaving.is_empty());
        if !any_leaving {
            self.comm_seconds += t0.elapsed().as_secs_f64();
            return;
        }
        // every (nonzero) history a leaving particle takes part in
        let ids: HashSet<u64> = leaving.iter().map(|&s| p.id[s]).collect();
        let mut entries: HashMap<u64, Vec<(u64, u64, Vec3)>> = HashMap::new();
        let old_owner_id = std::mem::take(&mut nl.old_owner_id);
        let mut stay: Vec<(u64, u64, Vec3)> = Vec::new();
        for (row, o) in old_owner_id.iter().enumerate() {
            for (q, h) in nl.old_row(row) {
                if h == [0.0; 3] {
                    continue;
                }
                if ids.contains(o) {
                    entries.entry(*o).or_default().push((*o, q, h));
                    // the leaving particle may stay here as a ghost that owns pairs
                    stay.push((*o, q, h));
                }
                if ids.contains(&q) {
                    entries.entry(q).or_default().push((*o, q, h));
                }
            }
        }
        for (o, q, h) in stay {
            nl.extra_history.entry(o).or_default().push((q, h));
        }
        nl.old_owner_id = old_owner_id;
        for &s in &leaving {
            let dest = self.owner_of(p.x[s][self.axis]);
            let w = &mut out[dest];
            put_particle(w, &p.get(s));
            w.vec3(p.force[s]);
            w.vec3(p.torque[s]);
            w.vec3(p.x_at_build[s]);
            for k in 0..nw {
                w.vec3(p.wall_history[s * nw + k]);
            }
            let es = entries.remove(&p.id[s]).unwrap_or_default();
            w.u32(es.len() as u32);
            for (o, q, h) in es {
                w.u64(o);
                w.u64(q);
                w.vec3(h);
            }
        }
        let gone: HashSet<usize> = leaving.iter().copied().collect();
        p.retain(|s| !gone.contains(&s));
        let bytes: Vec<Vec<u8>> = out.into_iter().map(|w| w.0).collect();
        let incoming = self.comm.all_to_all(&bytes);
        for (src, msg) in incoming.iter().enumerate() {
            if src == me {
                continue;
            }
            let mut r = Reader::new(msg);
            while !r.done() {
                let q = get_particle(&mut r);
                let slot = p.push(&q);
                p.force[slot] = r.vec3();
                p.torque[slot] = r.vec3();
                p.x_at_build[slot] = r.vec3();
                for k in 0..nw {
                    p.wall_history[slot * nw + k] = r.vec3();
                }
                for _ in 0..r.u32() {
                    let (o, q2, h) = (r.u64(), r.u64(), r.vec3());
                    nl.extra_history.entry(o).or_default().push((q2, h));
                }
            }
        }
        for v in nl.extra_history.values_mut() {
            v.sort_by_key(|e| e.0);
            v.dedup_by_key(|e| e.0);
        }
        self.comm_seconds += t0.elapsed().as_secs_f64();
    }

    /// Sends the neighbouring slabs the locals within `halo` of the shared cuts and adds
    /// what they send as ghosts; records the plan for [`Decomposition::update_ghosts`].
    pub fn exchange_ghosts(&mut self, p: &mut Particles, halo: f64) {
        let t0 = std::time::Instant::now();
        let n = self.comm.size();
        let me = self.rank();
        let a = self.axis;
        self.send.clear();
        let mut out: Vec<Writer> = (0..n).map(|_| Writer::default()).collect();
        if me > 0 {
            let cut = self.cuts[me];
            let slots: Vec<u32> = (0..p.n_local as u32)
                .filter(|&s| p.x[s as usize][a] < cut + halo)
                .collect();
            for &s in &slots {
                put_particle(&mut out[me - 1], &p.get(s as usize));
            }
            self.send.push((me - 1, slots));
        }
        if me + 1 < n {
            let cut = self.cuts[me + 1];
            let slots: Vec<u32> = (0..p.n_local as u32)
                .filter(|&s| p.x[s as usize][a] >= cut - halo)
                .collect();
            for &s in &slots {
                put_particle(&mut out[me + 1], &p.get(s as usize));
            }
            self.send.push((me + 1, slots));
        }
        let bytes: Vec<Vec<u8>> = out.into_iter().map(|w| w.0).collect();
        let incoming = self.comm.all_to_all(&bytes);
        self.recv.clear();
        for (src, msg) in incoming.iter().enumerate() {
            if src == me || (src + 1 != me && src != me + 1) {
                continue;
            }
            let first = p.n_slots();
            let mut r = Reader::new(msg);
            while !r.done() {
                p.push_remote_ghost(&get_particle(&mut r));
            }
            self.recv.push((src, first, p.n_slots() - first));
        }
        self.send_buf.resize_with(self.send.len(), Vec::new);
        self.recv_buf.resize_with(self.recv.len(), Vec::new);
        self.comm_seconds += t0.elapsed().as_secs_f64();
    }

    /// Sends positions, velocities and spins of the ghost plan's particles and writes what
    /// arrives into the remote ghosts (every step without a build).
    pub fn update_ghosts(&mut self, p: &mut Particles) {
        let t0 = std::time::Instant::now();
        for (k, (_, slots)) in self.send.iter().enumerate() {
            let b = &mut self.send_buf[k];
            b.clear();
            for &s in slots {
                let s = s as usize;
                b.extend_from_slice(&p.x[s]);
                b.extend_from_slice(&p.v[s]);
                b.extend_from_slice(&p.omega[s]);
            }
        }
        for (k, &(_, _, count)) in self.recv.iter().enumerate() {
            self.recv_buf[k].resize(9 * count, 0.0);
        }
        // (the peers' buffers listed on the stack: a slab has two neighbours at most, and
        // a step's exchange allocates nothing)
        assert!(
            self.send.len() <= 2 && self.recv.len() <= 2,
            "a slab's neighbours"
        );
        let mut sends: [(usize, &[f64]); 2] = [(0, &[]); 2];
        for (e, ((peer, _), b)) in sends.iter_mut().zip(self.send.iter().zip(&self.send_buf)) {
            *e = (*peer, b.as_slice());
        }
        let mut recvs: [(usize, &mut [f64]); 2] = [(0, &mut []), (0, &mut [])];
        for (e, ((peer, _, _), b)) in recvs
            .iter_mut()
            .zip(self.recv.iter().zip(self.recv_buf.iter_mut()))
        {
            *e = (*peer, b.as_mut_slice());
        }
        let (ns, nr) = (self.send.len(), self.recv.len());
        self.comm.exchange_f64(&sends[..ns], &mut recvs[..nr]);
        for (k, &(_, first, count)) in self.recv.iter().enumerate() {
            let b = &self.recv_buf[k];
            for g in 0..count {
                let s = first + g;
                let o = 9 * g;
                p.x[s] = [b[o], b[o + 1], b[o + 2]];
                p.v[s] = [b[o + 3], b[o + 4], b[o + 5]];
                p.omega[s] = [b[o + 6], b[o + 7], b[o + 8]];
            }
        }
        debug_assert!(self
            .recv
            .iter()
            .all(|&(_, first, count)| (first..first + count).all(|s| p.copy_from[s] == NONE)));
        self.comm_seconds += t0.elapsed().as_secs_f64();
    }
}
