//! Ensemble models: `train --members K` trains K networks side by side into
//! one model file, each member exactly the lone run of its own seed, and
//! the model's agents decide as `eval --policy A+B` over those lone runs.

use super::*;
use crate::cli::SMALL_PRESET;

/// The file's JSON header and its tensor bytes by name.
fn tensors(p: &Path) -> (serde_json::Value, Vec<(String, Vec<u8>)>) {
    let b = std::fs::read(p).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&b[8..8 + n]).unwrap();
    let data = &b[8 + n..];
    let mut out: Vec<(String, Vec<u8>)> = header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (s, e) = (o[0].as_u64().unwrap(), o[1].as_u64().unwrap());
            (k.clone(), data[s as usize..e as usize].to_vec())
        })
        .collect();
    out.sort();
    (header, out)
}

#[test]
fn members_train_as_their_lone_seeds_and_the_model_decides_by_their_sum() {
    let d = tempfile::tempdir().unwrap();
    let preset = write(d.path(), "small.json", SMALL_PRESET);
    let lone3 = train_small(d.path(), &preset, "lone3", "3", &[]);
    let lone4 = train_small(d.path(), &preset, "lone4", "4", &[]);
    let ckpt = d.path().join("ens-ckpt");
    let ens = train_small(
        d.path(),
        &preset,
        "ens",
        "3",
        &["--members", "2", "--checkpoints", ckpt.to_str().unwrap()],
    );
    let (header, ens_t) = tensors(&ens);
    assert_eq!(header["__metadata__"]["members"], "2");
    assert_eq!(header["__metadata__"]["seed"], "3");
    // Member 0 where a reader of one network looks, bit for bit the lone
    // seed-3 run; member 1 under `members.1.`, the lone seed-4 run.
    let (_, t3) = tensors(&lone3);
    let (_, t4) = tensors(&lone4);
    let first: Vec<_> = ens_t
        .iter()
        .filter(|(k, _)| k.starts_with("layers."))
        .cloned()
        .collect();
    let second: Vec<_> = ens_t
        .iter()
        .filter_map(|(k, v)| Some((k.strip_prefix("members.1.")?.to_string(), v.clone())))
        .collect();
    assert_eq!(ens_t.len(), 2 * t3.len(), "{:?}", header);
    assert!(first == t3, "member 0 is not the lone seed-3 network");
    assert!(second == t4, "member 1 is not the lone seed-4 network");
    assert!(t3 != t4, "two seeds trained the same network");
    // Each member has its own curve and checkpoints; the summary lists both.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ens.with_extension("json")).unwrap())
            .unwrap();
    let seeds: Vec<_> = summary["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [3, 4]);
    for p in [
        d.path().join("ens.csv"),
        d.path().join("ens-member1.csv"),
        d.path().join("ens-member1.png"),
        ckpt.join("member-0").join("episode-00004.safetensors"),
        ckpt.join("member-1").join("episode-00004.safetensors"),
    ] {
        assert!(p.exists(), "{} missing", p.display());
    }
    // Its curve is the lone run's, wall times aside.
    let curve = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(5);
                f.join(",")
            })
            .collect()
    };
    assert_eq!(
        curve(&d.path().join("ens-member1.csv")),
        curve(&lone4.with_extension("csv"))
    );
    // The ensemble model flies as the two lone models summed, and not as
    // member 0 alone (on these formations the two differ).
    let out = d.path().join("ev");
    let policies = format!(
        "{}@greedy,{}+{}@greedy,{}@greedy",
        ens.display(),
        lone3.display(),
        lone4.display(),
        lone3.display()
    );
    run(&[
        "eval",
        "--policy",
        &policies,
        "--seeds",
        "1",
        "--set",
        "gen:all:5:6",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ])
    .ok();
    let csv = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    let returns = |label: &str| -> Vec<String> {
        csv.lines()
            .filter(|l| l.contains(label))
            .map(|l| l.split(',').nth(6).unwrap_or_default().to_string())
            .collect()
    };
    let summed = returns(",small (ensemble lone3+lone4),");
    assert_eq!(summed.len(), 6, "{csv}");
    assert_eq!(returns(",small (ens),"), summed, "{csv}");
    assert_ne!(returns(",small (lone3),"), summed, "{csv}");
}

#[test]
fn a_member_count_out_of_range_is_refused() {
    for k in ["0", "17"] {
        run(&["train", "--members", k, "--episodes", "1"])
            .fails_with(2)
            .stderr_has("--members");
    }
}
