//! A ground station over UDP with the GCS side of the microservices'
//! retries, shared by the lossy-link test (tests/it/lossy.rs), the
//! lossy-link benchmark (benches/lossy.rs) and the soak (benches/soak.rs),
//! which include this file by path. It counts every frame it receives and
//! sends, and can keep a 1 Hz heartbeat going while it waits.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use tokio::net::UdpSocket;
use tokio::time::Instant;

pub struct Gcs {
    pub sock: UdpSocket,
    /// Where to send; None until someone sends to us (a udpout vehicle
    /// endpoint speaks first, as towards QGroundControl).
    pub server: Option<SocketAddr>,
    pub sysid: u8,
    seq: u8,
    buf: Vec<u8>,
    /// Send a GCS HEARTBEAT at 1 Hz while receiving.
    pub heartbeat: bool,
    next_hb: Instant,
    pub frames_rx: u64,
    pub frames_tx: u64,
    pub bytes_rx: u64,
    /// Bytes the parser dropped (CRC errors, junk, truncated frames).
    pub bad_rx: u64,
}

impl Gcs {
    pub fn new(sock: UdpSocket, server: Option<SocketAddr>, sysid: u8) -> Gcs {
        Gcs {
            sock,
            server,
            sysid,
            seq: 0,
            buf: vec![0; 65_536],
            heartbeat: false,
            next_hb: Instant::now(),
            frames_rx: 0,
            frames_tx: 0,
            bytes_rx: 0,
            bad_rx: 0,
        }
    }

    pub async fn send(&mut self, m: MavMessage) {
        let Some(to) = self.server else { return };
        let h = MavHeader {
            system_id: self.sysid as u32,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        if self.sock.send_to(&codec::encode(h, &m), to).await.is_ok() {
            self.frames_tx += 1;
        }
    }

    async fn heartbeat_if_due(&mut self) {
        if self.heartbeat && Instant::now() >= self.next_hb {
            self.next_hb += Duration::from_secs(1);
            self.send(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_GCS,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                ..Default::default()
            }))
            .await;
        }
    }

    /// The next message from `sysid` that `f` accepts, within `t`; every
    /// frame received meanwhile is counted.
    pub async fn recv<T>(
        &mut self,
        sysid: u8,
        t: Duration,
        f: impl Fn(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        let end = Instant::now() + t;
        loop {
            self.heartbeat_if_due().await;
            // Wake at least every 100 ms for the heartbeat.
            let slice = (Instant::now() + Duration::from_millis(100)).min(end);
            let n = match tokio::time::timeout_at(slice, self.sock.recv_from(&mut self.buf)).await {
                Ok(Ok((n, from))) => {
                    self.server.get_or_insert(from);
                    n
                }
                _ if Instant::now() >= end => return None,
                _ => continue,
            };
            self.bytes_rx += n as u64;
            let mut st = ParseStats::default();
            let frames = parse_datagram(&self.buf[..n], &mut st);
            self.bad_rx += st.dropped();
            self.frames_rx += frames.len() as u64;
            let mut hit = None;
            for fr in frames {
                if hit.is_none() && fr.sysid == sysid {
                    if let Ok(m) = fr.decode() {
                        hit = f(&m);
                    }
                }
            }
            if hit.is_some() {
                return hit;
            }
        }
    }

    /// Receives and counts for `t` (the soak's pause between operations).
    #[allow(dead_code)]
    pub async fn idle(&mut self, t: Duration) {
        let _ = self.recv(0, t, |_| None::<()>).await;
    }

    /// Upload with the GCS side of the protocol's retries: MISSION_COUNT
    /// again when no request comes, each requested item (re)sent. None if
    /// the vehicle never ended the transfer.
    pub async fn upload(
        &mut self,
        sysid: u8,
        items: &[MISSION_ITEM_INT_DATA],
    ) -> Option<MavMissionResult> {
        let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: sysid,
            target_component: 1,
            ..Default::default()
        });
        self.send(count.clone()).await;
        let mut last: Option<MavMessage> = None;
        for _ in 0..200 {
            let got = self
                .recv(sysid, Duration::from_millis(1500), |m| match m {
                    MavMessage::MISSION_REQUEST_INT(r) => Some(Ok(r.seq)),
                    MavMessage::MISSION_ACK(a) => Some(Err(a.mavtype)),
                    _ => None,
                })
                .await;
            match got {
                Some(Ok(seq)) => {
                    let mut it = items.get(seq as usize)?.clone();
                    it.target_system = sysid;
                    let m = MavMessage::MISSION_ITEM_INT(it);
                    self.send(m.clone()).await;
                    last = Some(m);
                }
                Some(Err(r)) => return Some(r),
                // Nothing heard: the count was lost, or the last item or
                // the vehicle's ACK: send it again.
                None => {
                    let m = last.clone().unwrap_or_else(|| count.clone());
                    self.send(m).await;
                }
            }
        }
        None
    }

    /// Download with retries; None if it never completed.
    pub async fn download(&mut self, sysid: u8) -> Option<Vec<MISSION_ITEM_INT_DATA>> {
        let mut n = None;
        for _ in 0..100 {
            self.send(MavMessage::MISSION_REQUEST_LIST(
                MISSION_REQUEST_LIST_DATA {
                    target_system: sysid,
                    target_component: 1,
                    ..Default::default()
                },
            ))
            .await;
            n = self
                .recv(sysid, Duration::from_millis(500), |m| match m {
                    MavMessage::MISSION_COUNT(c) => Some(c.count),
                    _ => None,
                })
                .await;
            if n.is_some() {
                break;
            }
        }
        let n = n? as usize;
        let mut items = vec![];
        for _ in 0..100 * n.max(1) {
            if items.len() == n {
                break;
            }
            let seq = items.len() as u16;
            self.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: sysid,
                target_component: 1,
                ..Default::default()
            }))
            .await;
            if let Some(it) = self
                .recv(sysid, Duration::from_millis(500), |m| match m {
                    MavMessage::MISSION_ITEM_INT(it) if it.seq == seq => Some(it.clone()),
                    _ => None,
                })
                .await
            {
                items.push(it);
            }
        }
        self.send(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: sysid,
            target_component: 1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            ..Default::default()
        }))
        .await;
        (items.len() == n).then_some(items)
    }

    /// PARAM_SET until the vehicle echoes the parameter; the value it
    /// reports.
    pub async fn set_param(&mut self, sysid: u8, name: &str, v: f32) -> Option<f32> {
        for _ in 0..50 {
            self.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: v,
                target_system: sysid,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }))
            .await;
            let got = self
                .recv(sysid, Duration::from_millis(500), |m| match m {
                    MavMessage::PARAM_VALUE(p) if p.param_id.to_str().ok() == Some(name) => {
                        Some(p.param_value)
                    }
                    _ => None,
                })
                .await;
            if got.is_some() {
                return got;
            }
        }
        None
    }

    /// The whole parameter list, re-asking by index for what got lost.
    pub async fn param_list(&mut self, sysid: u8) -> bool {
        let ask = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: sysid,
            target_component: 1,
        });
        self.send(ask.clone()).await;
        let mut count = 0usize;
        let mut got = std::collections::BTreeSet::new();
        for _ in 0..20 {
            while let Some((c, i)) = self
                .recv(sysid, Duration::from_millis(300), |m| match m {
                    MavMessage::PARAM_VALUE(p) => Some((p.param_count, p.param_index)),
                    _ => None,
                })
                .await
            {
                count = c as usize;
                got.insert(i);
                if got.len() == count {
                    return true;
                }
            }
            if count == 0 {
                self.send(ask.clone()).await;
                continue;
            }
            for i in (0..count as u16).filter(|i| !got.contains(i)) {
                self.send(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: i as i16,
                    target_system: sysid,
                    target_component: 1,
                    param_id: "".into(),
                }))
                .await;
            }
        }
        false
    }

    /// COMMAND_LONG with increasing confirmation until acknowledged.
    pub async fn command(&mut self, sysid: u8, cmd: MavCmd, p: [f32; 7]) -> Option<MavResult> {
        for confirmation in 0..50u8 {
            self.send(swarmgate::mav::command_long(
                (sysid, 1),
                cmd,
                p,
                confirmation,
            ))
            .await;
            if let Some(r) = self
                .recv(sysid, Duration::from_millis(500), |m| match m {
                    MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
                    _ => None,
                })
                .await
            {
                return Some(r);
            }
        }
        None
    }
}

