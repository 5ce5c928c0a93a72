//! Sums of one or more samples on a grid of cells: material volume (exact sphere-slab
//! split along w, selection along u by centre), mass-weighted momentum and second moments
//! of the mobile particles (same weights), and contact tensors split along branch lines.
//!
//! Contact tensors are `f (x) b` with `f` the force on the mobile particle and `b` its
//! branch: between two mobile particles the full branch `x_a - x_b`; with a frozen particle
//! or a wall only from the mobile centre to the contact point (a boundary traction, as in
//! Weinhart et al., Granular Matter 2012). Contacts between two frozen particles are left
//! out: the frozen base is the boundary, not part of the averaged material.

use crate::geom::{sphere_slab_volume, sphere_volume, split_segment, Grid};
use anyhow::{bail, Result};
use std::path::Path;
use talus_formats::samples::Sample;

/// Number of sums per cell.
pub const K: usize = 21;
/// Volume of all material (mobile and frozen).
pub const VOL: usize = 0;
/// Volume of frozen material.
pub const VOL_FROZEN: usize = 1;
/// Mass of mobile material (sum of m times the fraction of the sphere in the cell).
pub const MASS: usize = 2;
/// Momentum, 3 components (lab axes).
pub const MV: usize = 3;
/// Second moment m v v: xx, yy, zz, xy, xz, yz.
pub const MVV: usize = 6;
/// Contact tensor f_a b_b, 9 components row-major (a = force component, b = branch).
pub const CON: usize = 12;

/// What to sum.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Content {
    /// Volumes only, spread smoothly along u as well (the product of the exact slab
    /// fractions along u and w), for the free-surface grid.
    Volume,
    /// Everything.
    Full,
}

/// Maps particle ids to their index in a sample.
pub struct IdIndex {
    slot: Vec<u32>,
}

impl IdIndex {
    /// Builds the index of a sample.
    pub fn new(s: &Sample, path: &Path) -> Result<Self> {
        let max = s.id.iter().copied().max().unwrap_or(0) as usize;
        let mut slot = vec![u32::MAX; max + 1];
        for (k, &id) in s.id.iter().enumerate() {
            if id == u32::MAX {
                bail!(
                    "{}: particle {k} has the reserved id {}",
                    path.display(),
                    u32::MAX
                );
            }
            if slot[id as usize] != u32::MAX {
                bail!("{}: particle id {id} appears twice", path.display());
            }
            slot[id as usize] = k as u32;
        }
        Ok(IdIndex { slot })
    }

    /// Index of `id`.
    pub fn get(&self, id: u32) -> Option<usize> {
        self.slot
            .get(id as usize)
            .copied()
            .filter(|&k| k != u32::MAX)
            .map(|k| k as usize)
    }
}

