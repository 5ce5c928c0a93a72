//! When the Verlet lists must be rebuilt.
//!
//! A list built with skin `s` holds every pair whose separation at the build was below
//! `R_i + R_j + s`. A pair left out can touch later only if the two particles' displacements
//! since the build, `D_i` and `D_j`, differ by at least `s`, since the separation changes by
//! at most `|D_i - D_j|`.
//!
//! * [`NeighborCheck::Lammps`] bounds `|D_i - D_j| <= 2 max |D|`: the lists are rebuilt as
//!   soon as any particle has moved more than `s / 2` (LAMMPS `neigh_modify check yes`).
//! * [`NeighborCheck::Relative`] bounds `|D_i - D_j|` by region. Space is cut into a fixed
//!   lattice of cells of edge at least `P = 2 R_max + 2 s`, each particle placed by its
//!   position at the build. Two particles whose cells are not adjacent were at least `P`
//!   apart and cannot touch while every displacement stays below `s`. For two particles in
//!   adjacent cells (or one cell), `|D_i - D_j|` is bounded by the boxes that hold the
//!   displacements of their cells. The lists stand while `max |D| < s` and every pair of
//!   neighbouring cells (of the 27 around each cell, a cell with itself included) is
//!   settled below `s`: by the largest displacement of the one plus that of the other (or
//!   of all particles), or else by their two boxes. A fast particle surrounded by
//!   particles moving alike (a falling stream) then no longer forces a rebuild at `s / 2`;
//!   the lists hold every contact either way.
//!
//! Both rules hold every contact, so forces do not depend on the rule; positions are
//! wrapped into a periodic box and particles inserted, deleted or sorted at builds only,
//! so the bits of a run do follow the schedule of its builds. The decision is a function
//! of the positions of all particles only (boxes are exact minima and maxima, merged across
//! processes), so it does not depend on the number of threads or processes.

use crate::comm::{Comm, Reader, Writer};
use crate::domain::Domain;
use crate::shared::{cell_index, count_in_parts, reserve_roomy, resize_roomy, SharedMut};
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// How a step decides that the neighbour lists must be rebuilt.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NeighborCheck {
    /// Rebuild when two particles near each other may have closed the skin between them
    /// (see the module documentation).
    #[default]
    Relative,
    /// Rebuild when any particle has moved more than half the skin (LAMMPS
    /// `neigh_modify check yes`).
    Lammps,
}

/// Most lattice cells; a coarser lattice (still valid) is used beyond.
const MAX_CELLS: usize = 1 << 21;

/// Relative margin taken off the skin in the comparisons, against rounding.
const MARGIN: f64 = 1.0 - 1e-9;

/// The displacements of one cell's particles: their box and largest length.
#[derive(Clone, Copy, Debug)]
struct CellBox {
    lo: Vec3,
    hi: Vec3,
    reach: f64,
}

const EMPTY: CellBox = CellBox {
    lo: [f64::INFINITY; 3],
    hi: [f64::NEG_INFINITY; 3],
    reach: 0.0,
};

impl CellBox {
    #[inline(always)]
    fn merge(&mut self, o: &CellBox) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(o.lo[a]);
            self.hi[a] = self.hi[a].max(o.hi[a]);
        }
        self.reach = self.reach.max(o.reach);
    }
}

/// `a < b`, false when either is NaN (a NaN displacement rebuilds).
#[inline(always)]
fn below(a: f64, b: f64) -> bool {
    a < b
}

/// Most cells remembered as having failed.
const MAX_SUSPECTS: usize = 16;

/// Cells per parallel task of the check.
const CELLS_PER_TASK: usize = 128;

