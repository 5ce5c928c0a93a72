//! `talus contact`: what a contact law does at the chosen time step, computed by
//! integrating the binary collision with the engine itself: contact time, restitution at
//! three impact speeds, static overlap under a load, steps per contact.

use talus_engine::{
    ContactModel, ContactParams, ContactTable, Domain, ParticleInit, SimConfig, Simulation, Wall,
    WallSide,
};

/// One side of a collision: a sphere of `radius` and `mass`, or a wall (`None`).
#[derive(Clone, Copy, Debug)]
pub struct Body {
    /// Radius.
    pub radius: f64,
    /// Mass.
    pub mass: f64,
}

/// Outcome of one head-on collision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Collision {
    /// Impact speed (relative, normal).
    pub speed: f64,
    /// Time in contact.
    pub contact_time: f64,
    /// Coefficient of restitution (rebound / impact speed).
    pub restitution: f64,
    /// Largest overlap / smaller diameter.
    pub max_overlap_fraction: f64,
}

/// Contact-time estimate from elastic theory (for choosing the integration step).
pub fn contact_time_estimate(law: &ContactParams, a: Body, b: Option<Body>, speed: f64) -> f64 {
    let (reff, meff) = match b {
        Some(b) => (
            a.radius * b.radius / (a.radius + b.radius),
            a.mass * b.mass / (a.mass + b.mass),
        ),
        None => (a.radius, a.mass),
    };
    match law.model {
        // LAMMPS Hertz: F = kn sqrt(R_eff) delta^(3/2); t_c = 2.94 (meff / k)^(2/5) v^(-1/5)
        ContactModel::HertzHistory => {
            2.94 * (meff / (law.kn * reff.sqrt())).powf(0.4) * speed.max(1e-12).powf(-0.2)
        }
        _ => std::f64::consts::PI * (meff / law.kn).sqrt(),
    }
}

/// Integrates a head-on collision (no gravity) with the engine at a step fine enough to
/// resolve it (1/2000 of the elastic estimate) and measures it.
pub fn collide(law: &ContactParams, a: Body, b: Option<Body>, speed: f64) -> Collision {
    let dt = contact_time_estimate(law, a, b, speed) / 2000.0;
    let gap = 1e-6 * a.radius;
    let (domain, parts) = match b {
        Some(b) => {
            let total = a.mass + b.mass;
            // centre-of-mass frame
            let pa = ParticleInit {
                id: 1,
                kind: 0,
                radius: a.radius,
                mass: a.mass,
                x: [-a.radius - gap, 0.0, 0.0],
                v: [speed * b.mass / total, 0.0, 0.0],
                omega: [0.0; 3],
                frozen: false,
            };
            let pb = ParticleInit {
                id: 2,
                radius: b.radius,
                mass: b.mass,
                x: [b.radius + gap, 0.0, 0.0],
                v: [-speed * a.mass / total, 0.0, 0.0],
                ..pa.clone()
            };
            let l = 10.0 * (a.radius + b.radius);
            (
                Domain {
                    lo: [-l; 3],
                    hi: [l; 3],
                    periodic: [false; 3],
                    walls: vec![],
                    outflow: vec![],
                },
                vec![pa, pb],
            )
        }
        None => {
            let wall = Wall {
                axis: 0,
                position: 0.0,
                side: WallSide::Above,
                params: *law,
            };
            let pa = ParticleInit {
                id: 1,
                kind: 0,
                radius: a.radius,
                mass: a.mass,
                x: [a.radius + gap, 0.0, 0.0],
                v: [-speed, 0.0, 0.0],
                omega: [0.0; 3],
                frozen: false,
            };
            let l = 10.0 * a.radius;
            (
                Domain {
                    lo: [-l; 3],
                    hi: [l; 3],
                    periodic: [false; 3],
                    walls: vec![wall],
                    outflow: vec![],
                },
                vec![pa],
            )
        }
    };
    let cfg = SimConfig::new(domain, ContactTable::uniform(1, *law), dt, 0.1 * a.radius);
    let mut sim = Simulation::new(cfg, &parts);
    let separation = |sim: &Simulation| -> f64 {
        let p = &sim.particles;
        match b {
            Some(_) => {
                let (i, j) = (p.slot_of(1).unwrap(), p.slot_of(2).unwrap());
                p.x[j][0] - p.x[i][0] - p.radius[i] - p.radius[j]
            }
            None => p.x[0][0] - p.radius[0],
        }
    };
    let rel_speed = |sim: &Simulation| -> f64 {
        let p = &sim.particles;
        match b {
            Some(_) => p.v[p.slot_of(2).unwrap()][0] - p.v[p.slot_of(1).unwrap()][0],
            None => p.v[0][0],
        }
    };
    let (mut start, mut end, mut worst) = (None, None, 0.0f64);
    for _ in 0..200_000 {
        sim.step();
        let s = separation(&sim);
        worst = worst.max(sim.stats.max_overlap_fraction);
        if s < 0.0 && start.is_none() {
            start = Some(sim.time());
        }
        if s >= 0.0 && start.is_some() {
            end = Some(sim.time());
            break;
        }
    }
    let contact_time = match (start, end) {
        (Some(s), Some(e)) => e - s,
        _ => f64::NAN,
    };
    Collision {
        speed,
        contact_time,
        restitution: rel_speed(&sim) / speed,
        max_overlap_fraction: worst,
    }
}

