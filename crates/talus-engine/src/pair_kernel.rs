//! The pair kernel: contact forces of the half list, one chunk of owners at a time.
//!
//! # Passes
//! 1. **Contact test** ([`find_touching`]), branch-free, over every pair of the chunk's
//!    rows (four at a time with AVX2, `find_touching_avx2`): the separation and
//!    `|d|^2` of each pair are written at the end of the chunk's [`Touching`] list,
//!    whose length grows by one when the pair touches, so that pass 2 neither searches
//!    nor recomputes them. A pair
//!    that is apart has zero history and a zero force entry (LAMMPS resets the shear
//!    history of a pair that stops touching); those zeroes are only written when the
//!    pair may hold something else (it touched at the last evaluation, or the lists were
//!    rebuilt since), which makes the common "still apart" case a store-free, well
//!    predicted path.
//! 2. **Contact law** for the touching pairs, in row order. With AVX2, four pairs at a
//!    time, two such groups computed together (`contact_compute2_avx2`) and scattered
//!    in order (`contact_scatter_avx2`); otherwise, for the last pairs of a chunk, and for
//!    groups that mix in a law without history, one at a time ([`contact_scalar`]).
//!    Both compute every quantity with the same IEEE operations in the same order (the
//!    lanes of a vector operation round exactly like scalar operations, and Rust never
//!    fuses a multiply and an add), so they give the same bits.
//!
//! Each owner's force and torque are summed over its row in id order, and every pair's
//! `(F, t)` is written to `lower` for its partner, as before.

use crate::contact::{ContactGeometry, ContactModel};
use crate::neighbor::PairForce;
use crate::shared::SharedMut;
use crate::simulation::{worse_overlap, ContactTable, StepStats};
use crate::vec3::{Vec3, ZERO};

/// How many touching pairs ahead pass 2 prefetches partner states.
const AHEAD: usize = 8;

/// How many pairs ahead pass 1 prefetches partner positions.
const AHEAD_TEST: usize = 32;

/// The pair lists the kernel reads.
pub(crate) struct Rows<'a> {
    pub pair_start: &'a [u32],
    pub partner: &'a [u32],
    pub partner_image: &'a [u32],
    pub partner_id: &'a [u64],
    pub meff: &'a [f64],
    pub law: &'a [u32],
    pub partner_pos: &'a [u32],
    pub owner: &'a [u32],
    pub cut_sq: &'a [f64],
    pub ghost: &'a [bool],
    pub shift_code: &'a [u8],
    pub shift_table: &'a [Vec3],
    /// Per chunk of partner slots: what a pair adds to `partner_pos` to find its force
    /// entry in this loop (`crate::entries`).
    pub entry_off: &'a [std::sync::atomic::AtomicU32],
}

impl Rows<'_> {
    /// Index in `lower` of pair `q`'s force entry in this loop, `j` its partner's slot.
    #[inline(always)]
    pub(crate) fn entry(&self, q: usize, j: usize) -> usize {
        let off = self.entry_off[j >> crate::entries::CHUNK_SHIFT]
            .load(std::sync::atomic::Ordering::Relaxed);
        self.partner_pos[q] as usize + off as usize
    }
}

/// The particle state the kernel reads.
pub(crate) struct KernelView<'a> {
    pub x: &'a [Vec3],
    pub radius: &'a [f64],
    pub v: &'a [Vec3],
    pub omega: &'a [Vec3],
    pub shift: &'a [Vec3],
    pub id: &'a [u64],
}

/// What pass 2 reads besides the touching pairs: the state, the laws, the lists, the
/// chunk's first owner and the step's flags.
pub(crate) struct Chunk<'a> {
    p: &'a KernelView<'a>,
    table: &'a ContactTable,
    rows: &'a Rows<'a>,
    first: usize,
    update: bool,
    dt: f64,
}

/// What pass 2 writes: the chunk's pair histories, its pairs' force entries (in the
/// partners' rows), the owners' sums and the chunk's statistics.
pub(crate) struct Sums<'a, 'b> {
    hist: &'a mut [Vec3],
    lower: &'a SharedMut<'b, PairForce>,
    fc: &'a mut [Vec3],
    tc: &'a mut [Vec3],
    st: &'a mut StepStats,
    worst: &'a mut f64,
}

