//! The whole simulated swarm as one sans-IO machine: vehicles, their agent
//! instances, the router and the per-vehicle sequence counters. The service
//! feeds it frames and time and carries its output to sockets; tests drive
//! it directly with injected time and no sockets.
//!
//! Two clocks are injected: `link_us` (wall time in the service; protocol
//! timeouts and telemetry rates, so a GCS link carries the same load at any
//! speed-up) and the simulation clock, advanced only by [`Swarm::step`],
//! one control period at a time for every vehicle at once, so vehicles can
//! never drift apart in time.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use ::mavlink::dialects::common::*;
use ::mavlink::error::ParserError;
use ::mavlink::{MavHeader, Message};

use crate::core::formation::FormationSet;
use crate::core::policy::SlotMotion;
use crate::core::sensors::ObsSpec;
use crate::core::sim::Vec2;
use crate::learn::model::Model;
use crate::learn::AgentBatch;
use crate::mav::codec::{self, RawFrame};
use crate::mav::lookahead::Lookahead;
use crate::mav::mission::Peer;
use crate::mav::params::P;
use crate::mav::router::{LinkId, Local, Router};
use crate::mav::timers::Timers;
use crate::mav::vehicle::{
    Ctx, Mode, SlotMemo, SlotMemos, Vehicle, VehicleConfig, COMPID, RAW_ACK_MARK,
};

/// The in-process pilot's address (system 0 never sends on a link).
pub const LOCAL_PEER: Peer = Peer {
    sysid: 0,
    compid: 0,
};

/// A packet for some links.
#[derive(Debug, Clone)]
pub struct Outgoing {
    pub links: Vec<LinkId>,
    pub bytes: Arc<[u8]>,
}

/// The agent was trained with vehicles starting within 10 m of their slots.
/// Farther out it is outside what it has seen and can run away (measured:
/// a formation-centre mission with the figure-eight shape drove vehicles
/// kilometres off). Beyond `GUARD_ENTER` m the vehicle is flown back by the
/// classical tracking controller's square-root approach (the baseline of
/// `swarmgate eval` near the slot, a bounded closing speed far from it;
/// same action set) until it is within `GUARD_EXIT` m, then the agent
/// resumes.
/// Engagements are counted, logged and announced by STATUSTEXT.
pub const GUARD_ENTER: f64 = 12.0;
pub const GUARD_EXIT: f64 = 3.0;

/// The catch-up guard's (and an external vehicle's own) acceleration
/// towards its slot, quantised to the agent's actions.
fn catch_up(gains: crate::core::policy::ClassicalGains, v: &Vehicle, slot: SlotMotion) -> Vec2 {
    let max_closing = v.params.value(P::MPC_XY_VEL_MAX);
    catch_up_accel(gains, slot, &v.state, v.cfg.a_max, max_closing)
}

/// The catch-up guard's acceleration for a vehicle at `s` with actions of
/// `a_max`, closing at most `max_closing` m/s faster than its slot.
pub(crate) fn catch_up_accel(
    gains: crate::core::policy::ClassicalGains,
    slot: SlotMotion,
    s: &crate::core::sim::VehicleState,
    a_max: f64,
    max_closing: f64,
) -> Vec2 {
    // Braking at what the one-axis actions give in every direction
    // (1/sqrt(2) of an axis's): a full axis's overshoots on diagonals
    // (measured: 405 hand-overs for 250 vehicles closing from hundreds of
    // metres, against 249).
    let brake = a_max * std::f64::consts::FRAC_1_SQRT_2;
    let u = gains.approach(slot, s, brake, max_closing);
    crate::core::sim::Action::nearest(u, a_max).acceleration(a_max)
}

/// Counters for `swarmgate sitl` status lines and tests.
#[derive(Debug, Default, Clone, Copy)]
pub struct SwarmStats {
    pub frames_in: u64,
    pub frames_out: u64,
    /// Frames for us whose payload the dialect rejected (unknown enum).
    pub undecodable: u64,
    /// Frames addressed to a component we do not have.
    pub other_component: u64,
    pub steps: u64,
    /// Times a vehicle was handed to the catch-up guard, and steps it flew so.
    pub guard_engagements: u64,
    pub guard_steps: u64,
}

