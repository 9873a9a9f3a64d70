//! `config/sitl.toml`: raw serde structs, then validation that names the
//! file, line and key of every error at once (vector's "compile, don't
//! just parse").

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::network::{NetworkSection, NETWORK_MAX};
use crate::core::diag::{Source, SourceError, SourceErrors};
use crate::core::formation::FormationSet;
use crate::core::sensors::SensorKind;
use crate::mav::params::Seat;
use crate::mav::url::EndpointUrl;
use crate::mav::vehicle::{Flavour, STREAMS};

pub const EMBEDDED_SITL_CONFIG: &str = include_str!("../../config/sitl.toml");

/// Who flies the vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Control {
    /// One in-process agent instance per vehicle.
    Agent,
    /// External acceleration setpoints (`swarmgate agent`, PX4 offboard
    /// style); the vehicle's own position controller holds otherwise.
    External,
}

/// A problem with a value: (`table.key`, why).
pub type KeyProblem = (String, String);

/// Where vehicles start on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spawn {
    /// A row for up to [`ROW_SPAWN_MAX`] vehicles, a grid beyond.
    Auto,
    /// One row east of home, centred on it.
    Row,
    /// A square grid centred on home (as many columns as rows).
    Grid,
}

/// The most vehicles `spawn = "auto"` puts in a row: a row of 250 at 3 m
/// is 750 m long, minutes of flight from one end to the formation.
pub const ROW_SPAWN_MAX: usize = 10;

impl Spawn {
    /// Start point of vehicle `i` of `n`, north and east of home, m.
    pub fn place(self, i: usize, n: usize, spacing: f64) -> [f64; 2] {
        let grid = match self {
            Spawn::Auto => n > ROW_SPAWN_MAX,
            Spawn::Row => false,
            Spawn::Grid => true,
        };
        if !grid {
            return [0.0, (i as f64 - (n as f64 - 1.0) / 2.0) * spacing];
        }
        let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
        let rows = n.div_ceil(cols);
        [
            ((i / cols) as f64 - (rows as f64 - 1.0) / 2.0) * spacing,
            ((i % cols) as f64 - (cols as f64 - 1.0) / 2.0) * spacing,
        ]
    }
}

/// One `[[group]]`: consecutive vehicles that fly one formation together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupSection {
    /// A library formation that allows `vehicles`.
    pub formation: String,
    pub vehicles: usize,
    /// Formation origin, north and east of home, m.
    #[serde(default)]
    pub origin: [f64; 2],
}

/// The shortest and longest rollout horizons, s: two control steps (one
/// step leaves no other action to try), and a minute (each vehicle flies
/// one flight that long every step).
pub const ROLLOUT_MIN: f64 = 0.2;
pub const ROLLOUT_MAX: f64 = 60.0;

/// How many vehicles fly rollouts by default: at about 1 ms of one core
/// per decision and 10 decisions a second, 16 vehicles took 20% of a
/// core in real time (measured on a 2.45 GHz Zen 3).
pub const ROLLOUT_VEHICLES: usize = 16;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwarmSection {
    pub vehicles: usize,
    pub sysid_base: u8,
    pub flavour: Flavour,
    pub sensor: SensorKind,
    pub model: String,
    pub formation: String,
    pub home: [f64; 3],
    pub spawn: Spawn,
    pub spacing: f64,
    pub takeoff_alt: f64,
    pub mission_speed: f64,
    pub control: Control,
    /// Decision-time rollouts of the agents over this many seconds (0:
    /// the greedy agents).
    pub rollout: f64,
    /// The most vehicles that fly rollouts: a larger swarm flies the
    /// greedy agents, since each rollout decision costs about a
    /// millisecond of one core (0: never).
    pub rollout_vehicles: usize,
}

impl SwarmSection {
    /// The rollout horizon the agents fly, s (0: the greedy agents):
    /// `rollout` while the swarm has at most `rollout_vehicles` vehicles.
    pub fn rollout_flown(&self) -> f64 {
        let agents = self.control == Control::Agent;
        if agents && self.vehicles <= self.rollout_vehicles {
            self.rollout
        } else {
            0.0
        }
    }
}

