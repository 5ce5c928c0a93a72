//! Neighbour search: periodic ghosts, a cell grid, and Verlet lists with a skin.
//!
//! # Lists
//! * **Full rows**: for every local `i`, all slots `j` (locals and ghosts) with
//!   `r_ij < R_i + R_j + skin`, sorted by the partner's id.
//! * **Pairs** (the half list): each physical pair once, owned by its lower-id particle;
//!   the owner's row is the tail of its full row (the partners with higher ids). Pair
//!   state (shear history, the last force and torque vector) lives here.
//! * **Partner positions**: for every pair, where the owner appears among the *lower*
//!   partners of the partner's row. The pair kernel accumulates each owner's force over
//!   its own row and writes `(F, t)` there; the partner then sums its lower entries
//!   contiguously.
//!
//! Every particle's force is thus summed in one canonical order: its higher-id partners in
//! increasing id, then its lower-id partners in increasing id. That order depends on ids
//! only, not on the thread count, the array order or, under domain decomposition, the cut
//! of space, which is what makes runs bit-reproducible.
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
use crate::shared::{
    cell_index, count_in_parts, reserve_roomy, reserve_touched, resize_roomy, SharedMut,
};
use crate::vec3::{Vec3, ZERO};

/// Particles per parallel chunk. Fixed, so that chunking never depends on thread count.
pub const CHUNK: usize = 512;

/// The slots of chunk `c` of `n`.
#[inline(always)]
pub(crate) fn chunk(c: usize, n: usize) -> std::ops::Range<usize> {
    c * CHUNK..((c + 1) * CHUNK).min(n)
}

/// Elements per parallel block of the simple per-element loops.
pub(crate) const BLOCK: usize = 4096;

/// What one pair contributed in the last force evaluation. `#[repr(C)]`: the AVX2 kernels
/// move it as six consecutive `f64` (force, then torque).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct PairForce {
    /// Force on the owner (the partner gets `-force`).
    pub force: Vec3,
    /// Torque vector `t`: the owner gets `-R_owner t`, the partner `-R_partner t`.
    pub torque: Vec3,
}

/// One chunk's part of a build: its window of the shared row buffer (offset and room),
/// its rows' lengths and owned pairs, and scratch.
#[derive(Default, Debug)]
struct ChunkRows {
    window: (usize, usize),
    /// The rows did not fit in the window (the chunk is done again in a larger one).
    overflow: bool,
    counts: Vec<u32>,
    hits: Vec<u32>,
    sort_scratch: Vec<(u64, u32)>,
    higher: Vec<u32>,
    totals: (u32, u32),
}

impl ChunkRows {
    /// A chunk's buffers with room for a whole chunk of particles and `hits` scanned
    /// slots, made ahead of need (see [`NeighborList::build`]).
    fn with_room(hits: usize) -> Self {
        ChunkRows {
            counts: Vec::with_capacity(CHUNK),
            higher: Vec::with_capacity(CHUNK),
            hits: vec![0; hits],
            sort_scratch: Vec::with_capacity(RANK_SORT_MAX),
            ..Default::default()
        }
    }
}

/// Rows up to this length are sorted by rank ([`sort_row`]).
const RANK_SORT_MAX: usize = 24;

/// Full-row entries guessed for a particle without a row at the last build.
const ROW_GUESS: usize = 8;

/// Sorts a row by partner id. Rows are short (about seven entries), where a comparison
/// sort mispredicts a branch at every other step; a rank sort (each entry's place is the
/// number of smaller ids, the ids of a row being distinct) compares everything with
/// everything but without branches.
#[inline]
fn sort_row(row: &mut [(u64, u32)], scratch: &mut Vec<(u64, u32)>) {
    let n = row.len();
    if n < 2 {
        return;
    }
    if n > RANK_SORT_MAX {
        row.sort_unstable_by_key(|e| e.0);
        return;
    }
    scratch.clear();
    if scratch.capacity() < RANK_SORT_MAX {
        scratch.reserve(RANK_SORT_MAX);
    }
    scratch.extend_from_slice(row);
    for a in 0..n {
        let key = scratch[a].0;
        let mut rank = 0usize;
        for e in scratch.iter() {
            rank += (e.0 < key) as usize;
        }
        row[rank] = scratch[a];
    }
}

/// [`sort_row`] for rows of up to sixteen entries with AVX-512: each entry's rank is the
/// count of the row's ids below its own, two masked compares of all sixteen at once
/// (the same order: ids of a row are distinct).
///
/// # Safety
/// AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl")]
unsafe fn sort_row_avx512(row: &mut [(u64, u32)], scratch: &mut Vec<(u64, u32)>) {
    use std::arch::x86_64::*;
    let n = row.len();
    if !(2..=16).contains(&n) {
        return sort_row(row, scratch);
    }
    // (padding above every id: it is never below a key)
    let mut ids = [u64::MAX; 16];
    for (d, e) in ids.iter_mut().zip(row.iter()) {
        *d = e.0;
    }
    scratch.clear();
    if scratch.capacity() < 16 {
        scratch.reserve(16);
    }
    scratch.extend_from_slice(row);
    let lo = _mm512_loadu_si512(ids.as_ptr() as *const _);
    let hi = _mm512_loadu_si512(ids.as_ptr().add(8) as *const _);
    for (a, &id) in ids[..n].iter().enumerate() {
        let key = _mm512_set1_epi64(id as i64);
        let rank = _mm512_cmplt_epu64_mask(lo, key).count_ones()
            + _mm512_cmplt_epu64_mask(hi, key).count_ones();
        row[rank as usize] = *scratch.get_unchecked(a);
    }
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
    /// The axes of the grid's cell numbers, fastest first.
    grid_axes: [usize; 3],
    /// The axis to number slowest whatever its cells (the decomposition's cut axis).
    pub(crate) slowest_axis: Option<usize>,
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    cell_slots: Vec<u32>,
    /// Per part of the slots, its count and then its next place in each cell (binning).
    part_counts: Vec<Vec<u32>>,
    binned: Binned,
    chunk_rows: Vec<ChunkRows>,
    chunk_offsets: Vec<(u32, u32)>,
    /// The chunks' full rows during a build, each chunk in its window.
    row_entries: Vec<(u64, u32)>,
    /// Bounding box of each block of slots (binning).
    block_boxes: Vec<(Vec3, Vec3)>,
    /// Start of each local's full row (`n_local + 1` entries).
    pub full_start: Vec<u32>,
    /// Partner id of each lower-id partner of each local, row after row (local `i`'s are
    /// at `full_start[i] - pair_start[i]..full_start[i + 1] - pair_start[i + 1]`, the
    /// places of its entries in `lower_force`; the rest of a full row is the pairs').
    pub lower_id: Vec<u64>,

    /// Start of each local's owned pairs (`n_local + 1` entries).
    pub pair_start: Vec<u32>,
    /// Owner slot of each pair.
    pub owner: Vec<u32>,
    /// The slot holding the partner's state ([`Particles::data_slot`] of its slot: a
    /// periodic image's local source).
    pub partner: Vec<u32>,
    /// The partner's own slot (an image's, for its shift; the state of an image's slot is
    /// its build's).
    pub partner_image: Vec<u32>,
    /// Partner id of each pair.
    pub partner_id: Vec<u64>,
    /// Shear history of each pair.
    pub history: Vec<Vec3>,
    /// Per pair: the effective mass, with LAMMPS' frozen-partner rule (what the kernel
    /// needs of a pair that does not change between builds and that it cannot read from
    /// the two particles' arrays).
    pub meff: Vec<f64>,
    /// Per pair: the index of its law in the contact table (`type_i * n_types + type_j`),
    /// read only where the table holds more than one law.
    pub law: Vec<u32>,
    /// Per pair: `(R_i + R_j)^2`, the contact test's bound (same bits as squaring the
    /// sum in the kernel), so that the test streams 8 bytes a pair.
    pub(crate) cut_sq: Vec<f64>,
    /// Per pair: whether either slot is a ghost, one byte each for the vector contact test.
    pub(crate) ghost: Vec<bool>,
    /// Per pair: its shift difference `s_partner - s_owner` as an index in `shift_table`
    /// (when that is not empty), so that the contact test of a ghost pair reads it from a
    /// table of a few entries instead of the two slots' shifts.
    pub(crate) shift_code: Vec<u8>,
    /// Every difference `s_b - s_a` of the slots' distinct shifts `s_a`, `s_b` (shift ids
    /// `a`, `b`), at `SHIFT_IDS * a + b`, computed as the kernel would; empty when the
    /// slots have more than [`SHIFT_IDS`] distinct shifts.
    pub(crate) shift_table: Vec<Vec3>,
    /// Per slot: the id of its shift (scratch of a build).
    slot_shift: Vec<u8>,
    /// Per pair: index in `lower_force` of the owner among the partner's lower partners.
    pub partner_pos: Vec<u32>,
    /// Force and torque vector of each pair in the last evaluation, stored in the order of
    /// the partners' rows (see [`NeighborList::lower_range`]).
    pub lower_force: Vec<PairForce>,
    /// Per pair: `false` when the pair was apart at the last force evaluation since this
    /// build, so that its history and force entry are known to be zero.
    pub(crate) pair_live: Vec<bool>,
    old_pair_start: Vec<u32>,
    old_partner_id: Vec<u64>,
    old_history: Vec<Vec3>,
    /// Old rows of ghosts from other processes (and of their periodic images, which share
    /// their id): `(owner id, old row)`, sorted (kept between builds: nothing allocated
    /// once it has room).
    old_ghost_rows: Vec<(u64, u32)>,
    /// Owner id of every old row.
    pub(crate) old_owner_id: Vec<u64>,
    /// Histories handed over for the next build ([`NeighborList::hand_over`]):
    /// `(owner id, partner id, order handed over, history)` (particles that migrated here,
    /// rows of particles that left, checkpoint rows of owners on other processes); sorted
    /// by owner and partner, the first handed over of a pair kept, at the build. One flat
    /// list kept between builds: nothing allocated once it has room.
    pub(crate) extra_history: Vec<(u64, u64, u32, Vec3)>,
    /// Number of builds so far.
    pub builds: u64,
    /// Builds made by this list, counted up only (what was made from the lists of one
    /// build can tell it is stale).
    pub generation: u64,
    /// Chunks whose rows did not fit in their window of the row buffer and were done
    /// again in a larger one (a first build, or rows that grew by a quarter).
    pub window_overflows: u64,
    /// Seconds spent in the parts of [`NeighborList::build`]: binning, row search,
    /// concatenation, placing rows and histories, partner positions; and, counted by the
    /// simulation's builds, making the ghosts (other processes' and periodic images).
    pub build_seconds: [f64; 6],
}

