//! Mission upload over a lossy link: success and time of an 8-item upload
//! (and its download) at 0, 10 and 30% datagram loss in each direction,
//! by the protocol's retries (seeded fault injection on the SITL's udpin
//! endpoint; the GCS retries as the mission microservice specifies).
//! Prints its figures: `cargo bench --bench lossy`.

use std::time::{Duration, Instant};

use mavlink::dialects::common::*;

// The bench uploads and downloads only; the test and the soak also set
// parameters and send commands with the same client.
#[allow(dead_code)]
#[path = "../tests/it/gcs_client.rs"]
mod gcs_client;

fn item(seq: u16) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        x: 473_977_420 + 500 * seq as i32,
        y: 85_455_940,
        z: 10.0,
        target_component: 1,
        autocontinue: 1,
        ..Default::default()
    }
}

fn main() {
    let runs: usize = std::env::var("LOSSY_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let items: Vec<_> = (0..8).map(item).collect();
    println!(
        "8-item mission to one vehicle, {runs} uploads per loss level, each followed by a download"
    );
    println!("| loss each way | uploads accepted | upload time p50 / max, s | download time p50 / max, s |");
    println!("|---|---|---|---|");
    for loss in [0.0, 0.1, 0.3] {
        rt.block_on(async {
            let (mut g, stop, h) = gcs_client::lossy_sitl(loss, 42).await;
            let (mut up, mut down, mut ok) = (vec![], vec![], 0);
            for _ in 0..runs {
                let t = Instant::now();
                let r = g.upload(1, &items).await;
                up.push(t.elapsed());
                if r == Some(MavMissionResult::MAV_MISSION_ACCEPTED) {
                    ok += 1;
                }
                let t = Instant::now();
                let back = g.download(1).await;
                down.push(t.elapsed());
                assert_eq!(back.map(|b| b.len()), Some(items.len()));
            }
            let _ = stop.send(());
            let _ = h.await;
            let s = |v: &mut Vec<Duration>| {
                v.sort();
                format!(
                    "{:.2} / {:.2}",
                    v[v.len() / 2].as_secs_f64(),
                    v[v.len() - 1].as_secs_f64()
                )
            };
            println!(
                "| {:.0}% | {ok}/{runs} | {} | {} |",
                loss * 100.0,
                s(&mut up),
                s(&mut down)
            );
        });
    }
}
