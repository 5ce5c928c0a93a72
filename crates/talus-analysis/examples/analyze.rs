//! Analyses run directories: `cargo run --release -p talus-analysis --example analyze -- RUN_DIR...`
//! With several directories, also compares them into `compare/` under the current directory.

fn main() -> anyhow::Result<()> {
    let dirs: Vec<std::path::PathBuf> = std::env::args().skip(1).map(Into::into).collect();
    if dirs.is_empty() {
        anyhow::bail!("usage: analyze RUN_DIR...");
    }
    let opts = talus_analysis::AnalyzeOptions::default();
    for d in &dirs {
        let t = std::time::Instant::now();
        let s = talus_analysis::analyze_run(d, &opts)?;
        print!("{}", s.table());
        println!(
            "written to {} in {:.1} s",
            s.output_dir.display(),
            t.elapsed().as_secs_f64()
        );
    }
    if dirs.len() > 1 {
        let c = talus_analysis::compare_runs(&dirs, std::path::Path::new("compare"), &opts)?;
        println!(
            "pooled: mu0 {:.4} alpha {:.5} phi0 {:.4} beta {:.5} over {} bins",
            c.fit_mu.mu0, c.fit_mu.alpha, c.fit_phi.phi0, c.fit_phi.beta, c.n_points
        );
    }
    Ok(())
}