/// Separation of slots `i` and `j`: `(x_i - x_j) - (shift_j - shift_i)`, the positions
/// read at their [`Particles::data_slot`]s and the shifts at the slots. Swapping the
/// two negates every component exactly (IEEE subtraction is antisymmetric), so `|d|^2`
/// does not depend on the order, and with `i` the lower id it is the canonical separation
/// of the module doc.
#[inline(always)]
pub fn separation(p: &Particles, i: usize, j: usize) -> Vec3 {
    let (xi, xj) = (p.x[p.data_slot(i)], p.x[p.data_slot(j)]);
    let (si, sj) = (p.shift[i], p.shift[j]);
    [
        (xi[0] - xj[0]) - (sj[0] - si[0]),
        (xi[1] - xj[1]) - (sj[1] - si[1]),
        (xi[2] - xj[2]) - (sj[2] - si[2]),
    ]
}

/// A method of [`NeighborList`] calling `unlisted_near_with` compiled for a vector level
/// (the same results at every level).
macro_rules! unlisted_near_for {
    ($name:ident, $features:literal, $scan:expr) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        unsafe fn $name(
            &self,
            p: &Particles,
            i: usize,
            r: f64,
            extra: f64,
            s_i: f64,
            out: &mut Vec<u32>,
        ) {
            self.unlisted_near_with(p, i, r, extra, s_i, out, $scan, true)
        }
    };
}

impl NeighborList {
    /// An empty list with the given skin.
    pub fn new(skin: f64) -> Self {
        NeighborList {
            skin,
            ..Default::default()
        }
    }

    /// Number of pairs in the half list.
    pub fn n_pairs(&self) -> usize {
        self.owner.len()
    }

    /// The entries of `lower_force` that local `j` receives (its lower-id partners, in
    /// increasing id).
    #[inline(always)]
    pub fn lower_range(&self, j: usize) -> std::ops::Range<usize> {
        (self.full_start[j] - self.pair_start[j]) as usize
            ..(self.full_start[j + 1] - self.pair_start[j + 1]) as usize
    }

    /// Appends to `out` the slots within `R_i + R_j + extra` of local `i` at the last build
    /// (positions then, image shifts applied) that are not in its full row (other than
    /// itself, or both frozen): the particles that can touch `i` before the next build
    /// without being listed, while the two displacements since the build sum below
    /// `extra` (the ghosts must reach that far, see `skin_check`).
    pub fn unlisted_near(
        &self,
        p: &Particles,
        i: usize,
        r_max: f64,
        extra: f64,
        s_i: f64,
        out: &mut Vec<u32>,
    ) {
        #[cfg(target_arch = "x86_64")]
        match crate::simd::level() {
            // SAFETY: the CPU has the features (checked at run time).
            crate::simd::Level::Avx512 => {
                return unsafe { self.unlisted_near_avx512(p, i, r_max, extra, s_i, out) }
            }
            crate::simd::Level::Avx2 => {
                return unsafe { self.unlisted_near_avx2(p, i, r_max, extra, s_i, out) }
            }
            crate::simd::Level::Scalar => {}
        }
        self.unlisted_near_with(p, i, r_max, extra, s_i, out, Scan::Scalar, true)
    }

    unlisted_near_for!(unlisted_near_avx512, "avx2,avx512f,avx512vl", Scan::Avx512);
    unlisted_near_for!(unlisted_near_avx2, "avx2", Scan::Avx2);

