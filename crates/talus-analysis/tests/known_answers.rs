//! Known answers on synthetic samples: lattices of spheres with prescribed velocities and
//! contact forces, for which the profiles can be worked out by hand.

// lattice loops read best with indices
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use std::f64::consts::PI;
use talus_analysis::{analyze_run, AnalyzeOptions};

fn opts() -> AnalyzeOptions {
    AnalyzeOptions {
        figures: false,
        ..Default::default()
    }
}

fn valid(
    rows: &[std::collections::HashMap<String, f64>],
) -> Vec<&std::collections::HashMap<String, f64>> {
    rows.iter().filter(|r| r["valid"] == 1.0).collect()
}

/// A flat bed at rest carrying its own weight: sigma_zz = rho_b g z_p in every bin, with
/// rho_b = phi rho_p measured in the bin and z_p measured from the detected surface.
#[test]
fn static_bed_sigma_zz_is_rho_b_g_depth() {
    let nz = 14;
    let (mut s, ids) = flat_bed(16, 4, nz, 3.0, |_, _, _| [0.0; 3]);
    hydrostatic_contacts(&mut s, &ids);
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &[s], 0.0, 0.0);
    let sum = analyze_run(dir.path(), &opts()).unwrap();
    assert!(
        sum.surface_angle_deg.abs() < 1e-3,
        "angle {}",
        sum.surface_angle_deg
    );
    let rows = read_profiles(&dir.path().join("analysis"));
    let v = valid(&rows);
    assert_eq!(v.len(), nz, "every layer of the bed is a valid bin");
    for r in &v {
        let expected = r["phi"] * RHO * G * r["z_p"];
        let rel = (r["sigma_zz"] / expected - 1.0).abs();
        assert!(
            rel < 0.02,
            "z_p {} d: sigma_zz {} against rho_b g z_p {}",
            r["z_p_d"],
            r["sigma_zz"],
            expected
        );
        assert!(r["tau_xz"].abs() < 1e-6 * r["sigma_zz"]);
    }
    assert!(
        (sum.cauchy.sigma_zz_slope_ratio - 1.0).abs() < 0.02,
        "{:?}",
        sum.cauchy
    );
}

/// v_x rising linearly with height: the shear rate is the imposed one in every bin (bins
/// one sphere thick and half a sphere thick), and I follows from it and sigma_zz.
#[test]
fn linear_velocity_profile_gives_the_exact_shear_rate() {
    let gdot = 37.5;
    let nz = 12;
    // centre height of layer j (0 = top) is (nz - 1 - j + 0.5) D
    let (mut s, ids) = flat_bed(16, 4, nz, 3.0, |j, _, _| {
        [gdot * ((nz - 1 - j) as f64 + 0.5) * D, 0.0, 0.0]
    });
    hydrostatic_contacts(&mut s, &ids);
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &[s], 0.0, 0.0);
    for h in [D, D / 2.0] {
        let o = AnalyzeOptions {
            bin_thickness: Some(h),
            ..opts()
        };
        analyze_run(dir.path(), &o).unwrap();
        let rows = read_profiles(&dir.path().join("analysis"));
        let v = valid(&rows);
        assert!(v.len() >= nz, "bin thickness {h}: {} valid bins", v.len());
        // bins one sphere thick: exact everywhere; half-sphere bins hold a staircase, exact
        // where the difference is central (not at the two ends)
        let inner = if h == D { &v[..] } else { &v[1..v.len() - 1] };
        for r in inner {
            assert!(
                (r["shear_rate"] / gdot - 1.0).abs() < 1e-4,
                "h {h}, z_p {} d: shear rate {}",
                r["z_p_d"],
                r["shear_rate"]
            );
            let i = gdot * D / (r["sigma_zz"] / RHO).sqrt();
            assert!(
                (r["inertial_number"] / i - 1.0).abs() < 1e-3,
                "I {} against {i}",
                r["inertial_number"]
            );
            assert!(
                (r["kinetic_zz"]).abs() < 1e-6 * r["sigma_zz"],
                "no fluctuations, no kinetic stress"
            );
        }
    }
}

