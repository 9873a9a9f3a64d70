//! One simulated vehicle as the MAVLink network sees it: a sans-IO state
//! machine (quinn-proto style). Inputs are `handle_message(ctx, from, msg)`,
//! `handle_timeout(ctx)` and `step(ctx, accel)`; outputs are
//! `poll_transmit()`. Time is always an argument: `link_us` (the link clock,
//! wall time in the service, for protocol timeouts and telemetry rates) and
//! `sim_us` (the simulation clock, for `time_boot_ms`, formation time and
//! flight). The agent lives outside: the swarm asks the vehicle for its slot
//! and hands back the commanded acceleration.

// Deprecated messages and frames (MISSION_ITEM, MISSION_REQUEST, SET_MODE,
// GET_HOME_POSITION, the *_INT frames) are what real clients still send;
// serving them is the point, so the lint is off here.
#![allow(deprecated)]

mod commands;
mod failsafe;
pub mod flavour;
mod flight;
pub mod geo;
mod goto;
mod modes;
pub mod path;
pub mod profile;
mod setpoint;
mod telemetry;
#[cfg(test)]
mod tests;
mod yaw;

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use ::mavlink::dialects::common::*;

use crate::core::formation::{Formation, FormationSet};
use crate::core::sim::{self, Vec2, VehicleState};

use crate::mav::fence::Fence;
use crate::mav::ftp::{self, FtpServer};
use crate::mav::mission::{self, Micros, Missions, Peer};
use crate::mav::params::{self, Encoding, Params, P};
use commands::raw_unsupported_ack;
pub use commands::{Command, RAW_ACK_MARK};
pub use flavour::{Flavour, Mode, Refusal};
use flight::landed;
use geo::Geo;
pub use path::{group_key, path_motion, plan_path, PathPlan, SlotMemo, SlotMemos, Target};
pub use setpoint::{Setpoint, SetpointKind};

/// A waypoint is reached when the vehicle is this close to its slot after
/// the slot passed the waypoint, m.
pub const ACCEPT_RADIUS: f64 = 2.0;

/// Component id of every simulated autopilot.
pub const COMPID: u8 = 1;

/// Messages a vehicle can stream, with their default rates (Hz).
pub const STREAMS: &[(u32, &str)] = &[
    (0, "HEARTBEAT"),
    (1, "SYS_STATUS"),
    (2, "SYSTEM_TIME"),
    (24, "GPS_RAW_INT"),
    (30, "ATTITUDE"),
    (32, "LOCAL_POSITION_NED"),
    (33, "GLOBAL_POSITION_INT"),
    (42, "MISSION_CURRENT"),
    (74, "VFR_HUD"),
    (85, "POSITION_TARGET_LOCAL_NED"),
    (242, "HOME_POSITION"),
    (245, "EXTENDED_SYS_STATE"),
];

/// Per-vehicle settings from the service configuration.
#[derive(Debug, Clone)]
pub struct VehicleConfig {
    pub flavour: Flavour,
    /// Swarm home (local NED origin): lat, lon in degrees, alt AMSL in m.
    pub home: [f64; 3],
    /// This vehicle's start point, north/east of home, m.
    pub spawn: Vec2,
    pub takeoff_alt: f64,
    /// Mission speed when no DO_CHANGE_SPEED is given, m/s.
    pub mission_speed: f64,
    /// Stream rates by message id, Hz (0 = off).
    pub rates: BTreeMap<u32, f64>,
    /// Formation flown in the formation mode while FORM_ID is -1.
    pub formation: String,
    /// The vehicle's start place in its group's formation.
    pub seat: params::Seat,
    pub dt: f64,
    pub a_max: f64,
    /// No in-process agent: the vehicle flies external acceleration
    /// setpoints (PX4 OFFBOARD, ArduPilot GUIDED) and its own position
    /// controller otherwise (gateway mode).
    pub external: bool,
    /// Unix time of simulation time 0, µs (0 = unknown). The service reads
    /// the wall clock once at start; SYSTEM_TIME then reports this plus
    /// simulation time, so at any speed-up it stays one consistent clock
    /// that agents can agree on (formation start times, rejoin).
    pub boot_unix_us: u64,
}

