//! Talus analysis: the rheology of a heap flow from a run directory's samples, following
//! `PHYSICS.md` section 5 and the study it reproduces (a quasi-2D heap without side walls).
//!
//! The crate reads only the run directory (`samples/`, `thermo.csv`, `run_info.json`,
//! optionally `resolved.json` for gravity) through `talus-formats`; it never depends on the
//! engine.
//!
//! # What is computed
//! - **Free surface.** The time-averaged volume fraction on a lab-frame grid over the
//!   analysis region (columns about 1 d wide, cells d/4 high, exact sphere-slab volumes),
//!   smoothed over 1 d in z; per column the height where it falls to half its bulk value
//!   (the median of the smoothed profile where it exceeds half its maximum), scanning from
//!   the top; a straight-line fit z_s = a + b x of those heights with its standard error;
//!   the angle theta = atan(-b) to the horizontal (positive when the surface descends
//!   towards +x, the flow direction) with standard error se(b) / (1 + b^2).
//! - **Rotated frame.** Origin on the fitted surface at the region centre; x_p runs down
//!   the surface, t = (cos theta, 0, -sin theta); z_p is the depth normal to the surface,
//!   n = (-sin theta, 0, -cos theta), zero at the surface, positive into the heap.
//! - **Bins.** Slabs of the bin thickness (default 1 d, the mean diameter of mobile
//!   particles) in z_p starting at z_p = -2 d, of the region length in x_p, across the full
//!   y width. A slab's volume is its part inside the simulation box (a slab cut by the floor
//!   is smaller, and marked not valid).
//! - **Volume fraction.** Volume of every sphere (mobile and frozen) inside the slab by the
//!   exact spherical-segment volume, for spheres whose centre lies in the region along x_p.
//! - **Velocity and kinetic stress.** Mobile particles only, each with weight m times the
//!   fraction of its volume in the slab: mean velocity sum(w v) / sum(w) over all samples of
//!   a set; kinetic stress `(1/V) sum w (v - <v>)(v - <v>)` per sample, averaged.
//! - **Contact stress.** (1/V) sum f (x) b over contacts, f the force on particle a and b the
//!   branch x_a - x_b (compressive positive), each contact's tensor shared among the slabs its
//!   branch line crosses by the length fraction inside each (and only the part inside the
//!   region). Contacts with a frozen base particle or a wall are boundary tractions: the
//!   branch runs from the mobile particle's centre to the contact point (for a frozen
//!   partner the middle of the overlap, for a wall the wall point). Frozen-frozen contacts
//!   are left out.
//! - **Rotated components.** sigma_zz = n.sigma.n, tau_xz = t.sigma.n (sigma_ab = sum f_a
//!   b_b / V: tau_xz is the x_p traction on planes normal to z_p). Both are positive and
//!   grow with depth in a heap flowing towards +x.
//! - **Shear rate** -d v_xp / d z_p by central differences (one-sided at the ends);
//!   **inertial number** I = |gamma_dot| d / sqrt(sigma_zz / rho_p), rho_p the mean density
//!   of mobile particles; **friction** mu = tau_xz / sigma_zz.
//! - **Standard errors** from the spread of the same quantities computed on `n_blocks`
//!   contiguous blocks of samples (each block with its own mean velocity), se = sd / sqrt(nb).
//! - **Valid bins** (the ones fitted): wholly inside the box, centre below the surface
//!   (z_p > 0), phi >= 0.2, frozen material under 1 % of the material, sigma_zz > 0.
//! - **Fits** over valid bins with 0 < I < `fit_max_inertial` (0.1): mu = mu0 + alpha log I
//!   and phi = phi0 - beta log I, ordinary least squares with standard errors and R^2;
//!   `fit_mu`/`fit_phi` use the natural log (`log_base` "e"), `fit_mu_log10`/`fit_phi_log10`
//!   base 10 (`log_base` "10"). **mu plateau**: mean mu over valid bins with I <
//!   `plateau_max_inertial` (0.09). **Velocity decay length**: -1 / slope of ln v_xp
//!   against z_p / d over valid bins below the depth where I falls below 0.09 (at least 3
//!   bins, v_xp > 0), in d. **Cauchy check**: slopes of sigma_zz(z_p) and tau_xz(z_p) fitted
//!   over the valid bins, divided by rho_b g cos(theta) and rho_b g sin(theta), rho_b = mean
//!   phi of those bins times rho_p.
//! - **Maps** (`fields.csv`): lab-frame cells about 1 d square over the whole box: phi,
//!   mean velocity, |v|, shear rate sqrt(2 D':D') of the in-plane strain rate, sigma_nn =
//!   n.sigma.n with the surface normal, I from these. **Streamlines** of the mean (v_x, v_z)
//!   field traced both ways from seeds spread over the depth at 30 % and 70 % of the length.
//! - **Rates**: inflow and outflow over the sampling window (first to last sample time)
//!   from the cumulative `inserted_mass` and `outflow_mass` of `thermo.csv`, interpolated
//!   in time; steady when they agree within 5 % of the inflow.
//!
//! # Outputs (in `RUN_DIR/analysis/` unless told otherwise)
//! - `summary.json`: `surface_angle_deg`, `surface_angle_stderr_deg` (degrees),
//!   `inflow_g_per_s`, `outflow_g_per_s` (g/s; SI runs converted from kg/s), `steady`,
//!   `mu_plateau`, `fit_mu` {`mu0`, `alpha`, `mu0_stderr`, `alpha_stderr`, `r2`,
//!   `log_base`}, `fit_phi` {`phi0`, `beta`, `phi0_stderr`, `beta_stderr`, `r2`,
//!   `log_base`}, `fit_mu_log10`, `fit_phi_log10` (same fields), `velocity_decay_length_d`
//!   (particle diameters), `cauchy` {`sigma_zz_slope_ratio`, `tau_xz_slope_ratio`}
//!   (dimensionless), `n_samples`. A number that could not be computed is `null`.
//! - `analysis.json`: the details (units, d, rho_p, g, region, surface columns, fitted and
//!   expected Cauchy slopes, point counts, sample steps).
//! - `profiles.csv`: one row per bin: depths in d and in length units, the flags, phi, v_xp,
//!   v_zp, shear rate, sigma_zz, tau_xz, sigma_xx, kinetic parts, I, mu, with `_se`
//!   standard errors; the run's units (cgs: cm, cm/s, 1/s, dyn/cm^2).
//! - `fields.csv`: the maps, one row per cell (x, z and in d, phi, vx, vz, speed,
//!   shear_rate, sigma_nn, inertial_number).
//! - Figures, PNG and SVG: `velocity`, `log_velocity`, `shear_rate`, `phi`, `tau_xz`,
//!   `sigma_zz` against depth, `mu_I`, `phi_I`, `map_speed`, `map_inertial`, `map_phi`,
//!   `streamlines`; `report.html` with the PNGs embedded and our numbers beside the paper's.

