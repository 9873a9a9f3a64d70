//! `swarmgate sitl`: the tokio service around the sans-IO [`Swarm`]. One
//! task per endpoint moves bytes; the hub task owns the swarm, the clock
//! and the routing table, so there is exactly one simulation clock and no
//! locks. Shutdown is a future passed in (mini-redis style): a broadcast
//! stops the endpoint tasks, the tlog is flushed, the report returned.

pub mod companion;
pub mod demo;
pub mod endpoint;
pub mod files;
pub mod network;
pub mod tlog;

use std::collections::BTreeMap;
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::time::Instant;

use crate::core::formation::FormationSet;
use crate::learn::model::Model;
use crate::mav::codec::ParseStats;
use crate::mav::swarm::Swarm;
use crate::mav::url::EndpointUrl;
use crate::mav::vehicle::VehicleConfig;

use crate::config::network::NETWORK_MAX;
pub use crate::config::sitl::SitlConfig;
use endpoint::{EpId, Inbound, Outbound};

/// One MAVLink network of a run: a consecutive run of the swarm's
/// vehicles with system ids of its own, on endpoints of its own.
#[derive(Debug, Clone)]
pub struct NetworkOptions {
    /// Swarm index of its first vehicle.
    pub first: usize,
    pub vehicles: usize,
    pub sysid_base: u8,
    pub endpoints: Vec<EndpointUrl>,
}

/// Everything `run` needs, resolved and validated.
pub struct SitlOptions {
    pub config: SitlConfig,
    /// The configured endpoints: the first network's.
    pub endpoints: Vec<EndpointUrl>,
    /// The networks (see `config::network`); empty: derived from the
    /// swarm size and `endpoints` as a configuration without `[[network]]`
    /// tables would be.
    pub networks: Vec<NetworkOptions>,
    pub model: Model,
    pub library: Arc<FormationSet>,
    pub tlog: Option<PathBuf>,
    /// Fly the configured formation without a GCS.
    pub demo: bool,
    /// Stop after this much simulation time (tests, benchmarks).
    pub duration: Option<f64>,
    /// Keep what GCSs set (parameters, missions) here across restarts.
    pub state_dir: Option<PathBuf>,
    /// The simulation's Unix epoch (SYSTEM_TIME, the gateway agents' shared
    /// formation clock): `None` reads the wall clock once at start; tests,
    /// fuzzers and benchmarks inject one so their runs reproduce.
    pub epoch_unix_us: Option<u64>,
}

/// The epoch injected by [`SitlOptions::shipped`]: 2024-01-01T00:00:00Z.
pub const FIXED_EPOCH_UNIX_US: u64 = 1_704_067_200_000_000;

impl SitlOptions {
    /// The shipped defaults (config, library, localization model) with
    /// `vehicles` vehicles and no endpoints: for tests and benchmarks.
    pub fn shipped(vehicles: usize) -> Result<SitlOptions, files::LoadError> {
        let mut config = SitlConfig::default();
        config.swarm.vehicles = vehicles;
        let library = files::sitl_library(None)?;
        let model = crate::learn::shipped_model(config.swarm.sensor)?;
        Ok(SitlOptions {
            config,
            endpoints: vec![],
            networks: vec![],
            model,
            library: Arc::new(library),
            tlog: None,
            demo: false,
            duration: None,
            state_dir: None,
            epoch_unix_us: Some(FIXED_EPOCH_UNIX_US),
        })
    }

    /// The run's networks: as given, else networks of up to 250 vehicles,
    /// network k on `endpoints` with their ports plus k.
    pub fn network_options(&self) -> Vec<NetworkOptions> {
        if !self.networks.is_empty() {
            return self.networks.clone();
        }
        let n = self.config.swarm.vehicles;
        let per = if n > NETWORK_MAX {
            NETWORK_MAX
        } else {
            n.max(1)
        };
        (0..n.div_ceil(per).max(1))
            .map(|k| NetworkOptions {
                first: k * per,
                vehicles: per.min(n - (k * per).min(n)),
                sysid_base: self.config.swarm.sysid_base,
                endpoints: (self.endpoints.iter())
                    .map(|u| crate::config::network::shifted(u, k).unwrap_or_else(|_| u.clone()))
                    .collect(),
            })
            .collect()
    }
}

