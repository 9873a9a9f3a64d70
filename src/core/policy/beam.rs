//! The whole-episode oracle: a beam search over the episode's action
//! sequences, planned once from the first state it sees and then flown open
//! loop.
//!
//! Why it exists: the receding-horizon [`super::Oracle`] sees at most 6 s
//! ahead and re-plans greedily, so on formations faster than the vehicle can
//! follow (where the best one can do is cut across, wait for the slot, or
//! give up a stretch to be ahead later) a policy that has learned the
//! episode's long run can beat it. The dynamics are deterministic and one
//! vehicle's reward depends only on its own path, so the episode is one
//! deterministic control problem per vehicle, and an open-loop plan is as
//! good as any feedback law.
//!
//! The search: keep at most `width` states per step. Each is expanded by the
//! five actions. Reachable velocities lie on a lattice of a_max dt, so
//! states with the same velocity in the same [`MERGE_POS`] square keep only
//! the best return so far: the beam holds one path per (place, velocity)
//! instead of many near-copies of one path. The survivors are ranked by their
//! return so far plus the exact optimistic bound of the receding-horizon
//! oracle over the next [`LOOKAHEAD`] steps, with the raw distance sum as
//! the tie-break on the clipped plateau.
//!
//! One guarantee is structural, not heuristic: the classical controller's
//! rollout is an anchor that is never merged away or cut, so the plan's
//! return is at least the classical controller's on every episode. Beyond
//! that the beam is a search, not a proof; `eval` keeps the best of this and
//! the receding-horizon grid per formation, so adding it can only raise the
//! reference.

use rustc_hash::FxHashMap;

use super::columns::{self, Sample, States};
use super::oracle::classical_rollout;
use super::{ClassicalGains, Oracle, OracleSetting, Policy, VehicleView};
use crate::core::formation::SlotTrack;
use crate::core::sim::{self, Action, SimParams, VehicleState};

/// Steps ahead over which a state's optimistic bound is summed (3 s at the
/// default dt): long enough to tell a state heading into a corner from one
/// that turns early, short enough to cost less than the expansion (60 and
/// 100 steps rank the same on validation). Ranking by a short classical
/// rollout instead (an achievable value rather than a bound) was tried and
/// lost on every validation formation tried.
pub const LOOKAHEAD: usize = 30;
/// The bound is sampled every this many steps and scaled back, a quarter of
/// the cost for a ranking that hardly changes.
const LOOKAHEAD_STRIDE: usize = 3;
/// States in one square of this side (m) with the same velocity count as
/// one. Measured on validation formations (generator seed 3000): merging
/// only near-identical states (0.005-0.02 m) fills the beam with copies of
/// one path and loses to the receding-horizon oracle on smooth curves by
/// 40-50 return; cells of 0.5-2 m keep one best path per place and beat it;
/// merging velocities too (0.4 m/s) loses everything again.
pub const MERGE_POS: f64 = 1.0;

#[derive(Clone, Copy)]
struct Node {
    st: VehicleState,
    /// (clipped return, raw return) so far, compared lexicographically.
    ret: (f64, f64),
    parent: u32,
    action: Action,
    /// Bit i: this node lies on anchor plan i.
    anchor: u8,
    score: (f64, f64),
}

fn better(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 > b.0 || (a.0 == b.0 && a.1 > b.1)
}

/// What the beam search is: its width and its anchors' settings.
#[derive(Debug, Clone)]
pub struct BeamSearch {
    pub width: usize,
    pub gains: ClassicalGains,
    /// The receding-horizon setting whose rollout is an anchor, if any.
    pub receding: Option<OracleSetting>,
    /// The reach of the local search run on the plan found
    /// ([`super::polish`]); 0, none.
    pub polish: usize,
}

/// The receding-horizon oracle's actions from `s` at `k0` to the episode's end.
fn receding_rollout(
    setting: &OracleSetting,
    gains: ClassicalGains,
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k0: usize,
    params: &SimParams,
) -> Vec<Action> {
    let mut o = Oracle::warm(setting.clone(), gains);
    let mut st = *s;
    (k0..params.episode_steps)
        .map(|k| {
            let v = VehicleView {
                state: &st,
                slot,
                k,
                track,
                obs: &[],
                params,
            };
            let a = o.act(&v);
            sim::step(&mut st, a, params);
            a
        })
        .collect()
}