/// What flies a vehicle for one step.
#[derive(Debug, Clone, Copy)]
enum Control {
    /// An acceleration already known (external setpoint, catch-up guard,
    /// or none while disarmed or on the ground).
    Accel(Vec2),
    /// Its agent, from the next row of the step's batch.
    Agent,
}

pub struct Swarm {
    pub vehicles: Vec<Vehicle>,
    /// The vehicles' agents: one model's weights, each vehicle's state one
    /// row of the step's forward pass (rows never mix, see `AgentBatch`).
    batch: AgentBatch,
    /// Decision-time rollouts for the agents (None: the greedy agents),
    /// and their actions this step, one per agent row.
    lookahead: Option<Lookahead>,
    lookahead_actions: Vec<crate::core::sim::Action>,
    /// What flies each vehicle this step.
    controls: Vec<Control>,
    /// The (formation, origin) pairs `update_running` has keyed this step.
    seen_groups: Vec<(usize, [u64; 2])>,
    /// Vehicles currently flown by the catch-up guard.
    pub guarded: Vec<bool>,
    /// Each vehicle's slot samples, evaluated once each (see `SlotMemo`).
    memos: SlotMemos,
    /// The current step's slot samples for the agent's state: (steps
    /// ahead, position in the formation frame).
    ahead: Vec<(usize, Vec2)>,
    guard_gains: crate::core::policy::ClassicalGains,
    spec: ObsSpec,
    pub library: Arc<FormationSet>,
    /// Groups being flown ([`crate::mav::vehicle::group_key`]) and their
    /// epochs (sim µs).
    running: BTreeMap<String, u64>,
    /// The groups this swarm's own vehicles fly, and those the process's
    /// other MAVLink networks fly (a group may span networks: it keeps one
    /// formation clock).
    own_running: BTreeMap<String, u64>,
    others_running: BTreeMap<String, u64>,
    pub router: Router,
    seq: Vec<u8>,
    /// Simulation time, µs, and the control period.
    pub sim_us: u64,
    pub step_us: u64,
    /// Link time of the last step and between the last two (the pace).
    last_step_link_us: Option<u64>,
    step_link_us: u64,
    out: VecDeque<Outgoing>,
    pub stats: SwarmStats,
    /// Simulation time of the last ground-station HEARTBEAT (the GCS
    /// failsafe's input; None until one was heard, as ArduPilot arms it).
    pub gcs_heartbeat_us: Option<u64>,
    /// Which vehicles `handle_timeout` visits: those with a timer due and
    /// those something reached since their last visit.
    timers: Timers,
    /// The keep-alive gap of the last `handle_timeout` (part of each
    /// vehicle's due time).
    keepalive_us: u64,
}

impl Swarm {
    /// `configs[i]` is vehicle i with system id `sysid_base + i`.
    pub fn new(
        sysid_base: u8,
        configs: Vec<VehicleConfig>,
        model: &Model,
        library: Arc<FormationSet>,
    ) -> Swarm {
        let step_us = (configs.first().map(|c| c.dt).unwrap_or(0.1) * 1e6).round() as u64;
        let vehicles: Vec<Vehicle> = configs
            .into_iter()
            .enumerate()
            .map(|(i, c)| Vehicle::new(sysid_base + i as u8, i, c))
            .collect();
        let n = vehicles.len();
        let batch = AgentBatch::of_model(model);
        let spec = model.info.obs.clone();
        Swarm {
            router: Router::new(vehicles.iter().map(|v| v.sysid)),
            seq: vec![0; vehicles.len()],
            guarded: vec![false; vehicles.len()],
            memos: SlotMemos::new(vehicles.len(), 0),
            ahead: Vec::new(),
            guard_gains: crate::core::policy::ClassicalGains::default(),
            spec,
            batch,
            lookahead: None,
            lookahead_actions: Vec::new(),
            controls: Vec::new(),
            seen_groups: Vec::new(),
            vehicles,
            library,
            running: BTreeMap::new(),
            own_running: BTreeMap::new(),
            others_running: BTreeMap::new(),
            sim_us: 0,
            step_us,
            last_step_link_us: None,
            step_link_us: step_us,
            out: VecDeque::new(),
            stats: SwarmStats::default(),
            gcs_heartbeat_us: None,
            timers: Timers::new(n),
            keepalive_us: u64::MAX,
        }
    }

