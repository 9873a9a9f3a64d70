//! `swarmgate agent`: the tokio loop around [`AgentLink`]s, one per vehicle
//! served, over one endpoint. Each link speaks as its vehicle's onboard
//! computer (sysid N, component 191) with its own sequence counter.

use std::future::Future;
use std::path::{Path, PathBuf};
use std::time::Duration;

use ::mavlink::MavHeader;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::time::Instant;

use crate::mav::codec;
use crate::mav::companion::{AgentLink, Saved, COMPID};
use crate::mav::url::EndpointUrl;

use super::endpoint::{self, Inbound, Outbound};

/// The state file of one agent in `dir`.
pub fn state_file(dir: &Path, sysid: u8) -> PathBuf {
    dir.join(format!("agent-{sysid}.json"))
}

/// Loads each link's saved state, if there is one. A file that does not
/// parse is an error naming it (a silently dropped mission is worse).
pub fn restore(dir: &Path, links: &mut [AgentLink]) -> anyhow::Result<()> {
    for l in links.iter_mut() {
        let path = state_file(dir, l.sysid);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => anyhow::bail!("{}: {e}", path.display()),
        };
        let saved: Saved =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        l.restore(&saved)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        tracing::info!(sysid = l.sysid, file = %path.display(), started = saved.started.is_some(), items = saved.mission.len(), "restored agent state");
    }
    Ok(())
}

fn save(dir: &Path, s: &Saved) -> std::io::Result<()> {
    let json = serde_json::to_string_pretty(s).unwrap_or_default();
    crate::service::files::write_atomic(&state_file(dir, s.sysid), json.as_bytes())
}

/// One message of agent `sysid` (component 191) as a frame to send, with
/// that link's own sequence counter.
fn frame(sysid: u8, seq: &mut u8, m: &::mavlink::dialects::common::MavMessage) -> Outbound {
    let h = MavHeader {
        system_id: sysid as u32,
        component_id: COMPID,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    Outbound {
        peer: None,
        frames: vec![codec::encode(h, m).into()],
    }
}

/// The endpoint task of a client (agent or ping): its stop signal, what
/// it receives, where to send, and the task, once the endpoint is open.
async fn open(
    url: &EndpointUrl,
    state_dir: Option<&std::path::Path>,
) -> anyhow::Result<(
    broadcast::Sender<()>,
    mpsc::Receiver<Inbound>,
    mpsc::Sender<Outbound>,
    tokio::task::JoinHandle<()>,
)> {
    let (stop_tx, _) = broadcast::channel::<()>(1);
    let (in_tx, in_rx) = mpsc::channel::<Inbound>(4096);
    let (out_tx, out_rx) = mpsc::channel::<Outbound>(4096);
    let (rtx, rrx) = oneshot::channel();
    let lease = match state_dir {
        Some(dir) => endpoint::SigningLease::open(dir)?,
        None => endpoint::SigningLease::memory(),
    };
    let task = tokio::spawn(endpoint::run(
        0,
        url.clone(),
        in_tx,
        out_rx,
        stop_tx.subscribe(),
        rtx,
        lease,
    ));
    rrx.await?
        .map_err(|e| anyhow::anyhow!("cannot open endpoint {e}"))?;
    Ok((stop_tx, in_rx, out_tx, task))
}

/// Listens on `url` until HEARTBEATs of `systems` different system ids
/// arrived or `timeout` passed; returns the system ids heard.
pub async fn ping(url: EndpointUrl, systems: usize, timeout: Duration) -> anyhow::Result<Vec<u8>> {
    let (stop_tx, mut in_rx, _out_tx, task) = open(&url, None).await?;
    let mut heard = std::collections::BTreeSet::new();
    let _ = tokio::time::timeout(timeout, async {
        while let Some(m) = in_rx.recv().await {
            if let Inbound::Frames { frames, .. } = m {
                for f in frames {
                    if f.msgid == 0 {
                        heard.insert(f.sysid);
                    }
                }
            }
            if heard.len() >= systems {
                break;
            }
        }
    })
    .await;
    let _ = stop_tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(1), task).await;
    Ok(heard.into_iter().collect())
}

