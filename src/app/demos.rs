//! Demonstrations for the learner (DQfD, see `learn::dqn`): before training,
//! the whole-episode beam-search oracle flies `Demo::episodes` training
//! episodes. With `Demo::rollin_every`, further rounds follow during
//! training in which the learner's own greedy policy flies each vehicle up
//! to a random step and the beam flies on from the state the learner got
//! into (roll-in by the learner, roll-out by the expert, as DAgger does:
//! Ross, Gordon and Bagnell, AISTATS 2011). Only the expert's part is kept,
//! so the demonstrations stay an expert's, but they now start where the
//! learner goes wrong, which the expert's own episodes seldom visit.
//! With `Demo::rollin_rollout`, the expert of those rounds is the learner
//! itself improved by rollouts of itself (`learn::rollout`): each round
//! then teaches the network the choices its own rollouts make, one step of
//! approximate policy iteration (Bertsekas and Tsitsiklis, Neuro-Dynamic
//! Programming, 1996), where the beam's plans look further ahead than the
//! learner's preview can see.

use std::collections::VecDeque;

use rand::Rng;

use crate::app::train::{n_step_return, TrainOptions};
use crate::core::env::{PreparedFormation, SwarmEnv};
use crate::core::formation::SlotTrack;
use crate::core::policy::{Beam, BeamSearch, Policy, VehicleView};
use crate::core::rng;
use crate::core::sensors::{ObsSpec, Square};
use crate::core::sim::Action;
use crate::learn::dqn::{learning_reward, Demo, Dqn, QNet};
use crate::learn::replay::Replay;
use crate::learn::rollout::{Decision, Rollout, RolloutSwarm, TrackCourse};
use crate::learn::AgentPolicy;

/// Gathers the first demonstrations, hands them to the learner (in a
/// memory with room for every later round) and pre-trains on them alone.
pub fn learn_from_demonstrations(
    o: &TrainOptions,
    env: &SwarmEnv,
    spec: &ObsSpec,
    d: Demo,
    dqn: &mut Dqn,
) {
    let rows = demonstrations(o, env, spec, d, 0..d.episodes, None);
    let slots = env.max_vehicles();
    let later = rollin_rounds(d, o.episodes) * d.rollin_episodes * slots * env.params.episode_steps;
    let mut replay = Replay::new((rows.len() + later).max(1), spec.dim());
    push_rows(&mut replay, &rows);
    dqn.set_demonstrations(replay);
    let loss = dqn.pretrain(d.pretrain_updates);
    tracing::info!(
        transitions = dqn.demonstrations(),
        updates = d.pretrain_updates,
        loss = format!("{loss:.4}"),
        "pre-trained on demonstrations"
    );
}

/// Rounds of learner roll-in a run of `episodes` has: one after every
/// `rollin_every` episodes, none after the last.
pub fn rollin_rounds(d: Demo, episodes: usize) -> usize {
    match d.rollin_every {
        0 => 0,
        every => episodes.saturating_sub(1) / every,
    }
}

/// After training episode `done` (1-based): a roll-in round when one is
/// due, its transitions added to the learner's demonstrations.
pub fn maybe_rollin(
    o: &TrainOptions,
    env: &SwarmEnv,
    spec: &ObsSpec,
    d: Demo,
    done: usize,
    dqn: &mut Dqn,
) {
    if d.rollin_every == 0 || !done.is_multiple_of(d.rollin_every) || done >= o.episodes {
        return;
    }
    let round = done / d.rollin_every;
    let first = d.episodes + (round - 1) * d.rollin_episodes;
    let net = dqn.policy_net().clone();
    let rows = demonstrations(
        o,
        env,
        spec,
        d,
        first..first + d.rollin_episodes,
        Some(&net),
    );
    let n = rows.len();
    if let Some(replay) = dqn.demonstrations_mut() {
        push_rows(replay, &rows);
    }
    tracing::info!(
        round,
        expert = if d.rollin_rollout > 0 {
            "rollout"
        } else {
            "beam"
        },
        added = n,
        transitions = dqn.demonstrations(),
        "learner roll-in: demonstrations added"
    );
}

/// The formation a demonstration episode flies when infeasible ones are
/// weighted (None: weight 1, drawn as training episodes draw theirs, so
/// the unweighted demonstrations stay as they were).
fn demo_formation(set: &[PreparedFormation], weight: f32, seed: u64) -> Option<usize> {
    if weight == 1.0 || set.is_empty() {
        return None;
    }
    let w = |f: &PreparedFormation| match f.formation.feasible {
        Some(false) => f64::from(weight),
        _ => 1.0,
    };
    let total: f64 = set.iter().map(w).sum();
    let mut x = rng::stream(seed, "demo-formation", 0).random_range(0.0..total);
    for (i, f) in set.iter().enumerate() {
        x -= w(f);
        if x < 0.0 {
            return Some(i);
        }
    }
    Some(set.len() - 1)
}

