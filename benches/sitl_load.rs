//! Load benchmark of `swarmgate sitl` (a bench binary that prints its
//! figures; `cargo bench --bench sitl_load`). Measures, on this machine:
//!
//! 1. lockstep throughput of the swarm machine with agents and MAVLink
//!    encoding (telemetry at its default rates, one link), single thread,
//!    for 5, 50 and 250 vehicles;
//! 2. CPU of the real service with 250 vehicles at 10 Hz control in real
//!    time, default telemetry to one udpout GCS endpoint;
//! 3. how long a GCS on loopback needs to know all 250 vehicles
//!    (heartbeat, full parameter list, mission download);
//! 4. COMMAND_LONG -> COMMAND_ACK round trip, p50 and p99, while all 250
//!    stream telemetry;
//! 5. `swarmgate sitl --lockstep` itself (the binary, not the in-process
//!    loop) at 5, 250 and 1,000 vehicles: vehicle-steps per wall and per CPU second,
//!    with one datagram per frame (the default) and with `?pack=on`, with
//!    the shipped model and, packed, with the light one;
//! 6. 250 vehicles all flying a formation with their agents (`--demo
//!    --formation disc`) in real time: CPU, RSS, frames/s, and from the
//!    demo's log the mean and largest distance to the slot and the closest
//!    two vehicles;
//! 7. 1,000 vehicles on 4 MAVLink networks flying with `--demo`, one
//!    ground station per network: how long each needs to know its 250
//!    vehicles, then CPU, RSS, frames/s and the demo's figures.
//!
//! `SITL_LOAD_SECS` sets the real-time measurement window (default 20 s).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use swarmgate::service::{self, SitlOptions};
use tokio::net::UdpSocket;

fn options(n: usize) -> SitlOptions {
    let mut o = SitlOptions::shipped(n).unwrap();
    o.config.link.stats_interval = 0.0;
    // The swarm machine's own throughput: the greedy agents at every size
    // (rollouts, on by default up to 16 vehicles, cost about 1 ms each).
    o.config.swarm.rollout = 0.0;
    o.demo = true;
    o
}

#[path = "common/procfs.rs"]
mod procfs;
use procfs::cpu_time;

fn rss_mb(pid: u32) -> f64 {
    procfs::status_mb(pid, "VmRSS:")
}

fn lockstep(n: usize) {
    let o = options(n);
    let mut swarm = service::build_swarm(&o);
    swarm.router.add_link(0);
    let mut demo = service::demo::DemoPilot::new(n);
    // Take off and enter the formation first (not timed).
    let mut link_us = 0;
    for _ in 0..200 {
        demo.tick(&mut swarm, link_us);
        swarm.step(link_us);
        link_us += swarm.step_us;
        swarm.handle_timeout(link_us, 1_000_000);
        while swarm.poll_transmit().is_some() {}
    }
    let steps = (200_000 / n).max(200);
    let mut bytes = 0usize;
    let t0 = Instant::now();
    for _ in 0..steps {
        swarm.step(link_us);
        // Link time advances with simulation time: telemetry as at 1x.
        link_us += swarm.step_us;
        swarm.handle_timeout(link_us, 1_000_000);
        while let Some(o) = swarm.poll_transmit() {
            bytes += o.bytes.len();
        }
    }
    let el = t0.elapsed().as_secs_f64();
    let vs = (steps * n) as f64 / el;
    println!(
        "lockstep {n:>3} vehicles: {:>9.0} vehicle-steps/s on one core ({:.1}x real time at 10 Hz), {:.1} MB/s of MAVLink",
        vs,
        vs / (n as f64 * 10.0),
        bytes as f64 / el / 1e6
    );
}

/// One frame from the benchmark's GCS (255:190), advancing its sequence.
fn gcs_frame(seq: &mut u8, m: &MavMessage) -> Vec<u8> {
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    codec::encode(h, m)
}

fn hb(seq: u8) -> Vec<u8> {
    codec::encode(
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        }),
    )
}