    /// Flies the agents with decision-time rollouts of `horizon` control
    /// steps and `candidates` first actions (horizon 0: the greedy agents).
    pub fn set_rollout(&mut self, model: &Model, horizon: usize, candidates: usize) {
        if horizon == 0 {
            self.lookahead = None;
            return;
        }
        let la = Lookahead::new(model, horizon, candidates, self.vehicles.len());
        self.memos = SlotMemos::new(self.vehicles.len(), la.span());
        self.lookahead = Some(la);
    }

    /// The rollout agents' decisions made and flights begun so far (0, 0
    /// with the greedy agents).
    pub fn rollout_counts(&self) -> (usize, usize) {
        self.lookahead.as_ref().map_or((0, 0), |l| l.counts())
    }

    pub fn poll_transmit(&mut self) -> Option<Outgoing> {
        self.out.pop_front()
    }

    /// Link time at which `handle_timeout` next has work (never later than
    /// that; it can be earlier). Constant time in the swarm's size.
    pub fn poll_timeout(&self) -> Option<u64> {
        self.timers.poll()
    }

    pub fn vehicle_by_sysid(&self, sysid: u8) -> Option<&Vehicle> {
        self.vehicles.iter().find(|v| v.sysid == sysid)
    }

    fn index_of(&self, sysid: u8) -> Option<usize> {
        self.vehicles.iter().position(|v| v.sysid == sysid)
    }

    /// Encodes everything vehicle `i` has queued.
    fn flush(&mut self, i: usize) {
        while let Some((to, msg)) = self.vehicles[i].poll_transmit() {
            if to == Some(LOCAL_PEER) {
                continue; // answers to the in-process pilot go nowhere
            }
            let header = MavHeader {
                system_id: self.vehicles[i].sysid as u32,
                component_id: COMPID,
                sequence: self.seq[i],
            };
            self.seq[i] = self.seq[i].wrapping_add(1);
            let bytes = match &msg {
                MavMessage::COMMAND_ACK(a) if a.result_param2 & RAW_ACK_MARK != 0 => {
                    let id = (a.result_param2 & 0xffff) as u16;
                    let mut p = [0u8; 10];
                    p[0..2].copy_from_slice(&id.to_le_bytes());
                    p[2] = MavResult::MAV_RESULT_UNSUPPORTED as u8;
                    p[8] = a.target_system;
                    p[9] = a.target_component;
                    codec::encode_raw(header, msg.message_id(), &p)
                        .expect("COMMAND_ACK is in the dialect")
                }
                _ => codec::encode(header, &msg),
            };
            let links = self.router.route_local(to.map(|p| p.sysid));
            self.stats.frames_out += 1;
            self.out.push_back(Outgoing {
                links,
                bytes: bytes.into(),
            });
        }
    }

