//! Several runs on the same axes: profile overlays and the pooled mu(I), phi(I) fits.

use crate::analyze::Bin;
use crate::output::read_profiles;
use crate::plot::{profile_figures, rheology_figures};
use crate::report::{figure_html, html_escape, STYLE};
use crate::results::{fit_mu, fit_phi, fit_points, LogBase};
use crate::{analyze_run, AnalyzeOptions, MuFit, PhiFit, Summary};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One run of a comparison.
#[derive(Clone, Debug, Serialize)]
pub struct CompareRun {
    /// Its run directory.
    pub run_dir: PathBuf,
    /// Its name (run_info.json, else the directory name).
    pub name: String,
    /// Whether an existing `analysis/` was read instead of analysing the run again.
    pub reused_analysis: bool,
    /// Mean diameter of its mobile particles (length units).
    pub d: f64,
    /// Its summary.
    pub summary: Summary,
    /// Number of its bins in the pooled fits.
    pub fit_points: usize,
}

/// Result of [`compare_runs`] (also written to `compare.json`).
#[derive(Clone, Debug, Serialize)]
pub struct CompareSummary {
    /// The runs, in the order given.
    pub runs: Vec<CompareRun>,
    /// mu = mu0 + alpha ln I over the bins of all runs with I below the fit cut.
    pub fit_mu: MuFit,
    /// phi = phi0 - beta ln I, pooled.
    pub fit_phi: PhiFit,
    /// Pooled mu fit with log10.
    pub fit_mu_log10: MuFit,
    /// Pooled phi fit with log10.
    pub fit_phi_log10: PhiFit,
    /// Number of bins in the pooled fits.
    pub n_points: usize,
}

struct Loaded {
    run: CompareRun,
    bins: Vec<Bin>,
    units: (String, String),
}

