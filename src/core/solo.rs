//! K independent one-vehicle episodes stepped together: the single-agent
//! view of the environment, batched, for vectorised learners (the Python
//! package's Gymnasium vector env steps all K in one call).
//!
//! Episode `seed` of a solo env is vehicle `slot` of [`SwarmEnv`]'s episode
//! `seed`: the same formation, the same frame, the same start, so its
//! trajectory under the same actions is that vehicle's, bit for bit.
//! Vehicles never interact, so flying one alone changes nothing it sees.
//!
//! Seeds: each env has a base seed; its episode e has seed
//! [`episode_seed`]`(base, e)`, so a batch reset with base seeds s, s+1, ...
//! reproduces K single envs reset with those seeds and then reset again
//! without one.
//!
//! [`SwarmEnv`]: crate::core::env::SwarmEnv

use std::sync::Arc;

use rand::Rng;

use crate::core::env::{self, PreparedFormation, Randomise};
use crate::core::formation::SlotTrack;
use crate::core::rng;
use crate::core::sensors::ObsSpec;
use crate::core::sim::{self, Action, SimParams, Vec2, VehicleState};

/// The seed of episode `e` of an env whose base seed is `base`.
pub fn episode_seed(base: u64, e: u64) -> u64 {
    if e == 0 {
        base
    } else {
        rng::derive(base, "next-episode", e)
    }
}

