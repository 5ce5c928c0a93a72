//! Fits and the summary numbers from the profiles of one run.

use crate::analyze::{Analysis, Bin};
use crate::stats::{fit_line, LineFit};
use crate::{Cauchy, MuFit, PhiFit, Summary};
use serde::Serialize;

/// Logarithm used in a fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogBase {
    /// Natural logarithm.
    E,
    /// Base 10.
    Ten,
}

impl LogBase {
    fn apply(self, x: f64) -> f64 {
        match self {
            LogBase::E => x.ln(),
            LogBase::Ten => x.log10(),
        }
    }
    fn name(self) -> &'static str {
        match self {
            LogBase::E => "e",
            LogBase::Ten => "10",
        }
    }
}

/// Points (I, mu, phi) of valid bins with 0 < I < `imax`.
pub fn fit_points(bins: &[Bin], imax: f64) -> Vec<(f64, f64, f64)> {
    bins.iter()
        .filter(|b| {
            b.valid
                && b.inertial.is_finite()
                && b.inertial > 0.0
                && b.inertial < imax
                && b.mu.is_finite()
                && b.phi.is_finite()
        })
        .map(|b| (b.inertial, b.mu, b.phi))
        .collect()
}

/// mu = mu0 + alpha log(I) over the points.
pub fn fit_mu(points: &[(f64, f64, f64)], base: LogBase) -> (MuFit, usize) {
    let x: Vec<f64> = points.iter().map(|p| base.apply(p.0)).collect();
    let y: Vec<f64> = points.iter().map(|p| p.1).collect();
    let f = fit_line(&x, &y).unwrap_or_else(LineFit::none);
    (
        MuFit {
            mu0: f.intercept,
            alpha: f.slope,
            mu0_stderr: f.intercept_se,
            alpha_stderr: f.slope_se,
            r2: f.r2,
            log_base: base.name().into(),
        },
        f.n,
    )
}

/// phi = phi0 - beta log(I) over the points.
pub fn fit_phi(points: &[(f64, f64, f64)], base: LogBase) -> (PhiFit, usize) {
    let x: Vec<f64> = points.iter().map(|p| base.apply(p.0)).collect();
    let y: Vec<f64> = points.iter().map(|p| p.2).collect();
    let f = fit_line(&x, &y).unwrap_or_else(LineFit::none);
    (
        PhiFit {
            phi0: f.intercept,
            beta: -f.slope,
            phi0_stderr: f.intercept_se,
            beta_stderr: f.slope_se,
            r2: f.r2,
            log_base: base.name().into(),
        },
        f.n,
    )
}

/// Depth (length units) where I first falls below `level` going down from the surface,
/// interpolated in log I between bin centres.
pub fn depth_where_inertial_falls(bins: &[Bin], level: f64) -> Option<f64> {
    let below: Vec<&Bin> = bins
        .iter()
        .filter(|b| b.z > 0.0 && b.inertial.is_finite() && b.inertial > 0.0)
        .collect();
    for k in 1..below.len() {
        let (a, b) = (below[k - 1], below[k]);
        if a.inertial >= level && b.inertial < level {
            let (la, lb) = (a.inertial.ln(), b.inertial.ln());
            return Some(a.z + (b.z - a.z) * (la - level.ln()) / (la - lb));
        }
    }
    None
}

