//! The command line (the README lists every command), parsed in two stages as ripgrep
//! does: clap turns arguments into raw values, then each command resolves
//! and validates them (files loaded, names looked up) before any work runs.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::app::{fly, lab};
use crate::core::diag::SourceErrors;
use crate::core::formation::FormationSet;
use crate::core::sensors::SensorKind;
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
    /// Learner preset: `paper` (exactly the paper), `paper-relative` (the paper's learner on a relative state), `tuned`, or a preset JSON file.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    #[arg(long, value_enum, default_value_t = SensorKind::Localization)]
    pub sensor: SensorKind,
    /// Training episodes (default: 1500 for paper and paper-relative, as in the paper's Figs. 2-3; 900 for tuned).
    #[arg(long)]
    pub episodes: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model file to write; the CSV, PNG and JSON summary go beside it with the same stem.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Formation set to train on: train (default), a directory, or gen:FAMILY:SEED:COUNT.
    #[arg(long, default_value = "train")]
    pub set: String,
    /// Validate the greedy policy every N episodes (on the training formations or --validation-set)
    /// and keep the best checkpoint (default: 25 for tuned, off for paper).
    #[arg(long)]
    pub validate_every: Option<usize>,
    /// Episodes per validation formation in each validation.
    #[arg(long, default_value_t = 2)]
    pub validation_seeds: usize,
    /// Validate on this set instead of the training formations (a
    /// directory, e.g. generated with seeds apart from the training ones).
    #[arg(long, value_name = "DIR")]
    pub validation_set: Option<String>,
    /// Shift each training episode's formation by up to this many metres
    /// north and east (domain randomisation of where a formation is).
    #[arg(long, value_name = "M", default_value_t = 0.0)]
    pub randomise_shift: f64,
    /// Turn each training episode's formation by a random multiple of 90 degrees.
    #[arg(long)]
    pub randomise_turns: bool,
    /// Also write every validated checkpoint to this directory.
    #[arg(long, value_name = "DIR")]
    pub checkpoints: Option<PathBuf>,
    /// Threads that fly the demonstrations, when the preset has them
    /// (default: all cores; the result is the same for any count).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Train this many networks side by side (member k with seed + k) into
    /// one ensemble model, whose agents decide by the members' summed Q values.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub members: usize,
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
    /// Fly the agents with decision-time rollouts over this many seconds
    /// (2 candidate actions each step, default 10; 0: the greedy agents).
    #[arg(long, value_name = "SECONDS")]
    pub rollout_horizon: Option<f64>,
    /// The most vehicles that fly rollouts; a larger swarm flies the
    /// greedy agents (default 16; 0: never).
    #[arg(long, value_name = "N")]
    pub rollout_vehicles: Option<usize>,
    /// Library formation flown in the formation mode (while FORM_ID = -1).
    #[arg(long)]
    pub formation: Option<String>,
    /// A group of consecutive vehicles flying one formation around its own
    /// origin (north, east of home, m), repeatable, in vehicle order;
    /// replaces the config's [[group]] tables. Without --vehicles the
    /// groups give the count.
    #[arg(long = "group", value_name = "FORMATION:COUNT[@NORTH,EAST]")]
    pub groups: Vec<String>,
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
    /// Write random formations (a procedural family) as formation files.
    Generate {
        /// fourier, polygon, translate, rotate, reconfigure, mixture, or all (cycles through them).
        #[arg(long, default_value = "all")]
        family: String,
        /// Master seed: the same seed writes the same files.
        #[arg(long)]
        seed: u64,
        /// How many formations.
        #[arg(long, default_value_t = 10)]
        count: usize,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// The acceleration budget feasibility is judged against, m/s^2 (the simulator's a_max).
        #[arg(long, default_value_t = 2.0)]
        a_max: f64,
    },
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
    /// agent (the shipped model for --sensor), .safetensors model files, or
    /// models joined by + (their ensemble). An agent flies as the SITL flies
    /// it, deciding by rollouts of itself (--rollout-horizon,
    /// --rollout-candidates, --rollout-holds); AGENT@greedy is its network
    /// alone, the paper's greedy policy (AGENT@rollout: the default, said).
    #[arg(long, default_value = "random,classical,oracle", value_delimiter = ',')]
    pub policy: Vec<String>,
    /// Formation set: train, test, a directory, one formation file, or gen:FAMILY:SEED:COUNT (generated in memory).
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
    /// Keep oracle episodes in this directory and reuse them: keyed by the
    /// formation's sampled slot positions, the settings, the schedule and
    /// the episode seed, so a figure never changes by being cached.
    #[arg(long, value_name = "DIR")]
    pub oracle_cache: Option<PathBuf>,
    /// How far each agent's rollouts fly, s (default 10, as in the SITL),
    /// or `end`: to the episode's end, where no vehicle can do worse than
    /// its greedy agent.
    #[arg(long, value_name = "SECONDS|end")]
    pub rollout_horizon: Option<String>,
    /// First actions an agent's rollouts try per decision, the agent's own
    /// and the next best by its Q values (1 to 5).
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub rollout_candidates: usize,
    /// Stop an agent trying other first actions while its own flight stays
    /// within this many metres of its slot on average for the rest of the
    /// episode (default: always try).
    #[arg(long, value_name = "METRES")]
    pub rollout_within: Option<f64>,
    /// Up to three hold times of an agent's rollouts in
    /// seconds (comma-separated; 0: none); each other candidate first
    /// action is also flown held that long before the agent decides again.
    #[arg(long, value_name = "SECONDS", value_delimiter = ',', default_values_t = crate::learn::rollout::DEFAULT_HOLDS_S)]
    pub rollout_holds: Vec<f64>,
    #[command(flatten)]
    pub source: FormationSource,
}

pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Formations(a) => lab::formations(a),
        Command::Eval(a) => lab::eval_cmd(a),
        Command::Train(a) => lab::train_cmd(a),
        Command::Sitl(a) => fly::sitl_cmd(a),
        Command::Agent(a) => fly::agent_cmd(a),
        Command::Ping(a) => fly::ping_cmd(a),
    }
}

/// The formation library the SITL flies (see [`files::sitl_library`]).
pub fn sitl_library(source: &FormationSource) -> Result<FormationSet, CliError> {
    Ok(files::sitl_library(source.formations.as_deref())?)
}

pub use fly::sitl_options;