/// The fields of [`Sums`], reborrowed.
type SumsParts<'s, 'b> = (
    &'s mut [Vec3],
    &'s SharedMut<'b, PairForce>,
    &'s mut [Vec3],
    &'s mut [Vec3],
    &'s mut StepStats,
    &'s mut f64,
);

impl<'b> Sums<'_, 'b> {
    /// The fields, reborrowed: histories, force entries, force and torque sums,
    /// statistics, largest overlap so far.
    #[inline(always)]
    fn parts(&mut self) -> SumsParts<'_, 'b> {
        (
            &mut *self.hist,
            self.lower,
            &mut *self.fc,
            &mut *self.tc,
            &mut *self.st,
            &mut *self.worst,
        )
    }
}

/// The touching pairs of one chunk found by pass 1, in row order (structure of arrays,
/// so that pass 2 loads four pairs' separations with one vector load each): a window of
/// a [`TouchingStore`], room for the chunk's pairs and four spare entries.
pub(crate) struct Touching<'a> {
    /// Pair index.
    q: &'a mut [u32],
    /// Owner, relative to the chunk's first particle.
    k: &'a mut [u32],
    /// Partner slot (saves pass 2 a gather that its other gathers would wait for).
    j: &'a mut [u32],
    /// Canonical separation, components.
    dx: &'a mut [f64],
    dy: &'a mut [f64],
    dz: &'a mut [f64],
    /// `|d|^2`.
    rsq: &'a mut [f64],
}

/// Storage of the [`Touching`] pairs of one chunk at a time (one store per thread, reused
/// from chunk to chunk, so that it stays in the caches; it grows to the largest chunk
/// with some headroom, and the step loop does not allocate once it has settled). Every
/// entry read is written first.
#[derive(Default, Debug)]
pub(crate) struct TouchingStore {
    q: Vec<u32>,
    k: Vec<u32>,
    j: Vec<u32>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    dz: Vec<f64>,
    rsq: Vec<f64>,
}

impl TouchingStore {
    /// Room for windows of `n` entries (with a quarter more when it must grow).
    pub(crate) fn make_room(&mut self, n: usize) {
        if self.q.len() < n {
            let n = n + n / 4 + 64;
            self.q.resize(n, 0);
            self.k.resize(n, 0);
            self.j.resize(n, 0);
            self.dx.resize(n, 0.0);
            self.dy.resize(n, 0.0);
            self.dz.resize(n, 0.0);
            self.rsq.resize(n, 0.0);
        }
    }

    /// A window of `n` entries (the store grows to hold them).
    pub(crate) fn window(&mut self, n: usize) -> Touching<'_> {
        self.make_room(n);
        Touching {
            q: &mut self.q[..n],
            k: &mut self.k[..n],
            j: &mut self.j[..n],
            dx: &mut self.dx[..n],
            dy: &mut self.dy[..n],
            dz: &mut self.dz[..n],
            rsq: &mut self.rsq[..n],
        }
    }
}

