//! `swarmgate sitl`: the tokio service around the sans-IO [`Swarm`]. One
//! task per endpoint moves bytes; the hub task owns the swarm, the clock
//! and the routing table, so there is exactly one simulation clock and no
//! locks. Shutdown is a future passed in (mini-redis style): a broadcast
//! stops the endpoint tasks, the tlog is flushed, the report returned.

pub mod companion;
pub mod demo;
pub mod endpoint;
pub mod files;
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
use crate::mav::router::LinkId;
use crate::mav::swarm::Swarm;
use crate::mav::url::EndpointUrl;
use crate::mav::vehicle::VehicleConfig;

pub use crate::config::sitl::SitlConfig;
use endpoint::{EpId, Inbound, Outbound};

/// Everything `run` needs, resolved and validated.
pub struct SitlOptions {
    pub config: SitlConfig,
    pub endpoints: Vec<EndpointUrl>,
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
            model,
            library: Arc::new(library),
            tlog: None,
            demo: false,
            duration: None,
            state_dir: None,
            epoch_unix_us: Some(FIXED_EPOCH_UNIX_US),
        })
    }
}

/// Counters of one endpoint.
#[derive(Debug, Default, Clone, Copy)]
pub struct EndpointStats {
    pub frames_in: u64,
    pub frames_out: u64,
    pub bytes_in: u64,
    pub parse: ParseStats,
    /// Packets the endpoint's queue had no room for (a stalled peer).
    pub queue_drops: u64,
    /// Highest number of packets waiting in the endpoint's queue so far
    /// (bounded by its capacity; a soak shows it does not creep up).
    pub queue_high: usize,
}

/// What a run did, returned at shutdown.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub sim_time: f64,
    pub wall_time: f64,
    pub steps: u64,
    pub vehicles: usize,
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
    seats
        .into_iter()
        .enumerate()
        .map(|(i, (formation, seat))| VehicleConfig {
            flavour: s.flavour,
            home: s.home,
            spawn: s.spawn.place(i, s.vehicles, s.spacing).into(),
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

pub fn build_swarm(o: &SitlOptions) -> Swarm {
    let info = &o.model.info;
    // The one wall-clock reading of the simulation, unless injected.
    let boot_unix_us = o.epoch_unix_us.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0)
    });
    let cfgs = vehicle_configs(&o.config, &o.library, info.dt, info.a_max, boot_unix_us);
    Swarm::new(o.config.swarm.sysid_base, cfgs, &o.model, o.library.clone())
}

/// Runs the service until `shutdown` resolves (or `duration` of sim time).
pub async fn run(
    o: SitlOptions,
    shutdown: impl Future<Output = ()>,
    ready: Option<Ready>,
) -> anyhow::Result<RunReport> {
    let mut swarm = build_swarm(&o);
    if let Some(dir) = &o.state_dir {
        restore_vehicles(dir, &mut swarm)?;
    }
    let (stop_tx, _) = broadcast::channel::<()>(1);
    let (in_tx, mut in_rx) = mpsc::channel::<Inbound>(8192);
    let lease = (o.state_dir.as_deref().map(endpoint::SigningLease::open))
        .transpose()?
        .unwrap_or_else(endpoint::SigningLease::memory);
    let (ep_tx, tasks, bound) = open_endpoints(&o.endpoints, &in_tx, &stop_tx, &lease).await?;
    drop(in_tx);
    if let Some(r) = ready {
        let _ = r.send(bound.clone());
    }
    let mut tlog = o.tlog.as_deref().map(tlog::Tlog::create).transpose()?;
    let mut hub = Hub::new(o.endpoints.len());
    while let Ok(m) = in_rx.try_recv() {
        hub.inbound(m, &mut swarm, 0, &mut tlog, &o.endpoints)?;
    }
    let mut demo = o.demo.then(|| demo::DemoPilot::new(swarm.vehicles.len()));

    let start = Instant::now();
    let us = |t: Instant| t.duration_since(start).as_micros() as u64;
    let mut pacing = Pacing::new(&o, swarm.step_us);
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
        if let (Some(dir), Some(w)) = (&o.state_dir, &writer) {
            save_vehicles(dir, &mut swarm, w);
        }
        let now = us(Instant::now());
        // 1. Simulation steps due: exact steps of one control period.
        if pacing.step_due(&mut swarm, demo.as_mut(), now) {
            break;
        }
        // 2. Telemetry and protocol timers.
        swarm.handle_timeout(now, keepalive_us);
        // 3. Output.
        while let Some(out) = swarm.poll_transmit() {
            if let Some(t) = tlog.as_mut() {
                t.write(&out.bytes)?;
            }
            hub.send(&out.links, &out.bytes, &ep_tx);
        }
        // 4. Logs.
        logs.due(Instant::now().duration_since(start), &o, &hub, &swarm);
        // 5. Wait for input or the next deadline.
        let deadline = pacing.deadline(&swarm, now);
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
                    hub.inbound(m, &mut swarm, now, &mut tlog, &o.endpoints)?;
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
            } => log_stats(&o.endpoints, &hub.eps, &swarm),
        }
    }
    // Drain: the last state changes to disk, stop the endpoint tasks, flush
    // the log.
    if let (Some(dir), Some(w)) = (&o.state_dir, writer) {
        save_vehicles(dir, &mut swarm, &w);
        let failed = tokio::task::spawn_blocking(move || w.finish())
            .await
            .unwrap_or(1);
        if failed > 0 {
            tracing::error!(failed, "vehicle state writes failed");
        }
    }
    let _ = stop_tx.send(());
    drop(ep_tx);
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(2), t).await;
    }
    if let Some(t) = tlog.as_mut() {
        t.flush()?;
    }
    let wall = Instant::now().duration_since(start).as_secs_f64();
    Ok(report(&o, &hub, &swarm, wall))
}

