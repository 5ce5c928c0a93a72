//! Streamlines of the mean velocity field in the x-z plane.

use crate::analyze::Fields;

/// Bilinear interpolation of (vx, vz) at (x, z) from cell centres; falls back to the
/// nearest cell when a corner has no value; `None` outside or where no value.
fn velocity_at(f: &Fields, x: f64, z: f64) -> Option<(f64, f64)> {
    let g = &f.grid;
    let fx = (x - g.u0) / g.du - 0.5;
    let fz = (z - g.w0) / g.dw - 0.5;
    if fx < -0.5 || fz < -0.5 || fx > g.nu as f64 - 0.5 || fz > g.nw as f64 - 0.5 {
        return None;
    }
    let i0 = fx.floor().clamp(0.0, (g.nu.max(2) - 2) as f64) as usize;
    let j0 = fz.floor().clamp(0.0, (g.nw.max(2) - 2) as f64) as usize;
    let (i1, j1) = ((i0 + 1).min(g.nu - 1), (j0 + 1).min(g.nw - 1));
    let (ax, az) = (
        (fx - i0 as f64).clamp(0.0, 1.0),
        (fz - j0 as f64).clamp(0.0, 1.0),
    );
    let idx = |i: usize, j: usize| j * g.nu + i;
    let corners = [idx(i0, j0), idx(i1, j0), idx(i0, j1), idx(i1, j1)];
    let wts = [
        (1.0 - ax) * (1.0 - az),
        ax * (1.0 - az),
        (1.0 - ax) * az,
        ax * az,
    ];
    if corners.iter().all(|&c| f.vx[c].is_finite()) {
        let vx = corners.iter().zip(wts).map(|(&c, w)| w * f.vx[c]).sum();
        let vz = corners.iter().zip(wts).map(|(&c, w)| w * f.vz[c]).sum();
        return Some((vx, vz));
    }
    let ni = (fx.round().max(0.0) as usize).min(g.nu - 1);
    let nj = (fz.round().max(0.0) as usize).min(g.nw - 1);
    let c = idx(ni, nj);
    (f.vx[c].is_finite()).then(|| (f.vx[c], f.vz[c]))
}

fn trace(f: &Fields, start: (f64, f64), ds: f64, sign: f64, max_steps: usize) -> Vec<(f64, f64)> {
    let mut pts = vec![start];
    let mut p = start;
    let dir = |p: (f64, f64)| -> Option<(f64, f64)> {
        let (vx, vz) = velocity_at(f, p.0, p.1)?;
        let s = (vx * vx + vz * vz).sqrt();
        (s > 0.0 && s.is_finite()).then(|| (sign * vx / s, sign * vz / s))
    };
    for _ in 0..max_steps {
        let Some(k1) = dir(p) else { break };
        let mid = (p.0 + 0.5 * ds * k1.0, p.1 + 0.5 * ds * k1.1);
        let Some(k2) = dir(mid) else { break };
        p = (p.0 + ds * k2.0, p.1 + ds * k2.1);
        if velocity_at(f, p.0, p.1).is_none() {
            break;
        }
        pts.push(p);
    }
    pts
}

/// Streamlines through seeds spread over the depth of the heap at 30% and 70% of its
/// length, traced both ways with second-order steps of d/4.
pub(crate) fn streamlines(f: &Fields, d: f64) -> Vec<Vec<(f64, f64)>> {
    let g = &f.grid;
    let lx = g.nu as f64 * g.du;
    let mut out = Vec::new();
    let max_steps = (8.0 * (lx + g.nw as f64 * g.dw) / d) as usize + 10;
    for frac in [0.3, 0.7] {
        let x = g.u0 + frac * lx;
        let i = (((x - g.u0) / g.du) as usize).min(g.nu - 1);
        // dense part of the column
        let rows: Vec<usize> = (0..g.nw)
            .filter(|&j| f.phi[j * g.nu + i] >= 0.3 && f.vx[j * g.nu + i].is_finite())
            .collect();
        let (Some(&j0), Some(&j1)) = (rows.first(), rows.last()) else {
            continue;
        };
        let (z0, z1) = (
            g.w0 + (j0 as f64 + 0.5) * g.dw,
            g.w0 + (j1 as f64 + 0.5) * g.dw,
        );
        let nseed = 8usize;
        for k in 0..nseed {
            let z = z0 + (z1 - z0) * (k as f64 + 0.5) / nseed as f64;
            let mut back = trace(f, (x, z), 0.25 * d, -1.0, max_steps);
            back.reverse();
            let fwd = trace(f, (x, z), 0.25 * d, 1.0, max_steps);
            back.extend_from_slice(&fwd[1..]);
            if back.len() > 2 {
                out.push(back);
            }
        }
    }
    out
}