/// Counters of one endpoint.
#[derive(Debug, Default, Clone, Copy)]
pub struct EndpointStats {
    pub frames_in: u64,
    pub frames_out: u64,
    pub bytes_in: u64,
    pub parse: ParseStats,
    /// Frames the endpoint's queue had no room for (a stalled peer).
    pub queue_drops: u64,
    /// Highest number of messages (each the frames one pass queued for a
    /// peer) waiting in the endpoint's queue so far (bounded by its
    /// capacity; a soak shows it does not creep up).
    pub queue_high: usize,
}

/// The wall clock, read once at start, unless the options inject an epoch.
fn boot_unix_us(o: &SitlOptions) -> u64 {
    o.epoch_unix_us.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0)
    })
}

/// What a run did, returned at shutdown.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub sim_time: f64,
    pub wall_time: f64,
    pub steps: u64,
    pub vehicles: usize,
    pub networks: usize,
    /// Every network's endpoints, network by network.
    pub endpoints: Vec<(String, EndpointStats)>,
    pub slot_errors: Vec<f64>,
}

/// Where the endpoints ended up listening (port 0 resolved), for tests.
pub type Ready = oneshot::Sender<Vec<SocketAddr>>;

/// Builds the vehicles of a swarm from the configuration.
pub fn vehicle_configs(
    cfg: &SitlConfig,
    library: &FormationSet,
    dt: f64,
    a_max: f64,
    boot_unix_us: u64,
) -> Vec<VehicleConfig> {
    let s = &cfg.swarm;
    let rates = cfg.rates_by_id();
    // Checked when the options were made; a configuration that skipped the
    // check (tests, benchmarks) seats vehicle i in slot i.
    let seats = cfg.seats(library).unwrap_or_else(|_| {
        (0..s.vehicles)
            .map(|slot| {
                let seat = crate::mav::params::Seat {
                    slot,
                    ..Default::default()
                };
                (s.formation.clone(), seat)
            })
            .collect()
    });
    let spawns = spawn_points(cfg, &seats);
    seats
        .into_iter()
        .zip(spawns)
        .map(|((formation, seat), spawn)| VehicleConfig {
            flavour: s.flavour,
            home: s.home,
            spawn: spawn.into(),
            takeoff_alt: s.takeoff_alt,
            mission_speed: s.mission_speed,
            rates: rates.clone(),
            formation,
            seat,
            dt,
            a_max,
            external: s.control == crate::config::sitl::Control::External,
            boot_unix_us,
        })
        .collect()
}

/// Where each vehicle starts, north and east of home: one spawn pattern
/// for the swarm, except when a swarm too large for its formation was split
/// into groups side by side (no `[[group]]` tables): then each group starts
/// in its own pattern around its own formation's origin, instead of a
/// kilometre away from it.
fn spawn_points(cfg: &SitlConfig, seats: &[(String, crate::mav::params::Seat)]) -> Vec<[f64; 2]> {
    let s = &cfg.swarm;
    let split = cfg.group.is_empty() && seats.windows(2).any(|w| w[0].1.origin != w[1].1.origin);
    if !split {
        return (0..seats.len())
            .map(|i| s.spawn.place(i, s.vehicles, s.spacing))
            .collect();
    }
    let mut out = Vec::with_capacity(seats.len());
    let mut start = 0;
    while start < seats.len() {
        let origin = seats[start].1.origin;
        let n = seats[start..]
            .iter()
            .take_while(|(_, seat)| seat.origin == origin)
            .count();
        out.extend((0..n).map(|j| {
            let p = s.spawn.place(j, n, s.spacing);
            [origin[0] + p[0], origin[1] + p[1]]
        }));
        start += n;
    }
    out
}

