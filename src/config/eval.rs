//! Configuration files (`config/*.toml`). Raw serde structs with
//! `deny_unknown_fields` and a default for every key, then a validation pass
//! that collects every problem, each naming file, line and key.

use serde::{Deserialize, Serialize};

use crate::core::diag::{Source, SourceErrors};
use crate::core::policy::classical::ClassicalGains;
use crate::core::policy::oracle::{default_grid, OracleSetting};
use crate::core::sensors::{Frame, ObsSpec, SensorKind, DEFAULT_LANDMARKS};
use crate::core::sim::SimParams;

/// The shipped evaluation config, compiled in: `swarmgate eval` runs on it
/// when no `--config` is given.
pub const EMBEDDED_EVAL_CONFIG: &str = include_str!("../../config/eval.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Four landmark positions [x north, y east], m.
    pub landmarks: [[f64; 2]; 4],
    pub pos_scale: f64,
    pub vel_scale: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        let p = ObsSpec::paper(SensorKind::Localization);
        SensorConfig {
            landmarks: DEFAULT_LANDMARKS,
            pos_scale: p.pos_scale,
            vel_scale: p.vel_scale,
        }
    }
}

impl SensorConfig {
    /// The paper's state layout for `sensor` with these landmarks and scales.
    pub fn paper_spec(&self, sensor: SensorKind) -> ObsSpec {
        ObsSpec {
            sensor,
            frame: Frame::Absolute,
            landmarks: self.landmarks,
            preview: vec![],
            pos_scale: self.pos_scale,
            vel_scale: self.vel_scale,
            slot_velocity: false,
            fine_scale: None,
            squash: false,
            own_reading: true,
            position_fix: false,
            symmetric: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OracleConfig {
    /// Hold schedules searched; the oracle's figure is the best of them
    /// and of the beam searches.
    pub grid: Vec<Vec<usize>>,
    /// Widths of the whole-episode beam searches (none: `[]`).
    pub beam: Vec<usize>,
    /// Hold schedule of the receding-horizon oracle whose rollout anchors
    /// every beam (`[]`: the classical rollout alone).
    pub beam_anchor: Vec<usize>,
    /// The beams' plans are polished by a local search whose paired moves
    /// span at most this many steps (0: not polished).
    pub polish: usize,
}

/// The largest beam width accepted: a million-state beam already takes
/// minutes per vehicle.
pub const MAX_BEAM: usize = 1 << 20;

impl Default for OracleConfig {
    fn default() -> Self {
        OracleConfig {
            grid: default_grid().into_iter().map(|s| s.holds).collect(),
            beam: vec![DEFAULT_BEAM],
            beam_anchor: DEFAULT_BEAM_ANCHOR.to_vec(),
            polish: DEFAULT_POLISH,
        }
    }
}

/// The shipped beam width and anchor (config/eval.toml).
pub const DEFAULT_BEAM: usize = 2048;
pub const DEFAULT_BEAM_ANCHOR: [usize; 0] = [];
/// The shipped reach of the local search on the beam's plan.
pub const DEFAULT_POLISH: usize = 0;
pub use crate::core::policy::polish::MAX_REACH as MAX_POLISH;

impl OracleConfig {
    pub fn settings(&self) -> Vec<OracleSetting> {
        self.grid
            .iter()
            .map(|h| OracleSetting::new(h))
            .chain(
                self.beam
                    .iter()
                    .map(|&w| OracleSetting::beam(w, &self.beam_anchor).polished(self.polish)),
            )
            .collect()
    }
}

impl OracleConfig {
    /// What is wrong with the oracle table, as (key, why).
    fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let mut bad = |key: &'static str, msg: String| out.push((key, msg));
        if self.grid.is_empty() && self.beam.is_empty() {
            bad(
                "grid",
                "needs at least one hold schedule (or a beam width)".into(),
            );
        }
        if !self.beam_anchor.is_empty() {
            let text: Vec<String> = self.beam_anchor.iter().map(|x| x.to_string()).collect();
            if let Err(m) = OracleSetting::parse(&text.join(",")) {
                bad("beam_anchor", m);
            }
        }
        for &w in &self.beam {
            if !(1..=MAX_BEAM).contains(&w) {
                bad("beam", format!("a beam width is 1 to {MAX_BEAM}, got {w}"));
            }
        }
        if self.polish > MAX_POLISH {
            bad(
                "polish",
                format!(
                    "the local search reach is 0 to {MAX_POLISH} steps, got {}",
                    self.polish
                ),
            );
        }
        for h in &self.grid {
            let text: Vec<String> = h.iter().map(|x| x.to_string()).collect();
            if let Err(m) = OracleSetting::parse(&text.join(",")) {
                bad("grid", m);
            }
        }
        out
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSettings {
    /// Episodes per formation and policy.
    pub seeds: usize,
    /// Master seed: episode start positions derive from it.
    pub seed: u64,
    /// Tracking error is the mean distance to the slot from this time on, s.
    pub settle_time: f64,
    /// "Reached" means within this distance of the slot, m.
    pub reach_distance: f64,
}

impl Default for EvalSettings {
    fn default() -> Self {
        EvalSettings {
            seeds: 10,
            seed: 0,
            settle_time: 20.0,
            reach_distance: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub sim: SimParams,
    pub sensors: SensorConfig,
    pub classical: ClassicalGains,
    pub oracle: OracleConfig,
    pub eval: EvalSettings,
}

impl Config {
    pub fn embedded() -> Config {
        Config::from_toml_str("<embedded>/config/eval.toml", EMBEDDED_EVAL_CONFIG)
            .expect("the shipped config is valid (tested)")
    }

    pub fn from_toml_str(origin: &str, text: &str) -> Result<Config, SourceErrors> {
        let src = Source::new(origin, text);
        let cfg: Config =
            toml::from_str(text).map_err(|e| SourceErrors::from(src.from_toml(&e)))?;
        let mut errs = Vec::new();
        let mut bad = |table: &str, key: &str, msg: String| {
            errs.push(src.error(src.span_of_key(table, key), format!("{table}.{key}"), msg));
        };
        let s = &cfg.sim;
        if !(s.dt.is_finite() && s.dt > 0.0 && s.dt <= 10.0) {
            bad("sim", "dt", format!("must be in (0, 10] s, got {}", s.dt));
        }
        if !(s.a_max.is_finite() && s.a_max > 0.0) {
            bad(
                "sim",
                "a_max",
                format!("must be a positive acceleration, got {}", s.a_max),
            );
        }
        if s.episode_steps == 0 || s.episode_steps > 1_000_000 {
            bad(
                "sim",
                "episode_steps",
                format!("must be 1 ..= 1000000, got {}", s.episode_steps),
            );
        }
        if !(s.spawn_half_width.is_finite() && s.spawn_half_width >= 0.0) {
            bad(
                "sim",
                "spawn_half_width",
                format!("must be >= 0 m, got {}", s.spawn_half_width),
            );
        }
        if !s.start_time.is_finite() {
            bad("sim", "start_time", "must be finite".into());
        }
        let se = &cfg.sensors;
        if se.landmarks.iter().flatten().any(|v| !v.is_finite()) {
            bad("sensors", "landmarks", "positions must be finite".into());
        } else if !crate::core::sensors::landmarks_fix_position(&se.landmarks) {
            bad(
                "sensors",
                "landmarks",
                "the four landmarks lie on one line: distances to them cannot fix a position"
                    .into(),
            );
        }
        for (k, v) in [("pos_scale", se.pos_scale), ("vel_scale", se.vel_scale)] {
            if !(v.is_finite() && v > 0.0) {
                bad("sensors", k, format!("must be positive, got {v}"));
            }
        }
        for (k, v) in [("kp", cfg.classical.kp), ("kd", cfg.classical.kd)] {
            if !(v.is_finite() && v >= 0.0) {
                bad(
                    "classical",
                    k,
                    format!("must be a finite gain >= 0, got {v}"),
                );
            }
        }
        for (key, msg) in cfg.oracle.problems() {
            bad("oracle", key, msg);
        }
        let e = &cfg.eval;
        if e.seeds == 0 {
            bad("eval", "seeds", "must be at least 1".into());
        }
        if !(e.settle_time.is_finite() && e.settle_time >= 0.0) {
            bad(
                "eval",
                "settle_time",
                format!("must be >= 0 s, got {}", e.settle_time),
            );
        } else if s.dt > 0.0 && e.settle_time >= s.dt * s.episode_steps as f64 {
            bad(
                "eval",
                "settle_time",
                format!(
                    "{} s is not inside the {} s episode",
                    e.settle_time,
                    s.dt * s.episode_steps as f64
                ),
            );
        }
        if !(e.reach_distance.is_finite() && e.reach_distance > 0.0) {
            bad(
                "eval",
                "reach_distance",
                format!("must be positive, got {}", e.reach_distance),
            );
        }
        if errs.is_empty() {
            Ok(cfg)
        } else {
            Err(SourceErrors(errs))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_documents_the_defaults() {
        // Every key in config/eval.toml has its default value, so the file is
        // the documentation of the defaults and cannot drift from the code.
        assert_eq!(Config::embedded(), Config::default());
    }

    #[test]
    fn landmarks_on_one_line_are_refused_at_their_line() {
        let text =
            "[sensors]\nlandmarks = [[0.0, 0.0], [10.0, 10.0], [20.0, 20.0], [-5.0, -5.0]]\n";
        let e = Config::from_toml_str("c.toml", text).unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (2, "sensors.landmarks"));
        assert!(e.0[0].message.contains("one line"), "{}", e.0[0]);
        let square =
            "[sensors]\nlandmarks = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]]\n";
        assert!(Config::from_toml_str("c.toml", square).is_ok());
    }

    #[test]
    fn bad_beam_settings_are_refused_at_their_line() {
        let e = Config::from_toml_str("c.toml", "[oracle]\nbeam = [0]\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (2, "oracle.beam"));
        let e = Config::from_toml_str("c.toml", "[oracle]\n\nbeam_anchor = [0, 2]\n").unwrap_err();
        assert_eq!(
            (e.0[0].line, e.0[0].key.as_str()),
            (3, "oracle.beam_anchor")
        );
        let e = Config::from_toml_str("c.toml", "[oracle]\ngrid = []\nbeam = []\n").unwrap_err();
        assert_eq!(e.0[0].key.as_str(), "oracle.grid");
        let e = Config::from_toml_str("c.toml", "[oracle]\n\npolish = 401\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (3, "oracle.polish"));
        let c = Config::from_toml_str("c.toml", "[oracle]\nbeam = [16]\npolish = 40\n").unwrap();
        let names: Vec<String> = c.oracle.settings().into_iter().map(|s| s.name).collect();
        assert!(names.contains(&"beam16+polish40".to_string()), "{names:?}");
        let c = Config::from_toml_str(
            "c.toml",
            "[oracle]\ngrid = []\nbeam = [16]\nbeam_anchor = [1, 2]\n",
        )
        .unwrap();
        let names: Vec<String> = c.oracle.settings().into_iter().map(|s| s.name).collect();
        assert_eq!(names, ["beam16+H3[1-2]"]);
    }

    #[test]
    fn errors_name_file_line_and_key() {
        let e = Config::from_toml_str("c.toml", "[sim]\ndt = 0.1\na_max = -2\n").unwrap_err();
        assert_eq!(
            e.0[0].to_string(),
            "c.toml:3: key `sim.a_max`: must be a positive acceleration, got -2"
        );
        let e =
            Config::from_toml_str("c.toml", "[sim]\ndt = 0.1\n\n[eval]\nseedz = 3\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (5, "eval.seedz"));
        let e = Config::from_toml_str("c.toml", "[sim]\ndt = \"fast\"\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (2, "sim.dt"));
        let e =
            Config::from_toml_str("c.toml", "[eval]\nseeds = 0\nreach_distance = 0\n").unwrap_err();
        assert_eq!(e.0.len(), 2);
    }
}
