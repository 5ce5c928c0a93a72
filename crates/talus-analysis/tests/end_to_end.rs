//! End to end on a real run cut to four samples (tests/data/heap-quick-4, see
//! tests/data/README.md): every output is written, summary.json has exactly the documented
//! keys, the numbers are those of a flowing heap, and compare_runs pools two runs.

use std::path::{Path, PathBuf};
use talus_analysis::{analyze_run, compare_runs, AnalyzeOptions, Summary};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/heap-quick-4")
}

const FIGURES: &[&str] = &[
    "velocity",
    "log_velocity",
    "shear_rate",
    "phi",
    "tau_xz",
    "sigma_zz",
    "mu_I",
    "phi_I",
    "map_speed",
    "map_inertial",
    "map_phi",
    "streamlines",
];

fn copy_run(to: &Path) {
    std::fs::create_dir_all(to.join("samples")).unwrap();
    for f in [
        "thermo.csv",
        "run_info.json",
        "resolved.json",
        "scenario.toml",
    ] {
        std::fs::copy(data().join(f), to.join(f)).unwrap();
    }
    for e in std::fs::read_dir(data().join("samples")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join("samples").join(e.file_name())).unwrap();
    }
}

#[test]
fn summary_report_and_figures_from_a_real_run() {
    let out = tempfile::tempdir().unwrap();
    let opts = AnalyzeOptions {
        output_dir: Some(out.path().to_path_buf()),
        ..Default::default()
    };
    let s = analyze_run(&data(), &opts).unwrap();
    print!("{}", s.table());

    // summary.json: exactly the documented keys
    let text = std::fs::read_to_string(out.path().join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    keys.sort();
    let mut want = vec![
        "surface_angle_deg",
        "surface_angle_stderr_deg",
        "inflow_g_per_s",
        "outflow_g_per_s",
        "steady",
        "mu_plateau",
        "fit_mu",
        "fit_phi",
        "fit_mu_log10",
        "fit_phi_log10",
        "velocity_decay_length_d",
        "cauchy",
        "n_samples",
    ];
    want.sort();
    assert_eq!(keys, want);
    for (fit, names) in [
        (
            "fit_mu",
            [
                "mu0",
                "alpha",
                "mu0_stderr",
                "alpha_stderr",
                "r2",
                "log_base",
            ],
        ),
        (
            "fit_phi",
            [
                "phi0",
                "beta",
                "phi0_stderr",
                "beta_stderr",
                "r2",
                "log_base",
            ],
        ),
    ] {
        let mut k: Vec<&str> = v[fit]
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        k.sort();
        let mut n = names.to_vec();
        n.sort();
        assert_eq!(k, n, "{fit}");
        assert_eq!(v[fit]["log_base"], "e");
        assert_eq!(v[&format!("{fit}_log10")]["log_base"], "10");
    }
    let mut ck: Vec<&str> = v["cauchy"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    ck.sort();
    assert_eq!(ck, ["sigma_zz_slope_ratio", "tau_xz_slope_ratio"]);
    let back: Summary = serde_json::from_str(&text).unwrap();
    assert_eq!(back.n_samples, 4);

    // a flowing heap near its neutral angle, fed at 19.07 g/s and steady
    assert_eq!(s.n_samples, 4);
    assert!(
        s.surface_angle_deg > 15.0 && s.surface_angle_deg < 28.0,
        "angle {}",
        s.surface_angle_deg
    );
    assert!(s.surface_angle_stderr_deg > 0.0 && s.surface_angle_stderr_deg < 3.0);
    assert!(
        (s.inflow_g_per_s / 19.07 - 1.0).abs() < 0.05,
        "inflow {}",
        s.inflow_g_per_s
    );
    assert!(s.outflow_g_per_s > 0.0);
    assert!(
        s.mu_plateau > 0.2 && s.mu_plateau < 0.6,
        "mu plateau {}",
        s.mu_plateau
    );
    assert!(
        s.fit_mu.mu0.is_finite() && s.fit_phi.phi0 > 0.4 && s.fit_phi.phi0 < 0.7,
        "{:?} {:?}",
        s.fit_mu,
        s.fit_phi
    );
    // the log10 slope is ln 10 times the natural one
    assert!((s.fit_mu_log10.alpha / s.fit_mu.alpha - std::f64::consts::LN_10).abs() < 1e-6);
    assert!(
        s.cauchy.sigma_zz_slope_ratio > 0.7 && s.cauchy.sigma_zz_slope_ratio < 1.5,
        "{:?}",
        s.cauchy
    );

    // profiles: velocity falls with depth, stresses grow
    let p = std::fs::read_to_string(out.path().join("profiles.csv")).unwrap();
    let header: Vec<&str> = p.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let rows: Vec<Vec<f64>> = p
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let valid: Vec<&Vec<f64>> = rows.iter().filter(|r| r[col("valid")] == 1.0).collect();
    assert!(valid.len() >= 8, "{} valid bins", valid.len());
    let (first, last) = (valid[0], valid[valid.len() - 1]);
    assert!(
        first[col("v_xp")] > 5.0 * last[col("v_xp")].abs(),
        "velocity decays into the heap"
    );
    assert!(
        last[col("sigma_zz")] > 3.0 * first[col("sigma_zz")]
            && last[col("tau_xz")] > first[col("tau_xz")]
    );
    assert!(
        valid
            .iter()
            .all(|r| r[col("v_xp_se")].is_finite() && r[col("sigma_zz_se")] > 0.0),
        "block standard errors"
    );

    // fields, figures, report
    let fields = std::fs::read_to_string(out.path().join("fields.csv")).unwrap();
    assert!(fields
        .lines()
        .next()
        .unwrap()
        .starts_with("x,z,x_d,z_d,phi,vx,vz,speed,shear_rate,sigma_nn,inertial_number"));
    assert!(fields.lines().count() > 40 * 10);
    for f in FIGURES {
        for ext in ["png", "svg"] {
            let path = out.path().join(format!("{f}.{ext}"));
            let len = std::fs::metadata(&path)
                .unwrap_or_else(|_| panic!("{} missing", path.display()))
                .len();
            assert!(len > 2000, "{} is only {len} bytes", path.display());
        }
    }
    let png = std::fs::read(out.path().join("mu_I.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(out.path().join("velocity.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("depth z_p / d"));
    let html = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    assert_eq!(
        html.matches("data:image/png;base64,").count(),
        FIGURES.len()
    );
    assert!(
        html.contains("21.6")
            && html.contains("0.0049")
            && html.contains("0.598")
            && html.contains("surface angle")
    );
    assert!(
        !html.contains("src=\"velocity.png\""),
        "figures are embedded, not linked"
    );
}

#[test]
fn compare_pools_the_points_of_all_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    copy_run(&a);
    copy_run(&b);
    let opts = AnalyzeOptions {
        figures: false,
        ..Default::default()
    };
    let single = analyze_run(&a, &opts).unwrap();
    let out = tmp.path().join("cmp");
    let c = compare_runs(&[a.clone(), b.clone()], &out, &opts).unwrap();
    assert_eq!(c.runs.len(), 2);
    assert!(c.runs[0].reused_analysis, "a's existing analysis is read");
    assert!(!c.runs[1].reused_analysis, "b is analysed");
    assert!(b.join("analysis/profiles.csv").exists());
    // two identical runs: the pooled fit is the single fit, on twice the points
    assert_eq!(c.n_points, 2 * c.runs[0].fit_points);
    assert!(
        (c.fit_mu.mu0 - single.fit_mu.mu0).abs() < 1e-9
            && (c.fit_phi.beta - single.fit_phi.beta).abs() < 1e-9
    );
    for f in [
        "compare.json",
        "compare.html",
        "mu_I.png",
        "mu_I.svg",
        "phi_I.png",
        "phi_I.svg",
        "profiles_velocity.png",
        "profiles_sigma_zz.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    assert_eq!(j["runs"].as_array().unwrap().len(), 2);
    assert_eq!(j["fit_mu"]["log_base"], "e");
}
