//! Soak benchmark (a bench binary that prints its figures;
//! `cargo bench --bench soak`). `swarmgate sitl` (release build, its own
//! process) runs 250 vehicles with their default telemetry in real time
//! for 10 minutes, with three ground stations on loopback: one as
//! QGroundControl listens (the SITL's `udpout` endpoint) and two as
//! MAVProxy or pymavlink scripts connect (two peers of its `udpin`
//! endpoint). Each station sends its heartbeat at 1 Hz and, in turn, sets a
//! parameter and checks the echo, uploads a 6-item mission and downloads
//! it back, and fetches a vehicle's whole parameter list.
//!
//! Printed: the SITL's RSS and CPU every minute (memory flat?), its
//! endpoint queues' high-water marks (no queue growth?), and the frame
//! accounting in both directions: what each side sent, what the other
//! received, and every difference explained by a counter (the SITL's
//! queue drops and socket send errors, and the kernel's UDP receive-buffer
//! drops from /proc/net/snmp).
//!
//! `SOAK_SECS` (default 600) and `SOAK_VEHICLES` (default 250) change the
//! run.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use tokio::net::UdpSocket;

/// /proc/net/snmp's Udp counters (all of this machine's UDP sockets; the
/// soak is the only traffic to speak of while it runs).
#[derive(Debug, Default, Clone, Copy)]
struct UdpSnmp {
    in_datagrams: u64,
    in_errors: u64,
    rcvbuf_errors: u64,
    sndbuf_errors: u64,
}

fn udp_snmp() -> UdpSnmp {
    let s = std::fs::read_to_string("/proc/net/snmp").unwrap_or_default();
    let mut lines = s.lines().filter(|l| l.starts_with("Udp:"));
    let (Some(h), Some(v)) = (lines.next(), lines.next()) else {
        return UdpSnmp::default();
    };
    let m: BTreeMap<&str, u64> = h
        .split_whitespace()
        .zip(v.split_whitespace())
        .skip(1)
        .filter_map(|(k, v)| Some((k, v.parse().ok()?)))
        .collect();
    let g = |k: &str| m.get(k).copied().unwrap_or(0);
    UdpSnmp {
        in_datagrams: g("InDatagrams"),
        in_errors: g("InErrors"),
        rcvbuf_errors: g("RcvbufErrors"),
        sndbuf_errors: g("SndbufErrors"),
    }
}

#[path = "common/procfs.rs"]
mod procfs;

// The same ground station as the lossy-link test and bench.
#[allow(dead_code)]
#[path = "../tests/it/gcs_client.rs"]
mod gcs_client;
use gcs_client::Gcs;

/// What one ground station did.
#[derive(Debug, Default)]
struct Ops {
    param_sets: (u64, u64),
    uploads: (u64, u64),
    downloads: (u64, u64),
    param_lists: (u64, u64),
    /// Upload times, s.
    upload_s: Vec<f64>,
}

fn tally(ok: bool, c: &mut (u64, u64)) {
    if ok {
        c.0 += 1
    } else {
        c.1 += 1
    }
}

fn item(seq: u16, k: u32) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        x: 473_977_420 + 300 * seq as i32 + k as i32,
        y: 85_455_940,
        z: 10.0 + seq as f32,
        target_component: 1,
        autocontinue: 1,
        ..Default::default()
    }
}

/// One station's life: traffic in turn until `stop`, then it only listens
/// until the SITL has gone (`gone`), so nothing in flight is miscounted.
async fn station(
    mut g: Gcs,
    n: u32,
    offset: u32,
    stop: Arc<AtomicBool>,
    gone: Arc<AtomicBool>,
) -> (Gcs, Ops) {
    let mut ops = Ops::default();
    // udpin peers speak first; the udpout station waits to be spoken to.
    while g.server.is_none() {
        g.idle(Duration::from_millis(200)).await;
    }
    let mut k = offset;
    while !stop.load(Ordering::Relaxed) {
        let sysid = (k % n + 1) as u8;
        match k % 4 {
            0 => {
                let v = 3.0 + (k % 7) as f32;
                let ok = g.set_param(sysid, "MPC_XY_CRUISE", v).await == Some(v);
                tally(ok, &mut ops.param_sets);
            }
            1 => {
                let items: Vec<_> = (0..6).map(|s| item(s, k)).collect();
                let t = Instant::now();
                let ok =
                    g.upload(sysid, &items).await == Some(MavMissionResult::MAV_MISSION_ACCEPTED);
                ops.upload_s.push(t.elapsed().as_secs_f64());
                tally(ok, &mut ops.uploads);
                let same = g.download(sysid).await.is_some_and(|b| {
                    b.len() == items.len()
                        && b.iter().zip(&items).all(|(a, i)| a.x == i.x && a.z == i.z)
                });
                tally(same, &mut ops.downloads);
            }
            2 => {
                let ok = g.param_list(sysid).await;
                tally(ok, &mut ops.param_lists);
            }
            _ => {}
        }
        k += 1;
        g.idle(Duration::from_secs(2)).await;
    }
    while !gone.load(Ordering::Relaxed) {
        g.idle(Duration::from_millis(100)).await;
    }
    g.idle(Duration::from_millis(500)).await;
    (g, ops)
}

