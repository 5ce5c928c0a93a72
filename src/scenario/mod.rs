//! Scenario files: parsing, validation and resolution into an engine configuration.
//!
//! Every problem is reported at once, each as `file:line:column: key: message`, and
//! nothing is written anywhere before a scenario validates.

pub mod schema;
pub mod spans;

pub use schema::*;

use crate::contact_report::{contact_time_estimate, Body};
use spans::{format_path, line_col, parse_path, path_at, span_of};
use std::path::{Path, PathBuf};
use talus_engine::{
    ContactModel, ContactParams, ContactTable, Domain, OutflowRegion, SimConfig, Wall, WallSide,
};
use talus_formats::lammps::LammpsData;

/// Problems found in a scenario file.
#[derive(Debug)]
pub struct ScenarioError {
    /// Formatted problems, one per line.
    pub problems: Vec<String>,
}

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.problems.join("\n"))
    }
}

impl std::error::Error for ScenarioError {}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The file.
    pub path: PathBuf,
    /// Its text.
    pub text: String,
    /// Parsed content.
    pub scenario: Scenario,
    /// Run name.
    pub name: String,
    /// Non-fatal remarks (printed and logged).
    pub warnings: Vec<String>,
    /// The data file's particles, if any.
    pub data: Option<LammpsData>,
}

struct Checker<'a> {
    file: &'a str,
    text: &'a str,
    doc: Option<toml_edit::Document<String>>,
    problems: Vec<String>,
}

impl Checker<'_> {
    fn err(&mut self, key: impl AsRef<str>, msg: impl AsRef<str>) {
        let key = key.as_ref();
        let at = self
            .doc
            .as_ref()
            .and_then(|d| span_of(d, &parse_path(key)))
            .map(|s| line_col(self.text, s.start));
        let loc = match at {
            Some((l, c)) => format!("{}:{l}:{c}", self.file),
            None => self.file.to_string(),
        };
        self.problems
            .push(format!("{loc}: {key}: {}", msg.as_ref()));
    }
}

/// Reads and validates a scenario file.
pub fn load(path: &Path) -> Result<Loaded, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
        problems: vec![format!("{}: cannot read: {e}", path.display())],
    })?;
    load_str(path, &text)
}

/// Validates scenario text; `path` names it in messages and anchors relative paths.
pub fn load_str(path: &Path, text: &str) -> Result<Loaded, ScenarioError> {
    let file = path.display().to_string();
    let doc = text.parse::<toml_edit::Document<String>>().ok();
    let mut ck = Checker {
        file: &file,
        text,
        doc,
        problems: Vec::new(),
    };
    let scenario: Scenario = match toml::from_str(text) {
        Ok(s) => s,
        Err(e) => {
            let (loc, key) = match e.span() {
                Some(sp) => {
                    let (l, c) = line_col(text, sp.start);
                    let key = ck
                        .doc
                        .as_ref()
                        .map(|d| format_path(&path_at(d, sp.start)))
                        .unwrap_or_default();
                    (format!("{file}:{l}:{c}"), key)
                }
                None => (file.clone(), String::new()),
            };
            let key = if key.is_empty() {
                String::new()
            } else {
                format!("{key}: ")
            };
            return Err(ScenarioError {
                problems: vec![format!("{loc}: {key}{}", e.message())],
            });
        }
    };
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let mut warnings = Vec::new();
    let data = validate(&scenario, &mut ck, base_dir, &mut warnings);
    if !ck.problems.is_empty() {
        return Err(ScenarioError {
            problems: ck.problems,
        });
    }
    let name = scenario.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    });
    Ok(Loaded {
        path: path.to_path_buf(),
        text: text.to_string(),
        scenario,
        name,
        warnings,
        data,
    })
}

fn finite_pos(ck: &mut Checker, key: &str, v: f64) -> bool {
    if !(v.is_finite() && v > 0.0) {
        ck.err(key, format!("must be a positive number (got {v})"));
        return false;
    }
    true
}