#![warn(missing_docs)]

mod accum;
mod analyze;
mod compare;
mod fields;
pub mod geom;
mod input;
mod output;
mod plot;
mod report;
mod results;
pub mod stats;

pub use analyze::Bin;
pub use compare::{compare_runs, CompareRun, CompareSummary};
pub use input::Units;

use serde::{Deserialize, Deserializer, Serialize};
use std::path::{Path, PathBuf};

/// Which samples of a run to use.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum SampleSelection {
    /// Every sample file.
    #[default]
    All,
    /// Samples with `first <= step <= last`.
    StepRange {
        /// First step.
        first: u64,
        /// Last step.
        last: u64,
    },
    /// The last `n` samples.
    Last(usize),
    /// Every k-th sample, starting with the first.
    Every(usize),
}

/// Options of [`analyze_run`]. Lengths are in the run's units.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalyzeOptions {
    /// Centre of the analysis region along x (default: 5/8 of the box length from its lower
    /// end, as the paper's x = 250 d of 400 d).
    pub region_centre_x: Option<f64>,
    /// Length of the region along the surface (default: a quarter of the box length, as the
    /// paper's 100 d of 400 d).
    pub region_length: Option<f64>,
    /// Bin thickness normal to the surface (default: the mean diameter d of mobile particles).
    pub bin_thickness: Option<f64>,
    /// Angle of the surface in degrees, for a surface whose inclination is known (a flat
    /// bed, a chute): the frame of the bins and the Cauchy checks use it instead of the
    /// fitted angle, and the summary reports it (default: the fitted angle).
    pub surface_angle_deg: Option<f64>,
    /// Number of time blocks for the standard errors (default 10; at most the number of
    /// samples).
    pub n_blocks: usize,
    /// Fits of mu(I) and phi(I) use bins with I below this (default 0.1).
    pub fit_max_inertial: f64,
    /// The mu plateau and the bed use bins with I below this (default 0.09).
    pub plateau_max_inertial: f64,
    /// Which samples to use (default all).
    pub samples: SampleSelection,
    /// Where to write (default `RUN_DIR/analysis`).
    pub output_dir: Option<PathBuf>,
    /// Whether to draw the figures and the report (default true).
    pub figures: bool,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        AnalyzeOptions {
            region_centre_x: None,
            region_length: None,
            bin_thickness: None,
            surface_angle_deg: None,
            n_blocks: 10,
            fit_max_inertial: 0.1,
            plateau_max_inertial: 0.09,
            samples: SampleSelection::All,
            output_dir: None,
            figures: true,
        }
    }
}

