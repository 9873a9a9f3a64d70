use super::*;

/// A small oracle grid so end-to-end evaluations stay quick in tests.
const QUICK: &str =
    "[oracle]\ngrid = [[1, 1, 2], [1, 1, 2, 4, 8, 8]]\nbeam = [64]\n[eval]\nseeds = 2\n";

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
    for p in ["classical@rollout", "random@greedy", "oracle@greedy"] {
        run(&["eval", "--policy", p])
            .fails_with(2)
            .stderr_has("@greedy and @rollout follow an agent");
    }
    run(&[
        "eval",
        "--policy",
        "agent@rollout",
        "--rollout-candidates",
        "6",
    ])
    .fails_with(2)
    .stderr_has("--rollout-candidates 6: must be 1 to 5");
    run(&[
        "eval",
        "--policy",
        "agent@rollout",
        "--rollout-horizon",
        "0",
    ])
    .fails_with(2)
    .stderr_has("--rollout-horizon 0: must be");
    for m in ["0", "2", "inf"] {
        run(&["eval", "--policy", "agent@rollout", "--rollout-within", m])
            .fails_with(2)
            .stderr_has(&format!("--rollout-within {m}: must be"));
    }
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
    // Two hold schedules and one beam.
    assert_eq!(grid.len(), 3);
    assert!(grid.iter().any(|r| r["setting"] == "beam64"));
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
fn sitl_runs_stops_and_says_where_to_connect() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("udpout:127.0.0.1:{port}");
    run(&[
        "sitl",
        "--lockstep",
        "--duration",
        "30",
        "--demo",
        "--endpoint",
        &ep,
    ])
    .ok()
    .stderr_has("5 vehicles on 1 MAVLink network,")
    .stderr_has("network 0: vehicles 1..=5 of the swarm, system ids 1..=5")
    .stderr_has("QGroundControl listens there")
    .stderr_has("stopped after 30.0 s of simulation");
}

#[test]
fn sitl_groups_from_flags_fly_and_bad_ones_are_refused() {
    run(&[
        "sitl",
        "--group",
        "figure-eight-5:5",
        "--group",
        "ring:12@0,80",
        "--lockstep",
        "--duration",
        "60",
        "--demo",
        "--endpoint",
        "udpout:127.0.0.1:9",
    ])
    .ok()
    .stderr_has("17 vehicles on 1 MAVLink network,")
    .stderr_has("system ids 1..=17")
    .stderr_has("stopped after 60.0 s");
    run(&["sitl", "--group", "figure-eight-5:6"])
        .fails_with(2)
        .stderr_has("--group")
        .stderr_has("figure-eight-5 is for 5 vehicles, not 6");
    run(&["sitl", "--group", "ring"])
        .fails_with(2)
        .stderr_has("FORMATION:COUNT");
    run(&["sitl", "--vehicles", "4", "--group", "ring:3"])
        .fails_with(2)
        .stderr_has("the groups hold 3 vehicles but the swarm has 4");
}

#[test]
fn sitl_refuses_bad_settings_before_starting() {
    run(&["sitl", "--endpoint", "serial:/dev/ttyS0"])
        .fails_with(2)
        .stderr_has("serial:/dev/ttyS0");
    run(&["sitl", "--vehicles", "300", "--sysid-base", "10"])
        .fails_with(2)
        .stderr_has("--vehicles")
        .stderr_has("250 vehicles from system id 10 do not fit in 1..=254");
    run(&["sitl", "--formation", "no-such"])
        .fails_with(2)
        .stderr_has("not in the library");
    run(&["sitl", "--flavour", "betaflight"])
        .fails_with(2)
        .stderr_has("unknown flavour");
    let d = tempfile::tempdir().unwrap();
    let f = write(
        d.path(),
        "bad.toml",
        "[swarm]\nvehicles = 3\n[link]\nkeepalive = -1.0\n",
    );
    run(&["sitl", "--config", f.to_str().unwrap()])
        .fails_with(2)
        .stderr_has("bad.toml:4")
        .stderr_has("link.keepalive");
    // A landmarks model on a localization swarm is refused up front.
    run(&["sitl", "--model", "models/landmarks.safetensors"])
        .fails_with(2)
        .stderr_has("landmarks");
}