/// Pair kernel over the rows of one chunk of owners (`first..first + fc.len()`): for each
/// owner, the force and torque of its higher-id partners summed in id order into `fc`,
/// `tc`, and every pair's `(F, t)` written to `lower` for its partner. `hist` and `live`
/// are the chunk's pairs' histories and "may be nonzero" flags; `zeroed`: `fc` and `tc`
/// hold zeros already (else they are zeroed first). Returns the chunk's contact count and
/// largest overlap.
///
/// # Safety
/// `lower` entries of this chunk's pairs must not be written by any concurrent call.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn pair_rows_chunk(
    p: &KernelView,
    table: &ContactTable,
    rows: &Rows,
    first: usize,
    hist: &mut [Vec3],
    live: &mut [bool],
    lower: &SharedMut<PairForce>,
    fc: &mut [Vec3],
    tc: &mut [Vec3],
    t: &mut Touching<'_>,
    update: bool,
    dt: f64,
    zeroed: bool,
) -> StepStats {
    let mut st = StepStats::none();
    // (the gathers index with 32-bit offsets: 3 per slot, 1 per pair)
    let level = if p.x.len() < (i32::MAX / 3) as usize && rows.meff.len() < i32::MAX as usize {
        crate::simd::level()
    } else {
        crate::simd::Level::Scalar
    };
    if !zeroed {
        fc.fill(ZERO);
        tc.fill(ZERO);
    }
    let n_touch = find_touching(p, rows, first, hist, live, lower, t, level);
    let mut worst = 0.0f64;
    let c = Chunk {
        p,
        table,
        rows,
        first,
        update,
        dt,
    };
    let mut out = Sums {
        hist,
        lower,
        fc,
        tc,
        st: &mut st,
        worst: &mut worst,
    };
    #[allow(unused_mut)]
    let mut m = 0usize;
    #[cfg(target_arch = "x86_64")]
    match level {
        crate::simd::Level::Avx512 => m = avx512::contacts_avx2(&c, t, n_touch, &mut out),
        crate::simd::Level::Avx2 => m = avx2::contacts_avx2(&c, t, n_touch, &mut out),
        crate::simd::Level::Scalar => {}
    }
    for l in m..n_touch {
        contact_scalar(&c, t, l, &mut out);
    }
    st.contacts = n_touch;
    st
}

/// Pass 1: finds the touching pairs (into `t`, returning their number) and zeroes history
/// and force of pairs apart that may hold something else.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn find_touching(
    p: &KernelView,
    rows: &Rows,
    first: usize,
    hist: &mut [Vec3],
    live: &mut [bool],
    lower: &SharedMut<PairForce>,
    t: &mut Touching<'_>,
    level: crate::simd::Level,
) -> usize {
    let p0 = rows.pair_start[first] as usize;
    let p1 = p0 + hist.len();
    // four spare entries: pairs are written at the end of the list whether they touch
    // or not, four at a time by the vector version
    debug_assert!(t.q.len() >= p1 - p0 + 4);
    let mut q = p0;
    let mut n = 0usize;
    #[cfg(target_arch = "x86_64")]
    match level {
        crate::simd::Level::Avx512 => {
            (q, n) = avx512::find_touching_avx2(p, rows, first, p0, p1, hist, live, lower, t)
        }
        crate::simd::Level::Avx2 => {
            (q, n) = avx2::find_touching_avx2(p, rows, first, p0, p1, hist, live, lower, t)
        }
        crate::simd::Level::Scalar => {}
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = level;
    while q < p1 {
        n += test_pair(p, rows, first, p0, q, n, hist, live, lower, t) as usize;
        q += 1;
    }
    n
}

/// The contact test of pair `q`: writes it at entry `n` of `t` and returns whether it
/// touches (entry `n` is then kept); zeroes the history and force of a pair apart that
/// may hold something else.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn test_pair(
    p: &KernelView,
    rows: &Rows,
    first: usize,
    p0: usize,
    q: usize,
    n: usize,
    hist: &mut [Vec3],
    live: &mut [bool],
    lower: &SharedMut<PairForce>,
    t: &mut Touching<'_>,
) -> bool {
    let i = rows.owner[q] as usize;
    let j = rows.partner[q];
    let dx = pair_separation(
        p,
        i,
        j as usize,
        rows.partner_image[q] as usize,
        rows.ghost[q],
    );
    let rsq = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
    t.q[n] = q as u32;
    t.k[n] = (i - first) as u32;
    t.j[n] = j;
    t.dx[n] = dx[0];
    t.dy[n] = dx[1];
    t.dz[n] = dx[2];
    t.rsq[n] = rsq;
    // `cut_sq` is `radsum * radsum`, computed at the build
    let hit = rsq < rows.cut_sq[q];
    let h = q - p0;
    if !hit && live[h] {
        hist[h] = ZERO;
        // (at the pair's place in the lists' layout, whatever place its entries have in
        // this loop: `crate::entries`)
        *lower.get_mut(rows.partner_pos[q] as usize) = PairForce::default();
    }
    live[h] = hit;
    hit
}