/// The type_mask of an acceleration-only setpoint as PX4 offboard and
/// ArduPilot guided take it: position, velocity, z acceleration and yaw
/// ignored; x/y acceleration used.
pub fn accel_only_typemask() -> PositionTargetTypemask {
    use PositionTargetTypemask as T;
    T::POSITION_TARGET_TYPEMASK_X_IGNORE
        | T::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | T::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | T::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | T::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// Inputs shared by every vehicle at one instant.
pub struct Ctx<'a> {
    pub link_us: Micros,
    pub sim_us: u64,
    /// The vehicle clock as an autopilot's runs: simulation time carried on
    /// between steps by link time (SYSTEM_TIME and TIMESYNC report it, so
    /// agents reading it agree on "now" to better than a step; state
    /// messages keep the stamp of their sample, `sim_us`).
    pub clock_us: u64,
    /// Simulation time of the last ground-station HEARTBEAT, if any.
    pub gcs_heartbeat_us: Option<u64>,
    pub library: &'a FormationSet,
    /// Groups being flown ([`group_key`]: formation, count, origin) with
    /// their epoch: a vehicle that enters the formation mode joins its
    /// group in phase.
    pub running: &'a BTreeMap<String, u64>,
}

/// One stream's schedule.
#[derive(Debug, Clone, Copy)]
struct Stream {
    interval_us: u64,
    next_us: u64,
}

/// A vehicle's streams by message id, with the earliest time one is due
/// kept beside them: runners ask every vehicle when it next has something
/// to send far more often than a stream is due, and scanning every stream
/// each time was half of a lockstep harness's time in a profile. `next`
/// may be early (after a stream is replaced by a later one), never late:
/// an early `next` costs one scan, which sets it right.
#[derive(Debug, Clone, Default)]
struct Streams {
    map: BTreeMap<u32, Stream>,
    next: Option<u64>,
}

impl Streams {
    fn insert(&mut self, id: u32, s: Stream) {
        self.map.insert(id, s);
        self.next = Some(self.next.map_or(s.next_us, |n| n.min(s.next_us)));
    }
    fn remove(&mut self, id: u32) {
        self.map.remove(&id);
        self.next = self.map.values().map(|s| s.next_us).min();
    }
    fn get(&self, id: u32) -> Option<&Stream> {
        self.map.get(&id)
    }
    /// The ids due at `now`, each moved to its next time (catching up
    /// without bursts after a stall).
    fn take_due(&mut self, now: u64) -> Vec<u32> {
        if self.next.is_none_or(|n| n > now) {
            return Vec::new();
        }
        let mut due = Vec::new();
        for (&id, s) in self.map.iter_mut().filter(|(_, s)| s.next_us <= now) {
            s.next_us = (s.next_us + s.interval_us).max(now + 1);
            if s.next_us + s.interval_us < now {
                s.next_us = now + s.interval_us;
            }
            due.push(id);
        }
        self.next = self.map.values().map(|s| s.next_us).min();
        due
    }
}

/// Counters the service reports.
#[derive(Debug, Default, Clone, Copy)]
pub struct VehicleStats {
    pub messages_in: u64,
    pub messages_out: u64,
    pub commands: u64,
    pub commands_refused: u64,
    pub setpoints: u64,
    /// Setpoints ignored: wrong type_mask or frame, non-finite, wrong mode.
    pub setpoints_refused: u64,
    pub setpoint_timeouts: u64,
}

