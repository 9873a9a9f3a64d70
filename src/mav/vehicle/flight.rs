//! Flight: the per-step physics and guidance of one vehicle (climb, descent,
//! the horizontal target and its controller, mission progress, braking to a
//! hold).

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
        self.step_yaw(dt);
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
        if self.mode == Mode::Takeoff && self.in_air() && self.alt >= self.alt_target - 0.3 {
            self.set_mode(ctx, Mode::Loiter);
        }
        // Touchdown in LAND disarms, as both autopilots do.
        if self.mode == Mode::Land && self.armed && self.alt <= 0.05 && self.alt_target <= 0.0 {
            self.armed = false;
            self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Landed, disarmed");
        }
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
