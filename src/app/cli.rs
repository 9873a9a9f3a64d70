//! The command line (the README lists every command), parsed in two stages as ripgrep
//! does: clap turns arguments into raw values, then each command resolves
//! and validates them (files loaded, names looked up) before any work runs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use clap::{Args, Parser, Subcommand};

use crate::app::eval::{self, ClassicalFactory, EvalPlan, PolicyFactory, RandomFactory};
use crate::app::train::{train, AgentFactory, TrainOptions};
use crate::config::eval::Config;
use crate::core::diag::SourceErrors;
use crate::core::formation::{Formation, FormationSet, SetName, SlotTrack};
use crate::core::sensors::SensorKind;
use crate::learn::Preset;
use crate::service::files;

/// Errors the binary maps to exit codes: 2 for usage and config, 1 for the rest.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Config(#[from] SourceErrors),
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Runtime(#[from] anyhow::Error),
}

impl From<files::LoadError> for CliError {
    fn from(e: files::LoadError) -> Self {
        match e {
            files::LoadError::Source(e) => CliError::Config(e),
            files::LoadError::Usage(e) => CliError::Usage(e),
            files::LoadError::Model(e) => CliError::Usage(e.to_string()),
        }
    }
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Config(_) | CliError::Usage(_) => 2,
            CliError::Runtime(_) => 1,
        }
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "swarmgate",
    version,
    about = "UAV swarm formations with deep-Q-network agents, over MAVLink 2"
)]
pub struct Cli {
    /// Log filter (error, warn, info, debug, trace, or a tracing directive).
    #[arg(long, global = true, default_value = "info")]
    pub log_level: String,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// List, validate and plot formation files.
    Formations(FormationsArgs),
    /// Run policies (random, classical, oracle, models) on a formation set; write JSON/CSV tables and trajectory PNGs.
    Eval(EvalArgs),
    /// Train an agent offline (no network): model, per-episode CSV and learning-curve PNG.
    Train(TrainArgs),
    /// Run the SITL swarm service: N MAVLink 2 vehicles, each flown by its own agent instance.
    Sitl(SitlArgs),
    /// Gateway mode: the agent as the onboard computer of vehicles that live elsewhere.
    Agent(AgentArgs),
    /// Waits for HEARTBEATs on an endpoint: exit 0 once heard (health checks, scripts).
    Ping(PingArgs),
}

#[derive(Args, Debug)]
pub struct PingArgs {
    /// Endpoint to listen on or connect to (tcp:HOST:PORT, udpin:..., udpout:...).
    pub url: String,
    /// Systems to hear (default 1: any one).
    #[arg(long, default_value_t = 1)]
    pub systems: usize,
    /// Give up after this many seconds (exit 1).
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Learner preset: `paper` (exactly the paper), `tuned`, or a preset JSON file.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    #[arg(long, value_enum, default_value_t = SensorKind::Localization)]
    pub sensor: SensorKind,
    /// Training episodes (default: 1500 for paper, as in the paper's Figs. 2-3; 900 for tuned).
    #[arg(long)]
    pub episodes: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model file to write; the CSV, PNG and JSON summary go beside it with the same stem.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Formation set to train on: train (default), or a directory.
    #[arg(long, default_value = "train")]
    pub set: String,
    /// Validate the greedy policy every N episodes on the training formations
    /// and keep the best checkpoint (default: 25 for tuned, off for paper).
    #[arg(long)]
    pub validate_every: Option<usize>,
    /// Episodes per training formation in each validation.
    #[arg(long, default_value_t = 2)]
    pub validation_seeds: usize,
    /// Also write every validated checkpoint to this directory.
    #[arg(long, value_name = "DIR")]
    pub checkpoints: Option<PathBuf>,
    /// TOML configuration (simulation and sensor settings).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub source: FormationSource,
}

