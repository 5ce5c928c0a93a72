//! `talus run`: a scenario from its first step to its last stage, with thermo, dumps,
//! VTU frames, analysis samples and atomic checkpoints in one run directory, and resume
//! from the last checkpoint that ends bit-identical to an uninterrupted run.
//!
//! # Run directory
//! ```text
//! scenario.toml        the scenario as given (a resume checks it has not changed)
//! resolved.json        the engine configuration it resolved to
//! log.txt              what happened, appended across resumes
//! thermo.csv           one row every output.thermo_every steps
//! dumps/, vtu/         LAMMPS dump frames; VTU frames and particles.pvd (ParaView)
//! samples/             analysis samples (sampling stages only)
//! checkpoints/         ckpt.<step>.bin, the last few
//! run_info.json        progress and totals, updated at every checkpoint
//! final.data           LAMMPS data file of the final state
//! ```
//!
//! # One iteration of the loop
//! end the stage if its limits are reached (and apply its end actions) -> inserters queue
//! particles -> one engine step -> blow-up check -> outputs due at this step ->
//! checkpoint if due -> stop (`--stop-after-steps`) or interrupt (Ctrl-C) if asked.

use crate::insert::{self, InserterState};
use crate::output::{
    data_file, thermo_header, thermo_row, write_dump, write_sample, write_vtu, ThermoMark,
};
use crate::placement::Placement;
use crate::scenario::{Loaded, StageSpec};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use talus_engine::{BlowUp, CommRef, EngineState, Simulation, Timers};
use talus_formats::io::write_atomic;

const CHECKPOINT_MAGIC: &str = "talus-checkpoint-3";

/// Options of `talus run`.
#[derive(Clone, Default)]
pub struct RunOptions {
    /// Run directory (default `runs/<name>`).
    pub out: Option<PathBuf>,
    /// Continue from the last checkpoint.
    pub resume: bool,
    /// Replace an existing run directory.
    pub force: bool,
    /// Stop after this step (absolute), writing a checkpoint.
    pub stop_after_steps: Option<u64>,
    /// Override of `output.checkpoint_every`.
    pub checkpoint_every_steps: Option<u64>,
    /// Show a progress bar (default: when stderr is a terminal).
    pub progress: Option<bool>,
    /// Print nothing but errors and the final lines.
    pub quiet: bool,
    /// The processes of a distributed run (default: this one alone).
    pub comm: Option<CommRef>,
}

/// How a run ended.
#[derive(Debug)]
pub enum RunOutcome {
    /// Every stage completed.
    Finished {
        /// Final state checksum.
        checksum: u64,
        /// Final step.
        step: u64,
    },
    /// Stopped by `--stop-after-steps`.
    Stopped {
        /// Checksum at the stop.
        checksum: u64,
        /// Step.
        step: u64,
    },
    /// Stopped by Ctrl-C.
    Interrupted {
        /// Checksum at the stop.
        checksum: u64,
        /// Step.
        step: u64,
    },
    /// The simulation blew up; the last good checkpoint is kept.
    BlowUp(BlowUp),
}

/// How a stage ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// Stage name.
    pub name: String,
    /// First step.
    pub start_step: u64,
    /// Last step.
    pub end_step: u64,
    /// Why it ended.
    pub reason: String,
}

/// Everything the loop needs besides the engine (saved in every checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunnerState {
    /// Current stage.
    pub stage: usize,
    /// Step at which it began.
    pub stage_start_step: u64,
    /// Next free particle id.
    pub next_id: u64,
    /// Inserters.
    pub inserters: Vec<InserterState>,
    /// `(step, inserted mass, outflow mass, mobile count)` over the last steady window.
    pub flow_points: Vec<(u64, f64, f64, u64)>,
    /// The previous thermo row.
    pub thermo_mark: ThermoMark,
    /// VTU frames written.
    pub vtu_frames: Vec<(f64, String)>,
    /// Stages done.
    pub stage_log: Vec<StageRecord>,
    /// All stages done.
    pub finished: bool,
}

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    magic: String,
    scenario: String,
    engine: EngineState,
    runner: RunnerState,
}