    /// A frame from link `from`.
    pub fn handle_frame(&mut self, link_us: u64, from: LinkId, f: &RawFrame) {
        self.stats.frames_in += 1;
        if f.msgid == 0 {
            if let Ok(::mavlink::dialects::common::MavMessage::HEARTBEAT(h)) = f.decode() {
                if h.mavtype == ::mavlink::dialects::common::MavType::MAV_TYPE_GCS {
                    self.gcs_heartbeat_us = Some(self.sim_us);
                }
            }
        }
        let route = self.router.route_in(from, f);
        if !route.links.is_empty() {
            self.out.push_back(Outgoing {
                links: route.links,
                bytes: f.bytes.clone().into(),
            });
        }
        let targets: Vec<usize> = match route.local {
            Local::None => return,
            Local::One(s) => self.index_of(s).into_iter().collect(),
            Local::All => {
                // Untargeted traffic (GCS heartbeats, telemetry of other
                // systems) needs no vehicle; target 0 means all of them.
                match f.target().0 {
                    Some(0) => (0..self.vehicles.len()).collect(),
                    _ => return,
                }
            }
        };
        let (_, tc) = f.target();
        if let Some(c) = tc {
            if c != 0 && c != COMPID {
                self.stats.other_component += 1;
                return;
            }
        }
        let peer = Peer {
            sysid: f.sysid,
            compid: f.compid,
        };
        let decoded = f.decode();
        let ctx = Ctx {
            link_us,
            sim_us: self.sim_us,
            clock_us: self.clock_us(link_us),
            gcs_heartbeat_us: self.gcs_heartbeat_us,
            library: &self.library,
            running: &self.running,
        };
        for &i in &targets {
            match &decoded {
                Ok(m) => self.vehicles[i].handle_message(&ctx, peer, m),
                Err(ParserError::InvalidEnum { enum_type, .. }) => {
                    self.stats.undecodable += 1;
                    self.vehicles[i].handle_undecodable(&ctx, peer, f.msgid, f.payload(), enum_type)
                }
                Err(_) => self.stats.undecodable += 1,
            }
        }
        for i in targets {
            self.flush(i);
            self.timers.touch(i);
        }
        self.update_running();
    }

    /// Telemetry and protocol timers due at `link_us`; a heartbeat for any
    /// vehicle silent for `keepalive_us`.
    pub fn handle_timeout(&mut self, link_us: u64, keepalive_us: u64) {
        let ctx = Ctx {
            link_us,
            sim_us: self.sim_us,
            clock_us: self.clock_us(link_us),
            gcs_heartbeat_us: self.gcs_heartbeat_us,
            library: &self.library,
            running: &self.running,
        };
        if keepalive_us != self.keepalive_us {
            self.keepalive_us = keepalive_us;
            self.timers.touch_all();
        }
        // Only the vehicles due: a vehicle with no timer due and nothing
        // new since its last visit would do nothing here.
        let due = self.timers.take_due(link_us);
        for &i in &due {
            let v = &mut self.vehicles[i];
            v.handle_timeout(&ctx);
            v.keep_alive(&ctx, keepalive_us);
        }
        for &i in &due {
            self.flush(i);
            let next = self.vehicles[i].next_due(keepalive_us);
            self.timers.set(i, Some(next));
        }
        self.timers.give_back(due);
    }

    /// One control period for every vehicle: each agent instance sees only
    /// its own vehicle's state vector and slot, then physics advances.
    /// Simulation time carried on between steps at the pace the steps
    /// come (real time, speed-up or lockstep), never past the next step.
    pub fn clock_us(&self, link_us: u64) -> u64 {
        match self.last_step_link_us {
            Some(l) if self.step_link_us > 0 => {
                let since = link_us.saturating_sub(l).min(self.step_link_us);
                self.sim_us + since * self.step_us / self.step_link_us
            }
            _ => self.sim_us,
        }
    }

