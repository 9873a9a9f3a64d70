//! Several MAVLink networks in one process, over real sockets on
//! 127.0.0.1: a swarm of more than 250 is split into networks, each with
//! its own endpoints and system ids, and nothing crosses between them.

use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::*;
use swarmgate::mav::codec::{parse_datagram, ParseStats};
use tokio::net::UdpSocket;

use crate::swarm::options;
use crate::udp::frame;
use crate::{run, write};

/// Every (sender, message) a socket receives for `secs` seconds.
async fn listen(sock: &UdpSocket, secs: f64) -> Vec<(u8, MavMessage)> {
    let mut out = vec![];
    let mut buf = vec![0u8; 65536];
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    while let Ok(Ok((n, _))) = tokio::time::timeout_at(end, sock.recv_from(&mut buf)).await {
        let mut st = ParseStats::default();
        for f in parse_datagram(&buf[..n], &mut st) {
            if let Ok(m) = f.decode() {
                out.push((f.sysid, m));
            }
        }
    }
    out
}

async fn gcs(server: SocketAddr) -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    s.send_to(&frame(0, &hb), server).await.unwrap();
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_swarm_of_260_is_two_networks_that_never_cross() {
    let mut o = options(260, "ardupilot");
    o.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    let nets = o.network_options();
    assert_eq!(
        nets.iter()
            .map(|n| (n.first, n.vehicles, n.sysid_base))
            .collect::<Vec<_>>(),
        [(0, 250, 1), (250, 10, 1)]
    );
    let (addrs, stop, h) = crate::gcs_client::spawn_sitl(o).await;
    assert_eq!(addrs.len(), 2, "one endpoint per network");
    let (a, b) = (gcs(addrs[0]).await, gcs(addrs[1]).await);
    let (ra, rb) = tokio::join!(listen(&a, 2.5), listen(&b, 2.5));
    let heard = |r: &[(u8, MavMessage)]| -> BTreeSet<u8> {
        r.iter()
            .filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
            .map(|(s, _)| *s)
            .collect()
    };
    assert_eq!(heard(&ra), (1..=250).collect::<BTreeSet<u8>>());
    assert_eq!(heard(&rb), (1..=10).collect::<BTreeSet<u8>>());

    // Vehicle 3 of network 1 takes a parameter; vehicle 3 of network 0
    // keeps its own, and network 0's ground station hears nothing of it.
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 42.0,
        target_system: 3,
        target_component: 1,
        param_id: "FORM_ORIG_N".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    b.send_to(&frame(1, &set), addrs[1]).await.unwrap();
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 3,
        target_component: 1,
        param_id: "FORM_ORIG_N".into(),
    });
    a.send_to(&frame(1, &read), addrs[0]).await.unwrap();
    let (ra, rb) = tokio::join!(listen(&a, 1.5), listen(&b, 1.5));
    let values = |r: &[(u8, MavMessage)]| -> Vec<(u8, f32)> {
        r.iter()
            .filter_map(|(s, m)| match m {
                MavMessage::PARAM_VALUE(p) if p.param_id.to_str().ok() == Some("FORM_ORIG_N") => {
                    Some((*s, p.param_value))
                }
                _ => None,
            })
            .collect()
    };
    assert!(values(&rb).contains(&(3, 42.0)), "{:?}", values(&rb));
    assert_eq!(values(&ra), vec![(3, 0.0)]);

    let _ = stop.send(());
    let report = h.await.unwrap().unwrap();
    assert_eq!((report.vehicles, report.networks), (260, 2));
    assert_eq!(report.endpoints.len(), 2);
    assert!(report.endpoints.iter().all(|(_, e)| e.frames_in >= 2));
}

#[test]
fn sitl_splits_a_large_swarm_and_prints_each_network() {
    let ports: Vec<u16> = (0..2)
        .map(|_| {
            std::net::UdpSocket::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        })
        .collect();
    // Two configured endpoints: network k is on each with its port plus k.
    let base = 40_000 + (std::process::id() % 10_000) as u16 * 2;
    let eps = [
        format!("udpout:127.0.0.1:{}", ports[0]),
        format!("udpin:127.0.0.1:{base}"),
    ];
    run(&[
        "sitl",
        "--vehicles",
        "520",
        "--lockstep",
        "--duration",
        "2",
        "--endpoint",
        &eps[0],
        "--endpoint",
        &eps[1],
    ])
    .ok()
    .stderr_has("520 vehicles on 3 MAVLink networks")
    .stderr_has("network 1: vehicles 251..=500 of the swarm, system ids 1..=250")
    .stderr_has("network 2: vehicles 501..=520 of the swarm, system ids 1..=20")
    .stderr_has(&format!("endpoint udpout:127.0.0.1:{}", ports[0] + 2))
    .stderr_has(&format!("endpoint udpin:127.0.0.1:{}", base + 1))
    .stderr_has("stopped after 2.0 s of simulation");
}

#[test]
fn network_tables_are_checked_at_file_line_and_key() {
    let d = tempfile::tempdir().unwrap();
    let f = write(
        d.path(),
        "nets.toml",
        "[swarm]\nvehicles = 20\n\n[[network]]\nvehicles = 10\nendpoints = [\"udpin:0.0.0.0:14550\"]\n\n[[network]]\nvehicles = 10\nendpoints = [\"udpin:127.0.0.1:14550\"]\n",
    );
    run(&["sitl", "--config", f.to_str().unwrap()])
        .fails_with(2)
        .stderr_has("nets.toml:10")
        .stderr_has("network[1].endpoints")
        .stderr_has("networks 0 and 1 both use UDP port 14550, and their system ids 1..=10 and 1..=10 overlap");
    let f = write(
        d.path(),
        "big.toml",
        "[swarm]\nvehicles = 300\n\n[[network]]\nvehicles = 255\n\n[[network]]\nvehicles = 0\n",
    );
    run(&["sitl", "--config", f.to_str().unwrap()])
        .fails_with(2)
        .stderr_has("big.toml:5")
        .stderr_has("a network holds at most 254")
        .stderr_has("big.toml:8")
        .stderr_has("a network needs at least one vehicle")
        .stderr_has("the networks hold 255 vehicles but the swarm has 300");
}