/// Summary written to `run_info.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunInfo {
    /// Scenario name.
    pub name: String,
    /// `cgs` or `si`.
    pub units: String,
    /// Step reached.
    pub step: u64,
    /// Simulated time reached.
    pub time: f64,
    /// Time step.
    pub dt: f64,
    /// All stages done.
    pub finished: bool,
    /// Stages done.
    pub stages: Vec<StageRecord>,
    /// Particles now.
    pub particles: usize,
    /// Mass inserted in total.
    pub inserted_mass: f64,
    /// Mass that left through open faces.
    pub outflow_mass: f64,
    /// State checksum now.
    pub checksum: String,
    /// Largest diameter.
    pub d_max: f64,
}

struct Log {
    /// The log file (process 0 only).
    file: Option<std::fs::File>,
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
}

impl Log {
    fn line(&mut self, s: &str) {
        let Some(f) = &mut self.file else {
            return;
        };
        let _ = writeln!(f, "{s}");
        let _ = f.flush();
        if self.quiet {
            return;
        }
        match &self.bar {
            Some(b) => b.println(s),
            None => eprintln!("{s}"),
        }
    }
    fn file_only(&mut self, s: &str) {
        if let Some(f) = &mut self.file {
            let _ = writeln!(f, "{s}");
        }
    }
}

/// Makes every process return process 0's outcome of `f` (which only process 0 runs).
fn on_root(comm: &CommRef, f: impl FnOnce() -> Result<()>) -> Result<()> {
    let mine = if comm.rank() == 0 {
        f().err().map(|e| format!("{e:#}"))
    } else {
        None
    };
    if comm.size() == 1 {
        return match mine {
            Some(e) => Err(anyhow::anyhow!(e)),
            None => Ok(()),
        };
    }
    let all = comm.all_gather(mine.unwrap_or_default().as_bytes());
    match String::from_utf8_lossy(&all[0]).into_owned() {
        e if e.is_empty() => Ok(()),
        e => Err(anyhow::anyhow!(e)),
    }
}

fn is_run_dir(dir: &Path) -> bool {
    dir.join("scenario.toml").exists()
        || std::fs::read_dir(dir)
            .map(|mut d| d.next().is_none())
            .unwrap_or(false)
}

fn checkpoints(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut out: Vec<(u64, PathBuf)> = std::fs::read_dir(dir.join("checkpoints"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let step = name
                .strip_prefix("ckpt.")?
                .strip_suffix(".bin")?
                .parse()
                .ok()?;
            Some((step, e.path()))
        })
        .collect();
    out.sort();
    out
}

/// The stage's step limit (the smaller of max_steps and max_time / dt).
fn stage_limit(st: &StageSpec, dt: f64) -> u64 {
    let by_time = st.max_time.map(|t| (t / dt).round() as u64);
    match (st.max_steps, by_time) {
        (Some(a), Some(b)) => a.min(b),
        (Some(a), None) => a,
        (None, Some(b)) => b,
        (None, None) => u64::MAX,
    }
}

/// Steady-state test over the stored flow points: returns the rates when steady.
fn steady(st: &StageSpec, rs: &RunnerState, step: u64, dt: f64) -> Option<(f64, f64)> {
    let sd = st.steady.as_ref()?;
    let window = (sd.window / dt).round() as u64;
    if step < rs.stage_start_step + window {
        return None;
    }
    let first = rs.flow_points.iter().find(|p| p.0 + window >= step)?;
    let last = rs.flow_points.last()?;
    if last.0 != step || last.0 <= first.0 {
        return None;
    }
    let span = (last.0 - first.0) as f64 * dt;
    let inflow = (last.1 - first.1) / span;
    let outflow = (last.2 - first.2) / span;
    let pts: Vec<f64> = rs
        .flow_points
        .iter()
        .filter(|p| p.0 >= first.0)
        .map(|p| p.3 as f64)
        .collect();
    let (mn, mx) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &c| {
            (a.min(c), b.max(c))
        });
    let mean = pts.iter().sum::<f64>() / pts.len() as f64;
    let tol = sd.tolerance.unwrap_or(0.05);
    let ctol = sd.count_tolerance.unwrap_or(0.02);
    let ok = inflow > 0.0
        && outflow > 0.0
        && (inflow - outflow).abs() <= tol * inflow.max(outflow)
        && (mx - mn) <= ctol * mean;
    ok.then_some((inflow, outflow))
}

