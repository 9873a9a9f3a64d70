//! The agent improved at decision time by rollouts of itself (the rollout
//! algorithm: Bertsekas, Tsitsiklis and Wu, J. Heuristics 1997; Tesauro and
//! Galperin, NIPS 1996). At each step a vehicle takes each candidate first
//! action, flies its own greedy policy from there to the end of the
//! episode (or for a fixed horizon) against its own slot's known future,
//! and takes the candidate whose flight scores best. A vehicle's dynamics
//! are deterministic and its reward depends on its own path only, so every
//! rollout is exact.
//!
//! The agent's own action is always a candidate, and the flight chosen at
//! one step is, from the next step on, the agent's own flight from where
//! the vehicle then is (its return is kept, not flown again; with a fixed
//! horizon it is flown one step further). So with rollouts to the end of
//! the episode the return promised at each step never falls, and the
//! vehicle's episode return is at least the greedy agent's (the rollout
//! algorithm's cost improvement); a fixed horizon keeps no such promise.
//! On a tie the agent's own action is kept. The other candidates are the
//! next best actions by the agent's summed Q values: `candidates` 5 tries
//! every action, 2 one more than the agent's own. Each other candidate is
//! also flown held for a few steps (`holds`) before the agent takes over:
//! after a one-step deviation the agent steers straight back, so a longer
//! turn, which a slot it cannot follow may need, is never tried otherwise.
//!
//! Every vehicle of a swarm is at the same step, so their flights all have
//! the same length and are flown side by side, one row each of one forward
//! pass per step ([`RolloutSwarm`]). A row's result depends on that row
//! alone (see [`AgentBatch`]), so this changes how fast the vehicles
//! decide, never what: each still flies only its own slot and state.
//!
//! It reads the true state, as the baselines do: a rollout must start where
//! the vehicle is (with localization that is the agent's own reading).
//! What a vehicle's future looks like to it is a [`Course`]: an episode's
//! slot track in `eval`, the slot's target function in the SITL.

use std::collections::VecDeque;
use std::sync::Arc;

use crate::core::formation::SlotTrack;
use crate::core::policy::{Policy, SwarmPolicy, VehicleView};
use crate::core::sensors::ObsSpec;
use crate::core::sim::{self, Action, SimParams, Vec2, VehicleState};
use crate::learn::dqn::QNet;
use crate::learn::{AgentBatch, AgentPolicy};

/// How far and how wide a rollout agent looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rollout {
    /// Steps flown after each candidate (capped at the episode's end).
    pub horizon: usize,
    /// Candidate first actions, the agent's own included (1 to 5).
    pub candidates: usize,
    /// A vehicle stops trying other first actions while its own flight
    /// keeps it within this many metres of its slot on average for the
    /// rest of the episode (its return then lies within this much per step
    /// of the best any flight can have); 0, it always tries them.
    pub within: f64,
    /// Held candidates beside them: for each nonzero entry L, every other
    /// candidate first action is also flown held for L steps before the
    /// agent decides again (a turn the agent's one-step deviations cannot
    /// reach, since it steers back at once).
    pub holds: [u16; 3],
}

/// The hold times, s, that `eval`'s rollout agents (`--rollout-holds`) and
/// the SITL's (`--rollout-horizon`) try unless told otherwise.
pub const DEFAULT_HOLDS_S: [f64; 2] = [0.5, 1.5];

/// How far the agents' rollouts fly unless told otherwise, s, in `eval`
/// and the SITL alike (a mission has no episode end to fly to).
pub const DEFAULT_HORIZON_S: f64 = 10.0;

impl Rollout {
    /// Hold times in seconds (0: none) as control steps of `dt`: at most
    /// three, each of two steps or more and at most 600.
    pub fn holds_of(seconds: &[f64], dt: f64) -> Result<[u16; 3], String> {
        let mut holds = [0u16; 3];
        if seconds.len() > holds.len() {
            return Err(format!(
                "at most {} hold times, {} given",
                holds.len(),
                seconds.len()
            ));
        }
        for (slot, &s) in holds.iter_mut().zip(seconds) {
            if s == 0.0 {
                continue;
            }
            let steps = (s / dt).round();
            if !(s.is_finite() && (2.0..=600.0).contains(&steps)) {
                return Err(format!(
                    "{s}: a hold is 0 (none) or a number of seconds from two control steps ({} s) to {} s",
                    2.0 * dt,
                    600.0 * dt
                ));
            }
            *slot = steps as u16;
        }
        Ok(holds)
    }

