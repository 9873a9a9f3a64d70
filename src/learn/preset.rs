//! Learner presets: `paper` (the paper exactly), `tuned`, or a JSON file of
//! the same shape for experiments. A preset file is a user file like any
//! other: unknown keys and bad values are refused with file, line and key.

use serde::{Deserialize, Serialize};

use super::dqn::{Demo, DqnConfig, Epsilon, Head, Init, Loss, Shaping};
use super::optim::OptimConfig;
use crate::core::diag::{SourceError, SourceErrors};
use crate::core::sensors::{Frame, ObsSpec, SensorKind};

/// A named learner configuration: hyper-parameters plus state layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    pub name: String,
    pub dqn: DqnConfig,
    pub frame: Frame,
    pub preview: Vec<usize>,
    #[serde(default)]
    pub slot_velocity: bool,
    #[serde(default)]
    pub fine_scale: Option<f64>,
    #[serde(default)]
    pub squash: bool,
    /// See `ObsSpec::own_reading`; `paper` keeps it, `tuned` drops it.
    #[serde(default = "yes")]
    pub own_reading: bool,
    /// See `ObsSpec::position_fix` (landmarks only).
    #[serde(default)]
    pub position_fix: bool,
    /// See `ObsSpec::symmetric`.
    #[serde(default)]
    pub symmetric: bool,
}

fn yes() -> bool {
    true
}

impl Preset {
    /// The paper, exactly: absolute state, single-output network, RMSProp.
    pub fn paper() -> Preset {
        Preset {
            name: "paper".into(),
            dqn: DqnConfig::paper(),
            frame: Frame::Absolute,
            preview: vec![],
            slot_velocity: false,
            fine_scale: None,
            squash: false,
            own_reading: true,
            position_fix: false,
            symmetric: false,
        }
    }

    /// What learns better and faster here; every change is listed in the README.
    pub fn tuned() -> Preset {
        let mut d = DqnConfig::paper();
        d.head = Head::Multi;
        // Twice the paper's widths: chosen on the generated validation set
        // (seed 3000) against 128-64-32 and 192-96-48, by the mean S over
        // both sensors (0.888, 0.894, 0.903), which a second training
        // seed confirmed; it costs three times the multiply-adds a decision.
        d.hidden = vec![256, 128, 64];
        d.init = Init::FanIn;
        d.optim = OptimConfig::Adam {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            lr_decay: 0.999_998,
            lr_min: 5e-5,
        };
        d.loss = Loss::Huber { delta: 1.0 };
        d.gamma = 0.98;
        d.batch = 64;
        d.target_sync = Some(1000);
        d.double = true;
        d.n_step = 3;
        d.epsilon = Epsilon {
            start: 1.0,
            end: 0.05,
            decay_episodes: 150,
        };
        d.updates_per_transition = 0.25;
        // The greedy policy swings between checkpoints 25 episodes apart;
        // validating and shipping a slow average of the weights (a window
        // of about 5000 updates) steadies it.
        d.polyak = Some(2e-4);
        // Demonstrations by the whole-episode beam-search oracle on the
        // training formations (DQfD): on infeasible formations the best
        // way to cut a corner is hard to find by exploration alone. Chosen
        // on validation (the learner's own validation set, seed 2000,
        // then the generated validation set, seed 3000). Width 512: 1,024
        // plans better but costs twice as long, past the 10-minute budget.
        // Learner roll-in (the beam flying on from where the learner got
        // to, five rounds of 20 episodes): chosen on the generated
        // validation set (seed 3000), where it raised the 10th percentile
        // with both sensors; rounds of 30 every 100 episodes and half of
        // each batch from the demonstrations did not do better.
        d.demo = Some(Demo {
            episodes: 100,
            beam_width: 512,
            pretrain_updates: 20_000,
            fraction: 0.25,
            margin: 0.8,
            weight: 1.0,
            rollin_every: 150,
            rollin_episodes: 20,
            infeasible_weight: 1.0,
            rollin_rollout: 0,
            polish: 0,
        });
        Preset {
            name: "tuned".into(),
            dqn: d,
            frame: Frame::Relative,
            // Up to 8 s of the vehicle's own future slot: 4 s is long
            // enough to start braking before a corner at 4.75 m/s (the
            // acute star); 6 and 8 s were added on the validation set (seed
            // 3000), for formations too fast to follow, whose best flight
            // waits where the slot will come back (mean S with landmarks
            // 0.873 to 0.887, with localization the same 0.889).
            preview: vec![2, 5, 10, 15, 20, 30, 40, 60, 80],
            slot_velocity: true,
            // 0.3 m: chosen on the generated validation set (1.0, 0.3 and
            // 0.15 m tried; 0.3 m beat classical on the most formations).
            fine_scale: Some(0.3),
            squash: true,
            // Nothing in the state says where the formation is, so tracking
            // cannot depend on it: with the own reading the agents tracked
            // a formation moved 80 m away 20 times worse.
            own_reading: false,
            position_fix: true,
            // The agents tracked a fast line abreast well at headings 0,
            // 90 and 270 degrees but lost it at 150-210 degrees; in the
            // canonical frame every heading is the same task.
            symmetric: true,
        }
    }