fn check_size(ck: &mut Checker, key: &str, s: &SizeSpec) {
    match s {
        SizeSpec::Mono { diameter } => {
            finite_pos(ck, &format!("{key}.diameter"), *diameter);
        }
        SizeSpec::Uniform { min, max } => {
            if finite_pos(ck, &format!("{key}.min"), *min)
                && finite_pos(ck, &format!("{key}.max"), *max)
                && max < min
            {
                ck.err(
                    format!("{key}.max"),
                    format!("max ({max}) is below min ({min})"),
                );
            }
        }
        SizeSpec::Discrete { diameters, weights } => {
            if diameters.is_empty() {
                ck.err(format!("{key}.diameters"), "needs at least one diameter");
            }
            for (i, d) in diameters.iter().enumerate() {
                finite_pos(ck, &format!("{key}.diameters[{i}]"), *d);
            }
            if let Some(w) = weights {
                if w.len() != diameters.len() {
                    ck.err(
                        format!("{key}.weights"),
                        format!("{} weights for {} diameters", w.len(), diameters.len()),
                    );
                }
                if w.iter().any(|x| !(x.is_finite() && *x >= 0.0)) || w.iter().sum::<f64>() <= 0.0 {
                    ck.err(
                        format!("{key}.weights"),
                        "weights must be >= 0 with a positive sum",
                    );
                }
            }
        }
        SizeSpec::Gaussian {
            mean,
            std,
            min,
            max,
        } => {
            finite_pos(ck, &format!("{key}.mean"), *mean);
            if !(std.is_finite() && *std >= 0.0) {
                ck.err(format!("{key}.std"), "must be >= 0");
            }
            if finite_pos(ck, &format!("{key}.min"), *min)
                && finite_pos(ck, &format!("{key}.max"), *max)
                && (max < min || mean < min || mean > max)
            {
                ck.err(format!("{key}.max"), "need min <= mean <= max");
            }
        }
        SizeSpec::Lognormal {
            median,
            sigma,
            min,
            max,
        } => {
            finite_pos(ck, &format!("{key}.median"), *median);
            if !(sigma.is_finite() && *sigma >= 0.0) {
                ck.err(format!("{key}.sigma"), "must be >= 0");
            }
            if finite_pos(ck, &format!("{key}.min"), *min)
                && finite_pos(ck, &format!("{key}.max"), *max)
                && (max < min || median < min || median > max)
            {
                ck.err(format!("{key}.max"), "need min <= median <= max");
            }
        }
    }
}

/// The contact law of a spec (LAMMPS defaults for kt and gamma_t).
pub fn law_params(l: &LawSpec) -> Option<ContactParams> {
    let model = ContactModel::from_name(&l.model)?;
    let mut p = ContactParams::new(
        model,
        l.kn,
        l.kt,
        l.gamma_n,
        l.gamma_t,
        l.mu,
        l.tangential_damping,
    );
    p.limit_damping = l.limit_damping;
    Some(p)
}

