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

pub mod flavour;
pub mod geo;
pub mod mission;
pub mod params;

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use ::mavlink::dialects::common::*;

use crate::formation::{Formation, FormationSet};
use crate::sim::{self, Vec2, VehicleState};

pub use flavour::{Flavour, Mode};
use geo::Geo;
use mission::{Micros, Missions, Peer};
use params::{Encoding, Params};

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
    (30, "ATTITUDE"),
    (32, "LOCAL_POSITION_NED"),
    (33, "GLOBAL_POSITION_INT"),
    (42, "MISSION_CURRENT"),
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
    pub dt: f64,
    pub a_max: f64,
    /// No in-process agent: the vehicle flies external acceleration
    /// setpoints (PX4 OFFBOARD, ArduPilot GUIDED) and its own position
    /// controller otherwise (gateway mode, issue #5).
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

/// An external acceleration setpoint (SET_POSITION_TARGET_LOCAL_NED).
#[derive(Debug, Clone, Copy)]
pub struct Setpoint {
    pub accel: Vec2,
    /// Simulation time it arrived: the failsafe runs on the vehicle's own
    /// clock, as an autopilot's does, so it means the same at any speed-up.
    pub at_us: u64,
}

/// What the vehicle's slot follows.
#[derive(Debug, Clone)]
pub enum Target {
    /// Stay at a point (on the ground, GUIDED/LOITER hold, LAND).
    Hold(Vec2),
    /// A library formation slot: `origin + f.position(slot, t - epoch)`.
    Formation {
        f: Arc<Formation>,
        slot: usize,
        origin: Vec2,
        epoch_us: u64,
    },
    /// Along a polyline at a constant speed from `epoch` (missions, RTL).
    Path {
        points: Vec<Vec2>,
        /// Cumulative length at each point.
        cum: Vec<f64>,
        /// Mission item index of each point (for MISSION_ITEM_REACHED).
        items: Vec<u16>,
        speed: f64,
        epoch_us: u64,
        /// A formation-centre mission: the slot is the path point plus this
        /// slot's offset from the shape's centre at the same formation time.
        shape: Option<(Arc<Formation>, usize)>,
    },
}

impl Target {
    pub fn path(
        points: Vec<Vec2>,
        items: Vec<u16>,
        speed: f64,
        epoch_us: u64,
        shape: Option<(Arc<Formation>, usize)>,
    ) -> Target {
        let mut cum = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for (k, p) in points.iter().enumerate() {
            if k > 0 {
                s += (p - points[k - 1]).norm();
            }
            cum.push(s);
        }
        Target::Path {
            points,
            cum,
            items,
            speed,
            epoch_us,
            shape,
        }
    }

    /// The same target on a clock `d_us` ahead (the gateway moves a
    /// target from the vehicle's boot clock to Unix time).
    pub fn shift(&mut self, d_us: i64) {
        match self {
            Target::Hold(_) => {}
            Target::Formation { epoch_us, .. } | Target::Path { epoch_us, .. } => {
                *epoch_us = epoch_us.saturating_add_signed(d_us);
            }
        }
    }

    /// Slot position at simulation time `t_us`.
    pub fn at(&self, t_us: u64) -> Vec2 {
        match self {
            Target::Hold(p) => *p,
            Target::Formation {
                f,
                slot,
                origin,
                epoch_us,
            } => {
                let t = t_us.saturating_sub(*epoch_us) as f64 * 1e-6;
                origin + f.position(*slot, t)
            }
            Target::Path {
                points,
                cum,
                speed,
                epoch_us,
                shape,
                ..
            } => {
                let t = t_us.saturating_sub(*epoch_us) as f64 * 1e-6;
                let s = t * speed;
                let k = cum.partition_point(|&c| c <= s);
                let on_path = if k == 0 {
                    points[0]
                } else if k >= points.len() {
                    points[points.len() - 1]
                } else {
                    let seg = cum[k] - cum[k - 1];
                    let a = if seg > 0.0 {
                        (s - cum[k - 1]) / seg
                    } else {
                        1.0
                    };
                    points[k - 1] * (1.0 - a) + points[k] * a
                };
                match shape {
                    Some((f, slot)) => on_path + f.position(*slot, t) - f.centre(t),
                    None => on_path,
                }
            }
        }
    }