/// The whole swarm as one network (in-process tests and benchmarks of up
/// to 254 vehicles).
pub fn build_swarm(o: &SitlOptions) -> Swarm {
    let info = &o.model.info;
    let cfgs = vehicle_configs(&o.config, &o.library, info.dt, info.a_max, boot_unix_us(o));
    let mut swarm = Swarm::new(o.config.swarm.sysid_base, cfgs, &o.model, o.library.clone());
    with_rollouts(&mut swarm, o);
    swarm
}

/// The agents' decision-time rollouts as configured (`swarm.rollout`,
/// `swarm.rollout_vehicles`).
fn with_rollouts(swarm: &mut Swarm, o: &SitlOptions) {
    let steps = (o.config.swarm.rollout_flown() / o.model.info.dt).round() as usize;
    swarm.set_rollout(&o.model, steps, 2);
}

/// One swarm per network, from one list of vehicles (one spawn grid, one
/// set of groups) and one wall-clock reading.
pub fn build_swarms(o: &SitlOptions, nets: &[NetworkOptions]) -> Vec<Swarm> {
    let info = &o.model.info;
    let mut cfgs = vehicle_configs(&o.config, &o.library, info.dt, info.a_max, boot_unix_us(o));
    nets.iter()
        .map(|n| {
            let mine: Vec<VehicleConfig> = cfgs.drain(..n.vehicles.min(cfgs.len())).collect();
            let mut swarm = Swarm::new(n.sysid_base, mine, &o.model, o.library.clone());
            with_rollouts(&mut swarm, o);
            swarm
        })
        .collect()
}

/// Runs the service until `shutdown` resolves (or `duration` of sim time).
pub async fn run(
    o: SitlOptions,
    shutdown: impl Future<Output = ()>,
    ready: Option<Ready>,
) -> anyhow::Result<RunReport> {
    let (stop_tx, _) = broadcast::channel::<()>(1);
    let (in_tx, mut in_rx) = mpsc::channel::<Inbound>(8192);
    let lease = (o.state_dir.as_deref().map(endpoint::SigningLease::open))
        .transpose()?
        .unwrap_or_else(endpoint::SigningLease::memory);
    let (mut nets, ep_net, tasks, bound) = open_networks(&o, &in_tx, &stop_tx, &lease).await?;
    drop(in_tx);
    if let Some(r) = ready {
        let _ = r.send(bound);
    }
    while let Ok(m) = in_rx.try_recv() {
        nets[ep_net[m.ep() as usize]].inbound(m, 0)?;
    }

    let start = Instant::now();
    let us = |t: Instant| t.duration_since(start).as_micros() as u64;
    let mut pacing = Pacing::new(&o, nets[0].swarm.step_us);
    let keepalive_us = (o.config.link.keepalive * 1e6) as u64;
    let mut logs = PeriodicLogs::new(o.config.link.stats_interval);
    tokio::pin!(shutdown);
    // SIGUSR1 logs the counters on request (`kill -USR1 PID`).
    #[cfg(unix)]
    let mut usr1 =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1()).ok();

    // State files are written on change by a thread of their own: fsync
    // must not stall the hub.
    let writer = (o.state_dir.as_ref())
        .map(|_| files::BackgroundWriter::start("vehicle-state"))
        .transpose()?;
    loop {
        save_all(&mut nets, writer.as_ref());
        let now = us(Instant::now());
        // 1. Simulation steps due: exact steps of one control period.
        if pacing.step_due(&mut nets, now) {
            break;
        }
        // 2-3. Telemetry, protocol timers, output.
        for n in nets.iter_mut() {
            n.pump(now, keepalive_us)?;
        }
        // 4. Logs.
        logs.due(Instant::now().duration_since(start), &o, &nets);
        // 5. Wait for input or the next deadline.
        let deadline = nets
            .iter()
            .map(|n| pacing.deadline(&n.swarm, now))
            .min()
            .unwrap_or(now);
        // A deadline already due (lockstep) skips the timer, whose wheel
        // rounds up to the next millisecond: yielding lets the endpoints run.
        let due = deadline <= us(Instant::now());
        let sleep = tokio::time::sleep_until(start + Duration::from_micros(deadline));
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            m = in_rx.recv() => {
                let Some(m) = m else { break };
                // What else is waiting too (bounded), before stepping again.
                let mut next = Some(m);
                let mut taken = 0;
                let now = us(Instant::now());
                while let Some(m) = next.take() {
                    nets[ep_net[m.ep() as usize]].inbound(m, now)?;
                    taken += 1;
                    if taken < 256 {
                        next = in_rx.try_recv().ok();
                    }
                }
            }
            _ = sleep, if !due => {}
            _ = tokio::task::yield_now(), if due => {}
            _ = async {
                #[cfg(unix)]
                if let Some(u) = usr1.as_mut() {
                    u.recv().await;
                    return;
                }
                std::future::pending::<()>().await
            } => nets.iter().for_each(network::Net::log_stats),
        }
    }
    finish(nets, writer, stop_tx, tasks, start).await
}

