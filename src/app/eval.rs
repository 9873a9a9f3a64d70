//! Evaluation: runs policies on a formation set over the same fixed-seed
//! episodes and reports the figures defined below.
//!
//! Definitions (also in the README):
//! * episode return R: per vehicle, the sum of clipped rewards over the
//!   episode (at most `episode_steps`); an episode's R is the mean over its
//!   vehicles; a formation's R is the mean over its episodes;
//! * normalised score S = (R - R_random) / (R_oracle - R_random), with
//!   R_oracle the best mean return over the oracle's grid of settings;
//! * tracking error: mean distance to the slot from `settle_time` to the end;
//! * time to reach: first time within `reach_distance` of the slot, averaged
//!   over the vehicles that got there (`reached_fraction` says how many did).
//!
//! Every policy sees the same start positions for the same seed index: the
//! episode seed depends only on the master seed and the index.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use serde::Serialize;

use crate::config::eval::{Config, EvalSettings};
use crate::core::env::{prepare, PreparedFormation, SwarmEnv, TRACK_MARGIN_STEPS};
use crate::core::formation::FormationSet;
use crate::core::policy::{
    Beam, BeamSearch, Classical, ClassicalGains, Oracle, OracleSetting, Policy, RandomPolicy,
    SwarmPolicy, VehicleView,
};
use crate::core::rng;
use crate::core::sensors::ObsSpec;
use crate::core::sim::{Action, SimParams, Vec2};

/// Builds one policy instance per vehicle for an episode.
pub trait PolicyFactory: Send + Sync {
    /// Row label in tables and file names.
    fn label(&self) -> String;
    fn make(&self, vehicle: usize, episode_seed: u64) -> Box<dyn Policy>;
    /// Every vehicle's instance at once, deciding in one batch, if this
    /// policy offers that (the same decisions as `make`'s, faster).
    fn make_swarm(&self, _vehicles: usize, _episode_seed: u64) -> Option<Box<dyn SwarmPolicy>> {
        None
    }
    /// The state layout this policy reads, if it is not the plan's (a model
    /// records its own).
    fn obs_spec(&self) -> Option<ObsSpec> {
        None
    }
    /// The same agent deciding by rollouts of itself, if this is an agent.
    fn with_rollout(&self, _: crate::learn::rollout::Rollout) -> Option<Arc<dyn PolicyFactory>> {
        None
    }
}

pub struct RandomFactory;
impl PolicyFactory for RandomFactory {
    fn label(&self) -> String {
        "random".into()
    }
    fn make(&self, vehicle: usize, episode_seed: u64) -> Box<dyn Policy> {
        Box::new(RandomPolicy::new(rng::derive(
            episode_seed,
            "random-policy",
            vehicle as u64,
        )))
    }
}

pub struct ClassicalFactory(pub ClassicalGains);
impl PolicyFactory for ClassicalFactory {
    fn label(&self) -> String {
        "classical".into()
    }
    fn make(&self, _: usize, _: u64) -> Box<dyn Policy> {
        Box::new(Classical::new(self.0))
    }
}

/// The oracle at one grid setting, warm-started (or anchored, for a beam)
/// with the classical gains.
pub struct OracleFactory(pub OracleSetting, pub ClassicalGains);
impl PolicyFactory for OracleFactory {
    fn label(&self) -> String {
        format!("oracle {}", self.0.name)
    }
    fn make(&self, _: usize, _: u64) -> Box<dyn Policy> {
        if self.0.beam > 0 {
            Box::new(Beam::new(BeamSearch {
                width: self.0.beam,
                gains: self.1,
                receding: (!self.0.anchor.is_empty()).then(|| OracleSetting::new(&self.0.anchor)),
                polish: self.0.polish,
            }))
        } else {
            Box::new(Oracle::warm(self.0.clone(), self.1))
        }
    }
}

/// What one episode produced.
#[derive(Debug, Clone)]
pub struct EpisodeStats {
    pub mean_return: f64,
    pub vehicle_returns: Vec<f64>,
    pub tracking_error: f64,
    pub reach_times: Vec<Option<f64>>,
    /// Closest two vehicles came from `settle_time` on, m (NaN for one
    /// vehicle or an episode shorter than that).
    pub min_separation: f64,
    /// Positions of every vehicle at every step (k = 0 ..= steps), if recorded.
    pub flown: Option<Vec<Vec<Vec2>>>,
}