fn push_rows(replay: &mut Replay, rows: &[DemoRow]) {
    for ((s, a, r, disc), s2) in rows {
        replay.push(s, a.index() as u8, *r, *disc, s2);
    }
}

/// One demonstration transition: ((state, action, n-step return,
/// bootstrap discount), bootstrap state).
type DemoRow = ((Vec<f32>, Action, f32, f32), Vec<f32>);

/// The demonstrator's transitions over demonstration episodes `episodes`
/// (seeds of their own, randomised as training is), every vehicle's.
/// States are the learner's, in its canonical frame, with the expert's
/// action turned into that frame, and returns are n-step like the
/// learner's own. The expert reads the true state and the whole track; the
/// learner only ever sees its own sensor. With `rollin`, that network flies
/// each vehicle greedily up to a step drawn from the episode's seed.
/// Episodes are shared out over the machine's cores and put back in
/// episode order, so the result does not depend on the thread count.
fn demonstrations(
    o: &TrainOptions,
    env: &SwarmEnv,
    spec: &ObsSpec,
    d: Demo,
    episodes: std::ops::Range<usize>,
    rollin: Option<&QNet>,
) -> Vec<DemoRow> {
    let count = episodes.len();
    let what = if rollin.is_some() {
        "roll-in demonstrations"
    } else {
        "demonstrations"
    };
    let bar = crate::app::progress_bar(
        o.progress && rollin.is_none(),
        count,
        "{prefix} [{bar:30}] {pos}/{len} ep ({elapsed}, eta {eta})",
        format!("{what} {}", o.sensor),
    );
    let threads = (o.jobs)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, count.max(1));
    let mut per_episode: Vec<(usize, Vec<DemoRow>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                let bar = bar.clone();
                let episodes = episodes.clone();
                scope.spawn(move || {
                    let mut env = SwarmEnv::from_prepared(
                        env.formations().to_vec(),
                        env.params.clone(),
                        env.obs_spec.clone(),
                    );
                    env.randomise = o.randomise;
                    episodes
                        .skip(t)
                        .step_by(threads)
                        .map(|ep| {
                            let rows = demo_episode(o, &mut env, spec, d, ep, rollin);
                            bar.inc(1);
                            (ep, rows)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("a demonstration thread panicked"))
            .collect()
    });
    bar.finish_and_clear();
    per_episode.sort_by_key(|(ep, _)| *ep);
    per_episode.into_iter().flat_map(|(_, r)| r).collect()
}

/// One demonstration episode's transitions, every vehicle's, from the step
/// where the expert takes over (the first, without `rollin`).
fn demo_episode(
    o: &TrainOptions,
    env: &mut SwarmEnv,
    spec: &ObsSpec,
    d: Demo,
    ep: usize,
    rollin: Option<&QNet>,
) -> Vec<DemoRow> {
    let (n_step, gamma) = (o.preset.dqn.n_step.max(1), o.preset.dqn.gamma);
    let search = BeamSearch {
        width: d.beam_width,
        gains: o.config.classical,
        receding: None,
        polish: d.polish,
    };
    let canonical = |obs: &[f32]| {
        let mut v = obs.to_vec();
        let g = spec.canonicalise(&mut v);
        (v, g)
    };
    let mut rows = Vec::new();
    let seed = rng::derive(o.seed, "demo-episode", ep as u64);
    match demo_formation(env.formations(), d.infeasible_weight, seed) {
        Some(idx) => env.reset_with(idx, seed),
        None => env.reset(seed),
    };
    let n = env.vehicles();
    let steps = env.params.episode_steps;
    // The learner hands over somewhere in the first three quarters, so
    // every round still has an expert's stretch long enough to learn from.
    let mut pick = rng::stream(o.seed, "demo-rollin", ep as u64);
    let handover: Vec<usize> = (0..n)
        .map(|_| match rollin {
            Some(_) => pick.random_range(0..(steps * 3 / 4).max(1)),
            None => 0,
        })
        .collect();
    let mut learners: Vec<AgentPolicy> = match rollin {
        Some(net) => (0..n)
            .map(|_| AgentPolicy::new(net.clone(), spec))
            .collect(),
        None => Vec::new(),
    };
    let track = env.current().track.clone();
    let mut expert = match rollin {
        Some(net) if d.rollin_rollout > 0 => Expert::Rollout(Box::new(RolloutSwarm::new(
            vec![std::sync::Arc::new(net.clone())],
            spec,
            Rollout {
                horizon: d.rollin_rollout,
                candidates: 2,
                within: 0.0,
                holds: [0; 3],
            },
        ))),
        _ => Expert::Beams((0..n).map(|_| Beam::new(search.clone())).collect()),
    };
    let mut pending: Vec<VecDeque<(Vec<f32>, Action, f32)>> = vec![VecDeque::new(); n];
    let mut cur: Vec<(Vec<f32>, Square)> = (0..n).map(|i| canonical(env.observation(i))).collect();
    let shaping = o.preset.dqn.shaping;
    let (mut d0, mut d1) = (Vec::new(), Vec::new());
    while !env.done() {
        let k = env.step_index();
        env.distances(&mut d0);
        let mut actions = vec![Action::Idle; n];
        for (i, a) in actions
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| k < handover[*i])
        {
            *a = learners[i].decide(env.observation(i));
        }
        let on: Vec<usize> = (0..n).filter(|&i| k >= handover[i]).collect();
        expert.act(env, &track, &on, &mut actions);
        let rewards: Vec<f32> = env.step(&actions).0.iter().map(|r| *r as f32).collect();
        let next: Vec<(Vec<f32>, Square)> = (0..n).map(|i| canonical(env.observation(i))).collect();
        env.distances(&mut d1);
        for i in (0..n).filter(|&i| k >= handover[i]) {
            let a = cur[i].1.to_canonical(actions[i]);
            let r = learning_reward(shaping, rewards[i], d0[i], d1[i], gamma);
            pending[i].push_back((std::mem::take(&mut cur[i].0), a, r));
            if pending[i].len() == n_step {
                rows.push((n_step_return(&mut pending[i], gamma), next[i].0.clone()));
            }
        }
        cur = next;
    }
    for (p, (last, _)) in pending.iter_mut().zip(&cur) {
        while !p.is_empty() {
            rows.push((n_step_return(p, gamma), last.clone()));
        }
    }
    rows
}

