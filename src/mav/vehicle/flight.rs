//! Flight: the per-step physics and guidance of one vehicle (climb, descent,
//! the horizontal target and its controller), and external acceleration
//! setpoints with their freshness rules.

use super::*;

pub(super) fn landed(v: &Vehicle) -> bool {
    v.alt <= 0.05 && v.alt_target <= 0.05
}

impl Vehicle {
    /// Advances flight by one control period with the agent's acceleration
    /// (ignored when the agent is not flying this vehicle).
    pub fn step(&mut self, ctx: &Ctx<'_>, accel: Vec2) {
        let dt = self.cfg.dt;
        if self.braking && self.agent_active() {
            // The autopilot's own stop, not the agent's: full deceleration
            // against the velocity (exactly to rest in the last step), the
            // hold point riding along until the vehicle stands.
            let u = sim::clamp_accel(-self.state.vel / dt, self.cfg.a_max);
            self.accel = u;
            sim::integrate(&mut self.state, u, dt);
            if self.state.vel.norm() < 1e-3 {
                self.state.vel = Vec2::zeros();
                self.braking = false;
            }
            self.target = Target::Hold(self.state.pos);
        } else if self.agent_active() {
            self.braking = false;
            let u = sim::clamp_accel(accel, self.cfg.a_max);
            self.accel = u;
            sim::integrate(&mut self.state, u, dt);
        } else {
            self.accel = Vec2::zeros();
            self.state.vel = Vec2::zeros();
        }
        // Vertical: first-order climb at the configured rates.
        let up = self.params.value(P::WPNAV_SPEED_UP) / 100.0;
        let dn = self.params.value(P::WPNAV_SPEED_DN) / 100.0;
        let err = self.alt_target - self.alt;
        self.climb = (err / dt).clamp(-dn, up);
        self.alt = (self.alt + self.climb * dt).max(0.0);
        self.flight_logic(ctx);
        self.failsafes(ctx);
    }

    pub(super) fn flight_logic(&mut self, ctx: &Ctx<'_>) {
        // Path progress: MISSION_ITEM_REACHED and the end of a mission.
        if let Some((k, done)) = self.target.progress(ctx.sim_us) {
            // Item numbers of the path's points (no copy on this per-step path).
            let item = |t: &Target, j: usize| match t {
                Target::Path { items, .. } => items.get(j).copied(),
                _ => None,
            };
            let n_items = match &self.target {
                Target::Path { items, .. } => items.len(),
                _ => 0,
            };
            let auto = self.mode == Mode::Auto;
            // A mission's take-off completes at its altitude (within 0.3 m),
            // and no waypoint counts before it.
            if let (true, Progress::Running { takeoff: Some(seq) }) = (auto, self.progress) {
                if self.alt >= self.alt_target - 0.3 {
                    self.send(
                        None,
                        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
                    );
                    self.progress = Progress::Running { takeoff: None };
                    if let Some(next) = item(&self.target, self.reached_next) {
                        self.set_mission_current(next);
                    }
                }
            }
            let climbing = matches!(self.progress, Progress::Running { takeoff: Some(_) });
            // A waypoint counts as reached once the slot has passed it and
            // the vehicle is with its slot (within the acceptance radius).
            let with_slot = (self.target.at(ctx.sim_us) - self.state.pos).norm() <= ACCEPT_RADIUS;
            while with_slot && !climbing && self.reached_next <= k && self.reached_next < n_items {
                let Some(seq) = item(&self.target, self.reached_next) else {
                    break;
                };
                self.reached_next += 1;
                if auto {
                    self.send(
                        None,
                        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
                    );
                    // The next waypoint, or the last one once all are reached.
                    let next = item(&self.target, self.reached_next).unwrap_or(seq);
                    self.set_mission_current(next);
                }
            }
            // The end counts once the vehicle itself is there, not just
            // its slot: landing then starts where the path ended.
            let end = self.target.at(ctx.sim_us);
            let arrived = (end - self.state.pos).norm() <= ACCEPT_RADIUS;
            if done && arrived && self.reached_next >= n_items {
                if auto && n_items > 0 && self.progress != Progress::Complete {
                    self.progress = Progress::Complete;
                    self.dirty = true;
                    let m = self.mission_current();
                    self.send(None, m);
                }
                match self.mode {
                    // Both land on the path's end point (home for RTL), not
                    // where braking would stop.
                    Mode::Rtl => {
                        self.set_mode(ctx, Mode::Land);
                        self.braking = false;
                        self.target = Target::Hold(end);
                    }
                    Mode::Auto => {
                        let last = self.missions.items.last().map(|i| i.command);
                        if last == Some(MavCmd::MAV_CMD_NAV_LAND) {
                            self.set_mode(ctx, Mode::Land);
                            self.braking = false;
                            self.target = Target::Hold(end);
                        } else if last == Some(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH) {
                            self.set_mode(ctx, Mode::Rtl);
                        }
                    }
                    _ => {}
                }
            }
        }
        // PX4 leaves AUTO.TAKEOFF for AUTO.LOITER at the take-off altitude.
        if self.mode == Mode::Takeoff && self.alt >= self.alt_target - 0.3 {
            self.set_mode(ctx, Mode::Loiter);
        }
        // Touchdown in LAND disarms, as both autopilots do.
        if self.mode == Mode::Land && self.armed && self.alt <= 0.05 && self.alt_target <= 0.0 {
            self.armed = false;
            self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Landed, disarmed");
        }
    }