/// The tilted lattice of the next two tests: simple-cubic layers parallel to a plane
/// surface inclined at `theta`, resting on a frozen bottom layer, each column normal to the
/// surface carrying the weight of the spheres above it.
fn tilted_bed(theta: f64, layers: usize) -> talus_formats::samples::Sample {
    let (lx, ly, lz) = (40.0 * D, 4.0 * D, 40.0 * D);
    let mut s = empty_sample([0.0; 3], [lx, ly, lz], 2000);
    let (sn, cs) = theta.sin_cos();
    let t = [cs, -sn];
    let n_in = [-sn, -cs];
    let z0 = 34.0 * D; // surface height at x = 0
    let w = mass() * G;
    for i in -20..80 {
        for iy in 0..4 {
            let mut above = 0usize;
            let mut prev: Option<(u32, [f64; 3])> = None;
            for j in 0..=layers {
                let u = (i as f64 + 0.5) * D;
                let depth = (j as f64 + 0.5) * D;
                let x = u * t[0] + depth * n_in[0];
                let z = z0 + u * t[1] + depth * n_in[1];
                if x < D / 2.0 || x > lx - D / 2.0 || z < D / 2.0 {
                    prev = None;
                    continue;
                }
                let pos = [x, (iy as f64 + 0.5) * D, z];
                let frozen = j == layers;
                let id = add_particle(&mut s, pos, [0.0; 3], frozen);
                if let Some((pa, xa)) = prev {
                    // force on the upper sphere from this one: the weight above, vertical
                    add_contact(
                        &mut s,
                        pa,
                        Some(id),
                        [0.0, 0.0, above as f64 * w],
                        [xa[0] - pos[0], xa[1] - pos[1], xa[2] - pos[2]],
                    );
                }
                above += 1;
                prev = Some((id, pos));
            }
        }
    }
    s
}

/// A packed surface tilted by 21.6 degrees is found within 0.2 degrees; its static stresses
/// have the Cauchy slopes rho_b g cos(theta) and rho_b g sin(theta).
#[test]
fn tilted_surface_angle_and_cauchy_slopes() {
    for deg in [21.6f64, 12.0] {
        let s = tilted_bed(deg.to_radians(), 16);
        let dir = tempfile::tempdir().unwrap();
        write_run(dir.path(), &[s], 0.0, 0.0);
        let sum = analyze_run(dir.path(), &opts()).unwrap();
        assert!(
            (sum.surface_angle_deg - deg).abs() < 0.2,
            "angle {} for {deg}",
            sum.surface_angle_deg
        );
        assert!(
            (sum.cauchy.sigma_zz_slope_ratio - 1.0).abs() < 0.02,
            "{deg}: {:?}",
            sum.cauchy
        );
        assert!(
            (sum.cauchy.tau_xz_slope_ratio - 1.0).abs() < 0.02,
            "{deg}: {:?}",
            sum.cauchy
        );
        let rows = read_profiles(&dir.path().join("analysis"));
        let v = valid(&rows);
        assert!(v.len() >= 12, "{} valid bins", v.len());
        for r in v.iter().filter(|r| r["z_p_d"] > 3.0) {
            let th = deg.to_radians();
            let e = r["phi"] * RHO * G * r["z_p"];
            assert!(
                (r["sigma_zz"] / (e * th.cos()) - 1.0).abs() < 0.03,
                "z_p {}: sigma_zz {} against {}",
                r["z_p_d"],
                r["sigma_zz"],
                e * th.cos()
            );
            assert!(
                (r["tau_xz"] / (e * th.sin()) - 1.0).abs() < 0.03,
                "z_p {}: tau_xz {} against {}",
                r["z_p_d"],
                r["tau_xz"],
                e * th.sin()
            );
            assert!(
                (r["mu"] - th.tan()).abs() < 1e-3,
                "mu {} against tan theta",
                r["mu"]
            );
        }
    }
}

