//! The oracle: a receding-horizon planner that knows the future slot
//! trajectory and searches action sequences for the best clipped return over
//! its horizon, then applies the first action and plans again next step.
//!
//! Sequences are structured by a *hold schedule*: the horizon is split into
//! segments of given lengths (e.g. [1, 1, 2, 4, 8, 8] steps) and one action is
//! held per segment, so the search is exhaustive over 5^segments sequences
//! that cover a long horizon with fine control early and coarse control late.
//! No single schedule is best everywhere (fine early holds suit smooth
//! curves, long lookahead suits sharp corners), so the reported oracle figure
//! per formation is the best over [`default_grid`], and the evaluation table
//! says which setting won.
//!
//! Search is a depth-first branch and bound. The bound is exact, not a
//! heuristic: the five actions' accelerations lie in the diamond
//! |ax| + |ay| <= a_max, so over tau seconds any sequence of them moves the
//! vehicle from its coasting position p + v tau by a vector in the diamond of
//! "radius" a_max tau^2 / 2. The distance to the slot can be no less than the
//! distance from s - (p + v tau) to that diamond, and the reward no more than
//! the clipped reward of that distance. (The disc of the same radius, which
//! any acceleration of norm <= a_max allows, is looser: with the diamond,
//! checked at every level, the 6 s schedule takes 0.55 of the time it took
//! with the disc, for the same plans.) A branch
//! whose accumulated reward plus this bound cannot beat the best sequence so
//! far is skipped; the result is the same as the full enumeration.
//!
//! Ties: far from the slot every sequence scores -1 per step (the reward is
//! clipped), and a planner that stops there would idle. Ties on the clipped
//! return are broken by the unclipped distance sum (the paper's raw eq. 1),
//! which never changes the primary objective and keeps the planner moving
//! towards the slot on the plateau. Both are bounded, so pruning stays exact.

use serde::Serialize;

use super::columns;
use super::{Classical, ClassicalGains, Policy, VehicleView};
use crate::core::formation::SlotTrack;
#[cfg(test)]
use crate::core::sim::Vec2;
use crate::core::sim::{self, Action, SimParams, VehicleState};

/// One point of the oracle's grid.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct OracleSetting {
    pub name: String,
    /// Segment lengths in control steps; one action is held per segment.
    /// Empty for a beam setting.
    pub holds: Vec<usize>,
    /// Beam width of the whole-episode search ([`super::beam`]); 0 for a
    /// receding-horizon hold schedule.
    pub beam: usize,
    /// For a beam: the hold schedule of the receding-horizon oracle whose
    /// rollout anchors it (empty: the classical rollout alone).
    pub anchor: Vec<usize>,
    /// For a beam: how far apart (steps) the two changes of a paired move
    /// of the local search on its plan may be ([`super::polish`]); 0, no
    /// local search.
    pub polish: usize,
}

impl OracleSetting {
    pub fn new(holds: &[usize]) -> OracleSetting {
        let steps: usize = holds.iter().sum();
        // Named by steps, not seconds: the same schedule is a different
        // horizon in seconds under another dt.
        let name = format!(
            "H{steps}[{}]",
            holds
                .iter()
                .map(|h| h.to_string())
                .collect::<Vec<_>>()
                .join("-")
        );
        OracleSetting {
            name,
            holds: holds.to_vec(),
            beam: 0,
            anchor: Vec::new(),
            polish: 0,
        }
    }

    /// The whole-episode beam search of this width, anchored on the
    /// classical rollout and on the receding-horizon oracle at `anchor`
    /// (none if empty).
    pub fn beam(width: usize, anchor: &[usize]) -> OracleSetting {
        let name = if anchor.is_empty() {
            format!("beam{width}")
        } else {
            format!("beam{width}+{}", OracleSetting::new(anchor).name)
        };
        OracleSetting {
            name,
            holds: Vec::new(),
            beam: width,
            anchor: anchor.to_vec(),
            polish: 0,
        }
    }