    pub fn step(&mut self, link_us: u64) {
        if let Some(l) = self.last_step_link_us {
            self.step_link_us = link_us.saturating_sub(l);
        }
        self.last_step_link_us = Some(link_us);
        let t = self.sim_us;
        let dt = self.step_us;
        let ctx = Ctx {
            link_us,
            sim_us: t,
            clock_us: t,
            gcs_heartbeat_us: self.gcs_heartbeat_us,
            library: &self.library,
            running: &self.running,
        };
        // Two passes: every vehicle's state first (agent states become rows
        // of one batch), then one forward pass for all of them, then
        // physics. Each vehicle's messages keep their order; only log lines
        // of different vehicles interleave differently (a guard or
        // setpoint notice now comes before other vehicles' step logs).
        self.batch.clear();
        self.controls.clear();
        if let Some(la) = self.lookahead.as_mut() {
            la.clear();
        }
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            // External setpoints (gateway mode) come first when in force.
            if let Some(a) = v.external_setpoint(&ctx) {
                self.controls.push(Control::Accel(a));
                continue;
            }
            if !v.agent_active() {
                self.controls.push(Control::Accel(Vec2::zeros()));
                continue;
            }
            let h = dt as f64 * 1e-6;
            let memo = &mut self.memos.of(i);
            let (prev, now_p, next) = (
                memo.at(&v.target, t.saturating_sub(dt), dt),
                memo.at(&v.target, t, dt),
                memo.at(&v.target, t + dt, dt),
            );
            let vel = (next - prev) / (2.0 * h);
            let dist = (now_p - v.state.pos).norm();
            if !v.cfg.external && !self.guarded[i] && dist > GUARD_ENTER {
                self.guarded[i] = true;
                self.stats.guard_engagements += 1;
                v.log_span.in_scope(|| {
                    tracing::warn!(
                        sysid = v.sysid,
                        distance_m = format!("{dist:.1}"),
                        "slot out of the agent's range: classical catch-up until within {GUARD_EXIT} m"
                    )
                });
                v.notice(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Slot {dist:.0} m away: catch-up"),
                );
            } else if self.guarded[i] && dist < GUARD_EXIT {
                self.guarded[i] = false;
                v.notice(MavSeverity::MAV_SEVERITY_INFO, "Agent back on its slot");
            }
            if self.guarded[i] || v.cfg.external {
                if self.guarded[i] {
                    self.stats.guard_steps += 1;
                }
                let slot = SlotMotion {
                    pos: now_p,
                    vel,
                    acc: (next - now_p * 2.0 + prev) / (h * h),
                };
                self.controls
                    .push(Control::Accel(catch_up(self.guard_gains, v, slot)));
                continue;
            }
            self.controls.push(Control::Agent);
            let rows = Rows {
                spec: &self.spec,
                ahead: &mut self.ahead,
                batch: &mut self.batch,
                lookahead: self.lookahead.as_mut(),
            };
            rows.push(v, i, memo, t, dt, vel);
        }
        match self.lookahead.as_mut() {
            Some(la) => {
                let batch = &self.batch;
                let k = (t / dt.max(1)) as usize;
                la.decide(k, |n| batch.row(n), &mut self.lookahead_actions);
            }
            None => self.batch.decide(),
        }
        let mut row = 0;
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            let accel = match self.controls[i] {
                Control::Accel(a) => a,
                Control::Agent => {
                    row += 1;
                    let a = match self.lookahead {
                        Some(_) => self.lookahead_actions[row - 1],
                        None => self.batch.action(row - 1),
                    };
                    a.acceleration(v.cfg.a_max)
                }
            };
            v.step(&ctx, accel);
        }
        self.sim_us += dt;
        self.stats.steps += 1;
        for i in 0..self.vehicles.len() {
            self.flush(i);
        }
        self.timers.touch_all();
        self.update_running();
    }

    /// Names this swarm's MAVLink network in everything its vehicles log
    /// (system ids repeat across the networks of one process).
    pub fn name_network(&mut self, network: usize) {
        for v in &mut self.vehicles {
            v.log_span = tracing::info_span!("vehicle", network, sysid = v.sysid);
        }
    }

    /// The groups this swarm's vehicles fly, by key, with their epochs.
    pub fn running_groups(&self) -> &BTreeMap<String, u64> {
        &self.own_running
    }

    /// Tells the swarm which groups the process's other networks fly, so
    /// a vehicle joining one here joins it in phase.
    pub fn set_others_running(&mut self, groups: BTreeMap<String, u64>) {
        self.others_running = groups;
        self.merge_running();
    }

    fn merge_running(&mut self) {
        self.running.clone_from(&self.own_running);
        for (k, &e) in &self.others_running {
            // Two networks that start a group in the same step give it the
            // same epoch; otherwise the first to start sets the clock.
            let r = self.running.entry(k.clone()).or_insert(e);
            *r = (*r).min(e);
        }
    }

    fn update_running(&mut self) {
        self.own_running.clear();
        // A group's key is formatted once per step, not once per vehicle:
        // vehicles of one group share its formation and origin, and later
        // vehicles of a key already in the map cannot change its epoch.
        self.seen_groups.clear();
        for v in &self.vehicles {
            if v.mode == Mode::Formation {
                if let crate::mav::vehicle::Target::Formation {
                    f,
                    epoch_us,
                    origin,
                    ..
                } = &v.target
                {
                    let id = (
                        Arc::as_ptr(f) as usize,
                        [origin.x.to_bits(), origin.y.to_bits()],
                    );
                    if self.seen_groups.contains(&id) {
                        continue;
                    }
                    self.seen_groups.push(id);
                    self.own_running
                        .entry(crate::mav::vehicle::group_key(f, *origin))
                        .or_insert(*epoch_us);
                }
            }
        }
        self.merge_running();
    }

    /// Runs a command on vehicle `i` from inside the process (the demo
    /// pilot), through the same handler a GCS reaches; returns the result
    /// instead of sending an ack.
    pub fn local_command(
        &mut self,
        link_us: u64,
        i: usize,
        cmd: crate::mav::vehicle::Command,
    ) -> MavResult {
        let ctx = Ctx {
            link_us,
            sim_us: self.sim_us,
            clock_us: self.clock_us(link_us),
            gcs_heartbeat_us: self.gcs_heartbeat_us,
            library: &self.library,
            running: &self.running,
        };
        let r = self.vehicles[i].run_command(&ctx, LOCAL_PEER, cmd);
        self.flush(i);
        self.timers.touch(i);
        self.update_running();
        r
    }

    /// Distance of each vehicle to its slot, m.
    pub fn slot_errors(&self) -> Vec<f64> {
        self.vehicles
            .iter()
            .map(|v| (v.target.at(self.sim_us) - v.state.pos).norm())
            .collect()
    }
}