/// Volume fraction of a simple-cubic lattice by exact sphere-slab volumes: pi/6 in bins one
/// sphere thick; in quarter-sphere bins the caps 5 pi/48 and 11 pi/48 in turn.
#[test]
fn phi_of_a_simple_cubic_lattice_is_exact() {
    let nz = 10;
    let (s, _) = flat_bed(16, 4, nz, 2.0, |_, _, _| [0.0; 3]);
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &[s], 0.0, 0.0);
    analyze_run(dir.path(), &opts()).unwrap();
    let rows = read_profiles(&dir.path().join("analysis"));
    let inside: Vec<_> = rows
        .iter()
        .filter(|r| r["z_p_d"] > 0.0 && r["z_p_d"] < nz as f64)
        .collect();
    assert_eq!(inside.len(), nz);
    for r in &inside {
        assert!(
            (r["phi"] / (PI / 6.0) - 1.0).abs() < 1e-5,
            "z_p {}: phi {}",
            r["z_p_d"],
            r["phi"]
        );
    }
    // above the surface: nothing
    for r in rows.iter().filter(|r| r["z_p_d"] < 0.0) {
        assert!(r["phi"].abs() < 1e-6, "phi {} above the surface", r["phi"]);
    }
    let o = AnalyzeOptions {
        bin_thickness: Some(D / 4.0),
        ..opts()
    };
    analyze_run(dir.path(), &o).unwrap();
    let rows = read_profiles(&dir.path().join("analysis"));
    let inside: Vec<_> = rows
        .iter()
        .filter(|r| r["z_p_d"] > 0.0 && r["z_p_d"] < nz as f64)
        .collect();
    assert_eq!(inside.len(), 4 * nz);
    let pattern = [
        5.0 * PI / 48.0,
        11.0 * PI / 48.0,
        11.0 * PI / 48.0,
        5.0 * PI / 48.0,
    ];
    for (k, r) in inside.iter().enumerate() {
        assert!(
            (r["phi"] / pattern[k % 4] - 1.0).abs() < 1e-4,
            "quarter bin {k}: phi {} against {}",
            r["phi"],
            pattern[k % 4]
        );
    }
}

