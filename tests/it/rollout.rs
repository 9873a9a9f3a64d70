//! The rollout agent's promise: with rollouts to the end of the episode,
//! no vehicle's episode return is below the greedy agent's, whatever the
//! number of candidates, because the agent's own flight is always one of
//! them and the one chosen is kept as the next step's own flight.

use std::sync::Arc;

use swarmgate::app::eval::{run_episode, PolicyFactory};
use swarmgate::app::train::AgentFactory;
use swarmgate::config::eval::Config;
use swarmgate::core::env::{prepare, TRACK_MARGIN_STEPS};
use swarmgate::core::formation::Formation;
use swarmgate::core::rng;
use swarmgate::core::sensors::SensorKind;
use swarmgate::learn::rollout::Rollout;

/// Three vehicles on a ring of 8 m turning at 0.7 rad/s: each slot needs
/// 3.9 m/s^2 against the 2 available, so the agent cannot simply track it
/// and a better flight exists.
fn fast_ring() -> Arc<Formation> {
    let text = "vehicles = 3\n[parametric]\n\
                x = \"30 + 8*cos(0.7*t + 2.0944*i)\"\n\
                y = \"-20 + 8*sin(0.7*t + 2.0944*i)\"\n";
    Arc::new(Formation::from_toml_str("ring.toml", "ring", text).expect("formation loads"))
}

fn cfg_dt() -> f64 {
    Config::default().sim.dt
}

fn returns(factory: &dyn PolicyFactory, seed: u64) -> Vec<f64> {
    let mut cfg = Config::default();
    cfg.sim.episode_steps = 120;
    let spec = factory.obs_spec().expect("an agent reads its own layout");
    let extra = TRACK_MARGIN_STEPS.max(spec.preview.iter().copied().max().unwrap_or(0) + 1);
    let pf = prepare(&fast_ring(), &cfg.sim, extra);
    let seed = rng::derive(11, "rollout-test", seed);
    run_episode(&pf, &cfg.sim, &spec, seed, factory, &cfg.eval, false).vehicle_returns
}

#[test]
fn rollouts_to_the_end_never_fly_worse_than_the_agent() {
    let model =
        swarmgate::learn::shipped_model(SensorKind::Localization).expect("shipped model loads");
    let agent = AgentFactory::from_model("agent".into(), &model);
    let mut gained = 0.0;
    for seed in 0..2 {
        let base = returns(&agent, seed);
        // Stopping the search while the own flight is close enough keeps
        // the promise: the own action is still taken unless beaten.
        // Held candidates keep it too: they are flown beside the own one.
        let held = Rollout::holds_of(&[0.5, 1.5], cfg_dt()).expect("holds in range");
        for (candidates, within, holds) in [
            (2, 0.0, [0; 3]),
            (5, 0.0, [0; 3]),
            (2, 0.05, [0; 3]),
            (2, 0.0, held),
        ] {
            let r = Rollout {
                horizon: 10_000,
                candidates,
                within,
                holds,
            };
            let improved = agent.with_rollout(r).expect("an agent takes rollouts");
            let got = returns(improved.as_ref(), seed);
            if holds == held {
                // The held candidates are flown and win somewhere: the
                // flight is not the one without them.
                let mut unheld = r;
                unheld.holds = [0; 3];
                let plain = agent.with_rollout(unheld).expect("an agent takes rollouts");
                assert_ne!(
                    got,
                    returns(plain.as_ref(), seed),
                    "seed {seed}: holds changed nothing"
                );
            }
            for (v, (g, b)) in got.iter().zip(&base).enumerate() {
                assert!(
                    g >= &(b - 1e-9),
                    "seed {seed}, {candidates} candidates within {within} held {holds:?}, vehicle {v}: {g} < {b}"
                );
                gained += g - b;
            }
        }
    }
    // Not a check that cannot fail: on this ring the rollouts do find
    // better flights than the greedy agent's.
    assert!(gained > 1.0, "the rollouts gained {gained} return in all");
}

/// The same factory with its batched swarm hidden, so `run_episode` makes
/// one rollout agent per vehicle, each flying its own flights alone.
struct OneByOne(Arc<dyn PolicyFactory>);
impl PolicyFactory for OneByOne {
    fn label(&self) -> String {
        self.0.label()
    }
    fn make(&self, vehicle: usize, seed: u64) -> Box<dyn swarmgate::core::policy::Policy> {
        self.0.make(vehicle, seed)
    }
    fn obs_spec(&self) -> Option<swarmgate::core::sensors::ObsSpec> {
        self.0.obs_spec()
    }
}

#[test]
fn flying_the_swarm_in_one_batch_changes_no_decision() {
    let model =
        swarmgate::learn::shipped_model(SensorKind::Landmarks).expect("shipped model loads");
    let agent = AgentFactory::from_model("agent".into(), &model);
    let r = Rollout {
        horizon: 10_000,
        candidates: 3,
        within: 0.0,
        holds: Rollout::holds_of(&[0.5], cfg_dt()).expect("hold in range"),
    };
    let batched = agent.with_rollout(r).expect("an agent takes rollouts");
    assert!(
        batched.make_swarm(3, 0).is_some(),
        "the rollout agent batches its swarm"
    );
    let alone = OneByOne(batched.clone());
    let (a, b) = (returns(batched.as_ref(), 2), returns(&alone, 2));
    // Bit for bit: a row of the batch depends on that row alone.
    assert_eq!(a, b, "batched returns {a:?}, one by one {b:?}");
    assert_ne!(a, returns(&agent, 2), "the rollouts change the flight");
}