/// Drains a run: the last state changes to disk, the endpoint tasks
/// stopped, the logs flushed; then the report.
async fn finish(
    mut nets: Vec<network::Net>,
    writer: Option<files::BackgroundWriter>,
    stop_tx: broadcast::Sender<()>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    start: Instant,
) -> anyhow::Result<RunReport> {
    if let Some(w) = writer {
        save_all(&mut nets, Some(&w));
        let failed = tokio::task::spawn_blocking(move || w.finish())
            .await
            .unwrap_or(1);
        if failed > 0 {
            tracing::error!(failed, "vehicle state writes failed");
        }
    }
    let _ = stop_tx.send(());
    for n in nets.iter_mut() {
        n.ep_tx.clear();
    }
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(2), t).await;
    }
    for n in nets.iter_mut() {
        if let Some(t) = n.tlog.as_mut() {
            t.flush()?;
        }
    }
    let wall = Instant::now().duration_since(start).as_secs_f64();
    Ok(report(&nets, wall))
}

fn save_all(nets: &mut [network::Net], writer: Option<&files::BackgroundWriter>) {
    let Some(w) = writer else { return };
    for n in nets.iter_mut() {
        if let Some(dir) = &n.state_dir {
            network::save_vehicles(dir, &mut n.swarm, w);
        }
    }
}

/// The run's figures at shutdown, logged and returned.
fn report(nets: &[network::Net], wall: f64) -> RunReport {
    for n in nets {
        n.log_stats();
        log_setpoint_latency(&n.swarm);
    }
    let first = &nets[0].swarm;
    RunReport {
        sim_time: first.sim_us as f64 * 1e-6,
        wall_time: wall,
        steps: first.stats.steps,
        vehicles: nets.iter().map(|n| n.swarm.vehicles.len()).sum(),
        networks: nets.len(),
        endpoints: nets
            .iter()
            .flat_map(|n| {
                n.urls
                    .iter()
                    .map(|u| u.to_string())
                    .zip(n.hub.eps.iter().copied())
            })
            .collect(),
        slot_errors: nets.iter().flat_map(|n| n.swarm.slot_errors()).collect(),
    }
}

/// The counters and the demo's progress, logged at their intervals.
struct PeriodicLogs {
    stats_every: f64,
    next_stats: Duration,
    next_demo: Duration,
}

impl PeriodicLogs {
    fn new(stats_every: f64) -> PeriodicLogs {
        PeriodicLogs {
            stats_every,
            next_stats: Duration::from_secs_f64(stats_every.max(0.001)),
            next_demo: Duration::from_secs(5),
        }
    }