/// The lattice and per-cell displacement boxes of [`NeighborCheck::Relative`].
#[derive(Debug, Default)]
pub struct SkinCheck {
    dims: [usize; 3],
    /// The step of the cell number along each axis, in `shared::axes_fewest_first` order
    /// (as the neighbour grid's cells, by which the particles are sorted).
    stride: [usize; 3],
    periodic: [bool; 3],
    /// The skin, which is also the largest displacement allowed anywhere (cells two apart
    /// are `2 R_max + 2 skin` apart).
    skin: f64,
    /// Lattice cell of each local at the last build (scratch of the build).
    cell: Vec<u32>,
    /// Per part of the locals, its count and then its next place in each cell (scratch of
    /// the build).
    part_counts: Vec<Vec<u32>>,
    /// Cells holding a local, increasing.
    used: Vec<u32>,
    /// Where each used cell's locals start in `order` (`used.len() + 1` entries).
    first: Vec<u32>,
    /// The locals by cell.
    order: Vec<u32>,
    /// Positions at the build, in `order`.
    x_build: Vec<Vec3>,
    /// Box of every lattice cell (empty where no particle is).
    boxes: Vec<CellBox>,
    /// Used cells near a cut between the slabs of two processes (whose boxes are merged).
    band: Vec<u32>,
    /// Cells that only the boxes of other processes filled.
    merged: Vec<u32>,
    /// Cells that failed recent checks, tried first.
    suspects: Vec<u32>,
    /// Checks made.
    pub checks: u64,
    /// Checks that kept the lists (builds saved against the LAMMPS rule).
    pub kept: u64,
    /// Checks that failed because some particle had moved a whole skin.
    pub failed_far: u64,
    /// Checks that failed on a cell that had failed before (retested first).
    pub failed_suspect: u64,
    /// Seconds spent in the checks.
    pub seconds: f64,
}