    /// [`NeighborList::unlisted_near`] at vector level `scan`; with `trim` false the runs
    /// of cells are not cut to the reach's sphere (the whole box, for tests).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn unlisted_near_with(
        &self,
        p: &Particles,
        i: usize,
        r_max: f64,
        extra: f64,
        s_i: f64,
        out: &mut Vec<u32>,
        scan: Scan,
        trim: bool,
    ) {
        let (dims, axes, lo) = (self.grid_dims, self.grid_axes, self.grid_origin);
        let (x0, sh) = (p.x_at_build[i], p.shift[i]);
        let bi = [x0[0] + sh[0], x0[1] + sh[1], x0[2] + sh[2]];
        // (a margin against rounding)
        let extra = extra * (1.0 + 1e-9) + 1e-300;
        let (idi, ri, fi) = (p.id[i], p.radius[i], p.frozen[i]);
        let reach = ri + r_max + extra;
        let inv = 1.0 / self.cell_size;
        // the cells along each of the grid's axes (fastest first) that the reach touches
        let span = |k: usize| {
            let a = axes[k];
            (
                cell_index((bi[a] - reach - lo[a]) * inv, dims[k]),
                cell_index((bi[a] + reach - lo[a]) * inv, dims[k]),
            )
        };
        let ((x0c, x1c), (y0c, y1c), (z0c, z1c)) = (span(0), span(1), span(2));
        let (fs, ps) = (self.full_start[i] as usize, self.pair_start[i] as usize);
        let (fe, pe) = (
            self.full_start[i + 1] as usize,
            self.pair_start[i + 1] as usize,
        );
        let higher = &self.partner_id[ps..pe];
        let lower = &self.lower_id[fs - ps..fe - pe];
        let b = &self.binned;
        let keep = |k: u32, out: &mut Vec<u32>| {
            let j = self.cell_slots[k as usize];
            let idj = p.id[j as usize];
            if idj == idi || (fi && p.frozen[j as usize]) {
                return;
            }
            // the reach this pair needs: both may move `FAR_SKINS` of their own list skins
            // (the binned radius of a slot is its list radius `R + (s_j - skin) / 2`)
            let k = k as usize;
            let rj = p.radius[j as usize];
            let s_j = self.skin + 2.0 * (b.r[k] - rj);
            let need = (ri + rj + crate::skin_check::FAR_SKINS * (s_i + s_j)) * (1.0 + 1e-9);
            let d = [bi[0] - b.x[k], bi[1] - b.y[k], bi[2] - b.z[k]];
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= need * need {
                return;
            }
            let listed = if idj > idi {
                higher.contains(&idj)
            } else {
                lower.contains(&idj)
            };
            if !listed {
                out.push(j);
            }
        };
        // (runs of a few cells, scanned in pieces that fit the buffer)
        const PIECE: usize = 60;
        let mut hits = [0u32; PIECE + SCAN_SPARE];
        let mut scan_pieces = |mut s0: usize, s1: usize, out: &mut Vec<u32>| {
            while s0 < s1 {
                let e = (s0 + PIECE).min(s1);
                // SAFETY: the features checked by the caller; `hits` has room for the
                // piece and the compress-stores' spare entries.
                let n = unsafe { scan_run(scan, bi, ri, extra, &self.binned, s0, e, &mut hits, 0) };
                for &k in &hits[..n] {
                    keep(k, out);
                }
                s0 = e;
            }
        };
        // The runs of cells along the fastest axis within the box of the reach, cut to the
        // reach's sphere: a row of cells whose slab across the two slower axes lies
        // farther than the reach is left out, the others keep the cells within the
        // reach's chord (the bounds widened against rounding: a slot lies within its
        // cell's bounds give or take far less). Their binned entries are fetched before
        // any run is scanned.
        let (cell, pad) = (self.cell_size, 1e-9 * self.cell_size);
        let gap = |c: usize, a: usize| {
            let (l, h) = (
                lo[a] + c as f64 * cell - pad,
                lo[a] + (c + 1) as f64 * cell + pad,
            );
            (l - bi[a]).max(bi[a] - h).max(0.0)
        };
        let mut runs = [(0u32, 0u32); NEAR_RUNS];
        let mut n_runs = 0;
        let (a0, reach2) = (axes[0], reach * reach);
        for z in z0c..=z1c {
            let dz = gap(z, axes[2]);
            for y in y0c..=y1c {
                let dy = gap(y, axes[1]);
                let left = reach2 - (dz * dz + dy * dy);
                let row = (z * dims[1] + y) * dims[0];
                let (c0, c1) = if !trim {
                    (x0c, x1c)
                } else if left < 0.0 {
                    continue;
                } else {
                    let w = left.sqrt() * (1.0 + 1e-9) + pad;
                    (
                        cell_index((bi[a0] - w - lo[a0]) * inv, dims[0]).max(x0c),
                        cell_index((bi[a0] + w - lo[a0]) * inv, dims[0]).min(x1c),
                    )
                };
                if c0 > c1 {
                    continue;
                }
                let (s0, s1) = (self.cell_start[row + c0], self.cell_start[row + c1 + 1]);
                if s1 == s0 {
                    continue;
                }
                if n_runs == NEAR_RUNS {
                    // (more runs than room: scanned as they come)
                    scan_pieces(s0 as usize, s1 as usize, out);
                    continue;
                }
                #[cfg(target_arch = "x86_64")]
                // SAFETY: prefetches of entries of the binned arrays (they read nothing).
                unsafe {
                    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                    let s0 = s0 as usize;
                    for v in [&b.x, &b.y, &b.z, &b.r] {
                        _mm_prefetch::<_MM_HINT_T0>(v.as_ptr().add(s0) as *const i8);
                    }
                    _mm_prefetch::<_MM_HINT_T0>(self.cell_slots.as_ptr().add(s0) as *const i8);
                }
                runs[n_runs] = (s0, s1);
                n_runs += 1;
            }
        }
        for &(s0, s1) in &runs[..n_runs] {
            scan_pieces(s0 as usize, s1 as usize, out);
        }
    }

    /// `None` when local `i` touches one of `slots` now, by the pair kernel's test
    /// (`|d|^2 < (R_i + R_j)^2` on the canonical separation; a NaN distance counts), else
    /// the smallest gap `|d| - R_i - R_j` between their surfaces less
    /// [`crate::skin_check::CLEARANCE_MARGIN`] of the radii (infinite without slots).
    pub fn clearance(&self, p: &Particles, i: usize, slots: &[u32]) -> Option<f64> {
        let ri = p.radius[i];
        let mut gap = f64::INFINITY;
        for &j in slots {
            let j = j as usize;
            let d = separation(p, i, j);
            let r = ri + p.radius[j];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 < r * r || d2.is_nan() {
                return None;
            }
            gap = gap.min(d2.sqrt() - r * (1.0 + crate::skin_check::CLEARANCE_MARGIN));
        }
        Some(gap)
    }

    /// Keeps the current pairs as the "previous build" from which the next build takes
    /// its histories, and points every local at its own row.
    pub fn retire_rows(&mut self, particles: &mut Particles) {
        std::mem::swap(&mut self.old_pair_start, &mut self.pair_start);
        std::mem::swap(&mut self.old_partner_id, &mut self.partner_id);
        // (the next build writes every entry of `history`, so its old contents may go
        // anywhere)
        std::mem::swap(&mut self.old_history, &mut self.history);
        self.old_ghost_rows.clear();
        let rows = self.old_pair_start.len().saturating_sub(1);
        self.old_owner_id.clear();
        let ids = &particles.id[..rows.min(particles.n_slots())];
        reserve_roomy(&mut self.old_owner_id, ids.len());
        self.old_owner_id.extend_from_slice(ids);
        for g in particles.n_local..rows.min(particles.n_slots()) {
            if particles.source[g] == NONE && self.old_pair_start[g + 1] > self.old_pair_start[g] {
                self.old_ghost_rows.push((particles.id[g], g as u32));
            }
        }
        // (by id, and an id's rows in increasing slot, as they were pushed)
        self.old_ghost_rows.sort_unstable();
        let rows = self.old_pair_start.len().saturating_sub(1);
        for (i, r) in particles.prev_row.iter_mut().enumerate() {
            *r = if i < rows { i as u32 } else { NONE };
        }
    }

    /// Hands the history `h` of the pair of `owner` and `partner` (ids) over to the next
    /// build, for an owner whose row there has no old row to come from (see
    /// `extra_history`).
    pub fn hand_over(&mut self, owner: u64, partner: u64, h: Vec3) {
        let order = self.extra_history.len() as u32;
        self.extra_history.push((owner, partner, order, h));
    }

    /// Sorts the handed-over histories by owner and partner, keeping the first handed over
    /// of each pair (in place: nothing allocated).
    fn settle_handed(&mut self) {
        let e = &mut self.extra_history;
        e.sort_unstable_by_key(|e| (e.0, e.1, e.2));
        e.dedup_by_key(|e| (e.0, e.1));
        // (numbered again, so that a pair handed over after this still comes after them)
        for (k, e) in e.iter_mut().enumerate() {
            e.2 = k as u32;
        }
    }

    /// `(partner id, history)` of old row `row`.
    pub(crate) fn old_row(&self, row: usize) -> impl Iterator<Item = (u64, Vec3)> + '_ {
        let (s, e) = if row + 1 < self.old_pair_start.len() {
            (
                self.old_pair_start[row] as usize,
                self.old_pair_start[row + 1] as usize,
            )
        } else {
            (0, 0)
        };
        (s..e).map(move |k| (self.old_partner_id[k], self.old_history[k]))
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
        self.old_owner_id.clear();
        self.old_owner_id
            .extend_from_slice(&particles.id[..rows.len().min(particles.n_local)]);
        self.old_ghost_rows.clear();
    }

    /// The nonzero histories of the current pairs, as rows per local (for checkpoints).
    pub fn history_rows(&self, n_local: usize) -> Vec<Vec<(u64, Vec3)>> {
        (0..n_local)
            .map(|i| {
                let (s, e) = (self.pair_start[i] as usize, self.pair_start[i + 1] as usize);
                (s..e)
                    .filter(|&k| self.history[k] != ZERO)
                    .map(|k| (self.partner_id[k], self.history[k]))
                    .collect()
            })
            .collect()
    }

    /// Bins every slot into a cell grid of edge >= `edge` over the slots' bounding box.
    fn bin(&mut self, p: &Particles, radius: &[f64], edge: f64) {
        let n = p.n_slots();
        // bounding box (min and max are exact, so the parallel reduction gives the same
        // result in any order)
        let empty = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        let blocks = n.div_ceil(BLOCK);
        crate::awake::map_into(blocks, &mut self.block_boxes, empty, |b| {
            let (mut lo, mut hi) = empty;
            for s in b * BLOCK..((b + 1) * BLOCK).min(n) {
                for a in 0..3 {
                    let c = p.x[s][a] + p.shift[s][a];
                    lo[a] = lo[a].min(c);
                    hi[a] = hi[a].max(c);
                }
            }
            (lo, hi)
        });
        let (lo, hi) = self.block_boxes[..blocks].iter().fold(empty, |a, b| {
            (
                std::array::from_fn(|k| a.0[k].min(b.0[k])),
                std::array::from_fn(|k| a.1[k].max(b.1[k])),
            )
        });
        let (mut lo, mut hi) = (lo, hi);
        if n == 0 {
            lo = ZERO;
            hi = ZERO;
        }
        let lo0 = lo;
        // a margin on the edge guards the "one cell apart" property against rounding
        let mut cell = edge * (1.0 + 1e-9) + 1e-300;
        let max_cells = 32 * n + 64;
        let dims = loop {
            // the grid is anchored on a lattice of pitch `cell` through the origin, so grids
            // of the same pitch (sorting, building) share their cell boundaries
            lo = lo0.map(|c| (c / cell).floor() * cell);
            let d = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / cell).floor() as usize + 1).max(1));
            if d[0] * d[1] * d[2] <= max_cells {
                break d;
            }
            cell *= 1.26;
        };
        // cells numbered in `axes_fewest_first` order (the scan below only needs each run
        // of three cells along the fastest axis to be contiguous)
        let mut axes = crate::shared::axes_fewest_first(dims);
        if let Some(a) = self.slowest_axis {
            // (a process's slab: its cut faces, whose particles other processes' ghosts
            // write to, at its first and last cells)
            let k = axes.iter().position(|&x| x == a).expect("an axis");
            axes[k..].rotate_left(1);
        }
        let dims_in_order = axes.map(|a| dims[a]);
        self.cell_size = cell;
        self.grid_origin = lo;
        self.grid_dims = dims_in_order;
        self.grid_axes = axes;
        let ncell = dims[0] * dims[1] * dims[2];
        let (along, dims) = (dims, dims_in_order);
        resize_roomy(&mut self.cell_of, n, 0);
        // (a product with the reciprocal, not a division per coordinate: it rounds
        // differently at a cell boundary by far less than the edge's margin, and the
        // lists do not depend on which of two cells a slot falls in)
        let inv = 1.0 / cell;
        {
            let cell_of = SharedMut::new(&mut self.cell_of);
            crate::awake::for_each_block(n, BLOCK, |r| {
                // SAFETY: every block writes its own slots.
                let out = unsafe { cell_of.range(r.start, r.end) };
                for (s, out) in r.zip(out) {
                    let mut idx = [0usize; 3];
                    for a in 0..3 {
                        idx[a] = cell_index((p.x[s][a] + p.shift[s][a] - lo[a]) * inv, along[a]);
                    }
                    let [i0, i1, i2] = axes.map(|a| idx[a]);
                    *out = ((i2 * dims[1] + i1) * dims[0] + i0) as u32;
                }
            });
        }
        // A counting sort, in parallel over contiguous parts of the slots: each part
        // counts its slots per cell, a cell's slots go part after part, so every cell
        // lists its slots in increasing order whatever the number of parts (the result is
        // the serial sort's).
        let (parts, per) = count_in_parts(&self.cell_of, ncell, &mut self.part_counts);
        let cell_of = &self.cell_of;
        // part k's first place in cell c: the slots of the cells before c, then those of
        // the parts before k in c (the counts become these places)
        self.cell_start.clear();
        resize_roomy(&mut self.cell_start, ncell + 1, 0);
        let mut total = 0u32;
        for c in 0..ncell {
            self.cell_start[c] = total;
            for cnt in &mut self.part_counts[..parts] {
                let here = cnt[c];
                cnt[c] = total;
                total += here;
            }
        }
        self.cell_start[ncell] = total;
        // each part places its slots, with their positions (image shift applied) and
        // radii in cell order, for a contiguous scan
        resize_roomy(&mut self.cell_slots, n, 0);
        let b = &mut self.binned;
        for v in [&mut b.x, &mut b.y, &mut b.z, &mut b.r] {
            resize_roomy(v, n + BIN_PAD, 0.0);
        }
        {
            let slots = SharedMut::new(&mut self.cell_slots);
            let (bx, by, bz, br) = (
                SharedMut::new(&mut b.x),
                SharedMut::new(&mut b.y),
                SharedMut::new(&mut b.z),
                SharedMut::new(&mut b.r),
            );
            crate::awake::for_each_mut(&mut self.part_counts[..parts], |k, place| {
                let first = (k * per).min(n);
                let mine = &cell_of[first..((k + 1) * per).min(n)];
                for (s, &c) in (first..).zip(mine) {
                    let c = c as usize;
                    let at = place[c] as usize;
                    place[c] += 1;
                    let (x, sh) = (p.x[s], p.shift[s]);
                    // SAFETY: the places of the parts and cells are disjoint ranges
                    // covering 0..n, and each place is taken once.
                    unsafe {
                        *slots.get_mut(at) = s as u32;
                        *bx.get_mut(at) = x[0] + sh[0];
                        *by.get_mut(at) = x[1] + sh[1];
                        *bz.get_mut(at) = x[2] + sh[2];
                        *br.get_mut(at) = radius[s];
                    }
                }
            });
        }
        // padding read (and masked off) by the vector scan's last group of four
        for v in [&mut b.x, &mut b.y, &mut b.z, &mut b.r] {
            v[n..].fill(0.0);
        }
    }

    /// Spatial order of the locals (by cell of a grid of edge `cutoff`), for
    /// [`Particles::permute`]. Results do not depend on the order; speed does.
    ///
    /// The cells are in the grid's order (the axis of the fewest cells varies fastest and
    /// that of the most slowest), so that the neighbours of a particle across the slowest
    /// axis, the farthest in memory, are one layer of the two shortest axes away: a heap
    /// long in x, thin in y and not high has its partners in the next layer of cells
    /// within the caches, where a layer of its long axis would not be.
    pub fn spatial_order(&mut self, p: &Particles, cutoff: f64, order: &mut Vec<u32>) {
        assert_eq!(p.n_slots(), p.n_local, "sort before ghosts are built");
        self.bin(p, &p.radius, cutoff);
        order.clear();
        reserve_roomy(order, self.cell_slots.len());
        order.extend_from_slice(&self.cell_slots);
    }

    /// Builds the lists: every pair of slots within `(L_i + L_j) + skin`, with `L` the
    /// slots' list radii `list_radius` (a particle's radius, and half of what its own list
    /// skin exceeds the skin by: see `skin_check::FAST_SKINS`; `l_max` the largest).
    /// Ghosts must be in place; locals carry `prev_row`. Pairs of two frozen particles are
    /// left out.
    pub fn build(&mut self, p: &Particles, list_radius: &[f64], l_max: f64, n_types: usize) {
        let cutoff = 2.0 * l_max + self.skin;
        let mut clock = std::time::Instant::now();
        let mut lap = |k: usize, times: &mut [f64; 6]| {
            let now = std::time::Instant::now();
            times[k] += (now - clock).as_secs_f64();
            clock = now;
        };
        let mut times = self.build_seconds;
        self.settle_handed();
        self.bin(p, list_radius, cutoff);
        lap(0, &mut times);
        // rows for every slot (see full_rows_chunk for who owns what)
        let n = p.n_slots();
        let nchunks = n.div_ceil(CHUNK);
        if self.chunk_rows.len() < nchunks {
            // (an eighth more than needed, each with the room of the roomiest so far: a
            // process whose slots grow, or a chunk first used at a later build, allocates
            // nothing in the step loop)
            let hits = self.chunk_rows.iter().map(|b| b.hits.len()).max();
            let hits = hits.unwrap_or(0);
            let want = nchunks + nchunks / 8 + 1;
            self.chunk_rows
                .resize_with(want, || ChunkRows::with_room(hits));
        }
        // 1. full rows, each chunk in its window of one shared buffer: room for the rows
        //    its particles had at the last build (the full rows of that build, which each
        //    local's `prev_row` points at) and a quarter more, so that the buffer, sized
        //    by the lists, does not grow once they have settled
        {
            let old_rows = self.full_start.len().saturating_sub(1);
            let mut off = 0usize;
            for (c, buf) in self.chunk_rows[..nchunks].iter_mut().enumerate() {
                let mut need = 0usize;
                for i in chunk(c, n) {
                    let prev = if i < p.n_local { p.prev_row[i] } else { NONE };
                    need += if prev != NONE && (prev as usize) < old_rows {
                        let k = prev as usize;
                        (self.full_start[k + 1] - self.full_start[k]) as usize
                    } else if i >= p.n_local && p.source[i] != NONE {
                        0
                    } else {
                        ROW_GUESS
                    };
                }
                let room = need + need / 4 + 64;
                buf.window = (off, room);
                off += room;
            }
            resize_roomy(&mut self.row_entries, off, (0, 0));
        }
        let grid = Grid {
            dims: self.grid_dims,
            cell_start: &self.cell_start,
            cell_slots: &self.cell_slots,
            cell_of: &self.cell_of,
            binned: &self.binned,
            radius: list_radius,
        };
        let level = crate::simd::level();
        let skin = self.skin;
        let rows_of = |c: usize, buf: &mut ChunkRows, win: &mut [(u64, u32)]| {
            let range = chunk(c, n);
            #[cfg(target_arch = "x86_64")]
            match level {
                // SAFETY: the CPU has the features (checked at run time).
                crate::simd::Level::Avx512 => {
                    return unsafe { full_rows_chunk_avx512(p, &grid, skin, range, buf, win) }
                }
                crate::simd::Level::Avx2 => {
                    return unsafe { full_rows_chunk_avx2(p, &grid, skin, range, buf, win) }
                }
                crate::simd::Level::Scalar => {}
            }
            full_rows_chunk(p, &grid, skin, range, buf, win, Scan::Scalar)
        };
        {
            let entries = SharedMut::new(&mut self.row_entries);
            // (chunks shared out in shrinking runs by `for_each_index`: they differ in
            // cost, the ghosts' last ones costing almost nothing, and rayon's halves left
            // one of two threads a third of the work; the build's other loops over chunks
            // likewise)
            crate::awake::for_each_mut(&mut self.chunk_rows[..nchunks], |c, buf| {
                let (off, room) = buf.window;
                // SAFETY: the chunks' windows are disjoint.
                rows_of(c, buf, unsafe { entries.range(off, off + room) })
            });
        }
        // a chunk whose rows did not fit is done again in a window twice as large, at
        // the end of the buffer (rare: the lists grew by a quarter in a chunk)
        for c in 0..nchunks {
            while self.chunk_rows[c].overflow {
                self.window_overflows += 1;
                let buf = &mut self.chunk_rows[c];
                let room = 2 * buf.window.1 + 1024;
                let off = self.row_entries.len();
                buf.window = (off, room);
                resize_roomy(&mut self.row_entries, off + room, (0, 0));
                rows_of(c, buf, &mut self.row_entries[off..off + room]);
            }
        }
        lap(1, &mut times);
        // 2. concatenate into the full-row CSR: the chunks' offsets (each chunk counted its
        //    rows' entries and owned pairs, the tail of each row, while they were in cache)
        resize_roomy(&mut self.full_start, n + 1, 0);
        resize_roomy(&mut self.pair_start, n + 1, 0);
        let (mut total, mut total_pairs) = (0u32, 0u32);
        self.chunk_offsets.clear();
        for buf in &self.chunk_rows[..nchunks] {
            self.chunk_offsets.push((total, total_pairs));
            total += buf.totals.0;
            total_pairs += buf.totals.1;
        }
        self.full_start[n] = total;
        self.pair_start[n] = total_pairs;
        {
            let fs = SharedMut::new(&mut self.full_start);
            let ps = SharedMut::new(&mut self.pair_start);
            let offsets = &self.chunk_offsets;
            let chunk_rows = &self.chunk_rows;
            crate::awake::for_each_index(nchunks, |c| {
                let buf = &chunk_rows[c];
                let first = c * CHUNK;
                // SAFETY: chunk c writes the starts of its own rows only.
                let (f, q) = unsafe {
                    (
                        fs.range(first, first + buf.counts.len()),
                        ps.range(first, first + buf.counts.len()),
                    )
                };
                let (mut t, mut tp) = offsets[c];
                for (r, (&cnt, &h)) in buf.counts.iter().zip(&buf.higher).enumerate() {
                    f[r] = t;
                    q[r] = tp;
                    t += cnt;
                    tp += h;
                }
            });
        }
        let (total, total_pairs) = (total as usize, total_pairs as usize);
        resize_roomy(&mut self.lower_id, total - total_pairs, 0);
        resize_roomy(&mut self.owner, total_pairs, 0);
        resize_roomy(&mut self.partner, total_pairs, 0);
        resize_roomy(&mut self.partner_image, total_pairs, 0);
        resize_roomy(&mut self.partner_id, total_pairs, 0);
        resize_roomy(&mut self.history, total_pairs, ZERO);
        resize_roomy(&mut self.meff, total_pairs, 0.0);
        resize_roomy(&mut self.law, total_pairs, 0);
        resize_roomy(&mut self.cut_sq, total_pairs, 0.0);
        resize_roomy(&mut self.ghost, total_pairs, false);
        resize_roomy(&mut self.shift_code, total_pairs, 0);
        self.shift_ids(p);
        resize_roomy(&mut self.partner_pos, total_pairs, 0);
        // one entry per lower partner of a local; pairs whose partner lives on another
        // process write to a sink of their own after those (nobody reads it here)
        let total_lower = total - total_pairs;
        let remote = p.copy_from[p.n_local..].contains(&NONE);
        resize_roomy(
            &mut self.lower_force,
            total_lower + if remote { total_pairs } else { 0 },
            PairForce::default(),
        );
        // histories carried and force entries of the old layout: anything may be nonzero
        self.pair_live.clear();
        resize_roomy(&mut self.pair_live, total_pairs, true);
        lap(2, &mut times);
        // 3. rows into place, pairs with their carried histories
        {
            let out = RowsOut {
                lower_id: SharedMut::new(&mut self.lower_id),
                owner: SharedMut::new(&mut self.owner),
                partner: SharedMut::new(&mut self.partner),
                partner_image: SharedMut::new(&mut self.partner_image),
                partner_id: SharedMut::new(&mut self.partner_id),
                history: SharedMut::new(&mut self.history),
                meff: SharedMut::new(&mut self.meff),
                law: SharedMut::new(&mut self.law),
                cut_sq: SharedMut::new(&mut self.cut_sq),
                ghost: SharedMut::new(&mut self.ghost),
                shift_code: SharedMut::new(&mut self.shift_code),
                slot_shift: &self.slot_shift,
            };
            let old = OldRows {
                start: &self.old_pair_start,
                id: &self.old_partner_id,
                history: &self.old_history,
                ghost_rows: &self.old_ghost_rows,
                extra: &self.extra_history,
            };
            let (full_start, pair_start) = (&self.full_start, &self.pair_start);
            let (chunk_rows, entries) = (&self.chunk_rows, &self.row_entries);
            crate::awake::for_each_index(nchunks, |c| {
                let buf = &chunk_rows[c];
                let range = chunk(c, n);
                let rows = &entries[buf.window.0..buf.window.0 + buf.totals.0 as usize];
                // SAFETY: chunks cover disjoint particle ranges, hence disjoint row ranges.
                unsafe {
                    place_rows_chunk(p, range, rows, full_start, pair_start, &old, &out, n_types)
                }
            });
        }
        lap(3, &mut times);
        // 4. where each pair's force goes in its partner's row
        {
            let partner_pos = SharedMut::new(&mut self.partner_pos);
            let lists = Lists {
                full_start: &self.full_start,
                lower_id: &self.lower_id,
                pair_start: &self.pair_start,
                partner: &self.partner,
                sink_base: total_lower,
            };
            crate::awake::for_each_index(nchunks, |c| {
                let range = chunk(c, n);
                let (ps, pe) = (
                    lists.pair_start[range.start] as usize,
                    lists.pair_start[range.end] as usize,
                );
                // SAFETY: disjoint ranges per chunk.
                let out = unsafe { partner_pos.range(ps, pe) };
                #[cfg(target_arch = "x86_64")]
                if level == crate::simd::Level::Avx512 {
                    // SAFETY: the CPU has the features (checked at run time).
                    return unsafe { partner_pos_chunk_avx512(p, range, &lists, out) };
                }
                partner_pos_chunk(p, range, &lists, out, Count::Scalar);
            });
        }
        lap(4, &mut times);
        // the buffers the next build swaps in (`retire_rows`) get the room of this one's
        // now: at a first build, set-up, not in the first build of the step loop
        reserve_touched(&mut self.old_history, self.history.len(), ZERO);
        reserve_touched(&mut self.old_partner_id, self.partner_id.len(), 0);
        reserve_touched(&mut self.old_pair_start, self.pair_start.len(), 0);
        self.extra_history.clear();
        self.build_seconds = times;
        self.builds += 1;
        self.generation += 1;
    }
}

