//! The text outputs: summary.json, analysis.json, profiles.csv, fields.csv; and the reader
//! of profiles.csv for comparisons.

use crate::analyze::{Analysis, Bin};
use crate::results::Details;
use crate::Summary;
use anyhow::{anyhow, bail, Context, Result};
use std::fmt::Write as _;
use std::path::Path;

const PROFILE_COLUMNS: &[&str] = &[
    "bin",
    "z_p_d",
    "z_p",
    "z_top",
    "z_bottom",
    "inside",
    "valid",
    "phi",
    "phi_se",
    "phi_frozen",
    "v_xp",
    "v_xp_se",
    "v_zp",
    "v_zp_se",
    "shear_rate",
    "shear_rate_se",
    "sigma_zz",
    "sigma_zz_se",
    "tau_xz",
    "tau_xz_se",
    "sigma_xx",
    "kinetic_zz",
    "kinetic_xz",
    "inertial_number",
    "inertial_number_se",
    "mu",
    "mu_se",
];

/// A number for the CSV files: plain when moderate, scientific otherwise (both parse back).
pub(crate) struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&v.abs()) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

pub(crate) fn write_all(
    out: &Path,
    a: &Analysis,
    summary: &Summary,
    details: &Details,
) -> Result<()> {
    write(
        &out.join("summary.json"),
        &(serde_json::to_string_pretty(summary)? + "\n"),
    )?;
    write(
        &out.join("analysis.json"),
        &(serde_json::to_string_pretty(details)? + "\n"),
    )?;
    write(&out.join("profiles.csv"), &profiles_csv(&a.bins, a.ctx.d))?;
    write(&out.join("fields.csv"), &fields_csv(a))?;
    Ok(())
}

fn profiles_csv(bins: &[Bin], d: f64) -> String {
    let mut s = PROFILE_COLUMNS.join(",") + "\n";
    for (j, b) in bins.iter().enumerate() {
        let vals = [
            b.z / d,
            b.z,
            b.z_top,
            b.z_bottom,
            b.inside,
            if b.valid { 1.0 } else { 0.0 },
            b.phi,
            b.phi_se,
            b.phi_frozen,
            b.v_xp,
            b.v_xp_se,
            b.v_zp,
            b.v_zp_se,
            b.shear_rate,
            b.shear_rate_se,
            b.sigma_zz,
            b.sigma_zz_se,
            b.tau_xz,
            b.tau_xz_se,
            b.sigma_xx,
            b.kinetic_zz,
            b.kinetic_xz,
            b.inertial,
            b.inertial_se,
            b.mu,
            b.mu_se,
        ];
        let _ = write!(s, "{j}");
        for v in vals {
            let _ = write!(s, ",{}", Num(v));
        }
        s.push('\n');
    }
    s
}

fn fields_csv(a: &Analysis) -> String {
    let f = &a.fields;
    let g = &f.grid;
    let d = a.ctx.d;
    let mut s = String::from("x,z,x_d,z_d,phi,vx,vz,speed,shear_rate,sigma_nn,inertial_number\n");
    for j in 0..g.nw {
        for i in 0..g.nu {
            let c = j * g.nu + i;
            let (x, z) = (g.u_centre(i), g.w_centre(j));
            let vals = [
                x,
                z,
                x / d,
                z / d,
                f.phi[c],
                f.vx[c],
                f.vz[c],
                f.speed[c],
                f.shear_rate[c],
                f.sigma_nn[c],
                f.inertial[c],
            ];
            let line: Vec<String> = vals.iter().map(|&v| Num(v).to_string()).collect();
            let _ = writeln!(s, "{}", line.join(","));
        }
    }
    s
}

/// Reads the bins of a `profiles.csv` written by this crate.
pub(crate) fn read_profiles(path: &Path) -> Result<Vec<Bin>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| anyhow!("{}: empty file", path.display()))?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.trim() == name)
            .ok_or_else(|| anyhow!("{}: no column '{name}'", path.display()))
    };
    let idx: Vec<usize> = PROFILE_COLUMNS
        .iter()
        .map(|c| col(c))
        .collect::<Result<_>>()?;
    let mut bins = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let get = |ci: usize| -> Result<f64> {
            let name = PROFILE_COLUMNS[ci];
            let s = f.get(idx[ci]).ok_or_else(|| {
                anyhow!("{} line {}: missing field '{name}'", path.display(), k + 2)
            })?;
            s.trim().parse::<f64>().map_err(|_| {
                anyhow!(
                    "{} line {}: field '{name}' is '{s}', not a number",
                    path.display(),
                    k + 2
                )
            })
        };
        let v: Vec<f64> = (0..PROFILE_COLUMNS.len()).map(get).collect::<Result<_>>()?;
        bins.push(Bin {
            z: v[2],
            z_top: v[3],
            z_bottom: v[4],
            inside: v[5],
            valid: v[6] != 0.0,
            phi: v[7],
            phi_se: v[8],
            phi_frozen: v[9],
            v_xp: v[10],
            v_xp_se: v[11],
            v_zp: v[12],
            v_zp_se: v[13],
            shear_rate: v[14],
            shear_rate_se: v[15],
            sigma_zz: v[16],
            sigma_zz_se: v[17],
            tau_xz: v[18],
            tau_xz_se: v[19],
            sigma_xx: v[20],
            kinetic_zz: v[21],
            kinetic_xz: v[22],
            inertial: v[23],
            inertial_se: v[24],
            mu: v[25],
            mu_se: v[26],
        });
    }
    if bins.is_empty() {
        bail!("{}: no bins", path.display());
    }
    Ok(bins)
}