/// The best action sequence found from `s` at step `k0` to the episode's
/// end, and its clipped return. The anchors are the classical controller's
/// rollout and, when `receding` is given, the receding-horizon oracle's at
/// that setting: the result is never worse than either.
pub fn plan_episode(
    search: &BeamSearch,
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k0: usize,
    params: &SimParams,
) -> (Vec<Action>, f64) {
    let gains = search.gains;
    let n = params.episode_steps.saturating_sub(k0);
    let mut anchors = vec![classical_rollout(gains, s, track, slot, k0, n, params)];
    if let Some(setting) = &search.receding {
        anchors.push(receding_rollout(setting, gains, s, track, slot, k0, params));
    }
    let width = search.width.max(anchors.len());
    let all = (1u8 << anchors.len()) - 1;
    let mut beam = vec![Node {
        st: *s,
        ret: (0.0, 0.0),
        parent: 0,
        action: Action::Idle,
        anchor: all,
        score: (0.0, 0.0),
    }];
    let mut layers: Vec<Vec<(u32, Action)>> = Vec::with_capacity(n);
    let mut cand: Vec<Node> = Vec::with_capacity(5 * width);
    let mut seen: FxHashMap<(i64, i64, i64, i64), usize> = FxHashMap::default();
    let mut work = Work::default();
    let acc = Action::ALL.map(|a| a.acceleration(params.a_max));
    let cell = (MERGE_POS, params.a_max * params.dt);
    for j in 0..n {
        let k = k0 + j + 1;
        let target = track.pos(slot, k);
        cand.clear();
        seen.clear();
        work.from.clear();
        for node in &beam {
            work.from.push(&node.st, node.ret);
        }
        columns::expand(&work.from, &acc, params.dt, target, cell, &mut work.to);
        for (i, node) in beam.iter().enumerate() {
            for (a, to) in Action::ALL.into_iter().zip(&work.to) {
                let st = to.state(i);
                let c = Node {
                    st,
                    ret: to.ret(i),
                    parent: i as u32,
                    action: a,
                    anchor: (0..anchors.len())
                        .filter(|&b| node.anchor & (1 << b) != 0 && anchors[b][j] == a)
                        .fold(0, |m, b| m | (1 << b)),
                    score: (0.0, 0.0),
                };
                if c.anchor != 0 {
                    cand.push(c);
                    continue;
                }
                match seen.entry(to.key(i)) {
                    std::collections::hash_map::Entry::Occupied(e) => {
                        let old = &mut cand[*e.get()];
                        if old.anchor == 0 && better(c.ret, old.ret) {
                            *old = c;
                        }
                    }
                    std::collections::hash_map::Entry::Vacant(e) => {
                        e.insert(cand.len());
                        cand.push(c);
                    }
                }
            }
        }
        let ahead = LOOKAHEAD.min(params.episode_steps - k);
        work.score(&mut cand, track, slot, k, ahead, params);
        keep_best(&mut cand, width);
        layers.push(cand.iter().map(|c| (c.parent, c.action)).collect());
        std::mem::swap(&mut beam, &mut cand);
    }
    let Some((mut idx, best)) = beam
        .iter()
        .enumerate()
        .max_by(|(_, a), (_, b)| {
            a.ret
                .0
                .total_cmp(&b.ret.0)
                .then(a.ret.1.total_cmp(&b.ret.1))
        })
        .map(|(i, b)| (i, b.ret.0))
    else {
        return (Vec::new(), 0.0);
    };
    let mut plan = vec![Action::Idle; layers.len()];
    for (j, layer) in layers.iter().enumerate().rev() {
        let (parent, a) = layer[idx];
        plan[j] = a;
        idx = parent as usize;
    }
    if search.polish > 0 {
        let ret = super::polish::polish(&mut plan, s, track, slot, k0, params, search.polish);
        return (plan, ret);
    }
    (plan, best)
}