impl SkinCheck {
    /// Places the locals at positions `x_build` (those of the build just made) on the
    /// lattice of `domain` for radius `r_max` and skin `skin`. With several processes,
    /// `cuts` gives the axis and the cuts of their slabs.
    pub fn at_build(
        &mut self,
        domain: &Domain,
        x_build: &[Vec3],
        r_max: f64,
        skin: f64,
        cuts: Option<(usize, &[f64])>,
    ) {
        self.skin = skin;
        self.periodic = domain.periodic;
        let want = (2.0 * r_max + 2.0 * skin) * (1.0 + 1e-9) + 1e-300;
        let len = domain.length();
        let mut pitch_min = want;
        let dims = loop {
            let d = [0, 1, 2].map(|a| {
                if len[a].is_finite() && len[a] > 0.0 {
                    ((len[a] / pitch_min).floor() as usize).clamp(1, MAX_CELLS)
                } else {
                    1
                }
            });
            if d[0] * d[1] * d[2] <= MAX_CELLS {
                break d;
            }
            pitch_min *= 1.26;
        };
        self.dims = dims;
        let axes = crate::shared::axes_fewest_first(dims);
        self.stride[axes[0]] = 1;
        self.stride[axes[1]] = dims[axes[0]];
        self.stride[axes[2]] = dims[axes[0]] * dims[axes[1]];
        let stride = self.stride;
        // each axis's pitch tiles the box exactly (at least `want`, so that cells two apart
        // are `want` apart; on a periodic axis also across the boundary)
        let pitch = [0, 1, 2].map(|a| len[a] / dims[a] as f64);
        // (products with the reciprocals: a cell boundary moves by far less than the
        // pitch's margin over `want`)
        let inv = pitch.map(|p| 1.0 / p);
        let lo = domain.lo;
        let ncell = dims[0] * dims[1] * dims[2];
        self.cell.clear();
        resize_roomy(&mut self.cell, x_build.len(), 0);
        {
            let cells = SharedMut::new(&mut self.cell);
            crate::awake::for_each_block(x_build.len(), crate::neighbor::BLOCK, |r| {
                // SAFETY: every block writes its own locals.
                let out = unsafe { cells.range(r.start, r.end) };
                for (out, x) in out.iter_mut().zip(&x_build[r]) {
                    let mut idx = [0usize; 3];
                    for a in 0..3 {
                        // (outside a bounded axis: the edge cell, which only merges more
                        // displacements into its box)
                        idx[a] = cell_index((x[a] - lo[a]) * inv[a], dims[a]);
                    }
                    *out = (idx[0] * stride[0] + idx[1] * stride[1] + idx[2] * stride[2]) as u32;
                }
            });
        }
        // the locals by cell: a counting sort in parallel parts (each part counts its
        // particles per cell, and a cell takes them part after part; the order within a
        // cell does not matter, boxes being minima and maxima)
        let n = x_build.len();
        let (parts, per) = count_in_parts(&self.cell, ncell, &mut self.part_counts);
        // empty boxes everywhere but in the cells used now, which every check writes first
        if self.boxes.len() != ncell {
            self.boxes.clear();
            self.boxes.resize(ncell, EMPTY);
            // (cells of another lattice)
            self.suspects.clear();
        } else {
            let counts = &self.part_counts[..parts];
            for &c in self.used.iter().chain(&self.merged) {
                if counts.iter().all(|k| k[c as usize] == 0) {
                    self.boxes[c as usize] = EMPTY;
                }
            }
        }
        self.merged.clear();
        let before = self.used.len();
        self.used.clear();
        self.first.clear();
        reserve_roomy(&mut self.used, before);
        reserve_roomy(&mut self.first, before + 1);
        // the counts become each part's next place in each cell
        let mut total = 0u32;
        for c in 0..ncell {
            let mut here = 0u32;
            for cnt in &mut self.part_counts[..parts] {
                let k = cnt[c];
                cnt[c] = total + here;
                here += k;
            }
            if here > 0 {
                self.used.push(c as u32);
                self.first.push(total);
                total += here;
            }
        }
        self.first.push(total);
        // (room for the suspects once and for all)
        reserve_roomy(&mut self.suspects, MAX_SUSPECTS + 1);
        // cells within two pitches of a cut: those that may hold particles of two
        // processes and their neighbours, whose boxes the check merges
        self.band.clear();
        if let Some((axis, cuts)) = cuts {
            let stride = stride[axis];
            self.band.extend(self.used.iter().copied().filter(|&c| {
                let i = (c as usize / stride) % dims[axis];
                // (edge cells also take what lies beyond the box)
                let a = if i == 0 {
                    f64::NEG_INFINITY
                } else {
                    lo[axis] + (i as f64 - 2.0) * pitch[axis]
                };
                let b = if i + 1 == dims[axis] {
                    f64::INFINITY
                } else {
                    lo[axis] + (i as f64 + 3.0) * pitch[axis]
                };
                cuts.iter().any(|&x| x.is_finite() && x >= a && x <= b)
            }));
        }
        resize_roomy(&mut self.order, n, 0);
        resize_roomy(&mut self.x_build, n, [0.0; 3]);
        let (order, xb) = (
            SharedMut::new(&mut self.order),
            SharedMut::new(&mut self.x_build),
        );
        let cell = &self.cell;
        crate::awake::for_each_mut(&mut self.part_counts[..parts], |k, place| {
            let first = (k * per).min(n);
            for (i, &c) in (first..).zip(&cell[first..((k + 1) * per).min(n)]) {
                let at = place[c as usize] as usize;
                place[c as usize] += 1;
                // SAFETY: the places of the parts and cells are disjoint ranges
                // covering 0..n, and each place is taken once.
                unsafe {
                    *order.get_mut(at) = i as u32;
                    *xb.get_mut(at) = x_build[i];
                }
            }
        });
    }

    /// Whether the lists of the last build still hold every contact, for the locals'
    /// positions `x` and their largest squared displacement since the build `moved` (over
    /// all processes). With several processes every one must call this (it merges the
    /// boxes near the cuts, and each tests its own cells); all get the same answer, the
    /// one a single process gets.
    pub fn lists_hold(&mut self, x: &[Vec3], moved: f64, comm: Option<&dyn Comm>) -> bool {
        let t0 = std::time::Instant::now();
        let hold = self.check(x, moved, comm);
        self.checks += 1;
        self.kept += hold as u64;
        self.seconds += t0.elapsed().as_secs_f64();
        hold
    }

