//! Neighbour search: periodic ghosts, a cell grid, and Verlet lists with a skin.
//!
//! # Lists
//! * **Full rows**: for every local `i`, all slots `j` (locals and ghosts) with
//!   `r_ij < R_i + R_j + skin`, sorted by the partner's id.
//! * **Pairs** (the half list): each physical pair once, owned by its lower-id particle;
//!   the owner's row is the tail of its full row (the partners with higher ids). Pair
//!   state (shear history, the last force and torque vector) lives here.
//! * **Incidence**: aligned with the full rows, the pair index of every entry, with the
//!   top bit set when the local is the pair's partner (it then receives `-F`).
//!
//! Summing a local's force over its full row gives every particle the same summation order
//! (its partners in id order), whatever the thread count, the array order or, under domain
//! decomposition, the cut of space. That is what makes runs bit-reproducible.
//!
//! # Separation of a pair
//! Always computed from the lower-id particle `a` to the higher-id one `b` as
//! `(x_a - x_b) - (shift_b - shift_a)`, so every copy of a pair sees the same bits.
//!
//! # History across rebuilds
//! Each local remembers the row it owned in the previous build (`Particles::prev_row`,
//! carried through sorting, insertion and deletion); its new row is merged with the old
//! one by partner id.

use crate::particles::{Particles, NONE};
use crate::shared::SharedMut;
use crate::vec3::{Vec3, ZERO};
use rayon::prelude::*;

/// Bit marking an incidence entry whose local is the pair's partner.
pub const PARTNER_BIT: u32 = 1 << 31;
/// Particles per parallel chunk. Fixed, so that chunking never depends on thread count.
pub const CHUNK: usize = 512;

/// State of one pair in the half list.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairState {
    /// Shear displacement (history).
    pub history: Vec3,
    /// Force on the owner of the last evaluation (partner gets `-force`).
    pub force: Vec3,
    /// Torque vector `t`: owner gets `-R_owner t`, partner `-R_partner t`.
    pub torque: Vec3,
}

#[derive(Default, Debug)]
struct ChunkRows {
    entries: Vec<(u64, u32)>,
    counts: Vec<u32>,
}

/// The neighbour lists and pair states.
#[derive(Default, Debug)]
pub struct NeighborList {
    /// Skin distance (length).
    pub skin: f64,
    /// Cell edge used by the last build.
    pub cell_size: f64,
    grid_origin: Vec3,
    grid_dims: [usize; 3],
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    cell_slots: Vec<u32>,
    cell_fill: Vec<u32>,
    chunk_rows: Vec<ChunkRows>,
    /// Start of each local's full row (`n_local + 1` entries).
    pub full_start: Vec<u32>,
    /// Partner slot of each full-row entry.
    pub full_slot: Vec<u32>,
    /// Partner id of each full-row entry.
    pub full_id: Vec<u64>,
    /// Pair index of each full-row entry (see [`PARTNER_BIT`]).
    pub incidence: Vec<u32>,
    /// Start of each local's owned pairs (`n_local + 1` entries).
    pub pair_start: Vec<u32>,
    /// Owner slot of each pair.
    pub owner: Vec<u32>,
    /// Partner slot of each pair.
    pub partner: Vec<u32>,
    /// Partner id of each pair.
    pub partner_id: Vec<u64>,
    /// Pair states.
    pub pairs: Vec<PairState>,
    old_pair_start: Vec<u32>,
    old_partner_id: Vec<u64>,
    old_history: Vec<Vec3>,
    /// Number of builds so far.
    pub builds: u64,
}

/// Canonical squared separation of slots `i` and `j` (see the module doc).
#[inline(always)]
pub fn canonical_separation(p: &Particles, i: usize, j: usize) -> Vec3 {
    let (a, b) = if p.id[i] < p.id[j] { (i, j) } else { (j, i) };
    let (xa, xb, sa, sb) = (p.x[a], p.x[b], p.shift[a], p.shift[b]);
    [
        (xa[0] - xb[0]) - (sb[0] - sa[0]),
        (xa[1] - xb[1]) - (sb[1] - sa[1]),
        (xa[2] - xb[2]) - (sb[2] - sa[2]),
    ]
}

impl NeighborList {
    /// An empty list with the given skin.
    pub fn new(skin: f64) -> Self {
        NeighborList { skin, ..Default::default() }
    }