/// Adds the sample `s` to the sums `acc` (length `grid.len() * K`).
pub fn accumulate(
    grid: &Grid,
    s: &Sample,
    content: Content,
    path: &Path,
    acc: &mut [f64],
) -> Result<()> {
    debug_assert_eq!(acc.len(), grid.len() * K);
    let fr = &grid.frame;
    if content == Content::Volume {
        accumulate_volume_smooth(grid, s, acc);
        return Ok(());
    }
    for k in 0..s.id.len() {
        let x = s.x[k].map(|c| c as f64);
        let (u, w) = fr.to_uw(x[0], x[2]);
        let iu = ((u - grid.u0) / grid.du).floor();
        if iu < 0.0 || iu >= grid.nu as f64 {
            continue;
        }
        let iu = iu as usize;
        let r = s.radius[k] as f64;
        let j0 = ((w - r - grid.w0) / grid.dw).floor().max(0.0);
        let j1 = ((w + r - grid.w0) / grid.dw)
            .floor()
            .min(grid.nw as f64 - 1.0);
        if j1 < j0 {
            continue;
        }
        let vs = sphere_volume(r);
        let m = s.mass[k] as f64;
        let v = s.v[k].map(|c| c as f64);
        let frozen = s.frozen[k];
        for j in j0 as usize..=j1 as usize {
            let a = grid.w0 + j as f64 * grid.dw - w;
            let vol = sphere_slab_volume(r, a, a + grid.dw);
            if vol <= 0.0 {
                continue;
            }
            let c = &mut acc[(j * grid.nu + iu) * K..(j * grid.nu + iu + 1) * K];
            c[VOL] += vol;
            if frozen {
                c[VOL_FROZEN] += vol;
                continue;
            }
            let wm = m * vol / vs;
            c[MASS] += wm;
            for d in 0..3 {
                c[MV + d] += wm * v[d];
            }
            c[MVV] += wm * v[0] * v[0];
            c[MVV + 1] += wm * v[1] * v[1];
            c[MVV + 2] += wm * v[2] * v[2];
            c[MVV + 3] += wm * v[0] * v[1];
            c[MVV + 4] += wm * v[0] * v[2];
            c[MVV + 5] += wm * v[1] * v[2];
        }
    }
    let index = IdIndex::new(s, path)?;
    let px = s.periodic[0].then_some((s.lo[0], s.hi[0]));
    let mut scratch = Vec::with_capacity(16);
    for c in 0..s.contact_a.len() {
        let (ida, idb) = (s.contact_a[c], s.contact_b[c]);
        let Some(a) = index.get(ida) else {
            bail!(
                "{}: contact {c} names particle {ida} (field id_a), which is not in the file",
                path.display()
            );
        };
        let f = s.contact_force[c].map(|v| v as f64);
        let br = s.contact_branch[c].map(|v| v as f64);
        let xa = s.x[a].map(|v| v as f64);
        // (start of the segment, its end, the branch that multiplies the force)
        let (p1, p2, b) = if idb == u32::MAX {
            if s.frozen[a] {
                continue;
            }
            // wall: the branch runs from the wall contact point to the centre of a
            (xa, sub(xa, br), br)
        } else {
            let Some(bi) = index.get(idb) else {
                bail!(
                    "{}: contact {c} names particle {idb} (field id_b), which is not in the file",
                    path.display()
                );
            };
            match (s.frozen[a], s.frozen[bi]) {
                (false, false) => (xa, sub(xa, br), br),
                (true, true) => continue,
                (fa, _) => {
                    let rr = norm(br);
                    if rr <= 0.0 {
                        continue;
                    }
                    let (ra, rb) = (s.radius[a] as f64, s.radius[bi] as f64);
                    let overlap = (ra + rb - rr).max(0.0);
                    let unit = br.map(|v| v / rr);
                    if !fa {
                        // a mobile: from x_a to the contact point, towards b
                        let dist = ra - 0.5 * overlap;
                        (xa, sub(xa, unit.map(|v| v * dist)), unit.map(|v| v * dist))
                    } else {
                        // b mobile: force on b is -f, branch x_b - c = -unit * dist;
                        // (-f) (x) (-unit dist) = f (x) unit dist
                        let xb = sub(xa, br);
                        let dist = rb - 0.5 * overlap;
                        (xb, add3(xb, unit.map(|v| v * dist)), unit.map(|v| v * dist))
                    }
                }
            }
        };
        let t = [
            f[0] * b[0],
            f[0] * b[1],
            f[0] * b[2],
            f[1] * b[0],
            f[1] * b[1],
            f[1] * b[2],
            f[2] * b[0],
            f[2] * b[1],
            f[2] * b[2],
        ];
        // across a periodic x boundary the segment continues from the other side; its
        // pieces keep their share of the whole length
        let mut pieces = [(p1, p2, 1.0), (p1, p2, 0.0)];
        if let Some((lo, hi)) = px {
            let lx = hi - lo;
            let edge = if p2[0] < lo && p1[0] >= lo {
                Some((lo, lx))
            } else if p2[0] > hi && p1[0] <= hi {
                Some((hi, -lx))
            } else {
                None
            };
            if let Some((e, shift)) = edge {
                let sc = (e - p1[0]) / (p2[0] - p1[0]);
                let c = [
                    e,
                    p1[1] + sc * (p2[1] - p1[1]),
                    p1[2] + sc * (p2[2] - p1[2]),
                ];
                pieces = [
                    (p1, c, sc),
                    (
                        [c[0] + shift, c[1], c[2]],
                        [p2[0] + shift, p2[1], p2[2]],
                        1.0 - sc,
                    ),
                ];
            }
        }
        for (a1, a2, share) in pieces {
            if share <= 0.0 {
                continue;
            }
            let q1 = fr.to_uw(a1[0], a1[2]);
            let q2 = fr.to_uw(a2[0], a2[2]);
            split_segment(grid, q1, q2, &mut scratch, |cell, frac| {
                let cc = &mut acc[cell * K + CON..cell * K + CON + 9];
                for (d, tv) in cc.iter_mut().zip(t.iter()) {
                    *d += share * frac * tv;
                }
            });
        }
    }
    Ok(())
}