#[derive(Args, Debug)]
pub struct SitlArgs {
    /// TOML configuration (default: the shipped config/sitl.toml, compiled in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of vehicles (system ids sysid-base ..).
    #[arg(long, env = "SWARMGATE_VEHICLES")]
    pub vehicles: Option<usize>,
    #[arg(long)]
    pub sysid_base: Option<u8>,
    /// MAVLink endpoint, repeatable, replaces the configured list:
    /// udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcpout:HOST:PORT (or with ://).
    #[arg(
        long = "endpoint",
        value_name = "URL",
        env = "SWARMGATE_ENDPOINTS",
        value_delimiter = ','
    )]
    pub endpoints: Vec<String>,
    /// Simulation time runs this many times faster than wall time.
    #[arg(long, env = "SWARMGATE_SPEEDUP")]
    pub speedup: Option<f64>,
    /// Step as fast as possible (exactly stepped, no wall-clock pacing).
    #[arg(long)]
    pub lockstep: bool,
    /// No in-process agents: vehicles fly external acceleration setpoints
    /// (SET_POSITION_TARGET_LOCAL_NED in PX4 OFFBOARD / ArduPilot GUIDED).
    #[arg(long, env = "SWARMGATE_EXTERNAL")]
    pub external: bool,
    /// Autopilot flavour: ardupilot (default) or px4.
    #[arg(long, env = "SWARMGATE_FLAVOUR")]
    pub flavour: Option<String>,
    /// Trained model (.safetensors); default: the shipped model for --sensor.
    #[arg(long, env = "SWARMGATE_MODEL")]
    pub model: Option<PathBuf>,
    #[arg(long, value_enum)]
    pub sensor: Option<SensorKind>,
    /// Library formation flown in the formation mode (while FORM_ID = -1).
    #[arg(long)]
    pub formation: Option<String>,
    /// Swarm home: LAT,LON,ALT (degrees, degrees, metres AMSL).
    #[arg(long, value_name = "LAT,LON,ALT")]
    pub home: Option<String>,
    /// Telemetry rate override, repeatable: NAME=HZ (e.g. LOCAL_POSITION_NED=10; 0 = off).
    #[arg(long = "rate", value_name = "NAME=HZ")]
    pub rates: Vec<String>,
    /// Record every packet in and out to this .tlog file.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// Arm, take off and fly the formation without a ground station, logging distances to slots.
    /// Keep the parameters and missions GCSs set in DIR/vehicle-SYSID.json
    /// (written atomically), restored at the next start.
    #[arg(long, value_name = "DIR", env = "SWARMGATE_STATE")]
    pub state: Option<PathBuf>,
    #[arg(long)]
    pub demo: bool,
    /// Stop after this many seconds of simulation time.
    #[arg(long)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub source: FormationSource,
}

#[derive(Args, Debug)]
pub struct AgentArgs {
    /// Where the vehicle is: udpout:HOST:PORT towards a swarmgate sitl udpin,
    /// udpin:0.0.0.0:14540 for PX4 SITL, tcp:HOST:5760 for ArduPilot SITL, ...
    #[arg(long, value_name = "URL", env = "SWARMGATE_ENDPOINT")]
    pub endpoint: String,
    /// System id of a vehicle to fly, repeatable (one agent instance each).
    #[arg(
        long = "sysid",
        required = true,
        env = "SWARMGATE_SYSID",
        value_delimiter = ','
    )]
    pub sysids: Vec<u8>,
    /// Library formation to fly.
    #[arg(long, default_value = "figure-eight-5")]
    pub formation: String,
    /// Slot of the first --sysid (the next ones take the following slots; default: sysid - 1).
    #[arg(long)]
    pub slot: Option<usize>,
    /// Start the formation as soon as the vehicle reports its state (else on MAV_CMD_MISSION_START to component 191).
    #[arg(long)]
    pub start: bool,
    /// Keep each agent's parameters, mission and start in DIR/agent-SYSID.json
    /// (written atomically), so a restarted agent rejoins its formation in phase.
    #[arg(long, value_name = "DIR", env = "SWARMGATE_STATE")]
    pub state: Option<PathBuf>,
    #[arg(long, env = "SWARMGATE_MODEL")]
    pub model: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = SensorKind::Localization)]
    pub sensor: SensorKind,
    #[command(flatten)]
    pub source: FormationSource,
}

#[derive(Args, Debug)]
pub struct FormationSource {
    /// Formation library directory holding train/ and test/ (default: the shipped library, compiled in).
    #[arg(long, value_name = "DIR")]
    pub formations: Option<PathBuf>,
}