/// Cuts `cand` to the `width` best by score, anchors always kept.
fn keep_best(cand: &mut Vec<Node>, width: usize) {
    if cand.len() <= width {
        return;
    }
    // Anchors survive whatever their rank: pull them out, keep the
    // best of the rest, put them back.
    let mut kept = Vec::new();
    let mut i = 0;
    while i < cand.len() {
        if cand[i].anchor != 0 {
            kept.push(cand.swap_remove(i));
        } else {
            i += 1;
        }
    }
    let keep = width - kept.len();
    if keep > 0 && cand.len() > keep {
        cand.select_nth_unstable_by(keep - 1, |a, b| {
            b.score
                .0
                .total_cmp(&a.score.0)
                .then(b.score.1.total_cmp(&a.score.1))
        });
    }
    cand.truncate(keep);
    cand.extend(kept);
}

/// Optimistic (clipped, raw) reward over steps k+1 ..= k+m, sampled every
/// [`LOOKAHEAD_STRIDE`] steps: any acceleration within a_max moves the
/// vehicle at most a_max tau^2 / 2 from where it would coast. One state at
/// a time: the reference `Work::score` is tested against.
#[cfg(test)]
fn bound(
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k: usize,
    m: usize,
    p: &SimParams,
) -> (f64, f64) {
    let half_a = 0.5 * p.a_max;
    let (mut ub, mut raw) = (0.0, 0.0);
    let (mut prev, mut j) = (0, LOOKAHEAD_STRIDE.min(m));
    while j > prev {
        let tau = j as f64 * p.dt;
        let d =
            ((s.pos + s.vel * tau - track.pos(slot, k + j)).norm() - half_a * tau * tau).max(0.0);
        // Each sample stands for the steps since the previous one.
        let w = (j - prev) as f64;
        ub += w * sim::reward_from_distance(d);
        raw -= w * d;
        prev = j;
        j = (j + LOOKAHEAD_STRIDE).min(m);
    }
    (ub, raw)
}

/// The search's columns, kept between steps so that no step allocates.
#[derive(Default)]
struct Work {
    from: States,
    to: [States; 5],
    cand: States,
    samples: Vec<Sample>,
    ub: Vec<f64>,
    raw: Vec<f64>,
}

impl Work {
    /// Each candidate's score: its return plus the optimistic bound over the next `m`
    /// steps after `k`.
    fn score(
        &mut self,
        cand: &mut [Node],
        track: &SlotTrack,
        slot: usize,
        k: usize,
        m: usize,
        p: &SimParams,
    ) {
        let half_a = 0.5 * p.a_max;
        self.samples.clear();
        let (mut prev, mut j) = (0, LOOKAHEAD_STRIDE.min(m));
        while j > prev {
            let tau = j as f64 * p.dt;
            let at = track.pos(slot, k + j);
            self.samples.push(Sample {
                tau,
                tx: at.x,
                ty: at.y,
                reach: half_a * tau * tau,
                w: (j - prev) as f64,
            });
            prev = j;
            j = (j + LOOKAHEAD_STRIDE).min(m);
        }
        self.cand.clear();
        for c in cand.iter() {
            self.cand.push(&c.st, c.ret);
        }
        columns::bounds(&self.cand, &self.samples, &mut self.ub, &mut self.raw);
        for ((c, ub), raw) in cand.iter_mut().zip(&self.ub).zip(&self.raw) {
            c.score = (c.ret.0 + ub, c.ret.1 + raw);
        }
    }
}

/// The beam oracle as a policy: plans the rest of the episode the first
/// time it is asked, then flies the plan; if the state is ever not the one
/// the plan predicts (a caller that perturbs it), it plans again from there.
pub struct Beam {
    search: BeamSearch,
    plan: Vec<Action>,
    from_k: usize,
    expect: Option<VehicleState>,
}

impl Beam {
    pub fn new(search: BeamSearch) -> Beam {
        Beam {
            search,
            plan: Vec::new(),
            from_k: 0,
            expect: None,
        }
    }
}

impl Policy for Beam {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        let idx = v.k.wrapping_sub(self.from_k);
        let idx = if self.expect != Some(*v.state) || idx >= self.plan.len() {
            let (plan, _) = plan_episode(&self.search, v.state, v.track, v.slot, v.k, v.params);
            self.plan = plan;
            self.from_k = v.k;
            0
        } else {
            idx
        };
        let a = self.plan.get(idx).copied().unwrap_or(Action::Idle);
        let mut st = *v.state;
        sim::step(&mut st, a, v.params);
        self.expect = Some(st);
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::Formation;
    use crate::core::sim::Vec2;