/// Volumes only, each sphere spread over the cells as the product of its exact slab
/// fractions along u and along w: smooth in both directions (no jump as a centre crosses
/// a cell edge), conserving each sphere's volume inside the grid. With a periodic x axis
/// the images at +-L_x count too (a sphere across the boundary fills both ends).
fn accumulate_volume_smooth(grid: &Grid, s: &Sample, acc: &mut [f64]) {
    let fr = &grid.frame;
    let mut fu = Vec::with_capacity(8);
    let lx = s.hi[0] - s.lo[0];
    let images: &[f64] = if s.periodic[0] {
        &[-1.0, 0.0, 1.0]
    } else {
        &[0.0]
    };
    for (k, image) in (0..s.id.len()).flat_map(|k| images.iter().map(move |&i| (k, i))) {
        let x = s.x[k].map(|c| c as f64);
        let (u, w) = fr.to_uw(x[0] + image * lx, x[2]);
        let r = s.radius[k] as f64;
        let vs = sphere_volume(r);
        let i0 = ((u - r - grid.u0) / grid.du).floor().max(0.0);
        let i1 = ((u + r - grid.u0) / grid.du)
            .floor()
            .min(grid.nu as f64 - 1.0);
        let j0 = ((w - r - grid.w0) / grid.dw).floor().max(0.0);
        let j1 = ((w + r - grid.w0) / grid.dw)
            .floor()
            .min(grid.nw as f64 - 1.0);
        if i1 < i0 || j1 < j0 {
            continue;
        }
        fu.clear();
        for i in i0 as usize..=i1 as usize {
            let a = grid.u0 + i as f64 * grid.du - u;
            fu.push((i, sphere_slab_volume(r, a, a + grid.du) / vs));
        }
        for j in j0 as usize..=j1 as usize {
            let a = grid.w0 + j as f64 * grid.dw - w;
            let vz = sphere_slab_volume(r, a, a + grid.dw);
            if vz <= 0.0 {
                continue;
            }
            for &(i, f) in &fu {
                let c = (j * grid.nu + i) * K;
                acc[c + VOL] += vz * f;
                if s.frozen[k] {
                    acc[c + VOL_FROZEN] += vz * f;
                }
            }
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Averages of summed cells over `n` samples: the quantities of one cell.
#[derive(Clone, Copy, Debug, Default)]
pub struct CellMean {
    /// Volume fraction of all material.
    pub phi: f64,
    /// Volume fraction of frozen material.
    pub phi_frozen: f64,
    /// Mean velocity (lab axes), NaN where no mobile mass.
    pub v: [f64; 3],
    /// Stress, kinetic + contact, compressive positive, 3x3 row-major (lab axes).
    pub stress: [f64; 9],
    /// Kinetic part of the stress.
    pub kinetic: [f64; 9],
}

/// The cell quantities from the sums `c` of `n` samples in a cell of volume `vol`.
pub fn cell_mean(c: &[f64], n: usize, vol: f64) -> CellMean {
    let nan = f64::NAN;
    if vol <= 0.0 || n == 0 {
        return CellMean {
            phi: nan,
            phi_frozen: nan,
            v: [nan; 3],
            stress: [nan; 9],
            kinetic: [nan; 9],
        };
    }
    let nv = n as f64 * vol;
    let m = c[MASS];
    let v = if m > 0.0 {
        [c[MV] / m, c[MV + 1] / m, c[MV + 2] / m]
    } else {
        [nan; 3]
    };
    let mut kin = [0.0; 9];
    if m > 0.0 {
        let s = |a: usize, b: usize| -> f64 {
            let idx = match (a.min(b), a.max(b)) {
                (0, 0) => 0,
                (1, 1) => 1,
                (2, 2) => 2,
                (0, 1) => 3,
                (0, 2) => 4,
                _ => 5,
            };
            c[MVV + idx]
        };
        for a in 0..3 {
            for b in 0..3 {
                kin[a * 3 + b] = (s(a, b) - m * v[a] * v[b]) / nv;
            }
        }
    }
    let mut stress = [0.0; 9];
    for k in 0..9 {
        stress[k] = kin[k] + c[CON + k] / nv;
    }
    CellMean {
        phi: c[VOL] / nv,
        phi_frozen: c[VOL_FROZEN] / nv,
        v,
        stress,
        kinetic: kin,
    }
}

/// `a . S . b` for a 3x3 row-major tensor.
pub fn contract(a: [f64; 3], s: &[f64; 9], b: [f64; 3]) -> f64 {
    let mut r = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            r += a[i] * s[i * 3 + j] * b[j];
        }
    }
    r
}