pub async fn run(
    url: EndpointUrl,
    mut links: Vec<AgentLink>,
    state_dir: Option<PathBuf>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let (stop_tx, mut in_rx, out_tx, task) = open(&url, state_dir.as_deref()).await?;
    let start = Instant::now();
    let us = || start.elapsed().as_micros() as u64;
    let mut seq = vec![0u8; links.len()];
    // Telemetry in -> setpoint out, inside this process, µs.
    let mut latency: Vec<u64> = Vec::new();
    let mut rx_at: Option<Instant> = None;
    let mut next_log = Duration::from_secs(5);
    tokio::pin!(shutdown);
    loop {
        let now = us();
        for l in links.iter_mut() {
            l.handle_timeout(now);
        }
        for (i, l) in links.iter_mut().enumerate() {
            while let Some(m) = l.poll_transmit() {
                let is_setpoint = matches!(
                    m,
                    ::mavlink::dialects::common::MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                );
                let _ = out_tx.try_send(frame(l.sysid, &mut seq[i], &m));
                if let (true, Some(t)) = (is_setpoint, rx_at) {
                    if latency.len() < 1_000_000 {
                        latency.push(t.elapsed().as_micros() as u64);
                    }
                }
            }
        }
        if let Some(dir) = &state_dir {
            for l in links.iter_mut() {
                if let Some(saved) = l.take_saved() {
                    if let Err(e) = save(dir, &saved) {
                        tracing::error!(sysid = l.sysid, dir = %dir.display(), "cannot write the agent state: {e}");
                    }
                }
            }
        }
        if start.elapsed() >= next_log {
            next_log += Duration::from_secs(5);
            for l in &links {
                tracing::info!(
                    sysid = l.sysid,
                    flavour = ?l.flavour,
                    armed = l.armed,
                    started = l.started.is_some(),
                    engaged = l.engaged,
                    states = l.stats.states,
                    setpoints = l.stats.setpoints,
                    catch_up = l.guarded,
                    guard_steps = l.stats.guard_steps,
                    "agent"
                );
                if l.stats.states == 0 {
                    tracing::warn!(sysid = l.sysid, endpoint = %url, "no telemetry from the vehicle yet");
                }
            }
        }
        let deadline = links
            .iter()
            .map(|l| l.poll_timeout())
            .min()
            .unwrap_or(u64::MAX)
            .min(now + 200_000);
        let sleep =
            tokio::time::sleep_until(start + Duration::from_micros(deadline.max(now + 1_000)));
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            m = in_rx.recv() => {
                let Some(m) = m else { break };
                if let Inbound::Frames { frames, .. } = m {
                    rx_at = Some(Instant::now());
                    let now = us();
                    for f in frames {
                        let Ok(msg) = f.decode() else { continue };
                        for l in links.iter_mut() {
                            l.handle_message(now, f.sysid, f.compid, &msg);
                        }
                    }
                }
            }
            _ = sleep => {}
        }
    }
    // Hand the vehicles back before the link goes.
    for (i, l) in links.iter_mut().enumerate() {
        l.release();
        while let Some(m) = l.poll_transmit() {
            let _ = out_tx.try_send(frame(l.sysid, &mut seq[i], &m));
        }
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _ = stop_tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(2), task).await;
    if !latency.is_empty() {
        latency.sort_unstable();
        let p = |q: f64| latency[((latency.len() - 1) as f64 * q) as usize];
        tracing::info!(
            setpoints = latency.len(),
            p50_us = p(0.5),
            p99_us = p(0.99),
            "telemetry-in to setpoint-out latency inside the agent"
        );
    }
    Ok(())
}
