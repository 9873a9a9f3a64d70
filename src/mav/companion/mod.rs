//! Gateway mode (`swarmgate agent`): the trained agent as a companion
//! computer of one vehicle that lives elsewhere (our SITL in external
//! control, PX4, ArduPilot). Sans-IO like the vehicles: inputs are
//! `handle_message(now_us, from, msg)` and `handle_timeout(now_us)`,
//! outputs `poll_transmit()`; the state file is written by the service
//! from [`AgentLink::saved`]. It reads only its own vehicle's telemetry,
//! the formation library and what ground stations tell its component:
//! no other vehicle's state, no central unit.
//!
//! Its component (sysid N, component 191) serves the formation missions
//! of the SITL issue to ground stations: parameters (FORM_ID, FORM_SLOT,
//! FORM_ORIG_N/E, FORM_CENTRE, FORM_ASSEMBLE, the mission speed), the
//! mission protocol (a waypoint mission for this vehicle, or the path of
//! the formation centre) and MAV_CMD_MISSION_START, so the autopilot keeps
//! its own mission and failsafes.
//!
//! Formation time: the vehicle's clock. With SYSTEM_TIME carrying Unix
//! time (PX4 and ArduPilot with GPS time, our SITL always) formation time
//! is Unix time, so agents of different vehicles started by one broadcast
//! agree on it to within the command's delivery time, and a restarted
//! agent rejoins in phase from its state file. Without Unix time it is
//! the vehicle's boot clock (time_boot_ms).

mod control;
mod engage;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use ::mavlink::dialects::common::*;
use ::mavlink::Message as _;
use serde::{Deserialize, Serialize};

use crate::core::formation::{Formation, FormationSet};
use crate::core::sensors::ObsSpec;
use crate::core::sim::{Vec2, VehicleState};
use crate::learn::model::Model;
use crate::learn::AgentPolicy;
use crate::mav::mission::{self, Missions, Peer};
use crate::mav::params::{self, Encoding, Params, P};
use crate::mav::vehicle::geo::Geo;
use crate::mav::vehicle::{path_motion, plan_path, Flavour, PathPlan, Target};

/// Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
pub const COMPID: u8 = 191;
/// First and longest wait before the mode switch is asked again, µs: the
/// wait doubles after every refusal.
const MODE_RETRY_US: u64 = 1_000_000;
const MODE_RETRY_MAX_US: u64 = 16_000_000;
/// Setpoints streamed before PX4's OFFBOARD switch is asked for.
const PX4_PRESTREAM: u32 = 5;
/// No LOCAL_POSITION_NED for this long: the link is reported lost.
const LINK_LOST_US: u64 = 1_500_000;
/// Warnings about a vehicle never heard, or of an unknown autopilot, start
/// at this interval and back off to the maximum.
const WARN_FIRST_US: u64 = 5_000_000;
const WARN_MAX_US: u64 = 60_000_000;
/// Parameters the agent component serves (the SITL's formation names).
const PARAMS: [&str; 8] = [
    "FORM_ID",
    "FORM_SLOT",
    "FORM_ORIG_N",
    "FORM_ORIG_E",
    "FORM_ASSEMBLE",
    "FORM_CENTRE",
    "WPNAV_SPEED",
    "MPC_XY_CRUISE",
];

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
    pub mode_refusals: u64,
    pub link_losses: u64,
    /// Times the slot was out of the agent's range, and setpoints the
    /// catch-up guard sent meanwhile (as the SITL's in-process agents).
    pub guard_engagements: u64,
    pub guard_steps: u64,
}

/// A started formation, enough to rebuild the slot's target.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Started {
    /// Formation time 0 (after any FORM_ASSEMBLE wait it is the epoch),
    /// in µs of the clock below.
    pub epoch_us: u64,
    /// The epoch is Unix time (else the vehicle's boot clock).
    pub unix: bool,
    /// The stored mission was started from this item (None: a library
    /// formation).
    pub mission_from: Option<u16>,
}

/// What survives a restart of the agent (`--state DIR`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Saved {
    pub sysid: u8,
    pub params: Vec<(String, f64)>,
    /// The stored mission, each item as its MAVLink 2 frame in hex (the
    /// codec is the schema).
    pub mission: Vec<String>,
    pub started: Option<Started>,
}

