//! Gateway mode (`swarmgate agent`): the trained agent as a companion
//! computer of one vehicle that lives elsewhere (our SITL in external
//! control, PX4, ArduPilot). Sans-IO like the vehicles: inputs are
//! `handle_message(now_us, from, msg)` and `handle_timeout(now_us)`,
//! outputs `poll_transmit()`. It reads only its own vehicle's telemetry and
//! the formation definition: no other vehicle's state, no central unit.

use std::sync::Arc;

use ::mavlink::dialects::common::*;

use crate::agent::model::Model;
use crate::agent::AgentPolicy;
use crate::formation::Formation;
use crate::sensors::ObsSpec;
use crate::sim::{Vec2, VehicleState};
use crate::vehicle::Flavour;

/// Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
pub const COMPID: u8 = 191;
/// How often the mode switch is asked again while it has not happened, µs.
const MODE_RETRY_US: u64 = 1_000_000;
/// Setpoints streamed before PX4's OFFBOARD switch is asked for.
const PX4_PRESTREAM: u32 = 5;

/// The vehicle's state as its telemetry reports it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    pos: Vec2,
    vel: Vec2,
    alt: f64,
    /// The vehicle's time_boot_ms and our link time at receipt.
    time_ms: u32,
    rx_us: u64,
}

#[derive(Debug, Default, Clone, Copy)]
pub struct AgentStats {
    pub states: u64,
    pub setpoints: u64,
    pub mode_requests: u64,
}

pub struct AgentLink {
    pub sysid: u8,
    formation: Arc<Formation>,
    slot: usize,
    origin: Vec2,
    agent: AgentPolicy,
    spec: ObsSpec,
    a_max: f64,
    dt: f64,
    /// From the vehicle's HEARTBEAT.
    pub flavour: Option<Flavour>,
    pub armed: bool,
    custom_mode: u32,
    seen: Option<Seen>,
    first: Option<Seen>,
    /// Formation time origin in the vehicle's clock, ms (set by the start).
    pub epoch_ms: Option<f64>,
    start_on_first_state: bool,
    last_mode_request_us: Option<u64>,
    streamed: u32,
    next_hb_us: u64,
    next_interval_us: u64,
    out: Vec<MavMessage>,
    pub stats: AgentStats,
    /// The last slot flown (for POSITION_TARGET_LOCAL_NED and logs).
    pub slot_pos: Option<Vec2>,
}