/// The run's figures at shutdown, logged and returned.
fn report(o: &SitlOptions, hub: &Hub, swarm: &Swarm, wall: f64) -> RunReport {
    log_stats(&o.endpoints, &hub.eps, swarm);
    log_setpoint_latency(swarm);
    RunReport {
        sim_time: swarm.sim_us as f64 * 1e-6,
        wall_time: wall,
        steps: swarm.stats.steps,
        vehicles: swarm.vehicles.len(),
        endpoints: o
            .endpoints
            .iter()
            .map(|u| u.to_string())
            .zip(hub.eps.iter().copied())
            .collect(),
        slot_errors: swarm.slot_errors(),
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

    fn due(&mut self, elapsed: Duration, o: &SitlOptions, hub: &Hub, swarm: &Swarm) {
        if self.stats_every > 0.0 && elapsed >= self.next_stats {
            self.next_stats += Duration::from_secs_f64(self.stats_every);
            log_stats(&o.endpoints, &hub.eps, swarm);
        }
        if o.demo && elapsed >= self.next_demo {
            self.next_demo += Duration::from_secs(5);
            demo::log_progress(swarm);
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
    /// period, at most 50 per pass); true when the run's duration is over.
    fn step_due(
        &mut self,
        swarm: &mut Swarm,
        mut demo: Option<&mut demo::DemoPilot>,
        now: u64,
    ) -> bool {
        let due_steps = if self.lockstep {
            swarm.stats.steps + 20
        } else {
            ((now as f64 * self.speedup) / self.step_us as f64) as u64
        };
        let mut n = 0;
        while swarm.stats.steps < due_steps && n < 50 {
            if let Some(d) = demo.as_deref_mut() {
                d.tick(swarm, now);
            }
            swarm.step(now);
            n += 1;
        }
        if !self.lockstep && due_steps > swarm.stats.steps + 10 && !self.behind_warned {
            self.behind_warned = true;
            tracing::warn!(
                behind_steps = due_steps - swarm.stats.steps,
                "simulation is falling behind wall time (too many vehicles for this CPU at this speed-up?)"
            );
        }
        self.end_steps.is_some_and(|e| swarm.stats.steps >= e)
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

/// Starts one task per endpoint and waits until each is open (port 0
/// resolved); the first that cannot open stops the start.
async fn open_endpoints(
    urls: &[EndpointUrl],
    in_tx: &mpsc::Sender<Inbound>,
    stop_tx: &broadcast::Sender<()>,
    lease: &Arc<std::sync::Mutex<endpoint::SigningLease>>,
) -> anyhow::Result<(
    Vec<mpsc::Sender<Outbound>>,
    Vec<tokio::task::JoinHandle<()>>,
    Vec<SocketAddr>,
)> {
    let (mut ep_tx, mut tasks, mut bound) = (vec![], vec![], vec![]);
    for (i, url) in urls.iter().enumerate() {
        let (tx, rx) = mpsc::channel::<Outbound>(8192);
        let (rtx, rrx) = oneshot::channel();
        tasks.push(tokio::spawn(endpoint::run(
            i as EpId,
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
            .map_err(|e| anyhow::anyhow!("cannot open endpoint {e}"))?;
        bound.push(addr);
        ep_tx.push(tx);
    }
    Ok((ep_tx, tasks, bound))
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

fn vehicle_state_file(dir: &Path, sysid: u8) -> PathBuf {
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

/// Queues the state of every vehicle that changed since the last call
/// (`take_saved` is `None` otherwise), so nothing is written on a quiet pass.
fn save_vehicles(dir: &Path, swarm: &mut Swarm, writer: &files::BackgroundWriter) {
    for v in swarm.vehicles.iter_mut() {
        if let Some(s) = v.take_saved() {
            let path = vehicle_state_file(dir, s.sysid);
            let json = serde_json::to_string_pretty(&s).unwrap_or_default();
            writer.write(path, json.into_bytes());
        }
    }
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

/// The hub's link table: which endpoint peer each router link is.
struct Hub {
    eps: Vec<EndpointStats>,
    link_of: BTreeMap<(EpId, Option<SocketAddr>), LinkId>,
    peer_of: BTreeMap<LinkId, (EpId, Option<SocketAddr>)>,
    next_link: LinkId,
}

impl Hub {
    fn new(n: usize) -> Hub {
        Hub {
            eps: vec![EndpointStats::default(); n],
            link_of: BTreeMap::new(),
            peer_of: BTreeMap::new(),
            next_link: 0,
        }
    }

    fn link(&mut self, ep: EpId, peer: Option<SocketAddr>, swarm: &mut Swarm) -> LinkId {
        if let Some(&l) = self.link_of.get(&(ep, peer)) {
            return l;
        }
        let l = self.next_link;
        self.next_link += 1;
        self.link_of.insert((ep, peer), l);
        self.peer_of.insert(l, (ep, peer));
        swarm.router.add_link(l);
        l
    }

    fn send(&mut self, links: &[LinkId], bytes: &Arc<[u8]>, ep_tx: &[mpsc::Sender<Outbound>]) {
        for l in links {
            if let Some(&(ep, peer)) = self.peer_of.get(l) {
                let m = Outbound {
                    peer,
                    bytes: bytes.clone(),
                };
                let tx = &ep_tx[ep as usize];
                let e = &mut self.eps[ep as usize];
                match tx.try_send(m) {
                    Ok(()) => e.frames_out += 1,
                    Err(_) => e.queue_drops += 1,
                }
                e.queue_high = e.queue_high.max(tx.max_capacity() - tx.capacity());
            }
        }
    }

    fn inbound(
        &mut self,
        m: Inbound,
        swarm: &mut Swarm,
        now: u64,
        tlog: &mut Option<tlog::Tlog>,
        urls: &[EndpointUrl],
    ) -> anyhow::Result<()> {
        match m {
            Inbound::Frames {
                ep,
                peer,
                frames,
                bytes,
                stats,
            } => {
                let e = &mut self.eps[ep as usize];
                e.bytes_in += bytes as u64;
                e.frames_in += frames.len() as u64;
                e.parse.add(&stats);
                if stats.dropped() > 0 {
                    tracing::debug!(endpoint = %urls[ep as usize], ?stats, "dropped bad bytes");
                }
                let link = self.link(ep, peer, swarm);
                for f in frames {
                    if let Some(t) = tlog.as_mut() {
                        t.write(&f.bytes)?;
                    }
                    swarm.handle_frame(now, link, &f);
                }
            }
            Inbound::Up { ep, peer } => {
                self.link(ep, peer, swarm);
                tracing::info!(endpoint = %urls[ep as usize], peer = ?peer, "link up");
            }
            Inbound::Down { ep, peer } => {
                if let Some(l) = self.link_of.remove(&(ep, peer)) {
                    self.peer_of.remove(&l);
                    swarm.router.remove_link(l);
                }
                tracing::info!(endpoint = %urls[ep as usize], peer = ?peer, "link down");
            }
            Inbound::Failed { ep, error } => {
                tracing::error!(endpoint = %urls[ep as usize], %error, "endpoint failed");
            }
        }
        Ok(())
    }
}

fn log_stats(urls: &[EndpointUrl], eps: &[EndpointStats], swarm: &Swarm) {
    for (u, e) in urls.iter().zip(eps) {
        tracing::info!(
            endpoint = %u,
            frames_in = e.frames_in,
            frames_out = e.frames_out,
            crc_errors = e.parse.crc_errors,
            truncated = e.parse.truncated,
            unknown_ids = e.parse.unknown_ids,
            junk_bytes = e.parse.junk_bytes,
            unsigned_rejected = e.parse.unsigned_rejected,
            bad_signature = e.parse.bad_signature,
            replayed = e.parse.replayed,
            queue_drops = e.queue_drops,
            queue_high = e.queue_high,
            "link counters"
        );
    }
    let r = &swarm.router.stats;
    tracing::info!(
        sim_time = format!("{:.1}", swarm.sim_us as f64 * 1e-6),
        forwarded = r.forwarded,
        unknown_target = r.unknown_target,
        sysid_conflicts = r.sysid_conflicts,
        undecodable = swarm.stats.undecodable,
        "swarm counters"
    );
}
