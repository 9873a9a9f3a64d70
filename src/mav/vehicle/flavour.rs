//! Autopilot flavours as clients see them: HEARTBEAT autopilot, mode
//! numbers, parameter encoding. ArduPilot-copter is the default because
//! MAVProxy's `mode NAME` only knows ArduPilot numbers; PX4 is selectable
//! for clients that expect it (MAVSDK, QGroundControl's PX4 views).

use ::mavlink::dialects::common::MavAutopilot;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Flavour {
    #[serde(alias = "apm")]
    ArduPilot,
    Px4,
}

impl std::str::FromStr for Flavour {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "ardupilot" | "apm" => Ok(Flavour::ArduPilot),
            "px4" => Ok(Flavour::Px4),
            o => Err(format!("unknown flavour `{o}` (ardupilot or px4)")),
        }
    }
}

/// Internal flight modes; each flavour names and numbers them its own way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// ArduPilot STABILIZE / PX4 MANUAL: on the ground before GUIDED; holds in the air.
    Stabilize,
    /// ArduPilot GUIDED / PX4 OFFBOARD-less HOLD: holds position, takes off on command.
    Guided,
    /// PX4 AUTO.TAKEOFF (ArduPilot takes off in GUIDED).
    Takeoff,
    /// ArduPilot LOITER / PX4 AUTO.LOITER: holds position.
    Loiter,
    /// ArduPilot AUTO / PX4 AUTO.MISSION: flies the stored mission.
    Auto,
    Rtl,
    Land,
    /// ArduPilot FOLLOW (23) / PX4 AUTO.FOLLOW_TARGET: flies the library formation slot.
    Formation,
    /// PX4 OFFBOARD: flies the external acceleration setpoints (ArduPilot
    /// takes them in GUIDED, so there it is GUIDED).
    Offboard,
}

// PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31.
const PX4_MANUAL: u32 = 1;
const PX4_POSCTL: u32 = 3;
const PX4_AUTO: u32 = 4;
const PX4_OFFBOARD: u32 = 6;
const PX4_AUTO_TAKEOFF: u32 = 2;
const PX4_AUTO_LOITER: u32 = 3;
const PX4_AUTO_MISSION: u32 = 4;
const PX4_AUTO_RTL: u32 = 5;
const PX4_AUTO_LAND: u32 = 6;
const PX4_AUTO_FOLLOW: u32 = 8;

