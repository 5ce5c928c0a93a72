//! When the Verlet lists must be rebuilt.
//!
//! A list built with skin `s` holds every pair whose separation at the build was below
//! `R_i + R_j + s`. A pair left out can touch later only if the two particles' displacements
//! since the build, `D_i` and `D_j`, differ by at least `s`, since the separation changes by
//! at most `|D_i - D_j|`; in particular not while both `|D_i|` and `|D_j|` stay below
//! `s / 2`.
//!
//! * [`NeighborCheck::Lammps`] rebuilds as soon as any particle has moved more than `s / 2`
//!   (LAMMPS `neigh_modify check yes`).
//! * [`NeighborCheck::Relative`] rebuilds when a contact is missing from the lists. Each
//!   particle has its own list skin `s_i` for the build: the skin, or [`FAST_SKINS`] skins
//!   for a particle moving fast at the build ([`is_fast`]; not at builds forced by
//!   insertions or deletions), and a pair is listed when its separation is below
//!   `R_i + R_j + (s_i + s_j) / 2`, so that a pair left out can touch only once one of the
//!   two has moved half its own skin. Only those particles (the movers) can have a
//!   missing contact: every pair of two others is in the lists or apart. The lists are
//!   also rebuilt once some particle has moved [`FAR_SKINS`] of its own skins, so that
//!   every pair that can touch before the next build was within
//!   `R_i + R_j + FAR_SKINS (s_i + s_j)` at the build. The first time a particle is a
//!   mover since the build, the slots within that reach of it then and not in its row are
//!   collected ([`crate::neighbor::NeighborList::unlisted_near`], on the grid of the
//!   build); at every check each mover is tested against its collected slots at the
//!   positions now, by the pair kernel's contact test
//!   ([`crate::neighbor::NeighborList::clearance`]). A mover found apart from all its
//!   slots by a clearance `g` is not tested again until every particle may have moved
//!   `g / 2` since (the drifts of the steps since then, bounded by the largest speed of
//!   each step, [`SkinCheck::drift_by`]): the pair's separation changes by at most the
//!   sum of the two displacements, so it cannot touch before. The ghosts reach as far beyond the
//!   box's periodic faces and a process's slab ([`ghost_halo`], for the build's largest
//!   skin), so that each process sees every particle that can touch its locals. A stream
//!   of particles moving alike, or a heap's flowing layer sheared by less than a skin
//!   between neighbours, then keeps its lists until a contact is actually missed, and the
//!   grains falling onto a heap with their larger skins until they land.
//!
//! A mover so skipped could not have touched a slot, so the skip changes no decision:
//! the builds, and with them the bits, are those of testing every mover at every check.
//!
//! Both rules hold every contact, so forces do not depend on the rule; positions are
//! wrapped into a periodic box and particles inserted, deleted or sorted at builds only,
//! so the bits of a run do follow the schedule of its builds. The decision is a function
//! of the positions and velocities of all particles only (a contact missed is one
//! whatever the order of the search, and with several processes each searches its own
//! movers against its locals and ghosts, which carry their velocities), so it does not
//! depend on the number of threads or processes. The skins of a build are part of the
//! saved state (`EngineState::fast`), so that a restore rebuilds the lists of the saved
//! build.
use crate::comm::Comm;
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// How a step decides that the neighbour lists must be rebuilt.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NeighborCheck {
    /// Rebuild when a contact is missing from the lists (see the module documentation).
    #[default]
    Relative,
    /// Rebuild when any particle has moved more than half the skin (LAMMPS
    /// `neigh_modify check yes`).
    Lammps,
}

/// The largest displacement since the build, in skins, that [`NeighborCheck::Relative`]
/// allows: the walls' near lists reach this far, and the ghosts [`ghost_halo`].
pub const FAR_SKINS: f64 = 2.0;

/// Relative margin taken off the skin in the comparisons, against rounding.
const MARGIN: f64 = 1.0 - 1e-9;