/// Where a step's agent rows go: the batch, and the rollout agents' courses
/// when they fly.
struct Rows<'a> {
    spec: &'a ObsSpec,
    ahead: &'a mut Vec<(usize, Vec2)>,
    batch: &'a mut AgentBatch,
    lookahead: Option<&'a mut Lookahead>,
}

impl Rows<'_> {
    /// Vehicle `v`'s (index `i`) state vector now as the batch's next row;
    /// `vel` is its slot's velocity.
    fn push(self, v: &Vehicle, i: usize, memo: &mut SlotMemo<'_>, t: u64, dt: u64, vel: Vec2) {
        let tgt = &v.target;
        // Seen from the target's formation frame (see
        // `Target::frame_origin`): a mission 100 m from home looks
        // to the agent like a formation at the origin.
        let o = tgt.frame_origin(t);
        let local = crate::core::sim::VehicleState {
            pos: v.state.pos - o,
            vel: v.state.vel,
        };
        self.ahead.clear();
        for j in std::iter::once(0).chain(self.spec.preview.iter().copied()) {
            let p = memo.at(tgt, t + j as u64 * dt, dt);
            self.ahead.push((j, p - o));
        }
        let ahead = &*self.ahead;
        self.spec.observe_at(
            &local,
            |j| match ahead.iter().find(|(k, _)| *k == j) {
                Some((_, p)) => *p,
                None => tgt.at(t + j as u64 * dt) - o,
            },
            vel,
            self.batch.next_row(),
        );
        if let Some(la) = self.lookahead {
            let params = crate::core::sim::SimParams {
                dt: v.cfg.dt,
                a_max: v.cfg.a_max,
                ..Default::default()
            };
            la.want(i, v.state, params, tgt, memo, t, dt);
        }
    }
}