/// Distinct slot shifts a build codes (`NeighborList::shift_table`): the locals' zero
/// and one per periodic face, edge and corner of the images, 3 with one periodic axis
/// and 9 with two (with three, 27: the kernel then reads the slots' shifts).
pub(crate) const SHIFT_IDS: usize = 16;

impl NeighborList {
    /// Gives every slot the id of its shift among the distinct shifts (by bits) and
    /// fills `shift_table`; leaves the table empty when there are more than
    /// [`SHIFT_IDS`] distinct shifts (the kernel then reads the slots' shifts).
    fn shift_ids(&mut self, p: &Particles) {
        let ns = p.n_slots();
        resize_roomy(&mut self.slot_shift, ns, 0);
        // id 0: the zero shift of every local
        let (mut distinct, mut count) = ([[0u64; 3]; SHIFT_IDS], 1);
        let n = p.n_local;
        self.slot_shift[..n].fill(0);
        let mut fits = true;
        // (the ghosts come in runs of one shift, each face's images)
        let mut last: Option<([u64; 3], u8)> = None;
        for (s, id) in self.slot_shift.iter_mut().enumerate().skip(n) {
            let bits = p.shift[s].map(f64::to_bits);
            if let Some((b, k)) = last {
                if b == bits {
                    *id = k;
                    continue;
                }
            }
            *id = match distinct[..count].iter().position(|d| *d == bits) {
                Some(k) => k as u8,
                None if count < SHIFT_IDS => {
                    distinct[count] = bits;
                    count += 1;
                    (count - 1) as u8
                }
                None => {
                    fits = false;
                    0
                }
            };
            last = Some((bits, *id));
        }
        self.shift_table.clear();
        if fits {
            let shift = |k: usize| distinct[k].map(f64::from_bits);
            self.shift_table.resize(SHIFT_IDS * SHIFT_IDS, ZERO);
            for a in 0..count {
                for b in 0..count {
                    let (sa, sb) = (shift(a), shift(b));
                    self.shift_table[SHIFT_IDS * a + b] =
                        [sb[0] - sa[0], sb[1] - sa[1], sb[2] - sa[2]];
                }
            }
        }
    }
}

