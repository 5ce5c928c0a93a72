//! Regression of engine and analysis together: a fresh run of the tiny heap must end with
//! the committed state checksum and its analysis give the committed numbers, and the
//! analysis of the committed samples of a real heap run (crates/talus-analysis/tests/data/
//! heap-quick-4) the committed summary. `tools/make_regression_data.sh` wrote the expected
//! values; a change meant to alter results reruns it and says so.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn expected() -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(root().join("tests/data/regression/expected.json")).unwrap(),
    )
    .unwrap()
}

fn talus(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_talus"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "talus {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Every number of `got` equals `want` to 1e-12 relative (nulls, written for NaN, alike).
fn same(path: &str, got: &Value, want: &Value) {
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => {
            assert_eq!(
                g.keys().collect::<Vec<_>>(),
                w.keys().collect::<Vec<_>>(),
                "{path}: keys"
            );
            for (k, v) in w {
                same(&format!("{path}.{k}"), &g[k], v);
            }
        }
        (Value::Number(g), Value::Number(w)) => {
            let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
            assert!(
                (g - w).abs() <= 1e-12 * w.abs().max(1e-300),
                "{path}: {g} against the committed {w}"
            );
        }
        _ => assert_eq!(got, want, "{path}"),
    }
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("analysis/summary.json")).unwrap())
        .unwrap()
}

#[test]
fn the_tiny_heap_and_its_analysis_give_the_committed_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("tiny");
    let scenario = root().join("tests/data/scenarios/tiny-heap.toml");
    let out = talus(&[
        "run",
        scenario.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    let sum = out
        .lines()
        .find_map(|l| l.strip_prefix("state checksum: "))
        .unwrap();
    let want = expected();
    assert_eq!(
        sum,
        want["tiny_heap_checksum"].as_str().unwrap(),
        "the engine's results changed"
    );
    talus(&["analyze", run.to_str().unwrap(), "--no-figures"]);
    same(
        "tiny_heap_summary",
        &summary(&run),
        &want["tiny_heap_summary"],
    );
}

#[test]
fn the_committed_heap_samples_give_the_committed_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let run = root().join("crates/talus-analysis/tests/data/heap-quick-4");
    let out = tmp.path().join("analysis");
    talus(&[
        "analyze",
        run.to_str().unwrap(),
        "--no-figures",
        "--out",
        out.to_str().unwrap(),
    ]);
    let got: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    same(
        "heap_quick_4_summary",
        &got,
        &expected()["heap_quick_4_summary"],
    );
}