    /// This beam with its plan polished by local search (`reach` > 0), a
    /// setting of its own name (and so of its own cache entries).
    pub fn polished(mut self, reach: usize) -> OracleSetting {
        if self.beam > 0 && reach > 0 {
            self.polish = reach;
            self.name = format!("{}+polish{reach}", self.name);
        }
        self
    }

    /// Planning horizon in steps; a beam plans to the episode's end.
    pub fn horizon_steps(&self, p: &SimParams) -> usize {
        if self.beam > 0 {
            p.episode_steps
        } else {
            self.holds.iter().sum()
        }
    }

    /// Parses `1,1,2,4` into a setting.
    pub fn parse(s: &str) -> Result<OracleSetting, String> {
        let holds: Result<Vec<usize>, _> =
            s.split(',').map(|x| x.trim().parse::<usize>()).collect();
        match holds {
            Ok(h) if !h.is_empty() && h.len() <= 8 && h.iter().all(|&x| x >= 1) => {
                Ok(OracleSetting::new(&h))
            }
            _ => Err(format!(
                "bad oracle hold schedule `{s}`: give 1 to 8 comma-separated step counts >= 1"
            )),
        }
    }
}

/// The documented grid (config/eval.toml): horizons from 0.4 s to 6.0 s at
/// dt = 0.1 s, mostly with fine early holds, plus two coarse schedules.
/// Measured on F_test: smooth formations peak at 2.4-3.2 s, the acute star
/// at 4.6-4.8 s with fine early holds; coarse holds lose everywhere. The shortest and longest settings
/// are its edges; the evaluation prints every setting's return so one can
/// check that the edges stop helping.
pub fn default_grid() -> Vec<OracleSetting> {
    [
        &[1, 1, 2][..],
        &[1, 1, 2, 4],
        &[1, 1, 2, 4, 4],
        &[1, 1, 2, 4, 8],
        &[1, 1, 2, 4, 8, 8],
        &[2, 4, 6, 12],
        &[1, 1, 2, 4, 8, 16],
        &[1, 1, 2, 4, 8, 12, 12],
        &[1, 1, 2, 4, 6, 8, 10, 14],
        &[1, 1, 2, 4, 8, 12, 20],
        &[2, 4, 8, 10, 12, 12],
        &[1, 1, 2, 4, 8, 16, 28],
    ]
    .iter()
    .map(|h| OracleSetting::new(h))
    .collect()
}

/// A cheaper grid for quick runs and tests.
pub fn quick_grid() -> Vec<OracleSetting> {
    [&[1, 1, 2, 4][..], &[1, 1, 2, 4, 8], &[2, 4, 8, 10, 12]]
        .iter()
        .map(|h| OracleSetting::new(h))
        .collect()
}

pub struct Oracle {
    setting: OracleSetting,
    /// First action of the previous plan: tried first so the bound tightens early.
    last: Action,
    /// The previous plan, one action per step: shifted by one step it is a
    /// candidate of the next search (see [`Oracle::plan`]).
    previous: Vec<Action>,
    /// When set, the classical controller's rollout over the horizon is a
    /// candidate too.
    classical: Option<ClassicalGains>,
}

struct Search<'a> {
    track: &'a SlotTrack,
    slot: usize,
    params: &'a SimParams,
    holds: &'a [usize],
    /// Last step whose reward counts (the episode end).
    k_end: usize,
    /// Best (clipped return, raw return) found so far, compared lexicographically.
    best: (f64, f64),
    best_first: Action,
    /// The (action, steps held) path of the branch being searched.
    path: Vec<(Action, usize)>,
    /// The best plan so far, one action per step.
    best_plan: Vec<Action>,
}

impl Oracle {
    /// The pure search over the hold schedule.
    pub fn new(setting: OracleSetting) -> Oracle {
        Oracle {
            setting,
            last: Action::Idle,
            previous: Vec::new(),
            classical: None,
        }
    }

