//! `talus bench heap --check lammps|relative`: both rebuild rules run the benchmark to the
//! same physics (kinetic energies agree to the digits chaos allows over 200 steps), the
//! relative rule with fewer builds, and the report names its builds, checks and
//! pair-loop threads (lines other tools read).

use std::process::Command;

/// The standard output of `talus` with `args`, which must succeed.
fn talus(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_talus"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn bench(check: &str) -> String {
    talus(&[
        "--threads",
        "2",
        "bench",
        "heap",
        "--steps",
        "200",
        "--check",
        check,
    ])
}

fn field<'a>(report: &'a str, prefix: &str) -> &'a str {
    report
        .lines()
        .find_map(|l| l.strip_prefix(prefix))
        .unwrap_or_else(|| panic!("no '{prefix}' in {report}"))
}

/// The text of `line` after the first `start`, up to the next `end`.
fn between<'a>(line: &'a str, start: &str, end: &str) -> &'a str {
    let rest = line
        .split_once(start)
        .unwrap_or_else(|| panic!("no '{start}' in: {line}"))
        .1;
    rest.split_once(end)
        .unwrap_or_else(|| panic!("no '{end}' after '{start}' in: {line}"))
        .0
}

/// The whitespace-separated numbers of `s`.
fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|v| v.parse().unwrap()).collect()
}

fn number(s: &str) -> f64 {
    s.split(|c: char| c == ';' || c == ',' || c.is_whitespace())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn both_rules_give_the_same_physics() {
    let (lammps, relative) = (bench("lammps"), bench("relative"));
    let builds = |r: &str| number(field(r, "neighbour builds: "));
    let checks = |r: &str| number(field(r, "neighbour checks (relative rule): "));
    let ke = |r: &str| number(field(r, "mobile kinetic energy: "));
    assert!(
        builds(&relative) < builds(&lammps),
        "{} builds against {}",
        builds(&relative),
        builds(&lammps)
    );
    assert_eq!(checks(&lammps), 0.0);
    assert!(checks(&relative) > 0.0);
    // every failed check is a build (nothing else forces one here), counted by its cause
    let kept = number(
        field(&relative, "neighbour checks (relative rule): ")
            .split(", ")
            .nth(1)
            .unwrap(),
    );
    let causes: Vec<f64> = field(&relative, "failed checks: ")
        .split("; ")
        .next()
        .unwrap()
        .split(", ")
        .map(number)
        .collect();
    assert_eq!(causes.len(), 2);
    assert_eq!(checks(&relative) - kept, builds(&relative));
    assert_eq!(causes[0] + causes[1], builds(&relative));
    let movers = field(&relative, "failed checks: ");
    let tested = number(movers.split("movers tested: ").nth(1).unwrap());
    let searched = number(movers.split("searched: ").nth(1).unwrap());
    let apart = number(movers.split("known apart: ").nth(1).unwrap());
    assert!(tested > 0.0 && searched > 0.0 && apart > 0.0, "{movers}");
    let (a, b) = (ke(&lammps), ke(&relative));
    assert!((a - b).abs() < 1e-9 * a, "kinetic energy {a} against {b}");
    field(&relative, "state checksum: ");
    // the pair loop's threads: its seconds (within the steps'), then each of the two
    // workers' busy share and kernel time a pair
    let line = field(&relative, "pair loop threads: ");
    let steps_s = number(field(&relative, "setup: ").split("steps: ").nth(1).unwrap());
    let loop_s = number(line);
    assert!(loop_s > 0.0 && loop_s <= steps_s, "{line}");
    let busy: Vec<f64> = between(line, "busy ", ";")
        .split_whitespace()
        .map(|b| b.strip_suffix('%').unwrap().parse().unwrap())
        .collect();
    let ns = numbers(between(line, "kernels ", " ns a pair"));
    assert!(busy.len() == 2 && ns.len() == 2, "{line}");
    assert!(busy.iter().all(|&b| b > 0.0 && b <= 100.1), "{line}");
    assert!(ns.iter().all(|&v| v > 0.0 && v.is_finite()), "{line}");
    let together: f64 = between(line, "(together ", ")").parse().unwrap();
    assert!(
        together >= ns[0].min(ns[1]) * 0.999 && together <= ns[0].max(ns[1]) * 1.001,
        "{line}"
    );
    assert!(line.ends_with(" contacts a pair"), "{line}");
    let touching = numbers(between(line, "); ", " contacts a pair"));
    assert!(touching.len() == 2, "{line}");
    assert!(touching.iter().all(|&v| v > 0.0 && v < 1.0), "{line}");
}

/// `talus bench cores` reports a positive, finite throughput ratio per kind of loop, in
/// the lines it documents (no bound on the ratios: they measure the machine).
#[test]
fn core_scaling_report() {
    let report = talus(&["--threads", "2", "bench", "cores"]);
    assert!(report.starts_with("talus bench cores: 2 threads at once against one"));
    for name in [
        "scalar dependent multiply-add: ",
        "memory stream (sum of 256 MB per thread): ",
    ] {
        let r = field(&report, name);
        let x: f64 = r.strip_suffix('x').unwrap().parse().unwrap();
        assert!(x.is_finite() && x > 0.0, "{name}{r}");
    }
}