    /// How tables name it.
    pub fn label(&self) -> String {
        let far = if self.horizon == usize::MAX {
            "to the end".to_string()
        } else {
            format!("{} steps", self.horizon)
        };
        let holds: Vec<String> = (self.holds.iter().filter(|&&l| l > 1))
            .map(|l| l.to_string())
            .collect();
        let far = if holds.is_empty() {
            far
        } else {
            format!("{far}, held {}", holds.join("+"))
        };
        if self.within > 0.0 {
            format!(
                "@rollout ({} of 5, {far}, within {} m)",
                self.candidates, self.within
            )
        } else {
            format!("@rollout ({} of 5, {far})", self.candidates)
        }
    }
}

/// One vehicle's future as its rollouts see it, `m` control steps from the
/// decision (m = 0 is now).
pub trait Course {
    /// The agent's state vector m steps from now with the vehicle in `s`.
    fn observe(&self, spec: &ObsSpec, s: &VehicleState, m: usize, out: &mut [f32]);
    /// Where the slot is m steps from now (the reward's reference).
    fn slot(&self, m: usize) -> Vec2;
}

/// An episode's slot track from step `k` on.
pub struct TrackCourse<'a> {
    pub track: &'a SlotTrack,
    pub slot: usize,
    pub k: usize,
}

impl Course for TrackCourse<'_> {
    fn observe(&self, spec: &ObsSpec, s: &VehicleState, m: usize, out: &mut [f32]) {
        spec.observe(s, self.track, self.slot, self.k + m, out);
    }
    fn slot(&self, m: usize) -> Vec2 {
        self.track.pos(self.slot, self.k + m)
    }
}

/// What one vehicle decides from.
pub struct Decision<'a> {
    /// Which vehicle: its agent and its kept flight.
    pub id: usize,
    /// The control step now (any count that rises by one per step).
    pub k: usize,
    /// What the vehicle's course is: a kept flight is used only on the
    /// course it was flown on.
    pub course_key: u64,
    pub state: &'a VehicleState,
    /// The agent's state vector now.
    pub obs: &'a [f32],
    pub course: &'a dyn Course,
    /// The control period and action size.
    pub params: &'a SimParams,
    /// Control steps left to the episode's end (usize::MAX: no end).
    pub left: usize,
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

/// What one vehicle's rollout agent carries from step to step.
struct Vehicle {
    own: AgentPolicy,
    /// The rest of the flight chosen a step ago, nearest step first.
    kept: VecDeque<Waypoint>,
    /// Where that flight ends, and the course it was flown on.
    last: VehicleState,
    course_key: u64,
}

/// One candidate's flight: whose it is, its first action, its return, its
/// steps after the first and where it ends.
struct Flight {
    decision: usize,
    first: Action,
    ret: f64,
    path: Vec<Waypoint>,
    last: VehicleState,
}

/// Rollout agents for a whole swarm, one per vehicle, their flights flown
/// in one batch per step.
pub struct RolloutSwarm {
    nets: Vec<Arc<QNet>>,
    vehicles: Vec<Vehicle>,
    batch: AgentBatch,
    spec: ObsSpec,
    cfg: Rollout,
    /// Flights begun so far (what the rollouts cost), and decisions made.
    flown: usize,
    decided: usize,
}

impl RolloutSwarm {
    pub fn new(nets: Vec<Arc<QNet>>, spec: &ObsSpec, cfg: Rollout) -> RolloutSwarm {
        RolloutSwarm {
            batch: AgentBatch::ensemble(nets.clone(), spec),
            nets,
            vehicles: Vec::new(),
            spec: spec.clone(),
            cfg,
            flown: 0,
            decided: 0,
        }
    }

    /// How many flights the swarm has begun so far.
    pub fn flights_flown(&self) -> usize {
        self.flown
    }

    /// How many decisions the swarm has made so far (one per vehicle and
    /// step).
    pub fn decisions(&self) -> usize {
        self.decided
    }

    /// The settings it decides with.
    pub fn settings(&self) -> Rollout {
        self.cfg
    }

