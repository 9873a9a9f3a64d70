//! The shell scripts the README tells a user to run, and CI's entry point,
//! are at least valid bash: a syntax error would only show on the day a
//! user runs the script, since most of them are too slow for the test run.

use std::path::PathBuf;
use std::process::Command;

fn scripts() -> Vec<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut out: Vec<PathBuf> = std::fs::read_dir(root.join("scripts"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "sh"))
        .collect();
    out.push(root.join(".ci/run"));
    out.sort();
    out
}

#[test]
fn every_script_parses_as_bash() {
    let all = scripts();
    assert!(all.len() > 5, "{all:?}");
    let mut bad = vec![];
    for s in &all {
        let out = Command::new("bash").arg("-n").arg(s).output().unwrap();
        if !out.status.success() {
            bad.push(format!(
                "{}: {}",
                s.display(),
                String::from_utf8_lossy(&out.stderr)
            ));
        }
    }
    assert!(
        bad.is_empty(),
        "scripts that do not parse:\n{}",
        bad.join("\n")
    );
}
