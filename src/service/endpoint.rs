//! One task per endpoint: own tokio sockets (the `mavlink` crate is only the
//! codec). Each datagram is parsed on its own; TCP bytes go through a
//! stream parser per connection. Frames go to the hub tagged with the peer
//! they came from; the hub sends packets back addressed to a peer (or to
//! every peer of the endpoint). With `?pack=on`, UDP sends what the hub
//! queued together packed into datagrams (`codec::pack_datagrams`).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::{broadcast, mpsc};

use crate::mav::codec::{
    pack_datagrams, parse_datagram, ParseStats, RawFrame, StreamParser, MAX_PACKED_DATAGRAM,
};
use crate::mav::faults::Faults;
use crate::mav::url::{EndpointUrl, Kind};

mod signing;
pub use signing::SigningLease;
use signing::{filter_in, sign_all, EpSigning, SharedSigning};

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

impl Inbound {
    /// The endpoint it came from.
    pub fn ep(&self) -> EpId {
        match self {
            Inbound::Frames { ep, .. }
            | Inbound::Up { ep, .. }
            | Inbound::Down { ep, .. }
            | Inbound::Failed { ep, .. } => *ep,
        }
    }
}

/// Frames from the hub to one peer of an endpoint (None = every peer), in
/// order: what one pass queued for the peer, as one message (a channel
/// send per frame would wake the endpoint task per frame).
#[derive(Debug, Clone)]
pub struct Outbound {
    pub peer: Option<SocketAddr>,
    pub frames: Vec<Arc<[u8]>>,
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
    lease: Arc<Mutex<SigningLease>>,
) {
    let signing: SharedSigning = match url.signing.as_ref() {
        None => None,
        Some(s) => match s.key.key() {
            Some(key) => Some(Arc::new(Mutex::new(EpSigning::new(
                key, s.policy, ep as u8, lease,
            )))),
            None => {
                let _ = ready.send(Err(format!("{url}: its key_file was not read")));
                return;
            }
        },
    };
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
            udp_loop(
                ep,
                sock,
                remote,
                &url,
                signing,
                to_hub,
                &mut from_hub,
                &mut shutdown,
            )
            .await;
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
            tcpin_loop(ep, l, signing, to_hub, &mut from_hub, &mut shutdown).await;
        }
        Kind::TcpOut => {
            let _ = ready.send(Ok("0.0.0.0:0".parse().expect("literal")));
            tcpout_loop(ep, url, signing, to_hub, &mut from_hub, &mut shutdown).await;
        }
    }
}

