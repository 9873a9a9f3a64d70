//! Training from the beam oracle's demonstrations, as a user runs it.

use crate::cli::SMALL_PRESET;
use crate::{run, write};

#[test]
fn training_from_demonstrations_is_deterministic_whatever_the_threads() {
    // The demonstrations are flown on every core and put back in episode
    // order: one thread or two, the same weights bit for bit.
    let d = tempfile::tempdir().unwrap();
    let demo = SMALL_PRESET.replacen(
        r#""n_step":3}"#,
        r#""n_step":3,"demo":{"episodes":3,"beam_width":4,"pretrain_updates":40,"fraction":0.25,"margin":0.8,"weight":1.0}}"#,
        1,
    );
    assert_ne!(demo, SMALL_PRESET);
    let preset = write(d.path(), "demo.json", &demo);
    let go = |name: &str, threads: &str| {
        let out = d.path().join(format!("{name}.safetensors"));
        let mut c = crate::bin();
        c.args([
            "train",
            "--preset",
            preset.to_str().unwrap(),
            "--episodes",
            "1",
        ])
        .args([
            "--seed",
            "5",
            "--jobs",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]);
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let b = std::fs::read(&out).unwrap();
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        b[8 + n..].to_vec()
    };
    assert_eq!(go("one", "1"), go("two", "2"));
    let bad = write(
        d.path(),
        "bad.json",
        &demo.replacen(r#""fraction":0.25"#, r#""fraction":1.5"#, 1),
    );
    run(&[
        "train",
        "--preset",
        bad.to_str().unwrap(),
        "--episodes",
        "1",
    ])
    .fails_with(2)
    .stderr_has("dqn.demo.fraction")
    .stderr_has("must be in [0, 1]");
}