pub struct Vehicle {
    pub sysid: u8,
    /// Slot index by default (vehicle i of the swarm flies slot i).
    pub index: usize,
    pub cfg: VehicleConfig,
    geo: Geo,
    /// Horizontal state, local NED (x north, y east), m and m/s.
    pub state: VehicleState,
    /// Height above home, m (up), and its rate.
    pub alt: f64,
    pub climb: f64,
    /// Height the vertical loop holds.
    alt_target: f64,
    pub armed: bool,
    pub mode: Mode,
    pub target: Target,
    /// Last commanded acceleration (for POSITION_TARGET_LOCAL_NED).
    pub accel: Vec2,
    /// Heading, radians east of north in (-pi, pi], and what turns it.
    pub yaw: f64,
    pub yaw_mode: yaw::YawMode,
    /// The newest external setpoint.
    pub setpoint: Option<Setpoint>,
    pub params: Params,
    pub missions: Missions,
    /// Mission speed set by DO_CHANGE_SPEED (command), m/s.
    speed_override: Option<f64>,
    /// Next MISSION_ITEM_REACHED to report on the current path.
    reached_next: usize,
    /// Where the running mission is (what MISSION_CURRENT reports).
    progress: Progress,
    /// Braking to a stop before holding (see `Vehicle::brake_and_hold`).
    braking: bool,
    streams: Streams,
    /// Messages waiting, with the peer they answer (None = broadcast).
    out: Vec<(Option<Peer>, MavMessage)>,
    pub stats: VehicleStats,
    /// Last seen link time (the heartbeat keeper uses it).
    last_hb_us: Option<Micros>,
    /// LOCAL_POSITION_NED stamps recently streamed, with the link time they
    /// went out: a setpoint echoing a stamp (as `swarmgate agent`'s do)
    /// measures the loop from telemetry out to setpoint in.
    lpn_sent: VecDeque<(u32, Micros)>,
    /// Those loop times, µs (the first 100,000).
    pub setpoint_latency_us: Vec<u32>,
    /// Parameters or mission changed since the last `take_saved`.
    dirty: bool,
    /// The GCS failsafe has fired and the link is still down.
    pub gcs_failsafe: bool,
    /// The geofence is breached (which limit).
    pub fence_breach: Option<&'static str>,
    /// The MAVLink FTP server.
    pub ftp: FtpServer,
    /// The uploaded fence (mission_type FENCE) in local metres.
    pub uploaded_fence: Fence,
    /// Why the formation cannot be flown, while that lasts (reported once).
    formation_problem: Option<String>,
    /// The mode last commanded (CURRENT_MODE's intended mode).
    intended_mode: Mode,
    /// The (mode, intended mode) CURRENT_MODE last announced.
    announced_mode: Option<(Mode, Mode)>,
    /// A PX4 reposition sent outside Hold without the mode-change flag:
    /// flown the next time Hold is entered.
    pending_goto: Option<goto::Goto>,
    /// A PX4 NAV_TAKEOFF received disarmed: the height to climb to once
    /// armed in AUTO.TAKEOFF.
    pending_takeoff: Option<f64>,
    /// The span the vehicle's log lines carry (its system id, and its
    /// network once the swarm names it). Entered only where a line is
    /// written: entering a span costs a filter lookup, and a swarm steps
    /// every vehicle every period.
    pub log_span: tracing::Span,
}

/// The files a vehicle serves over MAVLink FTP: ArduPilot's `@PARAM`
/// directory (PX4 serves its parameters by the parameter protocol only).
struct VehicleFiles<'a> {
    params: &'a Params,
    flavour: Flavour,
}

impl ftp::Files for VehicleFiles<'_> {
    fn read(&self, path: &str) -> Option<Vec<u8>> {
        if self.flavour != Flavour::ArduPilot {
            return None;
        }
        match path {
            "@PARAM/param.pck" => Some(self.params.packed(false)),
            "@PARAM/param.pck?withdefaults=1" => Some(self.params.packed(true)),
            _ => None,
        }
    }
    fn list(&self, path: &str) -> Option<Vec<ftp::Entry>> {
        match (self.flavour, path) {
            (Flavour::ArduPilot, "") => Some(vec![ftp::Entry::Dir("@PARAM".into())]),
            (Flavour::ArduPilot, "@PARAM") => Some(vec![ftp::Entry::File(
                "param.pck".into(),
                self.params.packed(false).len(),
            )]),
            (Flavour::Px4, "") => Some(vec![]),
            _ => None,
        }
    }
}

/// How far the stored mission has been flown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    NotStarted,
    /// Started; `takeoff` is the take-off item still climbing, if any
    /// (waypoints count as reached only after it, as the autopilots
    /// verify one navigation command at a time).
    Running {
        takeoff: Option<u16>,
    },
    Complete,
}

/// What of a vehicle survives a restart of `swarmgate sitl --state DIR`:
/// what a GCS set over MAVLink (parameters, the mission and its current item).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VehicleSaved {
    pub sysid: u8,
    pub params: Vec<(String, f64)>,
    /// Each item as its MAVLink 2 frame in hex.
    pub mission: Vec<String>,
    pub current: u16,
    /// The fence and the rally points, the same way.
    #[serde(default)]
    pub fence: Vec<String>,
    #[serde(default)]
    pub rally: Vec<String>,
}

