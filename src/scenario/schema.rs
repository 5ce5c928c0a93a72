//! The scenario file format (TOML). Every key, its unit and its default is documented in
//! `docs/scenario.md`; unknown keys are errors.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Unit system of every number in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// centimetre, gram, second (LAMMPS `units cgs`).
    Cgs,
    /// metre, kilogram, second.
    Si,
}

impl Units {
    /// Standard gravity in these units.
    pub fn gravity(self) -> f64 {
        match self {
            Units::Cgs => 981.0,
            Units::Si => 9.81,
        }
    }
    /// Name of the mass unit.
    pub fn mass_unit(self) -> &'static str {
        match self {
            Units::Cgs => "g",
            Units::Si => "kg",
        }
    }
    /// Name of the mass-rate unit.
    pub fn rate_unit(self) -> &'static str {
        match self {
            Units::Cgs => "g_per_s",
            Units::Si => "kg_per_s",
        }
    }
}

/// An axis name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x
    X,
    /// y
    Y,
    /// z
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// A face of the box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Face {
    /// x = lo
    XLo,
    /// x = hi
    XHi,
    /// y = lo
    YLo,
    /// y = hi
    YHi,
    /// z = lo
    ZLo,
    /// z = hi
    ZHi,
}

impl Face {
    /// (axis, upper?)
    pub fn axis_side(self) -> (usize, bool) {
        match self {
            Face::XLo => (0, false),
            Face::XHi => (0, true),
            Face::YLo => (1, false),
            Face::YHi => (1, true),
            Face::ZLo => (2, false),
            Face::ZHi => (2, true),
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Run name (default: the file name without extension).
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// Unit system.
    pub units: Units,
    /// The box.
    pub domain: DomainSpec,
    /// Time stepping.
    pub time: TimeSpec,
    /// Particle materials; their order gives the particle types 1, 2, ...
    pub materials: Vec<MaterialSpec>,
    /// Named contact laws; `default` is required.
    pub laws: BTreeMap<String, LawSpec>,
    /// Laws for particular pairs of materials (others use `default`).
    #[serde(default)]
    pub contacts: Vec<PairLawSpec>,
    /// A rough base generated on the floor.
    pub base: Option<BaseSpec>,
    /// Particles read from a LAMMPS data file.
    pub particles: Option<ParticlesSpec>,
    /// Particle sources.
    #[serde(default)]
    pub inserters: Vec<InserterSpec>,
    /// Stages, run in order.
    pub stages: Vec<StageSpec>,
    /// Outputs.
    #[serde(default)]
    pub output: OutputSpec,
}

/// The box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainSpec {
    /// Lower corner (length).
    pub lo: [f64; 3],
    /// Upper corner (length).
    pub hi: [f64; 3],
    /// Periodic axes.
    #[serde(default)]
    pub periodic: Vec<Axis>,
    /// Faces through which particles leave (they are deleted and counted as outflow).
    #[serde(default)]
    pub open: Vec<Face>,
    /// Flat walls.
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Replace a periodic y by frictional walls at y = lo and y = hi.
    #[serde(default)]
    pub side_walls: bool,
    /// Law of the side walls (default: `wall` if defined, else `default`).
    pub side_wall_law: Option<String>,
}

/// A flat wall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Normal axis.
    pub axis: Axis,
    /// Plane position (length).
    pub position: f64,
    /// `above` (particles at larger coordinates) or `below`.
    pub side: Side,
    /// Law name (default: `wall` if defined, else `default`).
    pub law: Option<String>,
}

/// Side of a wall the particles are on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Larger coordinates.
    Above,
    /// Smaller coordinates.
    Below,
}

/// Time stepping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// Time step (time).
    pub dt: f64,
    /// Neighbour skin (length; default 0.1 of the largest diameter).
    pub skin: Option<f64>,
    /// Gravity (length/time^2; default standard gravity along -z).
    pub gravity: Option<[f64; 3]>,
    /// Re-sort particles in space every this many neighbour builds (default 20, 0 = never).
    pub sort_every: Option<u64>,
    /// When the neighbour lists are rebuilt: `"relative"` (default) or `"lammps"`.
    pub neighbor_check: Option<talus_engine::NeighborCheck>,
    /// How MPI slabs are balanced: `"count"` (default) or `"time"`.
    pub balance: Option<talus_engine::Balance>,
}

