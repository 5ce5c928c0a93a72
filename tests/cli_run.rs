//! `talus run` on real files: run directories, refusal to overwrite, stop and resume,
//! kill -9 and resume, Ctrl-C, blow-ups and bad scenarios. The scenario is
//! `tests/data/scenarios/tiny-heap.toml` (a few hundred spheres, 6000 steps).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn talus() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_talus"));
    c.env("RUST_BACKTRACE", "0");
    c
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn tiny() -> PathBuf {
    data("scenarios/tiny-heap.toml")
}

fn checksum(out: &Output) -> String {
    let s = String::from_utf8_lossy(&out.stdout);
    s.lines()
        .rev()
        .find_map(|l| l.strip_prefix("state checksum: "))
        .unwrap_or_else(|| panic!("no checksum in {s}"))
        .to_string()
}

fn run_ok(args: &[&str]) -> Output {
    let out = talus().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "talus {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn a_run_writes_its_directory_and_ends_with_a_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = run_ok(&["run", p(&tiny()), "--out", p(&out), "--no-progress"]);
    assert_eq!(checksum(&o).len(), 16);
    for f in [
        "scenario.toml",
        "resolved.json",
        "log.txt",
        "thermo.csv",
        "run_info.json",
        "final.data",
        "particles.pvd",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let thermo = std::fs::read_to_string(out.join("thermo.csv")).unwrap();
    assert_eq!(
        thermo.lines().count(),
        1 + 12,
        "header and a row every 500 steps"
    );
    assert!(thermo
        .lines()
        .next()
        .unwrap()
        .contains("inflow_rate_g_per_s"));
    assert_eq!(std::fs::read_dir(out.join("samples")).unwrap().count(), 4);
    assert_eq!(
        std::fs::read_dir(out.join("checkpoints")).unwrap().count(),
        3,
        "keep_checkpoints = 3"
    );
    let dumps: Vec<_> = std::fs::read_dir(out.join("dumps")).unwrap().collect();
    assert_eq!(dumps.len(), 2);
    // the dump is LAMMPS dump text with all particles
    let frames =
        talus_formats::lammps::read_dump(&out.join("dumps/dump.000000006000.txt")).unwrap();
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run_info.json")).unwrap()).unwrap();
    assert_eq!(
        frames[0].rows.len() as u64,
        info["particles"].as_u64().unwrap()
    );
    assert_eq!(info["checksum"].as_str().unwrap(), checksum(&o));
    // the final data file reads back
    let d = talus_formats::lammps::LammpsData::read(&out.join("final.data")).unwrap();
    assert_eq!(d.atoms.len(), frames[0].rows.len());
}

#[test]
fn an_existing_run_is_not_overwritten_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&out),
        "--stop-after-steps",
        "500",
        "--quiet",
    ]);
    let before = std::fs::read(out.join("thermo.csv")).unwrap();
    let o = talus()
        .args(["run", p(&tiny()), "--out", p(&out), "--quiet"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("run directory exists; continue it with --resume or replace it with --force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(out.join("thermo.csv")).unwrap(),
        before,
        "nothing was touched"
    );
    run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&out),
        "--force",
        "--stop-after-steps",
        "1000",
        "--quiet",
    ]);
    let thermo = std::fs::read_to_string(out.join("thermo.csv")).unwrap();
    assert_eq!(thermo.lines().count(), 3, "a fresh run with --force");
    // a directory that is not a run is never replaced
    let other = dir.path().join("precious");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep me").unwrap();
    let o = talus()
        .args(["run", p(&tiny()), "--out", p(&other), "--force", "--quiet"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(other.join("notes.txt").exists());
}

#[test]
fn stop_and_resume_ends_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let whole = run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&dir.path().join("whole")),
        "--quiet",
    ]);
    let part = dir.path().join("part");
    let o = run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&part),
        "--stop-after-steps",
        "2300",
        "--quiet",
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("stopped at step 2300"));
    let o = run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&part),
        "--resume",
        "--stop-after-steps",
        "4700",
        "--quiet",
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("stopped at step 4700"));
    let done = run_ok(&["run", p(&tiny()), "--out", p(&part), "--resume", "--quiet"]);
    assert_eq!(checksum(&whole), checksum(&done));
    // every deterministic output is the same file
    let cols = |path: &Path| -> Vec<String> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(15).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(
        cols(&dir.path().join("whole/thermo.csv")),
        cols(&part.join("thermo.csv"))
    );
    for f in [
        "samples/sample.000000005500.bin",
        "dumps/dump.000000006000.txt",
        "final.data",
    ] {
        assert_eq!(
            std::fs::read(dir.path().join("whole").join(f)).unwrap(),
            std::fs::read(part.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn kill_9_then_resume_ends_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let whole = run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&dir.path().join("whole")),
        "--quiet",
    ]);
    let part = dir.path().join("part");
    // a slower copy of the scenario (checkpoint every 100 steps) killed at a random moment
    for attempt in 0..3u64 {
        let _ = std::fs::remove_dir_all(&part);
        let mut child = talus()
            .args([
                "run",
                p(&tiny()),
                "--out",
                p(&part),
                "--checkpoint-every-steps",
                "100",
                "--quiet",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let start = Instant::now();
        // wait until a few checkpoints exist, then kill without warning
        let wanted = 3 + attempt as usize;
        loop {
            let n = std::fs::read_dir(part.join("checkpoints"))
                .map(|d| d.count())
                .unwrap_or(0);
            if n >= wanted.min(3) || start.elapsed() > Duration::from_secs(60) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(7 * attempt));
        let _ = child.kill();
        let status = child.wait().unwrap();
        if status.success() {
            continue; // it finished before the kill; try again
        }
        let done = run_ok(&["run", p(&tiny()), "--out", p(&part), "--resume", "--quiet"]);
        assert_eq!(checksum(&whole), checksum(&done), "attempt {attempt}");
        return;
    }
    panic!("the run always finished before it could be killed");
}

#[cfg(unix)]
#[test]
fn ctrl_c_writes_a_checkpoint_and_exits_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let whole = run_ok(&[
        "run",
        p(&tiny()),
        "--out",
        p(&dir.path().join("whole")),
        "--quiet",
    ]);
    let part = dir.path().join("part");
    let child = talus()
        .args([
            "run",
            p(&tiny()),
            "--out",
            p(&part),
            "--checkpoint-every-steps",
            "100000",
            "--quiet",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !part.join("thermo.csv").exists()
        || std::fs::read_to_string(part.join("thermo.csv"))
            .unwrap()
            .lines()
            .count()
            < 3
    {
        assert!(start.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(2));
    }
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    if out.status.code() == Some(0) {
        return; // finished before the signal arrived: nothing to test this time
    }
    assert_eq!(out.status.code(), Some(130));
    assert!(String::from_utf8_lossy(&out.stdout).contains("interrupted at step"));
    let done = run_ok(&["run", p(&tiny()), "--out", p(&part), "--resume", "--quiet"]);
    assert_eq!(checksum(&whole), checksum(&done));
}

#[test]
fn a_bad_scenario_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(tiny())
        .unwrap()
        .replace("hi = [0.5, 0.4, 1.9]", "hi = [0.5, 0.4, 2.5]")
        .replace("density = 2.5", "density = -2.5");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text).unwrap();
    let out = dir.path().join("run");
    let o = talus()
        .args(["run", p(&bad), "--out", p(&out)])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml:21:1: materials[0].density: must be a positive number (got -2.5)"),
        "{err}"
    );
    assert!(
        err.contains(
            "bad.toml:39:1: inserters[0].region: the region lies outside the box on axis z"
        ),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}