pub struct AgentLink {
    pub sysid: u8,
    library: Arc<FormationSet>,
    default_formation: Arc<Formation>,
    agent: AgentPolicy,
    spec: ObsSpec,
    a_max: f64,
    dt: f64,
    pub params: Params,
    pub missions: Missions,
    /// From the vehicle's HEARTBEAT.
    pub flavour: Option<Flavour>,
    pub armed: bool,
    custom_mode: u32,
    seen: Option<Seen>,
    first: Option<Seen>,
    /// Vehicle Unix time minus its boot time, µs (from SYSTEM_TIME).
    unix_offset_us: Option<i64>,
    /// The last SYSTEM_TIME: the vehicle's boot clock, ms, and our link time
    /// at receipt (a clock message, fresher than the state stamps).
    sys_time: Option<(f64, u64)>,
    /// The vehicle clock's rate against ours, from the last two SYSTEM_TIMEs.
    sys_rate: Option<f64>,
    /// The vehicle's local frame on the globe (from HOME_POSITION).
    geo: Option<Geo>,
    /// The slot's path, on the formation clock; None until started.
    pub target: Option<Target>,
    pub started: Option<Started>,
    /// Restored from the state file, applied once the vehicle's clock is known.
    rejoin: Option<Started>,
    /// We fly the vehicle: false before a start, and after the vehicle
    /// left the setpoint mode by someone else's hand (a pilot, a GCS or a
    /// failsafe): then we stand by until the next start.
    pub engaged: bool,
    in_mode_seen: bool,
    start_on_first_state: bool,
    last_mode_request_us: Option<u64>,
    mode_retry_us: u64,
    streamed: u32,
    next_hb_us: u64,
    next_interval_us: u64,
    next_warn_us: u64,
    warn_every_us: u64,
    link_lost: bool,
    dirty: bool,
    out: Vec<MavMessage>,
    pub stats: AgentStats,
    /// The last slot flown (for POSITION_TARGET_LOCAL_NED and logs).
    pub slot_pos: Option<Vec2>,
    /// The slot is out of the agent's range: the catch-up guard flies.
    pub guarded: bool,
}