    fn check(&mut self, x: &[Vec3], moved: f64, comm: Option<&dyn Comm>) -> bool {
        let s = self.skin * MARGIN;
        if !below(moved, s * s) || self.dims[0] == 0 {
            self.failed_far += 1;
            return false;
        }
        assert_eq!(x.len(), self.order.len(), "locals changed since the build");
        for &c in &self.merged {
            self.boxes[c as usize] = EMPTY;
        }
        self.merged.clear();
        // one process: the cells that failed last time first, with fresh boxes of theirs and
        // their neighbours' (a build often follows a failed check, and this one then
        // fails on them without the boxes of all cells)
        if comm.is_none() && self.suspects_fail(x, s, moved.sqrt()) {
            self.failed_suspect += 1;
            return false;
        }
        // every used cell's box, in parallel over cells (each task writes its own cells)
        {
            let boxes = SharedMut::new(&mut self.boxes);
            let (order, xb, first) = (&self.order, &self.x_build, &self.first);
            let used = &self.used;
            crate::awake::for_each_index(used.len().div_ceil(CELLS_PER_TASK), |t| {
                let cells = &used[t * CELLS_PER_TASK..((t + 1) * CELLS_PER_TASK).min(used.len())];
                for (k, &c) in cells.iter().enumerate() {
                    let u = t * CELLS_PER_TASK + k;
                    let b = cell_box(x, order, xb, first[u] as usize..first[u + 1] as usize);
                    // SAFETY: the used cells are distinct and every task has its own.
                    unsafe { *boxes.get_mut(c as usize) = b };
                }
            });
        }
        if let Some(comm) = comm {
            self.merge(comm);
        }
        // |D_i - D_j| <= |D_i| + |D_j| <= (the cell's reach) + (the largest anywhere)
        // settles most cells at once; the others compare boxes with their neighbours.
        // The cells that failed last time are tried first (where the heap is fed, say).
        let far = moved.sqrt();
        // (every pair of neighbouring cells is tested from the lower one, by each process
        // holding particles in it; with the boxes near the cuts merged, on the boxes of
        // all processes)
        let hold = self.all_cells_hold(s, far);
        match comm {
            Some(comm) => !comm.any(!hold),
            None => hold,
        }
    }

    /// Whether a cell remembered as failing fails again, on fresh boxes of it and of its
    /// neighbours (which it moves to the front of the suspects).
    fn suspects_fail(&mut self, x: &[Vec3], s: f64, far: f64) -> bool {
        for k in 0..self.suspects.len() {
            let c = self.suspects[k] as usize;
            for n in self.neighbours(c).into_iter().flatten() {
                if let Ok(u) = self.used.binary_search(&(n as u32)) {
                    let r = self.first[u] as usize..self.first[u + 1] as usize;
                    self.boxes[n] = cell_box(x, &self.order, &self.x_build, r);
                }
            }
            if !(self.boxes[c].reach + far < s || self.cell_holds(c, s)) {
                self.suspects.swap(0, k);
                return true;
            }
        }
        false
    }

    fn all_cells_hold(&mut self, s: f64, far: f64) -> bool {
        let holds = |&c: &u32| {
            let c = c as usize;
            self.boxes[c].reach + far < s || self.cell_holds(c, s)
        };
        if let Some(k) = self.suspects.iter().position(|c| !holds(c)) {
            self.suspects.swap(0, k);
            return false;
        }
        // any failing cell (the answer does not depend on which: only the suspects' order)
        let found = std::sync::atomic::AtomicU64::new(u64::MAX);
        let used = &self.used;
        crate::awake::for_each_block(used.len(), CELLS_PER_TASK, |r| {
            use std::sync::atomic::Ordering::Relaxed;
            if found.load(Relaxed) != u64::MAX {
                return;
            }
            if let Some(&c) = used[r].iter().find(|c| !holds(c)) {
                found.store(c as u64, Relaxed);
            }
        });
        let bad = match found.into_inner() {
            u64::MAX => None,
            c => Some(c as u32),
        };
        if let Some(c) = bad {
            if self.suspects.len() >= MAX_SUSPECTS {
                self.suspects.pop();
            }
            self.suspects.insert(0, c);
        }
        bad.is_none()
    }

