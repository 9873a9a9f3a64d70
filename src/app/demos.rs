//! Demonstrations for the learner (DQfD, see `learn::dqn`): before training,
//! the whole-episode beam-search oracle flies `Demo::episodes` training
//! episodes. With `Demo::rollin_every`, further rounds follow during
//! training in which the learner's own greedy policy flies each vehicle up
//! to a random step and the beam flies on from the state the learner got
//! into (roll-in by the learner, roll-out by the expert, as DAgger does:
//! Ross, Gordon and Bagnell, AISTATS 2011). Only the expert's part is kept,
//! so the demonstrations stay an expert's, but they now start where the
//! learner goes wrong, which the expert's own episodes seldom visit.

use std::collections::VecDeque;

use rand::Rng;

use crate::app::train::{n_step_return, TrainOptions};
use crate::core::env::SwarmEnv;
use crate::core::policy::{Beam, BeamSearch, Policy, VehicleView};
use crate::core::rng;
use crate::core::sensors::{ObsSpec, Square};
use crate::core::sim::Action;
use crate::learn::dqn::{learning_reward, Demo, Dqn, QNet};
use crate::learn::replay::Replay;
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
        added = n,
        transitions = dqn.demonstrations(),
        "learner roll-in: demonstrations added"
    );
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
    };
    let canonical = |obs: &[f32]| {
        let mut v = obs.to_vec();
        let g = spec.canonicalise(&mut v);
        (v, g)
    };
    let mut rows = Vec::new();
    env.reset(rng::derive(o.seed, "demo-episode", ep as u64));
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
    let mut experts: Vec<Beam> = (0..n).map(|_| Beam::new(search.clone())).collect();
    let mut pending: Vec<VecDeque<(Vec<f32>, Action, f32)>> = vec![VecDeque::new(); n];
    let mut cur: Vec<(Vec<f32>, Square)> = (0..n).map(|i| canonical(env.observation(i))).collect();
    let shaping = o.preset.dqn.shaping;
    let (mut d0, mut d1) = (Vec::new(), Vec::new());
    while !env.done() {
        let k = env.step_index();
        env.distances(&mut d0);
        let actions: Vec<Action> = (0..n)
            .map(|i| {
                if k < handover[i] {
                    return learners[i].decide(env.observation(i));
                }
                experts[i].act(&VehicleView {
                    state: &env.states()[i],
                    slot: i,
                    k,
                    track: &track,
                    obs: env.observation(i),
                    params: &env.params,
                })
            })
            .collect();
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
