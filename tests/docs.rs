//! Docs that stay true: every repository path named in ARCHITECTURE.md exists, and every
//! preset in examples/ validates.

use std::path::Path;

#[test]
fn architecture_names_only_existing_paths() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let mut checked = 0;
    for chunk in text.split('`').skip(1).step_by(2) {
        let looks_like_path = (chunk.starts_with("src/")
            || chunk.starts_with("crates/")
            || chunk.starts_with("tests/")
            || chunk.starts_with("docs/")
            || chunk.starts_with("examples/"))
            && !chunk.contains('<')
            && !chunk.contains(' ');
        if looks_like_path {
            assert!(
                root.join(chunk).exists(),
                "ARCHITECTURE.md names {chunk}, which does not exist"
            );
            checked += 1;
        }
    }
    assert!(checked > 15, "only {checked} paths found");
}

#[test]
fn every_preset_validates() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for e in std::fs::read_dir(root.join("examples")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            talus::scenario::load(&p).unwrap_or_else(|err| panic!("{}: {err}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 10, "{n} presets");
}
