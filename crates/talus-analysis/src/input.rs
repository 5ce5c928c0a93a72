//! What the analysis reads from a run directory: `run_info.json`, `resolved.json` (gravity
//! only, optional), `thermo.csv` and the sample files.

use anyhow::{anyhow, bail, Context, Result};
use std::path::{Path, PathBuf};
use talus_formats::samples::{list_samples, Sample};

use crate::SampleSelection;

/// Unit system of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Units {
    /// cm, g, s.
    Cgs,
    /// m, kg, s.
    Si,
}

impl Units {
    /// Grams per mass unit.
    pub fn grams_per_mass_unit(self) -> f64 {
        match self {
            Units::Cgs => 1.0,
            Units::Si => 1000.0,
        }
    }

    /// Standard gravity in this system.
    pub fn standard_gravity(self) -> f64 {
        match self {
            Units::Cgs => 981.0,
            Units::Si => 9.81,
        }
    }

    /// Name of the length unit.
    pub fn length(self) -> &'static str {
        match self {
            Units::Cgs => "cm",
            Units::Si => "m",
        }
    }

    /// Name of the stress unit.
    pub fn stress(self) -> &'static str {
        match self {
            Units::Cgs => "dyn/cm^2",
            Units::Si => "Pa",
        }
    }

    /// Name of the density unit.
    pub fn density(self) -> &'static str {
        match self {
            Units::Cgs => "g/cm^3",
            Units::Si => "kg/m^3",
        }
    }

    /// Name of the acceleration unit.
    pub fn acceleration(self) -> &'static str {
        match self {
            Units::Cgs => "cm/s^2",
            Units::Si => "m/s^2",
        }
    }

    /// Name as in `run_info.json`.
    pub fn name(self) -> &'static str {
        match self {
            Units::Cgs => "cgs",
            Units::Si => "si",
        }
    }
}

/// The parts of `run_info.json` the analysis uses.
#[derive(Clone, Debug)]
pub struct RunInfo {
    /// Run name.
    pub name: String,
    /// Units.
    pub units: Units,
    /// Gravity magnitude (from `resolved.json`, else standard gravity of the units).
    pub gravity: f64,
    /// Whether gravity came from `resolved.json`.
    pub gravity_from_file: bool,
}

/// Reads `run_info.json` (and `resolved.json` for gravity if present).
pub fn read_run_info(run_dir: &Path) -> Result<RunInfo> {
    let path = run_dir.join("run_info.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", path.display()))?;
    let units = match v.get("units").and_then(|u| u.as_str()) {
        Some("cgs") => Units::Cgs,
        Some("si") => Units::Si,
        Some(other) => bail!(
            "{}: field 'units' is '{other}', expected \"cgs\" or \"si\"",
            path.display()
        ),
        None => bail!(
            "{}: field 'units' is missing or not a string",
            path.display()
        ),
    };
    let name = v
        .get("name")
        .and_then(|n| n.as_str())
        .unwrap_or("")
        .to_string();
    let rpath = run_dir.join("resolved.json");
    let (gravity, from_file) = if rpath.exists() {
        let text = std::fs::read_to_string(&rpath)
            .with_context(|| format!("reading {}", rpath.display()))?;
        let r: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not valid JSON", rpath.display()))?;
        match r.get("gravity").and_then(|g| g.as_array()) {
            Some(g) if g.len() == 3 && g.iter().all(|c| c.is_number()) => {
                let g: Vec<f64> = g.iter().map(|c| c.as_f64().unwrap()).collect();
                (g.iter().map(|c| c * c).sum::<f64>().sqrt(), true)
            }
            Some(_) => bail!(
                "{}: field 'gravity' is not an array of 3 numbers",
                rpath.display()
            ),
            None => (units.standard_gravity(), false),
        }
    } else {
        (units.standard_gravity(), false)
    };
    Ok(RunInfo {
        name,
        units,
        gravity,
        gravity_from_file: from_file,
    })
}

/// `thermo.csv`: the columns the analysis uses.
#[derive(Clone, Debug, Default)]
pub struct Thermo {
    /// Time of each row.
    pub time: Vec<f64>,
    /// Stage name of each row.
    pub stage: Vec<String>,
    /// Cumulative inserted mass.
    pub inserted_mass: Vec<f64>,
    /// Cumulative outflow mass.
    pub outflow_mass: Vec<f64>,
}

/// Reads `thermo.csv`.
pub fn read_thermo(run_dir: &Path) -> Result<Thermo> {
    let path = run_dir.join("thermo.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| anyhow!("{}: empty file", path.display()))?
        .split(',')
        .map(|s| s.trim())
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow!("{}: no column '{name}' in the header", path.display()))
    };
    let (ct, cs, ci, co) = (
        col("time")?,
        col("stage")?,
        col("inserted_mass")?,
        col("outflow_mass")?,
    );
    let mut th = Thermo::default();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let lineno = k + 2;
        let num = |c: usize, name: &str| -> Result<f64> {
            let s = f.get(c).ok_or_else(|| {
                anyhow!("{} line {lineno}: missing field '{name}'", path.display())
            })?;
            s.trim().parse::<f64>().map_err(|_| {
                anyhow!(
                    "{} line {lineno}: field '{name}' is '{s}', not a number",
                    path.display()
                )
            })
        };
        th.time.push(num(ct, "time")?);
        th.inserted_mass.push(num(ci, "inserted_mass")?);
        th.outflow_mass.push(num(co, "outflow_mass")?);
        th.stage
            .push(f.get(cs).map(|s| s.trim().to_string()).unwrap_or_default());
    }
    Ok(th)
}