struct Grid<'a> {
    dims: [usize; 3],
    cell_start: &'a [u32],
    cell_slots: &'a [u32],
    cell_of: &'a [u32],
    binned: &'a Binned,
    /// The slots' list radii (those binned).
    radius: &'a [f64],
}

/// Entries past the last slot in the [`Binned`] arrays.
const BIN_PAD: usize = 3;

/// Shifted positions and radii of all slots in cell order (structure of arrays, so the
/// candidate test vectorises).
#[derive(Default, Debug)]
struct Binned {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    r: Vec<f64>,
}

/// [`full_rows_chunk`] compiled for AVX2 (same results: Rust never contracts `a * b + c`
/// into a fused multiply-add, so vector and scalar arithmetic round alike).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn full_rows_chunk_avx2(
    p: &Particles,
    grid: &Grid,
    skin: f64,
    range: std::ops::Range<usize>,
    buf: &mut ChunkRows,
    win: &mut [(u64, u32)],
) {
    full_rows_chunk(p, grid, skin, range, buf, win, Scan::Avx2)
}

/// [`full_rows_chunk`] with the AVX-512 candidate test ([`scan_avx512`]; same results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl")]
unsafe fn full_rows_chunk_avx512(
    p: &Particles,
    grid: &Grid,
    skin: f64,
    range: std::ops::Range<usize>,
    buf: &mut ChunkRows,
    win: &mut [(u64, u32)],
) {
    full_rows_chunk(p, grid, skin, range, buf, win, Scan::Avx512)
}