    fn due(&mut self, elapsed: Duration, o: &SitlOptions, nets: &[network::Net]) {
        if self.stats_every > 0.0 && elapsed >= self.next_stats {
            self.next_stats += Duration::from_secs_f64(self.stats_every);
            nets.iter().for_each(network::Net::log_stats);
        }
        if o.demo && elapsed >= self.next_demo {
            self.next_demo += Duration::from_secs(5);
            let swarms: Vec<&Swarm> = nets.iter().map(|n| &n.swarm).collect();
            demo::log_progress(&swarms);
        }
    }
}

/// How the hub paces simulation steps against the link clock.
struct Pacing {
    speedup: f64,
    lockstep: bool,
    step_us: u64,
    /// Stop after this many steps (`--duration`).
    end_steps: Option<u64>,
    /// The falling-behind warning is given once per run.
    behind_warned: bool,
}

impl Pacing {
    fn new(o: &SitlOptions, step_us: u64) -> Pacing {
        Pacing {
            speedup: o.config.clock.speedup,
            lockstep: o.config.clock.lockstep,
            step_us,
            end_steps: (o.duration).map(|d| (d * 1e6 / step_us as f64).round() as u64),
            behind_warned: false,
        }
    }

    /// Runs the steps due at link time `now` (exact steps of one control
    /// period, at most 50 per pass), every network step by step together;
    /// true when the run's duration is over.
    fn step_due(&mut self, nets: &mut [network::Net], now: u64) -> bool {
        let steps = |nets: &[network::Net]| nets[0].swarm.stats.steps;
        let due_steps = if self.lockstep {
            steps(nets) + 20
        } else {
            ((now as f64 * self.speedup) / self.step_us as f64) as u64
        };
        let mut n = 0;
        while steps(nets) < due_steps && n < 50 {
            for net in nets.iter_mut() {
                if let Some(d) = net.demo.as_mut() {
                    d.tick(&mut net.swarm, now);
                }
                net.swarm.step(now);
            }
            share_groups(nets);
            n += 1;
        }
        if !self.lockstep && due_steps > steps(nets) + 10 && !self.behind_warned {
            self.behind_warned = true;
            tracing::warn!(
                behind_steps = due_steps - steps(nets),
                "simulation is falling behind wall time (too many vehicles for this CPU at this speed-up?)"
            );
        }
        self.end_steps.is_some_and(|e| steps(nets) >= e)
    }

    /// The link time to wake at: the next step, timer or second.
    fn deadline(&self, swarm: &Swarm, now: u64) -> u64 {
        let next_step_at = if self.lockstep {
            now
        } else {
            (((swarm.stats.steps + 1) * self.step_us) as f64 / self.speedup) as u64
        };
        swarm
            .poll_timeout()
            .unwrap_or(u64::MAX)
            .min(next_step_at)
            .min(now + 1_000_000)
            // Timers closer together than 2 ms are served in one wake-up:
            // 250 phased vehicles would otherwise wake the hub thousands
            // of times a second (telemetry jitter of 2 ms is harmless).
            .max(if self.lockstep { now } else { now + 2_000 })
    }
}

/// A group may span networks: each network learns which groups the
/// others fly, so its vehicles join them on the same formation clock.
fn share_groups(nets: &mut [network::Net]) {
    if nets.len() < 2 {
        return;
    }
    let all: Vec<BTreeMap<String, u64>> = nets
        .iter()
        .map(|n| n.swarm.running_groups().clone())
        .collect();
    for (k, n) in nets.iter_mut().enumerate() {
        let mut others = BTreeMap::new();
        for (j, g) in all.iter().enumerate() {
            if j != k {
                for (key, &e) in g {
                    let r = others.entry(key.clone()).or_insert(e);
                    *r = (*r).min(e);
                }
            }
        }
        n.swarm.set_others_running(others);
    }
}

/// The endpoint tasks of every network, each with the global endpoint id
/// it reports under, and the network each id belongs to.
type Opened = (
    Vec<network::Net>,
    Vec<usize>,
    Vec<tokio::task::JoinHandle<()>>,
    Vec<SocketAddr>,
);

