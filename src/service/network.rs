//! One MAVLink network of the service: its swarm (vehicles, router), its
//! endpoints' link table and counters, its tlog, state files and demo
//! pilot. The hub loop owns every network and steps them on one clock;
//! nothing a network receives or sends ever reaches another.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio::sync::mpsc;

use super::endpoint::{EpId, Inbound, Outbound};
use super::{demo, files, tlog, EndpointStats};
use crate::mav::router::LinkId;
use crate::mav::swarm::Swarm;
use crate::mav::url::EndpointUrl;

pub struct Net {
    /// Its index among the process's networks (0-based), as logs name it.
    pub index: usize,
    pub swarm: Swarm,
    pub hub: Hub,
    pub urls: Vec<EndpointUrl>,
    /// Its endpoints' queues, by local endpoint index.
    pub ep_tx: Vec<mpsc::Sender<Outbound>>,
    pub tlog: Option<tlog::Tlog>,
    pub demo: Option<demo::DemoPilot>,
    pub state_dir: Option<PathBuf>,
}

impl Net {
    /// Telemetry, protocol timers and everything queued for the links.
    pub fn pump(&mut self, now: u64, keepalive_us: u64) -> anyhow::Result<()> {
        self.swarm.handle_timeout(now, keepalive_us);
        while let Some(out) = self.swarm.poll_transmit() {
            if let Some(t) = self.tlog.as_mut() {
                t.write(&out.bytes)?;
            }
            self.hub.send(&out.links, &out.bytes);
        }
        self.hub.flush(&self.ep_tx);
        Ok(())
    }

    pub fn inbound(&mut self, m: Inbound, now: u64) -> anyhow::Result<()> {
        self.hub.inbound(
            m,
            &mut self.swarm,
            now,
            &mut self.tlog,
            &self.urls,
            self.index,
        )
    }

    pub fn log_stats(&self) {
        log_stats(self.index, &self.urls, &self.hub.eps, &self.swarm);
    }
}

/// Where network `k` of `count` writes what one network would write at
/// `path`: the path itself for one network, `NAME-netK.EXT` beside it for
/// several.
pub fn per_network_file(path: &Path, k: usize, count: usize) -> PathBuf {
    if count <= 1 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("swarm");
    let name = match path.extension().and_then(|e| e.to_str()) {
        Some(ext) => format!("{stem}-net{k}.{ext}"),
        None => format!("{stem}-net{k}"),
    };
    path.with_file_name(name)
}

/// Network `k`'s state directory: the directory itself for one network,
/// `netK/` in it for several (system ids repeat across networks).
pub fn per_network_dir(dir: &Path, k: usize, count: usize) -> PathBuf {
    if count <= 1 {
        dir.to_path_buf()
    } else {
        dir.join(format!("net{k}"))
    }
}

/// One network's link table: which endpoint peer each router link is.
/// Endpoint ids are the process's; `ep_offset` is this network's first.
pub struct Hub {
    pub eps: Vec<EndpointStats>,
    ep_offset: usize,
    link_of: BTreeMap<(usize, Option<SocketAddr>), LinkId>,
    peer_of: BTreeMap<LinkId, (usize, Option<SocketAddr>)>,
    next_link: LinkId,
    /// What this pass queued, per endpoint, handed over by `flush`.
    pending: Vec<Vec<Outbound>>,
}

impl Hub {
    pub fn new(n: usize, ep_offset: usize) -> Hub {
        Hub {
            eps: vec![EndpointStats::default(); n],
            pending: vec![Vec::new(); n],
            ep_offset,
            link_of: BTreeMap::new(),
            peer_of: BTreeMap::new(),
            next_link: 0,
        }
    }

    fn local(&self, ep: EpId) -> usize {
        ep as usize - self.ep_offset
    }