/// Closes a measurement window on the child: (wall s, CPU s, RSS MB) since
/// `w0` / `cpu0`, then stops it by SIGINT (the graceful path).
fn end_window(child: &mut std::process::Child, cpu0: Duration, w0: Instant) -> (f64, f64, f64) {
    let pid = child.id();
    let wall = w0.elapsed().as_secs_f64();
    let cpu = (cpu_time(pid) - cpu0).as_secs_f64();
    let rss = rss_mb(pid);
    let _ = std::process::Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status();
    let _ = child.wait();
    (wall, cpu, rss)
}

/// What a ground station learnt of its vehicles.
struct Discovery {
    server: Option<std::net::SocketAddr>,
    heartbeats: usize,
    full_params: usize,
    missions: usize,
    t_heartbeats: Option<Duration>,
    t_all: Option<Duration>,
    retries: u64,
}

impl Discovery {
    fn line(&self, n: usize, limit: u64) -> String {
        format!(
            "all heartbeats after {:.2} s; heartbeat + full parameter list + mission download of all after {} ({} re-requests for lost frames)",
            self.t_heartbeats.map(|d| d.as_secs_f64()).unwrap_or(f64::NAN),
            self.t_all
                .map(|d| format!("{:.2} s", d.as_secs_f64()))
                .unwrap_or_else(|| format!(
                    "(incomplete after {limit} s: {} of {n} heartbeats, {} parameter lists, {} missions)",
                    self.heartbeats, self.full_params, self.missions
                )),
            self.retries
        )
    }
}

/// A ground station on `gcs` discovering `n` vehicles: every heartbeat,
/// every parameter list and every mission, re-asking for what got lost as
/// a GCS does (UDP bursts lose frames), for at most `limit` s.
async fn discover(gcs: &UdpSocket, n: usize, limit: u64) -> Discovery {
    let mut buf = vec![0u8; 65536];
    let mut seq = 0u8;
    let t0 = Instant::now();
    let mut server = None;
    let mut hb_seen = BTreeSet::new();
    let mut params: BTreeMap<u8, (usize, BTreeSet<u16>)> = BTreeMap::new();
    let mut missions = BTreeSet::new();
    let mut t_heartbeats = None;
    let mut t_all = None;
    let mut requested_params = BTreeSet::new();
    let mut next_retry = Instant::now() + Duration::from_secs(1);
    let mut retries = 0u64;
    while t_all.is_none() && t0.elapsed() < Duration::from_secs(limit) {
        if let (Some(to), true) = (server, Instant::now() >= next_retry) {
            next_retry = Instant::now() + Duration::from_secs(1);
            let mut asks = Vec::new();
            for &sys in &hb_seen {
                match params.get(&sys) {
                    Some((c, got)) if *c > 0 => {
                        for i in (0..*c as u16).filter(|i| !got.contains(i)) {
                            asks.push(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                                param_index: i as i16,
                                target_system: sys,
                                target_component: 1,
                                param_id: "".into(),
                            }));
                        }
                    }
                    _ => asks.push(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                        target_system: sys,
                        target_component: 1,
                    })),
                }
                if !missions.contains(&sys) {
                    asks.push(MavMessage::MISSION_REQUEST_LIST(
                        MISSION_REQUEST_LIST_DATA {
                            target_system: sys,
                            target_component: 1,
                            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                        },
                    ));
                }
            }
            retries += asks.len() as u64;
            for m in asks {
                let b = gcs_frame(&mut seq, &m);
                gcs.send_to(&b, to).await.unwrap();
            }
        }
        let Ok(Ok((len, from))) =
            tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await
        else {
            continue;
        };
        if server.is_none() {
            server = Some(from);
            gcs.send_to(&hb(seq), from).await.unwrap();
            seq = seq.wrapping_add(1);
        }
        let mut st = ParseStats::default();
        for f in parse_datagram(&buf[..len], &mut st) {
            match f.decode() {
                Ok(MavMessage::HEARTBEAT(_)) => {
                    hb_seen.insert(f.sysid);
                    if requested_params.insert(f.sysid) {
                        // As a GCS does on first sight: the parameter list and the mission.
                        let m = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                            target_system: f.sysid,
                            target_component: 1,
                        });
                        let m2 = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                            target_system: f.sysid,
                            target_component: 1,
                            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                        });
                        for m in [m, m2] {
                            let b = gcs_frame(&mut seq, &m);
                            gcs.send_to(&b, from).await.unwrap();
                        }
                    }
                }
                Ok(MavMessage::PARAM_VALUE(v)) => {
                    let e = params.entry(f.sysid).or_default();
                    e.0 = v.param_count as usize;
                    e.1.insert(v.param_index);
                }
                Ok(MavMessage::MISSION_COUNT(_)) => {
                    missions.insert(f.sysid);
                }
                _ => {}
            }
        }
        if t_heartbeats.is_none() && hb_seen.len() == n {
            t_heartbeats = Some(t0.elapsed());
        }
        let params_done =
            params.len() == n && params.values().all(|(c, s)| *c > 0 && s.len() == *c);
        if hb_seen.len() == n && params_done && missions.len() == n {
            t_all = Some(t0.elapsed());
        }
    }
    Discovery {
        server,
        heartbeats: hb_seen.len(),
        full_params: params
            .values()
            .filter(|(c, s)| *c > 0 && s.len() == *c)
            .count(),
        missions: missions.len(),
        t_heartbeats,
        t_all,
        retries,
    }
}

