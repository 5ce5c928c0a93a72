//! Geometry of the averaging: frames in the x-z plane, grids of cells in such a frame,
//! the exact volume of a sphere between two parallel planes, the area of a cell inside the
//! simulation box, and the split of a branch line among the cells it crosses.

use std::f64::consts::PI;

/// An orthonormal frame in the x-z plane: `u` along `t`, `w` along `n`, both measured from
/// `origin` (an (x, z) point). The y axis is left alone (the averages span the full width).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Origin (x, z).
    pub origin: [f64; 2],
    /// Unit vector of the u axis, (x, z) components.
    pub t: [f64; 2],
    /// Unit vector of the w axis, (x, z) components.
    pub n: [f64; 2],
}

impl Frame {
    /// The lab frame: u = x, w = z (upwards).
    pub fn lab() -> Self {
        Frame {
            origin: [0.0, 0.0],
            t: [1.0, 0.0],
            n: [0.0, 1.0],
        }
    }

    /// The frame of a free surface through `origin` inclined at `theta` (radians) to the
    /// horizontal, descending towards +x for theta > 0: u = x_p runs down the surface,
    /// w = z_p is the depth normal to it (positive into the heap).
    pub fn surface(origin: [f64; 2], theta: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Frame {
            origin,
            t: [c, -s],
            n: [-s, -c],
        }
    }

    /// (u, w) of an (x, z) point.
    #[inline]
    pub fn to_uw(&self, x: f64, z: f64) -> (f64, f64) {
        let dx = x - self.origin[0];
        let dz = z - self.origin[1];
        (
            dx * self.t[0] + dz * self.t[1],
            dx * self.n[0] + dz * self.n[1],
        )
    }

    /// (x, z) of a (u, w) point.
    #[inline]
    pub fn to_xz(&self, u: f64, w: f64) -> (f64, f64) {
        (
            self.origin[0] + u * self.t[0] + w * self.n[0],
            self.origin[1] + u * self.t[1] + w * self.n[1],
        )
    }

    /// The u axis as a 3-vector (y component 0).
    pub fn t3(&self) -> [f64; 3] {
        [self.t[0], 0.0, self.t[1]]
    }

    /// The w axis as a 3-vector (y component 0).
    pub fn n3(&self) -> [f64; 3] {
        [self.n[0], 0.0, self.n[1]]
    }
}

/// Cells `[u0 + i du, u0 + (i+1) du) x [w0 + j dw, w0 + (j+1) dw)` of a frame, spanning
/// `width` along y. Cell index `j * nu + i`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The frame.
    pub frame: Frame,
    /// Lower u edge.
    pub u0: f64,
    /// Cell length along u.
    pub du: f64,
    /// Number of cells along u.
    pub nu: usize,
    /// Lower w edge.
    pub w0: f64,
    /// Cell length along w.
    pub dw: f64,
    /// Number of cells along w.
    pub nw: usize,
    /// Extent along y.
    pub width: f64,
}

impl Grid {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nu * self.nw
    }

    /// Whether the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// u of the centre of column `i`.
    pub fn u_centre(&self, i: usize) -> f64 {
        self.u0 + (i as f64 + 0.5) * self.du
    }

    /// w of the centre of row `j`.
    pub fn w_centre(&self, j: usize) -> f64 {
        self.w0 + (j as f64 + 0.5) * self.dw
    }

    /// Volume of each cell inside the box `[lo_x, hi_x] x [lo_z, hi_z]` (times the width),
    /// and the fraction of the cell's full volume this is.
    pub fn cell_volumes(&self, lo: [f64; 2], hi: [f64; 2]) -> (Vec<f64>, Vec<f64>) {
        let full = self.du * self.dw;
        let mut vol = Vec::with_capacity(self.len());
        let mut frac = Vec::with_capacity(self.len());
        for j in 0..self.nw {
            for i in 0..self.nu {
                let (ua, ub) = (
                    self.u0 + i as f64 * self.du,
                    self.u0 + (i + 1) as f64 * self.du,
                );
                let (wa, wb) = (
                    self.w0 + j as f64 * self.dw,
                    self.w0 + (j + 1) as f64 * self.dw,
                );
                let poly: Vec<[f64; 2]> = [(ua, wa), (ub, wa), (ub, wb), (ua, wb)]
                    .iter()
                    .map(|&(u, w)| {
                        let (x, z) = self.frame.to_xz(u, w);
                        [x, z]
                    })
                    .collect();
                let a = polygon_area(&clip_to_box(&poly, lo, hi));
                vol.push(a * self.width);
                frac.push((a / full).clamp(0.0, 1.0));
            }
        }
        (vol, frac)
    }
}

