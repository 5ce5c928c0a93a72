//! Validation against LAMMPS (29 Sep 2021, `gran/hertz/history`, `fix wall/gran`,
//! `fix freeze`, `fix nve/sphere`): fixtures (a), (b) and (d) of
//! `tests/data/lammps/` (see their READMEs). Every dumped quantity at every dumped step must
//! agree within 1e-10 relative, or 1e-12 absolute where the value is near zero.

mod common;
use common::*;
use talus_formats::lammps::LammpsData;

const REL: f64 = 1e-10;
const ABS: f64 = 1e-12;

fn check(
    dir: &str,
    data: &str,
    frozen: &[u32],
    periodic: [bool; 3],
    wall: bool,
    gravity: bool,
    steps: u64,
) {
    let data = LammpsData::read(&fixture(dir).join(data)).unwrap();
    let walls = if wall { vec![floor()] } else { vec![] };
    let mut sim = simulation(&data, frozen, periodic, walls, gravity);
    let frames = frames(dir, &["dump.every10.txt", "dump.contact_every1.txt"]);
    sim.setup();
    let mut worst = Deviation::default();
    let mut compared = 0;
    for step in 0..=steps {
        if step > 0 {
            sim.step();
        }
        if let Some(fr) = frames.get(&step) {
            let d = compare(&sim, fr, ABS / REL);
            for q in 0..5 {
                worst.rel[q] = worst.rel[q].max(d.rel[q]);
                worst.abs[q] = worst.abs[q].max(d.abs[q]);
                assert!(
                    d.rel[q] <= REL,
                    "{dir}: step {step}, quantity {} deviates by {:e} (relative), {:e} (absolute)",
                    ["x", "v", "omega", "f", "tq"][q],
                    d.rel[q],
                    d.abs[q]
                );
            }
            compared += 1;
        }
    }
    assert_eq!(compared, frames.len(), "every dumped step compared");
    eprintln!(
        "{dir}: {compared} frames, worst relative deviation x v omega f tq = {:?}",
        worst.rel
    );
}

#[test]
fn a_two_sphere_oblique_collision_matches_lammps() {
    check(
        "a_two_sphere_oblique",
        "data.two_spheres",
        &[],
        [false; 3],
        false,
        false,
        3000,
    );
}

#[test]
fn b_sphere_on_frozen_sphere_matches_lammps() {
    check(
        "b_bounce_frozen_sphere",
        "data.bounce",
        &[1],
        [false; 3],
        false,
        true,
        6000,
    );
}

#[test]
fn d_wall_bounce_matches_lammps() {
    check(
        "d_wall_bounce",
        "data.wall",
        &[],
        [true, true, false],
        true,
        true,
        4000,
    );
}