    /// The paper's learner and hyper-parameters, exactly, on a relative
    /// state: slot minus own position, slot velocity minus own velocity and
    /// the own velocity, no own reading (landmarks through the position
    /// fix). It asks whether the paper's learning curves (Figs. 2-3) come
    /// back once the state is one a small network can use at the paper's
    /// learning rate.
    pub fn paper_relative() -> Preset {
        Preset {
            name: "paper-relative".into(),
            frame: Frame::Relative,
            slot_velocity: true,
            own_reading: false,
            position_fix: true,
            ..Preset::paper()
        }
    }

    pub fn by_name(name: &str) -> Option<Preset> {
        match name {
            "paper" => Some(Preset::paper()),
            "paper-relative" => Some(Preset::paper_relative()),
            "tuned" => Some(Preset::tuned()),
            _ => None,
        }
    }

    pub fn obs_spec(&self, sensor: SensorKind, base: &ObsSpec) -> ObsSpec {
        ObsSpec {
            sensor,
            frame: self.frame,
            preview: self.preview.clone(),
            slot_velocity: self.slot_velocity,
            fine_scale: self.fine_scale,
            squash: self.squash,
            own_reading: self.own_reading,
            position_fix: self.position_fix && sensor == SensorKind::Landmarks,
            symmetric: self.symmetric,
            ..base.clone()
        }
    }
}

/// What is wrong with a preset's demonstrations, as (key, why).
fn demo_problems(demo: Demo, head: Head) -> Vec<(String, String)> {
    let mut out = vec![];
    let mut bad = |ok: bool, key: &str, why: &str| {
        if !ok {
            out.push((key.to_string(), why.to_string()));
        }
    };
    bad(
        demo.episodes >= 1,
        "dqn.demo.episodes",
        "must be at least 1",
    );
    bad(
        demo.beam_width >= 1,
        "dqn.demo.beam_width",
        "must be at least 1",
    );
    bad(
        demo.fraction.is_finite() && (0.0..=1.0).contains(&demo.fraction),
        "dqn.demo.fraction",
        "must be in [0, 1]",
    );
    bad(
        demo.rollin_every == 0 || demo.rollin_episodes >= 1,
        "dqn.demo.rollin_episodes",
        "must be at least 1 when rollin_every is set",
    );
    bad(
        demo.rollin_rollout == 0 || demo.rollin_every >= 1,
        "dqn.demo.rollin_rollout",
        "needs roll-in rounds (rollin_every at least 1)",
    );
    for (v, k) in [
        (demo.margin, "dqn.demo.margin"),
        (demo.weight, "dqn.demo.weight"),
    ] {
        bad(v.is_finite() && v >= 0.0, k, "must be a number >= 0");
    }
    let most = crate::core::policy::polish::MAX_REACH;
    bad(
        demo.polish <= most,
        "dqn.demo.polish",
        &format!("must be 0 to {most} steps"),
    );
    bad(
        demo.infeasible_weight.is_finite() && demo.infeasible_weight > 0.0,
        "dqn.demo.infeasible_weight",
        "must be a number > 0",
    );
    bad(
        head == Head::Multi,
        "dqn.demo",
        "needs the multi-output head (\"head\": \"multi\")",
    );
    out
}

/// What is wrong with a preset's reward shaping, as (key, why).
fn shaping_problems(sh: Shaping) -> Vec<(String, String)> {
    let mut out = vec![];
    if !(sh.per_metre.is_finite() && sh.per_metre >= 0.0) {
        out.push((
            "dqn.shaping.per_metre".into(),
            "must be a number >= 0".into(),
        ));
    }
    if !(sh.cap.is_finite() && sh.cap > 0.0) {
        out.push(("dqn.shaping.cap".into(), "must be a positive number".into()));
    }
    out
}

