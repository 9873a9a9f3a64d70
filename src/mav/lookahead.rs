//! Decision-time rollouts for the SITL's agents (`sitl --rollout-horizon
//! S`): the rollout agent of `eval` ([`crate::learn::rollout`]) over a
//! fixed horizon, since a mission has no episode end. Each vehicle's course
//! is its own target's known future, sampled exactly as the swarm's step
//! samples it (the same slot positions, the same finite-difference slot
//! velocity, the same formation frame per step), so a rollout flies what
//! the vehicle itself would fly while its target stays the same.

use std::hash::{Hash, Hasher};

use crate::core::sensors::ObsSpec;
use crate::core::sim::{Action, SimParams, Vec2, VehicleState};
use crate::learn::model::Model;
use crate::learn::rollout::{Course, Decision, Rollout, RolloutSwarm, DEFAULT_HOLDS_S};
use crate::mav::vehicle::{SlotMemo, Target};

/// One vehicle's target over the next steps, sampled.
#[derive(Debug, Default)]
pub struct TargetCourse {
    /// Slot positions at steps -1 ..= len - 2 from now (index m + 1).
    pos: Vec<Vec2>,
    /// The formation frame's origin at steps 0 .. horizon.
    origin: Vec<Vec2>,
    /// The control period, s.
    dt: f64,
}

impl TargetCourse {
    /// Samples `tgt` from `t_us` on: what observing and rewarding up to
    /// `horizon` steps ahead with a preview of `preview` steps reads.
    pub fn sample(
        &mut self,
        tgt: &Target,
        memo: &mut SlotMemo<'_>,
        t_us: u64,
        dt_us: u64,
        horizon: usize,
        preview: usize,
    ) {
        self.dt = dt_us as f64 * 1e-6;
        self.pos.clear();
        self.pos
            .push(memo.at(tgt, t_us.saturating_sub(dt_us), dt_us));
        for m in 0..horizon + preview + 2 {
            self.pos.push(memo.at(tgt, t_us + m as u64 * dt_us, dt_us));
        }
        self.origin.clear();
        let fixed = !matches!(tgt, Target::Path { .. });
        let o0 = tgt.frame_origin(t_us);
        for m in 0..horizon.max(1) {
            self.origin.push(if fixed {
                o0
            } else {
                tgt.frame_origin(t_us + m as u64 * dt_us)
            });
        }
    }
}

impl Course for TargetCourse {
    fn observe(&self, spec: &ObsSpec, s: &VehicleState, m: usize, out: &mut [f32]) {
        let o = self.origin[m.min(self.origin.len() - 1)];
        let local = VehicleState {
            pos: s.pos - o,
            vel: s.vel,
        };
        let vel = (self.pos[m + 2] - self.pos[m]) / (2.0 * self.dt);
        spec.observe_at(&local, |j| self.pos[m + 1 + j] - o, vel, out);
    }
    fn slot(&self, m: usize) -> Vec2 {
        self.pos[m + 1]
    }
}

/// What a kept flight was flown against: the target's identity (its
/// allocation and clock), so a new mission or mode is never mistaken for
/// the old one.
pub fn target_key(tgt: &Target) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    match tgt {
        Target::Hold(p) => (0u8, p.x.to_bits(), p.y.to_bits()).hash(&mut h),
        Target::Formation {
            f,
            slot,
            origin,
            epoch_us,
        } => (
            1u8,
            std::sync::Arc::as_ptr(f) as usize,
            *slot,
            origin.x.to_bits(),
            origin.y.to_bits(),
            *epoch_us,
        )
            .hash(&mut h),
        Target::Path {
            points,
            profile,
            speed,
            epoch_us,
            shape,
            ..
        } => (
            2u8,
            points.as_ptr() as usize,
            std::sync::Arc::as_ptr(profile) as usize,
            points.len(),
            speed.to_bits(),
            *epoch_us,
            shape
                .as_ref()
                .map(|(f, s)| (std::sync::Arc::as_ptr(f) as usize, *s)),
        )
            .hash(&mut h),
    }
    h.finish()
}

/// The swarm's rollout agents and each vehicle's sampled course.
pub struct Lookahead {
    agents: RolloutSwarm,
    courses: Vec<TargetCourse>,
    keys: Vec<u64>,
    /// Vehicle index, state and sim params of each decision this step.
    wants: Vec<(usize, VehicleState, SimParams)>,
    preview: usize,
}

impl Lookahead {
    /// Rollouts of `horizon` control steps with `candidates` first actions,
    /// each other one also held for `eval`'s default hold times (as near
    /// as a model's control step allows: from two steps to 600).
    pub fn new(model: &Model, horizon: usize, candidates: usize, vehicles: usize) -> Lookahead {
        let mut holds = [0u16; 3];
        for (h, s) in holds.iter_mut().zip(DEFAULT_HOLDS_S) {
            *h = (s / model.info.dt).round().clamp(2.0, 600.0) as u16;
        }
        let cfg = Rollout {
            horizon: horizon.max(1),
            candidates,
            within: 0.0,
            holds,
        };
        Lookahead {
            agents: RolloutSwarm::new(model.nets(), &model.info.obs, cfg),
            courses: (0..vehicles).map(|_| TargetCourse::default()).collect(),
            keys: vec![0; vehicles],
            wants: Vec::new(),
            preview: model.info.obs.preview.iter().copied().max().unwrap_or(0),
        }
    }

    /// The control steps a rollout flies.
    pub fn horizon(&self) -> usize {
        self.agents.settings().horizon
    }

    /// The slot samples a step reads per vehicle (the memo's size).
    pub fn span(&self) -> usize {
        self.horizon() + self.preview + 4
    }

    /// Starts a step's decisions.
    pub fn clear(&mut self) {
        self.wants.clear();
    }

    /// Vehicle `i` decides this step from `state` (world frame) on `tgt`.
    #[allow(clippy::too_many_arguments)]
    pub fn want(
        &mut self,
        i: usize,
        state: VehicleState,
        params: SimParams,
        tgt: &Target,
        memo: &mut SlotMemo<'_>,
        t_us: u64,
        dt_us: u64,
    ) {
        let h = self.horizon();
        self.courses[i].sample(tgt, memo, t_us, dt_us, h, self.preview);
        self.keys[i] = target_key(tgt);
        self.wants.push((i, state, params));
    }

    /// The actions of this step's decisions, in the order they were
    /// wanted; `obs(n)` is the n-th one's state vector now.
    pub fn decide<'a>(
        &mut self,
        k: usize,
        obs: impl Fn(usize) -> &'a [f32],
        out: &mut Vec<Action>,
    ) {
        let ds: Vec<Decision<'_>> = (self.wants.iter().enumerate())
            .map(|(n, (i, s, p))| Decision {
                id: *i,
                k,
                course_key: self.keys[*i],
                state: s,
                obs: obs(n),
                course: &self.courses[*i],
                params: p,
                left: usize::MAX,
            })
            .collect();
        out.clear();
        out.resize(ds.len(), Action::Idle);
        self.agents.decide(&ds, out);
    }

    /// Decisions made and flights begun so far.
    pub fn counts(&self) -> (usize, usize) {
        (self.agents.decisions(), self.agents.flights_flown())
    }
}
