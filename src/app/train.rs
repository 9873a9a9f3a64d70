//! Offline training (`swarmgate train`): the paper's training cycle
//! (section 3.1) over the training formations, all vehicles feeding one
//! learner, with a per-episode CSV, a learning-curve PNG (raw and
//! Savitzky-Golay smoothed, the paper's Figs. 2 and 3) and a model file.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::app::demos;
use crate::app::eval::{run_episode, PolicyFactory};
use crate::config::eval::Config;
use crate::core::env::SwarmEnv;
use crate::core::formation::FormationSet;
use crate::core::policy::Policy;
use crate::core::rng;
use crate::core::sensors::{ObsSpec, SensorKind, Square};
use crate::core::sim::Action;
use crate::learn::dqn::{learning_reward, Dqn, QNet};
use crate::learn::model::{Model, ModelInfo};
use crate::learn::rollout::Rollout;
use crate::learn::{AgentPolicy, Preset};

#[derive(Clone)]
pub struct TrainOptions {
    pub preset: Preset,
    pub sensor: SensorKind,
    pub episodes: usize,
    pub seed: u64,
    pub model_out: PathBuf,
    pub config: Config,
    pub set: FormationSet,
    /// Validation: every this many episodes the greedy policy is evaluated on
    /// `validation_seeds` fixed episodes of the training formations and the
    /// best checkpoint is kept (None: keep the final network).
    pub validate_every: Option<usize>,
    pub validation_seeds: usize,
    /// Formations validation runs on, when not the training ones: a set
    /// kept apart (its own generator seeds), so checkpoint selection is not
    /// fitted to the training formations.
    pub validation_set: Option<FormationSet>,
    /// Domain randomisation of the training episodes (validation is not
    /// randomised, so checkpoints compare on the same episodes).
    pub randomise: crate::core::env::Randomise,
    /// Also write every validated checkpoint here, as
    /// `episode-NNNNN.safetensors`, for looking at how the greedy policy
    /// moves between checkpoints (None: only the kept one is written).
    pub checkpoints: Option<PathBuf>,
    /// Threads for the demonstrations (None: all cores).
    pub jobs: Option<usize>,
    /// Networks trained side by side into one ensemble model: member k
    /// trains exactly as a lone run with seed `seed + k` does (1: one
    /// network).
    pub members: usize,
    pub progress: bool,
    /// The command line, recorded in the model's metadata.
    pub command: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRecord {
    pub episode: usize,
    /// Mean over vehicles of the clipped return, with exploration.
    pub episode_return: f64,
    pub epsilon: f32,
    pub mean_loss: f64,
    pub updates: u64,
    pub wall_time_s: f64,
    /// Greedy validation return when validated this episode.
    pub validation_return: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    pub preset: String,
    pub sensor: String,
    pub episodes: usize,
    pub seed: u64,
    pub env_steps: u64,
    pub transitions: u64,
    pub updates: u64,
    pub wall_time_s: f64,
    pub env_steps_per_s: f64,
    pub transitions_per_s: f64,
    pub final_smoothed_return: f64,
    /// First episode whose smoothed return covers 90% of the way from the
    /// first smoothed value to the final one.
    pub episodes_to_90pct: Option<usize>,
    pub selected_episode: usize,
    pub selected_validation_return: Option<f64>,
    pub model: String,
    pub csv: String,
    pub png: String,
    /// The kernel instruction set the run used (`avx512f`, `avx2+fma` or
    /// `baseline`): the bit-for-bit promise holds per instruction set.
    pub kernels: String,
    /// Every member of the model, the first one first (the fields above
    /// that describe one learning curve are the first member's; steps,
    /// transitions and updates count every member's).
    pub members: Vec<MemberSummary>,
}

/// One member's run, in the summary of an ensemble's training.
#[derive(Debug, Clone, Serialize)]
pub struct MemberSummary {
    pub seed: u64,
    pub updates: u64,
    pub final_smoothed_return: f64,
    pub episodes_to_90pct: Option<usize>,
    pub selected_episode: usize,
    pub selected_validation_return: Option<f64>,
    pub csv: String,
    pub png: String,
}

/// What one member's training run gives back.
struct MemberRun {
    net: QNet,
    records: Vec<EpisodeRecord>,
    selected_episode: usize,
    selected_validation_return: Option<f64>,
    env_steps: u64,
    transitions: u64,
    updates: u64,
}

impl TrainOptions {
    /// Member `k`'s run: its own seed, its own checkpoint folder, its
    /// curve beside the model as `STEM-member{k}.csv` (member 0's where a
    /// lone run writes it).
    fn member(&self, k: usize) -> TrainOptions {
        let mut o = self.clone();
        o.seed = self.seed.wrapping_add(k as u64);
        o.members = 1;
        if self.members > 1 {
            o.checkpoints = self
                .checkpoints
                .as_ref()
                .map(|d| d.join(format!("member-{k}")));
            // One bar per member; the demonstrations' own would interleave.
            o.progress = false;
        }
        if k > 0 {
            let stem = self
                .model_out
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("model");
            o.model_out = self
                .model_out
                .with_file_name(format!("{stem}-member{k}.safetensors"));
        }
        o
    }
}

/// Savitzky-Golay smoothing (cubic, window up to 101 episodes, odd, clipped to the series).
pub fn smooth(v: &[f64]) -> Vec<f64> {
    let mut w = v.len().min(101);
    if w.is_multiple_of(2) {
        w -= 1;
    }
    if w < 5 {
        return v.to_vec();
    }
    sci_rs::signal::filter::savgol_filter_dyn(v.iter(), w, 3, None, None)
}

pub fn episodes_to_fraction(smoothed: &[f64], fraction: f64) -> Option<usize> {
    let first = *smoothed.first()?;
    let tail = (smoothed.len() / 10).max(1);
    let last = smoothed[smoothed.len() - tail..].iter().sum::<f64>() / tail as f64;
    if last <= first {
        return None;
    }
    let goal = first + fraction * (last - first);
    smoothed.iter().position(|x| *x >= goal).map(|i| i + 1)
}

/// One network's training run (a lone run, or one member of an ensemble).
fn train_member(o: &TrainOptions, bar: &indicatif::ProgressBar) -> anyhow::Result<MemberRun> {
    let base: ObsSpec = o.config.sensors.paper_spec(o.sensor);
    let spec = o.preset.obs_spec(o.sensor, &base);
    let params = o.config.sim.clone();
    let mut env = SwarmEnv::new(&o.set, params.clone(), spec.clone());
    env.randomise = o.randomise;
    let mut dqn = Dqn::new(o.preset.dqn.clone(), spec.dim(), o.seed);
    let started = Instant::now(); // the curve's wall times count demonstrations
    if let Some(d) = o.preset.dqn.demo {
        bar.set_message("demonstrations");
        demos::learn_from_demonstrations(o, &env, &spec, d, &mut dqn);
    }
    let mut act_rng = rng::stream(o.seed, "train-actions", 0);
    let mut records = Vec::with_capacity(o.episodes);
    let (mut env_steps, mut transitions) = (0u64, 0u64);
    let mut best: Option<(f64, usize, crate::learn::dqn::QNet)> = None;
    let validation_prepared = validation_formations(o, &env, &spec);
    let n_step = o.preset.dqn.n_step.max(1);
    let gamma = o.preset.dqn.gamma;
    for ep in 0..o.episodes {
        let eps = o.preset.dqn.epsilon.at(ep);
        env.reset(rng::derive(o.seed, "train-episode", ep as u64));
        let (ret, loss_sum, loss_n, steps, stored) =
            train_episode(&mut env, &mut dqn, &mut act_rng, eps, n_step, gamma, &spec);
        env_steps += steps;
        transitions += stored;
        if let Some(d) = o.preset.dqn.demo {
            demos::maybe_rollin(o, &env, &spec, d, ep + 1, &mut dqn);
        }
        let mut validation_return = None;
        if let Some(every) = o.validate_every {
            if dqn.learning() && ((ep + 1).is_multiple_of(every) || ep + 1 == o.episodes) {
                let v = validate(o, &spec, dqn.policy_net(), &validation_prepared);
                validation_return = Some(v);
                if let Some(dir) = &o.checkpoints {
                    std::fs::create_dir_all(dir)?;
                    crate::service::files::save_model(
                        &model_of(o, &spec, dqn.policy_net().clone())?,
                        &dir.join(format!("episode-{:05}.safetensors", ep + 1)),
                    )?;
                }
                if best.as_ref().is_none_or(|b| v > b.0) {
                    best = Some((v, ep + 1, dqn.policy_net().clone()));
                }
            }
        }
        let rec = EpisodeRecord {
            episode: ep + 1,
            episode_return: ret,
            epsilon: if dqn.learning() { eps } else { 1.0 },
            mean_loss: if loss_n > 0 {
                loss_sum / loss_n as f64
            } else {
                f64::NAN
            },
            updates: dqn.updates,
            wall_time_s: started.elapsed().as_secs_f64(),
            validation_return,
        };
        let best_val = best.as_ref().map(|b| (b.0, b.1));
        report(bar, &rec, o.seed, o.episodes, best_val, ret, eps);
        records.push(rec);
    }
    bar.finish_and_clear();
    let (net, selected_episode, selected_validation_return) = match best {
        Some((v, e, net)) => (net, e, Some(v)),
        None => (dqn.policy_net().clone(), o.episodes, None),
    };
    Ok(MemberRun {
        net,
        records,
        selected_episode,
        selected_validation_return,
        env_steps,
        transitions,
        updates: dqn.updates,
    })
}

pub fn train(o: &TrainOptions) -> anyhow::Result<TrainSummary> {
    let base: ObsSpec = o.config.sensors.paper_spec(o.sensor);
    let spec = o.preset.obs_spec(o.sensor, &base);
    let started = Instant::now(); // demonstrations included: they are training
    let k = o.members.max(1);
    let members: Vec<TrainOptions> = (0..k).map(|m| o.member(m)).collect();
    let runs: Vec<MemberRun> = if k == 1 {
        vec![train_member(&members[0], &progress_bar(o, None))?]
    } else {
        let multi = indicatif::MultiProgress::new();
        let bars: Vec<_> = (0..k)
            .map(|m| multi.add(progress_bar(o, Some(m))))
            .collect();
        std::thread::scope(|s| {
            let handles: Vec<_> = members
                .iter()
                .zip(&bars)
                .map(|(mo, bar)| s.spawn(move || train_member(mo, bar)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect::<anyhow::Result<Vec<_>>>()
        })?
    };
    let wall = started.elapsed().as_secs_f64();

    let mut model = model_of(o, &spec, runs[0].net.clone())?;
    model.others = runs[1..].iter().map(|r| r.net.clone()).collect();
    if let Some(dir) = o.model_out.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)?;
        }
    }
    crate::service::files::save_model(&model, &o.model_out)?;
    let mut member_summaries = Vec::with_capacity(k);
    for (mo, run) in members.iter().zip(&runs) {
        let (csv, png, sm) = write_curve(mo, &run.records)?;
        let tail = (sm.len() / 10).max(1);
        member_summaries.push(MemberSummary {
            seed: mo.seed,
            updates: run.updates,
            final_smoothed_return: sm[sm.len().saturating_sub(tail)..].iter().sum::<f64>()
                / tail.min(sm.len()).max(1) as f64,
            episodes_to_90pct: episodes_to_fraction(&sm, 0.9),
            selected_episode: run.selected_episode,
            selected_validation_return: run.selected_validation_return,
            csv: csv.display().to_string(),
            png: png.display().to_string(),
        });
    }
    let first = member_summaries[0].clone();
    let env_steps: u64 = runs.iter().map(|r| r.env_steps).sum();
    let transitions: u64 = runs.iter().map(|r| r.transitions).sum();
    let summary = TrainSummary {
        kernels: crate::learn::kernels::isa().to_string(),
        preset: o.preset.name.clone(),
        sensor: o.sensor.to_string(),
        episodes: o.episodes,
        seed: o.seed,
        env_steps,
        transitions,
        updates: runs.iter().map(|r| r.updates).sum(),
        wall_time_s: wall,
        env_steps_per_s: env_steps as f64 / wall,
        transitions_per_s: transitions as f64 / wall,
        final_smoothed_return: first.final_smoothed_return,
        episodes_to_90pct: first.episodes_to_90pct,
        selected_episode: first.selected_episode,
        selected_validation_return: first.selected_validation_return,
        model: o.model_out.display().to_string(),
        csv: first.csv,
        png: first.png,
        members: member_summaries,
    };
    crate::service::files::write_atomic(
        &o.model_out.with_extension("json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(summary)
}

/// Moves the progress bar on; without a terminal the bar is hidden, so
/// every 50 episodes the log says how it goes instead.
fn report(
    bar: &indicatif::ProgressBar,
    rec: &EpisodeRecord,
    seed: u64,
    episodes: usize,
    best: Option<(f64, usize)>,
    ret: f64,
    eps: f32,
) {
    bar.set_message(format!(
        "return {:>6.1}{}",
        ret,
        best.map(|b| format!(", best val {:.1} @{}", b.0, b.1))
            .unwrap_or_default()
    ));
    bar.inc(1);
    if bar.is_hidden() && (rec.episode.is_multiple_of(50) || rec.episode == episodes) {
        tracing::info!(
            episode = rec.episode,
            episodes,
            episode_return = format!("{ret:.1}"),
            epsilon = eps,
            updates = rec.updates,
            seed,
            "training"
        );
    }
}

/// One epsilon-greedy episode over every vehicle of `env` (already reset),
/// storing n-step transitions and updating as it goes. Returns (mean
/// return per vehicle, loss sum, losses, environment steps, transitions).
fn train_episode(
    env: &mut SwarmEnv,
    dqn: &mut Dqn,
    act_rng: &mut rand_chacha::ChaCha8Rng,
    eps: f32,
    n_step: usize,
    gamma: f32,
    spec: &ObsSpec,
) -> (f64, f64, u64, u64, u64) {
    let dim = spec.dim();
    let mut prev: Vec<f32> = Vec::new();
    let mut actions = Vec::new();
    let mut chosen = Vec::new();
    let (mut steps, mut stored) = (0u64, 0u64);
    let n = env.vehicles();
    let mut pending: Vec<VecDeque<(Vec<f32>, Action, f32)>> = vec![VecDeque::new(); n];
    let mut ret = 0.0;
    let (mut loss_sum, mut loss_n) = (0.0, 0u64);
    // The learner sees (and stores) every state in its canonical frame and
    // chooses the action there; the world gets it turned back. A state and
    // its successor may use different symmetries: the bootstrap value
    // max_a Q(s', a) does not depend on the frame of s'.
    let canonical = |obs: &[f32], out: &mut Vec<f32>, g: &mut Vec<Square>| {
        out.clear();
        out.extend_from_slice(obs);
        g.clear();
        for v in out.chunks_exact_mut(dim) {
            g.push(spec.canonicalise(v));
        }
    };
    let mut syms = Vec::new();
    let mut next = Vec::new();
    let mut next_syms = Vec::new();
    let shaping = dqn.cfg.shaping;
    let (mut d0, mut d1) = (Vec::new(), Vec::new());
    canonical(env.observations(), &mut next, &mut next_syms);
    while !env.done() {
        env.distances(&mut d0);
        std::mem::swap(&mut prev, &mut next);
        std::mem::swap(&mut syms, &mut next_syms);
        actions.clear();
        chosen.clear();
        for i in 0..n {
            let a = dqn.act(&prev[i * dim..(i + 1) * dim], eps, act_rng);
            chosen.push(a);
            actions.push(syms[i].to_world(a));
        }
        let (rewards, _) = env.step(&actions);
        let rewards: Vec<f32> = rewards.iter().map(|r| *r as f32).collect();
        ret += rewards.iter().map(|r| *r as f64).sum::<f64>() / n as f64;
        steps += 1;
        canonical(env.observations(), &mut next, &mut next_syms);
        env.distances(&mut d1);
        for (i, (a, r)) in chosen.iter().zip(&rewards).enumerate() {
            let r = learning_reward(shaping, *r, d0[i], d1[i], gamma);
            pending[i].push_back((prev[i * dim..(i + 1) * dim].to_vec(), *a, r));
            if pending[i].len() == n_step {
                let s2 = &next[i * dim..(i + 1) * dim];
                let (l, k) = flush_one(dqn, &mut pending[i], gamma, s2);
                loss_sum += l;
                loss_n += k as u64;
                stored += 1;
            }
        }
    }
    // The episode ends on a time limit: what is still pending is
    // bootstrapped from the last state with a shorter return.
    for (i, p) in pending.iter_mut().enumerate() {
        while !p.is_empty() {
            let s2 = &next[i * dim..(i + 1) * dim];
            let (l, k) = flush_one(dqn, p, gamma, s2);
            loss_sum += l;
            loss_n += k as u64;
            stored += 1;
        }
    }
    (ret, loss_sum, loss_n, steps, stored)
}

/// What validation runs on: `--validation-set`, else the training formations.
fn validation_formations(
    o: &TrainOptions,
    env: &SwarmEnv,
    spec: &ObsSpec,
) -> Vec<crate::core::env::PreparedFormation> {
    match &o.validation_set {
        Some(v) => SwarmEnv::new(v, o.config.sim.clone(), spec.clone())
            .formations()
            .to_vec(),
        None => env.formations().to_vec(),
    }
}

fn progress_bar(o: &TrainOptions, member: Option<usize>) -> indicatif::ProgressBar {
    crate::app::progress_bar(
        o.progress,
        o.episodes,
        "{prefix} [{bar:30}] {pos}/{len} ep {msg} ({elapsed}, eta {eta})",
        match member {
            Some(k) => format!("train {} {} member {k}", o.preset.name, o.sensor),
            None => format!("train {} {}", o.preset.name, o.sensor),
        },
    )
}

/// The greedy policy's mean return over the validation episodes (every
/// validation formation, `validation_seeds` fixed seeds each).
fn validate(
    o: &TrainOptions,
    spec: &ObsSpec,
    net: &crate::learn::dqn::QNet,
    formations: &[crate::core::env::PreparedFormation],
) -> f64 {
    let f = AgentFactory {
        label: "validation".into(),
        nets: vec![std::sync::Arc::new(net.clone())],
        obs: spec.clone(),
        rollout: None,
    };
    let mut total = 0.0;
    let mut count = 0;
    for pf in formations {
        for s in 0..o.validation_seeds {
            let seed = rng::derive(o.seed, "validation-episode", s as u64);
            total +=
                run_episode(pf, &o.config.sim, spec, seed, &f, &o.config.eval, false).mean_return;
            count += 1;
        }
    }
    total / count.max(1) as f64
}

/// The per-episode CSV and the learning-curve PNG beside the model; the
/// smoothed returns come back for the summary.
fn write_curve(
    o: &TrainOptions,
    records: &[EpisodeRecord],
) -> anyhow::Result<(PathBuf, PathBuf, Vec<f64>)> {
    let csv_path = o.model_out.with_extension("csv");
    let png_path = o.model_out.with_extension("png");
    write_csv(&csv_path, records)?;
    let raw: Vec<f64> = records.iter().map(|r| r.episode_return).collect();
    let sm = smooth(&raw);
    let pts = |v: &[f64]| {
        v.iter()
            .enumerate()
            .map(|(i, y)| ((i + 1) as f64, *y))
            .collect::<Vec<_>>()
    };
    crate::app::plot::curve(
        &png_path,
        &format!(
            "{} preset, {} sensor: clipped return per episode (epsilon-greedy)",
            o.preset.name, o.sensor
        ),
        "episode",
        "total clipped reward",
        &pts(&raw),
        &pts(&sm),
    )?;
    Ok((csv_path, png_path, sm))
}

/// A trained network with the metadata that makes it a model file.
fn model_of(o: &TrainOptions, spec: &ObsSpec, net: QNet) -> anyhow::Result<Model> {
    Ok(Model {
        info: ModelInfo {
            preset: o.preset.name.clone(),
            obs: spec.clone(),
            head: o.preset.dqn.head,
            dt: o.config.sim.dt,
            a_max: o.config.sim.a_max,
            dqn_config_json: serde_json::to_string(&o.preset)?,
            training_command: o.command.clone(),
            seed: o.seed,
            episodes: o.episodes,
        },
        net,
        others: Vec::new(),
    })
}

/// Pushes the oldest pending transition of one vehicle as an m-step return
/// (m = what is pending) bootstrapped from `s2`.
fn flush_one(
    dqn: &mut Dqn,
    p: &mut VecDeque<(Vec<f32>, Action, f32)>,
    gamma: f32,
    s2: &[f32],
) -> (f64, u32) {
    let (s, a, ret, disc) = n_step_return(p, gamma);
    dqn.observe(&s, a, ret, disc, s2)
}

/// Takes the oldest pending transition as (state, action, m-step return,
/// bootstrap discount gamma^m), m being what is pending.
pub(crate) fn n_step_return(
    p: &mut VecDeque<(Vec<f32>, Action, f32)>,
    gamma: f32,
) -> (Vec<f32>, Action, f32, f32) {
    let mut ret = 0.0;
    let mut disc = 1.0;
    for (_, _, r) in p.iter() {
        ret += disc * r;
        disc *= gamma;
    }
    let (s, a, _) = p.pop_front().expect("non-empty");
    (s, a, ret, disc)
}

fn write_csv(path: &Path, records: &[EpisodeRecord]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "episode",
        "return",
        "epsilon",
        "loss",
        "updates",
        "wall_time_s",
        "validation_return",
    ])?;
    for r in records {
        w.write_record([
            r.episode.to_string(),
            r.episode_return.to_string(),
            r.epsilon.to_string(),
            if r.mean_loss.is_finite() {
                r.mean_loss.to_string()
            } else {
                String::new()
            },
            r.updates.to_string(),
            format!("{:.3}", r.wall_time_s),
            r.validation_return
                .map(|v| v.to_string())
                .unwrap_or_default(),
        ])?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    crate::service::files::write_atomic(path, &bytes)?;
    Ok(())
}

/// A greedy agent as a policy factory: every vehicle gets its own
/// [`AgentPolicy`] over the model's shared weights (every member of an
/// ensemble, or the members of `--policy A.safetensors+B.safetensors`), and
/// states are built with the layout they were trained on.
pub struct AgentFactory {
    pub label: String,
    pub nets: Vec<std::sync::Arc<QNet>>,
    pub obs: ObsSpec,
    /// Decide by rollouts of the agent ([`RolloutPolicy`]); None: the
    /// greedy agent alone.
    ///
    /// [`RolloutPolicy`]: crate::learn::rollout::RolloutPolicy
    pub rollout: Option<Rollout>,
}

impl AgentFactory {
    pub fn from_model(label: String, model: &Model) -> AgentFactory {
        AgentFactory {
            label,
            nets: model.nets(),
            obs: model.info.obs.clone(),
            rollout: None,
        }
    }
}

impl PolicyFactory for AgentFactory {
    fn label(&self) -> String {
        self.label.clone()
    }
    fn make(&self, _: usize, _: u64) -> Box<dyn Policy> {
        if let Some(r) = self.rollout {
            return Box::new(crate::learn::rollout::RolloutPolicy::new(
                self.nets.clone(),
                &self.obs,
                r,
            ));
        }
        Box::new(AgentPolicy::ensemble(self.nets.clone(), &self.obs))
    }
    fn make_swarm(&self, _: usize, _: u64) -> Option<Box<dyn crate::core::policy::SwarmPolicy>> {
        let r = self.rollout?;
        Some(Box::new(crate::learn::rollout::RolloutSwarm::new(
            self.nets.clone(),
            &self.obs,
            r,
        )))
    }
    fn obs_spec(&self) -> Option<ObsSpec> {
        Some(self.obs.clone())
    }
    fn with_rollout(&self, r: Rollout) -> Option<std::sync::Arc<dyn PolicyFactory>> {
        Some(std::sync::Arc::new(AgentFactory {
            label: format!("{} {}", self.label, r.label()),
            nets: self.nets.clone(),
            obs: self.obs.clone(),
            rollout: Some(r),
        }))
    }
}