/// Runs one episode of `pf` with one policy instance per vehicle.
pub fn run_episode(
    pf: &PreparedFormation,
    params: &SimParams,
    spec: &ObsSpec,
    seed: u64,
    factory: &dyn PolicyFactory,
    settings: &EvalSettings,
    record: bool,
) -> EpisodeStats {
    let mut env = SwarmEnv::from_prepared(vec![pf.clone()], params.clone(), spec.clone());
    env.reset_with(0, seed);
    let n = env.vehicles();
    let mut swarm = factory.make_swarm(n, seed);
    let mut policies: Vec<Box<dyn Policy>> = match swarm {
        Some(_) => Vec::new(),
        None => (0..n).map(|i| factory.make(i, seed)).collect(),
    };
    let track = pf.track.clone();
    let mut returns = vec![0.0; n];
    let mut reach: Vec<Option<f64>> = vec![None; n];
    let mut err_sum = vec![0.0; n];
    let mut err_count = 0usize;
    let mut flown: Option<Vec<Vec<Vec2>>> =
        record.then(|| env.states().iter().map(|s| vec![s.pos]).collect());
    let settle_step = (settings.settle_time / params.dt).ceil() as usize;
    let mut actions = vec![Action::Idle; n];
    let (mut pos, mut min_sep) = (Vec::with_capacity(n), f64::INFINITY);
    while !env.done() {
        let k = env.step_index();
        // One step's views (they borrow the environment the step moves).
        let views: Vec<VehicleView<'_>> = (0..n)
            .map(|i| VehicleView {
                state: &env.states()[i],
                slot: i,
                k,
                track: &track,
                obs: env.observation(i),
                params,
            })
            .collect();
        match swarm.as_mut() {
            Some(s) => s.act_all(&views, &mut actions),
            None => {
                for ((a, p), view) in actions.iter_mut().zip(&mut policies).zip(&views) {
                    *a = p.act(view);
                }
            }
        }
        drop(views);
        let (rewards, _) = env.step(&actions);
        for (ret, r) in returns.iter_mut().zip(rewards) {
            *ret += r;
        }
        let k1 = env.step_index();
        let t1 = k1 as f64 * params.dt;
        for (i, s) in env.states().iter().enumerate() {
            let d = (s.pos - track.pos(i, k1)).norm();
            if reach[i].is_none() && d <= settings.reach_distance {
                reach[i] = Some(t1);
            }
            if k1 >= settle_step {
                err_sum[i] += d;
            }
            if let Some(f) = flown.as_mut() {
                f[i].push(s.pos);
            }
        }
        if k1 >= settle_step {
            err_count += 1;
            pos.clear();
            pos.extend(env.states().iter().map(|s| s.pos));
            if let Some((d, _, _)) = crate::core::sim::closest_pair(&pos) {
                min_sep = min_sep.min(d);
            }
        }
    }
    let mean_return = returns.iter().sum::<f64>() / n as f64;
    let tracking_error = if err_count > 0 {
        err_sum.iter().sum::<f64>() / (n * err_count) as f64
    } else {
        f64::NAN
    };
    EpisodeStats {
        mean_return,
        vehicle_returns: returns,
        tracking_error,
        reach_times: reach,
        min_separation: if min_sep.is_finite() {
            min_sep
        } else {
            f64::NAN
        },
        flown,
    }
}

/// One line of the results table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub formation: String,
    pub feasible: Option<bool>,
    pub policy: String,
    /// For oracle rows: the grid setting this row is (or, for the summary
    /// row, the one that won).
    pub setting: Option<String>,
    pub horizon_s: Option<f64>,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    /// Normalised score; absent unless both random and oracle were run.
    pub score: Option<f64>,
    pub tracking_error_m: f64,
    pub time_to_reach_s: Option<f64>,
    pub reached_fraction: f64,
    /// Closest two vehicles came after `settle_time`, over every episode, m.
    pub min_separation_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub set: String,
    pub sensor: String,
    pub seeds: usize,
    pub master_seed: u64,
    pub episode_steps: usize,
    pub dt: f64,
    pub rows: Vec<Row>,
    /// Every oracle grid setting on every formation.
    pub oracle_grid: Vec<Row>,
    /// Per policy, the distribution over the formations.
    pub summary: Vec<crate::app::summary::PolicySummary>,
}

