//! Non-overlapping placement of spheres in a box region, shared by the inserters and the
//! rough base: a uniform hash grid of the spheres already there (periodic axes by minimum
//! image), reused between calls.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use talus_engine::vec3::Vec3;

/// A multiply-rotate hash of the cells' integer keys (the standard library's SipHash,
/// made to resist chosen keys, cost most of a placement test).
#[derive(Default, Clone, Copy)]
struct CellHasher(u64);

impl CellHasher {
    #[inline(always)]
    fn mix(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.mix(b as u64);
        }
    }
    fn write_i64(&mut self, v: i64) {
        self.mix(v as u64);
    }
    fn write_usize(&mut self, v: usize) {
        self.mix(v as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// Spheres already present near a region, for overlap tests.
#[derive(Default, Debug)]
pub struct Placement {
    cell: f64,
    periodic: [Option<(f64, f64)>; 3],
    /// Some periodic axis has fewer than three cells (neighbouring cells then repeat).
    wraps_onto_itself: bool,
    grid: HashMap<[i64; 3], Vec<usize>, BuildHasherDefault<CellHasher>>,
    spheres: Vec<(Vec3, f64)>,
}

impl Placement {
    /// Starts over with cells of `cell` (at least the largest diameter present or to
    /// come) and the periodic axes given as `(lo, length)`.
    pub fn reset(&mut self, cell: f64, periodic: [Option<(f64, f64)>; 3]) {
        self.cell = cell;
        self.periodic = periodic;
        self.wraps_onto_itself = (0..3).any(|a| self.periodic_cells(a).is_some_and(|n| n < 3));
        for v in self.grid.values_mut() {
            v.clear();
        }
        self.spheres.clear();
    }

    /// Cells along a periodic axis (each at least `cell` wide).
    fn periodic_cells(&self, a: usize) -> Option<i64> {
        self.periodic[a].map(|(_, l)| ((l / self.cell).floor() as i64).max(1))
    }

    fn key(&self, x: Vec3) -> [i64; 3] {
        std::array::from_fn(|a| match (self.periodic[a], self.periodic_cells(a)) {
            (Some((lo, l)), Some(nc)) => {
                (((x[a] - lo) / l * nc as f64).floor() as i64).rem_euclid(nc)
            }
            _ => (x[a] / self.cell).floor() as i64,
        })
    }

    /// Adds a sphere.
    pub fn add(&mut self, x: Vec3, r: f64) {
        let k = self.key(x);
        self.spheres.push((x, r));
        let n = self.spheres.len() - 1;
        self.grid.entry(k).or_default().push(n);
    }

    /// `true` when a sphere at `x` of radius `r` overlaps none present (nor comes closer
    /// than `gap`).
    pub fn fits(&self, x: Vec3, r: f64, gap: f64) -> bool {
        let k = self.key(x);
        // the 27 neighbouring cells, each once (a periodic axis of fewer than three cells
        // wraps onto the same cells)
        let mut keys = [[0i64; 3]; 27];
        let mut nk = 0;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let mut kk = [k[0] + dx, k[1] + dy, k[2] + dz];
                    for (a, c) in kk.iter_mut().enumerate() {
                        if let Some(nc) = self.periodic_cells(a) {
                            *c = c.rem_euclid(nc);
                        }
                    }
                    // (only a periodic axis of fewer than three cells repeats a cell)
                    if !self.wraps_onto_itself || !keys[..nk].contains(&kk) {
                        keys[nk] = kk;
                        nk += 1;
                    }
                }
            }
        }
        for kk in &keys[..nk] {
            let Some(list) = self.grid.get(kk) else {
                continue;
            };
            for &s in list {
                let (y, ry) = self.spheres[s];
                let mut d2 = 0.0;
                for a in 0..3 {
                    let mut d = x[a] - y[a];
                    if let Some((_, l)) = self.periodic[a] {
                        d -= l * (d / l).round();
                    }
                    d2 += d * d;
                }
                let lim = r + ry + gap;
                if d2 < lim * lim {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_across_a_periodic_boundary() {
        let mut p = Placement::default();
        p.reset(0.1, [None, Some((0.0, 1.0)), None]);
        p.add([0.5, 0.99, 0.5], 0.05);
        assert!(!p.fits([0.5, 0.02, 0.5], 0.05, 0.0));
        assert!(p.fits([0.5, 0.2, 0.5], 0.05, 0.0));
        assert!(!p.fits([0.55, 0.95, 0.5], 0.05, 0.0));
        assert!(p.fits([0.7, 0.99, 0.5], 0.05, 0.0));
    }
}