/// Details of the fits beyond summary.json, written to analysis.json.
#[derive(Clone, Debug, Serialize)]
pub struct Details {
    /// Run name.
    pub run: String,
    /// "cgs" or "si".
    pub units: String,
    /// Length unit.
    pub length_unit: String,
    /// Stress unit.
    pub stress_unit: String,
    /// Density unit.
    pub density_unit: String,
    /// Acceleration unit.
    pub acceleration_unit: String,
    /// Mean diameter of mobile particles (length units).
    pub d: f64,
    /// Mean particle density.
    pub rho_p: f64,
    /// Gravity magnitude and where it came from.
    pub gravity: f64,
    /// "resolved.json" or "standard gravity of the units".
    pub gravity_source: String,
    /// Region centre along x.
    pub region_centre_x: f64,
    /// Region length along x_p.
    pub region_length: f64,
    /// Bin thickness.
    pub bin_thickness: f64,
    /// Surface height at the region centre.
    pub surface_z_at_centre: f64,
    /// Surface fit z_s = intercept + slope x.
    pub surface_intercept: f64,
    /// Slope of the surface fit.
    pub surface_slope: f64,
    /// Surface heights found per column: (x, z, bulk volume fraction of the column).
    pub surface_columns: Vec<(f64, f64, f64)>,
    /// Number of time blocks for the standard errors.
    pub n_blocks: usize,
    /// Sample steps used.
    pub sample_steps: Vec<u64>,
    /// First and last sample time.
    pub sample_window: (f64, f64),
    /// Depth (in d) where I falls below 0.09.
    pub depth_i_009_d: Option<f64>,
    /// Number of bins in the mu/phi fits.
    pub fit_points: usize,
    /// Bins in the plateau mean.
    pub plateau_points: usize,
    /// Bins in the velocity decay fit.
    pub decay_points: usize,
    /// Fitted slope of sigma_zz against z_p (stress per length).
    pub sigma_zz_slope: f64,
    /// Its standard error.
    pub sigma_zz_slope_stderr: f64,
    /// rho_b g cos(theta) with rho_b the mean phi rho_p of the same bins.
    pub sigma_zz_slope_expected: f64,
    /// Fitted slope of tau_xz against z_p.
    pub tau_xz_slope: f64,
    /// Its standard error.
    pub tau_xz_slope_stderr: f64,
    /// rho_b g sin(theta).
    pub tau_xz_slope_expected: f64,
    /// Bins in the Cauchy fits.
    pub cauchy_points: usize,
    /// Mean phi of those bins.
    pub cauchy_phi: f64,
    /// Why the rates are missing, if they are.
    pub rates_note: Option<String>,
}