/// `engine time this session: ... s (neighbor 40.1%, pair ...)` for the log.
/// Lines for the log at the end of a stage: for each inserter with a target mass rate that
/// was active in it, the mass placed against the mass asked so far, and a warning when the
/// pour region could not take the rate (placements failed because it was too full).
fn insertion_report(
    s: &crate::scenario::Scenario,
    st: &StageSpec,
    states: &[InserterState],
    dt: f64,
) -> Vec<String> {
    let mass_unit = s.units.mass_unit();
    let mut out = Vec::new();
    for (spec, ist) in s.inserters.iter().zip(states) {
        let Some(rate) = spec.mass_rate else { continue };
        if !st.inserters.contains(&spec.name) || ist.active_steps == 0 {
            continue;
        }
        let asked = rate * ist.active_steps as f64 * dt;
        let short = 1.0 - ist.inserted_mass / asked;
        let mut line = format!(
            "inserter '{}': placed {:.4} {mass_unit} of the {:.4} {mass_unit} asked so far ({:.1}% short; {} failed placement attempts)",
            spec.name,
            ist.inserted_mass,
            asked,
            100.0 * short.max(0.0),
            ist.failed_attempts
        );
        if short > 0.01 {
            line.push_str(
                "; warning: the pour region is too full to take this rate (raise the inserter's `attempts`, make the region taller, or start the grains faster)",
            );
        }
        out.push(line);
    }
    out
}

fn phase_summary(t: &Timers) -> String {
    let total = t.total().max(1e-300);
    let parts: Vec<String> = t
        .named()
        .iter()
        .map(|(n, v)| format!("{n} {:.1}%", 100.0 * v / total))
        .collect();
    format!(
        "engine time this session: {:.1} s ({})",
        t.total(),
        parts.join(", ")
    )
}

