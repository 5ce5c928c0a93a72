//! What a run writes besides checkpoints: thermo rows, LAMMPS dumps, VTU frames, samples.

use crate::lammps_io::dump_atoms;
use std::path::Path;
use talus_engine::{Simulation, Timers};
use talus_formats::io::write_atomic;
use talus_formats::lammps::write_dump_frame;
use talus_formats::samples::{sample_file_name, Sample};
use talus_formats::vtu::{vtu_text, VtuFrame};

/// Header of `thermo.csv` (rates in the scenario's mass unit per time unit).
pub fn thermo_header(rate_unit: &str) -> String {
    format!(
        "step,time,stage,particles,mobile,mass_mobile,inflow_rate_{u},outflow_rate_{u},inserted_mass,outflow_mass,ke_translational,ke_rotational,max_overlap_d,contacts,neighbor_builds,steps_per_s,share_neighbor,share_pair,share_walls,share_integrate,share_other",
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

/// One thermo row. `wall` is the wall-clock seconds since the previous row, `timers` the
/// phase times over the same interval.
pub fn thermo_row(
    sim: &Simulation,
    stage: &str,
    prev: &ThermoMark,
    wall: f64,
    timers: &Timers,
) -> String {
    let p = &sim.particles;
    let order = sim.slots_by_id();
    let (mut mobile, mut mass) = (0usize, 0.0f64);
    for &s in &order {
        let s = s as usize;
        if !p.frozen[s] {
            mobile += 1;
            mass += p.mass[s];
        }
    }
    let (kt, kr) = sim.kinetic_energy();
    let c = sim.counters;
    let dt_sim = (sim.step - prev.step) as f64 * sim.config.dt;
    let rate = |now: f64, then: f64| {
        if dt_sim > 0.0 {
            (now - then) / dt_sim
        } else {
            0.0
        }
    };
    let total = timers.total().max(1e-300);
    let sps = if wall > 0.0 {
        (sim.step - prev.step) as f64 / wall
    } else {
        0.0
    };
    format!(
        "{},{:?},{},{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{},{},{:.1},{:.3},{:.3},{:.3},{:.3},{:.3}",
        sim.step,
        sim.time(),
        stage,
        p.len(),
        mobile,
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

/// Writes one LAMMPS dump frame to `path` (atomically).
pub fn write_dump(sim: &Simulation, path: &Path) -> anyhow::Result<()> {
    let mut s = String::new();
    let d = &sim.config.domain;
    write_dump_frame(
        &mut s,
        sim.step,
        d.lo,
        d.hi,
        boundary_codes(sim),
        &dump_atoms(sim),
    );
    write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// Writes one VTU frame to `path` (atomically).
pub fn write_vtu(sim: &Simulation, path: &Path) -> anyhow::Result<()> {
    let atoms = dump_atoms(sim);
    let x: Vec<[f64; 3]> = atoms.iter().map(|a| a.x).collect();
    let v: Vec<[f64; 3]> = atoms.iter().map(|a| a.v).collect();
    let w: Vec<[f64; 3]> = atoms.iter().map(|a| a.omega).collect();
    let f: Vec<[f64; 3]> = atoms.iter().map(|a| a.f).collect();
    let id: Vec<u64> = atoms.iter().map(|a| a.id).collect();
    let kind: Vec<u32> = atoms.iter().map(|a| a.kind).collect();
    let radius: Vec<f64> = atoms.iter().map(|a| a.radius).collect();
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

/// The analysis sample of the current state.
pub fn sample(sim: &Simulation) -> Sample {
    let p = &sim.particles;
    let d = &sim.config.domain;
    let mut s = Sample {
        step: sim.step,
        time: sim.time(),
        lo: d.lo,
        hi: d.hi,
        periodic: d.periodic,
        ..Default::default()
    };
    for slot in sim.slots_by_id() {
        let i = slot as usize;
        s.id.push(p.id[i] as u32);
        s.radius.push(p.radius[i] as f32);
        s.mass.push(p.mass[i] as f32);
        s.frozen.push(p.frozen[i]);
        s.x.push(p.x[i].map(|c| c as f32));
        s.v.push(p.v[i].map(|c| c as f32));
    }
    for c in sim.contacts() {
        s.contact_a.push(c.a as u32);
        s.contact_b.push(c.b.map_or(u32::MAX, |b| b as u32));
        s.contact_force.push(c.force.map(|v| v as f32));
        s.contact_branch.push(c.branch.map(|v| v as f32));
    }
    s
}

/// Writes the analysis sample of the current state into `dir`.
pub fn write_sample(sim: &Simulation, dir: &Path) -> anyhow::Result<()> {
    write_atomic(
        &dir.join(sample_file_name(sim.step)),
        &sample(sim).to_bytes(),
    )?;
    Ok(())
}