    fn link(&mut self, ep: usize, peer: Option<SocketAddr>, swarm: &mut Swarm) -> LinkId {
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

    /// Queues a frame for its links; `flush` hands it to the endpoints.
    pub fn send(&mut self, links: &[LinkId], bytes: &Arc<[u8]>) {
        for l in links {
            if let Some(&(ep, peer)) = self.peer_of.get(l) {
                let q = &mut self.pending[ep];
                match q.last_mut() {
                    Some(m) if m.peer == peer => m.frames.push(bytes.clone()),
                    _ => q.push(Outbound {
                        peer,
                        frames: vec![bytes.clone()],
                    }),
                }
            }
        }
    }

    /// Hands every endpoint what was queued for it, one channel message
    /// per run of frames for the same peer. A full queue loses that
    /// message's frames, counted.
    pub fn flush(&mut self, ep_tx: &[mpsc::Sender<Outbound>]) {
        for (ep, q) in self.pending.iter_mut().enumerate() {
            let tx = &ep_tx[ep];
            let e = &mut self.eps[ep];
            for m in q.drain(..) {
                let n = m.frames.len() as u64;
                match tx.try_send(m) {
                    Ok(()) => e.frames_out += n,
                    Err(_) => e.queue_drops += n,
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
        network: usize,
    ) -> anyhow::Result<()> {
        let ep = self.local(m.ep());
        match m {
            Inbound::Frames {
                peer,
                frames,
                bytes,
                stats,
                ..
            } => {
                let e = &mut self.eps[ep];
                e.bytes_in += bytes as u64;
                e.frames_in += frames.len() as u64;
                e.parse.add(&stats);
                if stats.dropped() > 0 {
                    tracing::debug!(network, endpoint = %urls[ep], ?stats, "dropped bad bytes");
                }
                let link = self.link(ep, peer, swarm);
                for f in frames {
                    if let Some(t) = tlog.as_mut() {
                        t.write(&f.bytes)?;
                    }
                    swarm.handle_frame(now, link, &f);
                }
            }
            Inbound::Up { peer, .. } => {
                self.link(ep, peer, swarm);
                tracing::info!(network, endpoint = %urls[ep], peer = ?peer, "link up");
            }
            Inbound::Down { peer, .. } => {
                if let Some(l) = self.link_of.remove(&(ep, peer)) {
                    self.peer_of.remove(&l);
                    swarm.router.remove_link(l);
                }
                tracing::info!(network, endpoint = %urls[ep], peer = ?peer, "link down");
            }
            Inbound::Failed { error, .. } => {
                tracing::error!(network, endpoint = %urls[ep], %error, "endpoint failed");
            }
        }
        Ok(())
    }
}

/// Queues the state of every vehicle that changed since the last call
/// (`take_saved` is `None` otherwise), so nothing is written on a quiet pass.
pub fn save_vehicles(dir: &Path, swarm: &mut Swarm, writer: &files::BackgroundWriter) {
    for v in swarm.vehicles.iter_mut() {
        if let Some(s) = v.take_saved() {
            let path = super::vehicle_state_file(dir, s.sysid);
            let json = serde_json::to_string_pretty(&s).unwrap_or_default();
            writer.write(path, json.into_bytes());
        }
    }
}

fn log_stats(network: usize, urls: &[EndpointUrl], eps: &[EndpointStats], swarm: &Swarm) {
    for (u, e) in urls.iter().zip(eps) {
        tracing::info!(
            network,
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
        network,
        vehicles = swarm.vehicles.len(),
        sim_time = format!("{:.1}", swarm.sim_us as f64 * 1e-6),
        forwarded = r.forwarded,
        unknown_target = r.unknown_target,
        sysid_conflicts = r.sysid_conflicts,
        undecodable = swarm.stats.undecodable,
        rollout_decisions = swarm.rollout_counts().0,
        rollout_flights = swarm.rollout_counts().1,
        "swarm counters"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_per_network() {
        let p = Path::new("/x/swarm.tlog");
        assert_eq!(per_network_file(p, 0, 1), p);
        assert_eq!(per_network_file(p, 2, 4), Path::new("/x/swarm-net2.tlog"));
        assert_eq!(per_network_dir(Path::new("/s"), 1, 2), Path::new("/s/net1"));
        assert_eq!(per_network_dir(Path::new("/s"), 0, 1), Path::new("/s"));
    }
}