/// The list skin of a fast particle under [`NeighborCheck::Relative`], in skins: a
/// particle that moves half a skin in 64 steps or fewer at a build ([`is_fast`]) is
/// listed with every slot within `R_i + R_j + (s_i + s_j) / 2` (each particle's own skin
/// `s_i`: the skin, or this many skins for a fast one), becomes a mover at half its own
/// skin and may move [`FAR_SKINS`] of its own skins before a rebuild. The grains falling
/// from a pour then keep their lists until they land.
pub const FAST_SKINS: f64 = 3.0;

/// Whether a particle of velocity `v` gets the fast list skin: it moves half the skin
/// `skin` in 64 steps of `dt` or fewer (a 128th of the skin a step).
#[inline]
pub fn is_fast(v: Vec3, dt: f64, skin: f64) -> bool {
    let step = skin / 128.0;
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) * (dt * dt) >= step * step
}

/// The squared displacement, in units of the particle's own skin squared, from which a
/// particle is a mover: a quarter, less a margin against rounding.
pub const MOVER_NORM: f64 = 0.25 * MARGIN * MARGIN;

/// How far beyond the box's periodic faces and a process's slab the ghosts must reach for
/// radius `r_max`, the largest list skin of the build `s_max` (the skin under LAMMPS'
/// rule) and rule `check`: the interaction range `2 r_max + s_max` for LAMMPS' rule; for
/// the relative rule, whose particles may move `FAR_SKINS` of their skins, every particle
/// that can touch a local before the next build (its separation at the build below
/// `2 r_max + 2 FAR_SKINS s_max`), so that the check's searches see all of them. The
/// ghosts beyond the interaction range have no pairs.
pub fn ghost_halo(r_max: f64, s_max: f64, check: NeighborCheck) -> f64 {
    match check {
        NeighborCheck::Lammps => 2.0 * r_max + s_max,
        NeighborCheck::Relative => 2.0 * r_max + 2.0 * FAR_SKINS * s_max,
    }
}

/// What the initial integration of one chunk of locals found for the checks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChunkMoved {
    /// The largest squared displacement since the build, in units of each particle's
    /// list skin squared.
    pub norm: f64,
    /// The number of movers ([`MOVER_NORM`] or more, or NaN).
    pub movers: u32,
    /// The largest squared speed of the drift (the velocity that moved the particles this
    /// step; NaN speeds are left out, their particles being movers with a NaN
    /// displacement).
    pub speed2: f64,
}

/// Relative margin on a mover's clearance (see [`SkinCheck::drift_by`]): the separations'
/// rounding is far below it.
pub const CLEARANCE_MARGIN: f64 = 1e-9;

/// `a < b`, false when either is NaN (a NaN displacement rebuilds).
#[inline(always)]
fn below(a: f64, b: f64) -> bool {
    a < b
}

/// [`NeighborCheck::Relative`]'s checks: the candidates of the movers found so far since
/// the build, and the counters.
#[derive(Debug, Default)]
pub struct SkinCheck {
    /// Per chunk of locals (chunks of [`crate::neighbor::CHUNK`]).
    caches: Vec<MoverCache>,
    /// The most candidates a chunk has held, for which every chunk keeps room.
    most: usize,
    /// The locals at the last [`SkinCheck::at_build`].
    n_local: usize,
    /// Checks made.
    pub checks: u64,
    /// Checks that kept the lists (builds saved against the LAMMPS rule).
    pub kept: u64,
    /// Checks that failed because some particle had moved [`FAR_SKINS`] skins.
    pub failed_far: u64,
    /// Movers tested for missed contacts (a mover at every check).
    pub tested: u64,
    /// Movers searched for their unlisted candidates (a mover once per build).
    pub searched: u64,
    /// Movers not tested at a check because they were known to be apart from their
    /// candidates ([`SkinCheck::drift_by`]).
    pub apart: u64,
    /// The most any particle may have moved since the build: the sum over the steps of
    /// their largest drift ([`SkinCheck::drift_by`]).
    drift: f64,
    /// Test every mover at every check, none skipped as known apart (for comparisons:
    /// the decisions are the same either way; default false).
    pub test_every_mover: bool,
    /// Seconds spent in the checks.
    pub seconds: f64,
}

