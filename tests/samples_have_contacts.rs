//! Regression: the analysis samples of a run carry the contact list (a change of the
//! neighbour-row layout once made `Simulation::contacts` return nothing, which only showed
//! as absurd stresses in the analysis). Every contact of a sample must be a real one (the
//! two spheres overlap), and on average the normal force pushes the first away from the
//! second (a damped contact may pull briefly as it opens).

use std::path::PathBuf;
use talus_formats::samples::{list_samples, Sample};

#[test]
fn samples_hold_the_contacts_of_the_state() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/scenarios/tiny-heap.toml");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_talus"))
        .args([
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .status()
        .unwrap();
    assert!(st.success());
    let files = list_samples(&out).unwrap();
    assert_eq!(files.len(), 4);
    let mut total = 0;
    let mut normal_sum = 0.0f64;
    for f in files {
        let s = Sample::read(&f).unwrap();
        let index: std::collections::HashMap<u32, usize> =
            s.id.iter().enumerate().map(|(k, &id)| (id, k)).collect();
        for c in 0..s.contact_a.len() {
            let b = s.contact_branch[c];
            let f = s.contact_force[c];
            let dist = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
            let ra = s.radius[index[&s.contact_a[c]]];
            let reach = if s.contact_b[c] == u32::MAX {
                ra
            } else {
                ra + s.radius[index[&s.contact_b[c]]]
            };
            assert!(
                dist < reach * 1.0001,
                "contact {c} of {}: not touching",
                f.len()
            );
            // the normal force on a along the branch (towards a): positive when repulsive
            normal_sum += ((f[0] * b[0] + f[1] * b[1] + f[2] * b[2]) / dist) as f64;
        }
        total += s.contact_a.len();
    }
    assert!(total > 20, "only {total} contacts in four samples");
    assert!(normal_sum > 0.0, "contacts pull on average: {normal_sum}");
}
