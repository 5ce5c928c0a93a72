//! The scalar, AVX2 and AVX-512 register kernels give the same bits: `talus bench heap`
//! (the flowing heap benchmark, 35,506 spheres) run under each of the switches that pick a
//! lower level ends with one state checksum. On a CPU without AVX-512 (or AVX2) the
//! higher levels fall back, and the test then compares what the CPU has.

use std::process::Command;

fn checksum(envs: &[(&str, &str)]) -> String {
    let mut c = Command::new(env!("CARGO_BIN_EXE_talus"));
    c.args(["--threads", "2", "bench", "heap", "--steps", "60"]);
    for (k, v) in envs {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout).to_string();
    s.lines()
        .find_map(|l| l.strip_prefix("state checksum: "))
        .unwrap_or_else(|| panic!("no checksum in {s}"))
        .to_string()
}

#[test]
fn every_vector_level_gives_the_same_state() {
    let best = checksum(&[]);
    let avx2 = checksum(&[("TALUS_NO_AVX512", "1")]);
    let scalar = checksum(&[("TALUS_SCALAR", "1")]);
    assert_eq!(best, avx2, "AVX-512 registers against AVX2");
    assert_eq!(best, scalar, "vector against scalar");
}