/// Flies five vehicles round the acute star in the SITL's formation mode
/// for `steps` steps; returns the swarm's summed paper return over them and
/// its rollout (decisions, flights).
fn sitl_star(rollout: f64, steps: usize) -> (f64, (usize, usize)) {
    let mut o = crate::swarm::options(5, "ardupilot");
    o.config.swarm.formation = "acute-star-5".into();
    o.config.swarm.rollout = rollout;
    let mut g = crate::swarm::Gcs::with(&o);
    g.launch();
    g.ok(
        0,
        mavlink::dialects::common::MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mut ret = 0.0;
    for _ in 0..steps {
        g.fly(1);
        let t = g.swarm.sim_us;
        for v in &g.swarm.vehicles {
            ret += swarmgate::core::sim::reward(v.state.pos, v.target.at(t));
        }
    }
    (ret, g.swarm.rollout_counts())
}

#[test]
fn sitl_rollouts_fly_their_own_flight_on_and_beat_the_greedy_agents() {
    let (greedy, none) = sitl_star(0.0, 300);
    assert_eq!(none, (0, 0));
    let (rolled, (decisions, flights)) = sitl_star(10.0, 300);
    eprintln!(
        "return {rolled} with rollouts, {greedy} greedy; {decisions} decisions, {flights} flights"
    );
    // The agents decide most steps (the catch-up guard flies a vehicle
    // while its slot is over 12 m away).
    assert!(decisions >= 5 * 200, "{decisions} decisions");
    // The course a rollout flies is exactly what the vehicle then flies:
    // the flight kept from a step ago is the agent's own from where the
    // vehicle is (unless it is in a hold), so a decision flies the other
    // candidate and its held flights, 1 + H, and the own one again only
    // in a hold. A course off by anything would fly 2 + H every time.
    let h = swarmgate::learn::rollout::DEFAULT_HOLDS_S.len();
    assert!(
        flights * 100 < decisions * (100 * (1 + h) + 25),
        "{flights} flights for {decisions} decisions"
    );
    assert!(
        rolled > greedy + 10.0,
        "return {rolled} with rollouts, {greedy} greedy"
    );
}

#[test]
fn hold_times_out_of_range_are_refused_with_exit_2() {
    for (holds, says) in [
        ("0.5,1,2,4", "at most 3 hold times"),
        ("0.1", "0.1: a hold is 0 (none)"),
        ("-1", "-1: a hold is 0 (none)"),
        ("nan", "a hold is 0 (none)"),
    ] {
        let arg = format!("--rollout-holds={holds}");
        crate::run(&["eval", "--policy", "agent@rollout", &arg])
            .fails_with(2)
            .stderr_has(says);
    }
    crate::run(&["eval", "--policy", "agent", "--rollout-horizon", "soon"])
        .fails_with(2)
        .stderr_has("--rollout-horizon soon: must be `end` or a number of seconds");
}

/// `eval` flies an agent as the SITL flies it: with rollouts over 10 s
/// unless written `@greedy`; `@rollout` says the same aloud.
#[test]
fn eval_flies_agents_with_rollouts_unless_written_greedy() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("ev");
    crate::run(&[
        "eval",
        "--set",
        "test",
        "--formation",
        "acute-star-5",
        "--seeds",
        "1",
        "--policy",
        "agent,agent@rollout,agent@greedy",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ])
    .ok();
    let text = std::fs::read_to_string(out.join("eval.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let ret = |label: &str| -> Vec<f64> {
        let rows = json["rows"].as_array().unwrap();
        rows.iter()
            .filter(|r| r["policy"] == label)
            .map(|r| r["mean_return"].as_f64().unwrap())
            .collect()
    };
    let rolled = ret("agent (tuned localization) @rollout (2 of 5, 100 steps, held 5+15)");
    let greedy = ret("agent (tuned localization)");
    assert_eq!(rolled.len(), 2, "the default and @rollout rows\n{text}");
    assert_eq!(rolled[0], rolled[1], "{text}");
    assert_eq!(greedy.len(), 1, "{text}");
    // On the infeasible star the rollouts find a better flight.
    assert!(
        rolled[0] > greedy[0] + 10.0,
        "rollouts {rolled:?}, greedy {greedy:?}"
    );
}

/// The SITL flies rollouts up to `--rollout-vehicles` vehicles and the
/// greedy agents beyond, and its banner says which.
#[test]
fn sitl_flies_rollouts_for_small_swarms_only_and_says_so() {
    let sitl = |extra: &[&str]| {
        let mut args = vec![
            "sitl",
            "--lockstep",
            "--demo",
            "--duration",
            "3",
            "--endpoint",
            "udpout:127.0.0.1:9",
        ];
        args.extend_from_slice(extra);
        crate::run(&args).ok()
    };
    let decisions = |r: &crate::Run| -> usize {
        let e = r.stderr();
        let at = e
            .find("rollout_decisions=")
            .expect("the swarm counters line")
            + 18;
        e[at..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let r = sitl(&["--vehicles", "3"]).stderr_has("agents: decision-time rollouts over 10 s");
    assert!(decisions(&r) > 0, "{}", r.stderr());
    let r = sitl(&["--vehicles", "3", "--rollout-vehicles", "2"])
        .stderr_has("agents: greedy (3 vehicles is above --rollout-vehicles 2)");
    assert_eq!(decisions(&r), 0);
    let r = sitl(&["--vehicles", "3", "--rollout-horizon", "0"]).stderr_has("agents: greedy\n");
    assert_eq!(decisions(&r), 0);
    let r = sitl(&["--vehicles", "17"]).stderr_has("above --rollout-vehicles 16");
    assert_eq!(decisions(&r), 0);
}