/// One step's actions for every env of a batch.
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    /// One action index (0..5, [`Action::ALL`] order) per env.
    Discrete(&'a [i64]),
    /// One (north, east) acceleration per env, m/s^2, flattened; clamped
    /// to the disc of radius a_max as every continuous command is.
    Continuous(&'a [f64]),
}

#[derive(Debug, Clone)]
struct Solo {
    track: Arc<SlotTrack>,
    formation: usize,
    slot: usize,
    state: VehicleState,
    k: usize,
    base: u64,
    episode: u64,
    /// The episode has ended; with autoreset the next step starts the next.
    ended: bool,
}

pub struct SoloBatch {
    pub params: SimParams,
    pub obs_spec: ObsSpec,
    pub randomise: Randomise,
    formations: Vec<PreparedFormation>,
    /// Fly this slot of every formation; else the episode seed draws one.
    slot: Option<usize>,
    /// A step after the end starts the next episode (Gymnasium's
    /// next-step autoreset) instead of being refused.
    autoreset: bool,
    envs: Vec<Solo>,
    obs: Vec<f32>,
    rewards: Vec<f64>,
    truncated: Vec<bool>,
}

impl SoloBatch {
    /// `num` envs, each reset with base seed `i` until [`reset`](Self::reset)
    /// says otherwise.
    pub fn new(
        formations: Vec<PreparedFormation>,
        params: SimParams,
        obs_spec: ObsSpec,
        randomise: Randomise,
        slot: Option<usize>,
        num: usize,
        autoreset: bool,
    ) -> Result<SoloBatch, String> {
        if formations.is_empty() {
            return Err("no formation to fly".into());
        }
        if num == 0 {
            return Err("a batch needs at least one env".into());
        }
        if let Some(s) = slot {
            if let Some(f) = formations.iter().find(|f| f.track.slots <= s) {
                return Err(format!(
                    "vehicle {s} does not exist in `{}`, which has {} slots",
                    f.formation.name, f.track.slots
                ));
            }
        }
        let mut b = SoloBatch {
            params,
            obs_spec,
            randomise,
            formations,
            slot,
            autoreset,
            envs: Vec::with_capacity(num),
            obs: Vec::new(),
            rewards: vec![0.0; num],
            truncated: vec![false; num],
        };
        b.obs = vec![0.0; num * b.obs_spec.dim()];
        for j in 0..num {
            let e = b.episode(j as u64, 0);
            b.envs.push(e);
            b.encode(j);
        }
        Ok(b)
    }

    fn episode(&self, base: u64, e: u64) -> Solo {
        let seed = episode_seed(base, e);
        let idx = env::episode_formation_index(seed, self.formations.len());
        let pf = env::episode_frame(&self.formations[idx], self.randomise, seed);
        let slot = self.slot.unwrap_or_else(|| {
            rng::stream(seed, "episode-vehicle", 0).random_range(0..pf.track.slots)
        });
        let state = env::spawn(seed, slot, pf.track.centre(0), self.params.spawn_half_width);
        Solo {
            track: pf.track,
            formation: idx,
            slot,
            state,
            k: 0,
            base,
            episode: e,
            ended: false,
        }
    }

    fn encode(&mut self, j: usize) {
        let d = self.obs_spec.dim();
        let e = &self.envs[j];
        self.obs_spec.observe(
            &e.state,
            &e.track,
            e.slot,
            e.k,
            &mut self.obs[j * d..(j + 1) * d],
        );
    }

    /// Starts env `j` on episode 0 of base seed `base`.
    pub fn reset(&mut self, j: usize, base: u64) {
        self.envs[j] = self.episode(base, 0);
        self.rewards[j] = 0.0;
        self.truncated[j] = false;
        self.encode(j);
    }

    /// Starts env `j` on its next episode.
    pub fn reset_next(&mut self, j: usize) {
        let (base, e) = (self.envs[j].base, self.envs[j].episode + 1);
        self.envs[j] = self.episode(base, e);
        self.rewards[j] = 0.0;
        self.truncated[j] = false;
        self.encode(j);
    }

    /// Checks every action before any env moves, so a refused step changes
    /// nothing.
    fn check(&self, actions: Actions<'_>) -> Result<(), String> {
        let n = self.envs.len();
        match actions {
            Actions::Discrete(a) => {
                if a.len() != n {
                    return Err(format!("{} actions for {n} envs", a.len()));
                }
                if let Some((j, x)) = a.iter().enumerate().find(|(_, x)| !(0..5).contains(*x)) {
                    return Err(format!("action {x} of env {j} is not in 0..5"));
                }
            }
            Actions::Continuous(u) => {
                if u.len() != 2 * n {
                    return Err(format!(
                        "{} acceleration components for {n} envs (want {})",
                        u.len(),
                        2 * n
                    ));
                }
                if let Some(i) = u.iter().position(|x| !x.is_finite()) {
                    return Err(format!("acceleration of env {} is not finite", i / 2));
                }
            }
        }
        if !self.autoreset {
            if let Some(j) = self.envs.iter().position(|e| e.ended) {
                return Err(format!("the episode of env {j} is over: reset it first"));
            }
        }
        Ok(())
    }

    /// One control step of every env. An env whose episode ended at the
    /// previous step starts its next episode instead (reward 0, not
    /// truncated), as Gymnasium's next-step autoreset does.
    pub fn step(&mut self, actions: Actions<'_>) -> Result<(), String> {
        self.check(actions)?;
        let last = self.params.episode_steps;
        for j in 0..self.envs.len() {
            if self.envs[j].ended {
                self.reset_next(j);
                continue;
            }
            let e = &mut self.envs[j];
            match actions {
                Actions::Discrete(a) => sim::step(
                    &mut e.state,
                    Action::from_index(a[j] as usize),
                    &self.params,
                ),
                Actions::Continuous(u) => sim::step_continuous(
                    &mut e.state,
                    Vec2::new(u[2 * j], u[2 * j + 1]),
                    &self.params,
                ),
            }
            e.k += 1;
            self.rewards[j] = sim::reward(e.state.pos, e.track.pos(e.slot, e.k));
            e.ended = e.k >= last;
            self.truncated[j] = e.ended;
            self.encode(j);
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    pub fn dim(&self) -> usize {
        self.obs_spec.dim()
    }
    /// Row-major (env, element).
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }
    /// Whether each env's episode ended at the last step (time limit: no
    /// state of this task is terminal).
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }
    /// Env `j`'s formation (index into the set), slot, step, episode seed.
    pub fn episode_of(&self, j: usize) -> (usize, usize, usize, u64) {
        let e = &self.envs[j];
        (e.formation, e.slot, e.k, episode_seed(e.base, e.episode))
    }
    pub fn formation_name(&self, j: usize) -> &str {
        &self.formations[self.envs[j].formation].formation.name
    }
    pub fn state(&self, j: usize) -> VehicleState {
        self.envs[j].state
    }
    /// Every slot of env `j`'s formation at its current step.
    pub fn slots(&self, j: usize) -> Vec<Vec2> {
        let e = &self.envs[j];
        (0..e.track.slots).map(|i| e.track.pos(i, e.k)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::env::SwarmEnv;
    use crate::core::formation::{FormationSet, SetName};
    use crate::core::sensors::SensorKind;

    fn set() -> FormationSet {
        FormationSet::embedded(SetName::Test).unwrap()
    }

    fn batch(num: usize, autoreset: bool, rz: Randomise) -> SoloBatch {
        let swarm = SwarmEnv::new(
            &set(),
            SimParams::default(),
            ObsSpec::paper(SensorKind::Landmarks),
        );
        SoloBatch::new(
            swarm.formations().to_vec(),
            SimParams::default(),
            ObsSpec::paper(SensorKind::Landmarks),
            rz,
            None,
            num,
            autoreset,
        )
        .unwrap()
    }

    #[test]
    fn a_solo_episode_is_its_vehicle_of_the_swarm_episode_bit_for_bit() {
        let rz = Randomise {
            shift: 50.0,
            quarter_turns: true,
        };
        for seed in [3u64, 17, 40] {
            let mut b = batch(1, false, rz);
            b.reset(0, seed);
            let mut swarm = SwarmEnv::new(
                &set(),
                SimParams::default(),
                ObsSpec::paper(SensorKind::Landmarks),
            );
            swarm.randomise = rz;
            swarm.reset(seed);
            let (f, slot, _, s) = b.episode_of(0);
            assert_eq!((s, f), (seed, swarm.current_index()));
            assert_eq!(b.observations(), swarm.observation(slot));
            for k in 0..400 {
                let a = (k * 7 + slot) % 5;
                let acts: Vec<Action> = (0..swarm.vehicles())
                    .map(|i| Action::from_index((k * 7 + i) % 5))
                    .collect();
                let r = swarm.step(&acts).0[slot];
                b.step(Actions::Discrete(&[a as i64])).unwrap();
                assert_eq!(b.rewards()[0].to_bits(), r.to_bits());
                assert_eq!(b.observations(), swarm.observation(slot));
                assert_eq!(b.truncated()[0], k == 399);
            }
            // Over: refused without autoreset, and nothing moved.
            let before = b.observations().to_vec();
            assert!(b.step(Actions::Discrete(&[0])).is_err());
            assert_eq!(b.observations(), &before[..]);
        }
    }

    #[test]
    fn autoreset_starts_the_next_episode_and_bad_actions_change_nothing() {
        let mut b = batch(3, true, Randomise::default());
        let before = b.observations().to_vec();
        assert!(b.step(Actions::Discrete(&[0, 1])).is_err());
        assert!(b.step(Actions::Discrete(&[0, 1, 5])).is_err());
        assert!(b
            .step(Actions::Continuous(&[0.0, 1.0, 0.0, f64::NAN, 0.0, 0.0]))
            .is_err());
        assert_eq!(b.observations(), &before[..]);
        for _ in 0..400 {
            b.step(Actions::Continuous(&[9.0, 0.0, 0.0, 1.0, -1.0, 0.5]))
                .unwrap();
        }
        assert!(b.truncated().iter().all(|&t| t));
        b.step(Actions::Discrete(&[0, 0, 0])).unwrap();
        assert!(b.truncated().iter().all(|&t| !t));
        assert_eq!(b.rewards(), &[0.0, 0.0, 0.0]);
        for j in 0..3 {
            let (_, _, k, seed) = b.episode_of(j);
            assert_eq!((k, seed), (0, episode_seed(j as u64, 1)));
        }
        // The clamp: 9 m/s^2 north is a_max north.
        let mut c = batch(1, false, Randomise::default());
        let mut d = batch(1, false, Randomise::default());
        c.step(Actions::Continuous(&[9.0, 0.0])).unwrap();
        d.step(Actions::Discrete(&[Action::PosX.index() as i64]))
            .unwrap();
        assert_eq!(c.state(0), d.state(0));
    }
}