/// The first episode's flown paths of one (formation, policy label).
pub type Trajectory = (String, String, Vec<Vec<Vec2>>);

/// What to run.
pub struct EvalPlan {
    pub set_name: String,
    pub set: FormationSet,
    pub config: Config,
    pub spec: ObsSpec,
    /// Non-oracle policies, in table order.
    pub policies: Vec<Arc<dyn PolicyFactory>>,
    /// Run the oracle grid too.
    pub oracle: bool,
    pub jobs: usize,
    pub progress: bool,
    /// Record the first episode's flown paths (for trajectory PNGs).
    pub record: bool,
    /// Read and add oracle episodes here (see [`crate::app::oracle_cache`]).
    pub oracle_cache: Option<std::sync::Arc<crate::app::oracle_cache::OracleCache>>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

struct Unit {
    factory: Arc<dyn PolicyFactory>,
    oracle: Option<OracleSetting>,
}

/// Runs every (formation, unit, seed) job on `plan.jobs` threads; results
/// are stored by job index, so the schedule never changes a figure.
fn run_jobs(
    plan: &EvalPlan,
    prepared: &[PreparedFormation],
    units: &[Unit],
    jobs: &[(usize, usize, usize)],
) -> Vec<Option<EpisodeStats>> {
    let cfg = &plan.config;
    let params = &cfg.sim;
    let seed_of = |s: usize| rng::derive(cfg.eval.seed, "eval-episode", s as u64);
    let record = |s: usize| plan.record && s == 0;
    let keys: Vec<u64> = match &plan.oracle_cache {
        Some(_) => prepared
            .iter()
            .map(|pf| crate::app::oracle_cache::key(pf, params, &cfg.eval))
            .collect(),
        None => Vec::new(),
    };
    // Oracle episodes already in the cache are not run again (a recorded
    // episode is, since the cache keeps no paths).
    let cached = |&(f, u, s): &(usize, usize, usize)| -> Option<EpisodeStats> {
        let cache = plan.oracle_cache.as_ref()?;
        let setting = units[u].oracle.as_ref()?;
        if record(s) {
            return None;
        }
        cache.get(keys[f], &setting.name, seed_of(s))
    };
    let initial: Vec<Option<EpisodeStats>> = jobs.iter().map(cached).collect();
    let todo: Vec<usize> = (0..jobs.len()).filter(|&j| initial[j].is_none()).collect();
    let results: Mutex<Vec<Option<EpisodeStats>>> = Mutex::new(initial);
    let next = AtomicUsize::new(0);
    let bar = crate::app::progress_bar(
        plan.progress,
        todo.len(),
        "{prefix} [{bar:40}] {pos}/{len} episodes, {elapsed} elapsed, eta {eta}",
        "eval".into(),
    );
    std::thread::scope(|sc| {
        for _ in 0..plan.jobs.max(1) {
            sc.spawn(|| {
                while let Some(&j) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let (f, u, s) = jobs[j];
                    let seed = seed_of(s);
                    let fac = units[u].factory.as_ref();
                    // A model reads the state layout it was trained with.
                    let spec = fac.obs_spec().unwrap_or_else(|| plan.spec.clone());
                    let st =
                        run_episode(&prepared[f], params, &spec, seed, fac, &cfg.eval, record(s));
                    if let (Some(c), Some(o)) = (&plan.oracle_cache, &units[u].oracle) {
                        c.put(keys[f], &prepared[f].formation.name, &o.name, seed, &st);
                    }
                    results.lock().unwrap_or_else(|e| e.into_inner())[j] = Some(st);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    results.into_inner().unwrap_or_else(|e| e.into_inner())
}

/// One unit's row over its episodes of one formation (score filled in
/// later), and the first episode's flown trajectory.
fn unit_row(
    pf: &PreparedFormation,
    unit: &Unit,
    eps: Vec<EpisodeStats>,
    params: &SimParams,
) -> (Row, Option<Vec<Vec<Vec2>>>) {
    let dt = params.dt;
    let seeds = eps.len();
    let returns: Vec<f64> = eps.iter().map(|e| e.mean_return).collect();
    let (m, sd) = mean_std(&returns);
    let err = eps.iter().map(|e| e.tracking_error).sum::<f64>() / seeds as f64;
    let times: Vec<f64> = eps
        .iter()
        .flat_map(|e| e.reach_times.iter().flatten().copied())
        .collect();
    let total: usize = eps.iter().map(|e| e.reach_times.len()).sum();
    let label = unit.factory.label();
    let seps: Vec<f64> = eps
        .iter()
        .map(|e| e.min_separation)
        .filter(|d| !d.is_nan())
        .collect();
    let flown = eps.into_iter().next().and_then(|e| e.flown);
    let row = Row {
        formation: pf.formation.name.clone(),
        feasible: pf.formation.feasible,
        policy: if unit.oracle.is_some() {
            "oracle".into()
        } else {
            label
        },
        setting: unit.oracle.as_ref().map(|s| s.name.clone()),
        horizon_s: unit
            .oracle
            .as_ref()
            .map(|s| s.horizon_steps(params) as f64 * dt),
        episodes: seeds,
        mean_return: m,
        std_return: sd,
        score: None,
        tracking_error_m: err,
        time_to_reach_s: if times.is_empty() {
            None
        } else {
            Some(times.iter().sum::<f64>() / times.len() as f64)
        },
        reached_fraction: times.len() as f64 / total.max(1) as f64,
        min_separation_m: {
            let m = seps.iter().copied().fold(f64::INFINITY, f64::min);
            m.is_finite().then_some(m)
        },
    };
    (row, flown)
}

/// The label a unit's trajectories are filed under.
fn row_label(unit: &Unit) -> String {
    unit.factory.label()
}

/// Runs the plan; returns the report and the recorded first-episode
/// trajectories per (formation, unit label).
pub fn run(plan: &EvalPlan) -> (Report, Vec<Trajectory>) {
    let cfg = &plan.config;
    let params = &cfg.sim;
    let extra = TRACK_MARGIN_STEPS.max(plan.spec.preview.iter().copied().max().unwrap_or(0) + 1);
    let prepared: Vec<PreparedFormation> = plan
        .set
        .formations
        .iter()
        .map(|f| prepare(f, params, extra))
        .collect();
    let mut units: Vec<Unit> = plan
        .policies
        .iter()
        .map(|f| Unit {
            factory: f.clone(),
            oracle: None,
        })
        .collect();
    if plan.oracle {
        for s in cfg.oracle.settings() {
            units.push(Unit {
                factory: Arc::new(OracleFactory(s.clone(), cfg.classical)),
                oracle: Some(s),
            });
        }
    }
    let seeds = cfg.eval.seeds;
    let jobs: Vec<(usize, usize, usize)> = (0..prepared.len())
        .flat_map(|f| (0..units.len()).flat_map(move |u| (0..seeds).map(move |s| (f, u, s))))
        .collect();
    let mut results = run_jobs(plan, &prepared, &units, &jobs);

    let mut rows = Vec::new();
    let mut grid_rows = Vec::new();
    let mut trajectories = Vec::new();
    let dt = params.dt;
    for (fi, pf) in prepared.iter().enumerate() {
        let mut per_unit: Vec<Row> = Vec::new();
        for (ui, unit) in units.iter().enumerate() {
            let base = (fi * units.len() + ui) * seeds;
            let eps: Vec<EpisodeStats> = (0..seeds)
                .map(|s| results[base + s].take().expect("every job ran"))
                .collect();
            let (row, flown) = unit_row(pf, unit, eps, params);
            if let Some(f) = flown {
                trajectories.push((pf.formation.name.clone(), row_label(unit), f));
            }
            per_unit.push(row);
        }
        let (grid, others): (Vec<Row>, Vec<Row>) =
            per_unit.into_iter().partition(|r| r.setting.is_some());
        let best = grid
            .iter()
            .max_by(|a, b| a.mean_return.total_cmp(&b.mean_return))
            .cloned();
        let r_random = others
            .iter()
            .find(|r| r.policy == "random")
            .map(|r| r.mean_return);
        let mut table: Vec<Row> = others;
        if let Some(b) = &best {
            table.push(b.clone());
        }
        let score = |r: &Row| match (r_random, &best) {
            (Some(rr), Some(b)) if (b.mean_return - rr).abs() > 1e-9 => {
                Some((r.mean_return - rr) / (b.mean_return - rr))
            }
            _ => None,
        };
        for mut r in table {
            r.score = score(&r);
            rows.push(r);
        }
        for mut r in grid {
            r.score = score(&r);
            grid_rows.push(r);
        }
    }
    // Keep only trajectories of table rows: non-oracle units and the winning oracle setting.
    trajectories.retain(|(f, label, _)| {
        !label.starts_with("oracle ")
            || rows.iter().any(|r| {
                &r.formation == f && r.setting.as_deref().is_some_and(|s| label.ends_with(s))
            })
    });
    let report = Report {
        set: plan.set_name.clone(),
        sensor: {
            let mut models: Vec<String> = plan
                .policies
                .iter()
                .filter_map(|p| p.obs_spec().map(|o| o.sensor.to_string()))
                .collect();
            models.sort();
            models.dedup();
            if models.len() > 1 {
                format!("each model its own ({})", models.join(", "))
            } else {
                plan.spec.sensor.to_string()
            }
        },
        seeds,
        master_seed: cfg.eval.seed,
        episode_steps: params.episode_steps,
        dt,
        summary: crate::app::summary::summarise(&rows),
        rows,
        oracle_grid: grid_rows,
    };
    (report, trajectories)
}

/// The row's policy name, with the oracle setting when there is one.
fn row_name(r: &Row, quote: &str) -> String {
    match &r.setting {
        Some(set) => format!("{} {quote}{set}{quote}", r.policy),
        None => r.policy.clone(),
    }
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map(|x| format!("{x:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

/// Human-readable table of the report's rows.
pub fn format_table(rows: &[Row]) -> String {
    // Columns as wide as their longest entry, so long labels (an agent's
    // rollouts) keep the figures aligned.
    let fw = rows.iter().map(|r| r.formation.len()).fold(20, usize::max);
    let pw = rows
        .iter()
        .map(|r| row_name(r, "").len())
        .fold(24, usize::max);
    let mut s = format!(
        "{:<fw$} {:<pw$} {:>9} {:>7} {:>7} {:>9} {:>9} {:>7}\n",
        "formation", "policy", "return", "std", "S", "err(m)", "reach(s)", "reached"
    );
    for r in rows {
        let name = row_name(r, "");
        s += &format!(
            "{:<fw$} {:<pw$} {:>9.1} {:>7.1} {:>7} {:>9.2} {:>9} {:>6.0}%\n",
            r.formation,
            name,
            r.mean_return,
            r.std_return,
            opt(r.score, 3),
            r.tracking_error_m,
            opt(r.time_to_reach_s, 1),
            r.reached_fraction * 100.0
        );
    }
    s
}

fn write_csv(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "formation",
        "feasible",
        "policy",
        "setting",
        "horizon_s",
        "episodes",
        "mean_return",
        "std_return",
        "score",
        "tracking_error_m",
        "time_to_reach_s",
        "reached_fraction",
        "min_separation_m",
    ])?;
    for r in rows {
        let o = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
        w.write_record([
            r.formation.clone(),
            r.feasible.map(|b| b.to_string()).unwrap_or_default(),
            r.policy.clone(),
            r.setting.clone().unwrap_or_default(),
            o(r.horizon_s),
            r.episodes.to_string(),
            r.mean_return.to_string(),
            r.std_return.to_string(),
            o(r.score),
            r.tracking_error_m.to_string(),
            o(r.time_to_reach_s),
            r.reached_fraction.to_string(),
            o(r.min_separation_m),
        ])?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    crate::service::files::write_atomic(path, &bytes)?;
    Ok(())
}

/// The results table as Markdown (for the README and issue notes).
pub fn markdown_table(report: &Report) -> String {
    let mut s = format!(
        "Set `{}`, sensor `{}`, {} episodes per row (master seed {}), {} steps of {} s.\n\n",
        report.set,
        report.sensor,
        report.seeds,
        report.master_seed,
        report.episode_steps,
        report.dt
    );
    s += "| formation | feasible | policy | return (mean ± std) | S | tracking error (m) | time to 1 m (s) | reached | min separation (m) |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    for r in &report.rows {
        let name = row_name(r, "`");
        let feas = match r.feasible {
            Some(true) => "yes",
            Some(false) => "no",
            None => "?",
        };
        s += &format!(
            "| {} | {} | {} | {:.1} ± {:.1} | {} | {:.2} | {} | {:.0}% | {} |\n",
            r.formation,
            feas,
            name,
            r.mean_return,
            r.std_return,
            opt(r.score, 3),
            r.tracking_error_m,
            opt(r.time_to_reach_s, 1),
            r.reached_fraction * 100.0,
            opt(r.min_separation_m, 2)
        );
    }
    s
}

/// The oracle's mean return per formation (rows) and grid setting (columns).
pub fn markdown_grid(report: &Report) -> String {
    let mut settings: Vec<(String, f64)> = Vec::new();
    for r in &report.oracle_grid {
        let name = r.setting.clone().unwrap_or_default();
        if !settings.iter().any(|(n, _)| *n == name) {
            settings.push((name, r.horizon_s.unwrap_or(f64::NAN)));
        }
    }
    let mut formations: Vec<&str> = Vec::new();
    for r in &report.oracle_grid {
        if !formations.contains(&r.formation.as_str()) {
            formations.push(&r.formation);
        }
    }
    let mut s = String::from("| setting | horizon (s) |");
    for f in &formations {
        s += &format!(" {f} |");
    }
    s += "\n|---|---|";
    s += &"---|".repeat(formations.len());
    s += "\n";
    for (name, h) in &settings {
        s += &format!("| `{name}` | {h:.1} |");
        for f in &formations {
            let r = report
                .oracle_grid
                .iter()
                .find(|r| r.formation == *f && r.setting.as_deref() == Some(name));
            let best = report
                .rows
                .iter()
                .any(|b| b.formation == *f && b.setting.as_deref() == Some(name));
            match r {
                Some(r) if best => s += &format!(" **{:.1}** |", r.mean_return),
                Some(r) => s += &format!(" {:.1} |", r.mean_return),
                None => s += " - |",
            }
        }
        s += "\n";
    }
    s
}

/// A safe file-name fragment.
pub fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes eval.json, eval.csv, eval.md, oracle_grid.csv/.md and one trajectory PNG per
/// formation and table policy into `dir`; returns the files written.
pub fn write_outputs(
    dir: &Path,
    report: &Report,
    trajectories: &[Trajectory],
    set: &FormationSet,
    params: &SimParams,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut written = Vec::new();
    let json = dir.join("eval.json");
    crate::service::files::write_atomic(&json, serde_json::to_string_pretty(report)?.as_bytes())?;
    written.push(json);
    let csv = dir.join("eval.csv");
    write_csv(&csv, &report.rows)?;
    written.push(csv);
    let md = dir.join("eval.md");
    crate::service::files::write_atomic(&md, markdown_table(report).as_bytes())?;
    written.push(md);
    let md = dir.join("summary.md");
    let text = format!(
        "Set `{}`, {} episodes per formation and policy (master seed {}).\n\n{}",
        report.set,
        report.seeds,
        report.master_seed,
        crate::app::summary::markdown(&report.summary)
    );
    crate::service::files::write_atomic(&md, text.as_bytes())?;
    written.push(md);
    let scores = crate::app::summary::scores(&report.rows);
    if scores.iter().any(|(_, s)| !s.is_empty()) {
        let png = dir.join("score_distribution.png");
        let title = format!(
            "S per formation: {} ({} formations)",
            report.set,
            set.formations.len()
        );
        crate::app::plot::score_cdf(&png, &title, &scores)?;
        written.push(png);
    }
    if !report.oracle_grid.is_empty() {
        let g = dir.join("oracle_grid.csv");
        write_csv(&g, &report.oracle_grid)?;
        written.push(g);
        let g = dir.join("oracle_grid.md");
        crate::service::files::write_atomic(&g, markdown_grid(report).as_bytes())?;
        written.push(g);
    }
    for (formation, label, flown) in trajectories {
        let Some(f) = set.get(formation) else {
            continue;
        };
        let track = crate::core::formation::SlotTrack::new(
            f,
            params.start_time,
            params.dt,
            params.episode_steps + 1,
        );
        let slots: Vec<&[Vec2]> = (0..track.slots).map(|i| track.path(i)).collect();
        let policy = if label.starts_with("oracle ") {
            "oracle".to_string()
        } else {
            label.clone()
        };
        let row = report
            .rows
            .iter()
            .find(|r| &r.formation == formation && r.policy == policy);
        let ret = row
            .map(|r| format!(", R = {:.1}", r.mean_return))
            .unwrap_or_default();
        let title = format!(
            "{formation}: {label} ({} sensor, seed 0{ret})",
            report.sensor
        );
        let out = dir.join(format!("traj_{}_{}.png", slug(formation), slug(&policy)));
        crate::app::plot::trajectories(&out, &title, &slots, Some(flown))?;
        written.push(out);
    }
    Ok(written)
}
