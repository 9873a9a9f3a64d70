//! Go to a location: MAV_CMD_DO_REPOSITION (MAVSDK's `goto_location`,
//! QGroundControl's "Go to location") and ArduPilot's guided-mode
//! waypoint (a MISSION_ITEM with current = 2, MAVProxy's `guided`; 3
//! changes only the altitude), and PX4's MAV_CMD_DO_CHANGE_ALTITUDE, a
//! reposition to the stopping point at a new height. The slot flies from
//! the vehicle's stopping point to the destination on the profile a
//! mission leg flies (at rest at both ends, accelerating at MPC_ACC_HOR),
//! then holds there; a speed change under way is blended in.
//!
//! Where each autopilot goes to: PX4 in AUTO.LOITER (Hold), ArduPilot in
//! GUIDED. The result codes follow PX4's Commander.cpp and navigator and
//! ArduPilot's GCS_MAVLink_Copter.cpp (`handle_command_int_do_reposition`,
//! `handle_guided_request`).

use super::*;

/// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: switch to the go-to mode first.
const CHANGE_MODE: u32 = 1;

/// Where a go-to flies: horizontal destination (None keeps the present
/// one), height above home (None keeps the present one), speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Goto {
    pub dest: Option<Vec2>,
    pub alt: Option<f64>,
    pub speed: Option<f64>,
    /// The heading to turn to (rad); None: the automatic yaw.
    pub yaw: Option<f64>,
}

impl Vehicle {
    /// The mode a go-to is flown in.
    fn goto_mode(&self) -> Mode {
        match self.cfg.flavour {
            Flavour::Px4 => Mode::Loiter,
            Flavour::ArduPilot => Mode::Guided,
        }
    }

    /// MAV_CMD_DO_REPOSITION from COMMAND_INT (frame and lat/lon x 1e7) or
    /// COMMAND_LONG (lat/lon degrees in param5/6, altitude AMSL).
    pub(super) fn cmd_reposition(&mut self, ctx: &Ctx<'_>, c: Command) -> MavResult {
        use MavResult::*;
        let p = c.p;
        let flags = if p[1].is_finite() && p[1] >= 0.0 {
            p[1] as u32
        } else {
            0
        };
        let Some(goto) = self.reposition_target(&c) else {
            return MAV_RESULT_DENIED;
        };
        if self.cfg.flavour == Flavour::Px4 {
            return self.px4_reposition(ctx, goto, flags);
        }
        // ArduPilot reads only bit 0.
        let change_mode = flags & CHANGE_MODE != 0;
        let in_mode = self.mode == Mode::Guided;
        if !in_mode && !change_mode {
            return MAV_RESULT_DENIED;
        }
        if !(self.armed && self.in_air()) {
            self.statustext(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition: take off first",
            );
            return MAV_RESULT_FAILED;
        }
        let (dest, alt) = self.goto_point(goto);
        if let Some(b) = self.destination_fenced(dest, alt) {
            self.statustext(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("Reposition is outside geofence ({b})"),
            );
            // ArduPilot refuses the destination and keeps its mode.
            return MAV_RESULT_FAILED;
        }
        if !in_mode {
            self.intended_mode = Mode::Guided;
            if self.set_mode(ctx, Mode::Guided) != MAV_RESULT_ACCEPTED {
                return MAV_RESULT_FAILED;
            }
        }
        self.fly_to(ctx, goto);
        MAV_RESULT_ACCEPTED
    }