#[test]
fn every_command_has_help() {
    run(&["--help"]).ok().stdout_has("formations");
    for sub in ["formations", "eval", "train", "sitl", "agent"] {
        run(&[sub, "--help"]).ok();
    }
}

/// A small learner so training tests take seconds: learning starts after
/// 500 transitions, one update per 4 transitions.
pub const SMALL_PRESET: &str = r#"{"name":"small","dqn":{"hidden":[32,16],"head":"multi","init":{"kind":"fanin"},
 "optim":{"kind":"adam","lr":0.001,"beta1":0.9,"beta2":0.999,"eps":1e-8,"lr_decay":1.0,"lr_min":0.0},
 "loss":{"kind":"huber","delta":1.0},"gamma":0.95,"batch":16,"replay_capacity":5000,"learn_start":500,
 "epsilon":{"start":1.0,"end":0.1,"decay_episodes":2},"target_sync":100,"double":true,"updates_per_transition":0.25,"n_step":3},
 "frame":"relative","preview":[5],"slot_velocity":true,"fine_scale":1.0}"#;

#[test]
fn train_writes_model_csv_png_and_is_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let preset = write(d.path(), "small.json", SMALL_PRESET);
    let go = |name: &str, seed: &str| {
        let ckpt = d.path().join(format!("{name}-ckpt"));
        train_small(
            d.path(),
            &preset,
            name,
            seed,
            &["--checkpoints", ckpt.to_str().unwrap()],
        )
    };
    let a = go("a", "3");
    let b = go("b", "3");
    let c = go("c", "4");
    let csv = std::fs::read_to_string(a.with_extension("csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv
        .lines()
        .next()
        .unwrap()
        .starts_with("episode,return,epsilon,loss,"));
    assert_eq!(
        &std::fs::read(a.with_extension("png")).unwrap()[..4],
        b"\x89PNG"
    );
    // Same seed, same weights and returns bit for bit; another seed, others.
    // (The metadata differs: it records the command line, --out included.)
    let weights = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        b[8 + n..].to_vec()
    };
    let returns = |p: &Path| {
        let t = std::fs::read_to_string(p.with_extension("csv")).unwrap();
        t.lines()
            .map(|l| l.split(',').nth(1).unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert!(
        weights(&a) == weights(&b),
        "same seed gave different weights"
    );
    assert_eq!(returns(&a), returns(&b));
    assert!(
        weights(&a) != weights(&c),
        "another seed gave the same weights"
    );
    // --checkpoints wrote every validated checkpoint; the kept model is one of them.
    let ckpts: Vec<_> = ["episode-00002", "episode-00004"]
        .iter()
        .map(|n| d.path().join("a-ckpt").join(format!("{n}.safetensors")))
        .collect();
    assert!(
        ckpts.iter().any(|p| weights(p) == weights(&a)),
        "the kept model is none of the checkpoints"
    );
    // The model evaluates, with its own state layout.
    let out = d.path().join("ev");
    run(&[
        "eval",
        "--policy",
        &format!("random,{0}@greedy,{0}+{0}@greedy", a.display()),
        "--seeds",
        "1",
        "--formation",
        "cardioid-4",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ])
    .ok()
    .stdout_has("small (a)");
    // A model's ensemble with itself decides as the model does.
    let csv = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    let ret = |p: &str| {
        csv.lines()
            .find(|l| l.contains(p))
            .and_then(|l| l.split(',').nth(6))
    };
    assert_eq!(ret(",small (a),"), ret(",small (ensemble a+a),"), "{csv}");
    assert!(ret(",small (a),").is_some(), "{csv}");
    // The metadata is readable as safetensors JSON by anyone.
    let bytes = std::fs::read(&a).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["__metadata__"]["sensor"], "localization");
    assert_eq!(header["__metadata__"]["preset"], "small");
    assert!(header["__metadata__"]["obs_layout"]
        .as_str()
        .unwrap()
        .contains("slot-own.x@+5"));
    assert_eq!(
        header["layers.0.weight"]["shape"],
        serde_json::json!([32, 2 + 2 + 2 + 2 + 2 + 2])
    );
}

