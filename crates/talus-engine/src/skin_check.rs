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
//! * [`NeighborCheck::Relative`] rebuilds when a contact is missing from the lists. The
//!   particles that moved `s / 2` or more since the build (the movers, a few percent of a
//!   flowing heap) are searched for a particle they touch now that their row does not hold
//!   ([`crate::neighbor::NeighborList::gained_contact`]); every pair of two others is in
//!   the lists or apart, as above. The lists are also rebuilt once some particle has moved
//!   [`FAR_SKINS`] skins, which bounds how far the searches reach and how far beyond the
//!   box and a process's slab the ghosts must go ([`ghost_halo`]) for every particle that
//!   may touch a local to be seen. A stream of particles moving alike, or a heap's flowing
//!   layer sheared by less than a skin between neighbours, then keeps its lists until
//!   a contact is actually missed.
//!
//! Both rules hold every contact, so forces do not depend on the rule; positions are
//! wrapped into a periodic box and particles inserted, deleted or sorted at builds only,
//! so the bits of a run do follow the schedule of its builds. The decision is a function
//! of the positions of all particles only (a contact missed is one whatever the order of
//! the search, and with several processes each searches its own movers against its locals
//! and ghosts), so it does not depend on the number of threads or processes.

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

/// How far beyond the box's periodic faces and a process's slab the ghosts must reach for
/// radius `r_max`, skin `skin` and rule `check`: the interaction range `2 r_max + skin` for
/// LAMMPS' rule; for the relative rule, whose particles may move `FAR_SKINS` skins, every
/// particle that can touch a local before the next build (its separation at the build
/// below `2 r_max + 2 FAR_SKINS skin`), so that the check's searches see all of them. The
/// ghosts beyond the interaction range have no pairs.
pub fn ghost_halo(r_max: f64, skin: f64, check: NeighborCheck) -> f64 {
    match check {
        NeighborCheck::Lammps => 2.0 * r_max + skin,
        NeighborCheck::Relative => 2.0 * r_max + 2.0 * FAR_SKINS * skin,
    }
}

/// `a < b`, false when either is NaN (a NaN displacement rebuilds).
#[inline(always)]
fn below(a: f64, b: f64) -> bool {
    a < b
}

/// The counters of [`NeighborCheck::Relative`]'s checks.
#[derive(Debug, Default)]
pub struct SkinCheck {
    /// Checks made.
    pub checks: u64,
    /// Checks that kept the lists (builds saved against the LAMMPS rule).
    pub kept: u64,
    /// Checks that failed because some particle had moved [`FAR_SKINS`] skins.
    pub failed_far: u64,
    /// Movers searched for missed contacts.
    pub searched: u64,
    /// Seconds spent in the checks.
    pub seconds: f64,
}

impl SkinCheck {
    /// Whether the lists of the last build still hold every contact, for the locals'
    /// positions `x` (`x_build` at the build), the largest squared displacement of each
    /// chunk of them `chunk_moved` (chunks of [`crate::neighbor::CHUNK`]) and of all
    /// particles `moved` (over all processes), and a `skin`. `gained(i)` must tell whether
    /// local `i` touches a particle now that its row does not hold; it is asked of the
    /// movers. With several processes every one must call this; all get the same answer,
    /// the one a single process gets.
    #[allow(clippy::too_many_arguments)]
    pub fn lists_hold(
        &mut self,
        x: &[Vec3],
        x_build: &[Vec3],
        chunk_moved: &[f64],
        moved: f64,
        skin: f64,
        comm: Option<&dyn Comm>,
        gained: &(dyn Fn(usize) -> bool + Sync),
    ) -> bool {
        let t0 = std::time::Instant::now();
        let s = skin * MARGIN;
        let hold = if !below(moved, FAR_SKINS * FAR_SKINS * s * s) {
            self.failed_far += 1;
            false
        } else {
            let (hold, searched) = movers_hold(x, x_build, chunk_moved, 0.25 * s * s, gained);
            self.searched += searched;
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

/// Whether no local that moved `half_sq.sqrt()` or more gained a contact, searched in
/// parallel over the chunks that have one (the answer does not depend on which is found
/// first); and how many were searched.
fn movers_hold(
    x: &[Vec3],
    x_build: &[Vec3],
    chunk_moved: &[f64],
    half_sq: f64,
    gained: &(dyn Fn(usize) -> bool + Sync),
) -> (bool, u64) {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
    let n = x.len();
    let missed = AtomicBool::new(false);
    let searched = AtomicU64::new(0);
    crate::awake::for_each_index(n.div_ceil(crate::neighbor::CHUNK), |c| {
        if below(chunk_moved[c], half_sq) || missed.load(Relaxed) {
            return;
        }
        let mut count = 0;
        for i in crate::neighbor::chunk(c, n) {
            let (xi, x0) = (x[i], x_build[i]);
            let d = [xi[0] - x0[0], xi[1] - x0[1], xi[2] - x0[2]];
            if below(d[0] * d[0] + d[1] * d[1] + d[2] * d[2], half_sq) {
                continue;
            }
            count += 1;
            if gained(i) {
                missed.store(true, Relaxed);
                break;
            }
        }
        searched.fetch_add(count, Relaxed);
    });
    (!missed.into_inner(), searched.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only the movers are asked, and one that gained a contact fails the check.
    #[test]
    fn movers_are_searched() {
        let n = 2 * crate::neighbor::CHUNK + 5;
        let xb = vec![[0.0; 3]; n];
        let mut x = xb.clone();
        let movers = [3, crate::neighbor::CHUNK + 1, n - 1];
        for &m in &movers {
            x[m][1] = 0.06;
        }
        let per_chunk = |x: &[Vec3]| -> Vec<f64> {
            (0..n.div_ceil(crate::neighbor::CHUNK))
                .map(|c| {
                    crate::neighbor::chunk(c, n)
                        .map(|i| x[i][1] * x[i][1])
                        .fold(0.0, f64::max)
                })
                .collect()
        };
        let moved = per_chunk(&x);
        let asked = std::sync::Mutex::new(Vec::new());
        let mut ck = SkinCheck::default();
        let record = |i: usize| {
            asked.lock().unwrap().push(i);
            false
        };
        assert!(ck.lists_hold(&x, &xb, &moved, 0.06 * 0.06, 0.1, None, &record));
        let mut got = asked.lock().unwrap().clone();
        got.sort_unstable();
        assert_eq!(got, movers);
        assert_eq!(ck.searched, 3);
        // the one in the middle chunk gained a contact
        let fails = |i: usize| i == crate::neighbor::CHUNK + 1;
        assert!(!ck.lists_hold(&x, &xb, &moved, 0.06 * 0.06, 0.1, None, &fails));
        // below half a skin nobody is asked
        for &m in &movers {
            x[m][1] = 0.04;
        }
        let none = |_: usize| -> bool { panic!("asked") };
        assert!(ck.lists_hold(&x, &xb, &per_chunk(&x), 0.04 * 0.04, 0.1, None, &none));
        // two skins: rebuild without asking
        assert!(!ck.lists_hold(&x, &xb, &moved, 0.2 * 0.2, 0.1, None, &none));
        assert_eq!(ck.failed_far, 1);
        // a NaN displacement is a mover
        x[7][0] = f64::NAN;
        let mut moved = per_chunk(&x);
        moved[0] = f64::NAN;
        let nan = |i: usize| i == 7;
        assert!(!ck.lists_hold(&x, &xb, &moved, 0.04 * 0.04, 0.1, None, &nan));
        assert_eq!((ck.checks, ck.kept), (5, 2));
    }
}