/// The movers' unlisted candidates of one chunk of locals.
#[derive(Debug, Default)]
struct MoverCache {
    /// Per local of the chunk, where its candidates are in `slots` (`NOT_YET` before it
    /// was searched).
    index: Vec<(u32, u32)>,
    slots: Vec<u32>,
    /// Per local of the chunk, the drift ([`SkinCheck::drift_by`]) below which it stays
    /// apart from all its candidates (0 before its first test).
    until: Vec<f64>,
}

const NOT_YET: (u32, u32) = (u32::MAX, 0);

/// The sum of two displacements below their caps, which the candidates of a mover of
/// list skin `s_i` cover (the other's skin at most `s_max`).
pub(crate) fn candidate_reach(s_i: f64, s_max: f64) -> f64 {
    FAR_SKINS * (s_i + s_max)
}

impl SkinCheck {
    /// Forgets the movers' candidates, at a build of `n_local` locals.
    pub fn at_build(&mut self, n_local: usize) {
        self.n_local = n_local;
        self.drift = 0.0;
        let chunks = n_local.div_ceil(crate::neighbor::CHUNK);
        if self.caches.len() < chunks {
            self.caches.resize_with(chunks, MoverCache::default);
        }
        // (room for four candidates a local, or for twice the most any chunk has held,
        // rounded up to a power of two: the most creeps up over a run, and a chunk
        // reaching a new most of its own should not allocate in the step loop, nor every
        // chunk at each new most)
        self.most = self
            .caches
            .iter()
            .map(|m| m.slots.len())
            .fold(self.most, usize::max);
        let room = (2 * self.most)
            .next_power_of_two()
            .max(4 * crate::neighbor::CHUNK);
        crate::awake::for_each_mut(&mut self.caches[..chunks], |c, m| {
            m.slots.clear();
            m.slots.reserve(room);
            m.index.clear();
            let len = crate::neighbor::chunk(c, n_local).len();
            m.index.resize(len, NOT_YET);
            m.until.clear();
            m.until.resize(len, 0.0);
        });
    }

    /// Counts one step's drift: `reach` bounds the displacement of every particle (of all
    /// processes) in the step, its largest speed times the time step. A mover tested
    /// apart from its candidates by a clearance `g` when the drift summed since the build
    /// was `D` stays apart while the drift is below `D + g / 2` (`g` less
    /// [`CLEARANCE_MARGIN`] of the radii, against rounding), and is not tested before.
    pub fn drift_by(&mut self, reach: f64) {
        // (NaN stays NaN, and then no mover is skipped)
        self.drift += reach;
    }

