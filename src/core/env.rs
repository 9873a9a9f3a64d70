//! The episodic multi-vehicle environment of the paper (section 2.1) as a
//! training and evaluation interface: `reset(seed)` then `step(actions)` for
//! all vehicles of the episode at once.
//!
//! Each episode draws one formation of the set and places every vehicle at
//! rest at a uniform random position in a square around the formation centre.
//! Vehicles never interact: the environment is N copies of the single-vehicle
//! problem that share one clock and one formation, which is why one network
//! can learn from all of them and each vehicle can run its own instance.
//!
//! Cost: slot tracks are precomputed per formation at construction, so a step
//! is a few flops per vehicle plus the state encoding.

use std::sync::Arc;

use rand::Rng;

use crate::core::formation::{Formation, FormationSet, SlotTrack};
use crate::core::rng;
use crate::core::sensors::ObsSpec;
use crate::core::sim::{self, Action, SimParams, Vec2, VehicleState};

/// A formation with its track sampled for this environment's parameters.
#[derive(Debug, Clone)]
pub struct PreparedFormation {
    pub formation: Arc<Formation>,
    pub track: Arc<SlotTrack>,
}

/// Extra samples beyond the episode end so previews and planners that look
/// past the last step still read real slot positions.
pub const TRACK_MARGIN_STEPS: usize = 100;

/// Samples a formation for `p` with `extra` steps of lookahead margin.
pub fn prepare(formation: &Arc<Formation>, p: &SimParams, extra: usize) -> PreparedFormation {
    let len = p.episode_steps + 1 + extra;
    PreparedFormation {
        formation: formation.clone(),
        track: Arc::new(SlotTrack::new(formation, p.start_time, p.dt, len)),
    }
}

/// Domain randomisation of each episode's frame: what a controller should
/// not depend on. The formation's track is moved per episode (from the
/// episode seed's own stream, so other draws stay put).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Randomise {
    /// Shift uniformly within ±this many metres in north and east.
    pub shift: f64,
    /// Turn by a random multiple of 90 degrees (the action set's symmetry).
    pub quarter_turns: bool,
}

/// Which of `count` formations the episode of `seed` flies.
pub fn episode_formation_index(seed: u64, count: usize) -> usize {
    rng::stream(seed, "episode-formation", 0).random_range(0..count)
}

/// The episode's formation: `base`, its track moved when randomised (from
/// the episode seed's own stream, so other draws stay put).
pub fn episode_frame(base: &PreparedFormation, rz: Randomise, seed: u64) -> PreparedFormation {
    if rz.shift <= 0.0 && !rz.quarter_turns {
        return base.clone();
    }
    let mut r = rng::stream(seed, "episode-frame", 0);
    let q = if rz.quarter_turns {
        r.random_range(0..4u8)
    } else {
        0
    };
    let s = rz.shift;
    let d = if s > 0.0 {
        Vec2::new(r.random_range(-s..=s), r.random_range(-s..=s))
    } else {
        Vec2::zeros()
    };
    PreparedFormation {
        formation: base.formation.clone(),
        track: Arc::new(base.track.moved(q, d)),
    }
}

/// Where vehicle `i` of the episode of `seed` starts: at rest, uniform in
/// the square of half side `h` around `centre`.
pub fn spawn(seed: u64, i: usize, centre: Vec2, h: f64) -> VehicleState {
    let mut r = rng::stream(seed, "spawn", i as u64);
    let off = Vec2::new(r.random_range(-h..=h), r.random_range(-h..=h));
    VehicleState::at_rest(centre + off)
}

pub struct SwarmEnv {
    pub params: SimParams,
    pub obs_spec: ObsSpec,
    formations: Vec<PreparedFormation>,
    /// Index into `formations` of the current episode.
    current: usize,
    /// Off by default: the paper's episodes.
    pub randomise: Randomise,
    /// The current episode's formation, its track moved when randomised.
    episode: Option<PreparedFormation>,
    states: Vec<VehicleState>,
    /// Control steps taken in this episode.
    k: usize,
    obs: Vec<f32>,
    rewards: Vec<f64>,
}