/// Who flies on from the hand-over: a beam per vehicle, or the learner's
/// own rollout agents.
enum Expert {
    Beams(Vec<Beam>),
    Rollout(Box<RolloutSwarm>),
}

impl Expert {
    /// The actions of the vehicles `on` (their slot is their index) into
    /// `out`, the others' left as they are.
    fn act(&mut self, env: &SwarmEnv, track: &SlotTrack, on: &[usize], out: &mut [Action]) {
        let k = env.step_index();
        let view = |i: usize| VehicleView {
            state: &env.states()[i],
            slot: i,
            k,
            track,
            obs: env.observation(i),
            params: &env.params,
        };
        match self {
            Expert::Beams(beams) => {
                for &i in on {
                    out[i] = beams[i].act(&view(i));
                }
            }
            Expert::Rollout(agents) => {
                let courses: Vec<TrackCourse<'_>> = on
                    .iter()
                    .map(|&i| TrackCourse { track, slot: i, k })
                    .collect();
                let ds: Vec<Decision<'_>> = on
                    .iter()
                    .zip(&courses)
                    .map(|(&i, c)| Decision {
                        id: i,
                        k,
                        course_key: 0,
                        state: &env.states()[i],
                        obs: env.observation(i),
                        course: c,
                        params: &env.params,
                        left: env.params.episode_steps.saturating_sub(k),
                    })
                    .collect();
                let mut acts = vec![Action::Idle; on.len()];
                agents.decide(&ds, &mut acts);
                for (&i, a) in on.iter().zip(acts) {
                    out[i] = a;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::{FormationSet, SetName};
    use crate::core::sensors::SensorKind;
    use crate::core::sim::SimParams;

    fn test_set() -> Vec<PreparedFormation> {
        let set = FormationSet::embedded(SetName::Test).unwrap();
        let env = SwarmEnv::new(
            &set,
            SimParams::default(),
            ObsSpec::paper(SensorKind::Localization),
        );
        env.formations().to_vec()
    }

    #[test]
    fn weight_one_leaves_the_draw_to_the_episode_seed() {
        let set = test_set();
        assert!((0..50).all(|s| demo_formation(&set, 1.0, s).is_none()));
    }

    #[test]
    fn infeasible_formations_are_drawn_by_their_weight() {
        let set = test_set();
        let infeasible = |i: usize| set[i].formation.feasible == Some(false);
        let bad = (0..set.len()).filter(|&i| infeasible(i)).count();
        assert!(bad >= 1 && bad < set.len(), "F_test mixes both kinds");
        let draws = 4000;
        let share = |w: f32| {
            let hits = (0..draws)
                .map(|s| demo_formation(&set, w, s).unwrap())
                .filter(|&i| infeasible(i))
                .count();
            hits as f64 / draws as f64
        };
        // Expected: bad * w / (bad * w + good).
        let expect = |w: f64| bad as f64 * w / (bad as f64 * w + (set.len() - bad) as f64);
        for w in [0.5f32, 3.0, 9.0] {
            let (got, want) = (share(w), expect(f64::from(w)));
            assert!(
                (got - want).abs() < 0.03,
                "weight {w}: {got} against {want}"
            );
        }
        // The same seed draws the same formation.
        assert!((0..100).all(|s| demo_formation(&set, 3.0, s) == demo_formation(&set, 3.0, s)));
    }
}
