//! One task per endpoint: own tokio sockets (the `mavlink` crate is only the
//! codec). Each datagram is parsed on its own; TCP bytes go through a
//! stream parser per connection. Frames go to the hub tagged with the peer
//! they came from; the hub sends packets back addressed to a peer (or to
//! every peer of the endpoint).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::{broadcast, mpsc};

use crate::mav::codec::{parse_datagram, ParseStats, RawFrame, StreamParser};
use crate::mav::faults::Faults;
use crate::mav::signing::{Reject, Signing, EPOCH_2015_S};
use crate::mav::url::{EndpointUrl, Kind};

/// Index of an endpoint in the service's list.
pub type EpId = u16;

/// What endpoint tasks tell the hub.
#[derive(Debug)]
pub enum Inbound {
    Frames {
        ep: EpId,
        /// The peer (None for the single peer of udpout/tcpout).
        peer: Option<SocketAddr>,
        frames: Vec<RawFrame>,
        /// Raw bytes as received (for the tlog and counters).
        bytes: usize,
        stats: ParseStats,
    },
    Up {
        ep: EpId,
        peer: Option<SocketAddr>,
    },
    Down {
        ep: EpId,
        peer: Option<SocketAddr>,
    },
    /// A socket error that ends the endpoint (bind failure and the like).
    Failed {
        ep: EpId,
        error: String,
    },
}

/// A packet from the hub to one peer of an endpoint (None = every peer).
#[derive(Debug, Clone)]
pub struct Outbound {
    pub peer: Option<SocketAddr>,
    pub bytes: Arc<[u8]>,
}

/// Peers a `udpin` endpoint serves at once.
pub const MAX_UDP_PEERS: usize = 64;

/// Per-connection writer queue length; a slow TCP client loses packets
/// (counted) instead of stalling the swarm.
const CONN_QUEUE: usize = 4096;

pub async fn bind_udp(url: &EndpointUrl) -> std::io::Result<UdpSocket> {
    match url.kind {
        Kind::UdpIn => UdpSocket::bind(url.addr()).await,
        _ => {
            let remote = tokio::net::lookup_host(url.addr())
                .await?
                .next()
                .ok_or_else(|| std::io::Error::other(format!("cannot resolve {}", url.addr())))?;
            let local: SocketAddr = if remote.is_ipv4() {
                "0.0.0.0:0".parse().expect("literal")
            } else {
                "[::]:0".parse().expect("literal")
            };
            UdpSocket::bind(local).await
        }
    }
}

/// Runs one endpoint until shutdown. Bind errors are reported as
/// `Inbound::Failed` (the service treats them as fatal at start-up).
pub async fn run(
    ep: EpId,
    url: EndpointUrl,
    to_hub: mpsc::Sender<Inbound>,
    mut from_hub: mpsc::Receiver<Outbound>,
    mut shutdown: broadcast::Receiver<()>,
    ready: tokio::sync::oneshot::Sender<Result<SocketAddr, String>>,
) {
    match url.kind {
        Kind::UdpIn | Kind::UdpOut => {
            let sock = match bind_udp(&url).await {
                Ok(s) => s,
                Err(e) => {
                    let _ = ready.send(Err(format!("{url}: {e}")));
                    return;
                }
            };
            let remote = if url.kind == Kind::UdpOut {
                match tokio::net::lookup_host(url.addr())
                    .await
                    .map(|mut a| a.next())
                {
                    Ok(Some(a)) => Some(a),
                    _ => {
                        let _ = ready.send(Err(format!("{url}: cannot resolve host")));
                        return;
                    }
                }
            } else {
                None
            };
            // The link is up before the hub starts (no telemetry lost).
            if remote.is_some() {
                let _ = to_hub.send(Inbound::Up { ep, peer: None }).await;
            }
            let _ = ready.send(sock.local_addr().map_err(|e| e.to_string()));
            udp_loop(ep, sock, remote, &url, to_hub, &mut from_hub, &mut shutdown).await;
        }
        Kind::TcpIn => {
            let l = match TcpListener::bind(url.addr()).await {
                Ok(l) => l,
                Err(e) => {
                    let _ = ready.send(Err(format!("{url}: {e}")));
                    return;
                }
            };
            let _ = ready.send(l.local_addr().map_err(|e| e.to_string()));
            tcpin_loop(ep, l, to_hub, &mut from_hub, &mut shutdown).await;
        }
        Kind::TcpOut => {
            let _ = ready.send(Ok("0.0.0.0:0".parse().expect("literal")));
            tcpout_loop(ep, url, to_hub, &mut from_hub, &mut shutdown).await;
        }
    }
}

