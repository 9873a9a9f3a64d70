//! Flying while engaged: vehicle telemetry in, the slot and the agent's
//! setpoint out, the mode watch and its back-off.

use super::*;
use crate::core::policy::{ClassicalGains, SlotMotion};
use crate::mav::swarm::catch_up_accel;

/// The catch-up guard's closing speed bound: PX4's `MPC_XY_VEL_MAX` and
/// the SITL vehicles' default (the agent component has no such parameter;
/// the autopilot enforces its own limit on top).
const GUARD_MAX_CLOSING: f64 = 12.0;

impl AgentLink {
    pub(super) fn on_vehicle_message(&mut self, now_us: u64, msg: &MavMessage) {
        match msg {
            MavMessage::HEARTBEAT(h) => {
                let f = match h.autopilot {
                    MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPilot),
                    MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
                    _ => None,
                };
                if f.is_none() && now_us >= self.next_warn_us {
                    self.next_warn_us = now_us + self.warn_every_us;
                    self.warn_every_us = (self.warn_every_us * 2).min(WARN_MAX_US);
                    tracing::warn!(sysid = self.sysid, autopilot = ?h.autopilot, "vehicle is neither PX4 nor ArduPilot: no offboard/guided mode known, not flying it");
                }
                self.flavour = f;
                self.custom_mode = h.custom_mode;
                self.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let in_mode = self.setpoint_mode();
                if in_mode {
                    self.in_mode_seen = true;
                    self.mode_retry_us = MODE_RETRY_US;
                } else if self.engaged && self.in_mode_seen {
                    // Someone else switched the vehicle away: respect it.
                    self.engaged = false;
                    tracing::warn!(
                        sysid = self.sysid,
                        custom_mode = h.custom_mode,
                        "vehicle left offboard/guided: agent stands by until the next start"
                    );
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Agent: vehicle left offboard/guided, standing by",
                    );
                }
                self.try_rejoin();
            }
            // Unix time between 2000 and 2200 (anything else is a vehicle
            // without a clock, or garbage).
            MavMessage::SYSTEM_TIME(t)
                if (946_684_800_000_000..7_258_118_400_000_000).contains(&t.time_unix_usec) =>
            {
                let boot = t.time_boot_ms as f64;
                if let Some((b0, rx0)) = self.sys_time {
                    if now_us >= rx0 + 500_000 && boot > b0 {
                        self.sys_rate = Some((boot - b0) / ((now_us - rx0) as f64 / 1000.0));
                    }
                }
                self.sys_time = Some((boot, now_us));
                let off = t.time_unix_usec as i64 - t.time_boot_ms as i64 * 1000;
                if self.unix_offset_us.is_none() {
                    tracing::info!(
                        sysid = self.sysid,
                        "vehicle reports Unix time: formation time is Unix time"
                    );
                    // A start made on the boot clock moves to Unix time.
                    if let (Some(tg), Some(st)) = (self.target.as_mut(), self.started.as_mut()) {
                        if !st.unix {
                            tg.shift(off);
                            st.epoch_us = st.epoch_us.saturating_add_signed(off);
                            st.unix = true;
                            self.dirty = true;
                        }
                    }
                }
                self.unix_offset_us = Some(off);
                self.try_rejoin();
            }
            MavMessage::HOME_POSITION(h) => {
                // The local frame's origin on the globe: home minus its
                // local offset.
                let home = Geo::new([h.latitude as f64 * 1e-7, h.longitude as f64 * 1e-7, 0.0]);
                let (lat, lon) = home.to_global(Vec2::new(-(h.x as f64), -(h.y as f64)));
                self.geo = Some(Geo::new([lat, lon, 0.0]));
                self.try_rejoin();
            }
            MavMessage::COMMAND_ACK(a)
                if a.command == MavCmd::MAV_CMD_DO_SET_MODE
                    && a.result != MavResult::MAV_RESULT_ACCEPTED
                    && a.result != MavResult::MAV_RESULT_IN_PROGRESS =>
            {
                self.stats.mode_refusals += 1;
                tracing::warn!(sysid = self.sysid, result = ?a.result, retry_s = self.mode_retry_us / 1_000_000, "vehicle refused the offboard/guided mode switch");
                self.mode_retry_us = (self.mode_retry_us * 2).min(MODE_RETRY_MAX_US);
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let s = Seen {
                    pos: Vec2::new(p.x as f64, p.y as f64),
                    vel: Vec2::new(p.vx as f64, p.vy as f64),
                    alt: -(p.z as f64),
                    time_ms: p.time_boot_ms,
                    rx_us: now_us,
                };
                self.stats.states += 1;
                if self.first.is_none_or(|f| p.time_boot_ms < f.time_ms) {
                    // First report, or the vehicle rebooted.
                    self.first = Some(s);
                }
                self.seen = Some(s);
                if self.link_lost {
                    self.link_lost = false;
                    tracing::info!(sysid = self.sysid, "vehicle telemetry is back");
                }
                if self.start_on_first_state && self.started.is_none() {
                    self.start_on_first_state = false;
                    if let Err(e) = self.start(now_us) {
                        tracing::warn!(sysid = self.sysid, "--start: {e}");
                    }
                }
                self.try_rejoin();
                self.control(now_us, s);
            }
            _ => {}
        }
    }

    /// Whether the catch-up guard flies at `dist` m from the slot: from
    /// beyond `GUARD_ENTER` until within `GUARD_EXIT`, as the SITL's
    /// in-process agents (the agent was trained within 10 m of its slot and
    /// can run away from a far one). Each hand-over is logged and sent as
    /// one STATUSTEXT.
    fn out_of_range(&mut self, dist: f64) -> bool {
        use crate::mav::swarm::{GUARD_ENTER, GUARD_EXIT};
        if !self.guarded && dist > GUARD_ENTER {
            self.guarded = true;
            self.stats.guard_engagements += 1;
            let distance_m = format!("{dist:.1}");
            tracing::warn!(
                sysid = self.sysid,
                distance_m,
                "slot out of the agent's range: classical catch-up until within {GUARD_EXIT} m"
            );
            self.statustext(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Slot {dist:.0} m away: catch-up"),
            );
        } else if self.guarded && dist < GUARD_EXIT {
            self.guarded = false;
            tracing::info!(sysid = self.sysid, "agent back on its slot");
            self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Agent back on its slot");
        }
        self.guarded
    }

    /// The slot now and the acceleration to send: the agent's action, or
    /// the catch-up guard's while the slot is out of the agent's range.
    fn decide(&mut self, tgt: &Target, s: Seen) -> (Vec2, Vec2) {
        let t = self.clock_us(s.time_ms as f64);
        let dt = (self.dt * 1e6) as u64;
        let sp = tgt.at(t);
        let (prev, next) = (tgt.at(t.saturating_sub(dt)), tgt.at(t + dt));
        let vel = (next - prev) / (2.0 * self.dt);
        if self.out_of_range((sp - s.pos).norm()) {
            self.stats.guard_steps += 1;
            let slot = SlotMotion {
                pos: sp,
                vel,
                acc: (next - sp * 2.0 + prev) / (self.dt * self.dt),
            };
            let world = VehicleState {
                pos: s.pos,
                vel: s.vel,
            };
            let gains = ClassicalGains::default();
            let a = catch_up_accel(gains, slot, &world, self.a_max, GUARD_MAX_CLOSING);
            return (sp, a);
        }
        // Seen from the target's formation frame, as the in-process agent
        // sees it (swarm.rs): a mission far from home looks like a
        // formation at the origin.
        let o = tgt.frame_origin(t);
        let local = VehicleState {
            pos: s.pos - o,
            vel: s.vel,
        };
        let mut obs = vec![0.0f32; self.spec.dim()];
        (self.spec).observe_at(&local, |j| tgt.at(t + j as u64 * dt) - o, vel, &mut obs);
        (sp, self.agent.decide(&obs).acceleration(self.a_max))
    }

    /// One control decision per state report: the slot from the formation
    /// and the start time only, the agent's action as an acceleration.
    pub(super) fn control(&mut self, now_us: u64, s: Seen) {
        // An autopilot we cannot switch into a setpoint mode is not flown.
        if !self.engaged || !self.armed || s.alt < 0.5 || self.flavour.is_none() {
            return;
        }
        let Some(tgt) = self.target.take() else {
            return;
        };
        let (sp, a) = self.decide(&tgt, s);
        self.target = Some(tgt);
        self.slot_pos = Some(sp);
        use PositionTargetTypemask as T;
        let mask = crate::mav::vehicle::accel_only_typemask();
        self.out.push(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: s.time_ms,
                afx: a.x as f32,
                afy: a.y as f32,
                type_mask: mask,
                target_system: self.sysid,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
        // Our slot, for ground stations and tests: where we are taking it.
        self.out.push(MavMessage::POSITION_TARGET_LOCAL_NED(
            POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: s.time_ms,
                x: sp.x as f32,
                y: sp.y as f32,
                z: -(s.alt as f32),
                afx: a.x as f32,
                afy: a.y as f32,
                type_mask: mask
                    & !(T::POSITION_TARGET_TYPEMASK_X_IGNORE
                        | T::POSITION_TARGET_TYPEMASK_Y_IGNORE),
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
        self.stats.setpoints += 1;
        self.streamed += 1;
        // Into the setpoint mode: PX4 wants the stream first, ArduPilot
        // takes setpoints in GUIDED. Refusals back the retries off.
        if !self.setpoint_mode() {
            let due = self
                .last_mode_request_us
                .is_none_or(|t| now_us >= t + self.mode_retry_us);
            let ready = self.flavour != Some(Flavour::Px4) || self.streamed >= PX4_PRESTREAM;
            if due && ready && self.flavour.is_some() {
                self.last_mode_request_us = Some(now_us);
                self.stats.mode_requests += 1;
                let p2 = match self.flavour {
                    Some(Flavour::Px4) => 6.0,
                    _ => 4.0,
                };
                self.command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, p2, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
            }
        }
    }

    /// Our heartbeat (1 Hz), the telemetry we need (asked every 5 s, in
    /// case the vehicle restarted), mission retries and link watching.
    pub fn handle_timeout(&mut self, now_us: u64) {
        if now_us >= self.next_hb_us {
            self.next_hb_us = now_us + 1_000_000;
            self.out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: if self.engaged {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            }));
        }
        self.missions.handle_timeout(now_us);
        self.drain_missions();
        if now_us >= self.next_interval_us && self.flavour.is_some() {
            self.next_interval_us = now_us + 5_000_000;
            // LOCAL_POSITION_NED at the control rate, SYSTEM_TIME at 1 Hz.
            let us = (self.dt * 1e6) as f32;
            self.command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [32.0, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            self.command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [2.0, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            if self.geo.is_none() {
                self.command(
                    MavCmd::MAV_CMD_REQUEST_MESSAGE,
                    [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
            }
        }
        match self.seen {
            None if now_us >= self.next_warn_us => {
                self.next_warn_us = now_us + self.warn_every_us;
                self.warn_every_us = (self.warn_every_us * 2).min(WARN_MAX_US);
                tracing::warn!(
                    sysid = self.sysid,
                    "no LOCAL_POSITION_NED from the vehicle yet: is it there, with this system id, on this endpoint?"
                );
            }
            Some(s) if !self.link_lost && now_us > s.rx_us + LINK_LOST_US => {
                self.link_lost = true;
                self.stats.link_losses += 1;
                tracing::warn!(
                    sysid = self.sysid,
                    engaged = self.engaged,
                    "lost the vehicle's telemetry: no setpoints until it is back (the vehicle's own setpoint failsafe holds it)"
                );
            }
            _ => {}
        }
    }
}