    /// Seconds without a setpoint before the failsafe (PX4 COM_OF_LOSS_T,
    /// ArduPilot GUID_TIMEOUT).
    pub(super) fn setpoint_timeout_us(&self) -> Micros {
        let s = match self.cfg.flavour {
            Flavour::Px4 => self.params.value(P::COM_OF_LOSS_T),
            Flavour::ArduPilot => self.params.value(P::GUID_TIMEOUT),
        };
        (s.max(0.05) * 1e6) as Micros
    }

    pub(super) fn setpoint_fresh(&self, sim_us: u64) -> bool {
        self.setpoint
            .is_some_and(|s| sim_us.saturating_sub(s.at_us) <= self.setpoint_timeout_us())
    }

    /// The mode in which setpoints are flown.
    pub(super) fn setpoint_mode(&self) -> bool {
        match self.cfg.flavour {
            Flavour::Px4 => self.mode == Mode::Offboard,
            Flavour::ArduPilot => self.mode == Mode::Guided,
        }
    }

    /// The external acceleration to fly this step, if a fresh setpoint is
    /// in force. A stream that stopped trips the failsafe once: PX4 falls
    /// back to AUTO.LOITER, ArduPilot holds position in GUIDED.
    pub fn external_setpoint(&mut self, ctx: &Ctx<'_>) -> Option<Vec2> {
        if !(self.setpoint_mode() && self.agent_active()) {
            return None;
        }
        let sp = self.setpoint?;
        if self.setpoint_fresh(ctx.sim_us) {
            self.braking = false;
            return Some(sp.accel);
        }
        self.setpoint = None;
        self.stats.setpoint_timeouts += 1;
        self.statustext(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Setpoint timeout: holding position",
        );
        match self.cfg.flavour {
            Flavour::Px4 => {
                self.set_mode(ctx, Mode::Loiter);
            }
            Flavour::ArduPilot => self.brake_and_hold(),
        }
        None
    }

    pub(super) fn on_setpoint(&mut self, ctx: &Ctx<'_>, m: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        use PositionTargetTypemask as T;
        // Acceleration only: position and velocity ignored, x/y acceleration used.
        let ignore = T::POSITION_TARGET_TYPEMASK_X_IGNORE
            | T::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | T::POSITION_TARGET_TYPEMASK_Z_IGNORE
            | T::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
        let used = T::POSITION_TARGET_TYPEMASK_AX_IGNORE | T::POSITION_TARGET_TYPEMASK_AY_IGNORE;
        let accel_only = m.type_mask.contains(ignore) && !m.type_mask.intersects(used);
        let frame_ok = m.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED;
        let finite = m.afx.is_finite() && m.afy.is_finite();
        // ArduPilot takes setpoints only in GUIDED; PX4 takes them in any
        // mode (the stream must run before OFFBOARD is entered).
        let mode_ok = self.cfg.flavour == Flavour::Px4 || self.mode == Mode::Guided;
        if !(accel_only && frame_ok && finite && mode_ok) {
            self.stats.setpoints_refused += 1;
            return;
        }
        self.stats.setpoints += 1;
        if let Some(&(_, sent)) = self.lpn_sent.iter().rev().find(|e| e.0 == m.time_boot_ms) {
            if self.setpoint_latency_us.len() < 100_000 {
                self.setpoint_latency_us
                    .push(ctx.link_us.saturating_sub(sent).min(u32::MAX as u64) as u32);
            }
        }
        self.setpoint = Some(Setpoint {
            accel: Vec2::new(m.afx as f64, m.afy as f64),
            at_us: ctx.sim_us,
        });
    }

    pub(super) fn hold_here(&self) -> Target {
        Target::Hold(self.state.pos)
    }

    /// Stops, then holds where it stopped: what ArduCopter does when
    /// velocity or acceleration targets time out and what PX4's Hold does
    /// (both brake to a stopping point; neither flies back to where the
    /// hold was asked for). On the ground it is a plain hold.
    pub(super) fn brake_and_hold(&mut self) {
        self.target = self.hold_here();
        self.braking = self.agent_active() && self.state.vel.norm() > 1e-3;
    }
}