    /// The search warm-started by two candidate plans that need not fit the
    /// hold schedule: the previous plan shifted by one step (its last action
    /// held once more) and the classical controller's rollout. The search
    /// only replaces them by a strictly better plan, so every step's plan is
    /// at least as good over the horizon as carrying on with the previous
    /// one or handing over to classical; that is what keeps a
    /// receding-horizon planner from falling below the controllers it is
    /// the reference for.
    pub fn warm(setting: OracleSetting, classical: ClassicalGains) -> Oracle {
        Oracle {
            classical: Some(classical),
            ..Oracle::new(setting)
        }
    }

    /// Best planned return over the horizon from `s` at step `k`, and the
    /// first action of the plan.
    pub fn plan(
        &self,
        s: &VehicleState,
        track: &SlotTrack,
        slot: usize,
        k: usize,
        params: &SimParams,
    ) -> (Action, f64) {
        let (a, r, _) = self.plan_full(s, track, slot, k, params);
        (a, r)
    }

    fn plan_full(
        &self,
        s: &VehicleState,
        track: &SlotTrack,
        slot: usize,
        k: usize,
        params: &SimParams,
    ) -> (Action, f64, Vec<Action>) {
        let mut search = Search {
            track,
            slot,
            params,
            holds: &self.setting.holds,
            k_end: params.episode_steps,
            best: (f64::NEG_INFINITY, f64::NEG_INFINITY),
            best_first: Action::Idle,
            path: Vec::with_capacity(self.setting.holds.len()),
            best_plan: Vec::new(),
        };
        let steps = self
            .setting
            .holds
            .iter()
            .sum::<usize>()
            .min(params.episode_steps.saturating_sub(k));
        if steps > 0 && !self.previous.is_empty() {
            let mut plan: Vec<Action> = self.previous.iter().skip(1).copied().collect();
            let tail = *self.previous.last().unwrap_or(&Action::Idle);
            plan.resize(steps, tail);
            search.offer(s, k, plan);
        }
        if let (true, Some(g)) = (steps > 0, self.classical) {
            search.offer(s, k, classical_rollout(g, s, track, slot, k, steps, params));
        }
        search.run(*s, k, self.last);
        (search.best_first, search.best.0, search.best_plan)
    }
}

/// The classical controller's actions over `steps` steps from `s` at `k`.
pub(super) fn classical_rollout(
    g: ClassicalGains,
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k: usize,
    steps: usize,
    params: &SimParams,
) -> Vec<Action> {
    let c = Classical::new(g);
    let mut st = *s;
    (0..steps)
        .map(|j| {
            let view = VehicleView {
                state: &st,
                slot,
                k: k + j,
                track,
                obs: &[],
                params,
            };
            let a = Action::nearest(c.command(&view), params.a_max);
            sim::step(&mut st, a, params);
            a
        })
        .collect()
}

/// Metres added to the diamond's radius in the bound: far above the
/// rounding of distances of a few hundred metres (1e-13), far below anything
/// a plan could gain.
const BOUND_SLACK: f64 = 1e-9;

/// Distance from `q` to the square of "radius" `r` turned 45 degrees
/// ({|x| + |y| <= r}). The five actions' accelerations span that diamond
/// (their convex hull) scaled by a_max, so it holds every displacement from
/// the coasting point that any action sequence can make: a bound up to
/// 1/sqrt(2) tighter than the disc of radius r along the diagonals.
#[cfg(test)]
fn distance_to_diamond(q: Vec2, r: f64) -> f64 {
    let (x, y) = (q.x.abs(), q.y.abs());
    if x + y <= r {
        0.0
    } else if x - y >= r {
        ((x - r) * (x - r) + y * y).sqrt()
    } else if y - x >= r {
        (x * x + (y - r) * (y - r)).sqrt()
    } else {
        (x + y - r) * std::f64::consts::FRAC_1_SQRT_2
    }
}

