//! What a run writes besides checkpoints: thermo rows, LAMMPS dumps, VTU frames, samples.
//! Everything is written from a [`GlobalView`] (the whole simulation in id order, gathered
//! from every process), so the files do not depend on the number of processes.

use std::path::Path;
use talus_engine::{GlobalView, Simulation, Timers};
use talus_formats::io::write_atomic;
use talus_formats::lammps::{write_dump_frame, DataAtom, DumpAtom, LammpsData};
use talus_formats::samples::{sample_file_name, Sample};
use talus_formats::vtu::{vtu_text, VtuFrame};

/// Header of `thermo.csv` (rates in the scenario's mass unit per time unit).
pub fn thermo_header(rate_unit: &str) -> String {
    format!(
        "step,time,stage,particles,mobile,mass_mobile,inflow_rate_{u},outflow_rate_{u},inserted_mass,outflow_mass,ke_translational,ke_rotational,max_overlap_d,contacts,neighbor_builds,steps_per_s,share_neighbor,share_pair,share_walls,share_integrate,share_other,share_comm",
        u = rate_unit
    )
}

/// Mark of the previous thermo row (for rates over the interval).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThermoMark {
    /// Step of the previous row.
    pub step: u64,
    /// Inserted mass then.
    pub inserted_mass: f64,
    /// Outflow mass then.
    pub outflow_mass: f64,
}

/// Mobile particles and their mass, summed in id order.
pub fn mobile(view: &GlobalView) -> (usize, f64) {
    let (mut n, mut m) = (0usize, 0.0f64);
    for r in &view.particles {
        if !r.p.frozen {
            n += 1;
            m += r.p.mass;
        }
    }
    (n, m)
}

/// One thermo row. `wall` is the wall-clock seconds since the previous row, `timers` the
/// phase times over the same interval (of this process).
pub fn thermo_row(
    view: &GlobalView,
    sim: &Simulation,
    stage: &str,
    prev: &ThermoMark,
    wall: f64,
    timers: &Timers,
) -> String {
    let (n_mobile, mass) = mobile(view);
    let (kt, kr) = view.kinetic_energy();
    let c = sim.counters;
    let dt_sim = (view.step - prev.step) as f64 * sim.config.dt;
    let rate = |now: f64, then: f64| {
        if dt_sim > 0.0 {
            (now - then) / dt_sim
        } else {
            0.0
        }
    };
    let total = timers.total().max(1e-300);
    let sps = if wall > 0.0 {
        (view.step - prev.step) as f64 / wall
    } else {
        0.0
    };
    format!(
        "{},{:?},{},{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{},{},{:.1},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
        view.step,
        view.time,
        stage,
        view.particles.len(),
        n_mobile,
        mass,
        rate(c.inserted_mass, prev.inserted_mass),
        rate(c.outflow_mass, prev.outflow_mass),
        c.inserted_mass,
        c.outflow_mass,
        kt,
        kr,
        sim.stats.max_overlap_fraction,
        sim.stats.contacts,
        sim.neighbor.builds,
        sps,
        timers.neighbor / total,
        timers.pair / total,
        timers.walls / total,
        timers.integrate / total,
        timers.other / total,
        timers.comm / total,
    )
}

/// LAMMPS boundary codes of the box.
pub fn boundary_codes(sim: &Simulation) -> [&'static str; 3] {
    std::array::from_fn(|a| {
        if sim.config.domain.periodic[a] {
            "pp"
        } else {
            "ff"
        }
    })
}

/// The particles of a view as dump rows.
pub fn dump_atoms(view: &GlobalView) -> Vec<DumpAtom> {
    view.particles
        .iter()
        .map(|r| DumpAtom {
            id: r.p.id,
            kind: r.p.kind + 1,
            radius: r.p.radius,
            x: r.p.x,
            v: r.p.v,
            omega: r.p.omega,
            f: r.force,
            tq: r.torque,
        })
        .collect()
}

/// The particles of a view as a LAMMPS data file (diameter and density per atom).
pub fn data_file(view: &GlobalView, sim: &Simulation, title: &str) -> LammpsData {
    let d = &sim.config.domain;
    LammpsData {
        title: title.to_string(),
        n_types: sim.config.contacts.n_types,
        lo: d.lo,
        hi: d.hi,
        atoms: view
            .particles
            .iter()
            .map(|r| {
                let rad = r.p.radius;
                DataAtom {
                    id: r.p.id,
                    kind: r.p.kind + 1,
                    diameter: 2.0 * rad,
                    density: r.p.mass / (4.0 * std::f64::consts::PI / 3.0 * rad * rad * rad),
                    x: r.p.x,
                    image: [0; 3],
                    v: r.p.v,
                    omega: r.p.omega,
                }
            })
            .collect(),
    }
}

/// Writes one LAMMPS dump frame to `path` (atomically).
pub fn write_dump(view: &GlobalView, sim: &Simulation, path: &Path) -> anyhow::Result<()> {
    let mut s = String::new();
    let d = &sim.config.domain;
    write_dump_frame(
        &mut s,
        view.step,
        d.lo,
        d.hi,
        boundary_codes(sim),
        &dump_atoms(view),
    );
    write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// Writes one VTU frame to `path` (atomically).
pub fn write_vtu(view: &GlobalView, path: &Path) -> anyhow::Result<()> {
    let ps = &view.particles;
    let x: Vec<[f64; 3]> = ps.iter().map(|r| r.p.x).collect();
    let v: Vec<[f64; 3]> = ps.iter().map(|r| r.p.v).collect();
    let w: Vec<[f64; 3]> = ps.iter().map(|r| r.p.omega).collect();
    let f: Vec<[f64; 3]> = ps.iter().map(|r| r.force).collect();
    let id: Vec<u64> = ps.iter().map(|r| r.p.id).collect();
    let kind: Vec<u32> = ps.iter().map(|r| r.p.kind + 1).collect();
    let radius: Vec<f64> = ps.iter().map(|r| r.p.radius).collect();
    let frame = VtuFrame {
        x: &x,
        id: &id,
        kind: &kind,
        radius: &radius,
        v: &v,
        omega: &w,
        f: &f,
    };
    write_atomic(path, vtu_text(&frame).as_bytes())?;
    Ok(())
}

/// The analysis sample of a view (made with its contacts).
pub fn sample(view: &GlobalView, sim: &Simulation) -> Sample {
    let d = &sim.config.domain;
    let mut s = Sample {
        step: view.step,
        time: view.time,
        lo: d.lo,
        hi: d.hi,
        periodic: d.periodic,
        ..Default::default()
    };
    for r in &view.particles {
        s.id.push(r.p.id as u32);
        s.radius.push(r.p.radius as f32);
        s.mass.push(r.p.mass as f32);
        s.frozen.push(r.p.frozen);
        s.x.push(r.p.x.map(|c| c as f32));
        s.v.push(r.p.v.map(|c| c as f32));
    }
    for c in &view.contacts {
        s.contact_a.push(c.a as u32);
        s.contact_b.push(c.b.map_or(u32::MAX, |b| b as u32));
        s.contact_force.push(c.force.map(|v| v as f32));
        s.contact_branch.push(c.branch.map(|v| v as f32));
    }
    s
}

/// Writes the analysis sample of a view into `dir`.
pub fn write_sample(view: &GlobalView, sim: &Simulation, dir: &Path) -> anyhow::Result<()> {
    write_atomic(
        &dir.join(sample_file_name(view.step)),
        &sample(view, sim).to_bytes(),
    )?;
    Ok(())
}
