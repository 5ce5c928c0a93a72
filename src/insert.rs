//! Particle sources: a region (the paper's slit) where particles are placed without
//! overlap, at rest or at a prescribed velocity, either at a target mass flow rate or,
//! like LAMMPS `fix pour`, by filling the region to a solid fraction at intervals.

use crate::placement::Placement;
use crate::rng::Rng;
use crate::scenario::{InserterSpec, Loaded};
use crate::sizes::{draw_diameter, mean_volume};
use serde::{Deserialize, Serialize};
use talus_engine::{ParticleInit, Simulation};

/// What an inserter remembers between steps (part of every checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InserterState {
    /// Name.
    pub name: String,
    /// Random generator.
    pub rng: Rng,
    /// Steps during which it was active.
    pub active_steps: u64,
    /// Mass placed so far.
    pub inserted_mass: f64,
    /// Particles placed so far.
    pub inserted: u64,
    /// Diameter drawn for the next particle (kept when it could not be placed yet).
    pub next_diameter: Option<f64>,
    /// Placement attempts that failed (the region was full).
    pub failed_attempts: u64,
}

impl InserterState {
    /// Fresh state.
    pub fn new(spec: &InserterSpec) -> Self {
        InserterState {
            name: spec.name.clone(),
            rng: Rng::new(spec.seed.unwrap_or(1)),
            active_steps: 0,
            inserted_mass: 0.0,
            inserted: 0,
            next_diameter: None,
            failed_attempts: 0,
        }
    }
}

/// Insertion interval in steps.
pub fn interval(spec: &InserterSpec, dt: f64, g: f64) -> u64 {
    if let Some(e) = spec.every {
        return e;
    }
    if spec.mass_rate.is_some() {
        return 10;
    }
    // fix pour: the time to fall through the region from the insertion velocity
    let h = spec.region.hi[2] - spec.region.lo[2];
    let v0 = -spec.velocity.unwrap_or([0.0; 3])[2];
    let t = (-v0 + (v0 * v0 + 2.0 * g * h).sqrt()) / g.max(1e-300);
    ((t / dt).round() as u64).max(1)
}

/// Called every step while the inserter is active: counts the step and, on insertion
/// steps, queues particles in the simulation. Returns how many were queued.
pub fn step(
    spec: &InserterSpec,
    st: &mut InserterState,
    sim: &mut Simulation,
    loaded: &Loaded,
    next_id: &mut u64,
    placement: &mut Placement,
) -> usize {
    st.active_steps += 1;
    let dt = sim.config.dt;
    let g = (sim.config.gravity.iter().map(|c| c * c).sum::<f64>()).sqrt();
    let every = interval(spec, dt, g);
    if !(st.active_steps - 1).is_multiple_of(every) {
        return 0;
    }
    let kind = loaded.material(&spec.material);
    let density = loaded.scenario.materials[kind].density;
    let mass_of = |d: f64| ParticleInit::lammps_mass(0.5 * d, density);
    let r = &spec.region;
    let dom = sim.config.domain.clone();
    // existing particles near the region
    let d_max = spec.size.max_diameter().max(2.0 * sim.r_max());
    let periodic: [Option<(f64, f64)>; 3] = std::array::from_fn(|a| {
        let spans = r.lo[a] <= dom.lo[a] && r.hi[a] >= dom.hi[a];
        (dom.periodic[a] && spans).then(|| (dom.lo[a], dom.hi[a] - dom.lo[a]))
    });
    placement.reset(d_max, periodic);
    // every particle near the region, on every process (so all place alike)
    let lo: [f64; 3] = std::array::from_fn(|a| {
        if periodic[a].is_some() {
            f64::NEG_INFINITY
        } else {
            r.lo[a] - d_max
        }
    });
    let hi: [f64; 3] = std::array::from_fn(|a| {
        if periodic[a].is_some() {
            f64::INFINITY
        } else {
            r.hi[a] + d_max
        }
    });
    for (x, rad) in sim.gather_near(lo, hi) {
        placement.add(x, rad);
    }
    for q in sim.pending_insertions() {
        placement.add(q.x, q.radius);
    }
    // how much to place now
    let (mut budget_mass, mut budget_count) = match (spec.mass_rate, spec.volume_fraction) {
        (Some(rate), _) => (
            rate * st.active_steps as f64 * dt - st.inserted_mass,
            u64::MAX,
        ),
        (_, Some(phi)) => {
            let vol: f64 = (0..3).map(|a| r.hi[a] - r.lo[a]).product();
            (
                f64::INFINITY,
                (phi * vol / mean_volume(&spec.size)).round() as u64,
            )
        }
        _ => unreachable!("validated"),
    };
    let attempts = spec.attempts.unwrap_or(50);
    let v = spec.velocity.unwrap_or([0.0; 3]);
    let mut queued = 0;
    while budget_count > 0 {
        let d = match st.next_diameter {
            Some(d) => d,
            None => {
                let d = draw_diameter(&spec.size, &mut st.rng);
                st.next_diameter = Some(d);
                d
            }
        };
        let m = mass_of(d);
        if m > budget_mass {
            break;
        }
        let rad = 0.5 * d;
        let mut placed = None;
        for _ in 0..attempts {
            let x: [f64; 3] = std::array::from_fn(|a| {
                if periodic[a].is_some() {
                    st.rng.range(dom.lo[a], dom.hi[a])
                } else {
                    st.rng.range(r.lo[a] + rad, r.hi[a] - rad)
                }
            });
            if placement.fits(x, rad, 1e-6 * d) {
                placed = Some(x);
                break;
            }
            st.failed_attempts += 1;
        }
        let Some(x) = placed else {
            break;
        };
        placement.add(x, rad);
        let mut v = v;
        if spec.fall_from_top {
            // LAMMPS fix_pour.cpp: vz = -sqrt(vz0^2 + 2 g (hi - z))
            v[2] = -(v[2] * v[2] + 2.0 * g * (r.hi[2] - x[2])).sqrt();
        }
        sim.insert(ParticleInit {
            id: *next_id,
            kind: kind as u32,
            radius: rad,
            mass: m,
            x,
            v,
            omega: [0.0; 3],
            frozen: false,
        });
        *next_id += 1;
        st.inserted += 1;
        st.inserted_mass += m;
        st.next_diameter = None;
        budget_mass -= m;
        budget_count -= 1;
        queued += 1;
    }
    queued
}