/// Volume of a sphere of radius `r` between the planes at signed distances `a < b` from its
/// centre (exact spherical segment; the planes are clipped to the sphere).
#[inline]
pub fn sphere_slab_volume(r: f64, a: f64, b: f64) -> f64 {
    let a = a.clamp(-r, r);
    let b = b.clamp(-r, r);
    if b <= a {
        return 0.0;
    }
    let f = |h: f64| PI * (r * r * h - h * h * h / 3.0);
    f(b) - f(a)
}

/// Volume of a sphere.
#[inline]
pub fn sphere_volume(r: f64) -> f64 {
    4.0 / 3.0 * PI * r * r * r
}

/// Sutherland-Hodgman clip of a convex or simple polygon to an axis-aligned box.
pub(crate) fn clip_to_box(poly: &[[f64; 2]], lo: [f64; 2], hi: [f64; 2]) -> Vec<[f64; 2]> {
    let mut out = poly.to_vec();
    // (axis, bound, keep values >= bound?)
    for &(axis, bound, keep_above) in &[
        (0, lo[0], true),
        (0, hi[0], false),
        (1, lo[1], true),
        (1, hi[1], false),
    ] {
        let input = std::mem::take(&mut out);
        if input.is_empty() {
            break;
        }
        let inside = |p: &[f64; 2]| {
            if keep_above {
                p[axis] >= bound
            } else {
                p[axis] <= bound
            }
        };
        for k in 0..input.len() {
            let cur = input[k];
            let prev = input[(k + input.len() - 1) % input.len()];
            let (ci, pi) = (inside(&cur), inside(&prev));
            if ci != pi {
                let s = (bound - prev[axis]) / (cur[axis] - prev[axis]);
                out.push([
                    prev[0] + s * (cur[0] - prev[0]),
                    prev[1] + s * (cur[1] - prev[1]),
                ]);
            }
            if ci {
                out.push(cur);
            }
        }
    }
    out
}

/// Area of a polygon (shoelace, absolute value).
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    let mut a = 0.0;
    for k in 0..poly.len() {
        let p = poly[k];
        let q = poly[(k + 1) % poly.len()];
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a.abs()
}