/// A bed with prescribed contact forces (shear and normal, between layers, within layers
/// across the region's ends, against the floor, against a frozen bottom layer listed both
/// ways) and velocity fluctuations: every bin's sigma_zz, tau_xz and sigma_xx equal the sums
/// worked out by hand.
#[test]
fn stress_of_prescribed_contact_forces() {
    let (nx, ny, nz) = (16usize, 4usize, 6usize);
    let (u, wv) = (3.0, 2.0);
    let (mut s, ids) = flat_bed(nx, ny, nz, 2.0, |_, ix, iy| {
        let a = if (ix + iy) % 2 == 0 { 1.0 } else { -1.0 };
        let b = if ix % 2 == 0 { 1.0 } else { -1.0 };
        [a * u, 0.0, b * wv]
    });
    // bottom layer frozen, and at rest
    let bottom = nz - 1;
    for ix in 0..nx {
        for iy in 0..ny {
            let k = (ids[bottom][ix][iy] - 1) as usize;
            s.frozen[k] = true;
            s.v[k] = [0.0; 3];
        }
    }
    let (x0, x1) = (8.0 * D, 12.0 * D); // the default region: centre 10 D, length 4 D
    let vol = (x1 - x0) * D * ny as f64 * D;
    // expected contact sums per layer (slab): [zz, f_x b_z, f_x b_x]
    let mut exp = vec![[0.0f64; 3]; nz];
    let frac_x = |xa: f64, xb: f64| {
        let (lo, hi) = (xa.min(xb), xa.max(xb));
        if hi - lo < 1e-12 {
            return if lo >= x0 && lo < x1 { 1.0 } else { 0.0 };
        }
        ((hi.min(x1) - lo.max(x0)).max(0.0)) / (hi - lo)
    };
    let xc = |ix: usize| (ix as f64 + 0.5) * D;
    for j in 0..nz {
        for ix in 0..nx {
            for iy in 0..ny {
                let a = ids[j][ix][iy];
                let k = (ix + 2 * iy + 3 * j) as f64;
                // between layers j and j + 1 (branch D up)
                if j + 1 < nz {
                    let f = [0.4 * (k * 0.7).sin(), 0.2, 2.0 + 0.3 * k];
                    let fr = frac_x(xc(ix), xc(ix));
                    if j + 1 == bottom {
                        // mobile on frozen: boundary traction, branch D/2 from the centre, all
                        // in layer j's slab; listed with the frozen one first every other time
                        if (ix + iy) % 2 == 0 {
                            add_contact(&mut s, a, Some(ids[j + 1][ix][iy]), f, [0.0, 0.0, D]);
                        } else {
                            add_contact(
                                &mut s,
                                ids[j + 1][ix][iy],
                                Some(a),
                                f.map(|c| -c),
                                [0.0, 0.0, -D],
                            );
                        }
                        exp[j][0] += fr * f[2] * D / 2.0;
                        exp[j][1] += fr * f[0] * D / 2.0;
                    } else {
                        add_contact(&mut s, a, Some(ids[j + 1][ix][iy]), f, [0.0, 0.0, D]);
                        for l in [j, j + 1] {
                            exp[l][0] += 0.5 * fr * f[2] * D;
                            exp[l][1] += 0.5 * fr * f[0] * D;
                        }
                    }
                }
                // within the layer, with the next sphere along x (branch -D along x)
                if ix + 1 < nx && j != bottom {
                    let f = [-1.5 - 0.1 * k, 0.0, 0.25 * (k * 1.3).cos()];
                    add_contact(&mut s, a, Some(ids[j][ix + 1][iy]), f, [-D, 0.0, 0.0]);
                    exp[j][2] += frac_x(xc(ix), xc(ix + 1)) * f[0] * -D;
                }
            }
        }
    }
    // a floor contact under a frozen sphere and one frozen-frozen contact count for nothing
    add_contact(
        &mut s,
        ids[bottom][9][0],
        None,
        [5.0, 0.0, 50.0],
        [0.0, 0.0, D / 2.0],
    );
    add_contact(
        &mut s,
        ids[bottom][9][0],
        Some(ids[bottom][10][0]),
        [-7.0, 0.0, 3.0],
        [-D, 0.0, 0.0],
    );
    // a wall contact (the left wall x = 0 is far outside the region) and one inside: a
    // mobile sphere of layer 2 pressed by a wall point D/2 below it
    add_contact(
        &mut s,
        ids[2][9][1],
        None,
        [0.5, 0.0, 4.0],
        [0.0, 0.0, D / 2.0],
    );
    exp[2][0] += 4.0 * D / 2.0;
    exp[2][1] += 0.5 * D / 2.0;
    // kinetic parts: checkerboards of +-u, +-wv with zero mean in each slab of the region
    let m = mass();
    let n_mobile_in_region_layer = 4.0 * ny as f64;
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &[s], 0.0, 0.0);
    analyze_run(dir.path(), &opts()).unwrap();
    let rows = read_profiles(&dir.path().join("analysis"));
    let layers: Vec<_> = rows
        .iter()
        .filter(|r| r["z_p_d"] > 0.0 && r["z_p_d"] < nz as f64)
        .collect();
    assert_eq!(layers.len(), nz);
    let szz_above = layers[bottom - 1]["sigma_zz"];
    for (j, r) in layers.iter().enumerate() {
        let (kzz, kxx) = if j == bottom {
            (0.0, 0.0)
        } else {
            (
                n_mobile_in_region_layer * m * wv * wv / vol,
                n_mobile_in_region_layer * m * u * u / vol,
            )
        };
        // rotated frame of a flat surface: t = x, n = -z, so tau_xz = -sum f_x b_z / V
        let (szz, txz, sxx) = (
            exp[j][0] / vol + kzz,
            -exp[j][1] / vol,
            exp[j][2] / vol + kxx,
        );
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * b.abs().max(1e-3);
        if j == bottom {
            // the frozen layer: no mobile mass, its contacts are boundary tractions of layer above
            assert!(
                r["sigma_zz"].abs() < 1e-5 * szz_above,
                "frozen layer sigma_zz {}",
                r["sigma_zz"]
            );
            continue;
        }
        assert!(
            close(r["sigma_zz"], szz),
            "layer {j}: sigma_zz {} against {szz}",
            r["sigma_zz"]
        );
        assert!(
            close(r["tau_xz"], txz),
            "layer {j}: tau_xz {} against {txz}",
            r["tau_xz"]
        );
        assert!(
            close(r["sigma_xx"], sxx),
            "layer {j}: sigma_xx {} against {sxx}",
            r["sigma_xx"]
        );
        assert!(
            close(r["kinetic_zz"], kzz),
            "layer {j}: kinetic_zz {} against {kzz}",
            r["kinetic_zz"]
        );
    }
}