async fn realtime(n: usize, secs: f64) {
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = gcs.local_addr().unwrap().port();
    // The service in its own process (release build), so its CPU is its own.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_swarmgate"))
        .args(["sitl", "--vehicles", &n.to_string(), "--endpoint"])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start swarmgate sitl");
    let pid = child.id();
    let mut buf = vec![0u8; 65536];
    let mut seq = 100u8;
    let d = discover(&gcs, n, 60).await;
    println!("GCS on loopback, {n} vehicles: {}", d.line(n, 60));
    let server = d.server.expect("the swarm sent something");
    // Phase B: CPU over a window of steady streaming, with command round trips.
    let cpu0 = cpu_time(pid);
    let w0 = Instant::now();
    let mut rtts = Vec::new();
    let mut next_cmd = Instant::now();
    let mut pending: Option<(u8, Instant)> = None;
    let mut k = 0u32;
    let mut frames_b = 0u64;
    while w0.elapsed() < Duration::from_secs_f64(secs) {
        if pending.is_none() && Instant::now() >= next_cmd {
            let target = (k % n as u32) as u8 + 1;
            k += 1;
            let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 245.0, // REQUEST_MESSAGE EXTENDED_SYS_STATE
                command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
                target_system: target,
                target_component: 1,
                ..Default::default()
            });
            let b = gcs_frame(&mut seq, &m);
            pending = Some((target, Instant::now()));
            gcs.send_to(&b, server).await.unwrap();
            next_cmd = Instant::now() + Duration::from_millis(20);
        }
        let Ok(Ok((len, _))) =
            tokio::time::timeout(Duration::from_millis(50), gcs.recv_from(&mut buf)).await
        else {
            continue;
        };
        let mut st = ParseStats::default();
        for f in parse_datagram(&buf[..len], &mut st) {
            frames_b += 1;
            if let (Some((t, at)), 77) = (pending, f.msgid) {
                if f.sysid == t {
                    rtts.push(at.elapsed().as_secs_f64() * 1e3);
                    pending = None;
                }
            }
        }
    }
    let (wall, cpu, rss) = end_window(&mut child, cpu0, w0);
    rtts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pct = |p: f64| {
        rtts.get(((rtts.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "real time, {n} vehicles, 10 Hz control, default telemetry to one udpout GCS: {:.1}% of one core ({:.3}% per vehicle), {:.0} frames/s received, RSS {:.0} MB",
        cpu / wall * 100.0,
        cpu / wall * 100.0 / n as f64,
        frames_b as f64 / wall,
        rss
    );
    println!(
        "command round trip (COMMAND_LONG -> COMMAND_ACK) with {n} vehicles streaming: p50 {:.2} ms, p99 {:.2} ms over {} commands",
        pct(0.5),
        pct(0.99),
        rtts.len()
    );
}

/// `swarmgate sitl --lockstep` run to the end under bash's `time`, which
/// reports the child's own CPU.
/// `pack`: the endpoint packs a tick's frames into datagrams (`?pack=on`),
/// a few sends per tick instead of one per frame. `model`: another model
/// file than the shipped default.
fn sitl_lockstep(n: usize, sim_secs: f64, pack: bool, model: Option<&str>) {
    let bin = env!("CARGO_BIN_EXE_swarmgate");
    let model_arg = model.map_or(String::new(), |m| {
        format!("--model {}/{m}", env!("CARGO_MANIFEST_DIR"))
    });
    let endpoint = if pack {
        "'udpout:127.0.0.1:9?pack=on'"
    } else {
        "udpout:127.0.0.1:9"
    };
    let cmd = format!(
        "TIMEFORMAT='%R %U %S'; time {bin} sitl --vehicles {n} --demo --lockstep --rollout-horizon 0 --duration {sim_secs} --endpoint {endpoint} {model_arg} --log-level error"
    );
    let out = std::process::Command::new("bash")
        .args(["-c", &cmd])
        .output()
        .expect("bash");
    let text = String::from_utf8_lossy(&out.stderr);
    let Some(t) = text.lines().rev().find_map(|l| {
        let v: Vec<f64> = l
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        (v.len() == 3).then_some(v)
    }) else {
        println!("sitl --lockstep {n} vehicles: no timing ({text})");
        return;
    };
    let steps = n as f64 * sim_secs * 10.0;
    println!(
        "sitl --lockstep, {n:>3} vehicles, {sim_secs} s simulated{}{}: {:.2} s wall, {:.2} s CPU: {:.0} vehicle-steps per wall second, {:.0} per CPU second (start-up included)",
        if pack { ", frames packed" } else { "" },
        model.map_or(String::new(), |m| format!(", {m}")),
        t[0],
        t[1] + t[2],
        steps / t[0],
        steps / (t[1] + t[2])
    );
}

/// The last value of `key="..."` in the demo's progress lines.
fn last_field(log: &str, key: &str) -> String {
    log.lines()
        .rev()
        .filter(|l| l.contains("distance to slot"))
        .find_map(|l| {
            let at = l.find(&format!("{key}=\""))? + key.len() + 2;
            l[at..].split('"').next().map(str::to_string)
        })
        .unwrap_or_else(|| "-".into())
}

async fn flying(n: usize, secs: f64) {
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = gcs.local_addr().unwrap().port();
    let log_path =
        std::env::temp_dir().join(format!("sitl-load-flying-{}.log", std::process::id()));
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_swarmgate"))
        .args([
            "sitl",
            "--vehicles",
            &n.to_string(),
            "--demo",
            "--formation",
            "disc",
        ])
        .arg("--endpoint")
        .arg(format!("udpout:127.0.0.1:{port}"))
        .stderr(log)
        .spawn()
        .expect("start swarmgate sitl");
    let pid = child.id();
    let mut buf = vec![0u8; 65536];
    // Take-off and assembly (not measured), then the window.
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(45) {
        let _ = tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await;
    }
    let cpu0 = cpu_time(pid);
    let w0 = Instant::now();
    let mut frames = 0u64;
    while w0.elapsed() < Duration::from_secs_f64(secs) {
        let Ok(Ok((len, _))) =
            tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await
        else {
            continue;
        };
        let mut st = ParseStats::default();
        frames += parse_datagram(&buf[..len], &mut st).len() as u64;
    }
    let (wall, cpu, rss) = end_window(&mut child, cpu0, w0);
    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
    let _ = std::fs::remove_file(&log_path);
    println!(
        "real time, {n} vehicles flying `disc` with their agents: {:.1}% of one core, RSS {:.0} MB, {:.0} frames/s received; at the last progress line: mean distance to slot {} m, largest {} m, closest two vehicles {} m apart",
        cpu / wall * 100.0,
        rss,
        frames as f64 / wall,
        last_field(&text, "mean_m"),
        last_field(&text, "max_m"),
        last_field(&text, "min_separation_m")
    );
}

/// `count` UDP sockets on consecutive loopback ports (network k's ground
/// station listens on the first port plus k).
async fn consecutive_sockets(count: u16) -> Vec<Arc<UdpSocket>> {
    for attempt in 0..200u16 {
        let base = 20_000 + (std::process::id() as u16 % 2_000) * 8 + attempt * 17;
        let mut v = vec![];
        for k in 0..count {
            match UdpSocket::bind(("127.0.0.1", base + k)).await {
                Ok(s) => v.push(Arc::new(s)),
                Err(_) => break,
            }
        }
        if v.len() == count as usize {
            return v;
        }
    }
    panic!("no {count} consecutive free UDP ports");
}

/// 1,000 vehicles (the default split: 4 networks of 250, network k on the
/// endpoint's port plus k) flying the default formation with `--demo`, one
/// ground station per network: how long each needs to know its 250
/// vehicles, then CPU, RSS and frames/s over the window.
async fn networks(n: usize, secs: f64) {
    let count = n.div_ceil(250) as u16;
    let gcss = consecutive_sockets(count).await;
    let port = gcss[0].local_addr().unwrap().port();
    let log_path =
        std::env::temp_dir().join(format!("sitl-load-networks-{}.log", std::process::id()));
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_swarmgate"))
        .args(["sitl", "--vehicles", &n.to_string(), "--demo", "--endpoint"])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .stderr(log)
        .spawn()
        .expect("start swarmgate sitl");
    let pid = child.id();
    let found = discover_all(&gcss, n).await;
    for (k, (d, per)) in found.iter().enumerate() {
        println!(
            "{n} vehicles on {count} networks, GCS of network {k} ({per} vehicles): {}",
            d.line(*per, 90)
        );
    }
    // Take-off and assembly (not measured), then the window.
    let settle = Instant::now();
    let mut buf = vec![0u8; 65536];
    while settle.elapsed() < Duration::from_secs(45) {
        for g in &gcss {
            while let Ok(Ok(_)) =
                tokio::time::timeout(Duration::from_millis(1), g.recv_from(&mut buf)).await
            {
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let cpu0 = cpu_time(pid);
    let w0 = Instant::now();
    let mut frames = 0u64;
    while w0.elapsed() < Duration::from_secs_f64(secs) {
        for g in &gcss {
            while let Ok(Ok((len, _))) =
                tokio::time::timeout(Duration::from_millis(1), g.recv_from(&mut buf)).await
            {
                let mut st = ParseStats::default();
                frames += parse_datagram(&buf[..len], &mut st).len() as u64;
            }
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let (wall, cpu, rss) = end_window(&mut child, cpu0, w0);
    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
    let _ = std::fs::remove_file(&log_path);
    println!(
        "real time, {n} vehicles on {count} networks flying the default formation: {:.1}% of one core, RSS {:.0} MB, {:.0} frames/s received by the {count} ground stations; at the last progress line: mean distance to slot {} m, largest {} m, closest two vehicles {} m apart",
        cpu / wall * 100.0,
        rss,
        frames as f64 / wall,
        last_field(&text, "mean_m"),
        last_field(&text, "max_m"),
        last_field(&text, "min_separation_m")
    );
}

/// Every network's ground station discovering its vehicles at once.
async fn discover_all(gcss: &[Arc<UdpSocket>], n: usize) -> Vec<(Discovery, usize)> {
    let mut tasks = vec![];
    for (k, g) in gcss.iter().enumerate() {
        let (g, per) = (g.clone(), 250.min(n - k * 250));
        tasks.push(tokio::spawn(
            async move { (discover(&g, per, 90).await, per) },
        ));
    }
    let mut out = vec![];
    for t in tasks {
        out.push(t.await.expect("discovery task"));
    }
    out
}

/// The light model for large swarms (the README's "A light model").
const LIGHT: &str = "models/light-localization.safetensors";

fn main() {
    // `cargo bench` passes --bench; nothing else to parse.
    let secs: f64 = std::env::var("SITL_LOAD_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    println!("swarmgate sitl load benchmark");
    for n in [5, 50, 250] {
        lockstep(n);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(realtime(250, secs));
    for n in [5, 250, 1000] {
        sitl_lockstep(n, 600.0, false, None);
        sitl_lockstep(n, 600.0, true, None);
        sitl_lockstep(n, 600.0, true, Some(LIGHT));
    }
    rt.block_on(flying(250, secs));
    rt.block_on(networks(1000, secs));
}
