//! The offline commands: `formations`, `eval` and `train`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::app::cli::*;
use crate::app::eval::{self, ClassicalFactory, EvalPlan, PolicyFactory, RandomFactory};
use crate::app::train::{train, AgentFactory, TrainOptions};
use crate::config::eval::Config;
use crate::core::diag::SourceErrors;
use crate::core::formation::{Formation, FormationSet, SetName, SlotTrack};
use crate::core::sensors::SensorKind;
use crate::core::sim::Action;
use crate::learn::rollout::Rollout;
use crate::learn::Preset;
use crate::service::files;

pub(super) fn load_config(path: &Option<PathBuf>) -> Result<Config, CliError> {
    Ok(match path {
        Some(p) => files::load_eval_config(p)?,
        None => Config::embedded(),
    })
}

pub(super) fn formations(a: FormationsArgs) -> Result<(), CliError> {
    match a.action {
        FormationsAction::List { set, source } => {
            let sets: Vec<(String, FormationSet)> = if set == "all" {
                let mut v = Vec::new();
                for s in files::library_sets(source.formations.as_deref()) {
                    v.push((s.dir().to_string(), source.load(s.dir())?));
                }
                v
            } else {
                vec![(set.clone(), source.load(&set)?)]
            };
            println!(
                "{:<6} {:<22} {:>8} {:<11} {:<10} description",
                "set", "name", "vehicles", "kind", "feasible"
            );
            for (name, s) in sets {
                for f in &s.formations {
                    let feas = match f.feasible {
                        Some(true) => "yes",
                        Some(false) => "no",
                        None => "?",
                    };
                    println!(
                        "{:<6} {:<22} {:>8} {:<11} {:<10} {}",
                        name,
                        f.name,
                        f.vehicles,
                        f.kind_name(),
                        feas,
                        f.description
                    );
                }
            }
            Ok(())
        }
        FormationsAction::Check { paths } => {
            let mut errs = Vec::new();
            let mut ok = 0usize;
            let mut check_set = |r: Result<FormationSet, SourceErrors>| match r {
                Ok(s) => ok += s.len(),
                Err(e) => errs.extend(e.0),
            };
            if paths.is_empty() {
                check_set(FormationSet::embedded(SetName::Train));
                check_set(FormationSet::embedded(SetName::Test));
                check_set(FormationSet::embedded(SetName::Swarm));
            }
            for p in &paths {
                if p.is_dir() {
                    check_set(files::load_formation_dir(p));
                } else {
                    check_set(
                        files::load_formation(p).map(|f| FormationSet::new(vec![Arc::new(f)])),
                    );
                }
            }
            if errs.is_empty() {
                println!("{ok} formation(s) OK");
                Ok(())
            } else {
                Err(CliError::Config(SourceErrors(errs)))
            }
        }
        FormationsAction::Generate {
            family,
            seed,
            count,
            out,
            a_max,
        } => generate_cmd(&family, seed, count, &out, a_max),
        FormationsAction::Plot {
            formation,
            out,
            duration,
            source,
        } => {
            if !(duration.is_finite() && duration > 0.0 && duration <= 3600.0) {
                return Err(CliError::Usage(format!(
                    "--duration {duration}: give 0 < seconds <= 3600"
                )));
            }
            let f: Arc<Formation> = if Path::new(&formation).is_file() {
                Arc::new(files::load_formation(Path::new(&formation))?)
            } else {
                let lib = files::sitl_library(source.formations.as_deref())?;
                lib.get(&formation).cloned().ok_or_else(|| {
                    CliError::Usage(format!(
                        "no formation `{formation}`; available: {}",
                        lib.names().join(", ")
                    ))
                })?
            };
            let out = out.unwrap_or_else(|| PathBuf::from(format!("{}.png", eval::slug(&f.name))));
            let dt = 0.05;
            let track = SlotTrack::new(&f, 0.0, dt, (duration / dt).round() as usize + 1);
            let slots: Vec<_> = (0..track.slots).map(|i| track.path(i)).collect();
            let title = format!("{} ({} vehicles, {:.0} s)", f.name, f.vehicles, duration);
            crate::app::plot::trajectories(&out, &title, &slots, None)?;
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}

pub(super) fn eval_cmd(a: EvalArgs) -> Result<(), CliError> {
    let mut config = load_config(&a.config)?;
    if let Some(s) = a.seeds {
        if s == 0 {
            return Err(CliError::Usage("--seeds must be at least 1".into()));
        }
        config.eval.seeds = s;
    }
    if let Some(s) = a.seed {
        config.eval.seed = s;
    }
    let mut set = a.source.load(&a.set)?;
    if let Some(name) = &a.formation {
        set = set.select(name).map_err(CliError::Usage)?;
    }
    let (policies, oracle, mut sensors) = eval_policies(&a, &config)?;
    sensors.dedup();
    let sensor = match (a.sensor, sensors.as_slice()) {
        (Some(s), _) => s,
        (None, [one]) => *one,
        (None, _) => SensorKind::Localization,
    };
    let spec = config.sensors.paper_spec(sensor);
    let jobs = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let plan = EvalPlan {
        set_name: a.set.clone(),
        set,
        config,
        spec,
        policies,
        oracle,
        jobs,
        progress: true,
        record: !a.no_plots,
        oracle_cache: a
            .oracle_cache
            .clone()
            .map(|d| Arc::new(crate::app::oracle_cache::OracleCache::new(d))),
    };
    let started = std::time::Instant::now();
    let (report, traj) = eval::run(&plan);
    print!("{}", eval::format_table(&report.rows));
    if plan.set.formations.len() > 1 {
        print!("\n{}", crate::app::summary::text(&report.summary));
    }
    if let Some(c) = &plan.oracle_cache {
        c.save()?;
    }
    let trajs = if a.no_plots { Vec::new() } else { traj };
    let written = eval::write_outputs(&a.out, &report, &trajs, &plan.set, &plan.config.sim)?;
    eprintln!(
        "{} episodes in {:.1} s; wrote {} files to {}",
        count_episodes(&report),
        started.elapsed().as_secs_f64(),
        written.len(),
        a.out.display()
    );
    Ok(())
}

pub(super) fn train_cmd(a: TrainArgs) -> Result<(), CliError> {
    // A preset is a name or a JSON file holding a Preset (for experiments:
    // `swarmgate train --preset my.json`; model files record it either way).
    let preset = if a.preset.ends_with(".json") {
        files::load_preset(Path::new(&a.preset))?
    } else {
        Preset::by_name(&a.preset).ok_or_else(|| {
            CliError::Usage(format!(
                "--preset `{}`: use paper, paper-relative, tuned or a preset .json file",
                a.preset
            ))
        })?
    };
    let config = load_config(&a.config)?;
    let set = a.source.load(&a.set)?;
    let episodes = a.episodes.unwrap_or(if preset.name.starts_with("paper") {
        1500
    } else {
        900
    });
    if episodes == 0 {
        return Err(CliError::Usage("--episodes must be at least 1".into()));
    }
    let max = crate::learn::model::MAX_MEMBERS;
    if !(1..=max).contains(&a.members) {
        return Err(CliError::Usage(format!(
            "--members {}: give 1 to {max}",
            a.members
        )));
    }
    let validate_every = match (a.validate_every, preset.name.as_str()) {
        (Some(0), _) => None,
        (Some(n), _) => Some(n),
        (None, "paper" | "paper-relative") => None,
        (None, _) => Some(25),
    };
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "train-out/{}-{}.safetensors",
            preset.name, a.sensor
        ))
    });
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let opts = TrainOptions {
        preset,
        sensor: a.sensor,
        episodes,
        seed: a.seed,
        model_out: out,
        config,
        set,
        validate_every,
        validation_seeds: a.validation_seeds.max(1),
        randomise: {
            if !(a.randomise_shift.is_finite() && (0.0..=1e4).contains(&a.randomise_shift)) {
                return Err(CliError::Usage(format!(
                    "--randomise-shift {}: give 0 to 10000 m",
                    a.randomise_shift
                )));
            }
            crate::core::env::Randomise {
                shift: a.randomise_shift,
                quarter_turns: a.randomise_turns,
            }
        },
        validation_set: match &a.validation_set {
            Some(v) => Some(a.source.load(v)?),
            None => None,
        },
        checkpoints: a.checkpoints.clone(),
        jobs: a.jobs,
        members: a.members,
        progress: true,
        command,
    };
    let s = train(&opts)?;
    println!(
        "trained {} / {}: {} episodes, {} transitions, {} updates in {:.1} s ({:.0} env steps/s, {:.0} transitions/s)",
        s.preset, s.sensor, s.episodes, s.transitions, s.updates, s.wall_time_s, s.env_steps_per_s, s.transitions_per_s
    );
    for m in &s.members {
        println!(
            "{}final smoothed return {:.1}; episodes to 90%: {}; kept episode {}{}",
            if s.members.len() > 1 {
                format!("member seed {}: ", m.seed)
            } else {
                String::new()
            },
            m.final_smoothed_return,
            m.episodes_to_90pct
                .map(|e| e.to_string())
                .unwrap_or_else(|| "-".into()),
            m.selected_episode,
            m.selected_validation_return
                .map(|v| format!(" (validation return {v:.1})"))
                .unwrap_or_default()
        );
    }
    println!("wrote {}, {}, {}", s.model, s.csv, s.png);
    Ok(())
}

