//! Command dispatch (COMMAND_LONG and COMMAND_INT) and the result code of
//! each refusal, plus the replies for messages the vehicle does not serve.

use super::*;

/// Acknowledgement helper.
pub(super) fn ack(from: Peer, cmd: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
        progress: 0,
        result_param2: 0,
        target_system: from.sysid,
        target_component: from.compid,
    })
}

/// A command from either COMMAND_LONG or COMMAND_INT.
#[derive(Debug, Clone, Copy)]
pub struct Command {
    pub command: MavCmd,
    pub p: [f32; 7],
    /// COMMAND_INT carries its frame and lat/lon as integers (degrees
    /// x 1e7); COMMAND_LONG neither.
    pub int_xy: Option<(MavFrame, i32, i32)>,
}

/// COMMAND_ACK for a command id the dialect does not know, assembled as raw
/// bytes is not possible through the typed API; answer with the nearest
/// typed form (command 0) and let the swarm patch the id on the wire.
pub(super) fn raw_unsupported_ack(from: Peer, id: u16) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::DEFAULT,
        result: MavResult::MAV_RESULT_UNSUPPORTED,
        progress: 0,
        // The raw id travels here until the swarm writes it into the frame.
        result_param2: id as i32 | RAW_ACK_MARK,
        target_system: from.sysid,
        target_component: from.compid,
    })
}

/// Marks an ack whose command id must be patched into the frame.
pub const RAW_ACK_MARK: i32 = 0x4000_0000;

impl Vehicle {
    pub fn handle_command(&mut self, ctx: &Ctx<'_>, from: Peer, c: Command) {
        self.stats.commands += 1;
        let r = self.run_command(ctx, from, c);
        if r != MavResult::MAV_RESULT_ACCEPTED {
            self.stats.commands_refused += 1;
        }
        self.send(Some(from), ack(from, c.command, r));
    }

