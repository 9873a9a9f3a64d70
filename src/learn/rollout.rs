//! The agent improved at decision time by rollouts of itself (the rollout
//! algorithm: Bertsekas, Tsitsiklis and Wu, J. Heuristics 1997; Tesauro and
//! Galperin, NIPS 1996). At each step a vehicle takes each candidate first
//! action, flies its own greedy policy from there to the end of the
//! episode against its own slot's known future, and takes the candidate
//! whose flight scores best. A vehicle's dynamics are deterministic and its
//! reward depends on its own path only, so every rollout is exact.
//!
//! The agent's own action is always a candidate, and the flight chosen at
//! one step is, from the next step on, the agent's own flight from where
//! the vehicle then is (its return is kept, not flown again). So the
//! return promised at each step never falls, and with rollouts to the end
//! of the episode the vehicle's episode return is at least the greedy
//! agent's (the rollout algorithm's cost improvement). On a tie the agent's
//! own action is kept. The other candidates are the next best actions by
//! the agent's summed Q values: `candidates` 5 tries every action, 2 one
//! more than the agent's own.
//!
//! It reads the true state, as the baselines do: a rollout must start where
//! the vehicle is (with localization that is the agent's own reading).

use crate::core::policy::{Policy, VehicleView};
use crate::core::sensors::ObsSpec;
use crate::core::sim::{self, Action, VehicleState};
use crate::learn::dqn::QNet;
use crate::learn::{AgentBatch, AgentPolicy};

/// How far and how wide a rollout agent looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rollout {
    /// Steps flown after each candidate (capped at the episode's end).
    pub horizon: usize,
    /// Candidate first actions, the agent's own included (1 to 5).
    pub candidates: usize,
}

impl Rollout {
    /// How tables name it.
    pub fn label(&self) -> String {
        let far = if self.horizon == usize::MAX {
            "to the end".to_string()
        } else {
            format!("{} steps", self.horizon)
        };
        format!("@rollout ({} of 5, {far})", self.candidates)
    }
}

/// One step of a flight: the step index, the state there, the agent's
/// action there and the return from there to the flight's end.
#[derive(Debug, Clone, Copy)]
struct Waypoint {
    k: usize,
    /// The step the flight ends at.
    end: usize,
    state: VehicleState,
    action: Action,
    tail: f64,
}

pub struct RolloutPolicy {
    own: AgentPolicy,
    batch: AgentBatch,
    spec: ObsSpec,
    cfg: Rollout,
    /// The rest of the flight chosen a step ago, nearest step first.
    kept: std::collections::VecDeque<Waypoint>,
}

/// One candidate's flight: its first action, its return, and its steps
/// after the first.
struct Flight {
    first: Action,
    ret: f64,
    path: Vec<Waypoint>,
}

impl RolloutPolicy {
    pub fn new(nets: Vec<std::sync::Arc<QNet>>, spec: &ObsSpec, cfg: Rollout) -> RolloutPolicy {
        RolloutPolicy {
            own: AgentPolicy::ensemble(nets.clone(), spec),
            batch: AgentBatch::ensemble(nets, spec),
            spec: spec.clone(),
            cfg,
            kept: Default::default(),
        }
    }

    /// The other candidates' first actions, by falling summed Q (ties in
    /// action order).
    fn others(&mut self, obs: &[f32], own: Action) -> Vec<Action> {
        let q = self.own.q_values(obs);
        let mut rest: Vec<Action> = Action::ALL.into_iter().filter(|&a| a != own).collect();
        rest.sort_by(|a, b| q[b.index()].total_cmp(&q[a.index()]));
        rest.truncate(self.cfg.candidates.clamp(1, Action::COUNT) - 1);
        rest
    }

    /// Flies every first action for `h` steps, the agent deciding after
    /// the first, all of them in one batch per step.
    fn fly(&mut self, v: &VehicleView<'_>, firsts: &[Action], h: usize) -> Vec<Flight> {
        let mut states: Vec<VehicleState> = Vec::with_capacity(firsts.len());
        let mut fl: Vec<Flight> = Vec::with_capacity(firsts.len());
        for &a in firsts {
            let mut s = *v.state;
            sim::step(&mut s, a, v.params);
            states.push(s);
            let r = sim::reward(s.pos, v.track.pos(v.slot, v.k + 1));
            fl.push(Flight {
                first: a,
                ret: r,
                path: Vec::with_capacity(h),
            });
        }
        for t in 1..h {
            self.batch.clear();
            for s in &states {
                self.spec
                    .observe(s, v.track, v.slot, v.k + t, self.batch.next_row());
            }
            self.batch.decide();
            for (i, (s, f)) in states.iter_mut().zip(&mut fl).enumerate() {
                let a = self.batch.action(i);
                let at = *s;
                sim::step(s, a, v.params);
                let r = sim::reward(s.pos, v.track.pos(v.slot, v.k + t + 1));
                f.ret += r;
                // The reward for now; made the return from here on below.
                f.path.push(Waypoint {
                    k: v.k + t,
                    end: v.k + h,
                    state: at,
                    action: a,
                    tail: r,
                });
            }
        }
        for f in &mut fl {
            let mut tail = 0.0;
            for w in f.path.iter_mut().rev() {
                tail += w.tail;
                w.tail = tail;
            }
        }
        fl
    }
}

impl Policy for RolloutPolicy {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        let own = self.own.decide(v.obs);
        let h = self
            .cfg
            .horizon
            .min(v.params.episode_steps.saturating_sub(v.k));
        // The agent's own flight from here is the rest of the one chosen a
        // step ago, if the vehicle is where that flight put it and it ends
        // where a new flight would.
        let kept = match self.kept.pop_front() {
            Some(w) if w.k == v.k && w.end == v.k + h && w.state == *v.state && w.action == own => {
                Some(w.tail)
            }
            _ => {
                self.kept.clear();
                None
            }
        };
        if h < 2 || self.cfg.candidates < 2 {
            return own;
        }
        // The agent's own flight is flown beside the others unless it was
        // kept.
        let mut firsts = self.others(v.obs, own);
        if kept.is_none() {
            firsts.insert(0, own);
        }
        let flights = self.fly(v, &firsts, h);
        let (mut best, mut best_ret) = (None, kept.unwrap_or(f64::NEG_INFINITY));
        for (i, f) in flights.iter().enumerate() {
            // The agent's own action wins ties: only a strictly better
            // flight replaces it.
            if f.first == own || f.ret > best_ret + 1e-9 {
                best = Some(i);
                best_ret = f.ret;
            }
        }
        match best {
            Some(i) => {
                let f = &flights[i];
                self.kept = f.path.iter().copied().collect();
                f.first
            }
            None => own,
        }
    }
}