/// `--policy`'s factories, whether the oracle is asked for, and the
/// sensors the agents read.
type Policies = (Vec<Arc<dyn PolicyFactory>>, bool, Vec<SensorKind>);

fn eval_policies(a: &EvalArgs, config: &Config) -> Result<Policies, CliError> {
    let mut policies: Vec<Arc<dyn PolicyFactory>> = Vec::new();
    let mut oracle = false;
    let mut sensors: Vec<SensorKind> = Vec::new();
    let rollout = rollout_settings(a, config)?;
    for p in &a.policy {
        // An agent flies as the SITL flies it, with rollouts of itself;
        // @greedy is its network alone, @rollout says the default aloud.
        let p = p.trim();
        let (name, mode) = if let Some(n) = p.strip_suffix("@rollout") {
            (n.trim(), Some(true))
        } else if let Some(n) = p.strip_suffix("@greedy") {
            (n.trim(), Some(false))
        } else {
            (p, None)
        };
        let before = policies.len();
        match name {
            "random" => policies.push(Arc::new(RandomFactory)),
            "classical" => policies.push(Arc::new(ClassicalFactory(config.classical))),
            "oracle" => oracle = true,
            "agent" => {
                // The shipped model for the sensor (compiled in).
                let sensor = a.sensor.unwrap_or(SensorKind::Localization);
                let model = crate::learn::shipped_model(sensor).map_err(|e| CliError::Runtime(e.into()))?;
                model.check_compatible("shipped model", sensor, &config.sim).map_err(|e| CliError::Usage(e.to_string()))?;
                sensors.push(sensor);
                policies.push(Arc::new(AgentFactory::from_model(format!("agent ({} {})", model.info.preset, sensor), &model)));
            }
            other if other.contains('+') => {
                let (factory, sensor) = ensemble_policy(other, a.sensor, config)?;
                sensors.push(sensor);
                policies.push(Arc::new(factory));
            }
            other if other.ends_with(".safetensors") => {
                let model = load_policy_model(other, a.sensor, config)?;
                let stem = Path::new(other).file_stem().and_then(|s| s.to_str()).unwrap_or("model").to_string();
                sensors.push(model.info.obs.sensor);
                policies.push(Arc::new(AgentFactory::from_model(format!("{} ({})", model.info.preset, stem), &model)));
            }
            other => {
                return Err(CliError::Usage(format!(
                    "--policy: unknown policy `{other}` (random, classical, oracle, agent, a .safetensors model, or models joined by + for their ensemble; an agent may end in @greedy or @rollout)"
                )))
            }
        }
        let improved = policies[before..]
            .first()
            .and_then(|f| f.with_rollout(rollout));
        match (mode, improved) {
            (Some(_), None) => {
                return Err(CliError::Usage(format!(
                    "--policy `{p}`: @greedy and @rollout follow an agent (agent, a .safetensors model or an ensemble)"
                )))
            }
            (None | Some(true), Some(f)) => {
                policies.pop();
                policies.push(f);
            }
            _ => {}
        }
    }
    Ok((policies, oracle, sensors))
}