/// Standard errors come from independent time blocks: samples alternating between two
/// velocities give the textbook standard error of the block means.
#[test]
fn block_standard_errors() {
    let nz = 8;
    let mut samples = Vec::new();
    for k in 0..8u64 {
        let vx = if k % 2 == 0 { 1.0 } else { 3.0 };
        let (mut s, ids) = flat_bed(16, 4, nz, 2.0, |_, _, _| [vx, 0.0, 0.0]);
        hydrostatic_contacts(&mut s, &ids);
        s.step = 1000 + 100 * k;
        s.time = s.step as f64 * 1e-5;
        samples.push(s);
    }
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &samples, 0.0, 0.0);
    // 8 blocks of one sample: values 1, 3, 1, 3, ...: sd = sqrt(8/7), se = sd / sqrt(8)
    let o = AnalyzeOptions {
        n_blocks: 8,
        ..opts()
    };
    let sum = analyze_run(dir.path(), &o).unwrap();
    assert_eq!(sum.n_samples, 8);
    let rows = read_profiles(&dir.path().join("analysis"));
    let se = (8.0f64 / 7.0).sqrt() / 8.0f64.sqrt();
    for r in valid(&rows) {
        assert!((r["v_xp"] - 2.0).abs() < 1e-5, "mean {}", r["v_xp"]);
        assert!(
            (r["v_xp_se"] / se - 1.0).abs() < 1e-4,
            "se {} against {se}",
            r["v_xp_se"]
        );
    }
    // 4 blocks of two samples each: every block has the same mean, se 0
    let o = AnalyzeOptions {
        n_blocks: 4,
        ..opts()
    };
    analyze_run(dir.path(), &o).unwrap();
    for r in valid(&read_profiles(&dir.path().join("analysis"))) {
        assert!(r["v_xp_se"].abs() < 1e-6, "se {}", r["v_xp_se"]);
    }
}

/// Rates come from the cumulative columns of thermo.csv over the sampling window; a clear
/// error names a broken file and field.
#[test]
fn rates_steadiness_and_errors() {
    let (mut s, ids) = flat_bed(16, 4, 6, 2.0, |_, _, _| [0.0; 3]);
    hydrostatic_contacts(&mut s, &ids);
    let mut s2 = s.clone();
    s2.step = 5000;
    s2.time = 0.05;
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path(), &[s.clone(), s2.clone()], 20.0, 19.5);
    let sum = analyze_run(dir.path(), &opts()).unwrap();
    assert!(
        (sum.inflow_g_per_s - 20.0).abs() < 1e-9 && (sum.outflow_g_per_s - 19.5).abs() < 1e-9,
        "{} {}",
        sum.inflow_g_per_s,
        sum.outflow_g_per_s
    );
    assert!(sum.steady);
    write_run(dir.path(), &[s, s2], 20.0, 15.0);
    assert!(!analyze_run(dir.path(), &opts()).unwrap().steady);
    std::fs::write(
        dir.path().join("run_info.json"),
        r#"{"name": "x", "units": "furlongs"}"#,
    )
    .unwrap();
    let e = format!("{:#}", analyze_run(dir.path(), &opts()).unwrap_err());
    assert!(e.contains("run_info.json") && e.contains("units"), "{e}");
    std::fs::write(
        dir.path().join("run_info.json"),
        r#"{"name": "x", "units": "cgs"}"#,
    )
    .unwrap();
    let thermo = std::fs::read_to_string(dir.path().join("thermo.csv")).unwrap();
    std::fs::write(
        dir.path().join("thermo.csv"),
        thermo.replacen(",sample,0.", ",sample,zero", 1),
    )
    .unwrap();
    let e = format!("{:#}", analyze_run(dir.path(), &opts()).unwrap_err());
    assert!(
        e.contains("thermo.csv line 3") && e.contains("inserted_mass"),
        "{e}"
    );
    std::fs::remove_file(dir.path().join("thermo.csv")).unwrap();
    let s = analyze_run(dir.path(), &opts()).unwrap();
    assert!(
        s.inflow_g_per_s.is_nan() && !s.steady,
        "no thermo.csv, no rates"
    );
    std::fs::write(
        dir.path().join("samples").join("sample.000000009999.bin"),
        b"TALUSSMPxx",
    )
    .unwrap();
    let e = format!("{:#}", analyze_run(dir.path(), &opts()).unwrap_err());
    assert!(e.contains("sample.000000009999.bin"), "{e}");
}