impl AgentLink {
    pub fn new(
        sysid: u8,
        formation: Arc<Formation>,
        slot: usize,
        model: &Model,
        start_now: bool,
    ) -> AgentLink {
        AgentLink {
            sysid,
            formation,
            slot,
            origin: Vec2::zeros(),
            agent: AgentPolicy::new(model.net.clone()),
            spec: model.info.obs.clone(),
            a_max: model.info.a_max,
            dt: model.info.dt,
            flavour: None,
            armed: false,
            custom_mode: 0,
            seen: None,
            first: None,
            epoch_ms: None,
            start_on_first_state: start_now,
            last_mode_request_us: None,
            streamed: 0,
            next_hb_us: 0,
            next_interval_us: 0,
            out: Vec::new(),
            stats: AgentStats::default(),
            slot_pos: None,
        }
    }

    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        if self.out.is_empty() {
            None
        } else {
            Some(self.out.remove(0))
        }
    }

    /// The vehicle's clock now, ms, from its last report and the rate its
    /// clock ran at against ours (the SITL may run faster than real time).
    fn vehicle_time_ms(&self, now_us: u64) -> Option<f64> {
        let s = self.seen?;
        let rate = match self.first {
            Some(f) if s.rx_us > f.rx_us + 500_000 => {
                (s.time_ms.wrapping_sub(f.time_ms)) as f64 / ((s.rx_us - f.rx_us) as f64 / 1000.0)
            }
            _ => 1.0,
        };
        Some(s.time_ms as f64 + (now_us.saturating_sub(s.rx_us)) as f64 / 1000.0 * rate)
    }

    fn setpoint_mode(&self) -> bool {
        match self.flavour {
            Some(Flavour::ArduPilot) => self.custom_mode == 4,
            Some(Flavour::Px4) => (self.custom_mode >> 16) & 0xff == 6,
            None => false,
        }
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) {
        self.out.push(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: self.sysid,
            target_component: 1,
            confirmation: 0,
        }));
    }

    /// Starts the formation: formation time 0 is the vehicle's clock now.
    pub fn start(&mut self, now_us: u64) -> bool {
        match self.vehicle_time_ms(now_us) {
            Some(t) => {
                self.epoch_ms = Some(t);
                tracing::info!(sysid = self.sysid, epoch_ms = t, formation = %self.formation.name, slot = self.slot, "formation started");
                true
            }
            None => false,
        }
    }

    pub fn handle_message(&mut self, now_us: u64, from_sys: u8, from_comp: u8, msg: &MavMessage) {
        if from_sys == self.sysid && from_comp == 1 {
            match msg {
                MavMessage::HEARTBEAT(h) => {
                    let f = match h.autopilot {
                        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPilot),
                        MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
                        _ => None,
                    };
                    if f.is_none() && self.flavour.is_none() {
                        tracing::warn!(sysid = self.sysid, autopilot = ?h.autopilot, "vehicle is neither PX4 nor ArduPilot: no mode switch known");
                    }
                    self.flavour = f;
                    self.custom_mode = h.custom_mode;
                    self.armed = h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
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
                    if self.first.is_none() {
                        self.first = Some(s);
                    }
                    self.seen = Some(s);
                    if self.start_on_first_state && self.epoch_ms.is_none() {
                        self.start(now_us);
                    }
                    self.control(now_us, s);
                }
                _ => {}
            }
            return;
        }
        // Commands for us (component 191, or every component).
        if let MavMessage::COMMAND_LONG(c) = msg {
            let for_us = (c.target_system == self.sysid || c.target_system == 0)
                && (c.target_component == COMPID || c.target_component == 0);
            if !for_us {
                return;
            }
            let result = match c.command {
                MavCmd::MAV_CMD_MISSION_START => {
                    if self.start(now_us) {
                        MavResult::MAV_RESULT_ACCEPTED
                    } else {
                        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    }
                }
                _ if c.target_component == COMPID => MavResult::MAV_RESULT_UNSUPPORTED,
                _ => return,
            };
            self.out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
                progress: 0,
                result_param2: 0,
                target_system: from_sys,
                target_component: from_comp,
            }));
        }
    }

    /// One control decision per state report: the slot from the formation
    /// and the start time only, the agent's action as an acceleration.
    fn control(&mut self, now_us: u64, s: Seen) {
        let Some(epoch) = self.epoch_ms else { return };
        if !self.armed || s.alt < 0.5 {
            return;
        }
        let t = (s.time_ms as f64 - epoch) / 1000.0;
        let f = self.formation.clone();
        let at = |tt: f64| self.origin + f.position(self.slot, tt.max(0.0));
        let dt = self.dt;
        let vel = (at(t + dt) - at(t - dt)) / (2.0 * dt);
        let local = VehicleState {
            pos: s.pos - self.origin,
            vel: s.vel,
        };
        let mut obs = vec![0.0f32; self.spec.dim()];
        let origin = self.origin;
        self.spec
            .observe_at(&local, |j| at(t + j as f64 * dt) - origin, vel, &mut obs);
        let a = self.agent.decide(&obs).acceleration(self.a_max);
        self.slot_pos = Some(at(t));
        use PositionTargetTypemask as T;
        let mask = crate::vehicle::accel_only_typemask();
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
        let sp = at(t);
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
        // takes setpoints in GUIDED.
        if !self.setpoint_mode() {
            let due = self
                .last_mode_request_us
                .is_none_or(|t| now_us >= t + MODE_RETRY_US);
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

    /// Our heartbeat (1 Hz) and the telemetry rate we need (every 5 s,
    /// in case the vehicle restarted).
    pub fn handle_timeout(&mut self, now_us: u64) {
        if now_us >= self.next_hb_us {
            self.next_hb_us = now_us + 1_000_000;
            self.out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
        if now_us >= self.next_interval_us && self.flavour.is_some() {
            self.next_interval_us = now_us + 5_000_000;
            // LOCAL_POSITION_NED at the control rate.
            let us = (self.dt * 1e6) as f32;
            self.command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [32.0, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
        }
    }

    pub fn poll_timeout(&self) -> u64 {
        self.next_hb_us.min(if self.flavour.is_some() {
            self.next_interval_us
        } else {
            u64::MAX
        })
    }
}