/// A model file for `--policy`, checked against the sensor asked for (or
/// its own) and the simulation it will fly in.
fn load_policy_model(
    path: &str,
    sensor: Option<SensorKind>,
    config: &Config,
) -> Result<crate::learn::model::Model, CliError> {
    let model = files::load_model(Path::new(path)).map_err(|e| CliError::Usage(e.to_string()))?;
    let sensor = sensor.unwrap_or(model.info.obs.sensor);
    model
        .check_compatible(path, sensor, &config.sim)
        .map_err(|e| CliError::Usage(e.to_string()))?;
    Ok(model)
}

/// The rollouts every agent of `--policy` flies (unless `@greedy`), checked.
fn rollout_settings(a: &EvalArgs, config: &Config) -> Result<Rollout, CliError> {
    let text = a.rollout_horizon.as_deref().map(str::trim);
    let seconds = match text {
        None => Some(crate::learn::rollout::DEFAULT_HORIZON_S),
        Some("end") => None,
        Some(t) => Some(t.parse::<f64>().unwrap_or(f64::NAN)),
    };
    let horizon = match seconds {
        None => usize::MAX,
        Some(s) if s.is_finite() && s >= config.sim.dt => (s / config.sim.dt).round() as usize,
        Some(_) => {
            let dt = config.sim.dt;
            let t = text.unwrap_or_default();
            return Err(CliError::Usage(format!(
                "--rollout-horizon {t}: must be `end` or a number of seconds >= one control step ({dt} s)"
            )));
        }
    };
    if !(1..=Action::COUNT).contains(&a.rollout_candidates) {
        return Err(CliError::Usage(format!(
            "--rollout-candidates {}: must be 1 to {}",
            a.rollout_candidates,
            Action::COUNT
        )));
    }
    let within = match a.rollout_within {
        None => 0.0,
        Some(m) if m.is_finite() && m > 0.0 && m < 2.0 => m,
        Some(m) => {
            return Err(CliError::Usage(format!(
                "--rollout-within {m}: must be a distance in metres above 0 and below 2 (the reward's clip)"
            )))
        }
    };
    let holds = Rollout::holds_of(&a.rollout_holds, config.sim.dt)
        .map_err(|e| CliError::Usage(format!("--rollout-holds {e}")))?;
    Ok(Rollout {
        horizon,
        candidates: a.rollout_candidates,
        within,
        holds,
    })
}