#[test]
fn a_blow_up_stops_with_a_diagnosis_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    // two spheres meeting head-on at 40 m/s: within a few steps they overlap by more than
    // half a diameter
    let data = "blow-up test\n\n2 atoms\n1 atom types\n\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # sphere\n\n1 1 0.1 2.5 0.4 0.5 0.5\n2 1 0.1 2.5 0.6 0.5 0.5\n\nVelocities\n\n1 2000 0 0 0 0 0\n2 -2000 0 0 0 0 0\n";
    std::fs::write(dir.path().join("two.data"), data).unwrap();
    let scenario = r#"
units = "cgs"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
[time]
dt = 1e-5
gravity = [0.0, 0.0, 0.0]
[[materials]]
name = "glass"
density = 2.5
[laws.default]
model = "hertz_history"
kn = 2.57e6
gamma_n = 5000.0
mu = 0.5
[particles]
data_file = "two.data"
[[stages]]
name = "only"
max_steps = 100
"#;
    std::fs::write(dir.path().join("s.toml"), scenario).unwrap();
    let out = dir.path().join("run");
    let o = talus()
        .args([
            "run",
            p(&dir.path().join("s.toml")),
            "--out",
            p(&out),
            "--quiet",
            "--checkpoint-every-steps",
            "1",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    let step: u64 = err
        .split("blow-up at step ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(
        err.contains("diameters (limit 0.5) (particle ids [1, 2])"),
        "{err}"
    );
    assert!(out.join("blowup.txt").exists() && out.join("blowup.dump").exists());
    // the checkpoints stop at the last good step
    let mut ckpts: Vec<String> = std::fs::read_dir(out.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    ckpts.sort();
    assert_eq!(ckpts.last().unwrap(), &format!("ckpt.{:012}.bin", step - 1));
}

#[test]
fn side_walls_replace_the_periodic_width() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(tiny())
        .unwrap()
        .replace("open = [\"x_hi\"]", "open = [\"x_hi\"]\nside_walls = true")
        .replace("max_steps = 4000", "max_steps = 1500")
        .replace("max_steps = 2000", "max_steps = 500");
    let s = dir.path().join("walls.toml");
    std::fs::write(&s, text).unwrap();
    let out = dir.path().join("run");
    run_ok(&["run", p(&s), "--out", p(&out), "--quiet"]);
    let resolved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("resolved.json")).unwrap()).unwrap();
    assert_eq!(
        resolved["domain"]["periodic"],
        serde_json::json!([false, false, false])
    );
    assert_eq!(resolved["domain"]["walls"].as_array().unwrap().len(), 4);
    // nobody got through the side walls
    let frames = talus_formats::lammps::read_dump(&out.join("dumps/dump.000000000000.txt")).ok();
    let _ = frames;
    let d = talus_formats::lammps::LammpsData::read(&out.join("final.data")).unwrap();
    assert!(d.atoms.iter().all(|a| a.x[1] > 0.0 && a.x[1] < 0.4));
}
