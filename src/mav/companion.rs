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
use crate::mav::vehicle::{plan_path, Flavour, PathPlan, Target};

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
        let table = params::defaults(sysid, slot, 10.0, 3.0)
            .into_iter()
            .filter(|p| PARAMS.contains(&p.name))
            .collect();
        AgentLink {
            sysid,
            library,
            default_formation: formation,
            agent: AgentPolicy::new(model.net.clone()),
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

    /// Hands the vehicle back before we stop (shutdown): it holds position
    /// in its own loiter mode instead of waiting out the setpoint failsafe.
    pub fn release(&mut self) {
        if self.engaged && self.setpoint_mode() {
            let p = match self.flavour {
                Some(Flavour::Px4) => [1.0, 4.0, 3.0], // AUTO.LOITER
                _ => [1.0, 5.0, 0.0],                  // LOITER
            };
            tracing::info!(
                sysid = self.sysid,
                "agent stopping: vehicle to its loiter mode"
            );
            self.command(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0],
            );
        }
        self.engaged = false;
    }

    // ---------------------------------------------------------------- start

    /// Starts the formation now: the stored mission if there is one (way
    /// 2, or way 3 with FORM_CENTRE = 1), else the FORM_ID library
    /// formation (way 1). Err is the reason to refuse.
    pub fn start(&mut self, now_us: u64) -> Result<(), String> {
        let t = self
            .vehicle_time_ms(now_us)
            .ok_or("no LOCAL_POSITION_NED from the vehicle yet")?;
        let from = if self.missions.items.is_empty() {
            None
        } else {
            Some(0)
        };
        let wait = if from.is_some() {
            (self.params.value(P::FORM_ASSEMBLE).max(0.0) * 1e6) as u64
        } else {
            0
        };
        let st = Started {
            epoch_us: self.clock_us(t) + wait,
            unix: self.unix_offset_us.is_some(),
            mission_from: from,
        };
        self.start_at(st)
    }

    /// Builds the target of a start (new, or restored from the state file).
    fn start_at(&mut self, st: Started) -> Result<(), String> {
        let shape = || -> Result<(Arc<Formation>, usize), String> {
            let id = self.params.value(P::FORM_ID);
            let f = if id < 0.0 {
                self.default_formation.clone()
            } else {
                self.library
                    .formations
                    .get(id as usize)
                    .cloned()
                    .ok_or(format!("no FORM_ID {id} in the library"))?
            };
            let slot = self.params.value(P::FORM_SLOT) as usize;
            if slot >= f.vehicles {
                return Err(format!(
                    "{} has {} slots, FORM_SLOT is {slot}",
                    f.name, f.vehicles
                ));
            }
            Ok((f, slot))
        };
        let target = match st.mission_from {
            None => {
                let (f, slot) = shape()?;
                Target::Formation {
                    f,
                    slot,
                    origin: Vec2::new(
                        self.params.value(P::FORM_ORIG_N),
                        self.params.value(P::FORM_ORIG_E),
                    ),
                    epoch_us: st.epoch_us,
                }
            }
            Some(from) => {
                let needs_geo = self
                    .missions
                    .items
                    .iter()
                    .any(|it| mission::is_global(it.frame));
                let geo = self.geo;
                if needs_geo && geo.is_none() {
                    return Err("no HOME_POSITION from the vehicle yet (global waypoints)".into());
                }
                let here = self.seen.map(|s| s.pos).unwrap_or_default();
                let to_local = |it: &MISSION_ITEM_INT_DATA| {
                    if mission::is_global(it.frame) {
                        if it.x == 0 && it.y == 0 {
                            return here;
                        }
                        geo.expect("checked above")
                            .to_local(it.x as f64 * 1e-7, it.y as f64 * 1e-7)
                    } else {
                        Vec2::new(it.x as f64 * 1e-4, it.y as f64 * 1e-4)
                    }
                };
                let Some(PathPlan {
                    points,
                    items,
                    speed,
                    ..
                }) = plan_path(
                    &self.missions.items,
                    from,
                    self.flavour == Some(Flavour::ArduPilot),
                    self.params.value(P::MPC_XY_CRUISE),
                    to_local,
                    |it| it.z as f64,
                )
                else {
                    return Err("the stored mission has no waypoint".into());
                };
                let shape = if self.params.value(P::FORM_CENTRE) >= 1.0 {
                    Some(shape()?)
                } else {
                    None
                };
                Target::path(points, items, speed, st.epoch_us, shape)
            }
        };
        tracing::info!(
            sysid = self.sysid,
            epoch_us = st.epoch_us,
            unix = st.unix,
            mission = ?st.mission_from,
            "formation started"
        );
        self.target = Some(target);
        self.started = Some(st);
        self.engaged = true;
        self.in_mode_seen = false;
        self.mode_retry_us = MODE_RETRY_US;
        self.last_mode_request_us = None;
        self.dirty = true;
        Ok(())
    }

    /// A restored start, once the vehicle's Unix time (and home, for
    /// global waypoints) is known.
    fn try_rejoin(&mut self) {
        let Some(st) = self.rejoin else { return };
        if self.unix_offset_us.is_none() || self.seen.is_none() || self.flavour.is_none() {
            return;
        }
        let needs_geo = self
            .missions
            .items
            .iter()
            .any(|it| mission::is_global(it.frame));
        if st.mission_from.is_some() && needs_geo && self.geo.is_none() {
            return;
        }
        self.rejoin = None;
        match self.start_at(st) {
            Ok(()) => {
                tracing::info!(sysid = self.sysid, "rejoined the saved formation in phase")
            }
            Err(e) => tracing::warn!(sysid = self.sysid, "cannot rejoin the saved formation: {e}"),
        }
    }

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

    fn on_vehicle_message(&mut self, now_us: u64, msg: &MavMessage) {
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

    /// One control decision per state report: the slot from the formation
    /// and the start time only, the agent's action as an acceleration.
    fn control(&mut self, now_us: u64, s: Seen) {
        // An autopilot we cannot switch into a setpoint mode is not flown.
        if !self.engaged || !self.armed || s.alt < 0.5 || self.flavour.is_none() {
            return;
        }
        let Some(tgt) = self.target.as_ref() else {
            return;
        };
        let t = self.clock_us(s.time_ms as f64);
        let dt = (self.dt * 1e6) as u64;
        // Seen from the target's formation frame, as the in-process agent
        // sees it (swarm.rs): a mission far from home looks like a
        // formation at the origin.
        let o = tgt.frame_origin(t);
        let vel = (tgt.at(t + dt) - tgt.at(t.saturating_sub(dt))) / (2.0 * self.dt);
        let local = VehicleState {
            pos: s.pos - o,
            vel: s.vel,
        };
        let mut obs = vec![0.0f32; self.spec.dim()];
        self.spec
            .observe_at(&local, |j| tgt.at(t + j as u64 * dt) - o, vel, &mut obs);
        let sp = tgt.at(t);
        let a = self.agent.decide(&obs).acceleration(self.a_max);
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

    pub fn poll_timeout(&self) -> u64 {
        let mut t = self.next_hb_us.min(self.next_warn_us);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::SetName;

    fn link(start: bool) -> AgentLink {
        let lib = Arc::new(FormationSet::embedded(SetName::Train).unwrap());
        let f = lib.formations[0].clone();
        let model =
            crate::learn::shipped_model(crate::core::sensors::SensorKind::Localization).unwrap();
        AgentLink::new(1, lib, f, 0, &model, start)
    }

    fn heartbeat(autopilot: MavAutopilot, custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn state(ms: u32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            z: -10.0,
            ..Default::default()
        })
    }

    fn mode_requests(out: &[MavMessage]) -> Vec<(f32, f32)> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                    Some((c.param2, c.param3))
                }
                _ => None,
            })
            .collect()
    }

    fn drain(l: &mut AgentLink) -> Vec<MavMessage> {
        std::iter::from_fn(|| l.poll_transmit()).collect()
    }

    #[test]
    fn refused_mode_switches_back_off_and_shutdown_hands_the_vehicle_back() {
        let mut l = link(true);
        let mut asked_at = vec![];
        for k in 0..600u64 {
            let now = k * 100_000;
            l.handle_message(
                now,
                1,
                1,
                &heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 5),
            );
            l.handle_message(now, 1, 1, &state((k * 100) as u32));
            if !mode_requests(&drain(&mut l)).is_empty() {
                asked_at.push(now / 100_000);
                let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_DO_SET_MODE,
                    result: MavResult::MAV_RESULT_DENIED,
                    ..Default::default()
                });
                l.handle_message(now, 1, 1, &ack);
            }
        }
        let gaps: Vec<u64> = asked_at.windows(2).map(|w| w[1] - w[0]).collect();
        assert_eq!(gaps[..4], [20, 40, 80, 160], "{asked_at:?}");
        assert!(gaps[4..].iter().all(|&g| g == 160), "{gaps:?}");
        assert_eq!(l.stats.mode_refusals as usize, asked_at.len());
        // In GUIDED now: on shutdown it asks for LOITER (5).
        l.handle_message(
            60_000_000,
            1,
            1,
            &heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4),
        );
        drain(&mut l);
        l.release();
        assert_eq!(mode_requests(&drain(&mut l)), vec![(5.0, 0.0)]);
    }

    #[test]
    fn an_unknown_autopilot_is_not_flown_and_a_pilot_switch_stands_the_agent_by() {
        let mut l = link(true);
        for k in 0..50u64 {
            l.handle_message(
                k * 100_000,
                1,
                1,
                &heartbeat(MavAutopilot::MAV_AUTOPILOT_GENERIC, 0),
            );
            l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
        }
        let out = drain(&mut l);
        assert!(out
            .iter()
            .all(|m| !matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
        assert!(mode_requests(&out).is_empty());
        // PX4 in OFFBOARD (main mode 6): setpoints flow; then a pilot picks
        // POSCTL (main mode 3): the agent stops and does not ask again.
        let px4 = |main: u32| heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, main << 16);
        for k in 50..60u64 {
            l.handle_message(k * 100_000, 1, 1, &px4(6));
            l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
        }
        assert!(drain(&mut l)
            .iter()
            .any(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
        for k in 60..100u64 {
            l.handle_message(k * 100_000, 1, 1, &px4(3));
            l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
        }
        let out = drain(&mut l);
        assert!(!l.engaged);
        assert!(mode_requests(&out).is_empty());
        assert!(out
            .iter()
            .all(|m| !matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
    }

    /// Found by `cargo fuzz run gateway`: a SYSTEM_TIME with a Unix time
    /// past i64 overflowed the offset.
    #[test]
    fn regression_fuzz_system_time_out_of_range() {
        let mut l = link(false);
        for unix in [u64::MAX, 1u64 << 63, 5] {
            let m = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: unix,
                time_boot_ms: u32::MAX,
            });
            l.handle_message(0, 1, 1, &m);
        }
        assert!(l.unix_offset_us.is_none());
    }

    #[test]
    fn saved_state_round_trips_and_bad_state_is_refused() {
        let mut l = link(false);
        l.params.set_internal(P::FORM_CENTRE, 1.0);
        l.missions.items = vec![MISSION_ITEM_INT_DATA {
            seq: 0,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            x: 120_000,
            y: -50_000,
            z: -10.0,
            ..Default::default()
        }];
        l.started = Some(Started {
            epoch_us: 1_700_000_000_000_000,
            unix: true,
            mission_from: Some(0),
        });
        let saved = l.saved();
        let mut back = link(false);
        back.restore(&saved).unwrap();
        assert_eq!(back.saved(), saved);
        assert_eq!(back.rejoin, saved.started);
        let mut wrong = saved.clone();
        wrong.mission[0].replace_range(0..2, "00");
        assert!(link(false)
            .restore(&wrong)
            .unwrap_err()
            .contains("mission item 0"));
        let mut other = saved.clone();
        other.sysid = 2;
        assert!(link(false).restore(&other).is_err());
    }
}