impl AgentLink {
    /// `formation` flies while FORM_ID is -1; `slot` is FORM_SLOT's default.
    pub fn new(
        sysid: u8,
        library: Arc<FormationSet>,
        formation: Arc<Formation>,
        slot: usize,
        model: &Model,
        start_now: bool,
    ) -> AgentLink {
        let table = params::defaults(
            sysid,
            &params::Seat {
                slot,
                ..params::Seat::default()
            },
            10.0,
            3.0,
        )
        .into_iter()
        .filter(|p| PARAMS.contains(&p.name))
        .collect();
        AgentLink {
            sysid,
            library,
            default_formation: formation,
            agent: AgentPolicy::of_model(model),
            spec: model.info.obs.clone(),
            a_max: model.info.a_max,
            dt: model.info.dt,
            params: Params::new(table, Encoding::CCast),
            missions: Missions::default(),
            flavour: None,
            armed: false,
            custom_mode: 0,
            seen: None,
            first: None,
            unix_offset_us: None,
            sys_time: None,
            sys_rate: None,
            geo: None,
            target: None,
            started: None,
            rejoin: None,
            engaged: false,
            in_mode_seen: false,
            start_on_first_state: start_now,
            last_mode_request_us: None,
            mode_retry_us: MODE_RETRY_US,
            streamed: 0,
            next_hb_us: 0,
            next_interval_us: 0,
            next_warn_us: WARN_FIRST_US,
            warn_every_us: WARN_FIRST_US,
            link_lost: false,
            dirty: false,
            out: Vec::new(),
            stats: AgentStats::default(),
            slot_pos: None,
            guarded: false,
        }
    }

    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        if self.out.is_empty() {
            None
        } else {
            Some(self.out.remove(0))
        }
    }

    // ---------------------------------------------------------- persistence

    /// The state to keep, when it changed since the last call.
    pub fn take_saved(&mut self) -> Option<Saved> {
        if !std::mem::take(&mut self.dirty) {
            return None;
        }
        Some(self.saved())
    }

    pub fn saved(&self) -> Saved {
        let params = self.params.saved();
        let mission = mission::items_to_hex(self.sysid, COMPID, &self.missions.items);
        Saved {
            sysid: self.sysid,
            params,
            mission,
            // A restored start not yet rejoined is still the one to keep.
            started: self.started.or(self.rejoin),
        }
    }

    /// Restores a saved state; a started formation is rejoined in phase as
    /// soon as the vehicle's Unix time is known.
    pub fn restore(&mut self, s: &Saved) -> Result<(), String> {
        if s.sysid != self.sysid {
            return Err(format!(
                "state is for system {}, not {}",
                s.sysid, self.sysid
            ));
        }
        let items = mission::items_from_hex(&s.mission)?;
        self.params.restore(&s.params)?;
        self.missions.items = items;
        self.rejoin = s.started.filter(|st| st.unix);
        if s.started.is_some_and(|st| !st.unix) {
            tracing::warn!(
                sysid = self.sysid,
                "saved start is on the vehicle's boot clock, which a reboot resets: waiting for a new start"
            );
        }
        Ok(())
    }

    // ----------------------------------------------------------------- time

    /// The vehicle's boot clock now, ms, from its last report and the rate
    /// its clock ran at against ours (the SITL may run faster than real time).
    fn vehicle_time_ms(&self, now_us: u64) -> Option<f64> {
        let s = self.seen?;
        let rate = match self.first {
            _ if self.sys_rate.is_some() => self.sys_rate.unwrap_or(1.0),
            Some(f) if s.rx_us > f.rx_us + 500_000 => {
                (s.time_ms.wrapping_sub(f.time_ms)) as f64 / ((s.rx_us - f.rx_us) as f64 / 1000.0)
            }
            _ => 1.0,
        };
        // From SYSTEM_TIME when there is one: state messages carry the
        // time of their sample, which may be a control period old.
        let (t, rx) = self
            .sys_time
            .filter(|&(_, rx)| now_us < rx + 2_000_000)
            .unwrap_or((s.time_ms as f64, s.rx_us));
        Some(t + (now_us.saturating_sub(rx)) as f64 / 1000.0 * rate)
    }

    /// A vehicle boot time (ms) on the formation clock (µs).
    fn clock_us(&self, boot_ms: f64) -> u64 {
        let boot_us = (boot_ms * 1000.0) as i64;
        boot_us
            .saturating_add(self.unix_offset_us.unwrap_or(0))
            .max(0) as u64
    }

    // ---------------------------------------------------------------- modes

    fn setpoint_mode(&self) -> bool {
        match self.flavour {
            Some(Flavour::ArduPilot) => self.custom_mode == 4,
            Some(Flavour::Px4) => (self.custom_mode >> 16) & 0xff == 6,
            None => false,
        }
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) {
        self.out
            .push(crate::mav::command_long((self.sysid, 1), cmd, p, 0));
    }

    fn statustext(&mut self, sev: MavSeverity, text: &str) {
        self.out.push(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: sev,
            text: text.into(),
            id: 0,
            chunk_seq: 0,
        }));
    }

    // ---------------------------------------------------------------- start

    // ------------------------------------------------------------- messages

    pub fn handle_message(&mut self, now_us: u64, from_sys: u8, from_comp: u8, msg: &MavMessage) {
        if from_sys == self.sysid && from_comp == 1 {
            self.on_vehicle_message(now_us, msg);
            return;
        }
        let ts = msg.target_system_id();
        let tc = msg.target_component_id();
        let from = Peer {
            sysid: from_sys,
            compid: from_comp,
        };
        // Parameters and missions: only when addressed to our component
        // exactly (component 0 is the autopilot's business too, and a GCS
        // would see two parameter lists or two missions).
        if ts == Some(self.sysid) && tc == Some(COMPID) {
            if self.missions.handle(now_us, from, msg) {
                self.drain_missions();
                return;
            }
            if let Some(replies) = self.params.handle(from, msg) {
                if matches!(msg, MavMessage::PARAM_SET(_)) {
                    self.dirty = true;
                }
                self.out.extend(replies.into_iter().map(|(_, m)| m));
                return;
            }
        }
        if let MavMessage::COMMAND_LONG(c) = msg {
            let for_us = (c.target_system == self.sysid || c.target_system == 0)
                && (c.target_component == COMPID || c.target_component == 0);
            if !for_us {
                return;
            }
            let result = match c.command {
                MavCmd::MAV_CMD_MISSION_START => match self.start(now_us) {
                    Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
                    Err(e) => {
                        tracing::warn!(sysid = self.sysid, "start refused: {e}");
                        self.statustext(MavSeverity::MAV_SEVERITY_WARNING, &format!("Agent: {e}"));
                        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    }
                },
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

    fn drain_missions(&mut self) {
        while let Some((_, m)) = self.missions.poll_transmit() {
            self.out.push(m);
        }
        while let Some(e) = self.missions.poll_event() {
            if matches!(e, mission::Event::Stored(_) | mission::Event::Cleared) {
                self.dirty = true;
            }
        }
    }

    pub fn poll_timeout(&self) -> u64 {
        let mut t = self.next_hb_us;
        // The warning timer runs only until the first telemetry: after
        // that it is never moved on, and a deadline in the past would
        // wake the runner at once, every time.
        if self.seen.is_none() {
            t = t.min(self.next_warn_us);
        }
        if self.flavour.is_some() {
            t = t.min(self.next_interval_us);
        }
        if let Some(m) = self.missions.poll_timeout() {
            t = t.min(m);
        }
        if let Some(s) = self.seen {
            if !self.link_lost {
                t = t.min(s.rx_us + LINK_LOST_US + 1);
            }
        }
        t
    }
}