impl Vehicle {
    pub fn new(sysid: u8, index: usize, cfg: VehicleConfig) -> Vehicle {
        let encoding = match cfg.flavour {
            Flavour::ArduPilot => Encoding::CCast,
            Flavour::Px4 => Encoding::Bytewise,
        };
        let params = Params::new(
            params::defaults(sysid, &cfg.seat, cfg.takeoff_alt, cfg.mission_speed),
            encoding,
        );
        let mut streams = Streams::default();
        // Each vehicle's streams run at their own phase (a deterministic
        // spread by system id), so a swarm does not send every heartbeat
        // in the same instant: bursts of hundreds of datagrams overflow a
        // GCS's receive buffer.
        let phase = (sysid as u64 * 7919) % 1000;
        for (&id, &hz) in &cfg.rates {
            if hz > 0.0 {
                let interval_us = (1e6 / hz) as u64;
                streams.insert(
                    id,
                    Stream {
                        interval_us,
                        next_us: interval_us * phase / 1000,
                    },
                );
            }
        }
        let geo = Geo::new(cfg.home);
        let spawn = cfg.spawn;
        Vehicle {
            sysid,
            index,
            geo,
            state: VehicleState::at_rest(spawn),
            alt: 0.0,
            climb: 0.0,
            alt_target: 0.0,
            armed: false,
            mode: cfg.flavour.initial_mode(),
            target: Target::Hold(spawn),
            accel: Vec2::zeros(),
            yaw: 0.0,
            yaw_mode: yaw::YawMode::Course,
            setpoint: None,
            params,
            missions: Missions::default(),
            speed_override: None,
            reached_next: 0,
            progress: Progress::NotStarted,
            braking: false,
            streams,
            out: Vec::new(),
            stats: VehicleStats::default(),
            // Counted from start: the phased heartbeat stream goes first.
            last_hb_us: Some(0),
            lpn_sent: VecDeque::new(),
            setpoint_latency_us: Vec::new(),
            dirty: false,
            gcs_failsafe: false,
            fence_breach: None,
            ftp: FtpServer::default(),
            uploaded_fence: Fence::default(),
            formation_problem: None,
            intended_mode: cfg.flavour.initial_mode(),
            announced_mode: None,
            pending_goto: None,
            pending_takeoff: None,
            log_span: tracing::info_span!("vehicle", sysid),
            cfg,
        }
    }

    /// The state to keep, when parameters or the mission changed since the
    /// last call.
    pub fn take_saved(&mut self) -> Option<VehicleSaved> {
        if !std::mem::take(&mut self.dirty) {
            return None;
        }
        Some(VehicleSaved {
            sysid: self.sysid,
            params: self.params.saved(),
            mission: mission::items_to_hex(self.sysid, COMPID, &self.missions.items),
            current: self.missions.current,
            fence: mission::items_to_hex(self.sysid, COMPID, &self.missions.fence),
            rally: mission::items_to_hex(self.sysid, COMPID, &self.missions.rally),
        })
    }

    /// Restores a state file's parameters and mission (all or nothing).
    pub fn restore(&mut self, s: &VehicleSaved) -> Result<(), String> {
        if s.sysid != self.sysid {
            return Err(format!(
                "state is for system {}, not {}",
                s.sysid, self.sysid
            ));
        }
        let items = mission::items_from_hex(&s.mission)?;
        if !items.is_empty() && s.current as usize >= items.len() {
            return Err(format!(
                "current item {} of {} items",
                s.current,
                items.len()
            ));
        }
        let fence = mission::items_from_hex(&s.fence)?;
        let rally = mission::items_from_hex(&s.rally)?;
        for it in &fence {
            crate::mav::fence::validate_fence_item(it)
                .map_err(|e| format!("fence item {}: {e:?}", it.seq))?;
        }
        crate::mav::fence::validate_fence_plan(&fence).map_err(|e| format!("fence: {e:?}"))?;
        for it in &rally {
            crate::mav::fence::validate_rally_item(it)
                .map_err(|e| format!("rally item {}: {e:?}", it.seq))?;
        }
        self.params.restore(&s.params)?;
        self.missions.items = items;
        self.missions.current = s.current;
        self.missions.plan_id = self.missions.plan_id.wrapping_add(1);
        self.missions.fence = fence;
        self.missions.rally = rally;
        self.compile_fence();
        Ok(())
    }

    pub fn in_air(&self) -> bool {
        !landed(self)
    }

    /// Whether the agent should fly this vehicle now.
    pub fn agent_active(&self) -> bool {
        self.armed && self.alt > 0.3
    }

