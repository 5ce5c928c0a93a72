//! The neighbour lists hold every contact under both rebuild rules: a stream of fast
//! spheres shot into a bed thrown up against it, across periodic sides, is checked against a
//! brute-force search of all pairs at every step. The relative rule must also rebuild less
//! often than LAMMPS' rule there (the stream moves together).

use talus_engine::{
    ContactParams, ContactTable, Domain, NeighborCheck, ParticleInit, SimConfig, Simulation, Wall,
    WallSide,
};

const R: f64 = 0.05;

/// A bed of 300 spheres on a floor in a 1 x 1 cm periodic column thrown up at 100 cm/s
/// and 100 spheres above it falling at 150 cm/s, tilted so that they cross the periodic
/// sides: pairs close at 250 cm/s, where a rule that only bounded each displacement by the
/// skin would miss contacts.
fn stream(check: NeighborCheck) -> Simulation {
    let domain = Domain {
        lo: [0.0, 0.0, 0.0],
        hi: [1.0, 1.0, 3.0],
        periodic: [true, true, false],
        walls: vec![Wall {
            axis: 2,
            position: 0.0,
            side: WallSide::Above,
            params: ContactParams::paper_cgs(),
        }],
        outflow: vec![],
    };
    let table = ContactTable::uniform(1, ContactParams::paper_cgs());
    let mut cfg = SimConfig::new(domain, table, 1e-5, 0.01);
    cfg.gravity = [0.0, 0.0, -981.0];
    cfg.neighbor_check = check;
    let mut parts = Vec::new();
    let mut rng = 12345u64;
    let mut next = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mass = ParticleInit::lammps_mass(R, 2.5);
    for k in 0..400u64 {
        // a loose lattice of pitch 0.105 cm (10 x 10 per layer) with a little jitter
        let (i, j, l) = (k % 10, (k / 10) % 10, k / 100);
        let falling = l == 3;
        let z = if falling {
            1.2
        } else {
            0.06 + 0.105 * l as f64
        };
        parts.push(ParticleInit {
            id: k + 1,
            kind: 0,
            radius: R,
            mass,
            x: [
                0.05 + 0.1 * i as f64 + 0.002 * next(),
                0.05 + 0.1 * j as f64 + 0.002 * next(),
                z + 0.002 * next(),
            ],
            v: if falling {
                [40.0, 25.0, -150.0 + next()]
            } else {
                [next() - 0.5, next() - 0.5, 100.0]
            },
            omega: [0.0; 3],
            frozen: false,
        });
    }
    Simulation::new(cfg, &parts)
}

/// The squared distance of locals `a` and `b` (minimum image on the periodic axes).
#[allow(clippy::needless_range_loop)] // one axis of several arrays
fn distance_sq(sim: &Simulation, a: usize, b: usize) -> f64 {
    let (p, dom) = (&sim.particles, &sim.config.domain);
    let len = dom.length();
    let mut d2 = 0.0;
    for k in 0..3 {
        let mut d = p.x[a][k] - p.x[b][k];
        if dom.periodic[k] {
            d -= len[k] * (d / len[k]).round();
        }
        d2 += d * d;
    }
    d2
}

/// Pairs in contact by brute force (minimum image on the periodic axes), by id.
fn touching(sim: &Simulation) -> Vec<(u64, u64)> {
    let p = &sim.particles;
    let mut out = Vec::new();
    for a in 0..p.n_local {
        for b in a + 1..p.n_local {
            let d2 = distance_sq(sim, a, b);
            let cut = p.radius[a] + p.radius[b];
            if d2 < cut * cut {
                let (i, j) = (p.id[a].min(p.id[b]), p.id[a].max(p.id[b]));
                out.push((i, j));
            }
        }
    }
    out
}

/// Whether the half list has pair `(i, j)` (`i < j`, owned by `i`).
fn listed(sim: &Simulation, i: u64, j: u64) -> bool {
    let nl = &sim.neighbor;
    let s = sim.particles.slot_of(i).expect("local");
    (nl.pair_start[s] as usize..nl.pair_start[s + 1] as usize).any(|q| nl.partner_id[q] == j)
}

fn run(check: NeighborCheck) -> (u64, usize) {
    let mut sim = stream(check);
    sim.setup();
    let mut contacts = 0;
    for step in 1..=700 {
        sim.step();
        let t = touching(&sim);
        for &(i, j) in &t {
            assert!(
                listed(&sim, i, j),
                "{check:?} step {step}: contact {i}-{j} not listed"
            );
        }
        contacts += t.len();
    }
    assert!(sim.blow_up().is_none());
    (sim.neighbor.builds, contacts)
}

#[test]
fn every_contact_is_listed_under_both_rules() {
    let (lammps_builds, lammps_contacts) = run(NeighborCheck::Lammps);
    let (relative_builds, relative_contacts) = run(NeighborCheck::Relative);
    eprintln!(
        "builds: LAMMPS rule {lammps_builds}, relative rule {relative_builds}; contacts summed \
         over the steps: {lammps_contacts}, {relative_contacts}"
    );
    // the stream hits the bed: there were contacts to miss
    assert!(lammps_contacts > 100_000);
    assert!(relative_builds < lammps_builds);
}