    pub fn run_command(&mut self, ctx: &Ctx<'_>, from: Peer, c: Command) -> MavResult {
        use MavCmd::*;
        use MavResult::*;
        let p = c.p;
        let flavour = self.cfg.flavour;
        let refuse = move |why| flavour.refusal(c.command, why);
        match c.command {
            MAV_CMD_COMPONENT_ARM_DISARM => self.cmd_arm_disarm(p),
            MAV_CMD_NAV_TAKEOFF => self.cmd_takeoff(p),
            // Both autopilots switch mode on these whether armed or not
            // (ArduCopter skips the mode checks while disarmed).
            MAV_CMD_NAV_LAND => self.mode_command(ctx, c.command, Mode::Land),
            MAV_CMD_NAV_RETURN_TO_LAUNCH => self.mode_command(ctx, c.command, Mode::Rtl),
            MAV_CMD_DO_SET_MODE => self.cmd_do_set_mode(ctx, p),
            // PX4 1.15 and QGroundControl: FAILED for a standard mode the
            // vehicle does not have, the flavour's refusal otherwise.
            MAV_CMD_DO_SET_STANDARD_MODE => {
                let sm = p[0].round();
                match (0.0..256.0)
                    .contains(&sm)
                    .then(|| self.cfg.flavour.from_standard_mode(sm as u32))
                    .flatten()
                {
                    Some(m) => self.mode_command(ctx, c.command, m),
                    None => MAV_RESULT_FAILED,
                }
            }
            MAV_CMD_MISSION_START => self.cmd_mission_start(ctx, p),
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                if !(p[0].is_finite() && p[0] >= 0.0) {
                    return refuse(Refusal::NoSuchItem);
                }
                if self.missions.set_current(p[0] as u16) {
                    self.drain_missions(ctx);
                    MAV_RESULT_ACCEPTED
                } else {
                    refuse(Refusal::NoSuchItem)
                }
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                let s = p[1];
                if !(s.is_finite() && s > 0.0 && s <= 20.0) {
                    return refuse(Refusal::BadParam);
                }
                self.speed_override = Some(s as f64);
                if let Target::Path { .. } = self.target {
                    if self.mode == Mode::Auto {
                        self.start_mission(ctx, self.missions.current);
                    } else {
                        // A go-to under way goes on at the new speed.
                        self.regoto(ctx);
                    }
                }
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => self.cmd_set_message_interval(ctx, p),
            MAV_CMD_GET_MESSAGE_INTERVAL => self.cmd_get_message_interval(ctx, from, p),
            MAV_CMD_REQUEST_MESSAGE => {
                if !p[0].is_finite() || p[0] < 0.0 {
                    return refuse(Refusal::BadParam);
                }
                // AVAILABLE_MODES: param2 0 for every mode, else one index.
                if p[0] as u32 == 435 {
                    let n = self.cfg.flavour.available_modes().len();
                    let which: Vec<usize> = match p[1] {
                        0.0 => (1..=n).collect(),
                        x if x >= 1.0 && (x as usize) <= n => vec![x as usize],
                        _ => return refuse(Refusal::BadParam),
                    };
                    for i in which {
                        if let Some(m) = self.available_mode(i) {
                            self.send(Some(from), m);
                        }
                    }
                    return MAV_RESULT_ACCEPTED;
                }
                match self.message(p[0] as u32, ctx.sim_us) {
                    Some(m) => {
                        self.send(Some(from), m);
                        MAV_RESULT_ACCEPTED
                    }
                    None => refuse(Refusal::UnknownMessage),
                }
            }
            MAV_CMD_GET_HOME_POSITION => {
                let m = self.home_position();
                self.send(Some(from), m);
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_DO_REPOSITION => self.cmd_reposition(ctx, c),
            // PX4 turns by a reposition's heading instead.
            MAV_CMD_CONDITION_YAW if self.cfg.flavour == Flavour::ArduPilot => {
                self.cmd_condition_yaw([c.p[0], c.p[1], c.p[2], c.p[3]])
            }
            MAV_CMD_DO_CHANGE_ALTITUDE => self.cmd_change_altitude(ctx, c),
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                let m = self.autopilot_version();
                self.send(Some(from), m);
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// A command that is a mode change: refused as the flavour refuses one.
    fn mode_command(&mut self, ctx: &Ctx<'_>, cmd: MavCmd, m: Mode) -> MavResult {
        self.intended_mode = m;
        match self.set_mode(ctx, m) {
            MavResult::MAV_RESULT_ACCEPTED => MavResult::MAV_RESULT_ACCEPTED,
            _ => self.cfg.flavour.refusal(cmd, Refusal::NotNow),
        }
    }

    /// Arms (ArduPilot: only in an armable mode unless forced) or disarms
    /// (refused in the air unless forced).
    fn cmd_arm_disarm(&mut self, p: [f32; 7]) -> MavResult {
        use MavResult::*;
        let flavour = self.cfg.flavour;
        let refuse = move |why| flavour.refusal(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, why);
        // param1 is 0 or 1 (PX4 rounds it; ArduPilot compares exactly).
        let arm = match p[0].round() {
            1.0 => true,
            0.0 => false,
            _ => return refuse(Refusal::BadParam),
        };
        let force = p[1] == 21196.0;
        if arm {
            if self.armed {
                return MAV_RESULT_ACCEPTED;
            }
            if !self.cfg.flavour.armable(self.mode) && !force {
                self.statustext(MavSeverity::MAV_SEVERITY_WARNING, "Arm: mode not armable");
                return refuse(Refusal::NotNow);
            }
            self.arm();
        } else {
            if self.in_air() && !force {
                self.statustext(MavSeverity::MAV_SEVERITY_WARNING, "Disarm: in the air");
                return refuse(Refusal::NotNow);
            }
            self.armed = false;
            self.alt = 0.0;
            self.alt_target = 0.0;
            self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Disarmed");
        }
        MAV_RESULT_ACCEPTED
    }

    fn arm(&mut self) {
        self.armed = true;
        self.target = self.hold_here();
        self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Armed");
        // Armed in PX4's AUTO.TAKEOFF on the ground: the take-off starts,
        // to the NAV_TAKEOFF's altitude or MIS_TAKEOFF_ALT.
        if self.mode == Mode::Takeoff && !self.in_air() {
            let alt = self
                .pending_takeoff
                .take()
                .unwrap_or_else(|| self.takeoff_alt());
            self.alt_target = alt;
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Takeoff to {alt:.1} m"),
            );
        }
    }

    /// Climbs to param7 (ArduPilot: GUIDED only) or to MIS_TAKEOFF_ALT.
    fn cmd_takeoff(&mut self, p: [f32; 7]) -> MavResult {
        use MavResult::*;
        let flavour = self.cfg.flavour;
        let refuse = move |why| flavour.refusal(MavCmd::MAV_CMD_NAV_TAKEOFF, why);
        // PX4's NAV_TAKEOFF only selects AUTO.TAKEOFF: a disarmed vehicle
        // climbs once it is armed (QGroundControl sends the take-off
        // first and arms on its acceptance).
        if !self.armed && self.cfg.flavour == Flavour::ArduPilot {
            return refuse(Refusal::NotNow);
        }
        if self.cfg.flavour == Flavour::ArduPilot && self.mode != Mode::Guided {
            self.statustext(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Takeoff: switch to GUIDED",
            );
            return refuse(Refusal::NotNow);
        }
        let alt = match self.cfg.flavour {
            // ArduPilot: param7 is the height above home.
            Flavour::ArduPilot if p[6].is_finite() && p[6] > 0.0 => p[6] as f64,
            Flavour::ArduPilot if p[6].is_nan() => self.takeoff_alt(),
            Flavour::ArduPilot => return refuse(Refusal::BadParam),
            // PX4: param7 is AMSL (what QGroundControl sends: its height
            // plus the vehicle's AMSL altitude), raised to MIS_TAKEOFF_ALT
            // above home as PX4's Takeoff does; NaN (MAVSDK) is that minimum.
            Flavour::Px4 => {
                let min = self.takeoff_alt();
                if p[6].is_finite() {
                    let rel = p[6] as f64 - self.cfg.home[2];
                    if rel < min - 0.1 {
                        self.statustext(
                            MavSeverity::MAV_SEVERITY_CRITICAL,
                            &format!("Using minimum takeoff altitude: {min:.2} m"),
                        );
                    }
                    rel.max(min)
                } else {
                    min
                }
            }
        };
        if alt > 1000.0 {
            return refuse(Refusal::BadParam);
        }
        if self.cfg.flavour == Flavour::Px4 {
            self.mode = Mode::Takeoff;
            self.intended_mode = Mode::Takeoff;
        }
        if !self.armed {
            self.pending_takeoff = Some(alt);
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Takeoff to {alt:.1} m once armed"),
            );
            return MAV_RESULT_ACCEPTED;
        }
        self.alt_target = alt;
        self.target = self.hold_here();
        self.statustext(
            MavSeverity::MAV_SEVERITY_INFO,
            &format!("Takeoff to {alt:.1} m"),
        );
        MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_DO_SET_MODE in the flavour's base/custom mode numbers.
    fn cmd_do_set_mode(&mut self, ctx: &Ctx<'_>, p: [f32; 7]) -> MavResult {
        let cmd = MavCmd::MAV_CMD_DO_SET_MODE;
        if !(p[1].is_finite() && p[1] >= 0.0) {
            return self.cfg.flavour.refusal(cmd, Refusal::BadParam);
        }
        let sub = if p[2].is_finite() {
            Some(p[2] as u32)
        } else {
            None
        };
        match self.cfg.flavour.decode_mode(p[1] as u32, sub) {
            Some(m) => self.mode_command(ctx, cmd, m),
            None => {
                self.statustext(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Unknown mode {}", p[1]),
                );
                // ArduPilot: set_mode() false is FAILED; PX4: a denied
                // transition is TEMPORARILY_REJECTED.
                self.cfg.flavour.refusal(cmd, Refusal::NotNow)
            }
        }
    }

    /// Starts the stored mission. ArduCopter takes no first or last item
    /// (param1 and param2 must be 0); PX4 starts at item param1 (-1: the
    /// current one) and arms the vehicle if it is not armed.
    fn cmd_mission_start(&mut self, ctx: &Ctx<'_>, p: [f32; 7]) -> MavResult {
        use MavResult::*;
        let flavour = self.cfg.flavour;
        let refuse = move |why| flavour.refusal(MavCmd::MAV_CMD_MISSION_START, why);
        if self.missions.items.len() <= usize::from(self.cfg.flavour == Flavour::ArduPilot) {
            return refuse(Refusal::NoSuchItem);
        }
        let first = match self.cfg.flavour {
            Flavour::ArduPilot => {
                if p[0] != 0.0 || p[1] != 0.0 {
                    return refuse(Refusal::BadParam);
                }
                self.missions.current
            }
            Flavour::Px4 => {
                if !(p[0].is_finite()
                    && p[0] >= -1.0
                    && (p[0] as usize) < self.missions.items.len())
                {
                    return refuse(Refusal::NoSuchItem);
                }
                if p[0] < 0.0 {
                    self.missions.current
                } else {
                    p[0] as u16
                }
            }
        };
        if !self.armed {
            if self.cfg.flavour == Flavour::ArduPilot || !self.cfg.flavour.armable(self.mode) {
                return refuse(Refusal::NotNow);
            }
            self.arm();
        }
        let first = if self.progress == Progress::Complete {
            0
        } else {
            first
        };
        if !self.start_mission(ctx, first) {
            return refuse(Refusal::NotNow);
        }
        if self.mode != Mode::Auto {
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mode {}", self.cfg.flavour.mode_name(Mode::Auto)),
            );
        }
        self.mode = Mode::Auto;
        self.intended_mode = Mode::Auto;
        MAV_RESULT_ACCEPTED
    }

    /// Sets, restores (0) or stops (-1) one stream; at most 50 Hz.
    fn cmd_set_message_interval(&mut self, ctx: &Ctx<'_>, p: [f32; 7]) -> MavResult {
        use MavResult::*;
        let flavour = self.cfg.flavour;
        let refuse = move |why| flavour.refusal(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, why);
        if !(p[0].is_finite() && p[1].is_finite() && p[0] >= 0.0) {
            return refuse(Refusal::BadParam);
        }
        let id = p[0] as u32;
        if self.message(id, ctx.sim_us).is_none() {
            return refuse(Refusal::UnknownMessage);
        }
        let us = p[1];
        if us < 0.0 {
            self.streams.remove(id);
        } else {
            let interval_us = if us == 0.0 {
                match self.cfg.rates.get(&id) {
                    Some(&hz) if hz > 0.0 => (1e6 / hz) as u64,
                    _ => {
                        self.streams.remove(id);
                        return MAV_RESULT_ACCEPTED;
                    }
                }
            } else {
                us as u64
            };
            self.stream_every(id, interval_us, ctx.link_us);
        }
        MAV_RESULT_ACCEPTED
    }

    /// Answers MESSAGE_INTERVAL for one message id.
    fn cmd_get_message_interval(&mut self, ctx: &Ctx<'_>, from: Peer, p: [f32; 7]) -> MavResult {
        use MavResult::*;
        let cmd = MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL;
        if !(p[0].is_finite() && p[0] >= 0.0) {
            return self.cfg.flavour.refusal(cmd, Refusal::BadParam);
        }
        let id = p[0] as u32;
        let (interval_us, known) = match self.streams.get(id) {
            Some(s) => (s.interval_us as i32, true),
            None if self.message(id, ctx.sim_us).is_some() => (-1, true),
            None => (0, false),
        };
        self.send(
            Some(from),
            MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                interval_us,
                message_id: id as u16,
            }),
        );
        // Both send MESSAGE_INTERVAL 0 ("not available") for an id they do
        // not send; ArduPilot then acks FAILED, PX4 ACCEPTED.
        match (known, self.cfg.flavour) {
            (false, Flavour::ArduPilot) => self.cfg.flavour.refusal(cmd, Refusal::UnknownMessage),
            _ => MAV_RESULT_ACCEPTED,
        }
    }
}