/// The signing clock: 10 µs units since 2015-01-01 (the MAVLink signing
/// timestamp). The wall clock is read here, in the service, never in the
/// sans-IO signing machine.
fn signing_clock() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| (d.as_micros() as u64 / 10).saturating_sub(EPOCH_2015_S * 100_000))
        .unwrap_or(0)
}

/// One datagram from the socket (or out of the fault queue) into the hub.
/// False when the hub is gone.
#[allow(clippy::too_many_arguments)]
async fn udp_in(
    ep: EpId,
    data: &[u8],
    from: SocketAddr,
    remote: Option<SocketAddr>,
    peers: &mut Vec<SocketAddr>,
    signing: &mut Option<Signing>,
    to_hub: &mpsc::Sender<Inbound>,
) -> bool {
    let mut stats = ParseStats::default();
    let mut frames = parse_datagram(data, &mut stats);
    if let Some(sg) = signing.as_mut() {
        // Refused frames go no further: not to the vehicles, not forwarded,
        // and the peer is not learnt from them.
        let now = signing_clock();
        frames.retain(|f| match sg.check(f, now) {
            Ok(()) => true,
            Err(Reject::Unsigned) => {
                stats.unsigned_rejected += 1;
                false
            }
            Err(Reject::BadSignature) => {
                stats.bad_signature += 1;
                false
            }
            Err(Reject::Replayed | Reject::Stale) => {
                stats.replayed += 1;
                false
            }
        });
        if frames.is_empty() {
            let _ = to_hub
                .send(Inbound::Frames {
                    ep,
                    peer: None,
                    frames,
                    bytes: data.len(),
                    stats,
                })
                .await;
            return true;
        }
    }
    let peer = if remote.is_some() {
        None
    } else {
        if !peers.contains(&from) {
            // Bounded: a flood from many source ports must not grow the
            // peer list (and the router) without end; the longest-known
            // peer goes first.
            if peers.len() >= MAX_UDP_PEERS {
                let old = peers.remove(0);
                tracing::warn!(peer = %old, "udpin: too many peers, forgetting the oldest");
                let _ = to_hub
                    .send(Inbound::Down {
                        ep,
                        peer: Some(old),
                    })
                    .await;
            }
            peers.push(from);
            let _ = to_hub
                .send(Inbound::Up {
                    ep,
                    peer: Some(from),
                })
                .await;
        }
        Some(from)
    };
    to_hub
        .send(Inbound::Frames {
            ep,
            peer,
            frames,
            bytes: data.len(),
            stats,
        })
        .await
        .is_ok()
}

