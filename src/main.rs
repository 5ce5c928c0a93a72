use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "talus",
    version,
    about = "DEM simulator and rheology toolkit for granular surface flows"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Benchmarks: `heap` (the LAMMPS heap benchmark) or `bed` (scaling on tiled beds)
    Bench {
        /// `heap` or `bed`
        case: String,
        /// Worker threads (default: all cores)
        #[arg(long)]
        threads: Option<usize>,
        /// Steps to time
        #[arg(long, default_value_t = 2000)]
        steps: u64,
        /// For `bed`: copies of the heap snapshot tiled along y
        #[arg(long, default_value_t = 1)]
        copies: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Bench {
            case,
            threads,
            steps,
            copies,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()?;
            }
            let copies = match case.as_str() {
                "heap" => 1,
                "bed" => copies,
                other => anyhow::bail!("unknown benchmark '{other}' (expected 'heap' or 'bed')"),
            };
            let sim = talus::bench::heap_bench_simulation(copies);
            let r = talus::bench::run_bench(sim, steps);
            println!("{}", talus::bench::report(&case, &r));
            if case == "heap" && steps == 2000 {
                println!(
                    "LAMMPS (tests/data/lammps/bench/log.np1) mobile kinetic energy at step 2000: {}",
                    talus::bench::LAMMPS_KE_2000
                );
            }
            Ok(())
        }
    }
}