/// A material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Name.
    pub name: String,
    /// Density (mass/length^3).
    pub density: f64,
}

/// A contact law.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawSpec {
    /// `hertz_history`, `hooke_history` or `hooke`.
    pub model: String,
    /// Normal elastic constant (Hertz: force/area; Hooke: force/length).
    pub kn: f64,
    /// Tangential elastic constant (default 2/7 kn).
    pub kt: Option<f64>,
    /// Normal damping (Hertz: 1/(time length); Hooke: 1/time).
    pub gamma_n: f64,
    /// Tangential damping (default gamma_n / 2).
    pub gamma_t: Option<f64>,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// Damp the tangential motion (LAMMPS dampflag; default true).
    #[serde(default = "yes")]
    pub tangential_damping: bool,
    /// Clamp attractive normal forces to zero (LAMMPS limit_damping; default false).
    #[serde(default)]
    pub limit_damping: bool,
}

fn yes() -> bool {
    true
}

/// A law for one pair of materials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairLawSpec {
    /// The two materials.
    pub materials: [String; 2],
    /// Law name.
    pub law: String,
}

/// Particle sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "lowercase", deny_unknown_fields)]
pub enum SizeSpec {
    /// One diameter.
    Mono {
        /// Diameter (length).
        diameter: f64,
    },
    /// Diameters uniform in `[min, max]`.
    Uniform {
        /// Smallest diameter.
        min: f64,
        /// Largest diameter.
        max: f64,
    },
    /// A list of diameters with weights (by number).
    Discrete {
        /// Diameters.
        diameters: Vec<f64>,
        /// Number weights (default equal).
        weights: Option<Vec<f64>>,
    },
    /// Gaussian, truncated to `[min, max]`.
    Gaussian {
        /// Mean diameter.
        mean: f64,
        /// Standard deviation.
        std: f64,
        /// Smallest diameter kept.
        min: f64,
        /// Largest diameter kept.
        max: f64,
    },
    /// Lognormal, truncated to `[min, max]`.
    Lognormal {
        /// Median diameter.
        median: f64,
        /// Standard deviation of ln(diameter).
        sigma: f64,
        /// Smallest diameter kept.
        min: f64,
        /// Largest diameter kept.
        max: f64,
    },
}

impl SizeSpec {
    /// The largest diameter it can produce.
    pub fn max_diameter(&self) -> f64 {
        match self {
            SizeSpec::Mono { diameter } => *diameter,
            SizeSpec::Uniform { max, .. }
            | SizeSpec::Gaussian { max, .. }
            | SizeSpec::Lognormal { max, .. } => *max,
            SizeSpec::Discrete { diameters, .. } => diameters.iter().cloned().fold(0.0, f64::max),
        }
    }
    /// The smallest diameter it can produce.
    pub fn min_diameter(&self) -> f64 {
        match self {
            SizeSpec::Mono { diameter } => *diameter,
            SizeSpec::Uniform { min, .. }
            | SizeSpec::Gaussian { min, .. }
            | SizeSpec::Lognormal { min, .. } => *min,
            SizeSpec::Discrete { diameters, .. } => {
                diameters.iter().cloned().fold(f64::INFINITY, f64::min)
            }
        }
    }
}

/// A rough base generated before the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    /// `random_monolayer`: random sequential deposition of frozen spheres on the floor.
    pub method: String,
    /// Material of the base spheres.
    pub material: String,
    /// Their sizes.
    pub size: SizeSpec,
    /// Target area fraction of the floor covered (default 0.5; random sequential
    /// deposition jams near 0.547).
    pub coverage: Option<f64>,
    /// Random seed (default 1).
    pub seed: Option<u64>,
    /// Floor area covered, `[x_lo, y_lo]` (default the box).
    pub lo: Option<[f64; 2]>,
    /// Floor area covered, `[x_hi, y_hi]` (default the box).
    pub hi: Option<[f64; 2]>,
}