fn nan() -> f64 {
    f64::NAN
}

/// Reads a number that may be `null` (written for NaN) as NaN.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// mu = mu0 + alpha log(I).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MuFit {
    /// Intercept.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub mu0: f64,
    /// Slope against log I.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub alpha: f64,
    /// Standard error of mu0.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub mu0_stderr: f64,
    /// Standard error of alpha.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub alpha_stderr: f64,
    /// Coefficient of determination.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub r2: f64,
    /// "e" (natural log) or "10".
    pub log_base: String,
}

/// phi = phi0 - beta log(I).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhiFit {
    /// Intercept.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub phi0: f64,
    /// Minus the slope against log I.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub beta: f64,
    /// Standard error of phi0.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub phi0_stderr: f64,
    /// Standard error of beta.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub beta_stderr: f64,
    /// Coefficient of determination.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub r2: f64,
    /// "e" (natural log) or "10".
    pub log_base: String,
}

/// Fitted stress slopes over the Cauchy (hydrostatic) predictions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cauchy {
    /// d sigma_zz / d z_p over rho_b g cos(theta).
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub sigma_zz_slope_ratio: f64,
    /// d tau_xz / d z_p over rho_b g sin(theta).
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub tau_xz_slope_ratio: f64,
}

/// The main numbers of a run (`summary.json`; see the crate docs for units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Free-surface angle to the horizontal, degrees.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub surface_angle_deg: f64,
    /// Its standard error, degrees.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub surface_angle_stderr_deg: f64,
    /// Inflow over the sampling window, g/s.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub inflow_g_per_s: f64,
    /// Outflow over the sampling window, g/s.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub outflow_g_per_s: f64,
    /// Inflow and outflow agree within 5 %.
    pub steady: bool,
    /// Mean mu over valid bins with I < 0.09.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub mu_plateau: f64,
    /// mu(I) fit with the natural log.
    pub fit_mu: MuFit,
    /// phi(I) fit with the natural log.
    pub fit_phi: PhiFit,
    /// mu(I) fit with log10.
    pub fit_mu_log10: MuFit,
    /// phi(I) fit with log10.
    pub fit_phi_log10: PhiFit,
    /// Exponential decay length of v_xp in the bed, in d.
    #[serde(deserialize_with = "f64_or_nan", default = "nan")]
    pub velocity_decay_length_d: f64,
    /// Cauchy check.
    pub cauchy: Cauchy,
    /// Number of samples used.
    pub n_samples: usize,
    /// Run name (not in the JSON).
    #[serde(skip)]
    pub run: String,
    /// Where the outputs went (not in the JSON).
    #[serde(skip)]
    pub output_dir: PathBuf,
    /// Depth in d where I falls below 0.09 (not in the JSON; see analysis.json).
    #[serde(skip)]
    pub depth_i_009_d: Option<f64>,
}

/// The paper's numbers (Table of section 3: 21.6 deg, mu about 0.36, mu0 0.38, alpha 0.0012,
/// phi0 0.598, beta 0.0049, Cauchy slopes as predicted).
pub mod paper {
    /// Free-surface angle, degrees.
    pub const SURFACE_ANGLE_DEG: f64 = 21.6;
    /// mu plateau for I < 0.09.
    pub const MU_PLATEAU: f64 = 0.36;
    /// mu0.
    pub const MU0: f64 = 0.38;
    /// alpha.
    pub const ALPHA: f64 = 0.0012;
    /// phi0.
    pub const PHI0: f64 = 0.598;
    /// beta.
    pub const BETA: f64 = 0.0049;
    /// Cauchy slope ratios.
    pub const CAUCHY_RATIO: f64 = 1.0;
}

fn fmt_pm(v: f64, se: f64, prec: usize) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    if se.is_finite() {
        format!("{v:.prec$} ± {se:.prec$}")
    } else {
        format!("{v:.prec$}")
    }
}

