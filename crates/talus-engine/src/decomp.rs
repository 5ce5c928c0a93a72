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

use crate::comm::{CommRef, Reader, Received, Writer};
use crate::neighbor::NeighborList;
use crate::particles::{ParticleInit, Particles, NONE};
use crate::vec3::Vec3;

/// How the slabs' cuts are balanced (every [`Decomposition::balance_every`] builds).
/// Either way the cuts change no bit of a run, only which process computes what.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Balance {
    /// Equal particle counts (the same cuts on every run of a case).
    #[default]
    Count,
    /// Equal pair-kernel time, as measured since the last build (LAMMPS `fix balance ...
    /// weight time`): faster where the work per particle varies along the cut axis (a
    /// heap's pour, flowing layer and deposit), but the cuts then depend on the timings,
    /// and slabs that change size make their buffers grow (allocations at builds).
    Time,
}

/// Room the migration's kept lists start with, in leaving particles.
const LEAVING_ROOM: usize = 256;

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
    /// Kept between builds, so that a build's exchanges allocate nothing once they have
    /// room: the messages to each process, what arrived, the locals leaving, their ids
    /// (sorted), the histories they take along (`(leaving id, order found, owner id,
    /// partner id, history)`), the locals that stay, and the balance's histogram.
    out: Vec<Vec<u8>>,
    pub(crate) received: Received,
    leaving: Vec<usize>,
    leaving_ids: Vec<u64>,
    moving: Vec<(u64, u32, u64, u64, Vec3)>,
    stays: Vec<bool>,
    hist: Vec<u64>,
    /// The message a build gathers from every process (its outflow), kept likewise.
    pub(crate) gather_out: Writer,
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
            out: Vec::new(),
            received: Received::default(),
            leaving: Vec::new(),
            leaving_ids: Vec::new(),
            moving: Vec::new(),
            stays: Vec::new(),
            hist: Vec::new(),
            gather_out: Writer::default(),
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

    /// Cuts at equal sums of a histogram of coordinates (particle counts, or weights;
    /// already summed over processes); no slab thinner than `min_width`.
    pub fn cuts_from_histogram(&self, hist: &[u64], min_width: f64) -> Vec<f64> {
        let mut cuts = Vec::new();
        self.fill_cuts(hist, min_width, &mut cuts);
        cuts
    }

    /// [`Decomposition::cuts_from_histogram`] into `cuts`.
    fn fill_cuts(&self, hist: &[u64], min_width: f64, cuts: &mut Vec<f64>) {
        let n = self.comm.size();
        let (lo, hi) = self.extent;
        let bins = hist.len();
        let w = (hi - lo) / bins as f64;
        let total: u64 = hist.iter().sum();
        cuts.clear();
        cuts.resize(n + 1, f64::NEG_INFINITY);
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
    }

    /// Histogram (`bins` bins over the box extent) of the coordinates of `xs`.
    pub fn histogram(&self, xs: impl Iterator<Item = f64>, bins: usize) -> Vec<u64> {
        let mut h = Vec::new();
        self.fill_histogram(xs.map(|c| (c, 1)), bins, &mut h);
        h
    }

    /// [`Decomposition::histogram`] of `(coordinate, weight)` into `h`.
    fn fill_histogram(&self, xs: impl Iterator<Item = (f64, u64)>, bins: usize, h: &mut Vec<u64>) {
        let (lo, hi) = self.extent;
        h.clear();
        h.resize(bins, 0);
        for (c, w) in xs {
            let b = (((c - lo) / (hi - lo)) * bins as f64).floor();
            h[(b.max(0.0) as usize).min(bins - 1)] += w;
        }
    }

    /// Re-balances the cuts over the locals of every process, at equal counts.
    pub fn balance(&mut self, p: &Particles, min_width: f64) {
        self.balance_weighted(p, |_| 1, min_width);
    }

    /// Re-balances the cuts over the locals of every process, at equal sums of
    /// `weight(slot)` (integers, so that every process computes the same cuts). The cuts
    /// change no bit of a run, only which process computes what.
    pub fn balance_weighted(
        &mut self,
        p: &Particles,
        weight: impl Fn(usize) -> u64,
        min_width: f64,
    ) {
        let bins = 4096;
        let (mut h, mut cuts) = (
            std::mem::take(&mut self.hist),
            std::mem::take(&mut self.cuts),
        );
        let axis = self.axis;
        self.fill_histogram(
            (0..p.n_local).map(|s| (p.x[s][axis], weight(s))),
            bins,
            &mut h,
        );
        self.comm.sum_u64s(&mut h);
        self.fill_cuts(&h, min_width, &mut cuts);
        (self.hist, self.cuts) = (h, cuts);
    }

    /// The kept message buffers, one empty buffer a process.
    fn clear_out(&mut self) {
        let n = self.comm.size();
        self.out.resize_with(n, Vec::new);
        for b in &mut self.out {
            b.clear();
        }
    }

    /// Sends every local outside this slab to its owner, with its state and all pair
    /// histories it takes part in; receives the particles that arrive. Histories of the
    /// arrivals (and the rows of the particles that left) are handed to `nl` for the next
    /// build. Ghosts must have been cleared.
    pub fn migrate(&mut self, p: &mut Particles, nl: &mut NeighborList) {
        let t0 = std::time::Instant::now();
        let me = self.rank();
        let nw = p.n_walls;
        let axis = self.axis;
        // (room for the particles that arrive, as many as an eighth of the locals)
        p.reserve_locals(p.n_local / 8 + 64);
        let mut leaving = std::mem::take(&mut self.leaving);
        leaving.clear();
        // (the kept lists start with room for a few hundred leaving particles and their
        // histories, so that a build with more leaving than any before rarely allocates)
        leaving.reserve(LEAVING_ROOM);
        leaving.extend((0..p.n_local).filter(|&s| !self.mine(p.x[s][axis])));
        let any_leaving = self.comm.any(!leaving.is_empty());
        if !any_leaving {
            self.leaving = leaving;
            self.comm_seconds += t0.elapsed().as_secs_f64();
            return;
        }
        self.clear_out();
        // every (nonzero) history a leaving particle takes part in, in the order found
        let ids = &mut self.leaving_ids;
        ids.clear();
        ids.reserve(LEAVING_ROOM);
        ids.extend(leaving.iter().map(|&s| p.id[s]));
        ids.sort_unstable();
        let moving = &mut self.moving;
        moving.clear();
        moving.reserve(16 * LEAVING_ROOM);
        let old_owner_id = std::mem::take(&mut nl.old_owner_id);
        for (row, &o) in old_owner_id.iter().enumerate() {
            for (q, h) in nl.old_row(row) {
                if h == [0.0; 3] {
                    continue;
                }
                if ids.binary_search(&o).is_ok() {
                    moving.push((o, moving.len() as u32, o, q, h));
                }
                if ids.binary_search(&q).is_ok() {
                    moving.push((q, moving.len() as u32, o, q, h));
                }
            }
        }
        nl.old_owner_id = old_owner_id;
        // the leaving particle may stay here as a ghost that owns pairs: its rows' histories
        for &(_, _, o, q, h) in moving.iter().filter(|e| e.0 == e.2) {
            nl.hand_over(o, q, h);
        }
        // (grouped by leaving particle, each group in the order found)
        moving.sort_unstable_by_key(|e| (e.0, e.1));
        for &s in &leaving {
            let dest = self.owner_of(p.x[s][axis]);
            let mut w = Writer(std::mem::take(&mut self.out[dest]));
            put_particle(&mut w, &p.get(s));
            w.vec3(p.force[s]);
            w.vec3(p.torque[s]);
            w.vec3(p.x_at_build[s]);
            for k in 0..nw {
                w.vec3(p.wall_history[s * nw + k]);
            }
            let id = p.id[s];
            let first = self.moving.partition_point(|e| e.0 < id);
            let es = &self.moving[first..];
            let count = es.iter().take_while(|e| e.0 == id).count();
            w.u32(count as u32);
            for &(_, _, o, q, h) in &es[..count] {
                w.u64(o);
                w.u64(q);
                w.vec3(h);
            }
            self.out[dest] = w.0;
        }
        self.stays.clear();
        self.stays.resize(p.n_local, true);
        for &s in &leaving {
            self.stays[s] = false;
        }
        let stays = &self.stays;
        p.retain(|s| stays[s]);
        self.leaving = leaving;
        self.comm.all_to_all_into(&self.out, &mut self.received);
        let received = &self.received;
        for src in 0..received.ranks() {
            if src == me {
                continue;
            }
            let mut r = Reader::new(received.from(src));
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
                    nl.hand_over(o, q2, h);
                }
            }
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
        self.clear_out();
        // (the plan's lists kept: a slab's neighbours are the same at every build)
        let mut k = 0;
        let peers = [
            (me > 0).then(|| (me - 1, self.cuts[me] + halo, true)),
            (me + 1 < n).then(|| (me + 1, self.cuts[me + 1] - halo, false)),
        ];
        for (peer, bound, below) in peers.into_iter().flatten() {
            if self.send.len() == k {
                self.send.push((peer, Vec::new()));
            }
            let (to, slots) = &mut self.send[k];
            *to = peer;
            slots.clear();
            slots.extend((0..p.n_local as u32).filter(|&s| {
                let c = p.x[s as usize][a];
                if below {
                    c < bound
                } else {
                    c >= bound
                }
            }));
            let mut w = Writer(std::mem::take(&mut self.out[peer]));
            for &s in slots.iter() {
                put_particle(&mut w, &p.get(s as usize));
            }
            self.out[peer] = w.0;
            k += 1;
        }
        self.send.truncate(k);
        self.comm.all_to_all_into(&self.out, &mut self.received);
        self.recv.clear();
        for src in 0..self.received.ranks() {
            if src == me || (src + 1 != me && src != me + 1) {
                continue;
            }
            let first = p.n_slots();
            let mut r = Reader::new(self.received.from(src));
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