    /// Merges the boxes of the cells near the cuts of all processes (min and max are
    /// exact, so every process gets the same boxes whatever the order).
    fn merge(&mut self, comm: &dyn Comm) {
        let mut w = Writer::default();
        for &c in &self.band {
            let b = &self.boxes[c as usize];
            w.u32(c);
            w.vec3(b.lo);
            w.vec3(b.hi);
            w.f64(b.reach);
        }
        for (r, bytes) in comm.all_gather(&w.0).iter().enumerate() {
            if r == comm.rank() {
                continue;
            }
            let mut rd = Reader::new(bytes);
            while !rd.done() {
                let c = rd.u32() as usize;
                let o = CellBox {
                    lo: rd.vec3(),
                    hi: rd.vec3(),
                    reach: rd.f64(),
                };
                let b = &mut self.boxes[c];
                if b.lo[0] == f64::INFINITY && self.used.binary_search(&(c as u32)).is_err() {
                    self.merged.push(c as u32);
                }
                b.merge(&o);
            }
        }
    }

    /// Whether every particle of cell `c` is within `s` (in displacement) of every
    /// particle of the cells around it with a higher index (the pairs with lower cells
    /// are tested from those, or are settled by their reach). Cells whose reaches sum
    /// below `s` are settled without their boxes.
    /// The lattice cells around cell `c` (itself included; `None` beyond a bounded axis).
    fn neighbours(&self, c: usize) -> [Option<usize>; 27] {
        let (d, st) = (self.dims, self.stride);
        let idx = [0, 1, 2].map(|a| (c / st[a]) % d[a]);
        let near = |a: usize| -> [Option<usize>; 3] {
            let (i, n) = (idx[a], d[a]);
            if n == 1 {
                return [Some(0), None, None];
            }
            let lower = if i > 0 {
                Some(i - 1)
            } else if self.periodic[a] {
                Some(n - 1)
            } else {
                None
            };
            let upper = if i + 1 < n {
                Some(i + 1)
            } else if self.periodic[a] {
                Some(0)
            } else {
                None
            };
            [lower, Some(i), upper]
        };
        let (nx, ny, nz) = (near(0), near(1), near(2));
        let mut out = [None; 27];
        for (k, z) in nz.iter().enumerate() {
            for (j, y) in ny.iter().enumerate() {
                for (i, x) in nx.iter().enumerate() {
                    if let (Some(x), Some(y), Some(z)) = (x, y, z) {
                        out[(k * 3 + j) * 3 + i] = Some(z * st[2] + y * st[1] + x * st[0]);
                    }
                }
            }
        }
        out
    }

    fn cell_holds(&self, c: usize, s: f64) -> bool {
        let b = &self.boxes[c];
        for n in self.neighbours(c).into_iter().flatten() {
            let o = &self.boxes[n];
            if n < c || b.reach + o.reach < s || o.lo[0] == f64::INFINITY {
                continue;
            }
            let mut bound = 0.0;
            for a in 0..3 {
                let e = (b.hi[a] - o.lo[a]).max(o.hi[a] - b.lo[a]);
                bound += e * e;
            }
            if !below(bound, s * s) {
                return false;
            }
        }
        true
    }
}