impl FormationSource {
    /// `set` is `train`, `test`, or a directory of formation files.
    pub fn load(&self, set: &str) -> Result<FormationSet, CliError> {
        Ok(files::formation_set(self.formations.as_deref(), set)?)
    }
}

#[derive(Args, Debug)]
pub struct FormationsArgs {
    #[command(subcommand)]
    pub action: FormationsAction,
}

#[derive(Subcommand, Debug)]
pub enum FormationsAction {
    /// List the formations of a set (name, vehicles, kind, feasibility, description).
    List {
        /// train, test, all, or a directory.
        #[arg(long, default_value = "all")]
        set: String,
        #[command(flatten)]
        source: FormationSource,
    },
    /// Validate formation files or directories (default: the shipped library). Exit code 2 on any error.
    Check { paths: Vec<PathBuf> },
    /// Draw every slot's path to a PNG.
    Plot {
        /// A formation name from the library, or a formation file.
        formation: String,
        /// Output PNG (default: <name>.png).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seconds of formation time to draw.
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        #[command(flatten)]
        source: FormationSource,
    },
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Comma-separated policies: random, classical, oracle (the oracle grid),
    /// agent (the shipped model for --sensor), or .safetensors model files.
    #[arg(long, default_value = "random,classical,oracle", value_delimiter = ',')]
    pub policy: Vec<String>,
    /// Formation set: train, test, a directory, or one formation file.
    #[arg(long, default_value = "test")]
    pub set: String,
    /// Only this formation of the set.
    #[arg(long)]
    pub formation: Option<String>,
    /// Episodes per formation and policy (default: the config's eval.seeds).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Master seed (default: the config's eval.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Sensor whose state the agents see (default: the models' own; baselines read the true state).
    #[arg(long, value_enum)]
    pub sensor: Option<SensorKind>,
    /// TOML configuration (default: the shipped config/eval.toml, compiled in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory for eval.json, eval.csv, oracle_grid.csv and PNGs.
    #[arg(long, default_value = "eval-out")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Do not write trajectory PNGs.
    #[arg(long)]
    pub no_plots: bool,
    #[command(flatten)]
    pub source: FormationSource,
}

pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Formations(a) => formations(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Train(a) => train_cmd(a),
        Command::Sitl(a) => sitl_cmd(a),
        Command::Agent(a) => agent_cmd(a),
        Command::Ping(a) => ping_cmd(a),
    }
}

/// The formation library the SITL flies (see [`files::sitl_library`]).
pub fn sitl_library(source: &FormationSource) -> Result<FormationSet, CliError> {
    Ok(files::sitl_library(source.formations.as_deref())?)
}