/// One datagram from the socket (or out of the fault queue) into the hub.
/// False when the hub is gone.
async fn udp_in(
    ep: EpId,
    data: &[u8],
    from: SocketAddr,
    remote: Option<SocketAddr>,
    peers: &mut Vec<SocketAddr>,
    signing: &SharedSigning,
    to_hub: &mpsc::Sender<Inbound>,
) -> bool {
    let mut stats = ParseStats::default();
    let mut frames = parse_datagram(data, &mut stats);
    if signing.is_some() {
        filter_in(signing, &mut frames, &mut stats);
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

/// Where a packet from the hub goes: the udpout remote, the one peer it is
/// addressed to, or every peer of a udpin endpoint.
fn udp_targets(
    remote: Option<SocketAddr>,
    peer: Option<SocketAddr>,
    peers: &[SocketAddr],
) -> Vec<SocketAddr> {
    match (remote, peer) {
        (Some(r), _) => vec![r],
        (None, Some(p)) => vec![p],
        (None, None) => peers.to_vec(),
    }
}

/// Hub messages one wake-up of a UDP endpoint takes at most.
const PACK_MESSAGES: usize = 64;

/// `first` and what else the hub has queued (up to `max` messages), signed.
fn take_queued(
    first: Option<Outbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    signing: &SharedSigning,
    max: usize,
) -> Vec<Outbound> {
    let mut batch: Vec<Outbound> = first.into_iter().collect();
    while batch.len() < max {
        let Ok(m) = from_hub.try_recv() else { break };
        batch.push(m);
    }
    batch.iter_mut().for_each(|m| sign_all(signing, m));
    batch
}

/// Sends the hub's frames, packed into datagrams of up to `cap` bytes (0: one
/// each); returns the frames in the datagrams the socket refused.
async fn send_packed(
    sock: &UdpSocket,
    cap: usize,
    batch: &[Outbound],
    remote: Option<SocketAddr>,
    peers: &[SocketAddr],
) -> u64 {
    let mut frames = Vec::new();
    for m in batch {
        for t in udp_targets(remote, m.peer, peers) {
            frames.extend(m.frames.iter().map(|b| (t, &b[..])));
        }
    }
    let mut errors = 0;
    if cap == 0 {
        // One datagram per frame, sent from the shared bytes without a copy.
        for (t, b) in frames {
            errors += u64::from(sock.send_to(b, t).await.is_err());
        }
        return errors;
    }
    for d in pack_datagrams(&frames, cap) {
        if sock.send_to(&d.bytes, d.to).await.is_err() {
            errors += d.frames;
        }
    }
    errors
}

// The socket, its options and its three channels; a struct would only
// rename them.
#[allow(clippy::too_many_arguments)]
async fn udp_loop(
    ep: EpId,
    sock: UdpSocket,
    remote: Option<SocketAddr>,
    // Its fault injection and signing options.
    url: &EndpointUrl,
    signing: SharedSigning,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let sock = Arc::new(sock);
    let faults = url.faults;
    let cap = if url.pack { MAX_PACKED_DATAGRAM } else { 0 };
    // udpin: every peer that has spoken to us, served until shutdown.
    let mut peers: Vec<SocketAddr> = Vec::new();
    let mut buf = vec![0u8; 65_536];
    // Injected faults: each direction through its own seeded queue.
    let mut f_in: Option<Faults<(Vec<u8>, SocketAddr)>> = faults.map(|f| Faults::new(f, 0));
    let mut f_out: Option<Faults<(Arc<[u8]>, SocketAddr)>> = faults.map(|f| Faults::new(f, 1));
    let t0 = tokio::time::Instant::now();
    let now = || t0.elapsed().as_micros() as u64;
    // Frames the socket refused (a full buffer, an unreachable peer):
    // UDP promises no more, but every loss is counted and logged at exit.
    let mut send_errors = 0u64;
    'run: loop {
        // Release what the fault queues hold and is due.
        let t = now();
        while let Some((data, from)) = f_in.as_mut().and_then(|f| f.pop_due(t)) {
            if !udp_in(ep, &data, from, remote, &mut peers, &signing, &to_hub).await {
                break 'run;
            }
        }
        while let Some((bytes, to)) = f_out.as_mut().and_then(|f| f.pop_due(t)) {
            if sock.send_to(&bytes, to).await.is_err() {
                send_errors += 1;
            }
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
                    } else if !udp_in(ep, &buf[..n], from, remote, &mut peers, &signing, &to_hub).await {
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
                let Some(m) = m else { break };
                // What else the hub has queued goes with it, at once.
                let batch = take_queued(Some(m), from_hub, &signing, PACK_MESSAGES);
                let Some(f) = f_out.as_mut() else {
                    send_errors += send_packed(&sock, cap, &batch, remote, &peers).await;
                    continue;
                };
                // Faults act on each frame as its own datagram, so their
                // rates mean what they say.
                for m in &batch {
                    for t in udp_targets(remote, m.peer, &peers) {
                        m.frames.iter().for_each(|b| f.push(now(), (b.clone(), t)));
                    }
                }
            }
        }
    }
    // What the hub queued before the stop still goes out (a clean stop
    // loses nothing), unless the fault queue holds it.
    let rest = take_queued(None, from_hub, &signing, usize::MAX);
    send_errors += send_packed(&sock, cap, &rest, remote, &peers).await;
    tracing::info!(
        endpoint = %url,
        send_errors,
        peers = peers.len(),
        "endpoint closed"
    );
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
    signing: SharedSigning,
    to_hub: mpsc::Sender<Inbound>,
) {
    let mut p = StreamParser::default();
    let mut buf = vec![0u8; 16_384];
    loop {
        match rd.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                let before = p.stats;
                let mut frames = p.push(&buf[..n]);
                let mut stats = p.stats;
                stats.frames -= before.frames;
                stats.crc_errors -= before.crc_errors;
                stats.truncated -= before.truncated;
                stats.unknown_ids -= before.unknown_ids;
                stats.bad_flags -= before.bad_flags;
                stats.junk_bytes -= before.junk_bytes;
                filter_in(&signing, &mut frames, &mut stats);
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

/// Back-off after a failed `accept`, doubling from the first to the last.
const ACCEPT_BACKOFF_MIN: Duration = Duration::from_millis(10);
const ACCEPT_BACKOFF_MAX: Duration = Duration::from_secs(1);

async fn tcpin_loop(
    ep: EpId,
    l: TcpListener,
    signing: SharedSigning,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let mut conns: BTreeMap<SocketAddr, mpsc::Sender<Arc<[u8]>>> = BTreeMap::new();
    let (gone_tx, mut gone_rx) = mpsc::channel::<SocketAddr>(64);
    // Packets a slow connection's full queue lost (logged at exit).
    let mut conn_queue_drops = 0u64;
    let mut accept_backoff = Duration::ZERO;
    let mut accept_resume = tokio::time::Instant::now();
    let mut accept_errors = 0u64;
    loop {
        tokio::select! {
            _ = shutdown.recv() => break,
            a = async {
                tokio::time::sleep_until(accept_resume).await;
                l.accept().await
            } => {
                let (s, addr) = match a {
                    Ok(c) => {
                        accept_backoff = Duration::ZERO;
                        c
                    }
                    Err(e) => {
                        // Out of descriptors or memory: accepting again at
                        // once would spin a core; wait 10 ms, doubling to 1 s.
                        accept_errors += 1;
                        if accept_backoff.is_zero() {
                            tracing::warn!(endpoint = ep, error = %e, "tcpin accept failed; backing off");
                        }
                        accept_backoff = (accept_backoff * 2).clamp(ACCEPT_BACKOFF_MIN, ACCEPT_BACKOFF_MAX);
                        accept_resume = tokio::time::Instant::now() + accept_backoff;
                        continue;
                    }
                };
                let _ = s.set_nodelay(true);
                let (rd, wr) = s.into_split();
                let (tx, rx) = mpsc::channel(CONN_QUEUE);
                conns.insert(addr, tx);
                let _ = to_hub.send(Inbound::Up { ep, peer: Some(addr) }).await;
                let hub = to_hub.clone();
                let gone = gone_tx.clone();
                let sg = signing.clone();
                tokio::spawn(async move {
                    let w = tokio::spawn(tcp_writer(wr, rx));
                    tcp_reader(ep, Some(addr), rd, sg, hub.clone()).await;
                    w.abort();
                    let _ = hub.send(Inbound::Down { ep, peer: Some(addr) }).await;
                    let _ = gone.send(addr).await;
                });
            }
            Some(addr) = gone_rx.recv() => { conns.remove(&addr); }
            m = from_hub.recv() => {
                let Some(mut m) = m else { break };
                // Signed once: every connection of the endpoint is the
                // same signing link.
                sign_all(&signing, &mut m);
                let targets: Vec<&mpsc::Sender<Arc<[u8]>>> = match m.peer {
                    Some(p) => conns.get(&p).into_iter().collect(),
                    None => conns.values().collect(),
                };
                for c in targets {
                    let lost = m.frames.iter().filter(|b| c.try_send((*b).clone()).is_err());
                    conn_queue_drops += lost.count() as u64;
                }
            }
        }
    }
    tracing::info!(
        endpoint = ep,
        conn_queue_drops,
        accept_errors,
        connections = conns.len(),
        "endpoint closed"
    );
}

async fn tcpout_loop(
    ep: EpId,
    url: EndpointUrl,
    signing: SharedSigning,
    to_hub: mpsc::Sender<Inbound>,
    from_hub: &mut mpsc::Receiver<Outbound>,
    shutdown: &mut broadcast::Receiver<()>,
) {
    let mut backoff = Duration::from_millis(250);
    // Packets lost to a full connection queue or while disconnected.
    let mut conn_queue_drops = 0u64;
    let mut while_down = 0u64;
    let closed = |q: u64, d: u64| {
        tracing::info!(endpoint = %url, conn_queue_drops = q, dropped_while_disconnected = d, "endpoint closed");
    };
    loop {
        let conn = tokio::select! {
            _ = shutdown.recv() => return closed(conn_queue_drops, while_down),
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
                        _ = shutdown.recv() => return closed(conn_queue_drops, while_down),
                        _ = &mut sleep => break,
                        m = from_hub.recv() => match m {
                            None => return closed(conn_queue_drops, while_down),
                            Some(m) => while_down += m.frames.len() as u64,
                        },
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
        let mut reader = tokio::spawn(tcp_reader(ep, None, rd, signing.clone(), to_hub.clone()));
        let writer = tokio::spawn(tcp_writer(wr, rx));
        loop {
            tokio::select! {
                _ = shutdown.recv() => { reader.abort(); writer.abort(); return closed(conn_queue_drops, while_down); }
                _ = &mut reader => break,
                m = from_hub.recv() => {
                    let Some(mut m) = m else { reader.abort(); writer.abort(); return closed(conn_queue_drops, while_down) };
                    sign_all(&signing, &mut m);
                    for b in m.frames {
                        if tx.try_send(b).is_err() {
                            conn_queue_drops += 1;
                        }
                    }
                }
            }
        }
        writer.abort();
        tracing::warn!(endpoint = %url, "connection lost; reconnecting");
        let _ = to_hub.send(Inbound::Down { ep, peer: None }).await;
    }
}