/// Which candidate test [`full_rows_chunk`] runs.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scan {
    Scalar,
    Avx2,
    Avx512,
}

struct RowsOut<'a> {
    lower_id: SharedMut<'a, u64>,
    owner: SharedMut<'a, u32>,
    partner: SharedMut<'a, u32>,
    partner_image: SharedMut<'a, u32>,
    partner_id: SharedMut<'a, u64>,
    history: SharedMut<'a, Vec3>,
    meff: SharedMut<'a, f64>,
    law: SharedMut<'a, u32>,
    cut_sq: SharedMut<'a, f64>,
    ghost: SharedMut<'a, bool>,
    shift_code: SharedMut<'a, u8>,
    slot_shift: &'a [u8],
}

struct OldRows<'a> {
    start: &'a [u32],
    id: &'a [u64],
    history: &'a [Vec3],
    ghost_rows: &'a [(u64, u32)],
    extra: &'a [(u64, u64, u32, Vec3)],
}

struct Lists<'a> {
    full_start: &'a [u32],
    lower_id: &'a [u64],
    pair_start: &'a [u32],
    partner: &'a [u32],
    sink_base: usize,
}

/// The full rows of the locals in `range`, one after the other in `win`: every slot
/// within `R_i + R_j + skin`, by id. The candidates of each of the nine rows of three
/// cells around the particle are contiguous in the binned arrays and tested without
/// branches. Sets `buf.overflow` (and stops) when the rows do not fit in `win`.
#[inline(always)]
fn full_rows_chunk(
    p: &Particles,
    grid: &Grid,
    skin: f64,
    range: std::ops::Range<usize>,
    buf: &mut ChunkRows,
    win: &mut [(u64, u32)],
    scan: Scan,
) {
    let dims = grid.dims;
    let b = grid.binned;
    buf.counts.clear();
    buf.higher.clear();
    buf.overflow = false;
    let mut len = 0usize;
    for i in range {
        let start = len;
        // images of locals own nothing (their source does); a ghost from another process
        // owns its pairs with higher-id locals (computed here too, with the same bits)
        let remote_owner = i >= p.n_local;
        if remote_owner && p.source[i] != NONE {
            buf.counts.push(0);
            buf.higher.push(0);
            continue;
        }
        let cell = grid.cell_of[i] as usize;
        let cx = cell % dims[0];
        let cy = (cell / dims[0]) % dims[1];
        let cz = cell / (dims[0] * dims[1]);
        let (idi, ri, fi) = (p.id[i], grid.radius[i], p.frozen[i]);
        let (x, sh) = (p.x[i], p.shift[i]);
        let xi = [x[0] + sh[0], x[1] + sh[1], x[2] + sh[2]];
        let mut hits = 0usize;
        for z in cz.saturating_sub(1)..(cz + 2).min(dims[2]) {
            for y in cy.saturating_sub(1)..(cy + 2).min(dims[1]) {
                let row = (z * dims[1] + y) * dims[0];
                let c0 = row + cx.saturating_sub(1);
                let c1 = row + (cx + 1).min(dims[0] - 1);
                let (s0, s1) = (
                    grid.cell_start[c0] as usize,
                    grid.cell_start[c1 + 1] as usize,
                );
                // (spare entries for the vector scans' compressed stores)
                if buf.hits.len() < hits + (s1 - s0) + SCAN_SPARE {
                    resize_roomy(&mut buf.hits, hits + (s1 - s0) + 64, 0);
                }
                // SAFETY: the features checked by the caller; room for the hits reserved
                // above.
                hits = unsafe { scan_run(scan, xi, ri, skin, b, s0, s1, &mut buf.hits, hits) };
            }
        }
        // every hit is written at the end and kept or not by the length (no branch on
        // the particle's own slot, frozen pairs or a remote owner's lower partners)
        if len + hits > win.len() {
            buf.overflow = true;
            return;
        }
        for &k in &buf.hits[..hits] {
            let j = grid.cell_slots[k as usize] as usize;
            let idj = p.id[j];
            let keep = (idj != idi)
                & !(fi & p.frozen[j])
                & (!remote_owner | ((j < p.n_local) & (idj > idi)));
            win[len] = (idj, j as u32);
            len += keep as usize;
        }
        match scan {
            // SAFETY: `Avx512` is chosen only where the CPU has AVX-512 F.
            #[cfg(target_arch = "x86_64")]
            Scan::Avx512 => unsafe { sort_row_avx512(&mut win[start..len], &mut buf.sort_scratch) },
            _ => sort_row(&mut win[start..len], &mut buf.sort_scratch),
        }
        let row = &win[start..len];
        buf.counts.push(row.len() as u32);
        // the owned pairs: the tail of partners with higher ids
        buf.higher
            .push((row.len() - row.partition_point(|e| e.0 < idi)) as u32);
    }
    buf.totals = (len as u32, buf.higher.iter().sum());
}

/// Runs of cells a search for a mover's candidates fetches ahead (more are scanned as
/// they come). The unit tests take 4, so that their searches go both ways.
#[cfg(not(test))]
const NEAR_RUNS: usize = 64;
#[cfg(test)]
const NEAR_RUNS: usize = 4;

/// Entries past the hits that the vector candidate tests may write (the AVX-512 test
/// stores eight indices a group).
const SCAN_SPARE: usize = 8;

/// The squared cut-off's relative margin of the candidate test.
const CUT_MARGIN: f64 = 1.0 + 1e-12;

/// The candidate test over binned slots `s0..s1` at vector level `scan` (all levels give
/// the same hits): the indices of the slots within `R_i + R_j + skin` of `xi` written from
/// `hits[n]` on, in order. Returns the new hit count.
///
/// # Safety
/// The CPU must have `scan`'s features; `hits` must have room for
/// `n + (s1 - s0) + SCAN_SPARE`
/// entries; `s1 <= ` the number of binned slots.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn scan_run(
    scan: Scan,
    xi: Vec3,
    ri: f64,
    skin: f64,
    b: &Binned,
    s0: usize,
    s1: usize,
    hits: &mut [u32],
    mut n: usize,
) -> usize {
    match scan {
        #[cfg(target_arch = "x86_64")]
        Scan::Avx512 => scan_avx512(xi, ri, skin, b, s0, s1, hits, n),
        #[cfg(target_arch = "x86_64")]
        Scan::Avx2 => scan_avx2(xi, ri, skin, b, s0, s1, hits, n),
        _ => {
            let (bx, by, bz, br) = (&b.x[s0..s1], &b.y[s0..s1], &b.z[s0..s1], &b.r[s0..s1]);
            for k in 0..bx.len() {
                // Shifted positions X = x + shift give |X_i - X_j|^2 with the same bits
                // from both sides (subtraction is antisymmetric), so rows stay symmetric;
                // the tiny margin keeps every pair the exact separation would accept.
                let (dx, dy, dz) = (xi[0] - bx[k], xi[1] - by[k], xi[2] - bz[k]);
                let cut = (ri + br[k]) + skin;
                let hit = dx * dx + dy * dy + dz * dz < cut * cut * CUT_MARGIN;
                hits[n] = (s0 + k) as u32;
                n += hit as usize;
            }
            n
        }
    }
}