    /// Where this target's formation frame is at `t_us`: the translation
    /// that puts the slot back where the agent was trained (formations
    /// around the origin). Physics and reward are translation invariant,
    /// so the agent sees positions relative to this point.
    pub fn frame_origin(&self, t_us: u64) -> Vec2 {
        match self {
            Target::Hold(p) => *p,
            Target::Formation { origin, .. } => *origin,
            Target::Path { shape, .. } => {
                let p = self.at(t_us);
                match shape {
                    // The centre's point on the path (the slot minus its offset).
                    Some((f, slot)) => {
                        let t = match self {
                            Target::Path { epoch_us, .. } => {
                                t_us.saturating_sub(*epoch_us) as f64 * 1e-6
                            }
                            _ => 0.0,
                        };
                        p - (f.position(*slot, t) - f.centre(t))
                    }
                    None => p,
                }
            }
        }
    }

    /// Path progress: index of the last point passed and whether the end is reached.
    fn progress(&self, t_us: u64) -> Option<(usize, bool)> {
        match self {
            Target::Path {
                cum,
                speed,
                epoch_us,
                ..
            } => {
                let s = t_us.saturating_sub(*epoch_us) as f64 * 1e-6 * speed;
                let k = cum.partition_point(|&c| c <= s);
                Some((k.saturating_sub(1), k >= cum.len()))
            }
            _ => None,
        }
    }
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
    /// Formations being flown, by name, with their epoch: a vehicle that
    /// enters the formation mode joins in phase.
    pub running: &'a BTreeMap<String, u64>,
}

/// One stream's schedule.
#[derive(Debug, Clone, Copy)]
struct Stream {
    interval_us: u64,
    next_us: u64,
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
    /// The newest external setpoint.
    pub setpoint: Option<Setpoint>,
    pub params: Params,
    pub missions: Missions,
    /// Mission speed set by DO_CHANGE_SPEED (command), m/s.
    speed_override: Option<f64>,
    /// Next MISSION_ITEM_REACHED to report on the current path.
    reached_next: usize,
    streams: BTreeMap<u32, Stream>,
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
}

/// A stored mission as the path a slot follows.
pub struct PathPlan {
    pub points: Vec<Vec2>,
    /// Mission item index of each point.
    pub items: Vec<u16>,
    /// The first DO_CHANGE_SPEED before the first waypoint, else the default.
    pub speed: f64,
    /// Altitude of the take-off or first waypoint, m above home.
    pub alt: Option<f64>,
    /// Items before the first waypoint (take-off, speed): reached at the start.
    pub reached_now: Vec<u16>,
}

/// The path of a mission from item `from`; None when it has no waypoint.
/// Shared by the vehicles (AUTO) and the gateway's agent component.
pub fn plan_path(
    mission: &[MISSION_ITEM_INT_DATA],
    from: u16,
    skip_home: bool,
    default_speed: f64,
    to_local: impl Fn(&MISSION_ITEM_INT_DATA) -> Vec2,
    to_alt: impl Fn(&MISSION_ITEM_INT_DATA) -> f64,
) -> Option<PathPlan> {
    let mut points = vec![];
    let mut items = vec![];
    let mut reached_now = vec![];
    let mut speed = default_speed;
    let mut alt = None;
    for (k, it) in mission.iter().enumerate() {
        if (k as u16) < from || (skip_home && k == 0) {
            continue;
        }
        match it.command {
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                if it.param2 > 0.0 && points.is_empty() {
                    speed = it.param2 as f64;
                }
                if points.is_empty() {
                    reached_now.push(k as u16);
                }
            }
            MavCmd::MAV_CMD_NAV_WAYPOINT
            | MavCmd::MAV_CMD_NAV_LOITER_UNLIM
            | MavCmd::MAV_CMD_NAV_LOITER_TIME
            // Loiters and splines are flown as waypoints: the slot passes
            // through their position (no circling, no curve fitting).
            | MavCmd::MAV_CMD_NAV_LOITER_TURNS
            | MavCmd::MAV_CMD_NAV_LOITER_TO_ALT
            | MavCmd::MAV_CMD_NAV_SPLINE_WAYPOINT
            | MavCmd::MAV_CMD_NAV_LAND => {
                points.push(to_local(it));
                items.push(k as u16);
                if alt.is_none() && it.command != MavCmd::MAV_CMD_NAV_LAND {
                    alt = Some(to_alt(it));
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                alt = Some(to_alt(it));
                if points.is_empty() {
                    reached_now.push(k as u16);
                }
            }
            _ => {}
        }
    }
    if points.is_empty() {
        return None;
    }
    Some(PathPlan {
        points,
        items,
        speed,
        alt,
        reached_now,
    })
}