impl Preset {
    /// A preset file's text: every problem at once, each naming the key
    /// (a dotted path such as `dqn.batch`) and its line.
    pub fn from_json_str(origin: &str, text: &str) -> Result<Preset, SourceErrors> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let p: Preset = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            SourceErrors::from(SourceError {
                file: origin.to_string(),
                line: inner.line(),
                key: if key == "." { String::new() } else { key },
                message: strip_position(&inner.to_string()),
            })
        })?;
        let errs: Vec<SourceError> = p
            .problems()
            .into_iter()
            .map(|(key, message)| SourceError {
                file: origin.to_string(),
                line: json_line_of(text, &key),
                key,
                message,
            })
            .collect();
        if errs.is_empty() {
            Ok(p)
        } else {
            Err(SourceErrors(errs))
        }
    }

    /// Values a learner cannot run with, as (key, why).
    pub fn problems(&self) -> Vec<(String, String)> {
        let d = &self.dqn;
        let mut out = (d.demo).map_or(vec![], |x| demo_problems(x, d.head));
        out.extend((d.shaping).map_or(vec![], shaping_problems));
        let mut bad = |ok: bool, key: &str, why: &str| {
            if !ok {
                out.push((key.to_string(), why.to_string()));
            }
        };
        bad(!self.name.trim().is_empty(), "name", "must not be empty");
        bad(
            !d.hidden.is_empty() && d.hidden.iter().all(|&h| h > 0),
            "dqn.hidden",
            "needs at least one layer, each of at least one unit",
        );
        bad(d.batch >= 1, "dqn.batch", "must be at least 1");
        bad(
            d.replay_capacity >= d.batch.max(1),
            "dqn.replay_capacity",
            "must hold at least one batch",
        );
        bad(
            d.gamma.is_finite() && (0.0..=1.0).contains(&d.gamma),
            "dqn.gamma",
            "must be in [0, 1]",
        );
        bad(d.n_step >= 1, "dqn.n_step", "must be at least 1");
        bad(
            d.updates_per_transition.is_finite() && d.updates_per_transition > 0.0,
            "dqn.updates_per_transition",
            "must be a positive number",
        );
        bad(
            d.target_sync != Some(0),
            "dqn.target_sync",
            "must be at least 1 (or null for no target network)",
        );
        bad(
            d.polyak
                .is_none_or(|p| p.is_finite() && p > 0.0 && p <= 1.0),
            "dqn.polyak",
            "must be in (0, 1] (or null)",
        );
        let e = d.epsilon;
        for (v, k) in [(e.start, "dqn.epsilon.start"), (e.end, "dqn.epsilon.end")] {
            bad(
                v.is_finite() && (0.0..=1.0).contains(&v),
                k,
                "must be in [0, 1]",
            );
        }
        match d.init {
            Init::Uniform { scale } => bad(
                scale.is_finite() && scale > 0.0,
                "dqn.init.scale",
                "must be a positive number",
            ),
            Init::FanIn => {}
        }
        if let Loss::Huber { delta } = d.loss {
            bad(
                delta.is_finite() && delta > 0.0,
                "dqn.loss.delta",
                "must be a positive number",
            );
        }
        let pos = |x: f32| x.is_finite() && x > 0.0;
        match d.optim {
            OptimConfig::Rmsprop { lr, rho, eps } => {
                bad(pos(lr), "dqn.optim.lr", "must be a positive number");
                bad(
                    rho.is_finite() && (0.0..1.0).contains(&rho),
                    "dqn.optim.rho",
                    "must be in [0, 1)",
                );
                bad(pos(eps), "dqn.optim.eps", "must be a positive number");
            }
            OptimConfig::Adam {
                lr,
                beta1,
                beta2,
                eps,
                lr_decay,
                lr_min,
            } => {
                bad(pos(lr), "dqn.optim.lr", "must be a positive number");
                for (b, k) in [(beta1, "dqn.optim.beta1"), (beta2, "dqn.optim.beta2")] {
                    bad(
                        b.is_finite() && (0.0..1.0).contains(&b),
                        k,
                        "must be in [0, 1)",
                    );
                }
                bad(pos(eps), "dqn.optim.eps", "must be a positive number");
                bad(
                    lr_decay.is_finite() && lr_decay > 0.0 && lr_decay <= 1.0,
                    "dqn.optim.lr_decay",
                    "must be in (0, 1]",
                );
                bad(
                    lr_min.is_finite() && lr_min >= 0.0,
                    "dqn.optim.lr_min",
                    "must be zero or more",
                );
            }
        }
        bad(
            self.preview.iter().all(|&k| k >= 1),
            "preview",
            "steps ahead must be at least 1",
        );
        bad(
            self.fine_scale.is_none_or(|s| s.is_finite() && s > 0.0),
            "fine_scale",
            "must be a positive number (or null)",
        );
        out.extend(self.state_problem());
        out
    }

    /// A state layout the canonical frame cannot serve, as (key, why).
    fn state_problem(&self) -> Option<(String, String)> {
        let pairs = self.frame == Frame::Relative && !self.own_reading && self.position_fix;
        (self.symmetric && !pairs).then(|| {
            (
                "symmetric".to_string(),
                "needs frame \"relative\", own_reading false and position_fix true (every element an x, y pair)".to_string(),
            )
        })
    }
}