/// The canonical separation of a pair whose owner `i` has the lower id:
/// `(x_i - x_j) - (s_j - s_i)`, the shift term skipped (exactly) when both are locals;
/// the partner's state is at slot `j`, its shift at its own slot `image`.
#[inline(always)]
fn pair_separation(p: &KernelView, i: usize, j: usize, image: usize, ghost: bool) -> Vec3 {
    let (xi, xj) = (p.x[i], p.x[j]);
    let dx = [xi[0] - xj[0], xi[1] - xj[1], xi[2] - xj[2]];
    if ghost {
        let (si, sj) = (p.shift[i], p.shift[image]);
        [
            dx[0] - (sj[0] - si[0]),
            dx[1] - (sj[1] - si[1]),
            dx[2] - (sj[2] - si[2]),
        ]
    } else {
        dx
    }
}

/// Pass 2 for touching pair `m` of `t`, one pair at a time.
#[inline(always)]
unsafe fn contact_scalar(c: &Chunk, t: &Touching<'_>, m: usize, out: &mut Sums) {
    let Chunk {
        p,
        table,
        rows,
        first,
        update,
        dt,
    } = *c;
    let (hist, lower, fc, tc, st, worst) = out.parts();
    let q = t.q[m] as usize;
    let k = t.k[m] as usize;
    let p0 = rows.pair_start[first] as usize;
    let i = first + k;
    let j = rows.partner[q] as usize;
    // the owner has the lower id: this is the canonical separation
    let dx = [t.dx[m], t.dy[m], t.dz[m]];
    let rsq = t.rsq[m];
    let (radi, radj) = (p.radius[i], p.radius[j]);
    let radsum = radi + radj;
    let g = ContactGeometry::pair(
        dx,
        rsq,
        radsum,
        p.v[i],
        p.v[j],
        p.omega[i],
        p.omega[j],
        radi,
        radj,
        rows.meff[q],
    );
    let params = &table.params[rows.law[q] as usize];
    let polyhertz = match params.model {
        // LAMMPS: sqrt((radsum - r) * radi * radj / radsum)
        ContactModel::HertzHistory => (g.overlap * radi * radj / radsum).sqrt(),
        _ => 1.0,
    };
    let (f, tq) = params.force(&g, polyhertz, &mut hist[q - p0], update, dt);
    fc[k] = [fc[k][0] + f[0], fc[k][1] + f[1], fc[k][2] + f[2]];
    tc[k] = [
        tc[k][0] - radi * tq[0],
        tc[k][1] - radi * tq[1],
        tc[k][2] - radi * tq[2],
    ];
    *lower.get_mut(rows.entry(q, j)) = PairForce {
        force: f,
        torque: tq,
    };
    track_overlap(p, rows, st, worst, g.overlap, radi, radj, i, q);
}

/// Keeps the largest overlap relative to the smaller diameter, without a division per
/// contact.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn track_overlap(
    p: &KernelView,
    rows: &Rows,
    st: &mut StepStats,
    worst: &mut f64,
    overlap: f64,
    radi: f64,
    radj: f64,
    i: usize,
    q: usize,
) {
    if overlap > *worst * 2.0 * radi.min(radj) || overlap.is_nan() {
        let frac = overlap / (2.0 * radi.min(radj));
        *worst = worst.max(frac);
        worse_overlap(st, frac, (p.id[i], rows.partner_id[q]));
    }
}

/// The vector kernels with AVX2 (`pair_kernel_avx.rs`).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    macro_rules! simd_fn {
        ($($t:tt)*) => {
            #[target_feature(enable = "avx2")]
            $($t)*
        };
    }
    include!("pair_kernel_avx.rs");
}

/// The same kernels compiled with AVX-512 F and VL as well: the same 256-bit operations
/// with 32 vector registers (fewer spills), so the same bits.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::*;
    macro_rules! simd_fn {
        ($($t:tt)*) => {
            #[target_feature(enable = "avx2,avx512f,avx512vl")]
            $($t)*
        };
    }
    include!("pair_kernel_avx.rs");
}
