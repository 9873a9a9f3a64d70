//! A ground station with the GCS side of the microservices' retries, over
//! UDP, shared by the lossy-link test (tests/it/lossy.rs) and the lossy-link
//! benchmark (benches/lossy.rs, which includes this file by path).

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use tokio::net::UdpSocket;

pub struct Gcs {
    sock: UdpSocket,
    server: SocketAddr,
    seq: u8,
    buf: Vec<u8>,
}

impl Gcs {
    pub async fn send(&mut self, m: MavMessage) {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        self.sock
            .send_to(&codec::encode(h, &m), self.server)
            .await
            .unwrap();
    }

    /// The next message from `sysid` that `f` accepts, within `t`.
    pub async fn recv<T>(
        &mut self,
        sysid: u8,
        t: Duration,
        f: impl Fn(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        let end = tokio::time::Instant::now() + t;
        loop {
            let r = tokio::time::timeout_at(end, self.sock.recv_from(&mut self.buf)).await;
            let Ok(Ok((n, _))) = r else { return None };
            for fr in parse_datagram(&self.buf[..n], &mut ParseStats::default()) {
                if fr.sysid != sysid {
                    continue;
                }
                if let Ok(m) = fr.decode() {
                    if let Some(v) = f(&m) {
                        return Some(v);
                    }
                }
            }
        }
    }

    /// Upload with the GCS side of the protocol's retries: MISSION_COUNT
    /// again when no request comes, each requested item (re)sent.
    pub async fn upload(&mut self, sysid: u8, items: &[MISSION_ITEM_INT_DATA]) -> MavMissionResult {
        let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: sysid,
            target_component: 1,
            ..Default::default()
        });
        self.send(count.clone()).await;
        let mut started = false;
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
                    started = true;
                    let mut it = items[seq as usize].clone();
                    it.target_system = sysid;
                    let m = MavMessage::MISSION_ITEM_INT(it);
                    self.send(m.clone()).await;
                    last = Some(m);
                }
                Some(Err(r)) => return r,
                // Nothing heard: the count was lost, or the last item or
                // the vehicle's ACK: send it again.
                None if !started => self.send(count.clone()).await,
                None => {
                    if let Some(m) = last.clone() {
                        self.send(m).await;
                    }
                }
            }
        }
        panic!("upload never ended");
    }

    pub async fn download(&mut self, sysid: u8) -> Vec<MISSION_ITEM_INT_DATA> {
        let n = loop {
            self.send(MavMessage::MISSION_REQUEST_LIST(
                MISSION_REQUEST_LIST_DATA {
                    target_system: sysid,
                    target_component: 1,
                    ..Default::default()
                },
            ))
            .await;
            let c = self
                .recv(sysid, Duration::from_millis(500), |m| match m {
                    MavMessage::MISSION_COUNT(c) => Some(c.count),
                    _ => None,
                })
                .await;
            if let Some(c) = c {
                break c;
            }
        };
        let mut items = vec![];
        while items.len() < n as usize {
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
        items
    }

    pub async fn set_param(&mut self, sysid: u8, name: &str, v: f32) -> f32 {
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
            if let Some(x) = got {
                return x;
            }
        }
        panic!("PARAM_SET {name} never answered");
    }

    pub async fn command(&mut self, sysid: u8, cmd: MavCmd, p: [f32; 7]) -> MavResult {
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
                return r;
            }
        }
        panic!("{cmd:?} never acknowledged");
    }
}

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
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let h = tokio::spawn(swarmgate::service::run(
        o,
        async {
            let _ = stop_rx.await;
        },
        Some(ready_tx),
    ));
    let server = ready_rx.await.unwrap()[0];
    let mut g = Gcs {
        sock: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
        server,
        seq: 0,
        buf: vec![0; 65_536],
    };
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