    /// Number of pairs in the half list.
    pub fn n_pairs(&self) -> usize {
        self.owner.len()
    }

    /// Keeps the current pairs as the "previous build" from which the next build takes
    /// its histories, and points every local at its own row.
    pub fn retire_rows(&mut self, particles: &mut Particles) {
        std::mem::swap(&mut self.old_pair_start, &mut self.pair_start);
        std::mem::swap(&mut self.old_partner_id, &mut self.partner_id);
        self.old_history.clear();
        self.old_history.extend(self.pairs.iter().map(|s| s.history));
        let rows = self.old_pair_start.len().saturating_sub(1);
        for (i, r) in particles.prev_row.iter_mut().enumerate() {
            *r = if i < rows { i as u32 } else { NONE };
        }
    }

    /// Installs histories given as rows of `(partner id, history)` per local (checkpoint
    /// restore), to be picked up by the next build.
    pub fn install_history_rows(&mut self, particles: &mut Particles, rows: &[Vec<(u64, Vec3)>]) {
        self.old_pair_start.clear();
        self.old_partner_id.clear();
        self.old_history.clear();
        self.old_pair_start.push(0);
        for row in rows {
            for &(id, h) in row {
                self.old_partner_id.push(id);
                self.old_history.push(h);
            }
            self.old_pair_start.push(self.old_partner_id.len() as u32);
        }
        for (i, r) in particles.prev_row.iter_mut().enumerate() {
            *r = if i < rows.len() { i as u32 } else { NONE };
        }
    }

    /// The nonzero histories of the current pairs, as rows per local (for checkpoints).
    pub fn history_rows(&self, n_local: usize) -> Vec<Vec<(u64, Vec3)>> {
        (0..n_local)
            .map(|i| {
                let (s, e) = (self.pair_start[i] as usize, self.pair_start[i + 1] as usize);
                (s..e)
                    .filter(|&k| self.pairs[k].history != ZERO)
                    .map(|k| (self.partner_id[k], self.pairs[k].history))
                    .collect()
            })
            .collect()
    }

