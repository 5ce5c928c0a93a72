//! The analysis on a real settled DEM bed: spheres poured into a box periodic in x and y
//! onto a frozen rough base with the paper's contact law, left to settle, then sampled. At
//! rest the normal stress at depth z_p is the weight of the material above per unit area,
//! g times the integral of rho_b = phi rho_p above z_p (phi measured by the analysis): it
//! must hold within 2% in every bin below the top one. Takes about 15 s in release mode.
//!
//! A settled bed still rings: the contact force across a plane swings by about 15% of the
//! weight above with a period near 0.02 s (measured on this bed after 0.6 s of settling),
//! so the stresses are averaged over 0.1 s (40 samples, five periods).

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use talus::run::{run, RunOptions, RunOutcome};
use talus_analysis::{analyze_run, AnalyzeOptions};

const BED: &str = r#"
name = "static-bed"
units = "cgs"

[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.2, 0.4, 5.0]
periodic = ["x", "y"]
walls = [{ axis = "z", position = 0.0, side = "above" }]

[time]
dt = 1e-5
skin = 0.01

[[materials]]
name = "glass"
density = 2.5

[laws.default]
model = "hertz_history"
kn = 2.57e6
gamma_n = 5000.0
mu = 0.5

[base]
method = "random_monolayer"
material = "glass"
size = { dist = "mono", diameter = 0.1 }
coverage = 0.5
seed = 7

[[inserters]]
name = "fill"
material = "glass"
region = { lo = [0.0, 0.0, 0.15], hi = [1.2, 0.4, 4.6] }
volume_fraction = 0.35
size = { dist = "mono", diameter = 0.1 }
seed = 3

[[stages]]
name = "fill"
inserters = ["fill"]
max_steps = 1

[[stages]]
name = "settle"
max_time = 0.6

[[stages]]
name = "sample"
max_time = 0.1
sample = true

[output]
thermo_every = 2000
checkpoint_every = 0
dump_every = 0
vtu_every = 0
sample_every = 250
"#;

fn profiles(dir: &Path) -> Vec<std::collections::HashMap<String, f64>> {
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

#[test]
fn settled_bed_carries_its_weight() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("bed");
    let loaded = talus::scenario::load_str(Path::new("static-bed.toml"), BED).unwrap();
    let opts = RunOptions {
        out: Some(run_dir.clone()),
        progress: Some(false),
        quiet: true,
        ..Default::default()
    };
    let outcome = run(&loaded, &opts, Arc::new(AtomicBool::new(false))).unwrap();
    assert!(
        matches!(outcome, RunOutcome::Finished { .. }),
        "{outcome:?}"
    );

    // the whole periodic length: every plane through the bed is averaged over
    let fitted = AnalyzeOptions {
        region_centre_x: Some(0.6),
        region_length: Some(1.2),
        figures: false,
        ..Default::default()
    };
    let s = analyze_run(&run_dir, &fitted).unwrap();
    assert!(s.n_samples >= 10);
    assert!(
        s.surface_angle_deg.abs() < 2.0,
        "flat bed, angle {}",
        s.surface_angle_deg
    );
    // the bins in the frame of the flat bed: a fitted tilt (about a degree for a surface
    // this small) would take the deeper bins of a region as long as the box partly out of
    // the box, and a tilted slab does not wrap around a periodic axis
    let flat_dir = tmp.path().join("flat");
    let a = AnalyzeOptions {
        surface_angle_deg: Some(0.0),
        output_dir: Some(flat_dir.clone()),
        ..fitted
    };
    let s = analyze_run(&run_dir, &a).unwrap();
    assert_eq!(s.surface_angle_deg, 0.0);
    let rows = profiles(&flat_dir);
    // the weight above each depth, from phi in bins a quarter as thick (the density varies
    // within a 1 d bin near the surface): W(z) = g rho_p * integral of phi above z
    let fine_dir = tmp.path().join("fine");
    let fine = AnalyzeOptions {
        bin_thickness: Some(0.025),
        output_dir: Some(fine_dir.clone()),
        ..a.clone()
    };
    analyze_run(&run_dir, &fine).unwrap();
    let fine_rows = profiles(&fine_dir);
    let (g, rho_p) = (981.0, 2.5);
    let mut above = 0.0;
    let weight: Vec<(f64, f64)> = fine_rows
        .iter()
        .map(|r| {
            let h = r["z_bottom"] - r["z_top"];
            let w = g * rho_p * (above + 0.5 * r["phi"] * h);
            above += r["phi"] * h;
            (r["z_p"], w)
        })
        .collect();
    let mut checked = 0;
    for r in rows
        .iter()
        .filter(|r| r["valid"] == 1.0 && r["z_p_d"] > 1.0)
    {
        // a 1 d bin's stress is the mean over its depth: average the fine weights inside it
        let inside: Vec<f64> = weight
            .iter()
            .filter(|(z, _)| *z > r["z_top"] && *z < r["z_bottom"])
            .map(|w| w.1)
            .collect();
        assert_eq!(inside.len(), 4);
        let expected = inside.iter().sum::<f64>() / 4.0;
        let rel = r["sigma_zz"] / expected - 1.0;
        assert!(
            rel.abs() < 0.02,
            "z_p {} d: sigma_zz {} against the weight above {expected} ({:+.2}%)",
            r["z_p_d"],
            r["sigma_zz"],
            100.0 * rel
        );
        assert!(
            r["kinetic_zz"] < 0.01 * r["sigma_zz"],
            "at rest: kinetic part {}",
            r["kinetic_zz"]
        );
        assert!(
            r["tau_xz"].abs() < 0.02 * r["sigma_zz"],
            "no shear stress at rest: {}",
            r["tau_xz"]
        );
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} bins checked");
    assert!(
        (s.cauchy.sigma_zz_slope_ratio - 1.0).abs() < 0.03,
        "{:?}",
        s.cauchy
    );
}
