//! The held-out benchmark's committed oracle cache holds what the oracle
//! computes: a formation's entries are computed again from nothing, with
//! the benchmark's settings, and must match to the bit.

use std::path::{Path, PathBuf};

use crate::run;

fn cache_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results/heldout/oracle-cache")
}

/// (file name, formation, vehicles) of every committed cache file.
fn committed() -> Vec<(String, String, usize)> {
    let mut out = vec![];
    for e in std::fs::read_dir(cache_dir()).expect("the committed oracle cache") {
        let p = e.unwrap().path();
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let n = (j["entries"].as_object().unwrap().values())
            .map(|v| v["vehicle_returns"].as_array().unwrap().len())
            .max()
            .unwrap_or(0);
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        out.push((name, j["formation"].as_str().unwrap().to_string(), n));
    }
    out.sort();
    out
}

#[test]
fn the_committed_oracle_cache_holds_what_the_oracle_computes() {
    let all = committed();
    // The benchmark's 120 formations, each under its own key.
    assert_eq!(all.len(), 120, "{} cache files", all.len());
    // The smallest formation, for the test's time.
    let (file, formation, _) = all.iter().min_by_key(|c| (c.2, c.0.clone())).unwrap();
    let d = tempfile::tempdir().unwrap();
    let fresh = d.path().join("cache");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    run(&[
        "eval",
        "--set",
        "gen:all:9100:120",
        "--formation",
        formation,
        "--seeds",
        "2",
        "--config",
        root.join("config/heldout.toml").to_str().unwrap(),
        "--policy",
        "random,oracle",
        "--oracle-cache",
        fresh.to_str().unwrap(),
        "--no-plots",
        "--out",
        d.path().join("out").to_str().unwrap(),
    ])
    .ok();
    let read = |p: PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
    };
    let (a, b) = (read(cache_dir().join(file)), read(fresh.join(file)));
    assert_eq!(a["entries"], b["entries"], "{formation}: {file}");
    assert!(a["entries"].as_object().unwrap().len() >= 6, "{a}");
}