fn load(run_dir: &Path, opts: &AnalyzeOptions) -> Result<Loaded> {
    let adir = run_dir.join("analysis");
    let (p, s, det) = (
        adir.join("profiles.csv"),
        adir.join("summary.json"),
        adir.join("analysis.json"),
    );
    let reused = p.exists() && s.exists() && det.exists();
    let summary: Summary = if reused {
        let text =
            std::fs::read_to_string(&s).with_context(|| format!("reading {}", s.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a summary written by talus-analysis", s.display()))?
    } else {
        let o = AnalyzeOptions {
            output_dir: None,
            ..opts.clone()
        };
        analyze_run(run_dir, &o)?
    };
    let bins = read_profiles(&p)?;
    let text =
        std::fs::read_to_string(&det).with_context(|| format!("reading {}", det.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", det.display()))?;
    let d = v
        .get("d")
        .and_then(|x| x.as_f64())
        .filter(|d| *d > 0.0)
        .with_context(|| {
            format!(
                "{}: field 'd' missing or not a positive number",
                det.display()
            )
        })?;
    let name = v
        .get("run")
        .and_then(|x| x.as_str())
        .filter(|s| !s.is_empty())
        .map(String::from)
        .unwrap_or_else(|| {
            run_dir
                .file_name()
                .map_or("run".into(), |n| n.to_string_lossy().into_owned())
        });
    let lu = v
        .get("length_unit")
        .and_then(|x| x.as_str())
        .unwrap_or("cm")
        .to_string();
    let su = v
        .get("stress_unit")
        .and_then(|x| x.as_str())
        .unwrap_or("dyn/cm^2")
        .to_string();
    let mut summary = summary;
    summary.run = name.clone();
    let fp = fit_points(&bins, opts.fit_max_inertial).len();
    Ok(Loaded {
        run: CompareRun {
            run_dir: run_dir.to_path_buf(),
            name,
            reused_analysis: reused,
            d,
            summary,
            fit_points: fp,
        },
        bins,
        units: (lu, su),
    })
}

/// Overlays the profiles of several runs (analysing each, or reading its existing
/// `analysis/profiles.csv`, `summary.json` and `analysis.json`; delete a run's `analysis/`
/// to have it analysed again, with `opts` less its `output_dir`), puts the mu(I) and phi(I)
/// points of all runs on one plot with a pooled fit, and writes `compare.json`,
/// `compare.html`, `profiles_*.png/svg`, `mu_I.png/svg` and `phi_I.png/svg` into `out`.
pub fn compare_runs(
    run_dirs: &[PathBuf],
    out: &Path,
    opts: &AnalyzeOptions,
) -> Result<CompareSummary> {
    if run_dirs.is_empty() {
        bail!("no runs to compare");
    }
    let loaded: Vec<Loaded> = run_dirs
        .iter()
        .map(|r| load(r, opts))
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut pts = Vec::new();
    for l in &loaded {
        pts.extend(fit_points(&l.bins, opts.fit_max_inertial));
    }
    let (fm, n) = fit_mu(&pts, LogBase::E);
    let cs = CompareSummary {
        runs: loaded.iter().map(|l| l.run.clone()).collect(),
        fit_mu: fm,
        fit_phi: fit_phi(&pts, LogBase::E).0,
        fit_mu_log10: fit_mu(&pts, LogBase::Ten).0,
        fit_phi_log10: fit_phi(&pts, LogBase::Ten).0,
        n_points: n,
    };
    let path = out.join("compare.json");
    std::fs::write(&path, serde_json::to_string_pretty(&cs)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let label = |l: &Loaded| {
        let r = l.run.summary.inflow_g_per_s;
        if r.is_finite() {
            format!("{} ({r:.1} g/s)", l.run.name)
        } else {
            l.run.name.clone()
        }
    };
    let runs: Vec<(String, &[Bin], f64)> = loaded
        .iter()
        .map(|l| (label(l), l.bins.as_slice(), l.run.d))
        .collect();
    let (lu, su) = &loaded[0].units;
    let mut figs = profile_figures(out, &runs, None, None, lu, su, "profiles_")?;
    let rruns: Vec<(String, &[Bin])> = loaded
        .iter()
        .map(|l| (label(l), l.bins.as_slice()))
        .collect();
    figs.extend(rheology_figures(out, &rruns, opts.fit_max_inertial, None)?);
    let mut h = format!("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>Talus comparison</title><style>{STYLE}</style></head><body>\n<h1>Comparison of {} runs</h1>\n", loaded.len());
    h += "<table><tr><th>run</th><th>angle (deg)</th><th>inflow / outflow (g/s)</th><th>μ plateau</th><th>μ0</th><th>α (ln)</th><th>φ0</th><th>β (ln)</th><th>bins fitted</th></tr>\n";
    let f = |v: f64, p: usize| {
        if v.is_finite() {
            format!("{v:.p$}")
        } else {
            "n/a".into()
        }
    };
    for l in &loaded {
        let s = &l.run.summary;
        h += &format!(
            "<tr><td>{}</td><td>{}</td><td>{} / {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            html_escape(&l.run.name),
            f(s.surface_angle_deg, 2),
            f(s.inflow_g_per_s, 1),
            f(s.outflow_g_per_s, 1),
            f(s.mu_plateau, 3),
            f(s.fit_mu.mu0, 3),
            f(s.fit_mu.alpha, 4),
            f(s.fit_phi.phi0, 3),
            f(s.fit_phi.beta, 4),
            l.run.fit_points
        );
    }
    h += &format!(
        "<tr><th>pooled</th><td></td><td></td><td></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n</table>\n",
        f(cs.fit_mu.mu0, 3),
        f(cs.fit_mu.alpha, 4),
        f(cs.fit_phi.phi0, 3),
        f(cs.fit_phi.beta, 4),
        cs.n_points
    );
    h += &figure_html(out, &figs)?;
    h += "</body></html>\n";
    let path = out.join("compare.html");
    std::fs::write(&path, h).with_context(|| format!("writing {}", path.display()))?;
    Ok(cs)
}
