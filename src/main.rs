use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use talus::run::{RunOptions, RunOutcome};
use talus_engine::CommRef;

#[global_allocator]
static ALLOC: talus::alloc_count::Counting = talus::alloc_count::Counting;

/// The scenario `talus` runs with no arguments: the small heap of examples/heap-quick.toml.
const QUICK_SCENARIO: &str = include_str!("../examples/heap-quick.toml");

#[derive(Parser)]
#[command(
    name = "talus",
    version,
    about = "DEM simulator and rheology toolkit for granular surface flows",
    long_about = "DEM simulator and rheology toolkit for granular surface flows.\n\nWith no command, runs the small heap (examples/heap-quick.toml) into runs/heap-quick and analyses it."
)]
struct Cli {
    /// Worker threads (default: all cores)
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario file
    Run {
        /// The scenario (TOML)
        scenario: PathBuf,
        /// Run directory (default runs/<name>)
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue the run directory from its last checkpoint
        #[arg(long)]
        resume: bool,
        /// Replace an existing run directory
        #[arg(long)]
        force: bool,
        /// Stop after this step (counted from the start of the run) and write a checkpoint
        #[arg(long)]
        stop_after_steps: Option<u64>,
        /// Checkpoint interval in steps (overrides output.checkpoint_every)
        #[arg(long)]
        checkpoint_every_steps: Option<u64>,
        /// Plain log lines instead of a progress bar
        #[arg(long)]
        no_progress: bool,
        /// Only errors and the final lines
        #[arg(long)]
        quiet: bool,
    },
    /// The rheology of a run: free surface, profiles, mu(I), phi(I), figures, report
    Analyze {
        /// The run directory
        run_dir: PathBuf,
        #[command(flatten)]
        opts: AnalyzeArgs,
        /// Output directory (default RUN_DIR/analysis)
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Several runs side by side: profiles overlaid, mu(I) and phi(I) with a pooled fit
    Compare {
        /// The run directories
        #[arg(required = true)]
        run_dirs: Vec<PathBuf>,
        /// Output directory
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        opts: AnalyzeArgs,
    },
    /// Contact time, restitution, overlap and steps per contact of every law of a scenario
    Contact {
        /// The scenario (TOML)
        scenario: PathBuf,
    },
    /// Benchmarks: `heap` (the LAMMPS heap benchmark), `bed` (scaling on tiled beds) or
    /// `cores` (what a second thread gains on this machine for scalar and vector loops)
    Bench {
        /// `heap`, `bed` or `cores`
        case: String,
        /// Steps to time
        #[arg(long, default_value_t = 2000)]
        steps: u64,
        /// For `bed`: number of particles (the heap snapshot tiled along y and cut in x)
        #[arg(long, default_value_t = 100_000)]
        particles: usize,
        /// Neighbour skin (cm; default 0.01, LAMMPS' in.bench). Results differ only in the
        /// last bits (periodic wrapping happens at other steps), not in physics
        #[arg(long)]
        skin: Option<f64>,
        /// Spatial re-sort interval in neighbour builds (default 20; 0 = never)
        #[arg(long)]
        sort_every: Option<u64>,
        /// When lists are rebuilt: `relative` (default) or `lammps` (LAMMPS' schedule:
        /// any particle moved half the skin)
        #[arg(long, value_parser = ["relative", "lammps"])]
        check: Option<String>,
        /// How MPI slabs are balanced: `count` (default: equal particle counts) or
        /// `time` (equal pair-kernel time since the last build)
        #[arg(long, value_parser = ["count", "time"])]
        balance: Option<String>,
        /// Where the pairs' force entries live: `pool` (default: a small pool reused
        /// chunk after chunk, on systems of many chunks) or `lists` (the lists' layout,
        /// every pair's force kept; the same bits)
        #[arg(long, value_parser = ["pool", "lists"])]
        entries: Option<String>,
        /// Slots of the force entries' pool (default: a quarter of the chunks of 512
        /// particles, 8 to 64)
        #[arg(long)]
        pool_slots: Option<usize>,
        /// Also time writing this many analysis samples of the state (the cost of sampling)
        #[arg(long)]
        samples: Option<usize>,
    },
}

/// Options shared by `analyze` and `compare`.
#[derive(clap::Args, Clone, Debug)]
struct AnalyzeArgs {
    /// Centre of the analysis region along x (length; default 5/8 of the box length)
    #[arg(long)]
    centre: Option<f64>,
    /// Length of the region along the surface (length; default a quarter of the box length)
    #[arg(long)]
    length: Option<f64>,
    /// Bin thickness normal to the surface (length; default the mean diameter)
    #[arg(long)]
    bin: Option<f64>,
    /// Surface angle in degrees, for a known inclination (a flat bed: 0); default: fitted
    #[arg(long, allow_negative_numbers = true)]
    angle: Option<f64>,
    /// Time blocks for standard errors
    #[arg(long, default_value_t = 10)]
    blocks: usize,
    /// Skip figures and the report
    #[arg(long)]
    no_figures: bool,
}

impl AnalyzeArgs {
    fn options(&self, out: Option<PathBuf>) -> talus_analysis::AnalyzeOptions {
        talus_analysis::AnalyzeOptions {
            region_centre_x: self.centre,
            region_length: self.length,
            bin_thickness: self.bin,
            surface_angle_deg: self.angle,
            n_blocks: self.blocks,
            output_dir: out,
            figures: !self.no_figures,
            ..Default::default()
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The whole command runs inside the pool, so the engine's parallel loops start from a
    // worker thread (no hand-off from the main thread at every loop of every step).
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.unwrap_or(0))
        .build()
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: --threads: {e}");
            return ExitCode::FAILURE;
        }
    };
    // one simulation over the MPI processes when built with the `mpi` feature
    #[cfg(feature = "mpi")]
    let universe = talus_mpi::init();
    #[cfg(feature = "mpi")]
    let comm: CommRef = match &universe {
        Some((_, c)) => c.clone(),
        None => talus_engine::comm::serial(),
    };
    #[cfg(not(feature = "mpi"))]
    let comm: CommRef = talus_engine::comm::serial();
    let root = comm.rank() == 0;
    let code = match pool.install(|| dispatch(cli.command, comm.clone())) {
        Ok(code) => code,
        Err(e) => {
            if root {
                eprintln!("error: {e:#}");
            }
            ExitCode::FAILURE
        }
    };
    #[cfg(feature = "mpi")]
    drop(universe);
    code
}