impl Thermo {
    /// Mean inflow and outflow rates (mass per time) over `[t0, t1]`, from the cumulative
    /// columns interpolated linearly in time. Falls back to the rows of `stages` when the
    /// window holds fewer than two distinct thermo times.
    pub fn rates(&self, t0: f64, t1: f64, stages: &[String]) -> Option<(f64, f64)> {
        let n = self.time.len();
        if n < 2 {
            return None;
        }
        let interp = |y: &[f64], t: f64| -> f64 {
            if t <= self.time[0] {
                return y[0];
            }
            if t >= self.time[n - 1] {
                return y[n - 1];
            }
            let k = self.time.partition_point(|&x| x <= t).clamp(1, n - 1);
            let (ta, tb) = (self.time[k - 1], self.time[k]);
            if tb <= ta {
                return y[k];
            }
            y[k - 1] + (y[k] - y[k - 1]) * (t - ta) / (tb - ta)
        };
        let (a, b) = (t0.max(self.time[0]), t1.min(self.time[n - 1]));
        if b > a && b - a > 1e-12 * b.abs().max(1.0) {
            let dt = b - a;
            return Some((
                (interp(&self.inserted_mass, b) - interp(&self.inserted_mass, a)) / dt,
                (interp(&self.outflow_mass, b) - interp(&self.outflow_mass, a)) / dt,
            ));
        }
        let rows: Vec<usize> = (0..n)
            .filter(|&k| stages.contains(&self.stage[k]))
            .collect();
        if rows.len() < 2 {
            return None;
        }
        let (k0, k1) = (rows[0], rows[rows.len() - 1]);
        let dt = self.time[k1] - self.time[k0];
        if dt <= 0.0 {
            return None;
        }
        Some((
            (self.inserted_mass[k1] - self.inserted_mass[k0]) / dt,
            (self.outflow_mass[k1] - self.outflow_mass[k0]) / dt,
        ))
    }
}

/// The sample files selected by `sel`, in step order, with their steps.
pub fn select_samples(run_dir: &Path, sel: &SampleSelection) -> Result<Vec<(u64, PathBuf)>> {
    let files = list_samples(run_dir).map_err(|e| anyhow!("listing samples: {e}"))?;
    let mut with_step: Vec<(u64, PathBuf)> = files
        .into_iter()
        .filter_map(|p| {
            let step = p
                .file_name()?
                .to_str()?
                .strip_prefix("sample.")?
                .strip_suffix(".bin")?
                .parse::<u64>()
                .ok()?;
            Some((step, p))
        })
        .collect();
    match *sel {
        SampleSelection::All => {}
        SampleSelection::StepRange { first, last } => {
            with_step.retain(|(s, _)| *s >= first && *s <= last)
        }
        SampleSelection::Last(n) => {
            let skip = with_step.len().saturating_sub(n);
            with_step.drain(..skip);
        }
        SampleSelection::Every(k) => {
            let k = k.max(1);
            with_step = with_step
                .into_iter()
                .enumerate()
                .filter(|(i, _)| i % k == 0)
                .map(|(_, x)| x)
                .collect();
        }
    }
    if with_step.is_empty() {
        bail!(
            "{}: no sample files selected (looked for samples/sample.<step>.bin; selection {:?})",
            run_dir.join("samples").display(),
            sel
        );
    }
    Ok(with_step)
}

/// Reads one sample file and checks it for the analysis (array lengths, finite values).
pub fn read_sample(path: &Path) -> Result<Sample> {
    let s = Sample::read(path).map_err(|e| anyhow!("{e}"))?;
    let n = s.id.len();
    if s.radius.len() != n
        || s.mass.len() != n
        || s.frozen.len() != n
        || s.x.len() != n
        || s.v.len() != n
    {
        bail!("{}: particle arrays of unequal length", path.display());
    }
    let m = s.contact_a.len();
    if s.contact_b.len() != m || s.contact_force.len() != m || s.contact_branch.len() != m {
        bail!("{}: contact arrays of unequal length", path.display());
    }
    for k in 0..n {
        if s.radius[k] <= 0.0 || !s.radius[k].is_finite() {
            bail!(
                "{}: particle {} has radius {}",
                path.display(),
                s.id[k],
                s.radius[k]
            );
        }
        if s.mass[k] <= 0.0 || !s.mass[k].is_finite() {
            bail!(
                "{}: particle {} has mass {}",
                path.display(),
                s.id[k],
                s.mass[k]
            );
        }
        if s.x[k].iter().chain(s.v[k].iter()).any(|c| !c.is_finite()) {
            bail!(
                "{}: particle {} has a non-finite position or velocity",
                path.display(),
                s.id[k]
            );
        }
    }
    for c in 0..m {
        if s.contact_force[c]
            .iter()
            .chain(s.contact_branch[c].iter())
            .any(|v| !v.is_finite())
        {
            bail!(
                "{}: contact {c} ({} - {}) has a non-finite force or branch",
                path.display(),
                s.contact_a[c],
                s.contact_b[c]
            );
        }
    }
    Ok(s)
}