fn counter(line: &str, key: &str) -> u64 {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn main() {
    let secs: u64 = std::env::var("SOAK_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let n: u32 = std::env::var("SOAK_VEHICLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(250);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let a = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let pa = a.local_addr().unwrap().port();
        let pb = {
            let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            s.local_addr().unwrap().port()
        };
        let log_path = std::env::temp_dir().join(format!("swarmgate-soak-{}.log", std::process::id()));
        let log = std::fs::File::create(&log_path).unwrap();
        let snmp0 = udp_snmp();
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_swarmgate"))
            .args(["sitl", "--vehicles", &n.to_string()])
            .arg("--endpoint")
            .arg(format!("udpout:127.0.0.1:{pa}"))
            .arg("--endpoint")
            .arg(format!("udpin:127.0.0.1:{pb}"))
            .stdout(std::process::Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start swarmgate sitl");
        let pid = child.id();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let stop = Arc::new(AtomicBool::new(false));
        let gone = Arc::new(AtomicBool::new(false));
        let mk = |sock: UdpSocket, to: Option<SocketAddr>, sysid: u8| {
            let mut g = Gcs::new(sock, to, sysid);
            g.heartbeat = true;
            g
        };
        let pb_addr: SocketAddr = format!("127.0.0.1:{pb}").parse().unwrap();
        let names = ["qgc-like (udpout)", "script 1 (udpin peer)", "script 2 (udpin peer)"];
        let stations = [
            mk(a, None, 255),
            mk(UdpSocket::bind("127.0.0.1:0").await.unwrap(), Some(pb_addr), 254),
            mk(UdpSocket::bind("127.0.0.1:0").await.unwrap(), Some(pb_addr), 253),
        ];
        let tasks: Vec<_> = stations
            .into_iter()
            .enumerate()
            .map(|(i, g)| tokio::spawn(station(g, n, i as u32 * 37, stop.clone(), gone.clone())))
            .collect();
        println!("soak: {n} vehicles, 3 ground stations on loopback, {secs} s");
        println!("| t, s | RSS, MB | CPU, % of a core | UDP rcvbuf drops (kernel) |");
        println!("|---|---|---|---|");
        let t0 = Instant::now();
        let mut rss = Vec::new();
        let cpu_secs = |pid| procfs::cpu_time(pid).as_secs_f64();
        let (mut cpu_prev, mut t_prev) = (cpu_secs(pid), Instant::now());
        let every = Duration::from_secs(60.min(secs.max(1)));
        while t0.elapsed() < Duration::from_secs(secs) {
            tokio::time::sleep(every.min(Duration::from_secs(secs).saturating_sub(t0.elapsed()))).await;
            let r = procfs::status_mb(pid, "VmRSS:");
            let c = cpu_secs(pid);
            let cpu = (c - cpu_prev) / t_prev.elapsed().as_secs_f64() * 100.0;
            (cpu_prev, t_prev) = (c, Instant::now());
            rss.push(r);
            println!(
                "| {:.0} | {r:.1} | {cpu:.1} | {} |",
                t0.elapsed().as_secs_f64(),
                udp_snmp().rcvbuf_errors - snmp0.rcvbuf_errors
            );
        }
        let hwm = procfs::status_mb(pid, "VmHWM:");
        stop.store(true, Ordering::Relaxed);
        // Let each station finish the operation it is in.
        tokio::time::sleep(Duration::from_secs(8)).await;
        let _ = std::process::Command::new("kill")
            .args(["-INT", &pid.to_string()])
            .status();
        let status = child.wait().unwrap();
        gone.store(true, Ordering::Relaxed);
        let mut reports = Vec::new();
        for t in tasks {
            reports.push(t.await.unwrap());
        }
        let snmp1 = udp_snmp();
        let out = std::fs::read_to_string(&log_path).unwrap_or_default();
        let link: Vec<&str> = out.lines().filter(|l| l.contains("link counters")).collect();
        let last_of = |ep: &str| {
            link.iter()
                .rev()
                .find(|l| l.contains(&format!("endpoint={ep}")))
                .copied()
                .unwrap_or("")
        };
        let la = last_of(&format!("udpout:127.0.0.1:{pa}"));
        let lb = last_of(&format!("udpin:127.0.0.1:{pb}"));
        let send_errors: u64 = out
            .lines()
            .filter(|l| l.contains("endpoint closed"))
            .map(|l| counter(l, "send_errors"))
            .sum();
        let warnings = out.lines().filter(|l| l.contains(" WARN ") || l.contains(" ERROR ")).count();
        println!();
        println!(
            "SITL exit: {status}; RSS first/last minute {:.1} / {:.1} MB, max {:.1} MB, peak (VmHWM) {hwm:.1} MB; {warnings} warnings or errors logged",
            rss.first().copied().unwrap_or(f64::NAN),
            rss.last().copied().unwrap_or(f64::NAN),
            rss.iter().cloned().fold(f64::NAN, f64::max),
        );
        println!("| station | frames received | frames sent | bad bytes | param sets ok/failed | uploads ok/failed (p50, max s) | downloads identical/not | param lists ok/failed |");
        println!("|---|---|---|---|---|---|---|---|");
        for ((g, r), name) in reports.iter_mut().zip(names) {
            r.upload_s.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let p50 = r.upload_s.get(r.upload_s.len() / 2).copied().unwrap_or(f64::NAN);
            let max = r.upload_s.last().copied().unwrap_or(f64::NAN);
            println!(
                "| {name} | {} | {} | {} | {}/{} | {}/{} ({p50:.2}, {max:.2}) | {}/{} | {}/{} |",
                g.frames_rx, g.frames_tx, g.bad_rx, r.param_sets.0, r.param_sets.1,
                r.uploads.0, r.uploads.1, r.downloads.0, r.downloads.1, r.param_lists.0, r.param_lists.1
            );
        }
        let out_a = counter(la, "frames_out");
        let out_b = counter(lb, "frames_out");
        let in_sitl = counter(la, "frames_in") + counter(lb, "frames_in");
        let qd = counter(la, "queue_drops") + counter(lb, "queue_drops");
        let rx_gcs: u64 = reports.iter().map(|(g, _)| g.frames_rx).sum();
        let tx_gcs: u64 = reports.iter().map(|(g, _)| g.frames_tx).sum();
        let kernel = snmp1.rcvbuf_errors - snmp0.rcvbuf_errors;
        let lost_down = (out_a + out_b).saturating_sub(rx_gcs);
        let lost_up = tx_gcs.saturating_sub(in_sitl);
        println!();
        println!(
            "SITL -> stations: {} frames queued to its endpoints ({out_a} udpout, {out_b} udpin), {rx_gcs} received: {lost_down} lost",
            out_a + out_b
        );
        println!("stations -> SITL: {tx_gcs} frames sent, {in_sitl} received: {lost_up} lost");
        println!(
            "explained by: kernel UDP receive-buffer drops {kernel} (InErrors {}, SndbufErrors {}), SITL socket send errors {send_errors}; not sent at all: SITL queue drops {qd}; queue high-water marks {} / {} of 8192",
            snmp1.in_errors - snmp0.in_errors,
            snmp1.sndbuf_errors - snmp0.sndbuf_errors,
            counter(la, "queue_high"),
            counter(lb, "queue_high"),
        );
        let unexplained = (lost_down + lost_up) as i64 - (kernel + send_errors) as i64;
        println!("unexplained: {unexplained} frames (UDP datagrams on this machine during the run: {})", snmp1.in_datagrams - snmp0.in_datagrams);
        let _ = std::fs::remove_file(&log_path);
    });
}