    /// Next message to send, with the peer it answers (None = everyone).
    pub fn poll_transmit(&mut self) -> Option<(Option<Peer>, MavMessage)> {
        if self.out.is_empty() {
            return None;
        }
        self.stats.messages_out += 1;
        Some(self.out.remove(0))
    }

    /// Earliest link time at which `handle_timeout` has work.
    pub fn poll_timeout(&self) -> Option<Micros> {
        let s = self.streams.next;
        match (s, self.missions.poll_timeout()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Earliest link time at which `handle_timeout` or `keep_alive` (with
    /// gap `keepalive_us`) has work, unless a message or a step comes first.
    pub fn next_due(&self, keepalive_us: Micros) -> Micros {
        let hb = self
            .last_hb_us
            .map_or(0, |t| t.saturating_add(keepalive_us));
        self.poll_timeout().map_or(hb, |t| t.min(hb))
    }

    fn send(&mut self, to: Option<Peer>, m: MavMessage) {
        self.out.push((to, m));
    }

    /// A STATUSTEXT from outside the machine (the swarm's guard).
    pub fn notice(&mut self, sev: MavSeverity, text: &str) {
        self.statustext(sev, text);
    }

    fn statustext(&mut self, sev: MavSeverity, text: &str) {
        // Also the vehicle's log line (inside its span: the sysid is there).
        self.log_span
            .in_scope(|| tracing::info!(severity = ?sev, "{text}"));
        let mut t = text.to_string();
        t.truncate(50);
        self.send(
            None,
            MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity: sev,
                text: t.as_str().into(),
                id: 0,
                chunk_seq: 0,
            }),
        );
    }

    /// How a mission's slot moves along its path: the most it
    /// accelerates (m/s^2) and how close it passes each corner (m).
    pub fn path_motion(&self) -> (f64, f64) {
        path_motion(&self.params)
    }

    /// The horizontal speed missions, go-tos and position setpoints fly:
    /// DO_CHANGE_SPEED's, else the cruise speed, never above MPC_XY_VEL_MAX.
    pub fn speed(&self) -> f64 {
        self.speed_override
            .unwrap_or_else(|| self.params.value(P::MPC_XY_CRUISE))
            .min(self.params.value(P::MPC_XY_VEL_MAX))
    }

    // ---------------------------------------------------------------- time

    /// Streams due at `link_us`, and mission retries.
    pub fn handle_timeout(&mut self, ctx: &Ctx<'_>) {
        let now = ctx.link_us;
        // CURRENT_MODE on every change, as PX4 sends it.
        if self.announced_mode != Some((self.mode, self.intended_mode)) {
            self.announced_mode = Some((self.mode, self.intended_mode));
            let m = self.current_mode();
            self.send(None, m);
        }
        self.missions.handle_timeout(now);
        self.drain_missions(ctx);
        for id in self.streams.take_due(now) {
            let t = if id == 2 { ctx.clock_us } else { ctx.sim_us };
            if let Some(m) = self.message(id, t) {
                if id == 0 {
                    self.last_hb_us = Some(now);
                }
                if let MavMessage::LOCAL_POSITION_NED(p) = &m {
                    if self.lpn_sent.len() >= 16 {
                        self.lpn_sent.pop_front();
                    }
                    self.lpn_sent.push_back((p.time_boot_ms, now));
                }
                self.send(None, m);
            }
        }
    }

    /// A heartbeat now if none went out within `max_gap_us` of link time
    /// (ground stations drop vehicles after a few silent seconds, whatever
    /// the configured rate).
    pub fn keep_alive(&mut self, ctx: &Ctx<'_>, max_gap_us: u64) {
        let due = self
            .last_hb_us
            .is_none_or(|t| ctx.link_us >= t + max_gap_us);
        if due {
            self.last_hb_us = Some(ctx.link_us);
            let hb = self.heartbeat();
            self.send(None, hb);
        }
    }

    // --------------------------------------------------- external control

    // ------------------------------------------------------------- modes

    // ----------------------------------------------------------- messages

    /// Feeds one message addressed to this vehicle (or broadcast).
    pub fn handle_message(&mut self, ctx: &Ctx<'_>, from: Peer, msg: &MavMessage) {
        self.stats.messages_in += 1;
        if self.guided_item(ctx, from, msg) {
            return;
        }
        if self.missions.handle(ctx.link_us, from, msg) {
            self.drain_missions(ctx);
            return;
        }
        if let Some(replies) = self.params.handle(from, msg) {
            self.dirty |= matches!(msg, MavMessage::PARAM_SET(_));
            self.out.extend(replies);
            return;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                let cmd = Command {
                    command: c.command,
                    p: [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ],
                    int_xy: None,
                };
                self.handle_command(ctx, from, cmd);
            }
            MavMessage::COMMAND_INT(c) => {
                let cmd = Command {
                    command: c.command,
                    p: [
                        c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                    ],
                    int_xy: Some((c.frame, c.x, c.y)),
                };
                self.handle_command(ctx, from, cmd);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => self.on_setpoint_local(ctx, m),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => self.on_setpoint_global(ctx, m),
            MavMessage::REQUEST_DATA_STREAM(r) => self.on_request_data_stream(ctx, r),
            // TIMESYNC as PX4 and ArduPilot answer it: our clock (simulation
            // time, ns) in tc1, the request's ts1 echoed.
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => self.send(
                Some(from),
                MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (ctx.clock_us * 1000) as i64,
                    ts1: t.ts1,
                    target_system: from.sysid,
                    target_component: from.compid,
                }),
            ),
            MavMessage::SET_MODE(m) => {
                if let Some(mode) = self.cfg.flavour.decode_mode(m.custom_mode, None) {
                    self.intended_mode = mode;
                    self.set_mode(ctx, mode);
                }
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                let files = VehicleFiles {
                    params: &self.params,
                    flavour: self.cfg.flavour,
                };
                for payload in self.ftp.handle(ctx.sim_us, &f.payload, &files) {
                    let m = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                        target_network: 0,
                        target_system: from.sysid,
                        target_component: from.compid,
                        payload,
                    });
                    self.send(Some(from), m);
                }
            }
            _ => {}
        }
    }

    /// A frame addressed to this vehicle whose payload the dialect could
    /// not decode (an enum value it does not know). Commands are answered
    /// UNSUPPORTED and mission items refuse their upload, as the protocols
    /// require; anything else is only counted.
    pub fn handle_undecodable(
        &mut self,
        _ctx: &Ctx<'_>,
        from: Peer,
        msgid: u32,
        payload: &[u8],
        enum_type: &str,
    ) {
        self.stats.messages_in += 1;
        match msgid {
            75 | 76 => {
                // Echo the raw command id: the ack's field is an enum too,
                // so send it as a raw frame built by the swarm instead.
                let id = crate::mav::codec::raw_u16(payload, 28);
                self.stats.commands += 1;
                self.stats.commands_refused += 1;
                self.out.push((Some(from), raw_unsupported_ack(from, id)));
            }
            39 | 73 => self.missions.handle_undecodable_item(from, enum_type),
            _ => {}
        }
        while let Some((p, m)) = self.missions.poll_transmit() {
            self.out.push((Some(p), m));
        }
    }

    /// The uploaded fence in local metres, for the geofence check.
    fn compile_fence(&mut self) {
        let geo = self.geo;
        self.uploaded_fence =
            Fence::from_items(&self.missions.fence, |la, lo| geo.to_local(la, lo));
    }

    fn drain_missions(&mut self, ctx: &Ctx<'_>) {
        while let Some((p, m)) = self.missions.poll_transmit() {
            self.out.push((Some(p), m));
        }
        while let Some(e) = self.missions.poll_event() {
            self.dirty = true;
            match e {
                mission::Event::Stored(n) => {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("Mission: {n} items stored"),
                    );
                    self.progress = Progress::NotStarted;
                    if self.mode == Mode::Auto {
                        // A new plan in AUTO restarts it from the top.
                        self.start_mission(ctx, 0);
                    }
                }
                mission::Event::Cleared => {
                    self.progress = Progress::NotStarted;
                    if self.mode == Mode::Auto {
                        self.target = self.hold_here();
                    }
                }
                mission::Event::CurrentChanged(seq) => {
                    if self.mode == Mode::Auto {
                        self.start_mission(ctx, seq);
                    }
                    let m = self.mission_current();
                    self.send(None, m);
                }
                mission::Event::GeoChanged(t) => {
                    self.compile_fence();
                    let (what, n) = if t == MavMissionType::MAV_MISSION_TYPE_FENCE {
                        ("Fence", self.missions.fence.len())
                    } else {
                        ("Rally", self.missions.rally.len())
                    };
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("{what}: {n} items stored"),
                    );
                }
            }
        }
    }

    // ----------------------------------------------------------- commands

    // ---------------------------------------------------------- telemetry
}