/// Static overlap under a normal load `force`, from the law's elastic part.
pub fn static_overlap(law: &ContactParams, a: Body, b: Option<Body>, force: f64) -> f64 {
    let reff = match b {
        Some(b) => a.radius * b.radius / (a.radius + b.radius),
        None => a.radius,
    };
    match law.model {
        ContactModel::HertzHistory => (force / (law.kn * reff.sqrt())).powf(2.0 / 3.0),
        _ => force / law.kn,
    }
}

/// The report for one pair (or a sphere and a wall when `b` is `None`).
pub fn report_pair(
    title: &str,
    law: &ContactParams,
    a: Body,
    b: Option<Body>,
    dt: f64,
    speeds: [f64; 3],
    load: (f64, &str),
) -> (String, f64) {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{title}: {} kn {:e} kt {:e} gamma_n {:e} gamma_t {:e} mu {}",
        law.model.name(),
        law.kn,
        law.kt,
        law.gamma_n,
        law.gamma_t,
        law.mu
    );
    let mut fewest = f64::INFINITY;
    for v in speeds {
        let c = collide(law, a, b, v);
        let steps = c.contact_time / dt;
        fewest = fewest.min(steps);
        let _ = writeln!(
            s,
            "  impact {v:>9.4}: contact time {:.4e}, restitution {:.4}, max overlap {:.2e} d, {:.0} steps per contact{}",
            c.contact_time,
            c.restitution,
            c.max_overlap_fraction,
            steps,
            if steps < 20.0 { "  WARNING: fewer than 20 steps per contact" } else { "" }
        );
    }
    let d = 2.0 * b.map_or(a.radius, |b| a.radius.min(b.radius));
    let ov = static_overlap(law, a, b, load.0);
    let _ = writeln!(
        s,
        "  static overlap under {} ({:.4e}): {:.4e} = {:.2e} d",
        load.1,
        load.0,
        ov,
        ov / d
    );
    (s, fewest)
}

/// The report of `talus contact` for a scenario: every pair of materials and every wall.
pub fn scenario_report(loaded: &crate::scenario::Loaded) -> String {
    use std::fmt::Write;
    let s = &loaded.scenario;
    let r = loaded.resolve();
    let dt = r.config.dt;
    let g = r.config.gravity.iter().map(|c| c * c).sum::<f64>().sqrt();
    let d = r.d_max;
    let h = (s.domain.hi[2] - s.domain.lo[2]).abs();
    // slow flow, a fall of ten diameters, a fall through the box
    let speeds = [
        (g * d).sqrt(),
        (2.0 * g * 10.0 * d).sqrt(),
        (2.0 * g * h).sqrt(),
    ];
    let mut out = String::new();
    let _ = writeln!(out, "scenario {}: dt {dt:e}, largest diameter {d}, impact speeds {:.4} (sqrt(g d)), {:.4} (fall of 10 d), {:.4} (fall through the box)", loaded.name, speeds[0], speeds[1], speeds[2]);
    let body = |k: usize| {
        let rad = 0.5 * d;
        Body {
            radius: rad,
            mass: talus_engine::ParticleInit::lammps_mass(rad, r.densities[k]),
        }
    };
    let mut fewest = f64::INFINITY;
    let n = r.materials.len();
    for a in 0..n {
        for b in a..n {
            let law = r.config.contacts.get(a as u32, b as u32);
            let load = 100.0 * body(a).mass * g;
            let (t, f) = report_pair(
                &format!("{} - {}", r.materials[a], r.materials[b]),
                law,
                body(a),
                Some(body(b)),
                dt,
                speeds,
                (load, "100 particle weights"),
            );
            out.push_str(&t);
            fewest = fewest.min(f);
        }
    }
    for (w, wall) in r.config.domain.walls.iter().enumerate() {
        let load = 100.0 * body(0).mass * g;
        let title = format!(
            "{} - wall {w} ({} = {}, {:?})",
            r.materials[0],
            ["x", "y", "z"][wall.axis],
            wall.position,
            wall.side
        );
        let (t, f) = report_pair(
            &title,
            &wall.params,
            body(0),
            None,
            dt,
            speeds,
            (load, "100 particle weights"),
        );
        out.push_str(&t);
        fewest = fewest.min(f);
    }
    let _ = writeln!(
        out,
        "fewest steps per contact: {fewest:.0}{}",
        if fewest < 20.0 {
            " (WARNING: below 20; reduce dt)"
        } else {
            ""
        }
    );
    out
}