fn landed(v: &Vehicle) -> bool {
    v.alt <= 0.05 && v.alt_target <= 0.05
}

/// Acknowledgement helper.
fn ack(from: Peer, cmd: MavCmd, result: MavResult) -> MavMessage {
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
    /// COMMAND_INT carries lat/lon as integers.
    pub int_xy: Option<(i32, i32)>,
}

impl Vehicle {
    pub fn new(sysid: u8, index: usize, cfg: VehicleConfig) -> Vehicle {
        let encoding = match cfg.flavour {
            Flavour::ArduPilot => Encoding::CCast,
            Flavour::Px4 => Encoding::Bytewise,
        };
        let params = Params::new(
            params::defaults(sysid, index, cfg.takeoff_alt, cfg.mission_speed),
            encoding,
        );
        let mut streams = BTreeMap::new();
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
            setpoint: None,
            params,
            missions: Missions::default(),
            speed_override: None,
            reached_next: 0,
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
        self.params.restore(&s.params)?;
        self.missions.items = items;
        self.missions.current = s.current;
        self.missions.plan_id = self.missions.plan_id.wrapping_add(1);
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
        let s = self.streams.values().map(|s| s.next_us).min();
        match (s, self.missions.poll_timeout()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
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
        tracing::info!(severity = ?sev, "{text}");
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

    pub fn speed(&self) -> f64 {
        self.speed_override
            .unwrap_or_else(|| self.params.value("MPC_XY_CRUISE"))
    }

    // ---------------------------------------------------------------- time

    /// Streams due at `link_us`, and mission retries.
    pub fn handle_timeout(&mut self, ctx: &Ctx<'_>) {
        let now = ctx.link_us;
        self.missions.handle_timeout(now);
        self.drain_missions(ctx);
        let due: Vec<u32> = self
            .streams
            .iter()
            .filter(|(_, s)| s.next_us <= now)
            .map(|(&id, _)| id)
            .collect();
        for id in due {
            if let Some(s) = self.streams.get_mut(&id) {
                // Catch up without bursts after a stall.
                s.next_us = (s.next_us + s.interval_us).max(now + 1);
                if s.next_us + s.interval_us < now {
                    s.next_us = now + s.interval_us;
                }
            }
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

    /// Advances flight by one control period with the agent's acceleration
    /// (ignored when the agent is not flying this vehicle).
    pub fn step(&mut self, ctx: &Ctx<'_>, accel: Vec2) {
        let dt = self.cfg.dt;
        if self.agent_active() {
            let u = sim::clamp_accel(accel, self.cfg.a_max);
            self.accel = u;
            sim::integrate(&mut self.state, u, dt);
        } else {
            self.accel = Vec2::zeros();
            self.state.vel = Vec2::zeros();
        }
        // Vertical: first-order climb at the configured rates.
        let up = self.params.value("WPNAV_SPEED_UP") / 100.0;
        let dn = self.params.value("WPNAV_SPEED_DN") / 100.0;
        let err = self.alt_target - self.alt;
        self.climb = (err / dt).clamp(-dn, up);
        self.alt = (self.alt + self.climb * dt).max(0.0);
        self.flight_logic(ctx);
        self.failsafes(ctx);
    }

    /// The failsafe action a parameter value names (0 = report only).
    fn failsafe_mode(&self, action: f64) -> Option<Mode> {
        match action as i64 {
            1 => Some(Mode::Rtl),
            2 => Some(Mode::Land),
            3 => Some(Mode::Loiter),
            _ => None,
        }
    }

    /// GCS heartbeat loss and the geofence, on the vehicle's own clock.
    fn failsafes(&mut self, ctx: &Ctx<'_>) {
        let flying = self.armed && self.in_air();
        // GCS link: only once a GCS has been heard (a vehicle nobody
        // watches is not in failsafe), only while flying.
        let timeout_us = (self.params.value("FS_GCS_TIMEOUT") * 1e6) as u64;
        let lost = ctx
            .gcs_heartbeat_us
            .is_some_and(|t| ctx.sim_us > t + timeout_us);
        if !lost {
            self.gcs_failsafe = false;
        } else if flying && !self.gcs_failsafe && self.params.value("FS_GCS_ENABLE") >= 1.0 {
            self.gcs_failsafe = true;
            let m = self.failsafe_mode(self.params.value("FS_GCS_ENABLE"));
            let name = m.map(|m| self.cfg.flavour.mode_name(m)).unwrap_or("report");
            self.statustext(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!(
                    "GCS failsafe: no heartbeat for {:.0} s, {name}",
                    timeout_us as f64 * 1e-6
                ),
            );
            if let Some(m) = m {
                self.set_mode(ctx, m);
            }
        }
        // Geofence: a circle around home and a ceiling.
        if self.params.value("FENCE_ENABLE") < 1.0 || !flying {
            self.fence_breach = None;
            return;
        }
        let breach = if self.state.pos.norm() > self.params.value("FENCE_RADIUS") {
            Some("circle")
        } else if self.alt > self.params.value("FENCE_ALT_MAX") {
            Some("altitude")
        } else {
            None
        };
        match (breach, self.fence_breach) {
            (Some(b), None) => {
                self.fence_breach = Some(b);
                let m = self.failsafe_mode(self.params.value("FENCE_ACTION"));
                let name = m.map(|m| self.cfg.flavour.mode_name(m)).unwrap_or("report");
                self.statustext(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("Fence breach: {b}, {name}"),
                );
                if let Some(m) = m {
                    self.set_mode(ctx, m);
                }
            }
            (None, Some(_)) => {
                self.fence_breach = None;
                self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Fence: back inside");
            }
            _ => {}
        }
    }

    fn flight_logic(&mut self, ctx: &Ctx<'_>) {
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
            // A waypoint counts as reached once the slot has passed it and
            // the vehicle is with its slot (within the acceptance radius).
            let with_slot = (self.target.at(ctx.sim_us) - self.state.pos).norm() <= ACCEPT_RADIUS;
            while with_slot && self.reached_next <= k && self.reached_next < n_items {
                let Some(seq) = item(&self.target, self.reached_next) else {
                    break;
                };
                self.reached_next += 1;
                if self.mode == Mode::Auto {
                    self.send(
                        None,
                        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
                    );
                    let next = (seq + 1).min(self.missions.items.len().saturating_sub(1) as u16);
                    self.missions.current = next;
                }
            }
            // The end counts once the vehicle itself is there, not just
            // its slot: landing then starts where the path ended.
            let end = self.target.at(ctx.sim_us);
            let arrived = (end - self.state.pos).norm() <= ACCEPT_RADIUS;
            if done && arrived && self.reached_next >= n_items {
                match self.mode {
                    Mode::Rtl => {
                        self.set_mode(ctx, Mode::Land);
                        self.target = Target::Hold(end);
                    }
                    Mode::Auto => {
                        let last = self.missions.items.last().map(|i| i.command);
                        if last == Some(MavCmd::MAV_CMD_NAV_LAND) {
                            self.set_mode(ctx, Mode::Land);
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

    // --------------------------------------------------- external control

    /// Seconds without a setpoint before the failsafe (PX4 COM_OF_LOSS_T,
    /// ArduPilot GUID_TIMEOUT).
    fn setpoint_timeout_us(&self) -> Micros {
        let s = match self.cfg.flavour {
            Flavour::Px4 => self.params.value("COM_OF_LOSS_T"),
            Flavour::ArduPilot => self.params.value("GUID_TIMEOUT"),
        };
        (s.max(0.05) * 1e6) as Micros
    }

    fn setpoint_fresh(&self, sim_us: u64) -> bool {
        self.setpoint
            .is_some_and(|s| sim_us.saturating_sub(s.at_us) <= self.setpoint_timeout_us())
    }

    /// The mode in which setpoints are flown.
    fn setpoint_mode(&self) -> bool {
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
            Flavour::ArduPilot => self.target = self.hold_here(),
        }
        None
    }

    fn on_setpoint(&mut self, ctx: &Ctx<'_>, m: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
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

    // ------------------------------------------------------------- modes

    fn hold_here(&self) -> Target {
        Target::Hold(self.state.pos)
    }

    /// Switches mode; returns the MAV_RESULT.
    pub fn set_mode(&mut self, ctx: &Ctx<'_>, m: Mode) -> MavResult {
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
                let epoch_us = ctx.running.get(&f.name).copied().unwrap_or(ctx.sim_us);
                let origin = Vec2::new(
                    self.params.value("FORM_ORIG_N"),
                    self.params.value("FORM_ORIG_E"),
                );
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
                if !self.start_mission(ctx, self.missions.current) {
                    return MavResult::MAV_RESULT_DENIED;
                }
            }
            Mode::Rtl => {
                let home = self.cfg.spawn;
                self.target = Target::path(
                    vec![self.state.pos, home],
                    vec![],
                    self.speed(),
                    ctx.sim_us,
                    None,
                );
                self.reached_next = 0;
                if self.in_air() {
                    let rtl = self.params.value("RTL_ALT") / 100.0;
                    if rtl > 0.0 {
                        self.alt_target = self.alt_target.max(rtl);
                    }
                }
            }
            Mode::Land => {
                self.target = self.hold_here();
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
                self.target = self.hold_here();
            }
            Mode::Guided | Mode::Loiter | Mode::Stabilize | Mode::Takeoff => {
                self.target = self.hold_here();
            }
        }
        if self.mode != m {
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mode {}", self.cfg.flavour.mode_name(m)),
            );
        }
        self.mode = m;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The formation and slot this vehicle would fly now.
    fn formation(&mut self, ctx: &Ctx<'_>) -> Option<(Arc<Formation>, usize)> {
        let id = self.params.value("FORM_ID");
        let f = if id < 0.0 {
            ctx.library.get(&self.cfg.formation).cloned()
        } else {
            ctx.library.formations.get(id as usize).cloned()
        };
        let Some(f) = f else {
            self.statustext(
                MavSeverity::MAV_SEVERITY_ERROR,
                &format!("Formation: no FORM_ID {id}"),
            );
            return None;
        };
        let slot = self.params.value("FORM_SLOT") as usize;
        if slot >= f.vehicles {
            self.statustext(
                MavSeverity::MAV_SEVERITY_ERROR,
                &format!("Formation: {} has {} slots", f.name, f.vehicles),
            );
            return None;
        }
        Some((f, slot))
    }

    /// Starts the stored mission at item `from`: the slot moves along the
    /// waypoints at the mission speed. With FORM_CENTRE = 1 the waypoints
    /// are the formation centre's path and the slot keeps its place in the
    /// FORM_ID shape around it.
    fn start_mission(&mut self, ctx: &Ctx<'_>, from: u16) -> bool {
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
        let shape = if self.params.value("FORM_CENTRE") >= 1.0 {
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
        for seq in reached_now {
            self.send(
                None,
                MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
            );
        }
        self.reached_next = 0;
        // The slot starts at the first waypoint and moves along the path at
        // the mission speed (DESIGN.md section 6); the agent closes the gap.
        // Vehicles first gather at their start slots for FORM_ASSEMBLE
        // seconds, then every slot sets off at the same instant.
        let wait_us = (self.params.value("FORM_ASSEMBLE").max(0.0) * 1e6) as u64;
        self.target = Target::path(points, items, speed, ctx.sim_us + wait_us, shape);
        self.missions.current = from;
        true
    }

    fn takeoff_alt(&self) -> f64 {
        self.params.value("MIS_TAKEOFF_ALT")
    }

    fn item_local(&self, it: &MISSION_ITEM_INT_DATA) -> Vec2 {
        if mission::is_global(it.frame) {
            if it.x == 0 && it.y == 0 {
                return self.state.pos; // "here"
            }
            self.geo.to_local(it.x as f64 * 1e-7, it.y as f64 * 1e-7)
        } else {
            Vec2::new(it.x as f64 * 1e-4, it.y as f64 * 1e-4)
        }
    }

    fn item_alt(&self, it: &MISSION_ITEM_INT_DATA) -> f64 {
        match it.frame {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => {
                it.z as f64 - self.cfg.home[2]
            }
            MavFrame::MAV_FRAME_LOCAL_NED => -(it.z as f64),
            _ => it.z as f64,
        }
    }

    // ----------------------------------------------------------- messages

    /// Feeds one message addressed to this vehicle (or broadcast).
    pub fn handle_message(&mut self, ctx: &Ctx<'_>, from: Peer, msg: &MavMessage) {
        self.stats.messages_in += 1;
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
                    int_xy: Some((c.x, c.y)),
                };
                self.handle_command(ctx, from, cmd);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => self.on_setpoint(ctx, m),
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
                    self.set_mode(ctx, mode);
                }
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                let nak = ftp_nak(from, f);
                self.send(Some(from), nak);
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
                    if self.mode == Mode::Auto {
                        // A new plan in AUTO restarts it from the top.
                        self.start_mission(ctx, 0);
                    }
                }
                mission::Event::Cleared => {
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
            }
        }
    }

    // ----------------------------------------------------------- commands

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
        match c.command {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                if !p[0].is_finite() {
                    return MAV_RESULT_DENIED;
                }
                let force = p[1] == 21196.0;
                if p[0] >= 0.5 {
                    if self.armed {
                        return MAV_RESULT_ACCEPTED;
                    }
                    if !self.cfg.flavour.armable(self.mode) && !force {
                        self.statustext(MavSeverity::MAV_SEVERITY_WARNING, "Arm: mode not armable");
                        return MAV_RESULT_DENIED;
                    }
                    self.armed = true;
                    self.target = self.hold_here();
                    self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Armed");
                } else {
                    if self.in_air() && !force {
                        self.statustext(MavSeverity::MAV_SEVERITY_WARNING, "Disarm: in the air");
                        return MAV_RESULT_DENIED;
                    }
                    self.armed = false;
                    self.alt = 0.0;
                    self.alt_target = 0.0;
                    self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Disarmed");
                }
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_NAV_TAKEOFF => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                if self.cfg.flavour == Flavour::ArduPilot && self.mode != Mode::Guided {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Takeoff: switch to GUIDED",
                    );
                    return MAV_RESULT_DENIED;
                }
                // ArduPilot takes the altitude from param7; PX4 (and MAVSDK
                // with NaN params) from MIS_TAKEOFF_ALT.
                let alt = if p[6].is_finite() && p[6] > 0.0 {
                    p[6] as f64
                } else if p[6].is_nan() || self.cfg.flavour == Flavour::Px4 {
                    self.takeoff_alt()
                } else {
                    return MAV_RESULT_DENIED;
                };
                if alt > 1000.0 {
                    return MAV_RESULT_DENIED;
                }
                self.alt_target = alt;
                self.target = self.hold_here();
                if self.cfg.flavour == Flavour::Px4 {
                    self.mode = Mode::Takeoff;
                }
                self.statustext(
                    MavSeverity::MAV_SEVERITY_INFO,
                    &format!("Takeoff to {alt:.1} m"),
                );
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_NAV_LAND => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                self.set_mode(ctx, Mode::Land)
            }
            MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                self.set_mode(ctx, Mode::Rtl)
            }
            MAV_CMD_DO_SET_MODE => {
                if !(p[1].is_finite() && p[1] >= 0.0) {
                    return MAV_RESULT_DENIED;
                }
                let sub = if p[2].is_finite() {
                    Some(p[2] as u32)
                } else {
                    None
                };
                match self.cfg.flavour.decode_mode(p[1] as u32, sub) {
                    Some(m) => self.set_mode(ctx, m),
                    None => {
                        self.statustext(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("Unknown mode {}", p[1]),
                        );
                        MAV_RESULT_DENIED
                    }
                }
            }
            MAV_CMD_MISSION_START => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                let first = if p[0].is_finite() && p[0] >= 0.0 {
                    p[0] as u16
                } else {
                    0
                };
                if first as usize >= self.missions.items.len().max(1) {
                    return MAV_RESULT_DENIED;
                }
                if !self.start_mission(ctx, first) {
                    return MAV_RESULT_DENIED;
                }
                if self.mode != Mode::Auto {
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("Mode {}", self.cfg.flavour.mode_name(Mode::Auto)),
                    );
                }
                self.mode = Mode::Auto;
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                if !(p[0].is_finite() && p[0] >= 0.0) {
                    return MAV_RESULT_DENIED;
                }
                if self.missions.set_current(p[0] as u16) {
                    self.drain_missions(ctx);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                let s = p[1];
                if !(s.is_finite() && s > 0.0 && s <= 20.0) {
                    return MAV_RESULT_DENIED;
                }
                self.speed_override = Some(s as f64);
                if let Target::Path { .. } = self.target {
                    if self.mode == Mode::Auto {
                        self.start_mission(ctx, self.missions.current);
                    }
                }
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                if !(p[0].is_finite() && p[1].is_finite()) {
                    return MAV_RESULT_DENIED;
                }
                let id = p[0] as u32;
                if self.message(id, ctx.sim_us).is_none() {
                    return MAV_RESULT_DENIED;
                }
                let us = p[1];
                if us < 0.0 {
                    self.streams.remove(&id);
                } else {
                    let interval_us = if us == 0.0 {
                        match self.cfg.rates.get(&id) {
                            Some(&hz) if hz > 0.0 => (1e6 / hz) as u64,
                            _ => {
                                self.streams.remove(&id);
                                return MAV_RESULT_ACCEPTED;
                            }
                        }
                    } else {
                        // At most 50 Hz per stream: the link is shared by the swarm.
                        (us as u64).max(20_000)
                    };
                    self.streams.insert(
                        id,
                        Stream {
                            interval_us,
                            next_us: ctx.link_us,
                        },
                    );
                }
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                if !p[0].is_finite() {
                    return MAV_RESULT_DENIED;
                }
                let id = p[0] as u32;
                let interval_us = match self.streams.get(&id) {
                    Some(s) => s.interval_us as i32,
                    None if self.message(id, ctx.sim_us).is_some() => -1,
                    None => 0,
                };
                self.send(
                    Some(from),
                    MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us,
                        message_id: id as u16,
                    }),
                );
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_MESSAGE => {
                if !p[0].is_finite() || p[0] < 0.0 {
                    return MAV_RESULT_DENIED;
                }
                match self.message(p[0] as u32, ctx.sim_us) {
                    Some(m) => {
                        self.send(Some(from), m);
                        MAV_RESULT_ACCEPTED
                    }
                    None => MAV_RESULT_DENIED,
                }
            }
            MAV_CMD_GET_HOME_POSITION => {
                let m = self.home_position();
                self.send(Some(from), m);
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                let m = self.autopilot_version();
                self.send(Some(from), m);
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    // ---------------------------------------------------------- telemetry

    /// The message `id` as this vehicle would send it now, if it can.
    pub fn message(&self, id: u32, sim_us: u64) -> Option<MavMessage> {
        let ms = (sim_us / 1000) as u32;
        let (lat, lon) = self.geo.to_global(self.state.pos);
        let v = self.state.vel;
        Some(match id {
            0 => self.heartbeat(),
            1 => self.sys_status(),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: if self.cfg.boot_unix_us > 0 {
                    self.cfg.boot_unix_us + sim_us
                } else {
                    0
                },
                time_boot_ms: ms,
            }),
            30 => {
                let yaw = if v.norm() > 0.2 { v.y.atan2(v.x) } else { 0.0 };
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: (self.accel.y / 9.81).atan() as f32,
                    pitch: (-self.accel.x / 9.81).atan() as f32,
                    yaw: yaw as f32,
                    ..Default::default()
                })
            }
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: self.state.pos.x as f32,
                y: self.state.pos.y as f32,
                z: -self.alt as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: -self.climb as f32,
            }),
            33 => {
                let hdg = if v.norm() > 0.2 {
                    ((v.y.atan2(v.x).to_degrees() + 360.0) % 360.0 * 100.0) as u16
                } else {
                    u16::MAX
                };
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: ((self.cfg.home[2] + self.alt) * 1000.0).round() as i32,
                    relative_alt: (self.alt * 1000.0).round() as i32,
                    vx: (v.x * 100.0).round() as i16,
                    vy: (v.y * 100.0).round() as i16,
                    vz: (-self.climb * 100.0).round() as i16,
                    hdg,
                })
            }
            42 => self.mission_current(),
            85 => {
                let slot = self.target.at(sim_us);
                MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: ms,
                    x: slot.x as f32,
                    y: slot.y as f32,
                    z: -self.alt_target as f32,
                    afx: self.accel.x as f32,
                    afy: self.accel.y as f32,
                    // Position and acceleration are meaningful; velocity and yaw are not set.
                    type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..Default::default()
                })
            }
            148 => self.autopilot_version(),
            242 => self.home_position(),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: if !self.in_air() {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.climb > 0.1 && self.alt < self.alt_target - 0.5 {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.mode == Mode::Land {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                },
            }),
            _ => return None,
        })
    }

    pub fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        if matches!(
            self.mode,
            Mode::Auto | Mode::Rtl | Mode::Land | Mode::Formation
        ) {
            base |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.cfg.flavour.encode_mode(self.mode),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: self.cfg.flavour.autopilot(),
            base_mode: base,
            system_status: if self.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    fn sys_status(&self) -> MavMessage {
        use MavSysStatusSensor as S;
        let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S::MAV_SYS_STATUS_SENSOR_3D_MAG
            | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | S::MAV_SYS_STATUS_SENSOR_GPS
            | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | S::MAV_SYS_STATUS_AHRS
            | S::MAV_SYS_STATUS_PREARM_CHECK
            | S::MAV_SYS_STATUS_GEOFENCE;
        // The geofence is present always, enabled with FENCE_ENABLE, and
        // healthy unless breached (MAVProxy reports a breach when it is
        // not healthy, so it stays healthy while disabled).
        let mut enabled = sensors;
        if self.params.value("FENCE_ENABLE") < 1.0 {
            enabled.remove(S::MAV_SYS_STATUS_GEOFENCE);
        }
        let mut health = sensors;
        if self.fence_breach.is_some() {
            health.remove(S::MAV_SYS_STATUS_GEOFENCE);
        }
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: enabled,
            onboard_control_sensors_health: health,
            load: 100,
            voltage_battery: 12_600,
            current_battery: -1,
            battery_remaining: -1,
            ..Default::default()
        })
    }

    fn mission_current(&self) -> MavMessage {
        let n = self.missions.items.len() as u16;
        let state = if n == 0 {
            MissionState::MISSION_STATE_NO_MISSION
        } else if self.mode == Mode::Auto {
            MissionState::MISSION_STATE_ACTIVE
        } else {
            MissionState::MISSION_STATE_NOT_STARTED
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.missions.current,
            total: n,
            mission_state: state,
            mission_mode: u8::from(self.mode == Mode::Auto),
            mission_id: self.missions.plan_id,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    fn home_position(&self) -> MavMessage {
        let (lat, lon) = self.geo.to_global(self.cfg.spawn);
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: (self.cfg.home[2] * 1000.0).round() as i32,
            x: self.cfg.spawn.x as f32,
            y: self.cfg.spawn.y as f32,
            z: 0.0,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        })
    }

    fn autopilot_version(&self) -> MavMessage {
        use MavProtocolCapability as C;
        let mut caps = C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED;
        caps |= match self.params.encoding {
            Encoding::Bytewise => C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
            Encoding::CCast => C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
        };
        let ver = env!("CARGO_PKG_VERSION")
            .split('.')
            .map(|s| s.parse::<u32>().unwrap_or(0))
            .collect::<Vec<_>>();
        // major.minor.patch, FIRMWARE_VERSION_TYPE_OFFICIAL (255) in the low byte.
        let sw = (ver[0] << 24) | (ver[1] << 16) | (ver[2] << 8) | 255;
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: caps,
            uid: 0x5357_4700_0000_0000 | self.sysid as u64,
            flight_sw_version: sw,
            middleware_sw_version: sw,
            ..Default::default()
        })
    }
}

/// COMMAND_ACK for a command id the dialect does not know, assembled as raw
/// bytes is not possible through the typed API; answer with the nearest
/// typed form (command 0) and let the swarm patch the id on the wire.
fn raw_unsupported_ack(from: Peer, id: u16) -> MavMessage {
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

/// MAVFTP: every request gets a NAK (no file system), so MAVProxy falls
/// back to the parameter protocol at once instead of waiting ~12 s.
fn ftp_nak(from: Peer, f: &FILE_TRANSFER_PROTOCOL_DATA) -> MavMessage {
    let req = &f.payload;
    let mut p = [0u8; 251];
    let seq = u16::from_le_bytes([req[0], req[1]]).wrapping_add(1);
    p[0..2].copy_from_slice(&seq.to_le_bytes());
    p[2] = req[2]; // session
    p[3] = 129; // NAK
    p[4] = 1; // size of data
    p[5] = req[3]; // the request's opcode
    p[12] = 10; // FileNotFound
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: from.sysid,
        target_component: from.compid,
        payload: p,
    })
}
