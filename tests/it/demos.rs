//! Training from the beam oracle's demonstrations, as a user runs it.

use std::path::Path;

use crate::cli::SMALL_PRESET;
use crate::{run, write};

/// The small preset with these demonstration settings.
fn with_demo(demo: &str) -> String {
    let p = SMALL_PRESET.replacen(
        r#""n_step":3}"#,
        &format!(r#""n_step":3,"demo":{demo}}}"#),
        1,
    );
    assert_ne!(p, SMALL_PRESET);
    p
}

/// Trains `episodes` with seed 5 on `threads` threads: the model file's
/// tensor bytes (its metadata, which names the command, left out) and the log.
fn train(preset: &Path, out: &Path, episodes: &str, threads: &str) -> (Vec<u8>, String) {
    let mut c = crate::bin();
    c.args(["train", "--preset", preset.to_str().unwrap()])
        .args(["--episodes", episodes, "--seed", "5", "--jobs", threads])
        .args(["--out", out.to_str().unwrap()]);
    let o = c.output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{log}");
    let b = std::fs::read(out).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    (b[8 + n..].to_vec(), log)
}

/// Three episodes with `preset` into `dir/name.safetensors` (see [`train`]).
fn three_episodes(dir: &Path, preset: &Path, name: &str, threads: &str) -> (Vec<u8>, String) {
    train(
        preset,
        &dir.join(format!("{name}.safetensors")),
        "3",
        threads,
    )
}

/// A preset with `from` replaced by `to` is refused with exit 2, the
/// message saying each of `says`.
fn refused(dir: &Path, preset: &str, from: &str, to: &str, says: &[&str]) {
    let bad = write(dir, "bad.json", &preset.replacen(from, to, 1));
    let mut r = run(&[
        "train",
        "--preset",
        bad.to_str().unwrap(),
        "--episodes",
        "1",
    ])
    .fails_with(2);
    for s in says {
        r = r.stderr_has(s);
    }
}

#[test]
fn training_from_demonstrations_is_deterministic_whatever_the_threads() {
    // The demonstrations are flown on every core and put back in episode
    // order: one thread or two, the same weights bit for bit.
    let d = tempfile::tempdir().unwrap();
    let demo = with_demo(
        r#"{"episodes":3,"beam_width":4,"pretrain_updates":40,"fraction":0.25,"margin":0.8,"weight":1.0}"#,
    );
    let preset = write(d.path(), "demo.json", &demo);
    let go = |name: &str, threads: &str| {
        train(
            &preset,
            &d.path().join(format!("{name}.safetensors")),
            "1",
            threads,
        )
        .0
    };
    assert_eq!(go("one", "1"), go("two", "2"));
    refused(
        d.path(),
        &demo,
        r#""fraction":0.25"#,
        r#""fraction":1.5"#,
        &["dqn.demo.fraction", "must be in [0, 1]"],
    );
    refused(
        d.path(),
        &demo,
        r#""weight":1.0}"#,
        r#""weight":1.0,"infeasible_weight":0}"#,
        &["dqn.demo.infeasible_weight", "must be a number > 0"],
    );
}

#[test]
fn learner_rollin_rounds_add_demonstrations_and_stay_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let demo = with_demo(
        r#"{"episodes":2,"beam_width":4,"pretrain_updates":40,"fraction":0.25,"margin":0.8,"weight":1.0,"rollin_every":1,"rollin_episodes":2}"#,
    );
    let preset = write(d.path(), "rollin.json", &demo);
    let plain = write(
        d.path(),
        "plain.json",
        &demo.replacen(r#""rollin_every":1"#, r#""rollin_every":0"#, 1),
    );
    let go =
        |preset: &Path, name: &str, threads: &str| three_episodes(d.path(), preset, name, threads);
    let (one, log) = go(&preset, "one", "1");
    let (two, _) = go(&preset, "two", "2");
    assert_eq!(one, two, "the same weights whatever the threads");
    // A round after episodes 1 and 2, none after the last.
    assert_eq!(log.matches("learner roll-in").count(), 2, "{log}");
    // Each round hands over part-way through: fewer transitions than the
    // expert's two whole episodes, but some.
    let held: Vec<usize> = log
        .lines()
        .filter(|l| l.contains("learner roll-in"))
        .filter_map(|l| {
            l.split("added=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .collect();
    let first: usize = log
        .lines()
        .find(|l| l.contains("pre-trained on demonstrations"))
        .and_then(|l| {
            l.split("transitions=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .expect("the first demonstrations are logged");
    assert_eq!(held.len(), 2);
    assert!(
        held.iter().all(|&n| n > 0 && n < first),
        "{held:?} vs {first}"
    );
    let (without, _) = go(&plain, "plain", "1");
    assert_ne!(one, without, "the rounds changed what was learned");
    refused(
        d.path(),
        &demo,
        r#""rollin_episodes":2"#,
        r#""rollin_episodes":0"#,
        &["dqn.demo.rollin_episodes"],
    );
}

#[test]
fn rollin_by_the_learners_own_rollouts_teaches_other_choices_and_stays_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let beam = r#"{"episodes":2,"beam_width":4,"pretrain_updates":40,"fraction":0.25,"margin":0.8,"weight":1.0,"rollin_every":1,"rollin_episodes":2}"#;
    let own = beam.replacen('}', r#","rollin_rollout":30}"#, 1);
    let demo = with_demo(&own);
    let preset = write(d.path(), "own.json", &demo);
    let by_beam = write(d.path(), "beam.json", &with_demo(beam));
    let go =
        |preset: &Path, name: &str, threads: &str| three_episodes(d.path(), preset, name, threads);
    let (one, log) = go(&preset, "one", "1");
    let (two, _) = go(&preset, "two", "2");
    assert_eq!(one, two, "the same weights whatever the threads");
    let rounds: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("learner roll-in"))
        .collect();
    assert_eq!(rounds.len(), 2, "{log}");
    assert!(
        rounds
            .iter()
            .all(|l| l.contains("expert=\"rollout\"") || l.contains("expert=rollout")),
        "{log}"
    );
    let (beamed, blog) = go(&by_beam, "beam", "1");
    assert!(
        blog.contains("expert=\"beam\"") || blog.contains("expert=beam"),
        "{blog}"
    );
    assert_ne!(one, beamed, "the rollouts chose otherwise than the beam");
    // Without roll-in rounds the setting would do nothing: refused.
    refused(
        d.path(),
        &demo,
        r#""rollin_every":1"#,
        r#""rollin_every":0"#,
        &["dqn.demo.rollin_rollout", "rollin_every"],
    );
}