impl Summary {
    /// Rows (quantity, ours, paper) of the main numbers.
    pub fn rows(&self) -> Vec<(String, String, String)> {
        let f = |v: f64, p: usize| {
            if v.is_finite() {
                format!("{v:.p$}")
            } else {
                "n/a".into()
            }
        };
        vec![
            (
                "surface angle (deg)".into(),
                fmt_pm(self.surface_angle_deg, self.surface_angle_stderr_deg, 2),
                format!("{}", paper::SURFACE_ANGLE_DEG),
            ),
            (
                "mu plateau (I < 0.09)".into(),
                f(self.mu_plateau, 3),
                format!("{}", paper::MU_PLATEAU),
            ),
            (
                "mu0 (mu = mu0 + alpha ln I, I < 0.1)".into(),
                fmt_pm(self.fit_mu.mu0, self.fit_mu.mu0_stderr, 3),
                format!("{}", paper::MU0),
            ),
            (
                "alpha (ln)".into(),
                fmt_pm(self.fit_mu.alpha, self.fit_mu.alpha_stderr, 4),
                format!("{}", paper::ALPHA),
            ),
            (
                "alpha (log10)".into(),
                fmt_pm(self.fit_mu_log10.alpha, self.fit_mu_log10.alpha_stderr, 4),
                "-".into(),
            ),
            (
                "phi0 (phi = phi0 - beta ln I, I < 0.1)".into(),
                fmt_pm(self.fit_phi.phi0, self.fit_phi.phi0_stderr, 3),
                format!("{}", paper::PHI0),
            ),
            (
                "beta (ln)".into(),
                fmt_pm(self.fit_phi.beta, self.fit_phi.beta_stderr, 4),
                format!("{}", paper::BETA),
            ),
            (
                "beta (log10)".into(),
                fmt_pm(self.fit_phi_log10.beta, self.fit_phi_log10.beta_stderr, 4),
                "-".into(),
            ),
            (
                "Cauchy slope ratio sigma_zz".into(),
                f(self.cauchy.sigma_zz_slope_ratio, 3),
                "1".into(),
            ),
            (
                "Cauchy slope ratio tau_xz".into(),
                f(self.cauchy.tau_xz_slope_ratio, 3),
                "1".into(),
            ),
            (
                "velocity decay length (d)".into(),
                f(self.velocity_decay_length_d, 2),
                "-".into(),
            ),
            (
                "depth of I = 0.09 (d)".into(),
                self.depth_i_009_d
                    .map_or("n/a".into(), |z| format!("{z:.1}")),
                "about 10".into(),
            ),
            (
                "inflow / outflow (g/s)".into(),
                format!(
                    "{} / {}{}",
                    f(self.inflow_g_per_s, 2),
                    f(self.outflow_g_per_s, 2),
                    if self.steady {
                        " (steady)"
                    } else {
                        " (not steady)"
                    }
                ),
                "57.2 to 92.9, steady".into(),
            ),
        ]
    }

    /// The short terminal table of the main numbers, ours beside the paper's.
    pub fn table(&self) -> String {
        let rows = self.rows();
        let w0 = rows
            .iter()
            .map(|r| r.0.chars().count())
            .max()
            .unwrap_or(0)
            .max(8);
        let w1 = rows
            .iter()
            .map(|r| r.1.chars().count())
            .max()
            .unwrap_or(0)
            .max(4);
        let mut s = format!("analysis of '{}' ({} samples)\n", self.run, self.n_samples);
        s += &format!("{:<w0$}  {:<w1$}  {}\n", "quantity", "ours", "paper");
        for (a, b, c) in rows {
            let pad = w1 - b.chars().count();
            s += &format!("{:<w0$}  {}{}  {}\n", a, b, " ".repeat(pad), c);
        }
        s
    }
}

/// Analyses a run directory: writes `summary.json`, `analysis.json`, `profiles.csv`,
/// `fields.csv`, the figures and `report.html` (see the crate docs), and returns the
/// summary.
pub fn analyze_run(run_dir: &Path, opts: &AnalyzeOptions) -> anyhow::Result<Summary> {
    let a = analyze::run_analysis(run_dir, opts)?;
    let (mut summary, details) =
        results::summarize(&a, opts.fit_max_inertial, opts.plateau_max_inertial);
    let out = opts
        .output_dir
        .clone()
        .unwrap_or_else(|| run_dir.join("analysis"));
    std::fs::create_dir_all(&out)
        .map_err(|e| anyhow::anyhow!("creating {}: {e}", out.display()))?;
    summary.output_dir = out.clone();
    output::write_all(&out, &a, &summary, &details)?;
    if opts.figures {
        let figs = plot::run_figures(&out, &a, &summary, opts)?;
        report::write_report(&out, &summary, &details, &figs)?;
    }
    Ok(summary)
}