/// Builds every network's swarm (restoring saved state) and starts one
/// task per endpoint, waiting until each is open (port 0 resolved); the
/// first that cannot open stops the start.
async fn open_networks(
    o: &SitlOptions,
    in_tx: &mpsc::Sender<Inbound>,
    stop_tx: &broadcast::Sender<()>,
    lease: &Arc<std::sync::Mutex<endpoint::SigningLease>>,
) -> anyhow::Result<Opened> {
    let plans = o.network_options();
    let count = plans.len();
    let swarms = build_swarms(o, &plans);
    let (mut nets, mut ep_net, mut tasks, mut bound) = (vec![], vec![], vec![], vec![]);
    for (k, (plan, mut swarm)) in plans.into_iter().zip(swarms).enumerate() {
        if count > 1 {
            swarm.name_network(k);
        }
        let state_dir = (o.state_dir.as_deref()).map(|d| network::per_network_dir(d, k, count));
        if let Some(dir) = &state_dir {
            std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
            restore_vehicles(dir, &mut swarm)?;
        }
        let offset = ep_net.len();
        let mut ep_tx = vec![];
        for url in &plan.endpoints {
            let (tx, rx) = mpsc::channel::<Outbound>(8192);
            let (rtx, rrx) = oneshot::channel();
            tasks.push(tokio::spawn(endpoint::run(
                ep_net.len() as EpId,
                url.clone(),
                in_tx.clone(),
                rx,
                stop_tx.subscribe(),
                rtx,
                lease.clone(),
            )));
            let addr = rrx
                .await
                .context("endpoint task ended")?
                .map_err(|e| anyhow::anyhow!("cannot open endpoint {e} (network {k})"))?;
            bound.push(addr);
            ep_tx.push(tx);
            ep_net.push(k);
        }
        let tlog = (o.tlog.as_deref())
            .map(|p| tlog::Tlog::create(&network::per_network_file(p, k, count)))
            .transpose()?;
        nets.push(network::Net {
            index: k,
            demo: o.demo.then(|| demo::DemoPilot::new(swarm.vehicles.len())),
            hub: network::Hub::new(plan.endpoints.len(), offset),
            urls: plan.endpoints,
            ep_tx,
            tlog,
            state_dir,
            swarm,
        });
    }
    Ok((nets, ep_net, tasks, bound))
}

/// The external-setpoint loop times of the run, as percentiles.
fn log_setpoint_latency(swarm: &Swarm) {
    let mut lat: Vec<u32> = swarm
        .vehicles
        .iter()
        .flat_map(|v| v.setpoint_latency_us.iter().copied())
        .collect();
    if !lat.is_empty() {
        lat.sort_unstable();
        let p = |q: f64| lat[((lat.len() - 1) as f64 * q) as usize];
        tracing::info!(
            setpoints = lat.len(),
            p50_us = p(0.5),
            p99_us = p(0.99),
            max_us = lat[lat.len() - 1],
            "external setpoint loop: LOCAL_POSITION_NED out to the setpoint answering it in (network and agent included)"
        );
    }
}

pub(crate) fn vehicle_state_file(dir: &Path, sysid: u8) -> PathBuf {
    dir.join(format!("vehicle-{sysid}.json"))
}

/// Loads each vehicle's saved parameters and mission, if any. A file that
/// does not parse or does not fit is an error naming it: starting with a
/// silently different mission would be worse.
pub fn restore_vehicles(dir: &Path, swarm: &mut Swarm) -> anyhow::Result<()> {
    for v in swarm.vehicles.iter_mut() {
        let path = vehicle_state_file(dir, v.sysid);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => anyhow::bail!("{}: {e}", path.display()),
        };
        let saved: crate::mav::vehicle::VehicleSaved =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        v.restore(&saved)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        tracing::info!(sysid = v.sysid, file = %path.display(), items = saved.mission.len(), "restored parameters and mission");
    }
    Ok(())
}

/// Resolves on Ctrl-C (SIGINT) or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = match signal(SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                return;
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
    tracing::info!("shutting down");
}