    /// The other candidates' first actions, by falling summed Q (ties in
    /// action order).
    fn others(&mut self, id: usize, obs: &[f32], own: Action) -> Vec<Action> {
        let q = self.vehicles[id].own.q_values(obs);
        let mut rest: Vec<Action> = Action::ALL.into_iter().filter(|&a| a != own).collect();
        rest.sort_by(|a, b| q[b.index()].total_cmp(&q[a.index()]));
        rest.truncate(self.cfg.candidates.clamp(1, Action::COUNT) - 1);
        rest
    }

    /// Flies every (decision, first action, steps it is held) for `h`
    /// steps, each vehicle's agent deciding after the hold, all of them in
    /// one batch per step.
    fn fly(
        &mut self,
        ds: &[Decision<'_>],
        firsts: &[(usize, Action, usize)],
        h: usize,
    ) -> Vec<Flight> {
        self.flown += firsts.len();
        let mut fl: Vec<Flight> = Vec::with_capacity(firsts.len());
        for &(n, a, _) in firsts {
            let d = &ds[n];
            let mut s = *d.state;
            sim::step(&mut s, a, d.params);
            fl.push(Flight {
                decision: n,
                first: a,
                ret: sim::reward(s.pos, d.course.slot(1)),
                path: Vec::with_capacity(h),
                last: s,
            });
        }
        for t in 1..h {
            self.batch.clear();
            for f in &fl {
                let d = &ds[f.decision];
                d.course
                    .observe(&self.spec, &f.last, t, self.batch.next_row());
            }
            self.batch.decide();
            for (row, (f, &(_, first, hold))) in fl.iter_mut().zip(firsts).enumerate() {
                let d = &ds[f.decision];
                let a = if t < hold {
                    first
                } else {
                    self.batch.action(row)
                };
                let at = f.last;
                sim::step(&mut f.last, a, d.params);
                let r = sim::reward(f.last.pos, d.course.slot(t + 1));
                f.ret += r;
                // The reward for now; made the return from here on below.
                f.path.push(Waypoint {
                    k: d.k + t,
                    end: d.k + h,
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

    /// Flies the kept flights of `ds[n]` for `(n, _)` in `ext` one step
    /// further (a fixed horizon moves on by a step each step), in one batch;
    /// returns each one's return from now to its new end.
    fn extend(&mut self, ds: &[Decision<'_>], ext: &[usize]) -> Vec<f64> {
        self.batch.clear();
        for &n in ext {
            let d = &ds[n];
            let v = &self.vehicles[d.id];
            let m = v.kept.back().map_or(0, |w| w.end - d.k);
            d.course
                .observe(&self.spec, &v.last, m, self.batch.next_row());
        }
        self.batch.decide();
        let mut out = Vec::with_capacity(ext.len());
        for (row, &n) in ext.iter().enumerate() {
            let d = &ds[n];
            let a = self.batch.action(row);
            let v = &mut self.vehicles[d.id];
            let end = v.kept.back().map_or(d.k, |w| w.end);
            let at = v.last;
            sim::step(&mut v.last, a, d.params);
            let r = sim::reward(v.last.pos, d.course.slot(end - d.k + 1));
            for w in v.kept.iter_mut() {
                w.end = end + 1;
                w.tail += r;
            }
            v.kept.push_back(Waypoint {
                k: end,
                end: end + 1,
                state: at,
                action: a,
                tail: r,
            });
            out.push(v.kept.front().map_or(r, |w| w.tail));
        }
        out
    }

    /// Flies every (decision, first action, length, hold), flights of one
    /// length together (in a swarm that is all of them: every vehicle is
    /// at the same step).
    fn fly_all(
        &mut self,
        ds: &[Decision<'_>],
        firsts: &[(usize, Action, usize, usize)],
    ) -> Vec<Flight> {
        let mut lengths: Vec<usize> = firsts.iter().map(|f| f.2).collect();
        lengths.sort_unstable();
        lengths.dedup();
        let mut flights = Vec::with_capacity(firsts.len());
        for h in lengths {
            let these: Vec<(usize, Action, usize)> = firsts
                .iter()
                .filter(|f| f.2 == h)
                .map(|f| (f.0, f.1, f.3))
                .collect();
            flights.extend(self.fly(ds, &these, h));
        }
        flights
    }

    /// Each decision's action into `out` (one per decision, in order).
    pub fn decide(&mut self, ds: &[Decision<'_>], out: &mut [Action]) {
        self.decided += ds.len();
        let top = ds.iter().map(|d| d.id + 1).max().unwrap_or(0);
        while self.vehicles.len() < top {
            self.vehicles.push(Vehicle {
                own: AgentPolicy::ensemble(self.nets.clone(), &self.spec),
                kept: VecDeque::new(),
                last: VehicleState::at_rest(Vec2::zeros()),
                course_key: 0,
            });
        }
        // Each vehicle's own action, and the first action and return of the
        // rest of the flight chosen a step ago, if the vehicle is where that
        // flight put it, on the same course, and it ends where a new flight
        // would (or a step short, with a fixed horizon). That flight is
        // the agent's own from here on unless it is in a hold, and a
        // candidate either way, so the return promised never falls.
        let mut own = Vec::with_capacity(ds.len());
        let mut kept: Vec<Option<f64>> = Vec::with_capacity(ds.len());
        let mut kept_first: Vec<Option<Action>> = Vec::with_capacity(ds.len());
        let mut ext = Vec::new();
        let mut hs = Vec::with_capacity(ds.len());
        for (n, d) in ds.iter().enumerate() {
            let a = self.vehicles[d.id].own.decide(d.obs);
            let h = self.cfg.horizon.min(d.left);
            let v = &mut self.vehicles[d.id];
            let same = v.course_key == d.course_key;
            let mut first = None;
            let k = match v.kept.pop_front() {
                Some(w) if same && w.k == d.k && w.state == *d.state => {
                    first = Some(w.action);
                    if w.end == d.k + h {
                        Some(w.tail)
                    } else if w.end + 1 == d.k + h && h >= 2 {
                        ext.push(n);
                        // The return so far; the extension adds its step.
                        v.kept.push_front(w);
                        Some(f64::NAN)
                    } else {
                        v.kept.clear();
                        None
                    }
                }
                _ => {
                    v.kept.clear();
                    None
                }
            };
            own.push(a);
            kept_first.push(k.and(first));
            kept.push(k);
            hs.push(h);
            out[n] = k.and(first).unwrap_or(a);
        }
        if !ext.is_empty() {
            for (n, ret) in ext.clone().into_iter().zip(self.extend(ds, &ext)) {
                // The front waypoint is now (it is dropped: the rest is
                // the flight from the next step on).
                let v = &mut self.vehicles[ds[n].id];
                v.kept.pop_front();
                kept[n] = Some(ret);
            }
        }
        let mut firsts: Vec<(usize, Action, usize, usize)> = Vec::new();
        for (n, d) in ds.iter().enumerate() {
            let h = hs[n];
            if h < 2 || self.cfg.candidates < 2 {
                continue;
            }
            // Every step's reward is at most 1, so a kept flight this close
            // to h leaves at most `within` per step for any other to gain.
            let k = kept[n];
            if k.is_some_and(|t| self.cfg.within > 0.0 && t >= h as f64 * (1.0 - self.cfg.within)) {
                continue;
            }
            // The agent's own flight is flown beside the others unless it
            // was kept.
            if kept_first[n] != Some(own[n]) {
                firsts.push((n, own[n], h, 1));
            }
            for b in self.others(d.id, d.obs, own[n]) {
                firsts.push((n, b, h, 1));
                for &l in self.cfg.holds.iter().filter(|&&l| l > 1) {
                    firsts.push((n, b, h, usize::from(l)));
                }
            }
        }
        let flights = self.fly_all(ds, &firsts);
        let mut best: Vec<(Option<usize>, f64)> = kept
            .iter()
            .map(|k| (None, k.unwrap_or(f64::NEG_INFINITY)))
            .collect();
        for (j, f) in flights.iter().enumerate() {
            let (b, ret) = &mut best[f.decision];
            // The agent's own action wins ties: only a strictly better
            // flight replaces it (held flights are of the others only).
            let mine = f.first == own[f.decision];
            if (mine && f.ret >= *ret - 1e-9) || f.ret > *ret + 1e-9 {
                *b = Some(j);
                *ret = f.ret;
            }
        }
        for (n, (b, _)) in best.into_iter().enumerate() {
            let v = &mut self.vehicles[ds[n].id];
            v.course_key = ds[n].course_key;
            if let Some(j) = b {
                let f = &flights[j];
                v.kept = f.path.iter().copied().collect();
                v.last = f.last;
                out[n] = f.first;
            }
        }
    }
}

impl SwarmPolicy for RolloutSwarm {
    fn act_all(&mut self, views: &[VehicleView<'_>], out: &mut [Action]) {
        let courses: Vec<TrackCourse<'_>> = views
            .iter()
            .map(|v| TrackCourse {
                track: v.track,
                slot: v.slot,
                k: v.k,
            })
            .collect();
        let ds: Vec<Decision<'_>> = views
            .iter()
            .zip(&courses)
            .enumerate()
            .map(|(i, (v, c))| Decision {
                id: i,
                k: v.k,
                course_key: 0,
                state: v.state,
                obs: v.obs,
                course: c,
                params: v.params,
                left: v.params.episode_steps.saturating_sub(v.k),
            })
            .collect();
        self.decide(&ds, out);
    }
}

/// One vehicle's rollout agent on its own (a swarm of one).
pub struct RolloutPolicy(RolloutSwarm);

impl RolloutPolicy {
    pub fn new(nets: Vec<Arc<QNet>>, spec: &ObsSpec, cfg: Rollout) -> RolloutPolicy {
        RolloutPolicy(RolloutSwarm::new(nets, spec, cfg))
    }
}

impl Policy for RolloutPolicy {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        let mut a = [Action::Idle];
        self.0.act_all(std::slice::from_ref(v), &mut a);
        a[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::{Formation, SlotTrack};
    use crate::core::sensors::SensorKind;
    use crate::core::sim::{SimParams, Vec2};

    /// Flies one vehicle on a slow ring (0.8 m/s, well within reach) from
    /// 1 m off its slot; returns its return and the swarm's flights.
    fn fly(within: Option<f64>) -> (f64, usize) {
        let m = crate::learn::shipped_model(SensorKind::Localization).unwrap();
        let text = "vehicles = 1\n[parametric]\nx = \"8*cos(0.1*t)\"\ny = \"8*sin(0.1*t)\"\n";
        let f = Formation::from_toml_str("r.toml", "r", text).unwrap();
        let p = SimParams {
            episode_steps: 150,
            ..SimParams::default()
        };
        let extra = m.info.obs.preview.iter().copied().max().unwrap_or(0) + 2;
        let track = SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + extra);
        let spec = &m.info.obs;
        let mut greedy = AgentPolicy::of_model(&m);
        let mut swarm = within.map(|w| {
            let cfg = Rollout {
                horizon: usize::MAX,
                candidates: 2,
                within: w,
                holds: [0; 3],
            };
            RolloutSwarm::new(m.nets(), spec, cfg)
        });
        let mut st = VehicleState::at_rest(Vec2::new(9.0, 0.0));
        let mut obs = vec![0.0f32; spec.dim()];
        let mut ret = 0.0;
        for k in 0..p.episode_steps {
            spec.observe(&st, &track, 0, k, &mut obs);
            let view = VehicleView {
                state: &st,
                slot: 0,
                k,
                track: &track,
                obs: &obs,
                params: &p,
            };
            let a = match swarm.as_mut() {
                Some(sw) => {
                    let mut a = [Action::Idle];
                    sw.act_all(std::slice::from_ref(&view), &mut a);
                    a[0]
                }
                None => greedy.decide(&obs),
            };
            sim::step(&mut st, a, &p);
            ret += sim::reward(st.pos, track.pos(0, k + 1));
        }
        (ret, swarm.map_or(0, |s| s.flights_flown()))
    }

    #[test]
    fn stopping_within_a_distance_flies_fewer_flights_and_keeps_the_promise() {
        let (greedy, _) = fly(None);
        let (all, flown_all) = fly(Some(0.0));
        let (near, flown_near) = fly(Some(0.05));
        assert!(
            all >= greedy - 1e-9 && near >= greedy - 1e-9,
            "{all} {near} < {greedy}"
        );
        // Once the vehicle holds its slot, its own flight is within 5 cm
        // on average and the other candidate is no longer flown.
        assert!(
            flown_near < flown_all / 2,
            "{flown_near} flights within 0.05 m, {flown_all} without"
        );
    }
}