/// The service in this process with options `o`: the addresses its
/// endpoints bound, its stop signal and its task.
pub async fn spawn_sitl(
    o: swarmgate::service::SitlOptions,
) -> (
    Vec<SocketAddr>,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<swarmgate::service::RunReport>>,
) {
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let h = tokio::spawn(swarmgate::service::run(
        o,
        async {
            let _ = stop_rx.await;
        },
        Some(ready_tx),
    ));
    (ready_rx.await.unwrap(), stop_tx, h)
}

/// A 3-vehicle SITL in this process whose udpin endpoint loses `loss` of
/// the datagrams each way, and a GCS it has heard from.
pub async fn lossy_sitl(
    loss: f64,
    seed: u64,
) -> (
    Gcs,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<swarmgate::service::RunReport>>,
) {
    let mut o = swarmgate::service::SitlOptions::shipped(3).unwrap();
    o.endpoints = vec![format!("udpin:127.0.0.1:0?loss={loss}&seed={seed}")
        .parse()
        .unwrap()];
    let (addrs, stop_tx, h) = spawn_sitl(o).await;
    let server = addrs[0];
    let mut g = Gcs::new(
        UdpSocket::bind("127.0.0.1:0").await.unwrap(),
        Some(server),
        255,
    );
    // udpin serves peers that have spoken: say hello until heard back.
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    loop {
        g.send(hb.clone()).await;
        if g.recv(1, Duration::from_millis(300), |m| {
            matches!(m, MavMessage::HEARTBEAT(_)).then_some(())
        })
        .await
        .is_some()
        {
            break;
        }
    }
    (g, stop_tx, h)
}