fn validate(
    s: &Scenario,
    ck: &mut Checker,
    base_dir: &Path,
    warnings: &mut Vec<String>,
) -> Option<LammpsData> {
    let d = &s.domain;
    for a in 0..3 {
        if !(d.lo[a].is_finite() && d.hi[a].is_finite() && d.hi[a] > d.lo[a]) {
            ck.err(
                "domain.hi",
                format!(
                    "hi must exceed lo on every axis (axis {a}: lo {}, hi {})",
                    d.lo[a], d.hi[a]
                ),
            );
        }
    }
    // materials
    if s.materials.is_empty() {
        ck.err("materials", "at least one material is needed");
    }
    for (i, m) in s.materials.iter().enumerate() {
        finite_pos(ck, &format!("materials[{i}].density"), m.density);
        if s.materials[..i].iter().any(|o| o.name == m.name) {
            ck.err(
                format!("materials[{i}].name"),
                format!("material '{}' defined twice", m.name),
            );
        }
    }
    let material = |name: &str| s.materials.iter().position(|m| m.name == name);
    // laws
    if !s.laws.contains_key("default") {
        ck.err("laws", "a law named 'default' is required");
    }
    for (name, l) in &s.laws {
        match law_params(l) {
            None => ck.err(
                format!("laws.{name}.model"),
                format!(
                    "unknown model '{}' (expected hertz_history, hooke_history or hooke)",
                    l.model
                ),
            ),
            Some(p) => {
                for prob in p.validate() {
                    ck.err(format!("laws.{name}"), prob);
                }
            }
        }
    }
    for (i, c) in s.contacts.iter().enumerate() {
        for (k, m) in c.materials.iter().enumerate() {
            if material(m).is_none() {
                ck.err(
                    format!("contacts[{i}].materials[{k}]"),
                    format!("no material named '{m}'"),
                );
            }
        }
        if !s.laws.contains_key(&c.law) {
            ck.err(
                format!("contacts[{i}].law"),
                format!("no law named '{}'", c.law),
            );
        }
    }
    for (i, w) in d.walls.iter().enumerate() {
        if let Some(l) = &w.law {
            if !s.laws.contains_key(l) {
                ck.err(
                    format!("domain.walls[{i}].law"),
                    format!("no law named '{l}'"),
                );
            }
        }
        let a = w.axis.index();
        if d.periodic.contains(&w.axis) {
            ck.err(
                format!("domain.walls[{i}].axis"),
                "a wall normal to a periodic axis",
            );
        }
        if w.position < d.lo[a] || w.position > d.hi[a] {
            warnings.push(format!(
                "domain.walls[{i}]: wall at {} lies outside the box",
                w.position
            ));
        }
    }
    if let Some(l) = &d.side_wall_law {
        if !s.laws.contains_key(l) {
            ck.err("domain.side_wall_law", format!("no law named '{l}'"));
        }
    }
    for (i, f) in d.open.iter().enumerate() {
        let (a, _) = f.axis_side();
        if d.periodic.iter().any(|p| p.index() == a) {
            ck.err(
                format!("domain.open[{i}]"),
                "an open face on a periodic axis",
            );
        }
    }
    // sizes: largest diameter anywhere
    let mut d_max: f64 = 0.0;
    if let Some(b) = &s.base {
        if b.method != "random_monolayer" {
            ck.err(
                "base.method",
                format!("unknown method '{}' (expected random_monolayer)", b.method),
            );
        }
        if material(&b.material).is_none() {
            ck.err(
                "base.material",
                format!("no material named '{}'", b.material),
            );
        }
        check_size(ck, "base.size", &b.size);
        d_max = d_max.max(b.size.max_diameter());
        if let Some(c) = b.coverage {
            if !(c > 0.0 && c <= 0.547) {
                ck.err("base.coverage", format!("must be in (0, 0.547] (random sequential deposition jams near 0.547; got {c})"));
            }
        }
        for (k, (lo, hi)) in [(b.lo, b.hi)].iter().enumerate() {
            let _ = k;
            let lo = lo.unwrap_or([d.lo[0], d.lo[1]]);
            let hi = hi.unwrap_or([d.hi[0], d.hi[1]]);
            for a in 0..2 {
                if lo[a] < d.lo[a] || hi[a] > d.hi[a] || hi[a] <= lo[a] {
                    ck.err(
                        "base.hi",
                        "the base area must lie inside the box, with hi > lo",
                    );
                }
            }
        }
    }
    let mut data = None;
    if let Some(ps) = &s.particles {
        let p = base_dir.join(&ps.data_file);
        match LammpsData::read_with(&p, crate::lammps_io::overlap_reads()) {
            Err(e) => ck.err("particles.data_file", format!("{e}")),
            Ok(dat) => {
                for a in &dat.atoms {
                    d_max = d_max.max(a.diameter);
                    if a.kind as usize > s.materials.len() {
                        ck.err(
                            "particles.data_file",
                            format!(
                                "atom {} has type {} but only {} materials are defined",
                                a.id,
                                a.kind,
                                s.materials.len()
                            ),
                        );
                        break;
                    }
                }
                data = Some(dat);
            }
        }
    }
    for (i, ins) in s.inserters.iter().enumerate() {
        let key = format!("inserters[{i}]");
        if s.inserters[..i].iter().any(|o| o.name == ins.name) {
            ck.err(
                format!("{key}.name"),
                format!("inserter '{}' defined twice", ins.name),
            );
        }
        if material(&ins.material).is_none() {
            ck.err(
                format!("{key}.material"),
                format!("no material named '{}'", ins.material),
            );
        }
        check_size(ck, &format!("{key}.size"), &ins.size);
        d_max = d_max.max(ins.size.max_diameter());
        let r = &ins.region;
        for a in 0..3 {
            if r.lo[a] < d.lo[a] || r.hi[a] > d.hi[a] {
                ck.err(
                    format!("{key}.region"),
                    format!(
                        "the region lies outside the box on axis {} (region {}..{}, box {}..{})",
                        ["x", "y", "z"][a],
                        r.lo[a],
                        r.hi[a],
                        d.lo[a],
                        d.hi[a]
                    ),
                );
                break;
            }
            if r.hi[a] - r.lo[a] < ins.size.max_diameter() {
                ck.err(
                    format!("{key}.region"),
                    format!(
                        "the region is thinner than the largest particle on axis {}",
                        ["x", "y", "z"][a]
                    ),
                );
                break;
            }
        }
        match (ins.mass_rate, ins.volume_fraction) {
            (Some(m), None) => {
                finite_pos(ck, &format!("{key}.mass_rate"), m);
            }
            (None, Some(f)) => {
                if !(f > 0.0 && f <= 0.5) {
                    ck.err(
                        format!("{key}.volume_fraction"),
                        format!("must be in (0, 0.5] (got {f})"),
                    );
                }
            }
            _ => ck.err(&key, "give exactly one of mass_rate and volume_fraction"),
        }
        if ins.every == Some(0) {
            ck.err(format!("{key}.every"), "must be at least 1 step");
        }
        if ins.attempts == Some(0) {
            ck.err(format!("{key}.attempts"), "must be at least 1");
        }
    }
    // time
    let t = &s.time;
    if finite_pos(ck, "time.dt", t.dt) {
        // dt against the shortest contact: the fastest impact is a fall through the box
        let g = t
            .gravity
            .map(|g| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt())
            .unwrap_or(s.units.gravity());
        let speed = (2.0 * g * (d.hi[2] - d.lo[2]).abs()).sqrt().max(1e-9);
        if d_max > 0.0 {
            for (name, l) in &s.laws {
                if let Some(p) = law_params(l) {
                    let (mut worst, mut worst_m) = (f64::INFINITY, "");
                    for m in &s.materials {
                        let r = 0.5 * d_max;
                        let mass = m.density * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
                        let tc = contact_time_estimate(
                            &p,
                            Body { radius: r, mass },
                            Some(Body { radius: r, mass }),
                            speed,
                        );
                        if tc < worst {
                            worst = tc;
                            worst_m = &m.name;
                        }
                    }
                    if worst.is_finite() && t.dt > worst / 5.0 {
                        ck.err(
                            "time.dt",
                            format!(
                                "dt = {} is far above the contact time {worst:.3e} of law '{name}' ({worst_m}, impact {speed:.3e}): fewer than 5 steps per contact",
                                t.dt
                            ),
                        );
                    } else if worst.is_finite() && t.dt > worst / 20.0 {
                        warnings.push(format!("time.dt: only {:.0} steps per contact for law '{name}' at impact speed {speed:.3e}", worst / t.dt));
                    }
                }
            }
        }
    }
    if let Some(sk) = t.skin {
        finite_pos(ck, "time.skin", sk);
    }
    // periodic boxes must hold two cutoffs, and under the relative rule the ghosts' reach
    // (one image of a particle per face)
    let skin = t.skin.unwrap_or(0.1 * d_max);
    let relative = t.neighbor_check.unwrap_or_default() == talus_engine::NeighborCheck::Relative;
    let reach = talus_engine::skin_check::ghost_halo(
        0.5 * d_max,
        skin,
        talus_engine::NeighborCheck::Relative,
    );
    for p in &d.periodic {
        let a = p.index();
        let l = d.hi[a] - d.lo[a];
        if d_max > 0.0 && l < 2.0 * (d_max + skin) * (1.0 + 1e-6) {
            ck.err(
                "domain.periodic",
                format!(
                    "the periodic length {l} along {:?} is below two interaction ranges ({})",
                    p,
                    2.0 * (d_max + skin)
                ),
            );
        } else if relative && d_max > 0.0 && l < reach * (1.0 + 1e-6) {
            ck.err(
                "domain.periodic",
                format!(
                    "the periodic length {l} along {:?} is below the reach of the relative \
                     rebuild rule's ghosts (largest diameter + 4 skins = {reach}): use a \
                     smaller skin or time.neighbor_check = \"lammps\"",
                    p
                ),
            );
        }
    }
    if d.side_walls && !d.periodic.contains(&Axis::Y) {
        warnings.push(
            "domain.side_walls: y was not periodic; side walls added at y = lo and y = hi".into(),
        );
    }
    // stages
    if s.stages.is_empty() {
        ck.err("stages", "at least one stage is needed");
    }
    for (i, st) in s.stages.iter().enumerate() {
        let key = format!("stages[{i}]");
        if s.stages[..i].iter().any(|o| o.name == st.name) {
            ck.err(
                format!("{key}.name"),
                format!("stage '{}' defined twice", st.name),
            );
        }
        for (k, n) in st.inserters.iter().enumerate() {
            if !s.inserters.iter().any(|x| &x.name == n) {
                ck.err(
                    format!("{key}.inserters[{k}]"),
                    format!("no inserter named '{n}'"),
                );
            }
        }
        if st.max_time.is_none() && st.max_steps.is_none() {
            ck.err(
                &key,
                "give max_time or max_steps (a steady-state criterion alone might never end)",
            );
        }
        if let Some(mt) = st.max_time {
            finite_pos(ck, &format!("{key}.max_time"), mt);
        }
        if st.max_steps == Some(0) {
            ck.err(format!("{key}.max_steps"), "must be at least 1");
        }
        if let Some(sd) = &st.steady {
            finite_pos(ck, &format!("{key}.steady.window"), sd.window);
            for (n, v) in [
                ("tolerance", sd.tolerance),
                ("count_tolerance", sd.count_tolerance),
            ] {
                if let Some(v) = v {
                    finite_pos(ck, &format!("{key}.steady.{n}"), v);
                }
            }
        }
    }
    let o = &s.output;
    if o.thermo_every == 0 {
        ck.err("output.thermo_every", "must be at least 1");
    }
    if o.keep_checkpoints == 0 {
        ck.err("output.keep_checkpoints", "must be at least 1");
    }
    if o.sample_every == 0 {
        ck.err("output.sample_every", "must be at least 1");
    }
    data
}