#[test]
fn bad_models_are_refused_before_anything_runs() {
    let d = tempfile::tempdir().unwrap();
    let trunc = d.path().join("trunc.safetensors");
    let shipped = std::fs::read("models/localization.safetensors").unwrap();
    std::fs::write(&trunc, &shipped[..shipped.len() / 2]).unwrap();
    let out = d.path().join("o");
    run(&[
        "eval",
        "--policy",
        trunc.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("trunc.safetensors");
    run(&[
        "eval",
        "--policy",
        "models/landmarks.safetensors",
        "--sensor",
        "localization",
        "--out",
        out.to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("sensor `landmarks`");
    let mixed = "models/localization.safetensors+models/landmarks.safetensors";
    for (p, why) in [
        ("missing.safetensors", "cannot read model"),
        (mixed, "landmarks.safetensors reads another state vector"),
        ("models/localization.safetensors+", "models joined by +"),
    ] {
        let o = out.to_str().unwrap();
        run(&["eval", "--policy", p, "--out", o])
            .fails_with(2)
            .stderr_has(why);
    }
    assert!(!out.exists());
    run(&["train", "--preset", "nonsense"])
        .fails_with(2)
        .stderr_has("--preset");
}

#[test]
fn regression_bad_preset_file_exits_2_naming_file_line_and_key_and_never_panics() {
    // A preset file once accepted unknown keys and `batch: 0`, and
    // `replay_capacity: 0` panicked in the replay buffer (exit 101).
    let d = tempfile::tempdir().unwrap();
    let good = run(&["train", "--help"]).ok();
    assert!(good.stdout().contains("--preset"));
    let p = write(
        d.path(),
        "p.json",
        "{\n  \"name\": \"x\",\n  \"dqn\": {\n    \"hidden\": [8],\n    \"head\": \"multi\",\n    \"init\": {\"kind\": \"fanin\"},\n    \"optim\": {\"kind\": \"rmsprop\", \"lr\": 0.001, \"rho\": 0.9, \"eps\": 1e-8},\n    \"loss\": {\"kind\": \"mse\"},\n    \"gamma\": 0.9,\n    \"batch\": 0,\n    \"replay_capacity\": 0,\n    \"learn_start\": 10,\n    \"epsilon\": {\"start\": 1.0, \"end\": 0.1, \"decay_episodes\": 10},\n    \"target_sync\": 100,\n    \"double\": false,\n    \"updates_per_transition\": 1.0,\n    \"n_step\": 1\n  },\n  \"frame\": \"relative\",\n  \"preview\": []\n}\n",
    );
    let out = d.path().join("m.safetensors");
    let r = run(&[
        "train",
        "--preset",
        p.to_str().unwrap(),
        "--episodes",
        "1",
        "--out",
        out.to_str().unwrap(),
    ])
    .fails_with(2);
    r.stderr_has("p.json:10: key `dqn.batch`")
        .stderr_has("p.json:11: key `dqn.replay_capacity`");
    assert!(!out.exists());
    let q = write(
        d.path(),
        "q.json",
        &std::fs::read_to_string(&p)
            .unwrap()
            .replace("\"batch\": 0", "\"batch\": 4, \"colour\": 1"),
    );
    run(&["train", "--preset", q.to_str().unwrap(), "--episodes", "1"])
        .fails_with(2)
        .stderr_has("q.json:10: key `dqn.colour`")
        .stderr_has("unknown field `colour`");
}

#[test]
fn sitl_reports_every_file_and_flag_error_at_once_each_naming_its_source() {
    let d = tempfile::tempdir().unwrap();
    let f = write(
        d.path(),
        "bad.toml",
        "[swarm]\nvehicles = 3\nformation = \"no-such-shape\"\n[link]\nkeepalive = -1.0\n",
    );
    let r = run(&[
        "sitl",
        "--config",
        f.to_str().unwrap(),
        "--vehicles",
        "300",
        "--sysid-base",
        "10",
        "--rate",
        "WARP_DRIVE=5",
        "--home",
        "47,8",
        "--speedup",
        "0",
        "--rollout-horizon",
        "0.05",
        "--model",
        d.path().join("none.safetensors").to_str().unwrap(),
    ])
    .fails_with(2);
    // The file's own errors at their lines, the flags' errors by flag name,
    // and the checks against loaded files (model, library) in one report.
    r.stderr_has("bad.toml:5: key `link.keepalive`")
        .stderr_has(
            "bad.toml:3: key `swarm.formation`: formation `no-such-shape` is not in the library",
        )
        .stderr_has("command line: key `--vehicles`: 250 vehicles from system id 10")
        .stderr_has("command line: key `--rate`: unknown stream `WARP_DRIVE`")
        .stderr_has("command line: key `--home`: `47,8`: expected LAT,LON,ALT")
        .stderr_has("command line: key `--speedup`: must be in (0, 1000]")
        .stderr_has("command line: key `--rollout-horizon`: a horizon in seconds, 0 (off) or in [0.2, 60], got 0.05")
        .stderr_has("command line: key `--model`:")
        .stderr_has("cannot read model");
}

#[test]
fn formations_generate_writes_checked_files_reproducibly_and_refuses_bad_arguments() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    for out in [&a, &b] {
        run(&[
            "formations",
            "generate",
            "--seed",
            "5",
            "--count",
            "12",
            "--out",
            out.to_str().unwrap(),
        ])
        .ok()
        .stdout_has("wrote 12 formation(s)");
    }
    let names = |p: &std::path::Path| {
        let mut v: Vec<_> = std::fs::read_dir(p)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&a).len(), 12);
    assert_eq!(names(&a), names(&b));
    for n in names(&a) {
        assert_eq!(
            std::fs::read(a.join(&n)).unwrap(),
            std::fs::read(b.join(&n)).unwrap(),
            "{n:?}"
        );
    }
    run(&["formations", "check", a.to_str().unwrap()])
        .ok()
        .stdout_has("12 formation(s) OK");
    run(&[
        "formations",
        "generate",
        "--family",
        "blobs",
        "--seed",
        "1",
        "--out",
        a.to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("unknown family `blobs`");
    run(&[
        "formations",
        "generate",
        "--seed",
        "1",
        "--count",
        "0",
        "--out",
        a.to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("--count 0");
    run(&[
        "formations",
        "generate",
        "--seed",
        "-3",
        "--out",
        a.to_str().unwrap(),
    ])
    .fails_with(2);
    let file = write(d.path(), "plain", "x");
    run(&[
        "formations",
        "generate",
        "--seed",
        "1",
        "--out",
        file.join("sub").to_str().unwrap(),
    ])
    .fails_with(2)
    .stderr_has("--out");
}

#[test]
fn eval_over_a_generated_set_reports_the_distribution_and_reuses_cached_oracle_episodes() {
    let d = tempfile::tempdir().unwrap();
    let cfg = write(
        d.path(),
        "quick.toml",
        "[oracle]\ngrid = [[1, 1, 2, 4], [1, 1, 2, 4, 8]]\n",
    );
    let cache = d.path().join("cache");
    let eval = |out: &str, plots: bool| {
        let out = d.path().join(out);
        let mut args = vec![
            "eval",
            "--set",
            "gen:all:77:3",
            "--seeds",
            "2",
            "--policy",
            "random,classical,oracle",
            "--config",
            cfg.to_str().unwrap(),
            "--oracle-cache",
            cache.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        if !plots {
            args.push("--no-plots");
        }
        let r = run(&args).ok().stdout_has("median S");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
        (r, json, out)
    };
    let (_, first, out) = eval("a", true);
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("| classical | 3 |"), "{summary}");
    assert!(out.join("score_distribution.png").is_file());
    let oracle = first["summary"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["policy"] == "oracle")
        .unwrap();
    assert_eq!(oracle["median_s"], 1.0);
    assert!(std::fs::read_dir(&cache).unwrap().count() == 3);
    // From the cache: the same figures, bit for bit.
    let (_, second, _) = eval("b", false);
    assert!(first["rows"] == second["rows"], "rows differ when cached");
    assert!(
        first["oracle_grid"] == second["oracle_grid"],
        "oracle grid differs when cached"
    );
    for bad in ["gen:blobs:1:3", "gen:all:x:3", "gen:all:1", "gen:all:1:0"] {
        run(&["eval", "--set", bad, "--policy", "random"])
            .fails_with(2)
            .stderr_has(bad);
    }
}

#[test]
fn train_on_generated_formations_validates_on_a_set_kept_apart() {
    let d = tempfile::tempdir().unwrap();
    let preset = write(d.path(), "small.json", SMALL_PRESET);
    let (tr, va) = (d.path().join("gen-train"), d.path().join("gen-val"));
    for (seed, dir) in [("1000", &tr), ("2000", &va)] {
        run(&[
            "formations",
            "generate",
            "--seed",
            seed,
            "--count",
            "3",
            "--out",
            dir.to_str().unwrap(),
        ])
        .ok();
    }
    let go = |name: &str, val: Option<&std::path::Path>| {
        let mut extra = vec!["--set", tr.to_str().unwrap()];
        if let Some(v) = val {
            extra.extend(["--validation-set", v.to_str().unwrap()]);
        }
        let out = train_small(d.path(), &preset, name, "3", &extra);
        let csv = std::fs::read_to_string(out.with_extension("csv")).unwrap();
        csv.lines()
            .skip(1)
            .filter_map(|l| {
                l.rsplit(',')
                    .next()
                    .filter(|v| !v.is_empty())
                    .map(String::from)
            })
            .collect::<Vec<_>>()
    };
    let own = go("own", None);
    let apart = go("apart", Some(&va));
    assert!(
        !own.is_empty() && own.len() == apart.len(),
        "{own:?} {apart:?}"
    );
    // Same training run (same seed), other formations judged: other returns.
    assert_ne!(own, apart);
    run(&[
        "train",
        "--preset",
        preset.to_str().unwrap(),
        "--episodes",
        "1",
        "--validation-set",
        d.path().join("nope").to_str().unwrap(),
    ])
    .fails_with(2);
    run(&[
        "train",
        "--preset",
        preset.to_str().unwrap(),
        "--episodes",
        "1",
        "--randomise-shift=-5",
    ])
    .fails_with(2)
    .stderr_has("--randomise-shift -5");
    // Randomised training runs and still reproduces for its seed.
    let r1 = go_randomised(&preset, &tr, &d.path().join("r1.safetensors"));
    let r2 = go_randomised(&preset, &tr, &d.path().join("r2.safetensors"));
    assert_eq!(r1, r2);
}

fn go_randomised(preset: &std::path::Path, set: &std::path::Path, out: &std::path::Path) -> String {
    run(&[
        "train",
        "--preset",
        preset.to_str().unwrap(),
        "--episodes",
        "3",
        "--seed",
        "9",
        "--set",
        set.to_str().unwrap(),
        "--randomise-shift",
        "60",
        "--randomise-turns",
        "--out",
        out.to_str().unwrap(),
    ])
    .ok();
    // The per-episode returns (column 2), without the wall times.
    std::fs::read_to_string(out.with_extension("csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').nth(1).unwrap_or("").to_string())
        .collect::<Vec<_>>()
        .join(";")
}