async fn udp_loop(
    ep: EpId,
    sock: UdpSocket,
    remote: Option<SocketAddr>,
    // Its fault injection and signing options.
    url: &EndpointUrl,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let sock = Arc::new(sock);
    let (faults, signing) = (url.faults, url.signing);
    let mut signing = signing.map(|s| Signing::new(s.key, s.policy, ep as u8));
    // udpin: every peer that has spoken to us, served until shutdown.
    let mut peers: Vec<SocketAddr> = Vec::new();
    let mut buf = vec![0u8; 65_536];
    // Injected faults: each direction through its own seeded queue.
    let mut f_in: Option<Faults<(Vec<u8>, SocketAddr)>> = faults.map(|f| Faults::new(f, 0));
    let mut f_out: Option<Faults<(Arc<[u8]>, SocketAddr)>> = faults.map(|f| Faults::new(f, 1));
    let t0 = tokio::time::Instant::now();
    let now = || t0.elapsed().as_micros() as u64;
    'run: loop {
        // Release what the fault queues hold and is due.
        let t = now();
        while let Some((data, from)) = f_in.as_mut().and_then(|f| f.pop_due(t)) {
            if !udp_in(ep, &data, from, remote, &mut peers, &mut signing, &to_hub).await {
                break 'run;
            }
        }
        while let Some((bytes, to)) = f_out.as_mut().and_then(|f| f.pop_due(t)) {
            let _ = sock.send_to(&bytes, to).await;
        }
        let due = [
            f_in.as_ref().and_then(|f| f.next_due()),
            f_out.as_ref().and_then(|f| f.next_due()),
        ]
        .into_iter()
        .flatten()
        .min();
        let wake = async {
            match due {
                Some(d) => tokio::time::sleep_until(t0 + Duration::from_micros(d)).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            _ = shutdown.recv() => break,
            _ = wake => {}
            r = sock.recv_from(&mut buf) => match r {
                Ok((n, from)) => {
                    if let Some(f) = f_in.as_mut() {
                        f.push(now(), (buf[..n].to_vec(), from));
                    } else if !udp_in(ep, &buf[..n], from, remote, &mut peers, &mut signing, &to_hub).await {
                        break;
                    }
                }
                // ICMP port unreachable after sending to a closed udpout port
                // shows up here on Linux: not fatal, the GCS may start later.
                Err(e) if matches!(e.kind(), std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::ConnectionReset) => {}
                Err(e) => {
                    let _ = to_hub.send(Inbound::Failed { ep, error: e.to_string() }).await;
                    break;
                }
            },
            m = from_hub.recv() => {
                let Some(mut m) = m else { break };
                if let Some(sg) = signing.as_mut() {
                    m.bytes = sg.sign(&m.bytes, signing_clock()).into();
                }
                let targets: Vec<SocketAddr> = match (remote, m.peer) {
                    (Some(r), _) => vec![r],
                    (None, Some(p)) => vec![p],
                    (None, None) => peers.clone(),
                };
                for t in targets {
                    if let Some(f) = f_out.as_mut() {
                        f.push(now(), (m.bytes.clone(), t));
                        continue;
                    }
                    // A full socket buffer or unreachable peer loses this
                    // packet only; UDP promises no more.
                    let _ = sock.send_to(&m.bytes, t).await;
                }
            }
        }
    }
    if let (Some(i), Some(o)) = (&f_in, &f_out) {
        tracing::info!(
            endpoint = ep,
            in_packets = i.stats.packets,
            in_dropped = i.stats.dropped,
            in_duplicated = i.stats.duplicated,
            in_reordered = i.stats.reordered,
            out_packets = o.stats.packets,
            out_dropped = o.stats.dropped,
            out_duplicated = o.stats.duplicated,
            out_reordered = o.stats.reordered,
            "injected faults"
        );
    }
}

/// Reads one TCP connection into the hub until it closes.
async fn tcp_reader(
    ep: EpId,
    peer: Option<SocketAddr>,
    mut rd: tokio::net::tcp::OwnedReadHalf,
    to_hub: mpsc::Sender<Inbound>,
) {
    let mut p = StreamParser::default();
    let mut buf = vec![0u8; 16_384];
    loop {
        match rd.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                let before = p.stats;
                let frames = p.push(&buf[..n]);
                let mut stats = p.stats;
                stats.frames -= before.frames;
                stats.crc_errors -= before.crc_errors;
                stats.truncated -= before.truncated;
                stats.unknown_ids -= before.unknown_ids;
                stats.bad_flags -= before.bad_flags;
                stats.junk_bytes -= before.junk_bytes;
                if to_hub
                    .send(Inbound::Frames {
                        ep,
                        peer,
                        frames,
                        bytes: n,
                        stats,
                    })
                    .await
                    .is_err()
                {
                    break;
                }
            }
        }
    }
}