    /// PX4 splits a reposition in two. Its commander answers by the flags
    /// alone: exactly the change-mode flag switches to Hold (ACCEPTED, and
    /// a mode change is always allowed while disarmed; TEMPORARILY_REJECTED
    /// when Hold cannot be entered), anything else is UNSUPPORTED and
    /// changes no mode. Its navigator takes the position whatever the
    /// flags, but only armed (here: in the air) and inside the fence: it
    /// flies it at once in Hold and keeps it for the next Hold otherwise.
    fn px4_reposition(&mut self, ctx: &Ctx<'_>, goto: Goto, flags: u32) -> MavResult {
        use MavResult::*;
        let take = self.armed && self.in_air() && {
            let (dest, alt) = self.goto_point(goto);
            match self.destination_fenced(dest, alt) {
                Some(b) => {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        &format!("Reposition is outside geofence ({b})"),
                    );
                    false
                }
                None => true,
            }
        };
        if take {
            // The new position replaces any kept one, also the one Hold
            // would fly on entry below.
            self.pending_goto = None;
        }
        let ack = if flags != CHANGE_MODE {
            MAV_RESULT_UNSUPPORTED
        } else if self.mode == Mode::Loiter {
            MAV_RESULT_ACCEPTED
        } else {
            self.intended_mode = Mode::Loiter;
            match self.set_mode(ctx, Mode::Loiter) {
                MAV_RESULT_ACCEPTED => MAV_RESULT_ACCEPTED,
                _ => MAV_RESULT_TEMPORARILY_REJECTED,
            }
        };
        if take {
            if self.mode == Mode::Loiter {
                self.fly_to(ctx, goto);
            } else {
                self.pending_goto = Some(goto);
            }
        }
        ack
    }

    /// MAV_CMD_DO_CHANGE_ALTITUDE (param1 the altitude AMSL; PX4's
    /// navigator does not read the frame in param2): PX4's commander
    /// switches to Hold whatever the flags, and its navigator holds where a
    /// multicopter can stop, at the new height, so it is a reposition to
    /// the stopping point with the mode-change flag and answers as one
    /// (on the ground: Hold, and nothing to fly).
    /// ArduCopter does not know the command (ArduPlane does).
    pub(super) fn cmd_change_altitude(&mut self, ctx: &Ctx<'_>, c: Command) -> MavResult {
        if self.cfg.flavour != Flavour::Px4 {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        let (lat, lon) = self.geo.to_global(self.stopping_point());
        let e7 = |deg: f64| (deg * 1e7).round() as i32;
        self.cmd_reposition(
            ctx,
            Command {
                command: MavCmd::MAV_CMD_DO_REPOSITION,
                p: [-1.0, CHANGE_MODE as f32, 0.0, f32::NAN, 0.0, 0.0, c.p[0]],
                int_xy: Some((MavFrame::MAV_FRAME_GLOBAL_INT, e7(lat), e7(lon))),
            },
        )
    }

    /// The destination a DO_REPOSITION names, None when it cannot be read
    /// (a frame that is not global, coordinates off the globe).
    fn reposition_target(&self, c: &Command) -> Option<Goto> {
        use MavFrame::*;
        let p = c.p;
        let (frame, lat, lon) = match c.int_xy {
            // INT32_MAX in x and y: keep the horizontal position.
            Some((f, x, y)) if x == i32::MAX && y == i32::MAX => (f, f64::NAN, f64::NAN),
            Some((f, x, y)) => (f, x as f64 * 1e-7, y as f64 * 1e-7),
            None => (MAV_FRAME_GLOBAL, p[4] as f64, p[5] as f64),
        };
        let home_alt = match frame {
            MAV_FRAME_GLOBAL | MAV_FRAME_GLOBAL_INT => self.cfg.home[2],
            MAV_FRAME_GLOBAL_RELATIVE_ALT | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => 0.0,
            _ => return None,
        };
        let dest = if lat.is_finite() && lon.is_finite() {
            if !((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)) {
                return None;
            }
            Some(self.geo.to_local(lat, lon))
        } else {
            None
        };
        let alt = p[6].is_finite().then(|| (p[6] as f64 - home_alt).max(0.0));
        // PX4 flies param1 as the ground speed (-1: the default); ArduPilot
        // ignores it and flies WPNAV_SPEED.
        let speed = (self.cfg.flavour == Flavour::Px4 && p[0].is_finite() && p[0] > 0.0)
            .then(|| (p[0] as f64).min(20.0));
        // PX4's navigator takes param4 as the heading in radians (what
        // MAVSDK's goto_location sends); ArduCopter ignores it.
        let yaw = (self.cfg.flavour == Flavour::Px4 && p[3].is_finite())
            .then(|| yaw::wrap_pi(p[3] as f64));
        Some(Goto {
            dest,
            alt,
            speed,
            yaw,
        })
    }

    /// The fence limit a destination is beyond, while the fence is on.
    fn destination_fenced(&self, dest: Vec2, alt: f64) -> Option<&'static str> {
        (self.params.value(P::FENCE_ENABLE) >= 1.0)
            .then(|| self.fence_breach_at(dest, alt))
            .flatten()
    }

    /// The horizontal point and height a go-to ends at.
    fn goto_point(&self, g: Goto) -> (Vec2, f64) {
        let dest = g.dest.unwrap_or_else(|| match (&self.target, g.alt) {
            // Neither position, height nor heading: PX4's pause, a stop
            // where the vehicle can.
            (_, None) if g.yaw.is_none() => self.stopping_point(),
            // A height or heading change alone keeps the present
            // destination (QGroundControl's "Change heading" on PX4).
            (Target::Path { points, .. }, _) => points.last().copied().unwrap_or(self.state.pos),
            (Target::Hold(p), _) => *p,
            _ => self.state.pos,
        });
        (dest, g.alt.unwrap_or(self.alt_target))
    }

    /// Where the vehicle would stop braking at MPC_ACC_HOR.
    fn stopping_point(&self) -> Vec2 {
        let a = self.path_motion().0.max(0.1);
        let v = self.state.vel;
        self.state.pos + v * (v.norm() / (2.0 * a))
    }

    /// Flies to a go-to's destination from where the vehicle would stop,
    /// as both autopilots start a new destination from their stopping
    /// point rather than turning on the spot.
    pub(super) fn fly_to(&mut self, ctx: &Ctx<'_>, g: Goto) {
        let (dest, alt) = self.goto_point(g);
        let stop = self.stopping_point();
        let speed = g.speed.unwrap_or_else(|| self.speed());
        self.braking = false;
        // A go-to replaces the setpoint in force.
        self.setpoint = None;
        self.target = Target::path(
            vec![stop, dest],
            vec![],
            speed,
            self.path_motion(),
            ctx.sim_us,
            None,
        );
        self.reached_next = 0;
        self.alt_target = alt;
        self.yaw_mode = match g.yaw {
            Some(y) => yaw::YawMode::To(y),
            None => yaw::YawMode::Course,
        };
    }

    /// Flies the go-to under way on at the speed now in force, if one is:
    /// the slot goes on from where it is at the speed it has and changes
    /// speed at MPC_ACC_HOR, as the autopilots blend a speed change,
    /// rather than easing off to a stop first.
    pub(super) fn regoto(&mut self, ctx: &Ctx<'_>) {
        if self.mode != self.goto_mode() {
            return;
        }
        let Target::Path {
            points,
            profile,
            items,
            shape: None,
            epoch_us,
            ..
        } = &self.target
        else {
            return;
        };
        let Some(&dest) = points.last() else {
            return;
        };
        if !items.is_empty() {
            return;
        }
        let t = ctx.sim_us.saturating_sub(*epoch_us) as f64 * 1e-6;
        let (here, v0) = (profile.at(t), profile.speed_at(t));
        self.target = Target::path_moving(
            vec![here, dest],
            v0,
            self.speed(),
            self.path_motion(),
            ctx.sim_us,
        );
        self.reached_next = 0;
    }

    /// A mission item with `current` 2 (guided waypoint) or 3 (altitude
    /// change), which ArduPilot takes outside the mission protocol and
    /// answers with one MISSION_ACK. False when it is not one (PX4 has no
    /// such item: it goes to the mission protocol).
    pub(super) fn guided_item(&mut self, ctx: &Ctx<'_>, from: Peer, msg: &MavMessage) -> bool {
        let it = match msg {
            MavMessage::MISSION_ITEM_INT(m) => m.clone(),
            MavMessage::MISSION_ITEM(m) => mission::from_legacy(m),
            _ => return false,
        };
        let guided = matches!(it.current, 2 | 3)
            && it.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION
            && self.cfg.flavour == Flavour::ArduPilot;
        if !guided {
            return false;
        }
        let result = self.run_guided_item(ctx, &it);
        self.send(
            Some(from),
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: from.sysid,
                target_component: from.compid,
                mavtype: result,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                opaque_id: 0,
            }),
        );
        true
    }

    fn run_guided_item(&mut self, ctx: &Ctx<'_>, it: &MISSION_ITEM_INT_DATA) -> MavMissionResult {
        use MavMissionResult::*;
        if let Err(e) = mission::validate(it) {
            return e;
        }
        let alt = self.item_alt(it).max(0.0);
        if it.current == 3 {
            self.alt_target = alt;
            return MAV_MISSION_ACCEPTED;
        }
        // Only in GUIDED, and only in the air (ArduCopter's guided
        // request fails otherwise).
        if self.mode != Mode::Guided || !(self.armed && self.in_air()) {
            return MAV_MISSION_ERROR;
        }
        let dest = self.item_local(it);
        if let Some(b) = self.destination_fenced(dest, alt) {
            self.statustext(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("Guided destination is outside geofence ({b})"),
            );
            return MAV_MISSION_ERROR;
        }
        self.fly_to(
            ctx,
            Goto {
                dest: Some(dest),
                alt: Some(alt),
                speed: None,
                yaw: None,
            },
        );
        MAV_MISSION_ACCEPTED
    }
}
