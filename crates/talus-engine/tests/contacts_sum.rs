//! The contacts a simulation reports (`Simulation::contacts`, what samples and the stress
//! analysis are made of) add up, with gravity, to every particle's force, wall contacts
//! included (their force is the one the step used, not one recomputed from later
//! velocities).

mod common;
use common::*;
use talus_formats::lammps::LammpsData;

#[test]
#[allow(clippy::needless_range_loop)] // three components of several arrays
fn reported_contacts_add_up_to_the_forces() {
    let data = LammpsData::read(&fixture("c_settle_rough_base").join("data.settle")).unwrap();
    let mut sim = simulation(&data, &[1], [true, true, false], vec![floor()], true);
    sim.run(1500);
    let p = &sim.particles;
    let mut net = vec![[0.0f64; 3]; p.n_local];
    let mut scale = vec![0.0f64; p.n_local];
    let mut walls = 0;
    for c in sim.contacts() {
        let a = p.slot_of(c.a).unwrap();
        walls += c.b.is_none() as usize;
        for k in 0..3 {
            net[a][k] += c.force[k];
        }
        scale[a] += c.force.iter().map(|v| v.abs()).sum::<f64>();
        if let Some(b) = c.b {
            let b = p.slot_of(b).unwrap();
            for k in 0..3 {
                net[b][k] -= c.force[k];
            }
            scale[b] += c.force.iter().map(|v| v.abs()).sum::<f64>();
        }
    }
    let g = sim.config.gravity;
    let mut checked = 0;
    for i in 0..p.n_local {
        if p.frozen[i] {
            continue;
        }
        for k in 0..3 {
            let want = p.force[i][k];
            let got = net[i][k] + p.mass[i] * g[k];
            assert!(
                (got - want).abs() <= 1e-9 * (scale[i] + p.mass[i] * 981.0),
                "particle {}: force {k} {want} but contacts and gravity give {got}",
                p.id[i]
            );
        }
        checked += 1;
    }
    assert!(
        checked > 700 && walls > 0,
        "{checked} particles, {walls} wall contacts"
    );
}