    fn track(x: &str, y: &str) -> (SlotTrack, SimParams) {
        let f = Formation::from_toml_str(
            "f",
            "f",
            &format!("vehicles = 1\n[parametric]\nx = \"{x}\"\ny = \"{y}\"\n"),
        )
        .unwrap();
        let p = SimParams::default();
        let tr = SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + 60);
        (tr, p)
    }

    fn bs(width: usize) -> BeamSearch {
        BeamSearch {
            width,
            gains: ClassicalGains::default(),
            receding: None,
            polish: 0,
        }
    }

    fn fly(plan: &[Action], s: VehicleState, tr: &SlotTrack, p: &SimParams) -> f64 {
        let mut st = s;
        let mut r = 0.0;
        for (j, a) in plan.iter().enumerate() {
            sim::step(&mut st, *a, p);
            r += sim::reward(st.pos, tr.pos(0, j + 1));
        }
        r
    }

    #[test]
    fn batched_bounds_are_the_scalar_bound_to_the_bit() {
        let (tr, p) = track("12 * cos(0.7 * t) + 0.3 * t", "8 * sin(1.1 * t)");
        let mut rng = crate::core::rng::stream(5, "beam-bounds", 0);
        use rand::Rng;
        let mut odd = [f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -0.0].into_iter();
        // More states than one block, and not a multiple of the vector width.
        let mut cand: Vec<Node> = (0..2 * 256 + 37)
            .map(|i| {
                let mut x = [0.0; 4];
                for v in &mut x {
                    *v = rng.random_range(-30.0..30.0);
                }
                if i % 97 == 0 {
                    x[i % 4] = odd.next().unwrap_or(0.0);
                }
                Node {
                    st: VehicleState {
                        pos: Vec2::new(x[0], x[1]),
                        vel: Vec2::new(x[2] / 6.0, x[3] / 6.0),
                    },
                    ret: (
                        rng.random_range(-100.0..100.0),
                        -rng.random_range(0.0..500.0),
                    ),
                    parent: 0,
                    action: Action::Idle,
                    anchor: 0,
                    score: (0.0, 0.0),
                }
            })
            .collect();
        let mut work = Work::default();
        for (k, m) in [
            (0, LOOKAHEAD),
            (57, LOOKAHEAD),
            (p.episode_steps - 7, 7),
            (10, 1),
            (10, 0),
        ] {
            work.score(&mut cand, &tr, 0, k, m, &p);
            for c in &cand {
                let b = bound(&c.st, &tr, 0, k, m, &p);
                let want = (c.ret.0 + b.0, c.ret.1 + b.1);
                assert_eq!(
                    (c.score.0.to_bits(), c.score.1.to_bits()),
                    (want.0.to_bits(), want.1.to_bits()),
                    "k {k} m {m} state {:?}",
                    c.st
                );
            }
        }
    }

    #[test]
    fn column_steps_are_the_scalar_step_to_the_bit() {
        let p = SimParams::default();
        let mut rng = crate::core::rng::stream(5, "beam-expand", 0);
        use rand::Rng;
        let mut from = States::default();
        let mut want = Vec::new();
        let odd = [f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -0.0];
        for i in 0..301 {
            let mut x = [0.0; 6];
            for v in &mut x {
                *v = rng.random_range(-40.0..40.0);
            }
            if i % 61 == 0 {
                x[i % 6] = odd[(i / 61) % odd.len()];
            }
            let st = VehicleState {
                pos: Vec2::new(x[0], x[1]),
                vel: Vec2::new(x[2] / 8.0, x[3] / 8.0),
            };
            from.push(&st, (x[4], x[5] * 10.0));
            want.push((st, (x[4], x[5] * 10.0)));
        }
        let target = Vec2::new(3.25, -17.5);
        let acc = Action::ALL.map(|a| a.acceleration(p.a_max));
        let mut to: [States; 5] = Default::default();
        columns::expand(&from, &acc, p.dt, target, (1.0, 0.04), &mut to);
        let bits = |s: &VehicleState, r: (f64, f64)| {
            [s.pos.x, s.pos.y, s.vel.x, s.vel.y, r.0, r.1].map(f64::to_bits)
        };
        for (a, out) in Action::ALL.into_iter().zip(&to) {
            for (i, (s0, r)) in want.iter().enumerate() {
                let mut st = *s0;
                sim::step(&mut st, a, &p);
                let d = (st.pos - target).norm();
                let r = (r.0 + sim::reward_from_distance(d), r.1 - d);
                assert_eq!(
                    bits(&out.state(i), out.ret(i)),
                    bits(&st, r),
                    "{a:?} {s0:?}"
                );
            }
        }
    }

    #[test]
    fn round_is_std_round() {
        let edges = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            4503599627370497.0,
            1e300,
            -1e300,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for x in edges {
            assert_eq!(columns::round(x), x.round() as i64, "{x}");
        }
        proptest::proptest!(|(x in -1e6f64..1e6)| {
            proptest::prop_assert_eq!(columns::round(x), x.round() as i64);
        });
    }

    #[test]
    fn the_reported_return_is_the_plans_and_at_least_classicals() {
        let g = ClassicalGains::default();
        // A fast circle the vehicle cannot follow (a = 16 m/s^2 needed).
        let (tr, p) = track("8*cos(1.4*t)", "8*sin(1.4*t)");
        let s = VehicleState::at_rest(Vec2::new(-5.0, 3.0));
        let (plan, ret) = plan_episode(&bs(64), &s, &tr, 0, 0, &p);
        assert_eq!(plan.len(), p.episode_steps);
        assert!((fly(&plan, s, &tr, &p) - ret).abs() < 1e-9);
        let classical = classical_rollout(g, &s, &tr, 0, 0, p.episode_steps, &p);
        let rc = fly(&classical, s, &tr, &p);
        assert!(ret >= rc - 1e-9, "{ret} < classical {rc}");
        // Width 1 is the anchor alone: exactly the classical rollout.
        let (one, r1) = plan_episode(&bs(1), &s, &tr, 0, 0, &p);
        assert_eq!(one, classical);
        assert!((r1 - rc).abs() < 1e-9);
        // A wider beam finds more than classical on a track classical cannot hold.
        assert!(ret > rc + 1.0, "{ret} vs {rc}");
    }

    #[test]
    fn a_receding_anchor_makes_the_beam_at_least_that_oracle() {
        let (tr, p) = track("8*cos(1.4*t)", "8*sin(1.4*t)");
        let s = VehicleState::at_rest(Vec2::new(-5.0, 3.0));
        let setting = OracleSetting::new(&[1, 1, 2, 4]);
        let g = ClassicalGains::default();
        let rh = receding_rollout(&setting, g, &s, &tr, 0, 0, &p);
        let r_rh = fly(&rh, s, &tr, &p);
        let search = BeamSearch {
            receding: Some(setting),
            polish: 0,
            ..bs(2)
        };
        let (plan, ret) = plan_episode(&search, &s, &tr, 0, 0, &p);
        assert!((fly(&plan, s, &tr, &p) - ret).abs() < 1e-9);
        assert!(ret >= r_rh - 1e-9, "{ret} < receding {r_rh}");
    }

    #[test]
    fn a_wider_beam_does_not_lose_on_a_smooth_track() {
        let (tr, p) = track("4*sin(0.5*t)", "3*cos(0.3*t)");
        let s = VehicleState::at_rest(Vec2::new(3.0, -2.0));
        let (_, r16) = plan_episode(&bs(16), &s, &tr, 0, 0, &p);
        let (_, r256) = plan_episode(&bs(256), &s, &tr, 0, 0, &p);
        assert!(r256 >= r16 - 1e-6, "{r256} < {r16}");
        // Close to the slot all the way after the approach: most of 400.
        assert!(r256 > 330.0, "{r256}");
    }

    #[test]
    fn the_policy_flies_its_plan_and_replans_when_pushed() {
        let (tr, p) = track("5", "-3");
        let mut b = Beam::new(bs(32));
        let mut s = VehicleState::at_rest(Vec2::zeros());
        for k in 0..200 {
            if k == 100 {
                s.vel = Vec2::new(3.0, 0.0);
            }
            let v = VehicleView {
                state: &s,
                slot: 0,
                k,
                track: &tr,
                obs: &[],
                params: &p,
            };
            let a = b.act(&v);
            assert_eq!(b.from_k, if k < 100 { 0 } else { 100 });
            sim::step(&mut s, a, &p);
        }
        assert!((s.pos - Vec2::new(5.0, -3.0)).norm() < 0.3, "{:?}", s.pos);
    }
}
