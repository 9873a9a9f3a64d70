use super::*;

/// A small oracle grid so end-to-end evaluations stay quick in tests.
const QUICK: &str = "[oracle]\ngrid = [[1, 1, 2], [1, 1, 2, 4, 8, 8]]\n[eval]\nseeds = 2\n";

#[test]
fn shipped_formations_check_and_list() {
    run(&["formations", "check"])
        .ok()
        .stdout_has("formation(s) OK");
    let r = run(&["formations", "list"]).ok();
    for name in [
        "figure-eight-5",
        "acute-star-5",
        "rotating-triangle-3",
        "octagon-spin-8",
    ] {
        assert!(r.stdout().contains(name), "{name} missing:\n{}", r.stdout());
    }
}

#[test]
fn bad_formation_files_name_file_line_and_key() {
    let d = tempfile::tempdir().unwrap();
    let cases = [
        ("unknown.toml", "vehicles = 3\nshape = \"x\"\n[parametric]\nx = \"t\"\ny = \"t\"\n", ":2: key `shape`"),
        ("expr.toml", "vehicles = 3\n[parametric]\nx = \"sin(t\"\ny = \"t\"\n", ":3: key `parametric.x`"),
        ("unknown-name.toml", "vehicles = 3\n[parametric]\nx = \"t\"\ny = \"w*t\"\n", ":4: key `parametric.y`: unknown name `w`"),
        (
            "order.toml",
            "vehicles = 1\n[[keyframe]]\nt = 5\nslots = [[0,0]]\n[[keyframe]]\nt = 5\nslots = [[1,0]]\n",
            ":6: key `keyframe[1].t`: keyframes out of order",
        ),
        ("zero.toml", "vehicles = 0\n[parametric]\nx = \"t\"\ny = \"t\"\n", ":1: key `vehicles`"),
        ("syntax.toml", "vehicles = [\n", "syntax.toml:"),
    ];
    for (name, text, want) in cases {
        let p = write(d.path(), name, text);
        run(&["formations", "check", p.to_str().unwrap()])
            .fails_with(2)
            .stderr_has(want)
            .stderr_has(name);
    }
    // A directory with one bad file reports it and still fails.
    run(&["formations", "check", d.path().to_str().unwrap()])
        .fails_with(2)
        .stderr_has("zero.toml:1");
    // Evaluating a bad set refuses before running anything.
    run(&[
        "eval",
        "--set",
        d.path().to_str().unwrap(),
        "--out",
        d.path().join("o").to_str().unwrap(),
    ])
    .fails_with(2);
    assert!(!d.path().join("o").exists());
}

#[test]
fn bad_config_names_file_line_and_key_and_exits_2() {
    let d = tempfile::tempdir().unwrap();
    let c = write(
        d.path(),
        "c.toml",
        "[sim]\ndt = 0.1\n\n[eval]\nseeds = 3\nbogus = 1\n",
    );
    run(&["eval", "--config", c.to_str().unwrap()])
        .fails_with(2)
        .stderr_has("c.toml:6: key `eval.bogus`");
    let c = write(d.path(), "c2.toml", "[sim]\na_max = 0\n");
    run(&["eval", "--config", c.to_str().unwrap()])
        .fails_with(2)
        .stderr_has("c2.toml:2: key `sim.a_max`");
    run(&[
        "eval",
        "--config",
        d.path().join("missing.toml").to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("cannot read");
    run(&["eval", "--policy", "magic"])
        .fails_with(2)
        .stderr_has("unknown policy `magic`");
    run(&["eval", "--formation", "nope"])
        .fails_with(2)
        .stderr_has("available: ");
    run(&["eval", "--bogus-flag"]).fails_with(2);
}

#[test]
fn eval_writes_tables_and_figures_with_consistent_scores() {
    let d = tempfile::tempdir().unwrap();
    let c = write(d.path(), "quick.toml", QUICK);
    let out = d.path().join("out");
    run(&[
        "eval",
        "--config",
        c.to_str().unwrap(),
        "--formation",
        "figure-eight-5",
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ])
    .ok()
    .stdout_has("figure-eight-5");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    let rows = j["rows"].as_array().unwrap();
    let get = |p: &str| {
        rows.iter()
            .find(|r| r["policy"] == p)
            .unwrap_or_else(|| panic!("no {p} row"))
    };
    let (rand, clas, orac) = (get("random"), get("classical"), get("oracle"));
    assert_eq!(rand["score"].as_f64(), Some(0.0));
    assert_eq!(orac["score"].as_f64(), Some(1.0));
    let s = clas["score"].as_f64().unwrap();
    // The classical controller tracks the feasible figure-eight far better
    // than random; the oracle planned it better still.
    assert!(s > 0.3 && s < 1.0, "classical S = {s}");
    assert!(orac["tracking_error_m"].as_f64().unwrap() < 1.0);
    assert!(rand["tracking_error_m"].as_f64().unwrap() > 5.0);
    let winner = orac["setting"].as_str().unwrap();
    let grid = j["oracle_grid"].as_array().unwrap();
    assert_eq!(grid.len(), 2);
    let best = grid
        .iter()
        .map(|r| r["mean_return"].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(orac["mean_return"].as_f64().unwrap(), best);
    assert!(grid.iter().any(|r| r["setting"] == winner));
    let csv = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    for p in ["random", "classical", "oracle"] {
        let png = std::fs::read(out.join(format!("traj_figure-eight-5_{p}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert!(png.len() > 10_000, "{p} plot is suspiciously small");
    }
}

#[test]
fn eval_is_deterministic_for_a_seed() {
    let d = tempfile::tempdir().unwrap();
    let c = write(d.path(), "quick.toml", QUICK);
    let go = |out: &str, seed: &str, jobs: &str| {
        let o = d.path().join(out);
        run(&[
            "eval",
            "--config",
            c.to_str().unwrap(),
            "--formation",
            "cardioid-4",
            "--seed",
            seed,
            "--jobs",
            jobs,
            "--no-plots",
            "--sensor",
            "landmarks",
            "--out",
            o.to_str().unwrap(),
        ])
        .ok();
        std::fs::read_to_string(o.join("eval.json")).unwrap()
    };
    let a = go("a", "7", "1");
    assert_eq!(a, go("b", "7", "2"), "thread count must not change results");
    assert_ne!(a, go("c", "8", "2"), "another seed gives other episodes");
}

#[test]
fn formations_plot_writes_a_png() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("eight.png");
    run(&[
        "formations",
        "plot",
        "figure-eight-5",
        "--out",
        out.to_str().unwrap(),
    ])
    .ok();
    assert_eq!(&std::fs::read(&out).unwrap()[..4], b"\x89PNG");
    run(&["formations", "plot", "no-such"])
        .fails_with(2)
        .stderr_has("available:");
    let f = write(
        d.path(),
        "mine.toml",
        "vehicles = 2\n[parametric]\nx = \"i*3\"\ny = \"t\"\n",
    );
    run_in(&["formations", "plot", f.to_str().unwrap()], Some(d.path())).ok();
    assert!(d.path().join("mine.png").exists());
}

#[test]
fn commands_not_built_yet_say_so() {
    run(&["sitl"]).fails_with(1).stderr_has("not built yet");
    run(&["--help"]).ok().stdout_has("formations");
    for sub in ["formations", "eval", "train", "sitl", "agent"] {
        run(&[sub, "--help"]).ok();
    }
}
