//! Autopilot flavours as clients see them: HEARTBEAT autopilot, mode
//! numbers, parameter encoding. ArduPilot-copter is the default because
//! MAVProxy's `mode NAME` only knows ArduPilot numbers; PX4 is selectable
//! for clients that expect it (MAVSDK, QGroundControl's PX4 views).

use ::mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavModeProperty, MavResult, MavStandardMode,
};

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

/// Why a vehicle refuses a command; [`Flavour::refusal`] turns it into the
/// code the flavour's autopilot sends (the README's "Command results" table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A parameter out of range or not a number.
    BadParam,
    /// Not in the vehicle's present state: not armed, in the air, a mode
    /// that does not allow it, a mode change refused.
    NotNow,
    /// A message id the vehicle does not send.
    UnknownMessage,
    /// No stored mission, or no such item in it.
    NoSuchItem,
}

impl Flavour {
    /// The COMMAND_ACK result each autopilot gives for a refusal, read from
    /// ArduPilot's GCS_Common.cpp and GCS_MAVLink_Copter.cpp (a failed
    /// mode change, take-off or arming check is FAILED; bad parameters are
    /// DENIED) and PX4's Commander.cpp and mavlink_receiver.cpp (a refused
    /// mode change or arming is TEMPORARILY_REJECTED, no valid mission is
    /// DENIED, REQUEST_MESSAGE for an unknown id is DENIED).
    pub fn refusal(self, cmd: MavCmd, why: Refusal) -> MavResult {
        use MavCmd::*;
        use MavResult::*;
        match (self, why) {
            // Both answer an ARM_DISARM param1 other than 0 or 1 as not
            // supported (PX4 logs it and sends no ack at all; an answer
            // spares the client its retries).
            (_, Refusal::BadParam) if cmd == MAV_CMD_COMPONENT_ARM_DISARM => MAV_RESULT_UNSUPPORTED,
            // do_user_takeoff() false is FAILED whatever the reason.
            (Flavour::ArduPilot, _) if cmd == MAV_CMD_NAV_TAKEOFF => MAV_RESULT_FAILED,
            (Flavour::ArduPilot, Refusal::BadParam) => MAV_RESULT_DENIED,
            (Flavour::ArduPilot, _) => MAV_RESULT_FAILED,
            (Flavour::Px4, Refusal::BadParam) => MAV_RESULT_DENIED,
            (Flavour::Px4, Refusal::NotNow) => MAV_RESULT_TEMPORARILY_REJECTED,
            (Flavour::Px4, Refusal::UnknownMessage) if cmd == MAV_CMD_REQUEST_MESSAGE => {
                MAV_RESULT_DENIED
            }
            (Flavour::Px4, Refusal::UnknownMessage) => MAV_RESULT_FAILED,
            (Flavour::Px4, Refusal::NoSuchItem) if cmd == MAV_CMD_MISSION_START => {
                MAV_RESULT_DENIED
            }
            (Flavour::Px4, Refusal::NoSuchItem) => MAV_RESULT_FAILED,
        }
    }

    /// The modes AVAILABLE_MODES lists, in order, with their standard mode
    /// (as ArduCopter's and PX4's mode tables map them; the others are
    /// NON_STANDARD and go by their name).
    pub fn available_modes(self) -> &'static [(Mode, MavStandardMode, &'static str)] {
        use MavStandardMode::*;
        match self {
            Flavour::ArduPilot => &[
                (Mode::Stabilize, MAV_STANDARD_MODE_NON_STANDARD, "STABILIZE"),
                (Mode::Auto, MAV_STANDARD_MODE_MISSION, "AUTO"),
                (Mode::Guided, MAV_STANDARD_MODE_NON_STANDARD, "GUIDED"),
                (Mode::Loiter, MAV_STANDARD_MODE_POSITION_HOLD, "LOITER"),
                (Mode::Rtl, MAV_STANDARD_MODE_SAFE_RECOVERY, "RTL"),
                (Mode::Land, MAV_STANDARD_MODE_LAND, "LAND"),
                (Mode::Formation, MAV_STANDARD_MODE_NON_STANDARD, "FOLLOW"),
            ],
            Flavour::Px4 => &[
                (Mode::Stabilize, MAV_STANDARD_MODE_NON_STANDARD, "Manual"),
                (Mode::Guided, MAV_STANDARD_MODE_POSITION_HOLD, "Position"),
                (Mode::Takeoff, MAV_STANDARD_MODE_TAKEOFF, "Takeoff"),
                (Mode::Loiter, MAV_STANDARD_MODE_NON_STANDARD, "Hold"),
                (Mode::Auto, MAV_STANDARD_MODE_MISSION, "Mission"),
                (Mode::Rtl, MAV_STANDARD_MODE_SAFE_RECOVERY, "Return"),
                (Mode::Land, MAV_STANDARD_MODE_LAND, "Land"),
                (Mode::Formation, MAV_STANDARD_MODE_NON_STANDARD, "Follow Me"),
                (Mode::Offboard, MAV_STANDARD_MODE_NON_STANDARD, "Offboard"),
            ],
        }
    }

    /// The standard mode a mode reports in CURRENT_MODE.
    pub fn standard_mode(self, m: Mode) -> MavStandardMode {
        let m = match (self, m) {
            // ArduPilot flies take-off and offboard setpoints in GUIDED.
            (Flavour::ArduPilot, Mode::Takeoff | Mode::Offboard) => Mode::Guided,
            _ => m,
        };
        self.available_modes()
            .iter()
            .find(|e| e.0 == m)
            .map_or(MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD, |e| e.1)
    }

    /// The mode MAV_CMD_DO_SET_STANDARD_MODE selects, if the flavour has it.
    pub fn from_standard_mode(self, sm: u32) -> Option<Mode> {
        if sm == MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD as u32 {
            return None;
        }
        self.available_modes()
            .iter()
            .find(|e| e.1 as u32 == sm)
            .map(|e| e.0)
    }

    /// AVAILABLE_MODES properties: the autonomous modes are AUTO_MODE.
    pub fn mode_properties(m: Mode) -> MavModeProperty {
        match m {
            Mode::Auto | Mode::Rtl | Mode::Land | Mode::Takeoff | Mode::Formation => {
                MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE
            }
            _ => MavModeProperty::empty(),
        }
    }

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