/// serde_json appends " at line L column C"; the line is reported apart.
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(k) => msg[..k].to_string(),
        None => msg.to_string(),
    }
}

/// The line of a dotted key in JSON text: each segment's `"name"` looked
/// for after the previous one's (good enough for a preset file; 0 if absent).
fn json_line_of(text: &str, key: &str) -> usize {
    let mut at = 0;
    for seg in key.split('.') {
        match text[at..].find(&format!("\"{seg}\"")) {
            Some(k) => at += k,
            None => return 0,
        }
    }
    text[..at].matches('\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(p: &Preset) -> String {
        serde_json::to_string_pretty(p).unwrap()
    }

    #[test]
    fn shipped_presets_pass_their_own_checks_and_round_trip() {
        for p in [Preset::paper(), Preset::paper_relative(), Preset::tuned()] {
            assert_eq!(p.problems(), vec![]);
            assert_eq!(Preset::from_json_str("p.json", &json(&p)).unwrap(), p);
        }
    }

    #[test]
    fn regression_preset_unknown_key_is_refused_with_its_path_and_line() {
        let text = json(&Preset::tuned()).replacen("\"batch\"", "\"batchh\"", 1);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        assert_eq!(e.0.len(), 1);
        assert_eq!(e.0[0].key, "dqn.batchh");
        assert!(e.0[0].message.contains("unknown field `batchh`"), "{e}");
        assert_eq!(e.0[0].line, json_line_of(&text, "dqn.batchh"));
        assert!(e.0[0].line > 1);
        let text = json(&Preset::tuned()).replacen("\"squash\"", "\"squish\"", 1);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        assert_eq!(e.0[0].key, "squish");
    }

    #[test]
    fn regression_preset_zero_batch_and_zero_replay_are_refused_together() {
        let mut p = Preset::tuned();
        p.dqn.batch = 0;
        p.dqn.replay_capacity = 0;
        p.dqn.gamma = 1.5;
        let text = json(&p);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        let keys: Vec<&str> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, vec!["dqn.batch", "dqn.replay_capacity", "dqn.gamma"]);
        for x in &e.0 {
            assert_eq!(x.file, "p.json");
            assert_eq!(x.line, json_line_of(&text, &x.key));
            assert!(x.line > 0, "{x}");
        }
    }

    #[test]
    fn a_demonstrator_polish_past_an_episode_is_refused_at_its_key() {
        let mut p = Preset::tuned();
        if let Some(d) = p.dqn.demo.as_mut() {
            d.polish = 401;
        }
        let text = json(&p);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        assert!(e.0.len() == 1 && e.0[0].key == "dqn.demo.polish", "{e}");
        assert_eq!(e.0[0].line, json_line_of(&text, "dqn.demo.polish"));
        // A preset written before the key existed reads as unpolished.
        let mut v = serde_json::to_value(Preset::tuned()).unwrap();
        let demo = v["dqn"]["demo"].as_object_mut().unwrap();
        assert!(demo.remove("polish").is_some());
        let old = serde_json::to_string_pretty(&v).unwrap();
        assert_eq!(
            Preset::from_json_str("p.json", &old).unwrap(),
            Preset::tuned()
        );
    }

    #[test]
    fn a_symmetric_state_with_the_own_reading_is_refused_at_its_key() {
        let mut p = Preset::tuned();
        p.own_reading = true;
        let text = json(&p);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        assert!(e.0.len() == 1 && e.0[0].key == "symmetric", "{e}");
        assert_eq!(e.0[0].line, json_line_of(&text, "symmetric"));
    }

    #[test]
    fn a_wrong_type_names_its_key() {
        let text = json(&Preset::tuned()).replacen("\"gamma\": 0.98", "\"gamma\": \"high\"", 1);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        assert_eq!(e.0[0].key, "dqn.gamma");
        assert!(e.0[0].line > 1);
    }

    #[test]
    fn bad_shaping_values_are_refused_at_their_keys() {
        let mut p = Preset::tuned();
        p.dqn.shaping = Some(crate::learn::dqn::Shaping {
            per_metre: -1.0,
            cap: 0.0,
        });
        let text = json(&p);
        let e = Preset::from_json_str("p.json", &text).unwrap_err();
        let keys: Vec<&str> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, vec!["dqn.shaping.per_metre", "dqn.shaping.cap"]);
    }
}