    /// Whether the lists of the last build still hold every contact, for the locals'
    /// positions `x` (`x_build` at the build), their list skins `skins` and the largest
    /// of all processes `s_max`, their movers (the locals whose squared displacement over
    /// their skin squared is [`MOVER_NORM`] or more, or NaN) listed chunk by chunk in
    /// `movers` (chunks of [`crate::neighbor::CHUNK`]: chunk `c`'s `chunk_moved[c].1`
    /// movers, as indices within the chunk, from `movers[c * CHUNK]` on), and the largest
    /// squared displacement over skin squared of all particles `moved` (over all
    /// processes). A mover is searched once per build: `search(i, reach, out)` must
    /// append the slots within `R_i + R_j + reach` of local `i` at the build that its row
    /// does not hold ([`crate::neighbor::NeighborList::unlisted_near`]), and
    /// `clearance(i, slots)` be `None` when `i` touches one of them now (or a distance is
    /// NaN), else the smallest gap between their surfaces less a margin
    /// ([`crate::neighbor::NeighborList::clearance`]). A mover known apart is not tested
    /// ([`SkinCheck::drift_by`]). With several processes every one must call this; all
    /// get the same answer, the one a single process gets.
    #[allow(clippy::too_many_arguments)]
    pub fn lists_hold(
        &mut self,
        x: &[Vec3],
        x_build: &[Vec3],
        movers: &[u32],
        chunk_moved: &[ChunkMoved],
        moved: f64,
        skins: &[f64],
        s_max: f64,
        comm: Option<&dyn Comm>,
        search: &(dyn Fn(usize, f64, &mut Vec<u32>) + Sync),
        clearance: &(dyn Fn(usize, &[u32]) -> Option<f64> + Sync),
    ) -> bool {
        let t0 = std::time::Instant::now();
        let far = FAR_SKINS * FAR_SKINS * MARGIN * MARGIN;
        let hold = if !below(moved, far) {
            self.failed_far += 1;
            false
        } else {
            assert_eq!(x.len(), self.n_local, "locals changed since at_build");
            let counts = MoverCounts {
                tested: AtomicU64::new(0),
                searched: AtomicU64::new(0),
                apart: AtomicU64::new(0),
            };
            let chunks = x.len().div_ceil(crate::neighbor::CHUNK);
            let hold = movers_hold(
                x,
                x_build,
                movers,
                chunk_moved,
                &mut self.caches[..chunks],
                &counts,
                // (a NaN drift skips nothing)
                if self.test_every_mover {
                    f64::NAN
                } else {
                    self.drift
                },
                &|i, out| search(i, candidate_reach(skins[i], s_max), out),
                clearance,
            );
            self.tested += counts.tested.into_inner();
            self.searched += counts.searched.into_inner();
            self.apart += counts.apart.into_inner();
            match comm {
                Some(comm) => !comm.any(!hold),
                None => hold,
            }
        };
        self.checks += 1;
        self.kept += hold as u64;
        self.seconds += t0.elapsed().as_secs_f64();
        hold
    }
}

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};

struct MoverCounts {
    tested: AtomicU64,
    searched: AtomicU64,
    apart: AtomicU64,
}