impl SwarmEnv {
    pub fn new(set: &FormationSet, params: SimParams, obs_spec: ObsSpec) -> SwarmEnv {
        let extra = TRACK_MARGIN_STEPS.max(obs_spec.preview.iter().copied().max().unwrap_or(0) + 1);
        let formations = set
            .formations
            .iter()
            .map(|f| prepare(f, &params, extra))
            .collect();
        Self::from_prepared(formations, params, obs_spec)
    }

    pub fn from_prepared(
        formations: Vec<PreparedFormation>,
        params: SimParams,
        obs_spec: ObsSpec,
    ) -> SwarmEnv {
        assert!(
            !formations.is_empty(),
            "an environment needs at least one formation"
        );
        SwarmEnv {
            params,
            obs_spec,
            formations,
            current: 0,
            randomise: Randomise::default(),
            episode: None,
            states: Vec::new(),
            k: 0,
            obs: Vec::new(),
            rewards: Vec::new(),
        }
    }

    pub fn formations(&self) -> &[PreparedFormation] {
        &self.formations
    }

    /// Starts an episode: the formation is drawn from the set with the
    /// episode's own RNG stream.
    pub fn reset(&mut self, seed: u64) -> &[f32] {
        let idx = episode_formation_index(seed, self.formations.len());
        self.reset_with(idx, seed)
    }

    /// Starts an episode on formation `idx` of the set. Start positions come
    /// from `seed` alone, so every policy evaluated with the same seed starts
    /// from the same places.
    pub fn reset_with(&mut self, idx: usize, seed: u64) -> &[f32] {
        self.current = idx;
        let pf = episode_frame(&self.formations[idx], self.randomise, seed);
        let n = pf.track.slots;
        let centre = pf.track.centre(0);
        let h = self.params.spawn_half_width;
        self.states.clear();
        for i in 0..n {
            self.states.push(spawn(seed, i, centre, h));
        }
        self.episode = Some(pf);
        self.k = 0;
        self.rewards.clear();
        self.rewards.resize(n, 0.0);
        self.obs.resize(n * self.obs_spec.dim(), 0.0);
        self.encode();
        &self.obs
    }

    fn encode(&mut self) {
        let d = self.obs_spec.dim();
        let track = match &self.episode {
            Some(e) => &e.track,
            None => &self.formations[self.current].track,
        };
        for (i, s) in self.states.iter().enumerate() {
            self.obs_spec
                .observe(s, track, i, self.k, &mut self.obs[i * d..(i + 1) * d]);
        }
    }

    /// Applies one action per vehicle, advances time by dt and returns the
    /// per-vehicle rewards at the new time. Returns `done = true` after the
    /// last step of the episode.
    pub fn step(&mut self, actions: &[Action]) -> (&[f64], bool) {
        assert_eq!(actions.len(), self.states.len(), "one action per vehicle");
        let track = match &self.episode {
            Some(e) => &e.track,
            None => &self.formations[self.current].track,
        };
        let k1 = self.k + 1;
        for (i, (s, a)) in self.states.iter_mut().zip(actions).enumerate() {
            sim::step(s, *a, &self.params);
            self.rewards[i] = sim::reward(s.pos, track.pos(i, k1));
        }
        self.k = k1;
        self.encode();
        (&self.rewards, self.done())
    }

    /// Every vehicle's distance to its slot now.
    pub fn distances(&self, out: &mut Vec<f64>) {
        let track = &self.current().track;
        out.clear();
        out.extend(
            (self.states.iter().enumerate()).map(|(i, s)| (s.pos - track.pos(i, self.k)).norm()),
        );
    }

