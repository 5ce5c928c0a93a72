//! Physics against closed forms.
//!
//! * Hooke restitution and contact time: a head-on collision of two equal spheres under
//!   `hooke_history` is the damped oscillator `delta'' = -(kn/meff) delta - gamma_n delta'`,
//!   so `t_c = pi / w_d` with `w_d = sqrt(kn/meff - gamma_n^2/4)` and
//!   `e = exp(-gamma_n t_c / 2)` (contact ends when the overlap returns to zero, as in
//!   LAMMPS without `limit_damping`).
//! * A sphere sliding without spin on a frozen flat wall ends rolling at 5/7 of its initial
//!   speed (solid sphere, `I = 2/5 m R^2`: angular momentum about the contact point is
//!   conserved).
//! * With no damping and no friction, kinetic plus Hertz elastic energy
//!   (`U = 2/5 kn sqrt(R_eff) delta^(5/2)` per contact) is conserved to 1e-6 relative over
//!   10^5 steps.

use talus_engine::{
    ContactModel, ContactParams, ContactTable, Domain, ParticleInit, SimConfig, Simulation, Wall,
    WallSide,
};

fn sphere(id: u64, x: [f64; 3], v: [f64; 3]) -> ParticleInit {
    ParticleInit {
        id,
        kind: 0,
        radius: 0.05,
        mass: ParticleInit::lammps_mass(0.05, 2.5),
        x,
        v,
        omega: [0.0; 3],
        frozen: false,
    }
}

fn open_box(walls: Vec<Wall>) -> Domain {
    Domain {
        lo: [-1.0; 3],
        hi: [1.0; 3],
        periodic: [false; 3],
        walls,
        outflow: vec![],
    }
}

#[test]
fn hooke_restitution_and_contact_time_match_the_damped_oscillator() {
    let (kn, gamma_n) = (2.0e5, 400.0);
    let law = ContactParams::new(
        ContactModel::HookeHistory,
        kn,
        None,
        gamma_n,
        None,
        0.5,
        true,
    );
    for v0 in [5.0, 20.0, 80.0] {
        let dt = 1e-7;
        let cfg = SimConfig::new(open_box(vec![]), ContactTable::uniform(1, law), dt, 0.01);
        let gap = 1e-4;
        let a = sphere(1, [-0.05 - gap, 0.0, 0.0], [v0 / 2.0, 0.0, 0.0]);
        let b = sphere(2, [0.05 + gap, 0.0, 0.0], [-v0 / 2.0, 0.0, 0.0]);
        let mut sim = Simulation::new(cfg, &[a.clone(), b]);
        let (mut first, mut last) = (None, None);
        for _ in 0..200_000 {
            sim.step();
            let p = &sim.particles;
            let (i, j) = (p.slot_of(1).unwrap(), p.slot_of(2).unwrap());
            let touching = p.x[j][0] - p.x[i][0] < 0.1;
            if touching && first.is_none() {
                first = Some(sim.time());
            }
            if !touching && first.is_some() {
                last = Some(sim.time());
                break;
            }
        }
        let tc = last.unwrap() - first.unwrap();
        let p = &sim.particles;
        let vrel = p.v[p.slot_of(2).unwrap()][0] - p.v[p.slot_of(1).unwrap()][0];
        let e = vrel / v0;
        let meff = a.mass / 2.0;
        let wd = (kn / meff - gamma_n * gamma_n / 4.0).sqrt();
        let tc_exact = std::f64::consts::PI / wd;
        let e_exact = (-gamma_n * tc_exact / 2.0).exp();
        eprintln!("v0 {v0}: t_c {tc:.6e} (exact {tc_exact:.6e}), e {e:.6} (exact {e_exact:.6})");
        assert!(
            (tc - tc_exact).abs() < 2.0 * dt,
            "contact time {tc} vs {tc_exact}"
        );
        assert!((e - e_exact).abs() < 1e-4, "restitution {e} vs {e_exact}");
    }
}