/// Whether no mover touches an unlisted candidate, in parallel over the chunks that have
/// one (the answer does not depend on which is found first); `drift` is the sum of
/// [`SkinCheck::drift_by`]'s reaches since the build.
#[allow(clippy::too_many_arguments)]
fn movers_hold(
    x: &[Vec3],
    x_build: &[Vec3],
    movers: &[u32],
    chunk_moved: &[ChunkMoved],
    caches: &mut [MoverCache],
    counts: &MoverCounts,
    drift: f64,
    search: &(dyn Fn(usize, &mut Vec<u32>) + Sync),
    clearance: &(dyn Fn(usize, &[u32]) -> Option<f64> + Sync),
) -> bool {
    let missed = AtomicBool::new(false);
    // (chunk by chunk: the movers gather where the heap is fed and flows)
    crate::awake::for_each_mut_single(caches, |c, cache| {
        let count = chunk_moved[c].movers as usize;
        if count == 0 || missed.load(Relaxed) {
            return;
        }
        let (mut tested, mut searched, mut apart) = (0, 0, 0);
        let first = c * crate::neighbor::CHUNK;
        for &k in &movers[first..first + count] {
            let (k, i) = (k as usize, first + k as usize);
            let (xi, x0) = (x[i], x_build[i]);
            let d = [xi[0] - x0[0], xi[1] - x0[1], xi[2] - x0[2]];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if !d2.is_finite() {
                missed.store(true, Relaxed);
                break;
            }
            // (false while the drift is NaN)
            if drift < cache.until[k] {
                apart += 1;
                continue;
            }
            tested += 1;
            if cache.index[k] == NOT_YET {
                searched += 1;
                let start = cache.slots.len();
                // (room in large steps, should a chunk outgrow what at_build reserved)
                if cache.slots.capacity() - start < 256 {
                    cache.slots.reserve(start.max(1024));
                }
                search(i, &mut cache.slots);
                cache.index[k] = (start as u32, cache.slots.len() as u32);
            }
            let (a, b) = cache.index[k];
            match clearance(i, &cache.slots[a as usize..b as usize]) {
                Some(gap) => cache.until[k] = drift + 0.5 * gap,
                None => {
                    missed.store(true, Relaxed);
                    break;
                }
            }
        }
        counts.tested.fetch_add(tested, Relaxed);
        counts.searched.fetch_add(searched, Relaxed);
        counts.apart.fetch_add(apart, Relaxed);
    });
    !missed.into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: usize = crate::neighbor::CHUNK;

    /// The movers and per-chunk figures the integration would give for displacements
    /// along y of `x` from the origin (skin 0.1).
    fn movers_of(x: &[Vec3]) -> (Vec<u32>, Vec<ChunkMoved>) {
        let n = x.len();
        let mut movers = vec![0u32; n];
        let chunks = (0..n.div_ceil(C))
            .map(|c| {
                let mut count = 0;
                let mut most = 0.0f64;
                for i in crate::neighbor::chunk(c, n) {
                    let d2 = (x[i][0] * x[i][0] + x[i][1] * x[i][1]) / (0.1 * 0.1);
                    most = most.max(d2);
                    if d2 >= MOVER_NORM || d2.is_nan() {
                        movers[c * C + count] = (i - c * C) as u32;
                        count += 1;
                    }
                }
                ChunkMoved {
                    norm: most,
                    movers: count as u32,
                    speed2: 0.0,
                }
            })
            .collect();
        (movers, chunks)
    }

    /// Only the movers are tested, each searched once per build, and one that touches a
    /// candidate fails the check.
    #[test]
    fn movers_are_searched_once_and_tested() {
        let n = 2 * C + 5;
        let xb = vec![[0.0; 3]; n];
        let mut x = xb.clone();
        let movers = [3, C + 1, n - 1];
        for &m in &movers {
            x[m][1] = 0.06;
        }
        let (list, chunks) = movers_of(&x);
        let asked = std::sync::Mutex::new(Vec::new());
        // every local's candidates: a made-up slot
        let search = |i: usize, reach: f64, out: &mut Vec<u32>| {
            assert_eq!(reach, 0.4);
            asked.lock().unwrap().push(i);
            out.push(i as u32 + 1000);
        };
        // (apart by nothing: tested at every check)
        let never = |i: usize, s: &[u32]| -> Option<f64> {
            assert_eq!(s, [i as u32 + 1000]);
            Some(0.0)
        };
        let mut ck = SkinCheck::default();
        ck.at_build(n);
        let m2 = 0.36;
        let skins = vec![0.1; n];
        assert!(ck.lists_hold(&x, &xb, &list, &chunks, m2, &skins, 0.1, None, &search, &never));
        assert!(ck.lists_hold(&x, &xb, &list, &chunks, m2, &skins, 0.1, None, &search, &never));
        let mut got = asked.lock().unwrap().clone();
        got.sort_unstable();
        assert_eq!(got, movers, "searched once each");
        assert_eq!((ck.tested, ck.searched), (6, 3));
        // the one in the middle chunk touches its candidate
        let middle = |i: usize, _: &[u32]| (i != C + 1).then_some(0.0);
        assert!(!ck.lists_hold(&x, &xb, &list, &chunks, m2, &skins, 0.1, None, &search, &middle));
        // below half a skin nobody is tested
        for &m in &movers {
            x[m][1] = 0.04;
        }
        let (list, chunks) = movers_of(&x);
        assert!(chunks.iter().all(|c| c.movers == 0));
        let none = |_: usize, _: &[u32]| -> Option<f64> { panic!("tested") };
        let m2 = 0.16;
        assert!(ck.lists_hold(&x, &xb, &list, &chunks, m2, &skins, 0.1, None, &search, &none));
        // two skins: rebuild without testing
        assert!(!ck.lists_hold(&x, &xb, &list, &chunks, 4.0, &skins, 0.1, None, &search, &none));
        assert_eq!(ck.failed_far, 1);
        // a NaN displacement fails
        x[7][0] = f64::NAN;
        let (list, chunks) = movers_of(&x);
        assert_eq!(chunks[0].movers, 1);
        assert!(!ck.lists_hold(&x, &xb, &list, &chunks, m2, &skins, 0.1, None, &search, &never));
        assert_eq!((ck.checks, ck.kept), (6, 3));
        // a build forgets the candidates
        asked.lock().unwrap().clear();
        ck.at_build(n);
        for &m in &movers {
            x[m][1] = 0.06;
        }
        x[7][0] = 0.0;
        let (list, chunks) = movers_of(&x);
        assert!(ck.lists_hold(&x, &xb, &list, &chunks, 0.36, &skins, 0.1, None, &search, &never));
        assert_eq!(asked.lock().unwrap().len(), 3);
    }

    /// A mover found apart by a clearance `g` is not tested again while the drift since
    /// stays below `g / 2`, then is; a build or a NaN displacement ends the skip, and one
    /// found touching fails the check.
    #[test]
    fn movers_apart_are_skipped_until_the_drift_covers_half_their_clearance() {
        let n = 5;
        let xb = vec![[0.0; 3]; n];
        let mut x = xb.clone();
        x[2][1] = 0.06;
        let (list, chunks) = movers_of(&x);
        let search = |i: usize, _: f64, out: &mut Vec<u32>| out.push(i as u32 + 1);
        let calls = std::sync::atomic::AtomicU32::new(0);
        let gap = |_: usize, _: &[u32]| {
            calls.fetch_add(1, Relaxed);
            Some(0.01)
        };
        let mut ck = SkinCheck::default();
        ck.at_build(n);
        let skins = vec![0.1; n];
        let check =
            |ck: &mut SkinCheck,
             x: &[Vec3],
             clearance: &(dyn Fn(usize, &[u32]) -> Option<f64> + Sync)| {
                ck.lists_hold(
                    x, &xb, &list, &chunks, 0.36, &skins, 0.1, None, &search, clearance,
                )
            };
        assert!(check(&mut ck, &x, &gap));
        assert_eq!(calls.load(Relaxed), 1);
        // half the clearance less a little: skipped
        ck.drift_by(0.003);
        ck.drift_by(0.0019);
        assert!(check(&mut ck, &x, &gap));
        assert_eq!((calls.load(Relaxed), ck.apart, ck.tested), (1, 1, 1));
        // half of it: tested again, and apart again from there
        ck.drift_by(0.0001);
        assert!(check(&mut ck, &x, &gap));
        assert_eq!((calls.load(Relaxed), ck.apart, ck.tested), (2, 1, 2));
        assert!(check(&mut ck, &x, &gap));
        assert_eq!(calls.load(Relaxed), 2);
        // a NaN displacement fails even while skipped
        let mut bad = x.clone();
        bad[2][0] = f64::NAN;
        assert!(!check(&mut ck, &bad, &gap));
        // a NaN drift skips nothing
        ck.drift_by(f64::NAN);
        assert!(check(&mut ck, &x, &gap));
        assert_eq!(calls.load(Relaxed), 3);
        // a build forgets the clearances: tested at once, and one touching fails
        ck.at_build(n);
        let touching = |_: usize, _: &[u32]| None;
        assert!(!check(&mut ck, &x, &touching));
        assert_eq!(calls.load(Relaxed), 3);
    }
}