/// The candidate test of [`full_rows_chunk`] over binned slots `s0..s1`, four at a time
/// in AVX2 lanes (the same operations, so the same bits), the indices of the hits
/// compress-stored to `hits[n..]`. Returns the new hit count. Reads up to three entries
/// past `s1` (the binned arrays are padded), whose lanes are masked off.
///
/// # Safety
/// AVX2; `hits` must have room for `n + (s1 - s0) + 4` entries; `s1 <= ` the number of
/// binned slots.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn scan_avx2(
    xi: Vec3,
    ri: f64,
    skin: f64,
    b: &Binned,
    s0: usize,
    s1: usize,
    hits: &mut [u32],
    mut n: usize,
) -> usize {
    use std::arch::x86_64::*;
    debug_assert!(hits.len() >= n + (s1 - s0) + 4 && b.x.len() >= s1 + BIN_PAD);
    let (x, y, z) = (
        _mm256_set1_pd(xi[0]),
        _mm256_set1_pd(xi[1]),
        _mm256_set1_pd(xi[2]),
    );
    let (r, sk, margin) = (
        _mm256_set1_pd(ri),
        _mm256_set1_pd(skin),
        _mm256_set1_pd(CUT_MARGIN),
    );
    let lanes = _mm_setr_epi32(0, 1, 2, 3);
    let mut k = s0;
    while k < s1 {
        let dx = _mm256_sub_pd(x, _mm256_loadu_pd(b.x.as_ptr().add(k)));
        let dy = _mm256_sub_pd(y, _mm256_loadu_pd(b.y.as_ptr().add(k)));
        let dz = _mm256_sub_pd(z, _mm256_loadu_pd(b.z.as_ptr().add(k)));
        let cut = _mm256_add_pd(_mm256_add_pd(r, _mm256_loadu_pd(b.r.as_ptr().add(k))), sk);
        let d2 = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
            _mm256_mul_pd(dz, dz),
        );
        let hit = _mm256_cmp_pd::<_CMP_LT_OQ>(d2, _mm256_mul_pd(_mm256_mul_pd(cut, cut), margin));
        let mut bits = _mm256_movemask_pd(hit) as usize;
        if s1 - k < 4 {
            bits &= (1 << (s1 - k)) - 1;
        }
        let idx = _mm_add_epi32(_mm_set1_epi32(k as i32), lanes);
        n += crate::simd::compress_store_u32(hits.as_mut_ptr().add(n), idx, bits);
        k += 4;
    }
    n
}

/// [`scan_avx2`] eight at a time in AVX-512 lanes, with masked loads (nothing past `s1`
/// is read) and the hits' indices compress-stored from the comparison's mask.
///
/// # Safety
/// AVX-512 F and VL; `hits` must have room for `n + (s1 - s0) + SCAN_SPARE` entries
/// (each group of eight stores eight indices, the hits first); `s1 <= ` the
/// number of binned slots.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2,avx512f,avx512vl")]
#[allow(clippy::too_many_arguments)]
unsafe fn scan_avx512(
    xi: Vec3,
    ri: f64,
    skin: f64,
    b: &Binned,
    s0: usize,
    s1: usize,
    hits: &mut [u32],
    mut n: usize,
) -> usize {
    use std::arch::x86_64::*;
    debug_assert!(hits.len() >= n + (s1 - s0) + SCAN_SPARE && b.x.len() >= s1);
    let (x, y, z) = (
        _mm512_set1_pd(xi[0]),
        _mm512_set1_pd(xi[1]),
        _mm512_set1_pd(xi[2]),
    );
    let (r, sk, margin) = (
        _mm512_set1_pd(ri),
        _mm512_set1_pd(skin),
        _mm512_set1_pd(CUT_MARGIN),
    );
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let mut k = s0;
    while k < s1 {
        let left = s1 - k;
        let m: __mmask8 = if left >= 8 { 0xff } else { (1u8 << left) - 1 };
        let dx = _mm512_sub_pd(x, _mm512_maskz_loadu_pd(m, b.x.as_ptr().add(k)));
        let dy = _mm512_sub_pd(y, _mm512_maskz_loadu_pd(m, b.y.as_ptr().add(k)));
        let dz = _mm512_sub_pd(z, _mm512_maskz_loadu_pd(m, b.z.as_ptr().add(k)));
        let cut = _mm512_add_pd(
            _mm512_add_pd(r, _mm512_maskz_loadu_pd(m, b.r.as_ptr().add(k))),
            sk,
        );
        let d2 = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
            _mm512_mul_pd(dz, dz),
        );
        let hit = _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(
            m,
            d2,
            _mm512_mul_pd(_mm512_mul_pd(cut, cut), margin),
        );
        let idx = _mm256_add_epi32(_mm256_set1_epi32(k as i32), lanes);
        // (compressed in a register and stored whole: a compress-store to memory is
        // several times slower)
        _mm256_storeu_si256(
            hits.as_mut_ptr().add(n) as *mut __m256i,
            _mm256_maskz_compress_epi32(hit, idx),
        );
        n += hit.count_ones() as usize;
        k += 8;
    }
    n
}

/// Copies a chunk's rows into the CSR arrays and fills its pairs, taking each pair's
/// history from the particle's previous row (matched by partner id).
///
/// # Safety
/// `range` must not overlap the range of any concurrent call.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
unsafe fn place_rows_chunk(
    p: &Particles,
    range: std::ops::Range<usize>,
    entries: &[(u64, u32)],
    full_start: &[u32],
    pair_start: &[u32],
    old: &OldRows,
    out: &RowsOut,
    n_types: usize,
) {
    let (fs, fe) = (
        full_start[range.start] as usize,
        full_start[range.end] as usize,
    );
    let (ps, pe) = (
        pair_start[range.start] as usize,
        pair_start[range.end] as usize,
    );
    let lid = out.lower_id.range(fs - ps, fe - pe);
    let (own, par, pid, hist) = (
        out.owner.range(ps, pe),
        out.partner.range(ps, pe),
        out.partner_id.range(ps, pe),
        out.history.range(ps, pe),
    );
    let img = out.partner_image.range(ps, pe);
    let (meff, law, cut_sq, ghost, code) = (
        out.meff.range(ps, pe),
        out.law.range(ps, pe),
        out.cut_sq.range(ps, pe),
        out.ghost.range(ps, pe),
        out.shift_code.range(ps, pe),
    );
    // (a scratch row for the histories of ghosts and newcomers, one a thread, kept: no
    // allocation once it has room)
    thread_local! {
        static MERGED: std::cell::RefCell<Vec<(u64, Vec3)>> =
            const { std::cell::RefCell::new(Vec::new()) };
    }
    MERGED.with_borrow_mut(|merged| {
        for i in range {
            let (rs, re) = (full_start[i] as usize - fs, full_start[i + 1] as usize - fs);
            let (qs, qe) = (pair_start[i] as usize - ps, pair_start[i + 1] as usize - ps);
            let tail = re - (qe - qs);
            // the lower-id partners' ids (the head of the row; its tail is the pairs')
            for (d, e) in lid[rs - qs..tail - qs].iter_mut().zip(&entries[rs..tail]) {
                *d = e.0;
            }
            // where this owner's histories are: its row of the previous build (a local that
            // stayed), and for others every old row under its id (a ghost and its images) and
            // rows handed over (migrants, restores), merged
            let prev = if i < p.n_local { p.prev_row[i] } else { NONE };
            let (mut os, oe) = if prev != NONE && (prev as usize + 1) < old.start.len() {
                (
                    old.start[prev as usize] as usize,
                    old.start[prev as usize + 1] as usize,
                )
            } else {
                (0, 0)
            };
            merged.clear();
            if qe > qs && (i >= p.n_local || prev == NONE) {
                let id = p.id[i];
                let first = old.ghost_rows.partition_point(|e| e.0 < id);
                for &(_, r) in old.ghost_rows[first..].iter().take_while(|e| e.0 == id) {
                    let (a, b) = (
                        old.start[r as usize] as usize,
                        old.start[r as usize + 1] as usize,
                    );
                    merged.extend((a..b).map(|k| (old.id[k], old.history[k])));
                }
                let first = old.extra.partition_point(|e| e.0 < id);
                merged.extend(
                    old.extra[first..]
                        .iter()
                        .take_while(|e| e.0 == id)
                        .map(|e| (e.1, e.3)),
                );
                merged.sort_by_key(|e| e.0);
            }
            let extra: &[(u64, Vec3)] = merged;
            let mut xs = 0usize;
            for (q, k) in (qs..qe).zip(tail..re) {
                own[q] = i as u32;
                let (idk, slot) = entries[k];
                par[q] = p.data_slot(slot as usize) as u32;
                img[q] = slot;
                pid[q] = idk;
                while os < oe && old.id[os] < idk {
                    os += 1;
                }
                while xs < extra.len() && extra[xs].0 < idk {
                    xs += 1;
                }
                hist[q] = if os < oe && old.id[os] == idk {
                    old.history[os]
                } else if xs < extra.len() && extra[xs].0 == idk {
                    extra[xs].1
                } else {
                    ZERO
                };
                let j = slot as usize;
                let (radi, radj) = (p.radius[i], p.radius[j]);
                let is_ghost = i >= p.n_local || j >= p.n_local;
                meff[q] =
                    crate::contact::effective_mass(p.mass[i], p.mass[j], p.frozen[i], p.frozen[j]);
                law[q] = (p.kind[i] as usize * n_types + p.kind[j] as usize) as u32;
                let radsum = radi + radj;
                cut_sq[q] = radsum * radsum;
                ghost[q] = is_ghost;
                code[q] = if is_ghost {
                    (SHIFT_IDS as u8) * out.slot_shift[i] + out.slot_shift[j]
                } else {
                    0
                };
            }
        }
    });
}