/// The box and reach of the displacements of the locals at places `r` of `order` (their
/// positions `x` now, `x_build` at the build in `order`).
#[inline]
fn cell_box(x: &[Vec3], order: &[u32], x_build: &[Vec3], r: std::ops::Range<usize>) -> CellBox {
    let mut b = EMPTY;
    for m in r {
        let (xi, x0) = (x[order[m] as usize], x_build[m]);
        let d = [xi[0] - x0[0], xi[1] - x0[1], xi[2] - x0[2]];
        for (a, &da) in d.iter().enumerate() {
            b.lo[a] = b.lo[a].min(da);
            b.hi[a] = b.hi[a].max(da);
        }
        b.reach = b.reach.max(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    }
    b.reach = b.reach.sqrt();
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain() -> Domain {
        Domain {
            lo: [0.0; 3],
            hi: [10.0, 10.0, 10.0],
            periodic: [true, false, false],
            walls: vec![],
            outflow: vec![],
        }
    }

    /// Two particles far apart moving in opposite directions keep the lists; two
    /// neighbours doing the same do not; a stream moving together keeps them.
    #[test]
    fn relative_displacements_decide() {
        let dom = domain();
        let (r, skin) = (0.5, 0.1);
        let xb = vec![[1.0, 5.0, 5.0], [5.0, 5.0, 5.0], [1.2, 5.0, 5.0]];
        let mut ck = SkinCheck::default();
        ck.at_build(&dom, &xb, r, skin, None);
        assert_eq!(ck.dims, [8, 8, 8]);
        // particle 0 and 1 are four cells apart: 0.09 each way holds
        let x = vec![[1.09, 5.0, 5.0], [4.91, 5.0, 5.0], [1.2, 5.0, 5.0]];
        let moved = 0.09f64 * 0.09;
        // ... but 0 and 2 share a cell: a relative 0.09 holds, 0.11 does not
        assert!(ck.lists_hold(&x, moved, None));
        let x = vec![[0.94, 5.0, 5.0], [5.0, 5.0, 5.0], [1.25, 5.0, 5.0]];
        assert!(!ck.lists_hold(&x, 0.06f64 * 0.06, None));
        // all three moving by the same 0.09 hold
        let x: Vec<Vec3> = xb.iter().map(|p| [p[0], p[1], p[2] - 0.09]).collect();
        assert!(ck.lists_hold(&x, 0.09f64 * 0.09, None));
        // a displacement of a whole skin never holds (cells two apart)
        let x: Vec<Vec3> = xb.iter().map(|p| [p[0], p[1], p[2] - 0.1]).collect();
        assert!(!ck.lists_hold(&x, 0.1f64 * 0.1, None));
        assert_eq!((ck.checks, ck.kept), (4, 2));
    }

    /// A build on a coarser lattice (a larger particle came in) after a failed check
    /// forgets the cells that failed, which do not exist any more.
    #[test]
    fn a_new_lattice_forgets_old_cells() {
        let dom = domain();
        let xb = vec![[9.0, 9.0, 9.0], [9.2, 9.0, 9.0]];
        let mut ck = SkinCheck::default();
        ck.at_build(&dom, &xb, 0.5, 0.1, None);
        let x = vec![[8.94, 9.0, 9.0], [9.25, 9.0, 9.0]];
        assert!(!ck.lists_hold(&x, 0.06f64 * 0.06, None));
        ck.at_build(&dom, &xb, 2.0, 0.1, None);
        assert!(ck.dims[0] < 8);
        assert!(ck.lists_hold(&xb, 0.0, None));
    }

    /// Cells at the two ends of a periodic axis are neighbours.
    #[test]
    fn periodic_neighbours() {
        let dom = domain();
        let xb = vec![
            [0.1, 5.0, 5.0],
            [9.9, 5.0, 5.0],
            [5.0, 1.0, 5.0],
            [5.0, 8.9, 5.0],
        ];
        let mut ck = SkinCheck::default();
        ck.at_build(&dom, &xb, 0.5, 0.1, None);
        // across the periodic x boundary: 0.06 each way is a relative 0.12
        let x = vec![
            [0.04, 5.0, 5.0],
            [9.96, 5.0, 5.0],
            [5.0, 1.0, 5.0],
            [5.0, 8.9, 5.0],
        ];
        assert!(!ck.lists_hold(&x, 0.06f64 * 0.06, None));
        // across the bounded y axis's two ends (far apart): holds
        let x = vec![
            [0.1, 5.0, 5.0],
            [9.9, 5.0, 5.0],
            [5.0, 0.94, 5.0],
            [5.0, 8.96, 5.0],
        ];
        assert!(ck.lists_hold(&x, 0.06f64 * 0.06, None));
    }
}