/// Summary and details of an analysed run.
pub fn summarize(a: &Analysis, imax_fit: f64, iplateau: f64) -> (Summary, Details) {
    let ctx = &a.ctx;
    let d = ctx.d;
    let theta = a.surface.theta;
    let pts = fit_points(&a.bins, imax_fit);
    let (fit_mu_e, nfit) = fit_mu(&pts, LogBase::E);
    let (fit_phi_e, _) = fit_phi(&pts, LogBase::E);
    let (fit_mu_10, _) = fit_mu(&pts, LogBase::Ten);
    let (fit_phi_10, _) = fit_phi(&pts, LogBase::Ten);
    // plateau
    let plateau: Vec<f64> = a
        .bins
        .iter()
        .filter(|b| b.valid && b.inertial.is_finite() && b.inertial < iplateau && b.mu.is_finite())
        .map(|b| b.mu)
        .collect();
    let mu_plateau = if plateau.is_empty() {
        f64::NAN
    } else {
        plateau.iter().sum::<f64>() / plateau.len() as f64
    };
    // velocity decay in the bed: below the I = 0.09 depth
    let d09 = depth_where_inertial_falls(&a.bins, iplateau);
    let bed: Vec<&Bin> = a
        .bins
        .iter()
        .filter(|b| {
            b.valid
                && b.inertial.is_finite()
                && b.inertial < iplateau
                && b.v_xp > 0.0
                && !matches!(d09, Some(z) if b.z < z)
        })
        .collect();
    let decay = if bed.len() >= 3 {
        let x: Vec<f64> = bed.iter().map(|b| b.z / d).collect();
        let y: Vec<f64> = bed.iter().map(|b| b.v_xp.ln()).collect();
        fit_line(&x, &y)
            .filter(|f| f.slope < 0.0)
            .map_or(f64::NAN, |f| -1.0 / f.slope)
    } else {
        f64::NAN
    };
    // Cauchy slopes
    let cb: Vec<&Bin> = a.bins.iter().filter(|b| b.valid).collect();
    let z: Vec<f64> = cb.iter().map(|b| b.z).collect();
    let fs = fit_line(&z, &cb.iter().map(|b| b.sigma_zz).collect::<Vec<_>>())
        .unwrap_or_else(LineFit::none);
    let ft = fit_line(&z, &cb.iter().map(|b| b.tau_xz).collect::<Vec<_>>())
        .unwrap_or_else(LineFit::none);
    let phi_mean = if cb.is_empty() {
        f64::NAN
    } else {
        cb.iter().map(|b| b.phi).sum::<f64>() / cb.len() as f64
    };
    let rho_b = phi_mean * ctx.rho_p;
    let exp_s = rho_b * ctx.info.gravity * theta.cos();
    let exp_t = rho_b * ctx.info.gravity * theta.sin();
    // rates over the sampling window
    let (t0, t1) = (
        a.sample_times.iter().copied().fold(f64::INFINITY, f64::min),
        a.sample_times
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    );
    let (mut inflow, mut outflow, mut note) = (f64::NAN, f64::NAN, None);
    match &ctx.thermo {
        Some(th) => {
            let stages: Vec<String> = th
                .time
                .iter()
                .zip(&th.stage)
                .min_by(|x, y| (x.0 - t1).abs().partial_cmp(&(y.0 - t1).abs()).unwrap())
                .map(|(_, s)| vec![s.clone()])
                .unwrap_or_default();
            match th.rates(t0, t1, &stages) {
                Some((i, o)) => {
                    let k = ctx.info.units.grams_per_mass_unit();
                    inflow = i * k;
                    outflow = o * k;
                }
                None => {
                    note =
                        Some("thermo.csv has fewer than two rows over the sampling window".into())
                }
            }
        }
        None => note = ctx.thermo_error.clone(),
    }
    let steady = inflow > 0.0 && (inflow - outflow).abs() <= 0.05 * inflow;
    let summary = Summary {
        surface_angle_deg: theta.to_degrees(),
        surface_angle_stderr_deg: a.surface.theta_se.to_degrees(),
        inflow_g_per_s: inflow,
        outflow_g_per_s: outflow,
        steady,
        mu_plateau,
        fit_mu: fit_mu_e,
        fit_phi: fit_phi_e,
        fit_mu_log10: fit_mu_10,
        fit_phi_log10: fit_phi_10,
        velocity_decay_length_d: decay,
        cauchy: Cauchy {
            sigma_zz_slope_ratio: fs.slope / exp_s,
            tau_xz_slope_ratio: ft.slope / exp_t,
        },
        n_samples: ctx.samples.len(),
        run: ctx.info.name.clone(),
        output_dir: Default::default(),
        depth_i_009_d: d09.map(|z| z / d),
    };
    let zc = a.surface.fit.intercept + a.surface.fit.slope * a.opts_resolved.x_centre;
    let details = Details {
        run: ctx.info.name.clone(),
        units: ctx.info.units.name().into(),
        length_unit: ctx.info.units.length().into(),
        stress_unit: ctx.info.units.stress().into(),
        density_unit: ctx.info.units.density().into(),
        acceleration_unit: ctx.info.units.acceleration().into(),
        d,
        rho_p: ctx.rho_p,
        gravity: ctx.info.gravity,
        gravity_source: if ctx.info.gravity_from_file {
            "resolved.json".into()
        } else {
            "standard gravity of the units".into()
        },
        region_centre_x: a.opts_resolved.x_centre,
        region_length: a.opts_resolved.length,
        bin_thickness: a.opts_resolved.h,
        surface_z_at_centre: zc,
        surface_intercept: a.surface.fit.intercept,
        surface_slope: a.surface.fit.slope,
        surface_columns: (0..a.surface.x.len())
            .map(|k| (a.surface.x[k], a.surface.z[k], a.surface.phi_bulk[k]))
            .collect(),
        n_blocks: a.n_blocks,
        sample_steps: ctx.samples.iter().map(|s| s.0).collect(),
        sample_window: (t0, t1),
        depth_i_009_d: d09.map(|z| z / d),
        fit_points: nfit,
        plateau_points: plateau.len(),
        decay_points: bed.len(),
        sigma_zz_slope: fs.slope,
        sigma_zz_slope_stderr: fs.slope_se,
        sigma_zz_slope_expected: exp_s,
        tau_xz_slope: ft.slope,
        tau_xz_slope_stderr: ft.slope_se,
        tau_xz_slope_expected: exp_t,
        cauchy_points: cb.len(),
        cauchy_phi: phi_mean,
        rates_note: note,
    };
    (summary, details)
}