impl Default for SwarmSection {
    fn default() -> Self {
        SwarmSection {
            vehicles: 5,
            sysid_base: 1,
            flavour: Flavour::ArduPilot,
            sensor: SensorKind::Localization,
            model: String::new(),
            formation: "figure-eight".into(),
            home: [47.397742, 8.545594, 488.0],
            spawn: Spawn::Auto,
            spacing: 3.0,
            takeoff_alt: 10.0,
            mission_speed: 3.0,
            control: Control::Agent,
            rollout: crate::learn::rollout::DEFAULT_HORIZON_S,
            rollout_vehicles: ROLLOUT_VEHICLES,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockSection {
    pub speedup: f64,
    pub lockstep: bool,
}

impl Default for ClockSection {
    fn default() -> Self {
        ClockSection {
            speedup: 1.0,
            lockstep: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkSection {
    pub endpoints: Vec<String>,
    pub keepalive: f64,
    pub stats_interval: f64,
}

impl Default for LinkSection {
    fn default() -> Self {
        LinkSection {
            endpoints: vec!["udpout:127.0.0.1:14550".into()],
            keepalive: 1.0,
            stats_interval: 10.0,
        }
    }
}

pub fn default_rates() -> BTreeMap<String, f64> {
    [
        ("HEARTBEAT", 1.0),
        ("SYS_STATUS", 1.0),
        ("SYSTEM_TIME", 0.0),
        ("GPS_RAW_INT", 1.0),
        ("VFR_HUD", 1.0),
        ("ATTITUDE", 4.0),
        ("LOCAL_POSITION_NED", 4.0),
        ("GLOBAL_POSITION_INT", 4.0),
        ("MISSION_CURRENT", 1.0),
        ("POSITION_TARGET_LOCAL_NED", 4.0),
        ("HOME_POSITION", 0.2),
        ("EXTENDED_SYS_STATE", 1.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SitlConfig {
    pub swarm: SwarmSection,
    pub clock: ClockSection,
    pub link: LinkSection,
    pub streams: BTreeMap<String, f64>,
    /// `[[group]]` tables; none: the whole swarm is one group flying
    /// `swarm.formation`.
    pub group: Vec<GroupSection>,
    /// `[[network]]` tables; none: one network, or networks of 250 on
    /// shifted ports for a larger swarm (see `config::network`).
    pub network: Vec<NetworkSection>,
}

impl Default for SitlConfig {
    fn default() -> Self {
        SitlConfig {
            group: Vec::new(),
            network: Vec::new(),
            swarm: SwarmSection::default(),
            clock: ClockSection::default(),
            link: LinkSection::default(),
            streams: default_rates(),
        }
    }
}

/// The `swarmgate sitl` flags that override the configuration, as typed
/// on the command line (the second source a plan is compiled from).
#[derive(Debug, Default, Clone)]
pub struct SitlFlags {
    pub vehicles: Option<usize>,
    pub sysid_base: Option<u8>,
    pub flavour: Option<String>,
    pub sensor: Option<SensorKind>,
    pub formation: Option<String>,
    /// `LAT,LON,ALT`.
    pub home: Option<String>,
    pub speedup: Option<f64>,
    pub lockstep: bool,
    pub external: bool,
    /// Replace the configured list when not empty.
    pub endpoints: Vec<String>,
    /// `NAME=HZ`, each over the configured rate.
    pub rates: Vec<String>,
    /// Model file path over `swarm.model`.
    pub model: Option<String>,
    /// Rollout horizon, s, over `swarm.rollout`.
    pub rollout: Option<f64>,
    /// Over `swarm.rollout_vehicles`.
    pub rollout_vehicles: Option<usize>,
    /// Simulation seconds to run (flag only).
    pub duration: Option<f64>,
    /// `FORMATION:COUNT[@NORTH,EAST]`, replacing the `[[group]]` tables
    /// when not empty.
    pub groups: Vec<String>,
}

/// A `--group FORMATION:COUNT[@NORTH,EAST]` flag's value.
fn parse_group(text: &str) -> Result<GroupSection, String> {
    let usage = || format!("`{text}`: expected FORMATION:COUNT or FORMATION:COUNT@NORTH,EAST");
    let (head, origin) = match text.split_once('@') {
        Some((h, o)) => {
            let (n, e) = o.split_once(',').ok_or_else(usage)?;
            let n: f64 = n.trim().parse().map_err(|_| usage())?;
            let e: f64 = e.trim().parse().map_err(|_| usage())?;
            (h, [n, e])
        }
        None => (text, [0.0, 0.0]),
    };
    let (formation, count) = head.rsplit_once(':').ok_or_else(usage)?;
    let vehicles = count.trim().parse().map_err(|_| usage())?;
    if formation.trim().is_empty() {
        return Err(usage());
    }
    Ok(GroupSection {
        formation: formation.trim().to_string(),
        vehicles,
        origin,
    })
}

/// The swarm's own groups when no `[[group]]` tables are given: one group
/// flying `formation` with every vehicle, or, for more vehicles than a
/// scaling formation allows, groups of its largest count side by side east
/// of home (one formation's width and 20 m apart), so every vehicle flies.
/// Returns (vehicles, origin) per group.
fn split_swarm(library: &FormationSet, formation: &str, n: usize) -> Vec<(usize, [f64; 2])> {
    let whole = vec![(n, [0.0, 0.0])];
    let Some(idx) = library.index_of(formation) else {
        return whole;
    };
    let (lo, hi) = library.formations[idx].counts;
    if lo == hi || n <= hi {
        return whole;
    }
    let Ok(f) = library.instance(idx, hi) else {
        return whole;
    };
    // The east extent over a minute of flight, sampled each second.
    let (mut west, mut east) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..f.vehicles {
        for t in 0..=60 {
            let p = f.position(i, t as f64);
            west = west.min(p.y);
            east = east.max(p.y);
        }
    }
    let pitch = if east > west { east - west } else { 0.0 } + 20.0;
    let groups = n.div_ceil(hi);
    (0..groups)
        .map(|k| {
            let count = hi.min(n - k * hi);
            (
                count,
                [0.0, (k as f64 - (groups as f64 - 1.0) / 2.0) * pitch],
            )
        })
        .collect()
}

/// A compiled SITL configuration and where each value came from, so checks
/// made later (against the loaded library and model) name the flag or the
/// file key of the value they refuse.
#[derive(Debug, Clone)]
pub struct SitlPlan {
    pub config: SitlConfig,
    origin: String,
    text: String,
    /// `table.key` -> the flag that set it.
    set_by: BTreeMap<String, &'static str>,
}

/// An error about a flag's value (no file, no line).
pub fn flag_error(flag: &str, message: String) -> SourceError {
    SourceError {
        file: "command line".into(),
        line: 0,
        key: flag.into(),
        message,
    }
}

impl SitlPlan {
    /// An error about the value at `key` (`table.key`), placed at the flag
    /// that set it or at its line in the file.
    pub fn error(&self, key: &str, message: String) -> SourceError {
        let flag = self.set_by.get(key).or_else(|| match key {
            // One check covers both; blame the flag that moved either.
            "swarm.vehicles" => self.set_by.get("swarm.sysid_base"),
            _ => None,
        });
        if let Some(flag) = flag {
            return flag_error(flag, message);
        }
        let src = Source::new(&self.origin, &self.text);
        let (table, k) = key.split_once('.').unwrap_or(("", key));
        src.error(src.span_of_key(table, k), key, message)
    }

    /// Applies the flags; errors in the flags' own text come back.
    fn apply(&mut self, f: &SitlFlags) -> Vec<SourceError> {
        let mut errs = vec![];
        let c = &mut self.config;
        let set = &mut self.set_by;
        if let Some(v) = f.vehicles {
            c.swarm.vehicles = v;
            set.insert("swarm.vehicles".into(), "--vehicles");
        }
        if let Some(v) = f.sysid_base {
            c.swarm.sysid_base = v;
            set.insert("swarm.sysid_base".into(), "--sysid-base");
        }
        if let Some(v) = &f.flavour {
            match v.parse() {
                Ok(x) => c.swarm.flavour = x,
                Err(e) => errs.push(flag_error("--flavour", e)),
            }
        }
        if let Some(v) = f.sensor {
            c.swarm.sensor = v;
            set.insert("swarm.sensor".into(), "--sensor");
        }
        if let Some(v) = &f.formation {
            c.swarm.formation = v.clone();
            set.insert("swarm.formation".into(), "--formation");
        }
        if !f.groups.is_empty() {
            c.group.clear();
            for (k, g) in f.groups.iter().enumerate() {
                match parse_group(g) {
                    Ok(g) => c.group.push(g),
                    Err(m) => errs.push(flag_error("--group", m)),
                }
                for key in ["formation", "vehicles", "origin"] {
                    set.insert(format!("group[{k}].{key}"), "--group");
                }
            }
            // The groups say how many vehicles there are, unless
            // --vehicles says it too (then the two must agree).
            if f.vehicles.is_none() {
                c.swarm.vehicles = c.group.iter().map(|g| g.vehicles).sum();
                set.insert("swarm.vehicles".into(), "--group");
            }
        }
        if let Some(h) = &f.home {
            let v: Vec<f64> = h.split(',').filter_map(|x| x.trim().parse().ok()).collect();
            if v.len() == 3 {
                c.swarm.home = [v[0], v[1], v[2]];
                set.insert("swarm.home".into(), "--home");
            } else {
                errs.push(flag_error("--home", format!("`{h}`: expected LAT,LON,ALT")));
            }
        }
        if let Some(v) = f.speedup {
            c.clock.speedup = v;
            set.insert("clock.speedup".into(), "--speedup");
        }
        if f.lockstep {
            c.clock.lockstep = true;
        }
        if f.external {
            c.swarm.control = Control::External;
        }
        if !f.endpoints.is_empty() {
            c.link.endpoints = f.endpoints.clone();
            set.insert("link.endpoints".into(), "--endpoint");
        }
        if let Some(m) = &f.model {
            c.swarm.model = m.clone();
            set.insert("swarm.model".into(), "--model");
        }
        if let Some(r) = f.rollout {
            c.swarm.rollout = r;
            set.insert("swarm.rollout".into(), "--rollout-horizon");
        }
        if let Some(n) = f.rollout_vehicles {
            c.swarm.rollout_vehicles = n;
            set.insert("swarm.rollout_vehicles".into(), "--rollout-vehicles");
        }
        for r in &f.rates {
            let Some((name, hz)) = r.split_once('=') else {
                errs.push(flag_error("--rate", format!("`{r}`: expected NAME=HZ")));
                continue;
            };
            match hz.trim().parse::<f64>() {
                Ok(hz) => {
                    c.streams.insert(name.to_string(), hz);
                    set.insert(format!("streams.{name}"), "--rate");
                }
                Err(_) => errs.push(flag_error(
                    "--rate",
                    format!("`{r}`: `{hz}` is not a number"),
                )),
            }
        }
        errs
    }
}

impl SitlConfig {
    pub fn embedded() -> SitlConfig {
        SitlConfig::from_toml_str("<embedded>/config/sitl.toml", EMBEDDED_SITL_CONFIG)
            .expect("the shipped config is valid (tested)")
    }

    /// A file alone (no flags).
    pub fn from_toml_str(origin: &str, text: &str) -> Result<SitlConfig, SourceErrors> {
        SitlConfig::compile(origin, text, &SitlFlags::default()).map(|p| p.config)
    }

    /// The one way a SITL configuration is made: the file's text (the
    /// embedded one when no file is named), the flags over it, then every
    /// check at once. Each error names where its value came from: the flag
    /// that set it, or the file, line and key.
    pub fn compile(origin: &str, text: &str, flags: &SitlFlags) -> Result<SitlPlan, SourceErrors> {
        let (plan, errs) = SitlConfig::compile_partial(origin, text, flags)?;
        if errs.is_empty() {
            Ok(plan)
        } else {
            Err(SourceErrors(errs))
        }
    }

    /// [`compile`](Self::compile), but the plan comes back beside its
    /// problems, so the caller can add the checks that need loaded files
    /// (library, model, key files) and report everything at once. Only a
    /// file that does not parse stops here.
    pub fn compile_partial(
        origin: &str,
        text: &str,
        flags: &SitlFlags,
    ) -> Result<(SitlPlan, Vec<SourceError>), SourceErrors> {
        let src = Source::new(origin, text);
        let mut cfg: SitlConfig =
            toml::from_str(text).map_err(|e| SourceErrors::from(src.from_toml(&e)))?;
        // Streams not named keep their defaults.
        let mut rates = default_rates();
        rates.extend(std::mem::take(&mut cfg.streams));
        cfg.streams = rates;
        let mut plan = SitlPlan {
            config: cfg,
            origin: origin.to_string(),
            text: text.to_string(),
            set_by: BTreeMap::new(),
        };
        let mut errs = plan.apply(flags);
        for (key, msg) in plan.config.problems() {
            errs.push(plan.error(&key, msg));
        }
        if let Some(d) = flags.duration {
            if !(d.is_finite() && d > 0.0) {
                errs.push(flag_error(
                    "--duration",
                    format!("{d}: must be a positive time in s"),
                ));
            }
        }
        Ok((plan, errs))
    }

    /// What is wrong with the values, as (`table.key`, why), in file order.
    fn problems(&self) -> Vec<(String, String)> {
        let mut out = vec![];
        let mut bad = |key: &str, msg: String| out.push((key.to_string(), msg));
        let s = &self.swarm;
        // Without `[[network]]` tables a network holds up to 250 vehicles
        // from `sysid_base`; the tables give their own system ids.
        let per_network = s.vehicles.min(NETWORK_MAX);
        if s.vehicles == 0
            || (self.network.is_empty()
                && (s.sysid_base == 0 || s.sysid_base as usize + per_network - 1 > 254))
        {
            bad(
                "swarm.vehicles",
                format!(
                    "{} vehicles from system id {} do not fit in 1..=254{}",
                    per_network,
                    s.sysid_base,
                    if s.vehicles > NETWORK_MAX {
                        " (each network of the split swarm)"
                    } else {
                        ""
                    }
                ),
            );
        }
        if !(s.home[0].abs() <= 90.0 && s.home[1].abs() <= 180.0 && s.home[2].is_finite()) {
            bad("swarm.home", format!("not a lat, lon, alt: {:?}", s.home));
        }
        for (k, v, lo, hi) in [
            ("swarm.spacing", s.spacing, 0.0, 1000.0),
            ("swarm.takeoff_alt", s.takeoff_alt, 0.5, 100.0),
            ("swarm.mission_speed", s.mission_speed, 0.1, 20.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                bad(k, format!("must be in [{lo}, {hi}], got {v}"));
            }
        }
        let r = s.rollout;
        if !(r == 0.0 || (r.is_finite() && (ROLLOUT_MIN..=ROLLOUT_MAX).contains(&r))) {
            bad(
                "swarm.rollout",
                format!(
                    "a horizon in seconds, 0 (off) or in [{ROLLOUT_MIN}, {ROLLOUT_MAX}], got {r}"
                ),
            );
        }
        for (k, g) in self.group.iter().enumerate() {
            if g.vehicles == 0 {
                bad(
                    &format!("group[{k}].vehicles"),
                    "a group needs at least one vehicle".into(),
                );
            }
            if !g.origin.iter().all(|x| x.is_finite() && x.abs() <= 1e5) {
                bad(
                    &format!("group[{k}].origin"),
                    format!("not a north, east offset within 100 km: {:?}", g.origin),
                );
            }
        }
        let total: usize = self.group.iter().map(|g| g.vehicles).sum();
        if !self.group.is_empty() && total != s.vehicles {
            bad(
                "group[0].vehicles",
                format!(
                    "the groups hold {total} vehicles but the swarm has {} (swarm.vehicles or --vehicles)",
                    s.vehicles
                ),
            );
        }
        let sp = self.clock.speedup;
        if !(sp.is_finite() && sp > 0.0 && sp <= 1000.0) {
            bad("clock.speedup", format!("must be in (0, 1000], got {sp}"));
        }
        for e in &self.link.endpoints {
            if let Err(x) = e.parse::<EndpointUrl>() {
                bad("link.endpoints", x.to_string());
            }
        }
        let ka = self.link.keepalive;
        if !(ka.is_finite() && ka > 0.0 && ka <= 5.0) {
            bad("link.keepalive", format!("must be in (0, 5] s, got {ka}"));
        }
        if !(self.link.stats_interval.is_finite() && self.link.stats_interval >= 0.0) {
            bad("link.stats_interval", "must be >= 0 s".into());
        }
        if s.vehicles > 0 {
            if let Err(e) = super::network::plan(self) {
                for (k, m) in e {
                    bad(&k, m);
                }
            }
        }
        for (k, &v) in &self.streams {
            if !STREAMS.iter().any(|(_, n)| n == k) {
                let names: Vec<&str> = STREAMS.iter().map(|(_, n)| *n).collect();
                bad(
                    &format!("streams.{k}"),
                    format!("unknown stream `{k}` (known: {})", names.join(", ")),
                );
            } else if !(v.is_finite() && (0.0..=50.0).contains(&v)) {
                bad(
                    &format!("streams.{k}"),
                    format!("rate must be in [0, 50] Hz, got {v}"),
                );
            }
        }
        out
    }

    /// Each vehicle's formation (by name) and seat in it, in vehicle
    /// order, or what is wrong as (`key`, why). Without `[[group]]` tables
    /// the swarm is one group flying `swarm.formation` (a formation that
    /// scales past its largest count is split into groups of it side by
    /// side). Every formation must allow its group's count: a fixed one
    /// flown by fewer vehicles than its slots would fly with holes in it.
    pub fn seats(&self, library: &FormationSet) -> Result<Vec<(String, Seat)>, Vec<KeyProblem>> {
        let s = &self.swarm;
        let groups: Vec<(&str, usize, [f64; 2], String)> = if self.group.is_empty() {
            split_swarm(library, &s.formation, s.vehicles)
                .into_iter()
                .map(|(n, origin)| (s.formation.as_str(), n, origin, "swarm".to_string()))
                .collect()
        } else {
            self.group
                .iter()
                .enumerate()
                .map(|(k, g)| {
                    (
                        g.formation.as_str(),
                        g.vehicles,
                        g.origin,
                        format!("group[{k}]"),
                    )
                })
                .collect()
        };
        let (mut seats, mut errs) = (Vec::new(), Vec::new());
        for (name, n, origin, table) in groups {
            let Some(idx) = library.index_of(name) else {
                errs.push((
                    format!("{table}.formation"),
                    format!(
                        "formation `{name}` is not in the library (known: {})",
                        library.names().join(", ")
                    ),
                ));
                continue;
            };
            let f = &library.formations[idx];
            let scales = f.counts.0 != f.counts.1;
            let explicit = table != "swarm";
            if !f.allows(n) {
                let key = if explicit {
                    format!("{table}.vehicles")
                } else {
                    "swarm.formation".into()
                };
                errs.push((
                    key,
                    format!("{name} is for {} vehicles, not {n}", f.counts_text()),
                ));
                continue;
            }
            if let Err(m) = library.instance(idx, n) {
                errs.push((format!("{table}.formation"), m));
                continue;
            }
            let count = if scales { n } else { 0 };
            seats.extend((0..n).map(|slot| {
                (
                    name.to_string(),
                    Seat {
                        slot,
                        count,
                        origin,
                    },
                )
            }));
        }
        if errs.is_empty() {
            Ok(seats)
        } else {
            Err(errs)
        }
    }

    /// Stream rates by message id.
    pub fn rates_by_id(&self) -> BTreeMap<u32, f64> {
        STREAMS
            .iter()
            .filter_map(|(id, name)| self.streams.get(*name).map(|&hz| (*id, hz)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_is_the_defaults() {
        assert_eq!(SitlConfig::embedded(), SitlConfig::default());
    }

    #[test]
    fn rollouts_are_flown_by_small_swarms_of_agents_only() {
        let mut s = SwarmSection::default();
        for (n, flown) in [(1, 10.0), (16, 10.0), (17, 0.0), (250, 0.0)] {
            s.vehicles = n;
            assert_eq!(s.rollout_flown(), flown, "{n} vehicles");
        }
        s.vehicles = 5;
        s.control = Control::External;
        assert_eq!(s.rollout_flown(), 0.0);
        s.control = Control::Agent;
        s.rollout_vehicles = 0;
        assert_eq!(s.rollout_flown(), 0.0);
    }

    #[test]
    fn errors_name_line_and_key() {
        let e = SitlConfig::from_toml_str(
            "x.toml",
            "[swarm]\nvehicles = 300\nsysid_base = 10\n[link]\nendpoints = [\"serial:/dev/x\"]\n[streams]\nBOGUS = 1.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("x.toml:2") && e.contains("swarm.vehicles"),
            "{e}"
        );
        assert!(
            e.contains("x.toml:5") && e.contains("link.endpoints"),
            "{e}"
        );
        assert!(e.contains("x.toml:7") && e.contains("streams.BOGUS"), "{e}");
        assert_eq!(e.matches("serial:/dev/x").count(), 1, "reported once: {e}");
        let e = SitlConfig::from_toml_str("y.toml", "[swarm]\nflavor = \"px4\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y.toml:2") && e.contains("flavor"), "{e}");
    }
}
