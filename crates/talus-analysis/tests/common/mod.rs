//! Synthetic run directories for the tests: lattices of spheres with prescribed
//! velocities and contact forces, written as Talus samples.
#![allow(dead_code, clippy::needless_range_loop)]

use std::path::Path;
use talus_formats::samples::{sample_file_name, Sample};

/// Sphere diameter of the synthetic lattices (cm).
pub const D: f64 = 0.1;
/// Particle density (g/cm^3).
pub const RHO: f64 = 2.5;
/// Gravity (cm/s^2).
pub const G: f64 = 981.0;

pub fn mass() -> f64 {
    RHO * std::f64::consts::PI * D * D * D / 6.0
}

/// A sample with no particles in a box.
pub fn empty_sample(lo: [f64; 3], hi: [f64; 3], step: u64) -> Sample {
    Sample {
        step,
        time: step as f64 * 1e-5,
        lo,
        hi,
        periodic: [false, true, false],
        ..Default::default()
    }
}

/// Adds a particle; returns its id.
pub fn add_particle(s: &mut Sample, x: [f64; 3], v: [f64; 3], frozen: bool) -> u32 {
    let id = s.id.len() as u32 + 1;
    s.id.push(id);
    s.radius.push((D / 2.0) as f32);
    s.mass.push(mass() as f32);
    s.frozen.push(frozen);
    s.x.push(x.map(|c| c as f32));
    s.v.push(v.map(|c| c as f32));
    id
}

/// Adds a contact: force on a, branch x_a - x_b (or from the wall point to a, b = None).
pub fn add_contact(s: &mut Sample, a: u32, b: Option<u32>, f: [f64; 3], branch: [f64; 3]) {
    s.contact_a.push(a);
    s.contact_b.push(b.unwrap_or(u32::MAX));
    s.contact_force.push(f.map(|c| c as f32));
    s.contact_branch.push(branch.map(|c| c as f32));
}

/// Writes a run directory holding `samples` (cgs, gravity 981 along -z), with a thermo.csv
/// whose cumulative masses grow at `inflow` and `outflow` g/s.
pub fn write_run(dir: &Path, samples: &[Sample], inflow: f64, outflow: f64) {
    std::fs::create_dir_all(dir.join("samples")).unwrap();
    for s in samples {
        std::fs::write(
            dir.join("samples").join(sample_file_name(s.step)),
            s.to_bytes(),
        )
        .unwrap();
    }
    std::fs::write(
        dir.join("run_info.json"),
        r#"{"name": "synthetic", "units": "cgs", "dt": 1e-5, "d_max": 0.1}"#,
    )
    .unwrap();
    std::fs::write(
        dir.join("resolved.json"),
        r#"{"gravity": [0.0, 0.0, -981.0]}"#,
    )
    .unwrap();
    let mut t = String::from("step,time,stage,inserted_mass,outflow_mass\n");
    let t_end = samples.last().map_or(1.0, |s| s.time) + 0.01;
    for k in 0..=20 {
        let time = t_end * k as f64 / 20.0;
        t += &format!("{},{time},sample,{},{}\n", k, inflow * time, outflow * time);
    }
    std::fs::write(dir.join("thermo.csv"), t).unwrap();
}

/// A flat simple-cubic bed of touching spheres: `nx` x `ny` columns, `nz` layers, the lowest
/// resting on the floor z = 0 (centre at D/2). Returns the sample and the ids by
/// [layer from the top][ix][iy]. Box: nx D x ny D x `height`.
pub fn flat_bed(
    nx: usize,
    ny: usize,
    nz: usize,
    height: f64,
    v: impl Fn(usize, usize, usize) -> [f64; 3],
) -> (Sample, Vec<Vec<Vec<u32>>>) {
    let mut s = empty_sample([0.0; 3], [nx as f64 * D, ny as f64 * D, height], 1000);
    let mut ids = vec![vec![vec![0u32; ny]; nx]; nz];
    for (j, layer) in ids.iter_mut().enumerate() {
        // j = 0 is the top layer
        let z = (nz - 1 - j) as f64 * D + D / 2.0;
        for (ix, row) in layer.iter_mut().enumerate() {
            for (iy, id) in row.iter_mut().enumerate() {
                *id = add_particle(
                    &mut s,
                    [(ix as f64 + 0.5) * D, (iy as f64 + 0.5) * D, z],
                    v(j, ix, iy),
                    false,
                );
            }
        }
    }
    (s, ids)
}

/// Hydrostatic contact forces of a flat bed: each vertical contact carries the weight of the
/// spheres above it, the floor carries each whole column (wall contacts).
pub fn hydrostatic_contacts(s: &mut Sample, ids: &[Vec<Vec<u32>>]) {
    let w = mass() * G;
    let nz = ids.len();
    for j in 0..nz {
        for ix in 0..ids[j].len() {
            for iy in 0..ids[j][ix].len() {
                let a = ids[j][ix][iy];
                if j + 1 < nz {
                    // force on the upper sphere a from the one below: the weight of j + 1 spheres
                    add_contact(
                        s,
                        a,
                        Some(ids[j + 1][ix][iy]),
                        [0.0, 0.0, (j + 1) as f64 * w],
                        [0.0, 0.0, D],
                    );
                } else {
                    add_contact(s, a, None, [0.0, 0.0, nz as f64 * w], [0.0, 0.0, D / 2.0]);
                }
            }
        }
    }
}

/// Reads a run's profiles.csv into (header, rows).
pub fn read_profiles(dir: &Path) -> Vec<std::collections::HashMap<String, f64>> {
    let text = std::fs::read_to_string(dir.join("profiles.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(|v| v.parse::<f64>().unwrap()))
                .collect()
        })
        .collect()
}