impl Search<'_> {
    /// Takes a whole plan as the best so far if it beats the best.
    fn offer(&mut self, s: &VehicleState, k: usize, plan: Vec<Action>) {
        let mut st = *s;
        let mut r = (0.0, 0.0);
        for (j, a) in plan.iter().enumerate() {
            sim::step(&mut st, *a, self.params);
            let d = (st.pos - self.track.pos(self.slot, k + j + 1)).norm();
            r.0 += sim::reward_from_distance(d);
            r.1 -= d;
        }
        if r.0 > self.best.0 || (r.0 == self.best.0 && r.1 > self.best.1) {
            self.best = r;
            self.best_first = plan.first().copied().unwrap_or(Action::Idle);
            self.best_plan = plan;
        }
    }

    /// Upper bounds on the (clipped, raw) reward still obtainable over
    /// steps k+1 ..= k+m.
    fn bound(&self, s: &VehicleState, k: usize, m: usize) -> (f64, f64) {
        // The distances are computed a chunk at a time as vector
        // instructions, then summed in step order, so the sums are the
        // scalar loop's (`Search::bound_scalar`, in the tests) to the bit.
        const CHUNK: usize = 64;
        let (dt, half_a) = (self.params.dt, 0.5 * self.params.a_max);
        let (mut tx, mut ty, mut d) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
        let (mut ub, mut raw) = (0.0, 0.0);
        let mut j = 1;
        while j <= m {
            let n = (m + 1 - j).min(CHUNK);
            for i in 0..n {
                let t = self.track.pos(self.slot, k + j + i);
                (tx[i], ty[i]) = (t.x, t.y);
            }
            let c = columns::Coasting {
                s,
                j0: j,
                dt,
                half_a,
                slack: BOUND_SLACK,
                tx: &tx[..n],
                ty: &ty[..n],
            };
            columns::diamond_distances(&c, &mut d[..n]);
            for &d in &d[..n] {
                ub += sim::reward_from_distance(d);
                raw -= d;
            }
            j += n;
        }
        (ub, raw)
    }

    /// [`Search::bound`] one step at a time: the reference it is tested
    /// against.
    #[cfg(test)]
    fn bound_scalar(&self, s: &VehicleState, k: usize, m: usize) -> (f64, f64) {
        let dt = self.params.dt;
        let half_a = 0.5 * self.params.a_max;
        let (mut ub, mut raw) = (0.0, 0.0);
        for j in 1..=m {
            let tau = j as f64 * dt;
            let coast = s.pos + s.vel * tau;
            // A constant action ends exactly on a vertex of the diamond, so
            // the bound can equal a branch's return but for rounding; the
            // slack keeps it above, so a branch is cut only when it is
            // really behind, never on a rounding tie.
            let r = half_a * tau * tau + BOUND_SLACK;
            let d = distance_to_diamond(self.track.pos(self.slot, k + j) - coast, r);
            ub += sim::reward_from_distance(d);
            raw -= d;
        }
        (ub, raw)
    }

    /// Searches the subtree of a node whose bound has passed (the root's is
    /// checked by the caller, [`Search::run`]).
    fn descend(
        &mut self,
        level: usize,
        s: VehicleState,
        k: usize,
        acc: (f64, f64),
        first: Option<Action>,
        prefer: Action,
    ) {
        if self.is_leaf(level, k) {
            if !self.cannot_beat(acc) {
                self.best = acc;
                self.best_first = first.unwrap_or(Action::Idle);
                self.best_plan.clear();
                for &(a, h) in &self.path {
                    self.best_plan.extend(std::iter::repeat_n(a, h));
                }
            }
            return;
        }
        let hold = self.holds[level].min(self.k_end - k);
        let mut order = [prefer; 5];
        for (o, a) in order[1..]
            .iter_mut()
            .zip(Action::ALL.into_iter().filter(|a| *a != prefer))
        {
            *o = a;
        }
        // The five children's holds run side by side: five independent
        // chains of additions instead of one after the other, and one read
        // of the slot per step. Each child's arithmetic is the same as alone.
        let acc_of = order.map(|a| a.acceleration(self.params.a_max));
        let mut st = [s; 5];
        let mut r = [acc; 5];
        for j in 1..=hold {
            let slot = self.track.pos(self.slot, k + j);
            for i in 0..5 {
                sim::integrate(&mut st[i], acc_of[i], self.params.dt);
                let d = (st[i].pos - slot).norm();
                r[i].0 += sim::reward_from_distance(d);
                r[i].1 -= d;
            }
        }
        // Each child's optimistic total: its return plus its bound (with the
        // diamond the bound pays at every level, the last one included,
        // where it costs one hold's steps against the five children's
        // five), or for a leaf its return. A child is searched only if
        // that total can still beat the best plan, as it stands then.
        let kc = k + hold;
        let mut score = r;
        if !self.is_leaf(level + 1, kc) {
            let steps = self.remaining(level + 1, kc);
            for i in 0..5 {
                let (ub, raw) = self.bound(&st[i], kc, steps);
                score[i] = (r[i].0 + ub, r[i].1 + raw);
            }
        }
        for i in 0..5 {
            if self.cannot_beat(score[i]) {
                continue;
            }
            let a = order[i];
            self.path.push((a, hold));
            self.descend(level + 1, st[i], kc, r[i], Some(first.unwrap_or(a)), a);
            self.path.pop();
        }
    }

    /// Steps the hold schedule still covers from `level` at step `k`.
    fn remaining(&self, level: usize, k: usize) -> usize {
        self.holds[level..]
            .iter()
            .sum::<usize>()
            .min(self.k_end.saturating_sub(k))
    }

    /// Whether a (clipped, raw) total, as an upper bound or as a leaf's
    /// return, falls short of the best plan or only ties it.
    fn cannot_beat(&self, (c, raw): (f64, f64)) -> bool {
        c < self.best.0 || (c == self.best.0 && raw <= self.best.1)
    }

    fn is_leaf(&self, level: usize, k: usize) -> bool {
        level == self.holds.len() || self.remaining(level, k) == 0
    }

    /// The search from `s` at `k`, unless the root's bound cannot beat the
    /// candidates already offered.
    fn run(&mut self, s: VehicleState, k: usize, prefer: Action) {
        if !self.is_leaf(0, k) && self.cannot_beat(self.bound(&s, k, self.remaining(0, k))) {
            return;
        }
        self.descend(0, s, k, (0.0, 0.0), None, prefer);
    }
}

