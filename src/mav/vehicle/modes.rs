//! Mode changes and what each mode flies: hold, formation slot, mission
//! path, return to launch, land.

use super::*;

impl Vehicle {
    /// Switches mode; returns the MAV_RESULT.
    pub fn set_mode(&mut self, ctx: &Ctx<'_>, m: Mode) -> MavResult {
        let was_braking = std::mem::take(&mut self.braking);
        let r = self.enter_mode(ctx, m);
        if r != MavResult::MAV_RESULT_ACCEPTED {
            self.braking = was_braking;
        } else {
            if m != Mode::Offboard {
                // A mode change ends the setpoint in force (ArduPilot's
                // GUIDED starts from a hold); OFFBOARD needs the stream
                // that led in. Every other mode starts on the automatic
                // yaw, as each ArduCopter mode's init sets it.
                self.setpoint = None;
                self.yaw_mode = yaw::YawMode::Course;
            }
            if m != Mode::Takeoff {
                self.pending_takeoff = None;
            }
        }
        r
    }

    fn enter_mode(&mut self, ctx: &Ctx<'_>, m: Mode) -> MavResult {
        match m {
            Mode::Formation => {
                let Some((f, slot)) = self.formation(ctx) else {
                    return MavResult::MAV_RESULT_DENIED;
                };
                if !self.in_air() {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Formation: take off first",
                    );
                    return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                }
                let origin = Vec2::new(
                    self.params.value(P::FORM_ORIG_N),
                    self.params.value(P::FORM_ORIG_E),
                );
                let epoch_us = ctx
                    .running
                    .get(&group_key(&f, origin))
                    .copied()
                    .unwrap_or(ctx.sim_us);
                self.target = Target::Formation {
                    f,
                    slot,
                    origin,
                    epoch_us,
                };
            }
            Mode::Auto => {
                if !self.armed {
                    return MavResult::MAV_RESULT_DENIED;
                }
                // A finished mission starts again from the top, as both
                // autopilots restart a completed one.
                let from = if self.progress == Progress::Complete {
                    0
                } else {
                    self.missions.current
                };
                if !self.start_mission(ctx, from) {
                    return MavResult::MAV_RESULT_DENIED;
                }
            }
            Mode::Rtl => {
                let home = self.cfg.spawn;
                self.target = Target::path(
                    vec![self.state.pos, home],
                    vec![],
                    self.speed(),
                    self.path_motion(),
                    ctx.sim_us,
                    None,
                );
                self.reached_next = 0;
                if self.in_air() {
                    let rtl = self.params.value(P::RTL_ALT) / 100.0;
                    if rtl > 0.0 {
                        self.alt_target = self.alt_target.max(rtl);
                    }
                }
            }
            Mode::Land => {
                self.brake_and_hold();
                self.alt_target = 0.0;
            }
            Mode::Offboard => {
                // PX4 refuses OFFBOARD unless setpoints are already streaming.
                if !self.setpoint_fresh(ctx.sim_us) {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Offboard: no setpoint stream",
                    );
                    return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                }
                self.brake_and_hold();
            }
            Mode::Guided | Mode::Loiter | Mode::Stabilize => {
                self.brake_and_hold();
            }
            Mode::Takeoff => {
                self.brake_and_hold();
                // PX4 selected into AUTO.TAKEOFF armed on the ground climbs.
                if self.armed && !self.in_air() {
                    self.alt_target = self.takeoff_alt();
                }
            }
        }
        if self.mode != m {
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mode {}", self.cfg.flavour.mode_name(m)),
            );
        }
        self.mode = m;
        // PX4's Hold flies a reposition it was given outside Hold.
        if m == Mode::Loiter {
            if let Some(g) = self.pending_goto.take() {
                self.fly_to(ctx, g);
            }
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The formation and slot this vehicle would fly now: FORM_ID's
    /// formation (the configured one at -1), for FORM_N vehicles when it
    /// scales (a fixed formation keeps its own count).
    pub(super) fn formation(&mut self, ctx: &Ctx<'_>) -> Option<(Arc<Formation>, usize)> {
        let id = self.params.value(P::FORM_ID);
        let idx = if id < 0.0 {
            ctx.library.index_of(&self.cfg.formation)
        } else {
            Some(id as usize).filter(|&i| i < ctx.library.len())
        };
        let Some(idx) = idx else {
            self.formation_problem(Some(format!("Formation: no FORM_ID {id}")));
            return None;
        };
        let base = &ctx.library.formations[idx];
        let n = match self.params.value(P::FORM_N) as usize {
            n if n > 0 && base.counts.0 != base.counts.1 => n,
            _ => base.vehicles,
        };
        let f = match ctx.library.instance(idx, n) {
            Ok(f) => f,
            Err(m) => {
                self.formation_problem(Some(format!("Formation: {m}")));
                return None;
            }
        };
        let slot = self.params.value(P::FORM_SLOT) as usize;
        if slot >= f.vehicles {
            self.formation_problem(Some(format!(
                "Formation: {} has {} slots, slot {slot}",
                f.name, f.vehicles
            )));
            return None;
        }
        self.formation_problem(None);
        Some((f, slot))
    }

    /// A formation that cannot be flown is a condition that persists while
    /// a pilot (or the demo) keeps asking: it is reported once when it
    /// starts, again only if it changes, and once when it ends, never per
    /// request (a 250-vehicle swarm would flood the link and the log).
    fn formation_problem(&mut self, now: Option<String>) {
        if now == self.formation_problem {
            return;
        }
        match (&now, self.formation_problem.take()) {
            (Some(text), _) => self.statustext(MavSeverity::MAV_SEVERITY_ERROR, text),
            (None, Some(_)) => self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                "Formation: slot available again",
            ),
            (None, None) => {}
        }
        self.formation_problem = now;
    }

    /// Starts the stored mission at item `from`: the slot moves along the
    /// waypoints at the mission speed. With FORM_CENTRE = 1 the waypoints
    /// are the formation centre's path and the slot keeps its place in the
    /// FORM_ID shape around it.
    pub(super) fn start_mission(&mut self, ctx: &Ctx<'_>, from: u16) -> bool {
        // ArduPilot treats item 0 as home (MAVProxy's `wp load` sends it so).
        let skip_home = self.cfg.flavour == Flavour::ArduPilot;
        let Some(PathPlan {
            points,
            items,
            speed,
            alt,
            reached_now,
        }) = plan_path(
            &self.missions.items,
            from,
            skip_home,
            self.speed(),
            |it| self.item_local(it),
            |it| self.item_alt(it),
        )
        else {
            self.statustext(MavSeverity::MAV_SEVERITY_WARNING, "Mission: no waypoints");
            return false;
        };
        // A formation-centre mission: the waypoints are the centre's path
        // and the slot keeps its place in the FORM_ID shape around it.
        let shape = if self.params.value(P::FORM_CENTRE) >= 1.0 {
            let Some(fs) = self.formation(ctx) else {
                return false;
            };
            Some(fs)
        } else {
            None
        };
        if let Some(a) = alt {
            if a.is_finite() && a > 0.5 {
                self.alt_target = a;
            }
        }
        if !self.in_air() || self.alt_target < 0.5 {
            self.alt_target = self.alt_target.max(self.takeoff_alt());
        }
        self.speed_override = Some(speed);
        // Commands before the first waypoint complete at once, except a
        // take-off, which completes at its altitude.
        let mut takeoff = None;
        for seq in reached_now {
            let is_takeoff = self.missions.items.get(seq as usize).map(|i| i.command)
                == Some(MavCmd::MAV_CMD_NAV_TAKEOFF);
            if is_takeoff && takeoff.is_none() {
                takeoff = Some(seq);
                continue;
            }
            self.send(
                None,
                MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
            );
        }
        self.reached_next = 0;
        self.progress = Progress::Running { takeoff };
        // MISSION_CURRENT names the item being flown towards: the take-off
        // while climbing, then each waypoint until it is reached.
        let current = takeoff.or(items.first().copied()).unwrap_or(from);
        // The slot starts at the first waypoint and moves along the path at
        // the mission speed; the agent closes the gap.
        // Vehicles first gather at their start slots for FORM_ASSEMBLE
        // seconds, then every slot sets off at the same instant.
        let wait_us = (self.params.value(P::FORM_ASSEMBLE).max(0.0) * 1e6) as u64;
        let motion = self.path_motion();
        let speed = speed.min(self.params.value(P::MPC_XY_VEL_MAX));
        self.target = Target::path(points, items, speed, motion, ctx.sim_us + wait_us, shape);
        self.set_mission_current(current);
        true
    }

    /// Moves MISSION_CURRENT to `seq`, announcing a change at once (as the
    /// autopilots do) besides the regular stream.
    pub(super) fn set_mission_current(&mut self, seq: u16) {
        if self.missions.current != seq {
            self.missions.current = seq;
            self.dirty = true;
            let m = self.mission_current();
            self.send(None, m);
        }
    }

    pub(super) fn takeoff_alt(&self) -> f64 {
        self.params.value(P::MIS_TAKEOFF_ALT)
    }

    pub(super) fn item_local(&self, it: &MISSION_ITEM_INT_DATA) -> Vec2 {
        if mission::is_global(it.frame) {
            if it.x == 0 && it.y == 0 {
                return self.state.pos; // "here"
            }
            self.geo.to_local(it.x as f64 * 1e-7, it.y as f64 * 1e-7)
        } else {
            Vec2::new(it.x as f64 * 1e-4, it.y as f64 * 1e-4)
        }
    }

    pub(super) fn item_alt(&self, it: &MISSION_ITEM_INT_DATA) -> f64 {
        match it.frame {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => {
                it.z as f64 - self.cfg.home[2]
            }
            MavFrame::MAV_FRAME_LOCAL_NED => -(it.z as f64),
            _ => it.z as f64,
        }
    }
}