/// Resolves `swarmgate sitl` flags over the configuration (stage two of
/// the parse: files loaded and checked before anything binds a socket).
pub fn sitl_options(a: &SitlArgs) -> Result<crate::service::SitlOptions, CliError> {
    use crate::service::SitlConfig;
    let mut cfg = match &a.config {
        Some(p) => files::load_sitl_config(p)?,
        None => SitlConfig::embedded(),
    };
    let s = &mut cfg.swarm;
    if let Some(v) = a.vehicles {
        s.vehicles = v;
    }
    if let Some(v) = a.sysid_base {
        s.sysid_base = v;
    }
    if s.vehicles == 0 || s.sysid_base == 0 || s.sysid_base as usize + s.vehicles - 1 > 254 {
        return Err(CliError::Usage(format!(
            "--vehicles {} from --sysid-base {} do not fit in system ids 1..=254",
            s.vehicles, s.sysid_base
        )));
    }
    if let Some(f) = &a.flavour {
        s.flavour = f.parse().map_err(CliError::Usage)?;
    }
    if let Some(x) = a.sensor {
        s.sensor = x;
    }
    if let Some(f) = &a.formation {
        s.formation = f.clone();
    }
    if let Some(h) = &a.home {
        let v: Vec<f64> = h.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        if v.len() != 3 || v[0].abs() > 90.0 || v[1].abs() > 180.0 || !v[2].is_finite() {
            return Err(CliError::Usage(format!(
                "--home `{h}`: expected LAT,LON,ALT"
            )));
        }
        s.home = [v[0], v[1], v[2]];
    }
    if let Some(x) = a.speedup {
        if !(x.is_finite() && x > 0.0 && x <= 1000.0) {
            return Err(CliError::Usage(format!(
                "--speedup {x}: must be in (0, 1000]"
            )));
        }
        cfg.clock.speedup = x;
    }
    if a.lockstep {
        cfg.clock.lockstep = true;
    }
    if a.external {
        cfg.swarm.control = crate::config::sitl::Control::External;
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(CliError::Usage(format!(
                "--duration {d}: must be a positive time in s"
            )));
        }
    }
    if !a.endpoints.is_empty() {
        cfg.link.endpoints = a.endpoints.clone();
    }
    for r in &a.rates {
        let (name, hz) = r
            .split_once('=')
            .ok_or_else(|| CliError::Usage(format!("--rate `{r}`: expected NAME=HZ")))?;
        let hz: f64 = hz
            .trim()
            .parse()
            .map_err(|_| CliError::Usage(format!("--rate `{r}`: `{hz}` is not a number")))?;
        let known: Vec<&str> = crate::mav::vehicle::STREAMS
            .iter()
            .map(|(_, n)| *n)
            .collect();
        if !known.contains(&name) {
            return Err(CliError::Usage(format!(
                "--rate `{r}`: unknown stream `{name}` (known: {})",
                known.join(", ")
            )));
        }
        if !(hz.is_finite() && (0.0..=50.0).contains(&hz)) {
            return Err(CliError::Usage(format!(
                "--rate `{r}`: rate must be in [0, 50] Hz"
            )));
        }
        cfg.streams.insert(name.to_string(), hz);
    }
    let endpoints = cfg
        .link
        .endpoints
        .iter()
        .map(|e| {
            files::endpoint(e)
                .map_err(|x: crate::mav::url::UrlError| CliError::Usage(x.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let sensor = cfg.swarm.sensor;
    let model_path = a
        .model
        .clone()
        .or_else(|| (!cfg.swarm.model.is_empty()).then(|| PathBuf::from(&cfg.swarm.model)));
    let model = match &model_path {
        Some(p) => files::load_model(p).map_err(|e| CliError::Usage(e.to_string()))?,
        None => crate::learn::shipped_model(sensor).map_err(|e| CliError::Runtime(e.into()))?,
    };
    if model.info.obs.sensor != sensor {
        return Err(CliError::Usage(format!(
            "model {} is for the {} sensor, but the swarm is configured for {} (--sensor)",
            model_path
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "<shipped>".into()),
            model.info.obs.sensor,
            sensor
        )));
    }
    let library = sitl_library(&a.source)?;
    if library.get(&cfg.swarm.formation).is_none() {
        return Err(CliError::Usage(format!(
            "formation `{}` is not in the library (known: {})",
            cfg.swarm.formation,
            library.names().join(", ")
        )));
    }
    Ok(crate::service::SitlOptions {
        config: cfg,
        endpoints,
        epoch_unix_us: None,
        model,
        library: Arc::new(library),
        tlog: a.tlog.clone(),
        demo: a.demo,
        duration: a.duration,
        state_dir: match &a.state {
            Some(d) => {
                std::fs::create_dir_all(d)
                    .map_err(|e| CliError::Usage(format!("--state {}: {e}", d.display())))?;
                Some(d.clone())
            }
            None => None,
        },
    })
}

fn sitl_cmd(a: SitlArgs) -> Result<(), CliError> {
    let o = sitl_options(&a)?;
    let s = &o.config.swarm;
    let last = s.sysid_base as usize + s.vehicles - 1;
    let eps: Vec<String> = o.endpoints.iter().map(|e| e.to_string()).collect();
    eprintln!(
        "swarmgate sitl: {} vehicles, system ids {}..={}, {:?} flavour, {} sensor, formation mode flies `{}`",
        s.vehicles, s.sysid_base, last, s.flavour, s.sensor, s.formation
    );
    for e in &o.endpoints {
        eprintln!("  endpoint {e}: {}", crate::mav::url::connect_hint(e));
    }
    let clock = if o.config.clock.lockstep {
        "lockstep (as fast as possible)".to_string()
    } else {
        format!("{}x real time", o.config.clock.speedup)
    };
    eprintln!("  clock: {clock}; stop with Ctrl-C");
    let _ = eps;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    let report = rt
        .block_on(crate::service::run(
            o,
            crate::service::shutdown_signal(),
            None,
        ))
        .map_err(CliError::Runtime)?;
    let mean = report.slot_errors.iter().sum::<f64>() / report.slot_errors.len().max(1) as f64;
    eprintln!(
        "swarmgate sitl: stopped after {:.1} s of simulation ({:.1} s wall, {} steps); mean distance to slot {:.2} m",
        report.sim_time, report.wall_time, report.steps, mean
    );
    Ok(())
}

fn agent_cmd(a: AgentArgs) -> Result<(), CliError> {
    let url = files::endpoint(&a.endpoint)
        .map_err(|e: crate::mav::url::UrlError| CliError::Usage(e.to_string()))?;
    let model = match &a.model {
        Some(p) => files::load_model(p).map_err(|e| CliError::Usage(e.to_string()))?,
        None => crate::learn::shipped_model(a.sensor).map_err(|e| CliError::Runtime(e.into()))?,
    };
    if model.info.obs.sensor != a.sensor {
        return Err(CliError::Usage(format!(
            "the model is for the {} sensor, not {} (--sensor)",
            model.info.obs.sensor, a.sensor
        )));
    }
    let library = sitl_library(&a.source)?;
    let f = library.get(&a.formation).cloned().ok_or_else(|| {
        CliError::Usage(format!(
            "formation `{}` is not in the library (known: {})",
            a.formation,
            library.names().join(", ")
        ))
    })?;
    let library = std::sync::Arc::new(library);
    let mut links = Vec::new();
    for (k, &sysid) in a.sysids.iter().enumerate() {
        let slot = a
            .slot
            .map(|s| s + k)
            .unwrap_or((sysid as usize).saturating_sub(1));
        if sysid == 0 || slot >= f.vehicles {
            return Err(CliError::Usage(format!(
                "--sysid {sysid}: slot {slot} is not in `{}` ({} slots)",
                f.name, f.vehicles
            )));
        }
        links.push(crate::mav::companion::AgentLink::new(
            sysid,
            library.clone(),
            f.clone(),
            slot,
            &model,
            a.start,
        ));
    }
    eprintln!(
        "swarmgate agent: flying system ids {:?} in `{}` through {url}",
        a.sysids, f.name
    );
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    if let Some(dir) = &a.state {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::Usage(format!("--state {}: {e}", dir.display())))?;
        crate::service::companion::restore(dir, &mut links).map_err(CliError::Runtime)?;
    }
    rt.block_on(crate::service::companion::run(
        url,
        links,
        a.state.clone(),
        crate::service::shutdown_signal(),
    ))
    .map_err(CliError::Runtime)
}

fn ping_cmd(a: PingArgs) -> Result<(), CliError> {
    let url = files::endpoint(&a.url)
        .map_err(|e: crate::mav::url::UrlError| CliError::Usage(e.to_string()))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    let heard = rt
        .block_on(crate::service::companion::ping(
            url.clone(),
            a.systems,
            std::time::Duration::from_secs_f64(a.timeout.max(0.0)),
        ))
        .map_err(CliError::Runtime)?;
    if heard.len() < a.systems {
        return Err(CliError::Runtime(anyhow::anyhow!(
            "{url}: heard {} of {} systems within {} s: {:?}",
            heard.len(),
            a.systems,
            a.timeout,
            heard
        )));
    }
    println!("{url}: heard systems {heard:?}");
    Ok(())
}

fn load_config(path: &Option<PathBuf>) -> Result<Config, CliError> {
    Ok(match path {
        Some(p) => files::load_eval_config(p)?,
        None => Config::embedded(),
    })
}

fn formations(a: FormationsArgs) -> Result<(), CliError> {
    match a.action {
        FormationsAction::List { set, source } => {
            let sets: Vec<(String, FormationSet)> = if set == "all" {
                vec![
                    ("train".into(), source.load("train")?),
                    ("test".into(), source.load("test")?),
                ]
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
            }
            for p in &paths {
                if p.is_dir() {
                    check_set(files::load_formation_dir(p));
                } else {
                    check_set(files::load_formation(p).map(|f| FormationSet {
                        formations: vec![Arc::new(f)],
                    }));
                }
            }
            if errs.is_empty() {
                println!("{ok} formation(s) OK");
                Ok(())
            } else {
                Err(CliError::Config(SourceErrors(errs)))
            }
        }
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
                let train = source.load("train")?;
                let test = source.load("test")?;
                train
                    .get(&formation)
                    .or_else(|| test.get(&formation))
                    .cloned()
                    .ok_or_else(|| {
                        CliError::Usage(format!(
                            "no formation `{formation}`; available: {}",
                            train
                                .names()
                                .into_iter()
                                .chain(test.names())
                                .collect::<Vec<_>>()
                                .join(", ")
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

fn eval_cmd(a: EvalArgs) -> Result<(), CliError> {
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
    let mut policies: Vec<Arc<dyn PolicyFactory>> = Vec::new();
    let mut oracle = false;
    let mut sensors: Vec<SensorKind> = Vec::new();
    for p in &a.policy {
        match p.trim() {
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
            other if other.ends_with(".safetensors") => {
                let model = files::load_model(Path::new(other)).map_err(|e| CliError::Usage(e.to_string()))?;
                if let Some(s) = a.sensor {
                    model.check_compatible(other, s, &config.sim).map_err(|e| CliError::Usage(e.to_string()))?;
                } else {
                    model.check_compatible(other, model.info.obs.sensor, &config.sim).map_err(|e| CliError::Usage(e.to_string()))?;
                }
                let stem = Path::new(other).file_stem().and_then(|s| s.to_str()).unwrap_or("model").to_string();
                sensors.push(model.info.obs.sensor);
                policies.push(Arc::new(AgentFactory::from_model(format!("{} ({})", model.info.preset, stem), &model)));
            }
            other => {
                return Err(CliError::Usage(format!(
                    "--policy: unknown policy `{other}` (random, classical, oracle, or a .safetensors model)"
                )))
            }
        }
    }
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
    };
    let started = std::time::Instant::now();
    let (report, traj) = eval::run(&plan);
    print!("{}", eval::format_table(&report.rows));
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

fn train_cmd(a: TrainArgs) -> Result<(), CliError> {
    // A preset is a name or a JSON file holding a Preset (for experiments:
    // `swarmgate train --preset my.json`; model files record it either way).
    let preset = if a.preset.ends_with(".json") {
        files::load_preset(Path::new(&a.preset))?
    } else {
        Preset::by_name(&a.preset).ok_or_else(|| {
            CliError::Usage(format!(
                "--preset `{}`: use paper, tuned or a preset .json file",
                a.preset
            ))
        })?
    };
    let config = load_config(&a.config)?;
    let set = a.source.load(&a.set)?;
    let episodes = a
        .episodes
        .unwrap_or(if preset.name == "paper" { 1500 } else { 900 });
    if episodes == 0 {
        return Err(CliError::Usage("--episodes must be at least 1".into()));
    }
    let validate_every = match (a.validate_every, preset.name.as_str()) {
        (Some(0), _) => None,
        (Some(n), _) => Some(n),
        (None, "paper") => None,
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
        checkpoints: a.checkpoints.clone(),
        progress: true,
        command,
    };
    let s = train(&opts)?;
    println!(
        "trained {} / {}: {} episodes, {} transitions, {} updates in {:.1} s ({:.0} env steps/s, {:.0} transitions/s)",
        s.preset, s.sensor, s.episodes, s.transitions, s.updates, s.wall_time_s, s.env_steps_per_s, s.transitions_per_s
    );
    println!(
        "final smoothed return {:.1}; episodes to 90%: {}; kept episode {}{}",
        s.final_smoothed_return,
        s.episodes_to_90pct
            .map(|e| e.to_string())
            .unwrap_or_else(|| "-".into()),
        s.selected_episode,
        s.selected_validation_return
            .map(|v| format!(" (validation return {v:.1})"))
            .unwrap_or_default()
    );
    println!("wrote {}, {}, {}", s.model, s.csv, s.png);
    Ok(())
}

fn count_episodes(r: &eval::Report) -> usize {
    let non_oracle = r.rows.iter().filter(|x| x.setting.is_none()).count();
    (non_oracle + r.oracle_grid.len()) * r.seeds
}