async fn tcp_writer(mut wr: tokio::net::tcp::OwnedWriteHalf, mut rx: mpsc::Receiver<Arc<[u8]>>) {
    while let Some(b) = rx.recv().await {
        if wr.write_all(&b).await.is_err() {
            break;
        }
    }
}

async fn tcpin_loop(
    ep: EpId,
    l: TcpListener,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let mut conns: BTreeMap<SocketAddr, mpsc::Sender<Arc<[u8]>>> = BTreeMap::new();
    let (gone_tx, mut gone_rx) = mpsc::channel::<SocketAddr>(64);
    loop {
        tokio::select! {
            _ = shutdown.recv() => break,
            a = l.accept() => {
                let Ok((s, addr)) = a else { continue };
                let _ = s.set_nodelay(true);
                let (rd, wr) = s.into_split();
                let (tx, rx) = mpsc::channel(CONN_QUEUE);
                conns.insert(addr, tx);
                let _ = to_hub.send(Inbound::Up { ep, peer: Some(addr) }).await;
                let hub = to_hub.clone();
                let gone = gone_tx.clone();
                tokio::spawn(async move {
                    let w = tokio::spawn(tcp_writer(wr, rx));
                    tcp_reader(ep, Some(addr), rd, hub.clone()).await;
                    w.abort();
                    let _ = hub.send(Inbound::Down { ep, peer: Some(addr) }).await;
                    let _ = gone.send(addr).await;
                });
            }
            Some(addr) = gone_rx.recv() => { conns.remove(&addr); }
            m = from_hub.recv() => {
                let Some(m) = m else { break };
                match m.peer {
                    Some(p) => { if let Some(c) = conns.get(&p) { let _ = c.try_send(m.bytes); } }
                    None => for c in conns.values() { let _ = c.try_send(m.bytes.clone()); },
                }
            }
        }
    }
}

async fn tcpout_loop(
    ep: EpId,
    url: EndpointUrl,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let mut backoff = Duration::from_millis(250);
    loop {
        let conn = tokio::select! {
            _ = shutdown.recv() => return,
            c = TcpStream::connect(url.addr()) => c,
        };
        let s = match conn {
            Ok(s) => s,
            Err(e) => {
                tracing::debug!(endpoint = %url, error = %e, "connect failed; retrying in {:?}", backoff);
                // Packets for a link that is down are dropped while waiting.
                let sleep = tokio::time::sleep(backoff);
                tokio::pin!(sleep);
                loop {
                    tokio::select! {
                        _ = shutdown.recv() => return,
                        _ = &mut sleep => break,
                        m = from_hub.recv() => if m.is_none() { return },
                    }
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        backoff = Duration::from_millis(250);
        tracing::info!(endpoint = %url, "connected");
        let _ = s.set_nodelay(true);
        let (rd, wr) = s.into_split();
        let (tx, rx) = mpsc::channel(CONN_QUEUE);
        let _ = to_hub.send(Inbound::Up { ep, peer: None }).await;
        let mut reader = tokio::spawn(tcp_reader(ep, None, rd, to_hub.clone()));
        let writer = tokio::spawn(tcp_writer(wr, rx));
        loop {
            tokio::select! {
                _ = shutdown.recv() => { reader.abort(); writer.abort(); return; }
                _ = &mut reader => break,
                m = from_hub.recv() => {
                    let Some(m) = m else { reader.abort(); writer.abort(); return };
                    let _ = tx.try_send(m.bytes);
                }
            }
        }
        writer.abort();
        tracing::warn!(endpoint = %url, "connection lost; reconnecting");
        let _ = to_hub.send(Inbound::Down { ep, peer: None }).await;
    }
}