/// The engine configuration of a validated scenario, and what else the run needs to know.
#[derive(Clone, Debug)]
pub struct Resolved {
    /// Engine configuration.
    pub config: SimConfig,
    /// Material index (particle type, 0-based) by name.
    pub materials: Vec<String>,
    /// Densities by type.
    pub densities: Vec<f64>,
    /// Largest diameter anywhere.
    pub d_max: f64,
}

impl Loaded {
    /// Material index by name.
    pub fn material(&self, name: &str) -> usize {
        self.scenario
            .materials
            .iter()
            .position(|m| m.name == name)
            .expect("validated")
    }

    /// Builds the engine configuration.
    pub fn resolve(&self) -> Resolved {
        let s = &self.scenario;
        let law = |name: &str| law_params(&s.laws[name]).expect("validated");
        let n = s.materials.len();
        let mut table = ContactTable::uniform(n, law("default"));
        for c in &s.contacts {
            table.set(
                self.material(&c.materials[0]),
                self.material(&c.materials[1]),
                law(&c.law),
            );
        }
        let wall_default = if s.laws.contains_key("wall") {
            "wall"
        } else {
            "default"
        };
        let d = &s.domain;
        let mut periodic = [false; 3];
        for a in &d.periodic {
            periodic[a.index()] = true;
        }
        let mut walls: Vec<Wall> = d
            .walls
            .iter()
            .map(|w| Wall {
                axis: w.axis.index(),
                position: w.position,
                side: match w.side {
                    Side::Above => WallSide::Above,
                    Side::Below => WallSide::Below,
                },
                params: law(w.law.as_deref().unwrap_or(wall_default)),
            })
            .collect();
        if d.side_walls {
            periodic[1] = false;
            let p = law(d.side_wall_law.as_deref().unwrap_or(wall_default));
            walls.push(Wall {
                axis: 1,
                position: d.lo[1],
                side: WallSide::Above,
                params: p,
            });
            walls.push(Wall {
                axis: 1,
                position: d.hi[1],
                side: WallSide::Below,
                params: p,
            });
        }
        let outflow = d
            .open
            .iter()
            .map(|f| {
                let (a, upper) = f.axis_side();
                if upper {
                    OutflowRegion {
                        axis: a,
                        above: Some(d.hi[a]),
                        below: None,
                    }
                } else {
                    OutflowRegion {
                        axis: a,
                        above: None,
                        below: Some(d.lo[a]),
                    }
                }
            })
            .collect();
        let mut d_max: f64 = 0.0;
        if let Some(b) = &s.base {
            d_max = d_max.max(b.size.max_diameter());
        }
        for i in &s.inserters {
            d_max = d_max.max(i.size.max_diameter());
        }
        if let Some(dat) = &self.data {
            for a in &dat.atoms {
                d_max = d_max.max(a.diameter);
            }
        }
        let domain = Domain {
            lo: d.lo,
            hi: d.hi,
            periodic,
            walls,
            outflow,
        };
        let skin = s.time.skin.unwrap_or(0.1 * d_max);
        let mut config = SimConfig::new(domain, table, s.time.dt, skin);
        config.gravity = s.time.gravity.unwrap_or([0.0, 0.0, -s.units.gravity()]);
        if let Some(se) = s.time.sort_every {
            config.sort_every = se;
        }
        if let Some(nc) = s.time.neighbor_check {
            config.neighbor_check = nc;
        }
        if let Some(b) = s.time.balance {
            config.balance = b;
        }
        Resolved {
            config,
            materials: s.materials.iter().map(|m| m.name.clone()).collect(),
            densities: s.materials.iter().map(|m| m.density).collect(),
            d_max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const MINIMAL: &str = r#"
units = "cgs"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [2.0, 1.0, 2.0]
periodic = ["y"]
open = ["x_hi"]
[[domain.walls]]
axis = "z"
position = 0.0
side = "above"
[time]
dt = 1e-5
[[materials]]
name = "glass"
density = 2.5
[laws.default]
model = "hertz_history"
kn = 2.57e6
gamma_n = 5000.0
mu = 0.5
[[inserters]]
name = "slit"
material = "glass"
region = { lo = [0.0, 0.0, 1.5], hi = [0.5, 1.0, 1.9] }
mass_rate = 10.0
size = { dist = "mono", diameter = 0.1 }
[[stages]]
name = "pour"
inserters = ["slit"]
max_time = 0.01
"#;

    fn problems(text: &str) -> String {
        match load_str(Path::new("s.toml"), text) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn minimal_scenario_validates() {
        let l = load_str(Path::new("heap.toml"), MINIMAL).unwrap();
        assert_eq!(l.name, "heap");
        let r = l.resolve();
        assert_eq!(r.config.domain.periodic, [false, true, false]);
        assert_eq!(r.config.domain.outflow.len(), 1);
        assert!((r.config.skin - 0.01).abs() < 1e-15);
        assert_eq!(r.config.gravity, [0.0, 0.0, -981.0]);
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let t = MINIMAL.replace("mu = 0.5", "mu = 0.5\nfriction = 0.3");
        let p = problems(&t);
        assert!(
            p.starts_with("s.toml:22:1: laws.default.friction: unknown field `friction`"),
            "{p}"
        );
    }

    #[test]
    fn neighbor_check_is_read_and_checked() {
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-5\nneighbor_check = \"lammps\"");
        let l = load_str(Path::new("s.toml"), &t).unwrap();
        assert_eq!(
            l.resolve().config.neighbor_check,
            talus_engine::NeighborCheck::Lammps
        );
        let r = load_str(Path::new("s.toml"), MINIMAL).unwrap().resolve();
        assert_eq!(
            r.config.neighbor_check,
            talus_engine::NeighborCheck::Relative
        );
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-5\nneighbor_check = \"often\"");
        let p = problems(&t);
        assert!(
            p.starts_with("s.toml:14:18: time.neighbor_check: unknown variant `often`"),
            "{p}"
        );
    }

    #[test]
    fn balance_is_read_and_checked() {
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-5\nbalance = \"time\"");
        let l = load_str(Path::new("s.toml"), &t).unwrap();
        assert_eq!(l.resolve().config.balance, talus_engine::Balance::Time);
        let r = load_str(Path::new("s.toml"), MINIMAL).unwrap().resolve();
        assert_eq!(r.config.balance, talus_engine::Balance::Count);
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-5\nbalance = \"work\"");
        let p = problems(&t);
        assert!(
            p.starts_with("s.toml:14:11: time.balance: unknown variant `work`"),
            "{p}"
        );
    }

    /// A periodic width that holds two interaction ranges but not the relative rule's
    /// ghosts (a skin of 3 diameters): an error naming the key, not under LAMMPS' rule.
    #[test]
    fn a_periodic_width_below_the_relative_rules_reach_is_refused() {
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-5\nskin = 0.3");
        let p = problems(&t);
        assert!(
            p.contains("domain.periodic: the periodic length 1 along Y is below the reach of the relative rebuild rule's ghosts"),
            "{p}"
        );
        let t = t.replace("skin = 0.3", "skin = 0.3\nneighbor_check = \"lammps\"");
        assert!(load_str(Path::new("s.toml"), &t).is_ok());
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        let t = MINIMAL.replace("density = 2.5", "density = \"heavy\"");
        let p = problems(&t);
        assert!(
            p.starts_with("s.toml:16:11: materials[0].density: invalid type: string"),
            "{p}"
        );
    }

    #[test]
    fn impossible_values_are_reported_together() {
        let t = MINIMAL
            .replace("diameter = 0.1", "diameter = -0.1")
            .replace("hi = [0.5, 1.0, 1.9]", "hi = [0.5, 1.0, 2.9]")
            .replace("dt = 1e-5", "dt = 1e-3");
        let p = problems(&t);
        assert!(
            p.contains(
                "s.toml:25:1: inserters[0].region: the region lies outside the box on axis z"
            ),
            "{p}"
        );
        assert!(
            p.contains(
                "s.toml:27:25: inserters[0].size.diameter: must be a positive number (got -0.1)"
            ),
            "{p}"
        );
        let t = MINIMAL.replace("dt = 1e-5", "dt = 1e-3");
        let p = problems(&t);
        assert!(
            p.contains("s.toml:13:1: time.dt: dt = 0.001 is far above the contact time"),
            "{p}"
        );
    }
}