/// How [`partner_pos_chunk`] counts the smaller ids of a row.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Count {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The number of ids in `ids` below `key`, without a branch on the values or, for up to
/// eight ids with AVX-512, on the length (one masked load and compare): rows are short and
/// their lengths vary, which a search or a loop over the row mispredicts at every pair.
#[inline(always)]
fn count_below(ids: &[u64], key: u64, how: Count) -> usize {
    #[cfg(target_arch = "x86_64")]
    if how == Count::Avx512 {
        use std::arch::x86_64::*;
        let (mut n, mut k) = (0usize, 0usize);
        // SAFETY: the caller (`partner_pos_chunk_avx512`) runs with AVX-512 F; the masked
        // loads read only ids of the slice.
        unsafe {
            let keyv = _mm512_set1_epi64(key as i64);
            loop {
                let left = ids.len() - k;
                let m: __mmask8 = if left >= 8 { 0xff } else { (1u8 << left) - 1 };
                let v = _mm512_maskz_loadu_epi64(m, ids.as_ptr().add(k) as *const i64);
                n += _mm512_mask_cmplt_epu64_mask(m, v, keyv).count_ones() as usize;
                k += 8;
                if k >= ids.len() {
                    return n;
                }
            }
        }
    }
    ids.iter().map(|&id| (id < key) as usize).sum()
}

/// [`partner_pos_chunk`] with AVX-512 counts (same results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl")]
unsafe fn partner_pos_chunk_avx512(
    p: &Particles,
    range: std::ops::Range<usize>,
    l: &Lists,
    out: &mut [u32],
) {
    partner_pos_chunk(p, range, l, out, Count::Avx512)
}

/// For the pairs owned by the locals in `range`: the index in `lower_force` of the owner
/// among its partner's lower-id partners (sorted by id, so its place is the count of
/// smaller ids there).
#[inline(always)]
fn partner_pos_chunk(
    p: &Particles,
    range: std::ops::Range<usize>,
    l: &Lists,
    out: &mut [u32],
    how: Count,
) {
    let ps = l.pair_start[range.start] as usize;
    for i in range {
        let idi = p.id[i];
        for q in l.pair_start[i] as usize..l.pair_start[i + 1] as usize {
            // the partner's local copy (a ghost's source)
            let j = p.source[l.partner[q] as usize];
            if j == NONE {
                // the partner lives on another process, which computes this pair too
                out[q - ps] = (l.sink_base + q) as u32;
                continue;
            }
            let j = j as usize;
            let (ls, le) = (
                (l.full_start[j] - l.pair_start[j]) as usize,
                (l.full_start[j + 1] - l.pair_start[j + 1]) as usize,
            );
            let row = &l.lower_id[ls..le];
            let pos = count_below(row, idi, how);
            assert!(row.get(pos) == Some(&idi), "neighbour rows are symmetric");
            out[q - ps] = (ls + pos) as u32;
        }
    }
}

/// Adds the periodic ghosts of the slots present (locals and ghosts from other
/// processes; clear the ghosts first): every particle within `halo` of a periodic
/// face is copied to the other side, axis after axis (so edges and corners get their
/// images too, from the ghosts of the earlier axes).
pub fn build_periodic_ghosts(
    p: &mut Particles,
    lo: Vec3,
    hi: Vec3,
    periodic: [bool; 3],
    halo: f64,
) {
    for a in 0..3 {
        if !periodic[a] {
            continue;
        }
        p.push_images(a, lo[a], hi[a], halo);
    }
}

#[cfg(test)]
mod tests {
    /// Histories handed over are found by owner at the build, sorted by partner, and of a
    /// pair handed over twice (a migrant's rows from two processes, a restore and a
    /// migration) the first is kept, whatever order the owners came in.
    #[test]
    fn handed_over_histories_keep_the_first_of_a_pair_sorted_by_owner_and_partner() {
        let mut nl = super::NeighborList::new(0.01);
        nl.hand_over(7, 9, [1.0, 0.0, 0.0]);
        nl.hand_over(3, 5, [2.0, 0.0, 0.0]);
        nl.hand_over(7, 4, [3.0, 0.0, 0.0]);
        nl.hand_over(7, 9, [4.0, 0.0, 0.0]);
        nl.hand_over(3, 5, [5.0, 0.0, 0.0]);
        nl.settle_handed();
        let got: Vec<(u64, u64, f64)> = nl
            .extra_history
            .iter()
            .map(|e| (e.0, e.1, e.3[0]))
            .collect();
        assert_eq!(got, [(3, 5, 2.0), (7, 4, 3.0), (7, 9, 1.0)]);
        // settled again (a build after a restore that handed nothing more): unchanged;
        // one handed over after the settling comes after the kept ones
        nl.settle_handed();
        assert_eq!(nl.extra_history.len(), 3);
        assert_eq!(nl.extra_history[2].3[0], 1.0);
        let mut nl = super::NeighborList::new(0.01);
        for h in [1.0, 2.0, 3.0] {
            nl.hand_over(1, 2, [h, 0.0, 0.0]);
        }
        nl.hand_over(4, 5, [4.0, 0.0, 0.0]);
        nl.settle_handed();
        nl.hand_over(4, 5, [5.0, 0.0, 0.0]);
        nl.settle_handed();
        assert_eq!(nl.extra_history.len(), 2);
        assert_eq!(nl.extra_history[1].3[0], 4.0);
        // many, in a scrambled order (past the sort's small-slice path)
        let mut nl = super::NeighborList::new(0.01);
        let mut first = std::collections::BTreeMap::new();
        for k in 0..300u64 {
            let (o, q) = ((k * 37) % 11, (k * 13) % 7 + 20);
            nl.hand_over(o, q, [k as f64, 0.0, 0.0]);
            first.entry((o, q)).or_insert(k as f64);
        }
        nl.settle_handed();
        let got: Vec<((u64, u64), f64)> = nl
            .extra_history
            .iter()
            .map(|e| ((e.0, e.1), e.3[0]))
            .collect();
        assert_eq!(got, first.into_iter().collect::<Vec<_>>());
    }

    /// A mover's clearance is the smallest surface gap to its slots less the margin, and
    /// `None` once one touches or a distance is NaN (the pair kernel's test).
    #[test]
    fn clearance_is_the_smallest_gap_or_none_when_touching() {
        use crate::particles::{ParticleInit, Particles};
        let mut p = Particles::new(0);
        for (id, x) in [0.0, 0.12, 0.3, 0.0999].into_iter().enumerate() {
            p.push(&ParticleInit {
                id: id as u64 + 1,
                kind: 0,
                radius: 0.05,
                mass: 1.0,
                x: [x, 0.0, 0.0],
                v: [0.0; 3],
                omega: [0.0; 3],
                frozen: false,
            });
        }
        let nl = super::NeighborList::default();
        let g = nl.clearance(&p, 0, &[2, 1]).unwrap();
        let want = 0.02 - 0.1 * crate::skin_check::CLEARANCE_MARGIN;
        assert!((g - want).abs() < 1e-15, "{g}");
        assert!(g < 0.02);
        assert_eq!(nl.clearance(&p, 0, &[]), Some(f64::INFINITY));
        assert_eq!(nl.clearance(&p, 0, &[1, 3]), None);
        p.x[2][1] = f64::NAN;
        assert_eq!(nl.clearance(&p, 0, &[2]), None);
    }

    /// The AVX-512 rank sort orders rows of every length as the scalar sort does (ids of
    /// a row are distinct; their slots ride along).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_row_sort_is_the_scalar_sort() {
        if !(is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512vl")) {
            return;
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut scratch = Vec::new();
        for len in 0..=20usize {
            for _ in 0..50 {
                let mut row: Vec<(u64, u32)> = Vec::new();
                while row.len() < len {
                    // ids from a small range (close values) or anywhere, kept distinct
                    let id = if next() % 2 == 0 {
                        next() % 64
                    } else {
                        next() >> 1
                    };
                    if !row.iter().any(|e| e.0 == id) {
                        row.push((id, next() as u32));
                    }
                }
                let mut want = row.clone();
                want.sort_by_key(|e| e.0);
                let mut got = row.clone();
                // SAFETY: the CPU has AVX-512 F and VL (checked above).
                unsafe { super::sort_row_avx512(&mut got, &mut scratch) };
                assert_eq!(got, want, "length {len}");
                let mut scalar = row;
                super::sort_row(&mut scalar, &mut scratch);
                assert_eq!(scalar, want, "length {len}");
            }
        }
    }
}
