//! The pipeline of `analyze_run`: two passes over the samples (the lab-frame grids for the
//! free surface and the maps, then the bins of the rotated frame), block averages, fits.

use crate::accum::{accumulate, cell_mean, contract, CellMean, Content, K, MASS, VOL};
use crate::geom::{sphere_volume, Frame, Grid};
use crate::input::{read_run_info, read_sample, read_thermo, select_samples, RunInfo, Thermo};
use crate::stats::{block_stderr, fit_line, median, LineFit};
use crate::AnalyzeOptions;
use anyhow::{bail, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Everything about the run that the analysis needs besides the sums.
pub(crate) struct RunContext {
    pub info: RunInfo,
    pub thermo: Option<Thermo>,
    pub thermo_error: Option<String>,
    pub samples: Vec<(u64, PathBuf)>,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    /// Mean diameter of mobile particles.
    pub d: f64,
    /// Mean density of mobile particles.
    pub rho_p: f64,
}

/// The free surface found over the central region.
#[derive(Clone, Debug)]
pub(crate) struct Surface {
    /// x of the columns.
    pub x: Vec<f64>,
    /// Surface height of each column (NaN where none was found).
    pub z: Vec<f64>,
    /// Bulk volume fraction of each column.
    pub phi_bulk: Vec<f64>,
    /// z_s = intercept + slope x.
    pub fit: LineFit,
    /// Angle to the horizontal (radians), positive when descending towards +x.
    pub theta: f64,
    /// Its standard error (radians).
    pub theta_se: f64,
}

/// One bin of the depth profiles (all in the run's units; depths also in d).
#[derive(Clone, Debug, Default)]
pub struct Bin {
    /// Upper edge of the slab (depth z_p, length units).
    pub z_top: f64,
    /// Lower edge of the slab.
    pub z_bottom: f64,
    /// Centre depth.
    pub z: f64,
    /// Fraction of the slab's volume inside the simulation box.
    pub inside: f64,
    /// Whether the bin enters the fits: wholly inside the box, below the surface (centre
    /// z_p > 0), phi >= 0.2, frozen material under 1% of the material, sigma_zz > 0.
    pub valid: bool,
    /// Volume fraction (all material).
    pub phi: f64,
    /// Its standard error.
    pub phi_se: f64,
    /// Volume fraction of frozen (base) material.
    pub phi_frozen: f64,
    /// Mass-weighted mean velocity down the surface.
    pub v_xp: f64,
    /// Its standard error.
    pub v_xp_se: f64,
    /// Mean velocity along z_p (into the heap).
    pub v_zp: f64,
    /// Its standard error.
    pub v_zp_se: f64,
    /// Shear rate -d v_xp / d z_p (positive where v_xp falls with depth).
    pub shear_rate: f64,
    /// Its standard error.
    pub shear_rate_se: f64,
    /// Normal stress n.sigma.n.
    pub sigma_zz: f64,
    /// Its standard error.
    pub sigma_zz_se: f64,
    /// Shear stress t.sigma.n.
    pub tau_xz: f64,
    /// Its standard error.
    pub tau_xz_se: f64,
    /// Normal stress along the flow, t.sigma.t.
    pub sigma_xx: f64,
    /// Kinetic part of sigma_zz.
    pub kinetic_zz: f64,
    /// Kinetic part of tau_xz.
    pub kinetic_xz: f64,
    /// Inertial number |gamma_dot| d / sqrt(sigma_zz / rho_p).
    pub inertial: f64,
    /// Its standard error.
    pub inertial_se: f64,
    /// Friction coefficient tau_xz / sigma_zz.
    pub mu: f64,
    /// Its standard error.
    pub mu_se: f64,
}

/// The 2D maps over the heap (lab frame cells).
#[derive(Clone, Debug)]
pub(crate) struct Fields {
    pub grid: Grid,
    pub phi: Vec<f64>,
    pub vx: Vec<f64>,
    pub vz: Vec<f64>,
    pub speed: Vec<f64>,
    pub shear_rate: Vec<f64>,
    pub sigma_nn: Vec<f64>,
    pub inertial: Vec<f64>,
    /// Height below which the maps are drawn (highest cell with material, plus margin).
    pub z_top: f64,
}

/// Results of the analysis of one run.
pub(crate) struct Analysis {
    pub ctx: RunContext,
    pub opts_resolved: Resolved,
    pub surface: Surface,
    pub frame: Frame,
    pub bins: Vec<Bin>,
    pub fields: Fields,
    pub streamlines: Vec<Vec<(f64, f64)>>,
    pub n_blocks: usize,
    pub sample_times: Vec<f64>,
}

/// Options with the run's defaults filled in.
#[derive(Clone, Debug)]
pub(crate) struct Resolved {
    pub x_centre: f64,
    pub length: f64,
    pub h: f64,
}

pub(crate) fn load_context(run_dir: &Path, opts: &AnalyzeOptions) -> Result<RunContext> {
    let info = read_run_info(run_dir)?;
    // a missing thermo.csv only leaves the rates out; a malformed one is an error
    let (thermo, thermo_error) = if run_dir.join("thermo.csv").exists() {
        (Some(read_thermo(run_dir)?), None)
    } else {
        (
            None,
            Some(format!(
                "{} is missing: no inflow and outflow rates",
                run_dir.join("thermo.csv").display()
            )),
        )
    };
    let samples = select_samples(run_dir, &opts.samples)?;
    let last = read_sample(&samples[samples.len() - 1].1)?;
    let mut dsum = 0.0;
    let mut rsum = 0.0;
    let mut n = 0usize;
    for k in 0..last.id.len() {
        if last.frozen[k] {
            continue;
        }
        let r = last.radius[k] as f64;
        dsum += 2.0 * r;
        rsum += last.mass[k] as f64 / sphere_volume(r);
        n += 1;
    }
    if n == 0 {
        bail!(
            "{}: no mobile particles in the last selected sample",
            samples[samples.len() - 1].1.display()
        );
    }
    Ok(RunContext {
        info,
        thermo,
        thermo_error,
        samples,
        lo: last.lo,
        hi: last.hi,
        d: dsum / n as f64,
        rho_p: rsum / n as f64,
    })
}

/// Sums of all samples on several grids at once, per sample or in total.
fn sums_over_samples(
    ctx: &RunContext,
    grids: &[(&Grid, Content)],
) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
    let zero: Vec<Vec<f64>> = grids.iter().map(|(g, _)| vec![0.0; g.len() * K]).collect();
    let per: Vec<(usize, f64, Vec<Vec<f64>>)> = ctx
        .samples
        .par_iter()
        .enumerate()
        .map(|(i, (_, path))| -> Result<(usize, f64, Vec<Vec<f64>>)> {
            let s = read_sample(path)?;
            check_box(ctx, &s, path)?;
            let mut acc = zero.clone();
            for ((g, content), a) in grids.iter().zip(acc.iter_mut()) {
                accumulate(g, &s, *content, path, a)?;
            }
            Ok((i, s.time, acc))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut times = vec![0.0; ctx.samples.len()];
    let mut total = zero;
    for (i, t, acc) in per {
        times[i] = t;
        for (tot, a) in total.iter_mut().zip(acc) {
            for (x, y) in tot.iter_mut().zip(a) {
                *x += y;
            }
        }
    }
    Ok((total, times))
}

fn check_box(ctx: &RunContext, s: &talus_formats::samples::Sample, path: &Path) -> Result<()> {
    for a in 0..3 {
        let tol = 1e-9 * (ctx.hi[a] - ctx.lo[a]).abs().max(1.0);
        if (s.lo[a] - ctx.lo[a]).abs() > tol || (s.hi[a] - ctx.hi[a]).abs() > tol {
            bail!(
                "{}: box differs from the other samples (axis {a}: {}..{} against {}..{})",
                path.display(),
                s.lo[a],
                s.hi[a],
                ctx.lo[a],
                ctx.hi[a]
            );
        }
    }
    Ok(())
}

pub(crate) fn resolve(ctx: &RunContext, opts: &AnalyzeOptions) -> Result<Resolved> {
    let lx = ctx.hi[0] - ctx.lo[0];
    let x_centre = opts.region_centre_x.unwrap_or(ctx.lo[0] + 0.625 * lx);
    let length = opts.region_length.unwrap_or(0.25 * lx);
    let h = opts.bin_thickness.unwrap_or(ctx.d);
    if length <= 0.0 || !length.is_finite() {
        bail!("analysis region length must be positive, got {length}");
    }
    if h <= 0.0 || !h.is_finite() {
        bail!("bin thickness must be positive, got {h}");
    }
    if x_centre - 0.5 * length < ctx.lo[0] - 1e-9 * lx
        || x_centre + 0.5 * length > ctx.hi[0] + 1e-9 * lx
    {
        bail!(
            "analysis region {}..{} lies outside the box {}..{} along x",
            x_centre - 0.5 * length,
            x_centre + 0.5 * length,
            ctx.lo[0],
            ctx.hi[0]
        );
    }
    Ok(Resolved {
        x_centre,
        length,
        h,
    })
}

/// Surface from the summed volumes of the surface grid (lab frame, columns and cells d/4):
/// per window 1 d wide along x (one starting at every column) the volume fraction smoothed
/// over 1 d in z, its bulk value (the median where it exceeds half its maximum), and the
/// highest height where it falls to half the bulk value (the median of the windows' bulk
/// values: one level for the whole region). The windows overlap, so the fit's standard
/// errors are scaled by sqrt(windows per d) (one independent height per d).
pub(crate) fn find_surface(grid: &Grid, sums: &[f64], n: usize, d: f64) -> Surface {
    let vol = grid.du * grid.dw * grid.width;
    let m = ((d / grid.dw).round() as usize).max(1);
    let lo_half = m / 2;
    // windows 1 d wide along x, starting at every narrow column
    let mx = ((d / grid.du).round() as usize).clamp(1, grid.nu);
    let nwin = grid.nu + 1 - mx;
    let mut profiles = Vec::with_capacity(nwin);
    let mut bulks = Vec::with_capacity(nwin);
    for i in 0..nwin {
        let phi: Vec<f64> = (0..grid.nw)
            .map(|j| {
                (i..i + mx)
                    .map(|c| sums[(j * grid.nu + c) * K + VOL])
                    .sum::<f64>()
                    / (mx as f64 * n as f64 * vol)
            })
            .collect();
        // running mean of width m cells, evaluated at the cell boundaries k = 0..=nw
        let s: Vec<f64> = (0..=grid.nw)
            .map(|k| {
                let mut acc = 0.0;
                for c in 0..m {
                    let j = k as isize - lo_half as isize + c as isize;
                    if j >= 0 && (j as usize) < grid.nw {
                        acc += phi[j as usize];
                    }
                }
                acc / m as f64
            })
            .collect();
        let smax = s.iter().copied().fold(0.0, f64::max);
        let bulk = if smax > 0.0 {
            median(
                &s.iter()
                    .copied()
                    .filter(|&v| v >= 0.5 * smax)
                    .collect::<Vec<_>>(),
            )
        } else {
            f64::NAN
        };
        profiles.push(s);
        bulks.push(bulk);
    }
    let half = 0.5 * median(&bulks);
    let mut xs = Vec::with_capacity(grid.nu);
    let mut zs = Vec::with_capacity(grid.nu);
    for (i, s) in profiles.iter().enumerate() {
        xs.push(grid.u0 + (i as f64 + 0.5 * mx as f64) * grid.du);
        let mut z = f64::NAN;
        if half > 0.0 {
            for k in (0..grid.nw).rev() {
                if s[k] >= half && s[k + 1] < half {
                    let zb = grid.w0 + k as f64 * grid.dw;
                    z = zb + grid.dw * (s[k] - half) / (s[k] - s[k + 1]);
                    break;
                }
            }
        }
        zs.push(z);
    }
    let mut fit = fit_line(&xs, &zs).unwrap_or_else(LineFit::none);
    // overlapping windows: one independent height per window width
    let overlap = (mx as f64).sqrt();
    fit.slope_se *= overlap;
    fit.intercept_se *= overlap;
    let theta = (-fit.slope).atan();
    let theta_se = fit.slope_se / (1.0 + fit.slope * fit.slope);
    Surface {
        x: xs,
        z: zs,
        phi_bulk: bulks,
        fit,
        theta,
        theta_se,
    }
}

/// Derived profile quantities from per-bin sums over `n` samples.
#[derive(Clone, Debug)]
struct Derived {
    phi: Vec<f64>,
    phi_frozen: Vec<f64>,
    mass: Vec<f64>,
    v_xp: Vec<f64>,
    v_zp: Vec<f64>,
    sigma_zz: Vec<f64>,
    tau_xz: Vec<f64>,
    sigma_xx: Vec<f64>,
    kin_zz: Vec<f64>,
    kin_xz: Vec<f64>,
    shear_rate: Vec<f64>,
    inertial: Vec<f64>,
    mu: Vec<f64>,
}

fn derive(grid: &Grid, vols: &[f64], sums: &[f64], n: usize, d: f64, rho_p: f64) -> Derived {
    let nb = grid.nw;
    let t3 = grid.frame.t3();
    let n3 = grid.frame.n3();
    let mut out = Derived {
        phi: vec![f64::NAN; nb],
        phi_frozen: vec![f64::NAN; nb],
        mass: vec![0.0; nb],
        v_xp: vec![f64::NAN; nb],
        v_zp: vec![f64::NAN; nb],
        sigma_zz: vec![f64::NAN; nb],
        tau_xz: vec![f64::NAN; nb],
        sigma_xx: vec![f64::NAN; nb],
        kin_zz: vec![f64::NAN; nb],
        kin_xz: vec![f64::NAN; nb],
        shear_rate: vec![f64::NAN; nb],
        inertial: vec![f64::NAN; nb],
        mu: vec![f64::NAN; nb],
    };
    for j in 0..nb {
        let c = &sums[j * K..(j + 1) * K];
        let cm: CellMean = cell_mean(c, n, vols[j]);
        out.phi[j] = cm.phi;
        out.phi_frozen[j] = cm.phi_frozen;
        out.mass[j] = c[MASS];
        if c[MASS] > 0.0 && vols[j] > 0.0 {
            out.v_xp[j] = dot(cm.v, t3);
            out.v_zp[j] = dot(cm.v, n3);
            out.sigma_zz[j] = contract(n3, &cm.stress, n3);
            out.tau_xz[j] = contract(t3, &cm.stress, n3);
            out.sigma_xx[j] = contract(t3, &cm.stress, t3);
            out.kin_zz[j] = contract(n3, &cm.kinetic, n3);
            out.kin_xz[j] = contract(t3, &cm.kinetic, n3);
        } else if vols[j] > 0.0 {
            // no mobile mass: the contact part alone (normally zero)
            out.sigma_zz[j] = contract(n3, &cm.stress, n3);
            out.tau_xz[j] = contract(t3, &cm.stress, n3);
            out.sigma_xx[j] = contract(t3, &cm.stress, t3);
        }
    }
    let h = grid.dw;
    // a neighbour enters the difference if it holds some mobile material (not a sliver)
    let usable = |k: usize| {
        out.v_xp[k].is_finite()
            && vols[k] > 0.0
            && out.mass[k] / (rho_p * vols[k] * n as f64) >= 1e-3
    };
    for j in 0..nb {
        let up = if j > 0 && usable(j - 1) {
            Some(j - 1)
        } else {
            None
        };
        let dn = if j + 1 < nb && usable(j + 1) {
            Some(j + 1)
        } else {
            None
        };
        if !out.v_xp[j].is_finite() {
            continue;
        }
        out.shear_rate[j] = match (up, dn) {
            (Some(a), Some(b)) => -(out.v_xp[b] - out.v_xp[a]) / (2.0 * h),
            (None, Some(b)) => -(out.v_xp[b] - out.v_xp[j]) / h,
            (Some(a), None) => -(out.v_xp[j] - out.v_xp[a]) / h,
            (None, None) => f64::NAN,
        };
        let s = out.sigma_zz[j];
        if s > 0.0 && out.shear_rate[j].is_finite() {
            out.inertial[j] = out.shear_rate[j].abs() * d / (s / rho_p).sqrt();
        }
        if s != 0.0 && s.is_finite() {
            out.mu[j] = out.tau_xz[j] / s;
        }
    }
    out
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The bins of the rotated frame over the region.
pub(crate) fn bin_grid(
    ctx: &RunContext,
    res: &Resolved,
    frame: Frame,
) -> (Grid, Vec<f64>, Vec<f64>) {
    let h = res.h;
    let width = ctx.hi[1] - ctx.lo[1];
    let w0 = -2.0 * h;
    let span = (ctx.hi[0] - ctx.lo[0]) + (ctx.hi[2] - ctx.lo[2]);
    let nmax = ((span / h).ceil() as usize + 4).min(100_000);
    let mut g = Grid {
        frame,
        u0: -0.5 * res.length,
        du: res.length,
        nu: 1,
        w0,
        dw: h,
        nw: nmax,
        width,
    };
    let (vol, frac) = g.cell_volumes([ctx.lo[0], ctx.lo[2]], [ctx.hi[0], ctx.hi[2]]);
    // keep rows down to the last one with any volume inside the box
    let last = frac.iter().rposition(|&f| f > 0.0).map_or(1, |k| k + 1);
    g.nw = last;
    (g, vol[..last].to_vec(), frac[..last].to_vec())
}

pub(crate) fn run_analysis(run_dir: &Path, opts: &AnalyzeOptions) -> Result<Analysis> {
    let ctx = load_context(run_dir, opts)?;
    let res = resolve(&ctx, opts)?;
    let d = ctx.d;
    let lx = ctx.hi[0] - ctx.lo[0];
    let lz = ctx.hi[2] - ctx.lo[2];
    let width = ctx.hi[1] - ctx.lo[1];
    // pass 1: surface grid (central region, dz = d/4) and map grid (whole box, ~1 d cells)
    let ncol = (4 * (res.length / d).round() as usize).max(8);
    let dzs = d / 4.0;
    let surf_grid = Grid {
        frame: Frame::lab(),
        u0: res.x_centre - 0.5 * res.length,
        du: res.length / ncol as f64,
        nu: ncol,
        w0: ctx.lo[2],
        dw: dzs,
        nw: ((lz / dzs).ceil() as usize).max(1),
        width,
    };
    let mnu = ((lx / d).round() as usize).max(1);
    let mnw = ((lz / d).round() as usize).max(1);
    let map_grid = Grid {
        frame: Frame::lab(),
        u0: ctx.lo[0],
        du: lx / mnu as f64,
        nu: mnu,
        w0: ctx.lo[2],
        dw: lz / mnw as f64,
        nw: mnw,
        width,
    };
    let (sums1, times) = sums_over_samples(
        &ctx,
        &[(&surf_grid, Content::Volume), (&map_grid, Content::Full)],
    )?;
    let n = ctx.samples.len();
    let mut surface = find_surface(&surf_grid, &sums1[0], n, d);
    if !surface.fit.slope.is_finite() {
        bail!(
            "{}: no free surface found in the analysis region x = {}..{} (fewer than 2 columns where the volume fraction falls to half its bulk value)",
            run_dir.display(),
            res.x_centre - 0.5 * res.length,
            res.x_centre + 0.5 * res.length
        );
    }
    let z_c = surface.fit.intercept + surface.fit.slope * res.x_centre;
    if let Some(a) = opts.surface_angle_deg {
        // a given inclination: through the fitted surface's height at the centre
        surface.theta = a.to_radians();
        surface.theta_se = 0.0;
    }
    let frame = Frame::surface([res.x_centre, z_c], surface.theta);
    // pass 2: bins
    let (bgrid, bvol, bfrac) = bin_grid(&ctx, &res, frame);
    let zero = vec![0.0; bgrid.len() * K];
    let per: Vec<Vec<f64>> = ctx
        .samples
        .par_iter()
        .map(|(_, path)| -> Result<Vec<f64>> {
            let s = read_sample(path)?;
            let mut a = zero.clone();
            accumulate(&bgrid, &s, Content::Full, path, &mut a)?;
            Ok(a)
        })
        .collect::<Result<Vec<_>>>()?;
    let sum_of = |range: std::ops::Range<usize>| -> Vec<f64> {
        let mut t = zero.clone();
        for a in &per[range] {
            for (x, y) in t.iter_mut().zip(a) {
                *x += y;
            }
        }
        t
    };
    let all = derive(&bgrid, &bvol, &sum_of(0..n), n, d, ctx.rho_p);
    let nblocks = opts.n_blocks.clamp(1, n);
    let blocks: Vec<Derived> = (0..nblocks)
        .map(|b| {
            let (a, e) = (b * n / nblocks, (b + 1) * n / nblocks);
            derive(&bgrid, &bvol, &sum_of(a..e), e - a, d, ctx.rho_p)
        })
        .collect();
    let se = |f: fn(&Derived) -> &Vec<f64>, j: usize| -> f64 {
        let vals: Vec<f64> = blocks.iter().map(|b| f(b)[j]).collect();
        block_stderr(&vals)
    };
    let mut bins = Vec::with_capacity(bgrid.nw);
    for (j, &inside) in bfrac.iter().enumerate() {
        let z_top = bgrid.w0 + j as f64 * bgrid.dw;
        let mut b = Bin {
            z_top,
            z_bottom: z_top + bgrid.dw,
            z: z_top + 0.5 * bgrid.dw,
            inside,
            phi: all.phi[j],
            phi_se: se(|d| &d.phi, j),
            phi_frozen: all.phi_frozen[j],
            v_xp: all.v_xp[j],
            v_xp_se: se(|d| &d.v_xp, j),
            v_zp: all.v_zp[j],
            v_zp_se: se(|d| &d.v_zp, j),
            shear_rate: all.shear_rate[j],
            shear_rate_se: se(|d| &d.shear_rate, j),
            sigma_zz: all.sigma_zz[j],
            sigma_zz_se: se(|d| &d.sigma_zz, j),
            tau_xz: all.tau_xz[j],
            tau_xz_se: se(|d| &d.tau_xz, j),
            sigma_xx: all.sigma_xx[j],
            kinetic_zz: all.kin_zz[j],
            kinetic_xz: all.kin_xz[j],
            inertial: all.inertial[j],
            inertial_se: se(|d| &d.inertial, j),
            mu: all.mu[j],
            mu_se: se(|d| &d.mu, j),
            valid: false,
        };
        b.valid = b.inside >= 0.99
            && b.z > 0.0
            && b.phi >= 0.2
            && b.phi_frozen < 0.01 * b.phi
            && b.sigma_zz > 0.0
            && all.mass[j] > 0.0;
        bins.push(b);
    }
    let fields = make_fields(&map_grid, &sums1[1], n, d, ctx.rho_p, &frame, &ctx);
    let streamlines = crate::fields::streamlines(&fields, d);
    Ok(Analysis {
        ctx,
        opts_resolved: res,
        surface,
        frame,
        bins,
        fields,
        streamlines,
        n_blocks: nblocks,
        sample_times: times,
    })
}

fn make_fields(
    grid: &Grid,
    sums: &[f64],
    n: usize,
    d: f64,
    rho_p: f64,
    frame: &Frame,
    ctx: &RunContext,
) -> Fields {
    let (vols, _) = grid.cell_volumes([ctx.lo[0], ctx.lo[2]], [ctx.hi[0], ctx.hi[2]]);
    let nc = grid.len();
    let mut phi = vec![f64::NAN; nc];
    let mut vx = vec![f64::NAN; nc];
    let mut vz = vec![f64::NAN; nc];
    let mut speed = vec![f64::NAN; nc];
    let mut sigma_nn = vec![f64::NAN; nc];
    let n3 = frame.n3();
    let mut z_top = grid.w0;
    for c in 0..nc {
        let cm = cell_mean(&sums[c * K..(c + 1) * K], n, vols[c]);
        phi[c] = cm.phi;
        if cm.phi > 0.0 {
            z_top = z_top.max(grid.w0 + (c / grid.nu + 1) as f64 * grid.dw);
        }
        if cm.phi >= 0.05 && cm.v[0].is_finite() {
            vx[c] = cm.v[0];
            vz[c] = cm.v[2];
            speed[c] = (cm.v[0] * cm.v[0] + cm.v[1] * cm.v[1] + cm.v[2] * cm.v[2]).sqrt();
            sigma_nn[c] = contract(n3, &cm.stress, n3);
        }
    }
    // shear rate sqrt(2 D':D') of the in-plane strain rate, central differences
    let mut shear = vec![f64::NAN; nc];
    let mut inertial = vec![f64::NAN; nc];
    let at = |f: &Vec<f64>, i: isize, j: isize| -> Option<f64> {
        if i < 0 || j < 0 || i >= grid.nu as isize || j >= grid.nw as isize {
            return None;
        }
        let v = f[j as usize * grid.nu + i as usize];
        v.is_finite().then_some(v)
    };
    let deriv =
        |f: &Vec<f64>, i: isize, j: isize, di: isize, dj: isize, step: f64| -> Option<f64> {
            let c = at(f, i, j)?;
            match (at(f, i - di, j - dj), at(f, i + di, j + dj)) {
                (Some(a), Some(b)) => Some((b - a) / (2.0 * step)),
                (None, Some(b)) => Some((b - c) / step),
                (Some(a), None) => Some((c - a) / step),
                (None, None) => None,
            }
        };
    for j in 0..grid.nw as isize {
        for i in 0..grid.nu as isize {
            let c = j as usize * grid.nu + i as usize;
            if !vx[c].is_finite() {
                continue;
            }
            let (Some(dux), Some(duz), Some(dwx), Some(dwz)) = (
                deriv(&vx, i, j, 1, 0, grid.du),
                deriv(&vx, i, j, 0, 1, grid.dw),
                deriv(&vz, i, j, 1, 0, grid.du),
                deriv(&vz, i, j, 0, 1, grid.dw),
            ) else {
                continue;
            };
            let tr = 0.5 * (dux + dwz);
            let (dxx, dzz, dxz) = (dux - tr, dwz - tr, 0.5 * (duz + dwx));
            let g = (2.0 * (dxx * dxx + dzz * dzz + 2.0 * dxz * dxz)).sqrt();
            shear[c] = g;
            if sigma_nn[c] > 0.0 {
                inertial[c] = g * d / (sigma_nn[c] / rho_p).sqrt();
            }
        }
    }
    let z_top = (z_top + 2.0 * d).min(grid.w0 + grid.nw as f64 * grid.dw);
    Fields {
        grid: grid.clone(),
        phi,
        vx,
        vz,
        speed,
        shear_rate: shear,
        sigma_nn,
        inertial,
        z_top,
    }
}