/// The fast grains' list skins belong to the state: a run saved while the stream flies
/// (particles listed with the fast skin) and restored continues bit for bit; restored
/// without them, it does not.
#[test]
fn a_restore_rebuilds_the_fast_grains_lists_as_saved() {
    let mut sim = stream(NeighborCheck::Relative);
    sim.run(150);
    let saved = sim.state();
    assert!(saved.fast.iter().any(|&f| f), "fast particles at the save");
    let mut again = Simulation::from_state(sim.config.clone(), &saved);
    for _ in 0..300 {
        sim.step();
        again.step();
    }
    assert_eq!(sim.checksum(), again.checksum());
    assert_eq!(sim.neighbor.builds, again.neighbor.builds);
    // without the saved skins the restored lists differ, and so does the schedule
    let mut plain = saved.clone();
    plain.fast.clear();
    let mut other = Simulation::from_state(sim.config.clone(), &plain);
    other.run(300);
    assert_ne!(
        sim.checksum(),
        other.checksum(),
        "the saved skins were not needed"
    );
}

/// Full rows by brute force: every pair within `R_i + R_j + skin` (minimum image), by id.
fn full_rows(sim: &Simulation) -> std::collections::BTreeMap<u64, Vec<u64>> {
    let p = &sim.particles;
    let skin = sim.config.skin;
    let mut rows = std::collections::BTreeMap::new();
    for a in 0..p.n_local {
        let mut row = Vec::new();
        for b in 0..p.n_local {
            let d2 = distance_sq(sim, a, b);
            let cut = p.radius[a] + p.radius[b] + skin;
            if a != b && d2 < cut * cut {
                row.push(p.id[b]);
            }
        }
        row.sort_unstable();
        rows.insert(p.id[a], row);
    }
    rows
}

/// A packing three times denser than spheres allow (a lattice of pitch 0.06 cm for
/// radius 0.05 cm, across periodic sides): 26 partners a sphere, far more than the first
/// build's guess of its rows, so chunks overflow their windows of the row buffer and are
/// done again. Every full row (the lower partners' ids, then the owned pairs) must be the
/// brute-force one, in id order.
#[test]
fn rows_that_overflow_their_window_are_complete() {
    let domain = Domain {
        lo: [0.0, 0.0, 0.0],
        hi: [0.6, 0.6, 0.6],
        periodic: [true, true, false],
        walls: vec![],
        outflow: vec![],
    };
    let table = ContactTable::uniform(1, ContactParams::paper_cgs());
    let cfg = SimConfig::new(domain, table, 1e-5, 0.01);
    let mass = ParticleInit::lammps_mass(R, 2.5);
    let mut parts = Vec::new();
    // ids in a shuffled order, so that id order and space differ
    for k in 0..1000u64 {
        let (i, j, l) = (k % 10, (k / 10) % 10, k / 100);
        parts.push(ParticleInit {
            id: (k * 7919) % 1000 + 1,
            kind: 0,
            radius: R,
            mass,
            x: [
                0.03 + 0.06 * i as f64,
                0.03 + 0.06 * j as f64,
                0.03 + 0.06 * l as f64,
            ],
            v: [0.0; 3],
            omega: [0.0; 3],
            frozen: false,
        });
    }
    let mut sim = Simulation::new(cfg, &parts);
    sim.setup();
    assert!(
        sim.neighbor.window_overflows > 0,
        "no chunk overflowed its window"
    );
    let nl = &sim.neighbor;
    let p = &sim.particles;
    for (id, want) in full_rows(&sim) {
        let s = p.slot_of(id).expect("local");
        let lower = (nl.full_start[s] - nl.pair_start[s]) as usize
            ..(nl.full_start[s + 1] - nl.pair_start[s + 1]) as usize;
        let mut got: Vec<u64> = nl.lower_id[lower].to_vec();
        got.extend(
            (nl.pair_start[s] as usize..nl.pair_start[s + 1] as usize).map(|q| nl.partner_id[q]),
        );
        assert_eq!(got, want, "row of {id}");
    }
}

/// Two spheres on either side of a periodic face, 0.130 cm apart across it at the build
/// (beyond the interaction range `2 R + skin` = 0.11 cm, and beyond the moving one's list
/// range with its fast skin, `2 R + (3 + 1) skin / 2` = 0.12 cm, so not listed), one at
/// rest 0.129 cm from its face (farther than the interaction range), the other 0.001 cm
/// from its face moving towards it at 100 cm/s: they touch after it moved 3 skins (0.03
/// cm), before its cap of 6 (two of its own skins). Only the moving one is searched, and
/// only a ghost reaching beyond the interaction range (the resting one's periodic image)
/// shows it the contact; the contact must be listed from its first step.
#[test]
fn a_contact_across_a_periodic_face_beyond_the_interaction_range_is_listed() {
    let domain = Domain {
        lo: [0.0, 0.0, 0.0],
        hi: [1.0, 1.0, 1.0],
        periodic: [true, true, true],
        walls: vec![],
        outflow: vec![],
    };
    let table = ContactTable::uniform(1, ContactParams::paper_cgs());
    let cfg = SimConfig::new(domain, table, 1e-5, 0.01);
    let mass = ParticleInit::lammps_mass(R, 2.5);
    let sphere = |id: u64, x: f64, v: f64| ParticleInit {
        id,
        kind: 0,
        radius: R,
        mass,
        x: [x, 0.5, 0.5],
        v: [v, 0.0, 0.0],
        omega: [0.0; 3],
        frozen: false,
    };
    let parts = [sphere(1, 0.999, 100.0), sphere(2, 0.129, 0.0)];
    for check in [NeighborCheck::Relative, NeighborCheck::Lammps] {
        let mut c = cfg.clone();
        c.neighbor_check = check;
        let mut sim = Simulation::new(c, &parts);
        sim.setup();
        assert!(!listed(&sim, 1, 2));
        let mut touched = 0;
        for step in 1..=40 {
            sim.step();
            if !touching(&sim).is_empty() {
                touched += 1;
                assert!(listed(&sim, 1, 2), "{check:?} step {step}: not listed");
            }
        }
        assert!(touched > 0, "{check:?}: they never touched");
    }
}