    pub fn done(&self) -> bool {
        self.k >= self.params.episode_steps
    }
    pub fn step_index(&self) -> usize {
        self.k
    }
    pub fn vehicles(&self) -> usize {
        self.states.len()
    }
    /// The most vehicles any of the set's formations has (0: an empty set).
    pub fn max_vehicles(&self) -> usize {
        self.formations()
            .iter()
            .map(|f| f.track.slots)
            .max()
            .unwrap_or(0)
    }
    pub fn states(&self) -> &[VehicleState] {
        &self.states
    }
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }
    pub fn observation(&self, i: usize) -> &[f32] {
        let d = self.obs_spec.dim();
        &self.obs[i * d..(i + 1) * d]
    }
    /// Index into the set of the current episode's formation.
    pub fn current_index(&self) -> usize {
        self.current
    }
    /// The current episode's formation (its track moved when randomised).
    pub fn current(&self) -> &PreparedFormation {
        self.episode
            .as_ref()
            .unwrap_or(&self.formations[self.current])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::SetName;
    use crate::core::sensors::SensorKind;

    #[test]
    fn same_seed_same_trajectory_bit_for_bit() {
        let set = FormationSet::embedded(SetName::Train).unwrap();
        let run = |seed| {
            let mut env = SwarmEnv::new(
                &set,
                SimParams::default(),
                ObsSpec::paper(SensorKind::Landmarks),
            );
            env.reset(seed);
            let mut r = rng::stream(seed, "test-actions", 0);
            let mut trace = Vec::new();
            loop {
                let acts: Vec<Action> = (0..env.vehicles())
                    .map(|_| Action::from_index(r.random_range(0..5)))
                    .collect();
                let (rw, done) = env.step(&acts);
                trace.extend(rw.iter().map(|x| x.to_bits()));
                trace.extend(env.observations().iter().map(|x| x.to_bits() as u64));
                if done {
                    break;
                }
            }
            trace
        };
        let a = run(42);
        assert_eq!(a, run(42));
        assert_ne!(a, run(43));
        assert_eq!(a.len() % 400, 0);
    }

    #[test]
    fn randomised_episodes_move_the_track_and_a_frame_free_state_does_not_see_it() {
        let set = FormationSet::embedded(SetName::Test).unwrap();
        let mut spec = ObsSpec::paper(SensorKind::Localization);
        spec.frame = crate::core::sensors::Frame::Relative;
        spec.own_reading = false;
        spec.preview = vec![5, 20];
        let mut plain = SwarmEnv::new(&set, SimParams::default(), spec.clone());
        let mut moved = SwarmEnv::new(&set, SimParams::default(), spec.clone());
        moved.randomise = Randomise {
            shift: 80.0,
            quarter_turns: false,
        };
        let idx = 2;
        plain.reset_with(idx, 11);
        moved.reset_with(idx, 11);
        let d = moved.current().track.pos(0, 0) - plain.current().track.pos(0, 0);
        assert!(
            d.norm() > 1.0 && d.x.abs() <= 80.0 && d.y.abs() <= 80.0,
            "{d:?}"
        );
        // Every slot and every spawn moved by the same d.
        for i in 0..plain.vehicles() {
            let dd = moved.current().track.pos(i, 37) - plain.current().track.pos(i, 37);
            assert!((dd - d).norm() < 1e-9);
            assert!((moved.states()[i].pos - plain.states()[i].pos - d).norm() < 1e-9);
        }
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
        assert!(close(plain.observations(), moved.observations()));
        let acts: Vec<Action> = (0..plain.vehicles())
            .map(|i| Action::from_index(i % 5))
            .collect();
        for _ in 0..50 {
            let ra = plain.step(&acts).0.to_vec();
            let rb = moved.step(&acts).0.to_vec();
            assert!(ra.iter().zip(&rb).all(|(a, b)| (a - b).abs() < 1e-9));
        }
        assert!(close(plain.observations(), moved.observations()));
        // Quarter turns: velocities turn with the positions, exactly.
        let t = plain.current().track.moved(1, Vec2::new(3.0, -4.0));
        let (p0, v0) = (
            plain.current().track.pos(1, 9),
            plain.current().track.vel(1, 9),
        );
        assert_eq!(t.pos(1, 9), Vec2::new(-p0.y + 3.0, p0.x - 4.0));
        assert_eq!(t.vel(1, 9), Vec2::new(-v0.y, v0.x));
        // Off (the default): the same episode as before, bit for bit.
        let mut again = SwarmEnv::new(&set, SimParams::default(), spec);
        again.reset_with(idx, 11);
        assert_eq!(
            again.current().track.pos(0, 0),
            plain.current().track.pos(0, 0)
        );
    }

    #[test]
    fn spawn_is_in_the_square_at_rest() {
        let set = FormationSet::embedded(SetName::Test).unwrap();
        let mut env = SwarmEnv::new(
            &set,
            SimParams::default(),
            ObsSpec::paper(SensorKind::Localization),
        );
        for seed in 0..20 {
            env.reset(seed);
            let c = env.current().track.centre(0);
            for s in env.states() {
                assert!((s.pos - c).amax() <= 10.0 + 1e-12);
                assert_eq!(s.vel, Vec2::zeros());
            }
        }
    }
}