impl Policy for Oracle {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        let (a, _, plan) = self.plan_full(v.state, v.track, v.slot, v.k, v.params);
        self.last = a;
        self.previous = plan;
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::Formation;

    /// Full enumeration without pruning, for comparison.
    fn brute(s: VehicleState, tr: &SlotTrack, k: usize, holds: &[usize], p: &SimParams) -> f64 {
        if holds.is_empty() || k >= p.episode_steps {
            return 0.0;
        }
        let mut best = f64::NEG_INFINITY;
        for a in Action::ALL {
            let mut st = s;
            let mut r = 0.0;
            let h = holds[0].min(p.episode_steps - k);
            for j in 1..=h {
                sim::step(&mut st, a, p);
                r += sim::reward(st.pos, tr.pos(0, k + j));
            }
            best = best.max(r + brute(st, tr, k + h, &holds[1..], p));
        }
        best
    }

    /// One slot on a smooth closed curve, with the default parameters.
    fn smooth_track() -> (SlotTrack, SimParams) {
        let f = Formation::from_toml_str(
            "f",
            "f",
            "vehicles = 1\n[parametric]\nx = \"4*sin(0.5*t)\"\ny = \"3*cos(0.3*t)\"\n",
        )
        .unwrap();
        let p = SimParams::default();
        let tr = SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + 60);
        (tr, p)
    }

    #[test]
    fn branch_and_bound_equals_enumeration() {
        let (tr, p) = smooth_track();
        let setting = OracleSetting::new(&[1, 2, 3, 4]);
        let o = Oracle::new(setting.clone());
        for (k, pos, vel) in [
            (0, Vec2::new(3.0, -2.0), Vec2::zeros()),
            (100, Vec2::new(0.0, 0.0), Vec2::new(1.0, 1.0)),
            (395, Vec2::new(-1.0, 0.5), Vec2::new(0.0, -2.0)),
        ] {
            let s = VehicleState { pos, vel };
            let (_, got) = o.plan(&s, &tr, 0, k, &p);
            let want = brute(s, &tr, k, &setting.holds, &p);
            assert!((got - want).abs() < 1e-9, "k={k}: {got} vs {want}");
        }
        // A slot faster than the vehicle can follow, from random states near
        // and far: the clipped plateau, where the bound is loosest and ties
        // are decided by the raw distance sum.
        use rand::{Rng, SeedableRng};
        let f = Formation::from_toml_str(
            "f",
            "f",
            "vehicles = 1\n[parametric]\nx = \"12*sin(0.9*t)\"\ny = \"6*cos(1.3*t)\"\n",
        )
        .unwrap();
        let fast = SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + 60);
        let holds = [1, 1, 2, 4, 3];
        let o = Oracle::new(OracleSetting::new(&holds));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..40 {
            let k = rng.random_range(0..p.episode_steps);
            let s = VehicleState {
                pos: fast.pos(0, k)
                    + Vec2::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)),
                vel: Vec2::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)),
            };
            let (_, got) = o.plan(&s, &fast, 0, k, &p);
            let want = brute(s, &fast, k, &holds, &p);
            assert!((got - want).abs() < 1e-9, "k={k}: {got} vs {want}");
        }
    }

    #[test]
    fn a_warm_started_plan_is_never_worse_than_its_candidates_or_the_search() {
        let (tr, p) = smooth_track();
        let setting = OracleSetting::new(&[1, 2, 3, 4]);
        let g = ClassicalGains::default();
        let mut warm = Oracle::warm(setting.clone(), g);
        let mut s = VehicleState::at_rest(Vec2::new(2.0, -1.0));
        let mut better = 0;
        for k in 0..150 {
            let (a, got, plan) = warm.plan_full(&s, &tr, 0, k, &p);
            let search = brute(s, &tr, k, &setting.holds, &p);
            let steps = setting.horizon_steps(&p);
            let classical = classical_rollout(g, &s, &tr, 0, k, steps, &p);
            let mut st = s;
            let mut rc = 0.0;
            for (j, b) in classical.iter().enumerate() {
                sim::step(&mut st, *b, &p);
                rc += sim::reward(st.pos, tr.pos(0, k + j + 1));
            }
            assert!(
                got >= search - 1e-9 && got >= rc - 1e-9,
                "k={k}: {got} < {search} or {rc}"
            );
            assert_eq!(plan.len(), steps);
            assert_eq!(plan[0], a);
            better += usize::from(got > search + 1e-9);
            warm.last = a;
            warm.previous = plan;
            sim::step(&mut s, a, &p);
        }
        // The candidates are not decoration: they win somewhere.
        assert!(better > 0);
    }

    #[test]
    fn oracle_reaches_a_fixed_point_and_stays() {
        let f = Formation::from_toml_str(
            "f",
            "f",
            "vehicles = 1\n[parametric]\nx = \"5\"\ny = \"-3\"\n",
        )
        .unwrap();
        let p = SimParams::default();
        let tr = SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + 60);
        let mut o = Oracle::new(OracleSetting::new(&[1, 1, 2, 4, 8]));
        let mut s = VehicleState::at_rest(Vec2::zeros());
        let obs = [];
        for k in 0..200 {
            let v = VehicleView {
                state: &s,
                slot: 0,
                k,
                track: &tr,
                obs: &obs,
                params: &p,
            };
            let a = o.act(&v);
            sim::step(&mut s, a, &p);
        }
        assert!((s.pos - Vec2::new(5.0, -3.0)).norm() < 0.3, "{:?}", s.pos);
    }

    #[test]
    fn the_vector_bound_is_the_scalar_bound_to_the_bit() {
        use rand::Rng;
        let (tr, p) = smooth_track();
        let search = Search {
            track: &tr,
            slot: 0,
            params: &p,
            holds: &[1, 2, 4],
            k_end: p.episode_steps,
            best: (f64::NEG_INFINITY, f64::NEG_INFINITY),
            best_first: Action::Idle,
            path: Vec::new(),
            best_plan: Vec::new(),
        };
        let mut rng = crate::core::rng::stream(9, "oracle-bound", 0);
        let odd = [f64::NAN, f64::INFINITY, 1e300, -0.0, 0.0];
        for i in 0..400 {
            let mut x = [0.0; 4];
            for v in &mut x {
                *v = rng.random_range(-20.0..20.0);
            }
            // Near the slot (inside the diamond), on its corners and edges,
            // far off, and the odd values.
            let scale = [0.01, 0.3, 1.0, 10.0][i % 4];
            let mut st = VehicleState {
                pos: tr.pos(0, 40) + Vec2::new(x[0], x[1]) * scale,
                vel: Vec2::new(x[2], x[3]) / 5.0,
            };
            if i % 53 == 0 {
                st.vel.x = odd[(i / 53) % odd.len()];
            }
            let k = rng.random_range(0..p.episode_steps);
            // Chunks of 64 and their tails; beyond the track's end too.
            for m in [1, 7, 63, 64, 65, 130, 250] {
                let (a, b) = (search.bound(&st, k, m), search.bound_scalar(&st, k, m));
                assert_eq!(
                    (a.0.to_bits(), a.1.to_bits()),
                    (b.0.to_bits(), b.1.to_bits()),
                    "{st:?} k {k} m {m}"
                );
            }
        }
    }

    #[test]
    fn the_diamond_holds_every_action_sequence() {
        // Every reachable point lies in the diamond about the coasting point
        // (the bound is valid), and the diamond's distance is the smallest
        // over its boundary (the bound is what it says).
        use rand::{Rng, SeedableRng};
        let p = SimParams::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let s0 = VehicleState {
                pos: Vec2::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)),
                vel: Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)),
            };
            let mut st = s0;
            for j in 1..=60 {
                sim::step(&mut st, Action::ALL[rng.random_range(0..5)], &p);
                let tau = j as f64 * p.dt;
                let coast = s0.pos + s0.vel * tau;
                let r = 0.5 * p.a_max * tau * tau;
                assert!(distance_to_diamond(st.pos - coast, r) < 1e-9);
                let q = Vec2::new(rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
                assert!(distance_to_diamond(q - coast, r) <= (q - st.pos).norm() + 1e-9);
            }
        }
        for q in [
            Vec2::new(3.0, 0.5),
            Vec2::new(-1.0, 2.5),
            Vec2::new(0.2, -4.0),
        ] {
            let r = 1.5;
            let edge = (0..40_000)
                .map(|i| {
                    let t = i as f64 / 10_000.0;
                    let (u, v) = (t % 1.0, (t as usize) % 4);
                    let e = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)];
                    let (a, b) = (e[v], e[(v + 1) % 4]);
                    let pt = Vec2::new(a.0 + u * (b.0 - a.0), a.1 + u * (b.1 - a.1)) * r;
                    (q - pt).norm()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((distance_to_diamond(q, r) - edge).abs() < 1e-3, "{q:?}");
        }
        assert_eq!(distance_to_diamond(Vec2::new(0.5, -0.5), 1.5), 0.0);
    }

    #[test]
    fn parse_settings() {
        let p = SimParams::default();
        assert_eq!(OracleSetting::parse("1,1,2").unwrap().horizon_steps(&p), 4);
        assert_eq!(OracleSetting::beam(64, &[]).horizon_steps(&p), 400);
        assert!(OracleSetting::parse("0,1").is_err());
        assert!(OracleSetting::parse("").is_err());
        assert!(OracleSetting::parse("1,1,1,1,1,1,1,1,1").is_err());
    }
}