/// Particles from a LAMMPS data file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticlesSpec {
    /// Path of the data file (relative to the scenario file), `atom_style sphere`.
    pub data_file: String,
    /// Atom types (1-based) to freeze.
    #[serde(default)]
    pub frozen_types: Vec<u32>,
}

/// An axis-aligned box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Lower corner.
    pub lo: [f64; 3],
    /// Upper corner.
    pub hi: [f64; 3],
}

/// A particle source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InserterSpec {
    /// Name (stages refer to it).
    pub name: String,
    /// Material of the inserted particles.
    pub material: String,
    /// Where particles are placed (wholly inside).
    pub region: RegionSpec,
    /// Target mass flow rate (mass/time); exclusive with `volume_fraction`.
    pub mass_rate: Option<f64>,
    /// Fill the region to this solid fraction every `every` steps (LAMMPS `fix pour`-like).
    pub volume_fraction: Option<f64>,
    /// Velocity of inserted particles (length/time; default 0).
    pub velocity: Option<[f64; 3]>,
    /// LAMMPS `fix pour` semantics: a particle placed a height `s` below the top of the
    /// region gets the downward speed it would have after falling `s` from the top with
    /// the given velocity, `v_z = -sqrt(v_z0^2 + 2 g s)` (default false).
    #[serde(default)]
    pub fall_from_top: bool,
    /// Insertion interval in steps (default 100 for `mass_rate`; for `volume_fraction`
    /// the fall time through the region, as `fix pour`).
    pub every: Option<u64>,
    /// Sizes.
    pub size: SizeSpec,
    /// Random seed (default 1).
    pub seed: Option<u64>,
    /// Placement attempts per particle before it waits for the next insertion (default 50).
    pub attempts: Option<u32>,
}

/// Ending a stage when the flow is steady.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteadySpec {
    /// Averaging window (time).
    pub window: f64,
    /// Allowed relative difference of inflow and outflow mass rates (default 0.05).
    pub tolerance: Option<f64>,
    /// Allowed relative spread of the particle count over the window (default 0.02).
    pub count_tolerance: Option<f64>,
}

/// A stage of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageSpec {
    /// Name.
    pub name: String,
    /// Active inserters.
    #[serde(default)]
    pub inserters: Vec<String>,
    /// Longest duration (time).
    pub max_time: Option<f64>,
    /// Most steps.
    pub max_steps: Option<u64>,
    /// End early at steady state.
    pub steady: Option<SteadySpec>,
    /// Write samples for the analysis during this stage.
    #[serde(default)]
    pub sample: bool,
    /// At the end: freeze every particle whose centre is below this height.
    pub freeze_below: Option<f64>,
    /// At the end: delete every mobile particle whose centre is above this height.
    pub delete_above: Option<f64>,
}

/// Outputs (intervals in steps; 0 turns an output off).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// thermo.csv interval (default 1000).
    #[serde(default = "d_thermo")]
    pub thermo_every: u64,
    /// LAMMPS dump interval (default 0).
    #[serde(default)]
    pub dump_every: u64,
    /// VTU interval (default 0).
    #[serde(default)]
    pub vtu_every: u64,
    /// Checkpoint interval (default 20000).
    #[serde(default = "d_ckpt")]
    pub checkpoint_every: u64,
    /// Checkpoints kept (default 3).
    #[serde(default = "d_keep")]
    pub keep_checkpoints: usize,
    /// Sample interval in sampling stages (default 1000).
    #[serde(default = "d_thermo")]
    pub sample_every: u64,
}

fn d_thermo() -> u64 {
    1000
}
fn d_ckpt() -> u64 {
    20000
}
fn d_keep() -> usize {
    3
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec {
            thermo_every: d_thermo(),
            dump_every: 0,
            vtu_every: 0,
            checkpoint_every: d_ckpt(),
            keep_checkpoints: d_keep(),
            sample_every: d_thermo(),
        }
    }
}