fn px4(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

impl Flavour {
    pub fn autopilot(self) -> MavAutopilot {
        match self {
            Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        }
    }

    pub fn initial_mode(self) -> Mode {
        match self {
            Flavour::ArduPilot => Mode::Stabilize,
            Flavour::Px4 => Mode::Loiter,
        }
    }

    /// Modes in which arming is allowed (ArduPilot refuses AUTO/RTL/LAND
    /// without a mission start; we refuse RTL and LAND in both).
    pub fn armable(self, m: Mode) -> bool {
        !matches!(m, Mode::Rtl | Mode::Land)
    }

    pub fn encode_mode(self, m: Mode) -> u32 {
        match self {
            Flavour::ArduPilot => match m {
                Mode::Stabilize => 0,
                Mode::Auto => 3,
                Mode::Guided | Mode::Takeoff | Mode::Offboard => 4,
                Mode::Loiter => 5,
                Mode::Rtl => 6,
                Mode::Land => 9,
                Mode::Formation => 23,
            },
            Flavour::Px4 => match m {
                Mode::Stabilize => px4(PX4_MANUAL, 0),
                Mode::Guided => px4(PX4_POSCTL, 0),
                Mode::Takeoff => px4(PX4_AUTO, PX4_AUTO_TAKEOFF),
                Mode::Loiter => px4(PX4_AUTO, PX4_AUTO_LOITER),
                Mode::Auto => px4(PX4_AUTO, PX4_AUTO_MISSION),
                Mode::Rtl => px4(PX4_AUTO, PX4_AUTO_RTL),
                Mode::Land => px4(PX4_AUTO, PX4_AUTO_LAND),
                Mode::Formation => px4(PX4_AUTO, PX4_AUTO_FOLLOW),
                Mode::Offboard => px4(PX4_OFFBOARD, 0),
            },
        }
    }

    /// Mode from DO_SET_MODE (param2 = custom mode, param3 = PX4 sub mode)
    /// or SET_MODE (custom_mode as in HEARTBEAT, `sub` = None).
    pub fn decode_mode(self, custom: u32, sub: Option<u32>) -> Option<Mode> {
        match self {
            Flavour::ArduPilot => Some(match custom {
                0 => Mode::Stabilize,
                3 => Mode::Auto,
                4 => Mode::Guided,
                5 => Mode::Loiter,
                6 => Mode::Rtl,
                9 => Mode::Land,
                // BRAKE and POSHOLD hold position too.
                16 | 17 => Mode::Loiter,
                23 => Mode::Formation,
                _ => return None,
            }),
            Flavour::Px4 => {
                // DO_SET_MODE gives main/sub as numbers; SET_MODE packs them.
                let (main, sub) = match sub {
                    Some(s) => (custom, s),
                    None if custom > 0xffff => ((custom >> 16) & 0xff, custom >> 24),
                    None => (custom, 0),
                };
                Some(match (main, sub) {
                    (PX4_MANUAL, _) | (2, _) | (7, _) => Mode::Stabilize,
                    (PX4_POSCTL, _) => Mode::Guided,
                    (PX4_OFFBOARD, _) => Mode::Offboard,
                    (PX4_AUTO, PX4_AUTO_TAKEOFF) => Mode::Takeoff,
                    (PX4_AUTO, PX4_AUTO_LOITER) | (PX4_AUTO, 0) => Mode::Loiter,
                    (PX4_AUTO, PX4_AUTO_MISSION) => Mode::Auto,
                    (PX4_AUTO, PX4_AUTO_RTL) => Mode::Rtl,
                    (PX4_AUTO, PX4_AUTO_LAND) => Mode::Land,
                    (PX4_AUTO, PX4_AUTO_FOLLOW) => Mode::Formation,
                    _ => return None,
                })
            }
        }
    }

    pub fn mode_name(self, m: Mode) -> &'static str {
        match self {
            Flavour::ArduPilot => match m {
                Mode::Stabilize => "STABILIZE",
                Mode::Guided | Mode::Takeoff | Mode::Offboard => "GUIDED",
                Mode::Loiter => "LOITER",
                Mode::Auto => "AUTO",
                Mode::Rtl => "RTL",
                Mode::Land => "LAND",
                Mode::Formation => "FOLLOW (formation)",
            },
            Flavour::Px4 => match m {
                Mode::Stabilize => "MANUAL",
                Mode::Guided => "POSCTL",
                Mode::Takeoff => "AUTO.TAKEOFF",
                Mode::Loiter => "AUTO.LOITER",
                Mode::Auto => "AUTO.MISSION",
                Mode::Rtl => "AUTO.RTL",
                Mode::Land => "AUTO.LAND",
                Mode::Formation => "AUTO.FOLLOW_TARGET (formation)",
                Mode::Offboard => "OFFBOARD",
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_through_heartbeat_numbers() {
        for f in [Flavour::ArduPilot, Flavour::Px4] {
            for m in [
                Mode::Stabilize,
                Mode::Guided,
                Mode::Loiter,
                Mode::Auto,
                Mode::Rtl,
                Mode::Land,
                Mode::Formation,
            ] {
                assert_eq!(
                    f.decode_mode(f.encode_mode(m), None),
                    Some(m),
                    "{f:?} {m:?}"
                );
            }
        }
        // OFFBOARD is PX4's; ArduPilot flies setpoints in GUIDED.
        assert_eq!(Flavour::Px4.decode_mode(6, Some(0)), Some(Mode::Offboard));
        assert_eq!(
            Flavour::Px4.decode_mode(Flavour::Px4.encode_mode(Mode::Offboard), None),
            Some(Mode::Offboard)
        );
        assert_eq!(Flavour::ArduPilot.encode_mode(Mode::Offboard), 4);
        // MAVProxy's `mode GUIDED` / `mode AUTO` with ArduPilot numbers.
        assert_eq!(
            Flavour::ArduPilot.decode_mode(4, Some(0)),
            Some(Mode::Guided)
        );
        assert_eq!(Flavour::ArduPilot.decode_mode(3, Some(0)), Some(Mode::Auto));
        assert_eq!(Flavour::ArduPilot.decode_mode(99, None), None);
        // PX4 DO_SET_MODE: main 4, sub 4 = AUTO.MISSION.
        assert_eq!(Flavour::Px4.decode_mode(4, Some(4)), Some(Mode::Auto));
    }
}