/// Splits the segment `p1 -> p2` (points in (u, w) of `grid`'s frame) among the cells it
/// crosses: calls `add(cell, fraction)` with the fraction of its length inside each cell.
/// Parts outside the grid are dropped. A segment of zero length goes whole to the cell
/// that holds it. `scratch` is a reusable buffer.
pub fn split_segment(
    grid: &Grid,
    p1: (f64, f64),
    p2: (f64, f64),
    scratch: &mut Vec<f64>,
    mut add: impl FnMut(usize, f64),
) {
    let (u_lo, u_hi) = (grid.u0, grid.u0 + grid.nu as f64 * grid.du);
    let (w_lo, w_hi) = (grid.w0, grid.w0 + grid.nw as f64 * grid.dw);
    let cell_of = |u: f64, w: f64| -> Option<usize> {
        let i = ((u - grid.u0) / grid.du).floor();
        let j = ((w - grid.w0) / grid.dw).floor();
        if i < 0.0 || j < 0.0 || i >= grid.nu as f64 || j >= grid.nw as f64 {
            None
        } else {
            Some(j as usize * grid.nu + i as usize)
        }
    };
    let (du, dw) = (p2.0 - p1.0, p2.1 - p1.1);
    let len2 = du * du + dw * dw;
    let scale = grid.du.min(grid.dw);
    if len2 <= (1e-12 * scale) * (1e-12 * scale) {
        if let Some(c) = cell_of(p1.0, p1.1) {
            add(c, 1.0);
        }
        return;
    }
    // Liang-Barsky clip of s in [0, 1] to the grid's rectangle
    let (mut s0, mut s1) = (0.0f64, 1.0f64);
    for &(d, a, lo, hi) in &[(du, p1.0, u_lo, u_hi), (dw, p1.1, w_lo, w_hi)] {
        if d == 0.0 {
            if a < lo || a >= hi {
                return;
            }
        } else {
            let (mut ta, mut tb) = ((lo - a) / d, (hi - a) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            s0 = s0.max(ta);
            s1 = s1.min(tb);
        }
    }
    if s1 <= s0 {
        return;
    }
    scratch.clear();
    scratch.push(s0);
    for &(d, a, origin, step, n) in &[
        (du, p1.0, grid.u0, grid.du, grid.nu),
        (dw, p1.1, grid.w0, grid.dw, grid.nw),
    ] {
        if d == 0.0 || n <= 1 {
            continue;
        }
        let (ua, ub) = (a + s0 * d, a + s1 * d);
        let (lo, hi) = if ua < ub { (ua, ub) } else { (ub, ua) };
        let k0 = ((lo - origin) / step).ceil().max(1.0) as usize;
        let k1 = (((hi - origin) / step).floor() as usize).min(n - 1);
        for k in k0..=k1 {
            let line = origin + k as f64 * step;
            let s = (line - a) / d;
            if s > s0 && s < s1 {
                scratch.push(s);
            }
        }
    }
    scratch.push(s1);
    scratch.sort_by(|a, b| a.partial_cmp(b).unwrap());
    for k in 0..scratch.len() - 1 {
        let (sa, sb) = (scratch[k], scratch[k + 1]);
        if sb <= sa {
            continue;
        }
        let sm = 0.5 * (sa + sb);
        if let Some(c) = cell_of(p1.0 + sm * du, p1.1 + sm * dw) {
            add(c, sb - sa);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_volumes_add_up_and_match_caps() {
        let r = 0.7;
        let v = sphere_volume(r);
        assert!((sphere_slab_volume(r, -1.0, 1.0) - v).abs() < 1e-12);
        assert!((sphere_slab_volume(r, 0.0, 5.0) - v / 2.0).abs() < 1e-12);
        // cap of height h: pi h^2 (3r - h) / 3
        let h = 0.2;
        let cap = PI * h * h * (3.0 * r - h) / 3.0;
        assert!((sphere_slab_volume(r, r - h, r) - cap).abs() < 1e-12);
        let parts: f64 = (0..10)
            .map(|k| sphere_slab_volume(r, -r + k as f64 * 0.14, -r + (k + 1) as f64 * 0.14))
            .sum();
        assert!((parts - v).abs() < 1e-12);
    }

    #[test]
    fn tilted_cells_clipped_by_the_floor() {
        let g = Grid {
            frame: Frame::surface([0.0, 1.0], 0.3),
            u0: -0.5,
            du: 1.0,
            nu: 1,
            w0: 0.0,
            dw: 0.1,
            nw: 20,
            width: 2.0,
        };
        let (vol, frac) = g.cell_volumes([-10.0, 0.0], [10.0, 10.0]);
        // the first rows lie wholly above the floor z = 0
        assert!((vol[0] - 0.2).abs() < 1e-12 && (frac[0] - 1.0).abs() < 1e-12);
        // the floor z = 0 lies at depth (1 - u sin t) / cos t below the surface point u
        let deepest_full = (1.0 - 0.5 * 0.3f64.sin()) / 0.3f64.cos();
        for (j, f) in frac.iter().enumerate() {
            if (j as f64 + 1.0) * 0.1 <= deepest_full {
                assert!((f - 1.0).abs() < 1e-12, "row {j}");
            }
        }
        assert!(frac[9] < 1.0 && frac[9] > 0.0);
        assert!(frac[19] == 0.0);
    }

    #[test]
    fn segments_split_by_length() {
        let g = Grid {
            frame: Frame::lab(),
            u0: 0.0,
            du: 1.0,
            nu: 2,
            w0: 0.0,
            dw: 1.0,
            nw: 2,
            width: 1.0,
        };
        let mut got = vec![0.0; 4];
        let mut buf = Vec::new();
        split_segment(&g, (0.5, 0.25), (1.5, 1.75), &mut buf, |c, f| got[c] += f);
        // crosses u = 1 at s = 0.5, w = 1 at s = 0.5: half in cell 0, half in cell 3
        assert!(
            (got[0] - 0.5).abs() < 1e-12 && (got[3] - 0.5).abs() < 1e-12,
            "{got:?}"
        );
        let mut got = vec![0.0; 4];
        split_segment(&g, (0.5, -1.0), (0.5, 0.5), &mut buf, |c, f| got[c] += f);
        assert!((got[0] - 1.0 / 3.0).abs() < 1e-12, "{got:?}");
    }
}