fn interrupt_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    let _ = ctrlc::set_handler(move || {
        if f.swap(true, Ordering::SeqCst) {
            // a second Ctrl-C: stop now
            std::process::exit(130);
        }
    });
    flag
}

fn report(outcome: RunOutcome, root: bool) -> ExitCode {
    if !root {
        return match outcome {
            RunOutcome::BlowUp(_) => ExitCode::from(3),
            RunOutcome::Interrupted { .. } => ExitCode::from(130),
            _ => ExitCode::SUCCESS,
        };
    }
    match outcome {
        RunOutcome::Finished { checksum, step } => {
            println!("finished at step {step}");
            println!("state checksum: {checksum:016x}");
            ExitCode::SUCCESS
        }
        RunOutcome::Stopped { checksum, step } => {
            println!("stopped at step {step} (resume with --resume)");
            println!("state checksum: {checksum:016x}");
            ExitCode::SUCCESS
        }
        RunOutcome::Interrupted { checksum, step } => {
            println!("interrupted at step {step}; checkpoint written (resume with --resume)");
            println!("state checksum: {checksum:016x}");
            ExitCode::from(130)
        }
        RunOutcome::BlowUp(b) => {
            eprintln!("error: {b}");
            ExitCode::from(3)
        }
    }
}

fn dispatch(command: Option<Command>, comm: CommRef) -> anyhow::Result<ExitCode> {
    let root = comm.rank() == 0;
    match command {
        None => {
            // the quick start: the embedded small heap, then its analysis
            let path = PathBuf::from("examples/heap-quick.toml");
            let loaded = talus::scenario::load_str(&path, QUICK_SCENARIO)?;
            let out = PathBuf::from("runs").join(&loaded.name);
            let opts = RunOptions {
                out: Some(out.clone()),
                resume: out.join("scenario.toml").exists(),
                comm: Some(comm.clone()),
                ..Default::default()
            };
            eprintln!(
                "running the small heap ({}) into {}",
                path.display(),
                out.display()
            );
            let code = report(talus::run::run(&loaded, &opts, interrupt_flag())?, root);
            if code == ExitCode::SUCCESS && root {
                eprintln!("analysing {}", out.display());
                let summary =
                    talus_analysis::analyze_run(&out, &talus_analysis::AnalyzeOptions::default())?;
                println!("{}", summary.table());
                println!(
                    "figures, profiles and report.html in {}",
                    out.join("analysis").display()
                );
            }
            Ok(code)
        }
        Some(Command::Run {
            scenario,
            out,
            resume,
            force,
            stop_after_steps,
            checkpoint_every_steps,
            no_progress,
            quiet,
        }) => {
            let loaded = talus::scenario::load(&scenario)?;
            if root {
                for w in &loaded.warnings {
                    eprintln!("warning: {w}");
                }
            }
            let opts = RunOptions {
                out,
                resume,
                force,
                stop_after_steps,
                checkpoint_every_steps,
                progress: if no_progress { Some(false) } else { None },
                quiet,
                comm: Some(comm.clone()),
            };
            Ok(report(
                talus::run::run(&loaded, &opts, interrupt_flag())?,
                root,
            ))
        }
        Some(Command::Analyze { run_dir, opts, out }) => {
            let summary = talus_analysis::analyze_run(&run_dir, &opts.options(out.clone()))?;
            println!("{}", summary.table());
            println!(
                "wrote {}",
                out.unwrap_or_else(|| run_dir.join("analysis")).display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Compare {
            run_dirs,
            out,
            opts,
        }) => {
            let c = talus_analysis::compare_runs(&run_dirs, &out, &opts.options(None))?;
            println!("{}", serde_json::to_string_pretty(&c)?);
            println!("wrote {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Contact { scenario }) => {
            let loaded = talus::scenario::load(&scenario)?;
            print!("{}", talus::contact_report::scenario_report(&loaded));
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Bench {
            case,
            steps,
            particles,
            skin,
            sort_every,
            check,
            balance,
            entries,
            pool_slots,
            samples,
        }) => {
            if case == "cores" {
                let threads = rayon::current_num_threads().max(2);
                if root {
                    println!("talus bench cores: {threads} threads at once against one, work done per second");
                    for (name, r) in talus::bench::core_scaling(threads) {
                        println!("{name}: {r:.2}x");
                    }
                }
                return Ok(ExitCode::SUCCESS);
            }
            let skin = skin.unwrap_or(talus::bench::BENCH_SKIN);
            anyhow::ensure!(skin > 0.0, "--skin must be positive");
            let mut sim = match case.as_str() {
                "heap" => talus::bench::heap_bench_simulation(1, skin),
                "bed" => talus::bench::bed_simulation(particles, skin),
                other => {
                    anyhow::bail!("unknown benchmark '{other}' (expected 'heap', 'bed' or 'cores')")
                }
            };
            if let Some(se) = sort_every {
                sim.config.sort_every = se;
            }
            if check.as_deref() == Some("lammps") {
                sim.config.neighbor_check = talus_engine::NeighborCheck::Lammps;
            }
            if balance.as_deref() == Some("time") {
                sim.config.balance = talus_engine::Balance::Time;
            }
            let mut sim = talus::bench::distribute(sim, comm.clone());
            if let Some(k) = samples {
                let (per, bytes) = talus::bench::sampling_cost(&mut sim, k);
                if root {
                    println!(
                        "one analysis sample: {:.1} ms to gather, encode and write, {:.2} MB",
                        1e3 * per,
                        bytes as f64 / 1e6
                    );
                }
                return Ok(ExitCode::SUCCESS);
            }
            sim.set_keep_pair_forces(entries.as_deref() == Some("lists"));
            sim.set_entry_pool_slots(pool_slots.unwrap_or(0));
            let heap: talus::bench::HeapCounters = (
                talus::alloc_count::allocations,
                talus::alloc_count::live_bytes,
            );
            let r = talus::bench::run_bench(sim, steps, Some(heap));
            if !root {
                return Ok(ExitCode::SUCCESS);
            }
            println!("{}", talus::bench::report(&case, &r));
            if comm.size() > 1 {
                println!(
                    "processes: {} (the phase times above are process 0's)",
                    comm.size()
                );
            }
            if case == "heap" && steps == 2000 {
                println!("LAMMPS (tests/data/lammps/bench/log.np1) mobile kinetic energy at step 2000: {}", talus::bench::LAMMPS_KE_2000);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