/// `A.safetensors+B.safetensors+...`: the members' ensemble. Every member
/// must read the same state vector (sensor, layout, scales), or their Q
/// values would answer different questions.
fn ensemble_policy(
    spec: &str,
    sensor: Option<SensorKind>,
    config: &Config,
) -> Result<(AgentFactory, SensorKind), CliError> {
    let paths: Vec<&str> = spec.split('+').map(str::trim).collect();
    if paths.len() < 2 || paths.iter().any(|p| !p.ends_with(".safetensors")) {
        return Err(CliError::Usage(format!(
            "--policy `{spec}`: an ensemble is two or more .safetensors models joined by +"
        )));
    }
    let mut models = Vec::with_capacity(paths.len());
    for p in &paths {
        models.push(load_policy_model(p, sensor, config)?);
    }
    let first = &models[0].info.obs;
    if let Some((p, _)) = paths
        .iter()
        .zip(&models)
        .find(|(_, m)| m.info.obs != *first)
    {
        return Err(CliError::Usage(format!(
            "--policy `{spec}`: {p} reads another state vector than {} (sensor, layout or scales); an ensemble's members must read the same one",
            paths[0]
        )));
    }
    let stems: Vec<&str> = paths
        .iter()
        .map(|p| {
            Path::new(p)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("model")
        })
        .collect();
    let factory = AgentFactory {
        label: format!("{} (ensemble {})", models[0].info.preset, stems.join("+")),
        nets: models.iter().flat_map(|m| m.nets()).collect(),
        obs: first.clone(),
        rollout: None,
    };
    Ok((factory, first.sensor))
}

pub(super) fn count_episodes(r: &eval::Report) -> usize {
    let non_oracle = r.rows.iter().filter(|x| x.setting.is_none()).count();
    (non_oracle + r.oracle_grid.len()) * r.seeds
}

fn generate_cmd(
    family: &str,
    seed: u64,
    count: usize,
    out: &Path,
    a_max: f64,
) -> Result<(), CliError> {
    use crate::core::generate::{generate, GenerateError};
    if !(a_max.is_finite() && a_max > 0.0) {
        return Err(CliError::Usage(format!(
            "--a-max {a_max}: must be a positive number"
        )));
    }
    let made = generate(family, seed, count, a_max).map_err(|e| match e {
        GenerateError::Invalid { .. } => CliError::Runtime(e.into()),
        e => CliError::Usage(e.to_string()),
    })?;
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::Usage(format!("--out {}: {e}", out.display())))?;
    for g in &made {
        let path = out.join(format!("{}.toml", g.name));
        files::write_atomic(&path, g.text.as_bytes())
            .map_err(|e| CliError::Usage(format!("--out {}: {e}", path.display())))?;
    }
    let feasible = made.iter().filter(|g| g.feasible).count();
    println!(
        "wrote {} formation(s) to {} ({feasible} feasible, {} infeasible: largest |ax|+|ay| a slot needs over {} s against a_max = {a_max} m/s^2)",
        made.len(),
        out.display(),
        made.len() - feasible,
        crate::core::generate::CHECK_SECONDS
    );
    Ok(())
}