#[test]
fn sliding_sphere_ends_rolling_at_five_sevenths() {
    let law = ContactParams::paper_cgs();
    let floor = Wall {
        axis: 2,
        position: 0.0,
        side: WallSide::Above,
        params: law,
    };
    let mut cfg = SimConfig::new(
        open_box(vec![floor]),
        ContactTable::uniform(1, law),
        1e-5,
        0.01,
    );
    cfg.domain.lo = [-100.0, -1.0, -1.0];
    cfg.domain.hi = [100.0, 1.0, 1.0];
    cfg.gravity = [0.0, 0.0, -981.0];
    // resting on the floor at its static overlap: start slightly overlapped, let it settle
    let v0 = 20.0;
    let mut s = sphere(1, [0.0, 0.0, 0.0499], [0.0; 3]);
    let mut sim = Simulation::new(cfg.clone(), std::slice::from_ref(&s));
    sim.run(20_000);
    s.x = sim.particles.x[0];
    s.v = [v0, 0.0, 0.0];
    s.omega = [0.0; 3];
    let mut sim = Simulation::new(cfg, &[s]);
    sim.run(30_000);
    let v = sim.particles.v[0][0];
    let rolling = sim.particles.omega[0][1] * 0.05;
    eprintln!("final speed {v:.6} = {:.6} v0; R w = {rolling:.6}", v / v0);
    assert!(
        (v / v0 - 5.0 / 7.0).abs() < 5e-4,
        "final speed {v} is not 5/7 of {v0}"
    );
    assert!(
        (rolling - v).abs() / v < 2e-3,
        "not rolling: R w = {rolling}, v = {v}"
    );
}

#[test]
fn energy_is_conserved_without_damping_or_friction() {
    let kn = 2.57e6;
    let law = ContactParams::new(ContactModel::HertzHistory, kn, None, 0.0, None, 0.0, true);
    let l = 1.0;
    let domain = Domain {
        lo: [0.0; 3],
        hi: [l; 3],
        periodic: [true; 3],
        walls: vec![],
        outflow: vec![],
    };
    let mut cfg = SimConfig::new(domain, ContactTable::uniform(1, law), 5e-7, 0.01);
    cfg.sort_every = 7;
    // a gas of 216 spheres on a jittered lattice with pseudo-random velocities
    let mut parts = Vec::new();
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    };
    for i in 0..6 {
        for j in 0..6 {
            for k in 0..6 {
                let x = [
                    (i as f64 + 0.5) / 6.0,
                    (j as f64 + 0.5) / 6.0,
                    (k as f64 + 0.5) / 6.0,
                ];
                let v = [100.0 * rnd(), 100.0 * rnd(), 100.0 * rnd()];
                parts.push(sphere((i * 36 + j * 6 + k + 1) as u64, x, v));
            }
        }
    }
    let mut sim = Simulation::new(cfg, &parts);
    let energy = |sim: &Simulation| {
        let (kt, kr) = sim.kinetic_energy();
        let p = &sim.particles;
        let mut u = 0.0;
        for q in 0..sim.neighbor.n_pairs() {
            let (i, j) = (
                sim.neighbor.owner[q] as usize,
                sim.neighbor.partner_image[q] as usize,
            );
            let d = talus_engine::neighbor::separation(p, i, j);
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let delta = p.radius[i] + p.radius[j] - r;
            if delta > 0.0 {
                let reff = p.radius[i] * p.radius[j] / (p.radius[i] + p.radius[j]);
                u += 0.4 * kn * reff.sqrt() * delta.powf(2.5);
            }
        }
        kt + kr + u
    };
    sim.setup();
    let e0 = energy(&sim);
    let mut worst: f64 = 0.0;
    let mut contacts = 0;
    for n in 1..=100_000 {
        sim.step();
        contacts += sim.stats.contacts;
        if n % 100 == 0 {
            worst = worst.max(((energy(&sim) - e0) / e0).abs());
        }
    }
    eprintln!("energy drift over 1e5 steps: {worst:.2e} (contact-steps {contacts})");
    assert!(contacts > 10_000, "the gas must collide");
    assert!(worst < 1e-6, "energy drifted by {worst}");
}
