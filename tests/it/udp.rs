//! End to end over real sockets on 127.0.0.1: the service started in
//! process, a Rust client on UDP and on TCP.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats, StreamParser};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};

use crate::swarm::options;

/// A ground station's frame (system 255, component 190), as the socket tests send it.
pub fn frame(seq: u8, m: &MavMessage) -> Vec<u8> {
    codec::encode(
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        },
        m,
    )
}

async fn start(
    endpoints: &[&str],
) -> (
    Vec<SocketAddr>,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<swarmgate::service::RunReport>>,
) {
    let mut o = options(3, "ardupilot");
    o.endpoints = endpoints.iter().map(|e| e.parse().unwrap()).collect();
    crate::gcs_client::spawn_sitl(o).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_serves_several_peers_and_survives_garbage() {
    let (addrs, stop, h) = start(&["udpin:127.0.0.1:0"]).await;
    let server = addrs[0];
    let a = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    // Garbage first, then a real frame in the same datagram.
    let mut d = vec![0xFD, 200, 0, 0, 1, 2, 3];
    d.extend(frame(0, &hb));
    a.send_to(&d, server).await.unwrap();
    b.send_to(&frame(0, &hb), server).await.unwrap();
    b.send_to(b"\xfe\xfe\xfe not mavlink", server)
        .await
        .unwrap();
    // Peer b asks vehicle 2 for AUTOPILOT_VERSION.
    let req = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 148.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 2,
        target_component: 1,
        ..Default::default()
    });
    b.send_to(&frame(1, &req), server).await.unwrap();
    // Both peers get every vehicle's heartbeat; b gets the ack.
    for (name, sock) in [("a", &a), ("b", &b)] {
        let mut hb_from = std::collections::BTreeSet::new();
        let mut acked = false;
        let mut buf = vec![0u8; 2048];
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        while (hb_from.len() < 3 || (name == "b" && !acked))
            && tokio::time::Instant::now() < deadline
        {
            let Ok(Ok((n, _))) =
                tokio::time::timeout(Duration::from_secs(2), sock.recv_from(&mut buf)).await
            else {
                break;
            };
            let mut st = ParseStats::default();
            for f in parse_datagram(&buf[..n], &mut st) {
                match f.decode() {
                    // (Each peer also gets the other's GCS heartbeat, forwarded.)
                    Ok(MavMessage::HEARTBEAT(_)) if f.sysid <= 3 => {
                        hb_from.insert(f.sysid);
                    }
                    Ok(MavMessage::COMMAND_ACK(k)) if f.sysid == 2 => {
                        assert_eq!(k.result, MavResult::MAV_RESULT_ACCEPTED);
                        acked = true;
                    }
                    _ => {}
                }
            }
        }
        assert_eq!(
            hb_from.into_iter().collect::<Vec<_>>(),
            vec![1, 2, 3],
            "peer {name}"
        );
        if name == "b" {
            assert!(acked, "no COMMAND_ACK on peer b");
        }
    }
    stop.send(()).unwrap();
    let r = h.await.unwrap().unwrap();
    let st = r.endpoints[0].1;
    assert!(st.parse.truncated >= 1 && st.parse.junk_bytes > 0, "{st:?}");
    assert_eq!(st.frames_in, 3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcpin_serves_a_client_byte_by_byte() {
    let (addrs, stop, h) = start(&["tcpin:127.0.0.1:0"]).await;
    let mut s = TcpStream::connect(addrs[0]).await.unwrap();
    let req = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 3,
        target_component: 1,
        param_id: "SYSID_THISMAV".into(),
    });
    // One byte per write: the stream parser must reassemble the frame.
    for b in frame(0, &req) {
        s.write_all(&[b]).await.unwrap();
        s.flush().await.unwrap();
    }
    let mut p = StreamParser::default();
    let mut buf = [0u8; 4096];
    let mut value = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while value.is_none() && tokio::time::Instant::now() < deadline {
        let n = tokio::time::timeout(Duration::from_secs(2), s.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        for f in p.push(&buf[..n]) {
            if let Ok(MavMessage::PARAM_VALUE(v)) = f.decode() {
                value = Some((f.sysid, v.param_value));
            }
        }
    }
    assert_eq!(value, Some((3, 3.0)));
    stop.send(()).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn traffic_between_endpoints_is_forwarded_not_echoed() {
    let (addrs, stop, h) = start(&["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"]).await;
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let other = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = |sys: u32| {
        codec::encode(
            MavHeader {
                system_id: sys,
                component_id: 190,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
    };
    // `other` (system 200) speaks on endpoint 2 first so it is a known peer.
    other.send_to(&hb(200), addrs[1]).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    gcs.send_to(&hb(255), addrs[0]).await.unwrap();
    let mut buf = vec![0u8; 2048];
    let mut got_255_on_other = false;
    let mut echo_on_gcs = false;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
    while tokio::time::Instant::now() < deadline && !got_255_on_other {
        if let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(500), other.recv_from(&mut buf)).await
        {
            let mut st = ParseStats::default();
            got_255_on_other |= parse_datagram(&buf[..n], &mut st)
                .iter()
                .any(|f| f.sysid == 255);
        }
    }
    // Vehicle telemetry keeps coming: read for a bounded time.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(1);
    while tokio::time::Instant::now() < deadline {
        if let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await
        {
            let mut st = ParseStats::default();
            echo_on_gcs |= parse_datagram(&buf[..n], &mut st)
                .iter()
                .any(|f| f.sysid == 255);
        }
    }
    assert!(
        got_255_on_other,
        "GCS heartbeat not forwarded to the other endpoint"
    );
    assert!(!echo_on_gcs, "GCS heartbeat echoed back");
    stop.send(()).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_garbage_flood_does_not_stall_the_telemetry() {
    let (addrs, stop, h) = start(&["udpin:127.0.0.1:0"]).await;
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let flood = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    gcs.send_to(
        &frame(0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
        addrs[0],
    )
    .await
    .unwrap();
    let server = addrs[0];
    // 20,000 bad datagrams (bad CRC, truncated, random) from another peer.
    let f = tokio::spawn(async move {
        let mut good = frame(1, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let n = good.len();
        good[n - 1] ^= 0x55;
        for k in 0..20_000u32 {
            let d: Vec<u8> = match k % 3 {
                0 => good.clone(),
                1 => good[..n / 2].to_vec(),
                _ => k.to_le_bytes().repeat(16),
            };
            let _ = flood.send_to(&d, server).await;
            if k % 500 == 0 {
                tokio::task::yield_now().await;
            }
        }
    });
    let mut seen = std::collections::BTreeMap::<u8, u32>::new();
    let mut buf = vec![0u8; 2048];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(4);
    while tokio::time::Instant::now() < deadline {
        if let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await
        {
            let mut st = ParseStats::default();
            for fr in parse_datagram(&buf[..n], &mut st) {
                if fr.msgid == 0 && fr.sysid <= 3 {
                    *seen.entry(fr.sysid).or_default() += 1;
                }
            }
        }
    }
    f.await.unwrap();
    // 1 Hz heartbeats over 4 s: every vehicle kept sending through the flood.
    for s in 1..=3 {
        assert!(
            seen.get(&s).copied().unwrap_or(0) >= 3,
            "vehicle {s}: {seen:?}"
        );
    }
    stop.send(()).unwrap();
    let r = h.await.unwrap().unwrap();
    let st = r.endpoints[0].1.parse;
    assert!(st.crc_errors > 1000 && st.truncated > 1000, "{st:?}");
}

/// Frames per datagram a udpin peer receives for about a second.
async fn frames_per_datagram(query: &str) -> (u64, u64) {
    let (addrs, stop, h) = start(&[&format!("udpin:127.0.0.1:0{query}")]).await;
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    gcs.send_to(&frame(0, &hb), addrs[0]).await.unwrap();
    let (mut datagrams, mut frames) = (0u64, 0u64);
    let mut buf = vec![0u8; 65_536];
    let deadline = tokio::time::Instant::now() + Duration::from_millis(1500);
    while tokio::time::Instant::now() < deadline {
        if let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(200), gcs.recv_from(&mut buf)).await
        {
            let mut st = ParseStats::default();
            let f = parse_datagram(&buf[..n], &mut st);
            assert_eq!(st.dropped(), 0, "a packed datagram parses cleanly");
            assert!(n <= codec::MAX_PACKED_DATAGRAM || f.len() == 1, "{n} bytes");
            datagrams += 1;
            frames += f.len() as u64;
        }
    }
    stop.send(()).unwrap();
    h.await.unwrap().unwrap();
    (datagrams, frames)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pack_on_packs_a_ticks_frames_and_the_default_sends_one_per_datagram() {
    let (d, f) = frames_per_datagram("").await;
    assert!(d > 20, "telemetry flowed: {d} datagrams");
    assert_eq!(d, f, "one frame per datagram by default");
    let (d, f) = frames_per_datagram("?pack=on").await;
    assert!(f > 20, "telemetry flowed: {f} frames");
    // Three vehicles' telemetry of a tick shares datagrams.
    assert!(f >= 2 * d, "{f} frames in {d} datagrams");
}
