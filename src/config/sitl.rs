//! `config/sitl.toml`: raw serde structs, then validation that names the
//! file, line and key of every error at once (vector's "compile, don't
//! just parse").

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::core::diag::{Source, SourceErrors};
use crate::core::sensors::SensorKind;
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
    pub spacing: f64,
    pub takeoff_alt: f64,
    pub mission_speed: f64,
    pub control: Control,
}

impl Default for SwarmSection {
    fn default() -> Self {
        SwarmSection {
            vehicles: 5,
            sysid_base: 1,
            flavour: Flavour::ArduPilot,
            sensor: SensorKind::Localization,
            model: String::new(),
            formation: "figure-eight-5".into(),
            home: [47.397742, 8.545594, 488.0],
            spacing: 3.0,
            takeoff_alt: 10.0,
            mission_speed: 3.0,
            control: Control::Agent,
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
}

impl Default for SitlConfig {
    fn default() -> Self {
        SitlConfig {
            swarm: SwarmSection::default(),
            clock: ClockSection::default(),
            link: LinkSection::default(),
            streams: default_rates(),
        }
    }
}

impl SitlConfig {
    pub fn embedded() -> SitlConfig {
        SitlConfig::from_toml_str("<embedded>/config/sitl.toml", EMBEDDED_SITL_CONFIG)
            .expect("the shipped config is valid (tested)")
    }

    pub fn from_toml_str(origin: &str, text: &str) -> Result<SitlConfig, SourceErrors> {
        let src = Source::new(origin, text);
        let mut cfg: SitlConfig =
            toml::from_str(text).map_err(|e| SourceErrors::from(src.from_toml(&e)))?;
        // Streams not named keep their defaults.
        let mut rates = default_rates();
        rates.extend(std::mem::take(&mut cfg.streams));
        cfg.streams = rates;
        let mut errs = Vec::new();
        let mut bad = |table: &str, key: &str, msg: String| {
            errs.push(src.error(src.span_of_key(table, key), format!("{table}.{key}"), msg));
        };
        let s = &cfg.swarm;
        if s.vehicles == 0 || s.sysid_base == 0 || s.sysid_base as usize + s.vehicles - 1 > 254 {
            bad(
                "swarm",
                "vehicles",
                format!(
                    "{} vehicles from system id {} do not fit in 1..=254",
                    s.vehicles, s.sysid_base
                ),
            );
        }
        if !(s.home[0].abs() <= 90.0 && s.home[1].abs() <= 180.0 && s.home[2].is_finite()) {
            bad(
                "swarm",
                "home",
                format!("not a lat, lon, alt: {:?}", s.home),
            );
        }
        for (k, v, lo, hi) in [
            ("spacing", s.spacing, 0.0, 1000.0),
            ("takeoff_alt", s.takeoff_alt, 0.5, 100.0),
            ("mission_speed", s.mission_speed, 0.1, 20.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                bad("swarm", k, format!("must be in [{lo}, {hi}], got {v}"));
            }
        }
        if !(cfg.clock.speedup.is_finite()
            && cfg.clock.speedup > 0.0
            && cfg.clock.speedup <= 1000.0)
        {
            bad(
                "clock",
                "speedup",
                format!("must be in (0, 1000], got {}", cfg.clock.speedup),
            );
        }
        for e in &cfg.link.endpoints {
            if let Err(x) = e.parse::<EndpointUrl>() {
                bad("link", "endpoints", x.to_string());
            }
        }
        if !(cfg.link.keepalive.is_finite()
            && cfg.link.keepalive > 0.0
            && cfg.link.keepalive <= 5.0)
        {
            bad(
                "link",
                "keepalive",
                format!("must be in (0, 5] s, got {}", cfg.link.keepalive),
            );
        }
        if !(cfg.link.stats_interval.is_finite() && cfg.link.stats_interval >= 0.0) {
            bad("link", "stats_interval", "must be >= 0 s".into());
        }
        for (k, &v) in &cfg.streams {
            if !STREAMS.iter().any(|(_, n)| n == k) {
                let names: Vec<&str> = STREAMS.iter().map(|(_, n)| *n).collect();
                bad(
                    "streams",
                    k,
                    format!("unknown stream `{k}` (known: {})", names.join(", ")),
                );
            } else if !(v.is_finite() && (0.0..=50.0).contains(&v)) {
                bad("streams", k, format!("rate must be in [0, 50] Hz, got {v}"));
            }
        }
        if errs.is_empty() {
            Ok(cfg)
        } else {
            Err(SourceErrors(errs))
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
    fn errors_name_line_and_key() {
        let e = SitlConfig::from_toml_str(
            "x.toml",
            "[swarm]\nvehicles = 300\n[link]\nendpoints = [\"serial:/dev/x\"]\n[streams]\nBOGUS = 1.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("x.toml:2") && e.contains("swarm.vehicles"),
            "{e}"
        );
        assert!(
            e.contains("x.toml:4") && e.contains("link.endpoints"),
            "{e}"
        );
        assert!(e.contains("x.toml:6") && e.contains("streams.BOGUS"), "{e}");
        let e = SitlConfig::from_toml_str("y.toml", "[swarm]\nflavor = \"px4\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y.toml:2") && e.contains("flavor"), "{e}");
    }
}