    /// Bins every slot into a cell grid of edge >= `cutoff` over the slots' bounding box.
    fn bin(&mut self, p: &Particles, cutoff: f64) {
        let n = p.n_slots();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for s in 0..n {
            for a in 0..3 {
                let c = p.x[s][a] + p.shift[s][a];
                lo[a] = lo[a].min(c);
                hi[a] = hi[a].max(c);
            }
        }
        if n == 0 {
            lo = ZERO;
            hi = ZERO;
        }
        // a margin on the edge guards the "one cell apart" property against rounding
        let mut cell = cutoff * (1.0 + 1e-9) + 1e-300;
        let max_cells = 4 * n + 64;
        let dims = loop {
            let d = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / cell).floor() as usize + 1).max(1));
            if d[0] * d[1] * d[2] <= max_cells {
                break d;
            }
            cell *= 1.26;
        };
        self.cell_size = cell;
        self.grid_origin = lo;
        self.grid_dims = dims;
        let ncell = dims[0] * dims[1] * dims[2];
        self.cell_of.clear();
        self.cell_of.extend((0..n).map(|s| {
            let mut idx = [0usize; 3];
            for a in 0..3 {
                let c = ((p.x[s][a] + p.shift[s][a] - lo[a]) / cell).floor();
                idx[a] = (c.max(0.0) as usize).min(dims[a] - 1);
            }
            ((idx[2] * dims[1] + idx[1]) * dims[0] + idx[0]) as u32
        }));
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_slots.clear();
        self.cell_slots.resize(n, 0);
        // fill in slot order, so every cell lists its slots in increasing order
        self.cell_fill.clear();
        self.cell_fill.extend_from_slice(&self.cell_start[..ncell]);
        for s in 0..n {
            let c = self.cell_of[s] as usize;
            self.cell_slots[self.cell_fill[c] as usize] = s as u32;
            self.cell_fill[c] += 1;
        }
    }

    /// Spatial order of the locals (by cell of a grid of edge `cutoff`), for
    /// [`Particles::permute`]. Results do not depend on the order; speed does.
    pub fn spatial_order(&mut self, p: &Particles, cutoff: f64, order: &mut Vec<u32>) {
        assert_eq!(p.n_slots(), p.n_local, "sort before ghosts are built");
        self.bin(p, cutoff);
        order.clear();
        order.extend_from_slice(&self.cell_slots);
    }

    /// Builds the lists. Ghosts must be in place; locals carry `prev_row`.
    /// Pairs of two frozen particles are left out.
    pub fn build(&mut self, p: &Particles, r_max: f64) {
        let cutoff = 2.0 * r_max + self.skin;
        self.bin(p, cutoff);
        let n = p.n_local;
        let nchunks = n.div_ceil(CHUNK);
        if self.chunk_rows.len() < nchunks {
            self.chunk_rows.resize_with(nchunks, ChunkRows::default);
        }
        let skin = self.skin;
        let dims = self.grid_dims;
        let cell_start = &self.cell_start;
        let cell_slots = &self.cell_slots;
        let cell_of = &self.cell_of;
        // 1. full rows, one buffer per chunk
        self.chunk_rows[..nchunks].par_iter_mut().enumerate().for_each(|(c, buf)| {
            buf.entries.clear();
            buf.counts.clear();
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let start = buf.entries.len();
                let cell = cell_of[i] as usize;
                let cx = cell % dims[0];
                let cy = (cell / dims[0]) % dims[1];
                let cz = cell / (dims[0] * dims[1]);
                let (idi, ri, fi) = (p.id[i], p.radius[i], p.frozen[i]);
                for z in cz.saturating_sub(1)..(cz + 2).min(dims[2]) {
                    for y in cy.saturating_sub(1)..(cy + 2).min(dims[1]) {
                        let row = (z * dims[1] + y) * dims[0];
                        let c0 = row + cx.saturating_sub(1);
                        let c1 = row + (cx + 1).min(dims[0] - 1);
                        let (s0, s1) = (cell_start[c0] as usize, cell_start[c1 + 1] as usize);
                        for &j in &cell_slots[s0..s1] {
                            let j = j as usize;
                            let idj = p.id[j];
                            if idj == idi || (fi && p.frozen[j]) {
                                continue;
                            }
                            let d = canonical_separation(p, i, j);
                            let cut = ri + p.radius[j] + skin;
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < cut * cut {
                                buf.entries.push((idj, j as u32));
                            }
                        }
                    }
                }
                buf.entries[start..].sort_unstable_by_key(|e| e.0);
                buf.counts.push((buf.entries.len() - start) as u32);
            }
        });
        // 2. concatenate into the full-row CSR; count owned pairs (the tail of each row)
        self.full_start.clear();
        self.full_start.push(0);
        self.pair_start.clear();
        self.pair_start.push(0);
        let mut total = 0u32;
        let mut total_pairs = 0u32;
        for buf in &self.chunk_rows[..nchunks] {
            let mut k = 0usize;
            for &cnt in &buf.counts {
                let i = self.full_start.len() - 1;
                let row = &buf.entries[k..k + cnt as usize];
                let higher = row.iter().filter(|e| e.0 > p.id[i]).count() as u32;
                total += cnt;
                total_pairs += higher;
                self.full_start.push(total);
                self.pair_start.push(total_pairs);
                k += cnt as usize;
            }
        }
        let total = total as usize;
        let total_pairs = total_pairs as usize;
        self.full_slot.resize(total, 0);
        self.full_id.resize(total, 0);
        self.incidence.resize(total, 0);
        self.owner.resize(total_pairs, 0);
        self.partner.resize(total_pairs, 0);
        self.partner_id.resize(total_pairs, 0);
        self.pairs.resize(total_pairs, PairState::default());
        {
            let full_slot = SharedMut::new(&mut self.full_slot);
            let full_id = SharedMut::new(&mut self.full_id);
            let owner = SharedMut::new(&mut self.owner);
            let partner = SharedMut::new(&mut self.partner);
            let partner_id = SharedMut::new(&mut self.partner_id);
            let pairs = SharedMut::new(&mut self.pairs);
            let full_start = &self.full_start;
            let pair_start = &self.pair_start;
            let old_start = &self.old_pair_start;
            let old_id = &self.old_partner_id;
            let old_hist = &self.old_history;
            self.chunk_rows[..nchunks].par_iter().enumerate().for_each(|(c, buf)| {
                let i0 = c * CHUNK;
                let i1 = ((c + 1) * CHUNK).min(n);
                let (fs, fe) = (full_start[i0] as usize, full_start[i1] as usize);
                let (ps, pe) = (pair_start[i0] as usize, pair_start[i1] as usize);
                // SAFETY: chunks cover disjoint particle ranges, hence disjoint row ranges.
                let (fslot, fid) = unsafe { (full_slot.range(fs, fe), full_id.range(fs, fe)) };
                let (own, par, pid, st) = unsafe {
                    (owner.range(ps, pe), partner.range(ps, pe), partner_id.range(ps, pe), pairs.range(ps, pe))
                };
                for (k, &(id, slot)) in buf.entries.iter().enumerate() {
                    fid[k] = id;
                    fslot[k] = slot;
                }
                for i in i0..i1 {
                    let re = full_start[i + 1] as usize - fs;
                    let (qs, qe) = (pair_start[i] as usize - ps, pair_start[i + 1] as usize - ps);
                    let tail = re - (qe - qs);
                    // the previous row of this particle, for its histories
                    let prev = p.prev_row[i];
                    let (mut os, oe) = if prev != NONE && (prev as usize + 1) < old_start.len() {
                        (old_start[prev as usize] as usize, old_start[prev as usize + 1] as usize)
                    } else {
                        (0, 0)
                    };
                    for (q, k) in (qs..qe).zip(tail..re) {
                        own[q] = i as u32;
                        par[q] = fslot[k];
                        pid[q] = fid[k];
                        while os < oe && old_id[os] < fid[k] {
                            os += 1;
                        }
                        let history = if os < oe && old_id[os] == fid[k] { old_hist[os] } else { ZERO };
                        st[q] = PairState { history, force: ZERO, torque: ZERO };
                    }
                }
            });
        }
        // 3. incidence: which pair each full-row entry is
        {
            let incidence = SharedMut::new(&mut self.incidence);
            let full_start = &self.full_start;
            let full_slot = &self.full_slot;
            let full_id = &self.full_id;
            let pair_start = &self.pair_start;
            let partner_id = &self.partner_id;
            (0..nchunks).into_par_iter().for_each(|c| {
                let i0 = c * CHUNK;
                let i1 = ((c + 1) * CHUNK).min(n);
                let (fs, fe) = (full_start[i0] as usize, full_start[i1] as usize);
                // SAFETY: disjoint ranges per chunk.
                let inc = unsafe { incidence.range(fs, fe) };
                for i in i0..i1 {
                    let (rs, re) = (full_start[i] as usize, full_start[i + 1] as usize);
                    let own = pair_start[i] as usize;
                    let tail = re - (pair_start[i + 1] as usize - own);
                    for k in rs..re {
                        inc[k - fs] = if k >= tail {
                            (own + (k - tail)) as u32
                        } else {
                            // the pair is owned by the lower-id partner's local copy
                            let q = p.source[full_slot[k] as usize] as usize;
                            debug_assert_eq!(p.id[q], full_id[k]);
                            let (qs, qe) = (pair_start[q] as usize, pair_start[q + 1] as usize);
                            let pos = partner_id[qs..qe]
                                .binary_search(&p.id[i])
                                .expect("neighbour rows are symmetric");
                            (qs + pos) as u32 | PARTNER_BIT
                        };
                    }
                }
            });
        }
        self.builds += 1;
    }
}

/// Builds the periodic ghosts of the locals: every particle within `halo` of a periodic
/// face is copied to the other side, axis after axis (so edges and corners get their
/// images too, from the ghosts of the earlier axes).
pub fn build_periodic_ghosts(p: &mut Particles, lo: Vec3, hi: Vec3, periodic: [bool; 3], halo: f64) {
    p.clear_ghosts();
    for a in 0..3 {
        if !periodic[a] {
            continue;
        }
        let l = hi[a] - lo[a];
        let n_now = p.n_slots();
        for s in 0..n_now {
            let c = p.x[s][a] + p.shift[s][a];
            if c < lo[a] + halo {
                let mut sh = p.shift[s];
                sh[a] += l;
                p.push_ghost(s, sh);
            }
            if c >= hi[a] - halo {
                let mut sh = p.shift[s];
                sh[a] -= l;
                p.push_ghost(s, sh);
            }
        }
    }
}