/// Runs (or resumes) a scenario. With several processes (`opts.comm`), process 0 writes
/// every file and the others only compute.
pub fn run(loaded: &Loaded, opts: &RunOptions, interrupted: Arc<AtomicBool>) -> Result<RunOutcome> {
    let comm = opts.comm.clone().unwrap_or_else(talus_engine::comm::serial);
    let root = comm.rank() == 0;
    let s = &loaded.scenario;
    let resolved = loaded.resolve();
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&loaded.name));
    // the run directory: new, replaced (--force) or continued (--resume)
    on_root(&comm, || {
        if opts.resume {
            if !dir.join("scenario.toml").exists() {
                bail!(
                    "{}: no run to resume here (no scenario.toml)",
                    dir.display()
                );
            }
            let before = std::fs::read_to_string(dir.join("scenario.toml"))?;
            if before != loaded.text {
                bail!(
                    "{}: differs from {}, which this run started with; resume with the same file or start over with --force",
                    loaded.path.display(),
                    dir.join("scenario.toml").display()
                );
            }
        } else if dir.exists() {
            if !opts.force {
                bail!("{}: run directory exists; continue it with --resume or replace it with --force", dir.display());
            }
            if !is_run_dir(&dir) {
                bail!(
                    "{}: exists and is not a Talus run directory; refusing to replace it",
                    dir.display()
                );
            }
            std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
        for sub in ["", "checkpoints", "dumps", "vtu", "samples"] {
            std::fs::create_dir_all(dir.join(sub))
                .with_context(|| format!("creating {}", dir.join(sub).display()))?;
        }
        Ok(())
    })?;
    let dt = resolved.config.dt;
    let mut log = Log {
        file: if root {
            Some(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(dir.join("log.txt"))?,
            )
        } else {
            None
        },
        bar: None,
        quiet: opts.quiet,
    };
    // the simulation: restored or built
    let (mut sim, mut rs) = if opts.resume {
        // process 0 picks the newest readable checkpoint; every process reads it
        let mut chosen = String::new();
        on_root(&comm, || {
            for (_, path) in checkpoints(&dir).into_iter().rev() {
                let bytes = std::fs::read(&path)?;
                match postcard::from_bytes::<Checkpoint>(&bytes) {
                    Ok(c) if c.magic == CHECKPOINT_MAGIC => {
                        chosen = path.display().to_string();
                        return Ok(());
                    }
                    _ => log.line(&format!(
                        "warning: {} is unreadable; trying an older checkpoint",
                        path.display()
                    )),
                }
            }
            bail!(
                "{}: no readable checkpoint to resume from",
                dir.join("checkpoints").display()
            )
        })?;
        let chosen = PathBuf::from(
            String::from_utf8_lossy(&comm.all_gather(chosen.as_bytes())[0]).into_owned(),
        );
        let c: Checkpoint = postcard::from_bytes(&std::fs::read(&chosen)?)
            .with_context(|| format!("reading {}", chosen.display()))?;
        if c.scenario != loaded.text {
            bail!(
                "{}: checkpoint was written by another scenario",
                dir.display()
            );
        }
        let step = c.engine.step;
        on_root(&comm, || {
            // thermo rows after the checkpoint are written again
            let thermo = dir.join("thermo.csv");
            if let Ok(text) = std::fs::read_to_string(&thermo) {
                let kept: Vec<&str> = text
                    .lines()
                    .filter(|l| {
                        l.split(',')
                            .next()
                            .and_then(|v| v.parse::<u64>().ok())
                            .is_none_or(|st| st <= step)
                    })
                    .collect();
                write_atomic(&thermo, (kept.join("\n") + "\n").as_bytes())?;
            }
            Ok(())
        })?;
        log.line(&format!(
            "resumed from checkpoint at step {step} on {} process(es)",
            comm.size()
        ));
        (
            Simulation::from_state_distributed(resolved.config.clone(), &c.engine, comm.clone()),
            c.runner,
        )
    } else {
        on_root(&comm, || {
            std::fs::write(dir.join("scenario.toml"), &loaded.text)?;
            std::fs::write(
                dir.join("resolved.json"),
                serde_json::to_string_pretty(&resolved.config)?,
            )?;
            std::fs::write(
                dir.join("thermo.csv"),
                thermo_header(s.units.rate_unit()) + "\n",
            )?;
            Ok(())
        })?;
        let mut parts = Vec::new();
        if let Some(dat) = &loaded.data {
            let frozen = &s.particles.as_ref().expect("data file").frozen_types;
            parts.extend(crate::lammps_io::particles_from_data(dat, frozen));
        }
        let first_id = parts.iter().map(|p| p.id + 1).max().unwrap_or(1);
        let base = crate::base::build_base(loaded, first_id);
        if s.base.is_some() {
            log.line(&format!("rough base: {} frozen spheres", base.len()));
        }
        parts.extend(base);
        let next_id = parts.iter().map(|p| p.id + 1).max().unwrap_or(1);
        let n = parts.len();
        let sim = Simulation::new_distributed(resolved.config.clone(), &parts, comm.clone());
        let rs = RunnerState {
            stage: 0,
            stage_start_step: 0,
            next_id,
            inserters: s.inserters.iter().map(InserterState::new).collect(),
            flow_points: Vec::new(),
            thermo_mark: ThermoMark::default(),
            vtu_frames: Vec::new(),
            stage_log: Vec::new(),
            finished: false,
        };
        log.line(&format!(
            "run '{}' started: {n} particles, dt {dt:e}, skin {:e}, {} process(es)",
            loaded.name,
            sim.config.skin,
            comm.size()
        ));
        (sim, rs)
    };
    for w in &loaded.warnings {
        log.line(&format!("warning: {w}"));
    }
    let o = &s.output;
    let ckpt_every = opts.checkpoint_every_steps.unwrap_or(o.checkpoint_every);
    let mut placement = Placement::default();
    let mut clock = Instant::now();
    let mut timers_mark: Timers = sim.timers;
    // the pairs' forces are kept only for the steps that write a sample (the others may
    // let their entries live in the engine's small pool: less memory traffic, the same
    // bits)
    sim.set_keep_pair_forces(false);
    // (the pool's slots, a knob for tuning and tests: `TALUS_POOL_SLOTS=N`)
    if let Some(n) = std::env::var("TALUS_POOL_SLOTS")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        sim.set_entry_pool_slots(n);
    }
    let show_bar = root
        && opts
            .progress
            .unwrap_or_else(|| std::io::stderr().is_terminal())
        && !opts.quiet;
    sim.setup();
    let save = |sim: &Simulation, rs: &RunnerState| -> Result<()> {
        let engine = sim.state();
        let checksum = sim.checksum();
        let particles = engine.particles.len();
        on_root(&comm, || {
            let c = Checkpoint {
                magic: CHECKPOINT_MAGIC.into(),
                scenario: loaded.text.clone(),
                engine,
                runner: rs.clone(),
            };
            let path = dir
                .join("checkpoints")
                .join(format!("ckpt.{:012}.bin", sim.step));
            write_atomic(&path, &postcard::to_stdvec(&c)?)?;
            let all = checkpoints(&dir);
            for (_, old) in all
                .iter()
                .take(all.len().saturating_sub(o.keep_checkpoints))
            {
                let _ = std::fs::remove_file(old);
            }
            let info = RunInfo {
                name: loaded.name.clone(),
                units: format!("{:?}", s.units).to_lowercase(),
                step: sim.step,
                time: sim.time(),
                dt,
                finished: rs.finished,
                stages: rs.stage_log.clone(),
                particles,
                inserted_mass: sim.counters.inserted_mass,
                outflow_mass: sim.counters.outflow_mass,
                checksum: format!("{checksum:016x}"),
                d_max: resolved.d_max,
            };
            write_atomic(
                &dir.join("run_info.json"),
                serde_json::to_string_pretty(&info)?.as_bytes(),
            )?;
            Ok(())
        })
    };
    if rs.finished {
        log.line("the run had already finished");
        return Ok(RunOutcome::Finished {
            checksum: sim.checksum(),
            step: sim.step,
        });
    }
    if opts.stop_after_steps.is_some_and(|n| sim.step >= n) {
        return Ok(RunOutcome::Stopped {
            checksum: sim.checksum(),
            step: sim.step,
        });
    }
    let new_bar = |st: &StageSpec, done: u64| -> Option<indicatif::ProgressBar> {
        if !show_bar {
            return None;
        }
        let limit = stage_limit(st, dt);
        let b = indicatif::ProgressBar::new(if limit == u64::MAX { 0 } else { limit });
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} steps, {msg}, {per_sec}, ETA {eta}",
            )
            .unwrap()
            .progress_chars("=> "),
        );
        b.set_prefix(format!("stage {}", st.name));
        b.set_position(done);
        Some(b)
    };
    let global_sum = |v: u64| -> u64 {
        let mut a = [v];
        comm.sum_u64s(&mut a);
        a[0]
    };
    log.bar = new_bar(&s.stages[rs.stage], sim.step - rs.stage_start_step);
    // the other workers poll for work through the run instead of sleeping between the
    // parallel loops of each step (talus_engine::awake)
    let _awake = talus_engine::KeepAwake::new();
    loop {
        // 1. stage limits and end actions
        let st = &s.stages[rs.stage];
        let done = sim.step - rs.stage_start_step;
        let reason = if done >= stage_limit(st, dt) {
            Some(if st.max_steps.is_some_and(|m| done >= m) {
                "max_steps reached".to_string()
            } else {
                "max_time reached".to_string()
            })
        } else {
            steady(st, &rs, sim.step, dt).map(|(i, o)| {
                format!(
                    "steady state: inflow {i:.4} and outflow {o:.4} {} over the last {} s",
                    s.units.rate_unit().replace('_', " "),
                    st.steady.as_ref().unwrap().window
                )
            })
        };
        if let Some(reason) = reason {
            if let Some(h) = st.freeze_below {
                let n = global_sum(sim.freeze_where(|x| x[2] < h) as u64);
                log.line(&format!(
                    "stage '{}': froze {n} particles below z = {h}",
                    st.name
                ));
            }
            if let Some(h) = st.delete_above {
                let p = &sim.particles;
                let ids: Vec<u64> = (0..p.len())
                    .filter(|&k| !p.frozen[k] && p.x[k][2] > h)
                    .map(|k| p.id[k])
                    .collect();
                for id in &ids {
                    sim.delete(*id);
                }
                let n = global_sum(ids.len() as u64);
                log.line(&format!(
                    "stage '{}': deleting {n} particles above z = {h}",
                    st.name
                ));
            }
            log.line(&format!(
                "stage '{}' ended at step {} (t = {:.6}): {reason}",
                st.name,
                sim.step,
                sim.time()
            ));
            for line in insertion_report(s, st, &rs.inserters, dt) {
                log.line(&line);
            }
            rs.stage_log.push(StageRecord {
                name: st.name.clone(),
                start_step: rs.stage_start_step,
                end_step: sim.step,
                reason,
            });
            rs.stage += 1;
            rs.stage_start_step = sim.step;
            rs.flow_points.clear();
            if let Some(b) = log.bar.take() {
                b.finish_and_clear();
            }
            if rs.stage == s.stages.len() {
                rs.finished = true;
                break;
            }
            log.bar = new_bar(&s.stages[rs.stage], 0);
            continue;
        }
        // 2. inserters (every process places the same particles; each keeps its own)
        for name in &st.inserters {
            let k = s
                .inserters
                .iter()
                .position(|i| &i.name == name)
                .expect("validated");
            insert::step(
                &s.inserters[k],
                &mut rs.inserters[k],
                &mut sim,
                loaded,
                &mut rs.next_id,
                &mut placement,
            );
        }
        // 3. the step (keeping the pairs' forces for a sample after it)
        #[allow(clippy::manual_is_multiple_of)] // u64::is_multiple_of is newer than rust-version
        let samples_at = |step: u64| st.sample && step % o.sample_every == 0;
        if samples_at(sim.step + 1) {
            sim.keep_pair_forces_once();
        }
        sim.step();
        if let Some(b) = sim.blow_up() {
            log.line(&format!("{b}"));
            let view = sim.global_view(false);
            on_root(&comm, || {
                let _ = write_dump(&view, &sim, &dir.join("blowup.dump"));
                std::fs::write(dir.join("blowup.txt"), format!("{b}\n"))?;
                Ok(())
            })?;
            let last = checkpoints(&dir)
                .last()
                .map(|c| c.1.display().to_string())
                .unwrap_or_else(|| "none".into());
            log.line(&format!(
                "the state at the blow-up is in blowup.dump; the last good checkpoint is {last}"
            ));
            if let Some(bar) = log.bar.take() {
                bar.abandon();
            }
            return Ok(RunOutcome::BlowUp(b));
        }
        let step = sim.step;
        // 4. outputs
        if let Some(sd) = &st.steady {
            let every = ((sd.window / dt) / 40.0).round().max(1.0) as u64;
            if (step - rs.stage_start_step) % every == 0 {
                let mobile = global_sum(
                    (0..sim.particles.len())
                        .filter(|&k| !sim.particles.frozen[k])
                        .count() as u64,
                );
                rs.flow_points.push((
                    step,
                    sim.counters.inserted_mass,
                    sim.counters.outflow_mass,
                    mobile,
                ));
                let window = (sd.window / dt).round() as u64;
                while rs.flow_points.len() > 2 && rs.flow_points[1].0 + window <= step {
                    rs.flow_points.remove(0);
                }
            }
        }
        let thermo_due = step % o.thermo_every == 0;
        let dump_due = o.dump_every > 0 && step % o.dump_every == 0;
        let vtu_due = o.vtu_every > 0 && step % o.vtu_every == 0;
        let sample_due = samples_at(step);
        if thermo_due || dump_due || vtu_due || sample_due {
            let view = sim.global_view(sample_due);
            if thermo_due {
                let wall = clock.elapsed().as_secs_f64();
                clock = Instant::now();
                let timers = sim.timers.since(&timers_mark);
                timers_mark = sim.timers;
                let row = thermo_row(&view, &sim, &st.name, &rs.thermo_mark, wall, &timers);
                on_root(&comm, || {
                    let mut f = std::fs::OpenOptions::new()
                        .append(true)
                        .open(dir.join("thermo.csv"))?;
                    writeln!(f, "{row}")?;
                    Ok(())
                })?;
                let c = sim.counters;
                let span = (step - rs.thermo_mark.step) as f64 * dt;
                let line = format!(
                    "[{}] step {step} t {:.5} particles {} inflow {:.3} outflow {:.3} {} max overlap {:.3e} d, {:.0} steps/s",
                    st.name,
                    sim.time(),
                    view.particles.len(),
                    (c.inserted_mass - rs.thermo_mark.inserted_mass) / span,
                    (c.outflow_mass - rs.thermo_mark.outflow_mass) / span,
                    s.units.rate_unit().replace('_', " "),
                    sim.stats.max_overlap_fraction,
                    (step - rs.thermo_mark.step) as f64 / wall.max(1e-9)
                );
                rs.thermo_mark = ThermoMark {
                    step,
                    inserted_mass: c.inserted_mass,
                    outflow_mass: c.outflow_mass,
                };
                if let Some(b) = &log.bar {
                    b.set_message(format!(
                        "t = {:.4}, {} particles",
                        sim.time(),
                        view.particles.len()
                    ));
                    log.file_only(&line);
                } else {
                    log.line(&line);
                }
            }
            let t = sim.time();
            on_root(&comm, || {
                if dump_due {
                    write_dump(
                        &view,
                        &sim,
                        &dir.join("dumps").join(format!("dump.{step:012}.txt")),
                    )?;
                }
                if vtu_due {
                    write_vtu(
                        &view,
                        &dir.join("vtu").join(format!("particles.{step:012}.vtu")),
                    )?;
                }
                if sample_due {
                    write_sample(&view, &sim, &dir.join("samples"))?;
                }
                Ok(())
            })?;
            if vtu_due {
                rs.vtu_frames.retain(|(ft, _)| *ft < t);
                rs.vtu_frames
                    .push((t, format!("vtu/particles.{step:012}.vtu")));
                on_root(&comm, || {
                    Ok(talus_formats::vtu::write_pvd(
                        &dir.join("particles.pvd"),
                        &rs.vtu_frames,
                    )?)
                })?;
            }
        }
        if let Some(b) = &log.bar {
            b.set_position(step - rs.stage_start_step);
        }
        // 5. checkpoint, stop, interrupt
        let stop = opts.stop_after_steps.is_some_and(|n| step >= n);
        let mut intr = interrupted.load(Ordering::SeqCst);
        if comm.size() > 1 {
            // every process stops at the same step
            intr = comm.any(intr);
        }
        if (ckpt_every > 0 && step % ckpt_every == 0) || stop || intr {
            save(&sim, &rs)?;
        }
        if stop || intr {
            if let Some(b) = log.bar.take() {
                b.abandon();
            }
            log.line(&phase_summary(&sim.timers));
            let what = if intr {
                "interrupted"
            } else {
                "stopped (--stop-after-steps)"
            };
            log.line(&format!(
                "{what} at step {step}; checkpoint written; continue with --resume"
            ));
            let checksum = sim.checksum();
            return Ok(if intr {
                RunOutcome::Interrupted { checksum, step }
            } else {
                RunOutcome::Stopped { checksum, step }
            });
        }
    }
    // finished
    save(&sim, &rs)?;
    let view = sim.global_view(false);
    on_root(&comm, || {
        let data = data_file(
            &view,
            &sim,
            &format!("Talus run '{}' at step {}", loaded.name, sim.step),
        );
        write_atomic(&dir.join("final.data"), data.to_text().as_bytes())?;
        Ok(())
    })?;
    log.line(&format!(
        "run '{}' finished at step {} (t = {:.6}), {} particles",
        loaded.name,
        sim.step,
        sim.time(),
        view.particles.len()
    ));
    log.line(&phase_summary(&sim.timers));
    log.line(&format!(
        "pair force entries: the engine's pool in {} force evaluations of this piece, the lists' layout in the others",
        sim.entry_pool_counts()[0]
    ));
    Ok(RunOutcome::Finished {
        checksum: sim.checksum(),
        step: sim.step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::SteadySpec;

    fn stage() -> StageSpec {
        StageSpec {
            name: "s".into(),
            inserters: vec![],
            max_time: Some(10.0),
            max_steps: None,
            steady: Some(SteadySpec {
                window: 0.1,
                tolerance: Some(0.05),
                count_tolerance: Some(0.02),
            }),
            sample: false,
            freeze_below: None,
            delete_above: None,
        }
    }

    fn state(points: Vec<(u64, f64, f64, u64)>) -> RunnerState {
        RunnerState {
            stage: 0,
            stage_start_step: 0,
            next_id: 1,
            inserters: vec![],
            flow_points: points,
            thermo_mark: ThermoMark::default(),
            vtu_frames: vec![],
            stage_log: vec![],
            finished: false,
        }
    }

    #[test]
    fn steady_needs_equal_rates_and_a_stable_count_over_the_window() {
        let dt = 1e-3;
        // inflow 10/s; outflow 9.8/s; count flat
        let pts: Vec<_> = (0..=200)
            .map(|k| (k as u64, 0.01 * k as f64, 0.0098 * k as f64, 1000))
            .collect();
        let rs = state(pts.clone());
        let (i, o) = steady(&stage(), &rs, 200, dt).expect("steady");
        assert!((i - 10.0).abs() < 1e-9 && (o - 9.8).abs() < 1e-9);
        // outflow 20% short: not steady
        let rs = state(
            (0..=200)
                .map(|k| (k as u64, 0.01 * k as f64, 0.008 * k as f64, 1000))
                .collect(),
        );
        assert!(steady(&stage(), &rs, 200, dt).is_none());
        // the heap still grows by 5%: not steady
        let rs = state(
            (0..=200)
                .map(|k| (k, 0.01 * k as f64, 0.0098 * k as f64, 1000 + k / 4))
                .collect(),
        );
        assert!(steady(&stage(), &rs, 200, dt).is_none());
        // too early in the stage
        assert!(steady(&stage(), &state(pts[..50].to_vec()), 50, dt).is_none());
    }

    #[test]
    fn insertion_report_warns_when_the_region_cannot_take_the_rate() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/heap-quick.toml"),
        )
        .unwrap();
        let loaded = crate::scenario::load_str(std::path::Path::new("q.toml"), &text).unwrap();
        let s = &loaded.scenario;
        let spec = &s.inserters[0];
        let st = s
            .stages
            .iter()
            .find(|st| st.inserters.contains(&spec.name))
            .unwrap();
        let rate = spec.mass_rate.expect("heap-quick pours at a mass rate");
        let dt = 1e-5;
        let mut ist = InserterState::new(spec);
        ist.active_steps = 100_000;
        // all of it placed: a report, no warning
        ist.inserted_mass = rate * 1.0;
        let lines = insertion_report(s, st, std::slice::from_ref(&ist), dt);
        assert_eq!(lines.len(), 1);
        assert!(lines[0].contains("(0.0% short; 0 failed"), "{}", lines[0]);
        assert!(!lines[0].contains("warning"));
        // 5% short after failed placements: the warning
        ist.inserted_mass = rate * 0.95;
        ist.failed_attempts = 1234;
        let lines = insertion_report(s, st, std::slice::from_ref(&ist), dt);
        assert!(
            lines[0].contains("(5.0% short; 1234 failed"),
            "{}",
            lines[0]
        );
        assert!(lines[0].contains("warning: the pour region is too full"));
        // a stage without the inserter: nothing
        let mut other = st.clone();
        other.inserters.clear();
        assert!(insertion_report(s, &other, &[ist], dt).is_empty());
    }
}
