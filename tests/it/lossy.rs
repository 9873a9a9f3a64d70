//! The protocols' retries over a lossy link: the SITL's udpin endpoint
//! drops 30% of the datagrams in each direction (seeded fault injection,
//! `?loss=0.3&seed=N`), and a GCS that retries as the microservices
//! specify still uploads and downloads a mission, sets parameters and
//! gets its commands acknowledged.

use std::time::Instant;

use mavlink::dialects::common::*;

use crate::gcs_client::lossy_sitl;
use crate::swarm::wp;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missions_parameters_and_commands_get_through_30_percent_loss() {
    let (mut g, stop, h) = lossy_sitl(0.3, 11).await;
    let items: Vec<_> = (0..8).map(|i| wp(i, 5.0 * i as f64, 2.0)).collect();
    let t = Instant::now();
    for s in 1..=3u8 {
        assert_eq!(
            g.upload(s, &items).await,
            Some(MavMissionResult::MAV_MISSION_ACCEPTED),
            "vehicle {s}"
        );
        let back = g.download(s).await.expect("download completes");
        assert_eq!(
            back.iter().map(|i| (i.x, i.y)).collect::<Vec<_>>(),
            items.iter().map(|i| (i.x, i.y)).collect::<Vec<_>>()
        );
        assert_eq!(g.set_param(s, "FORM_ORIG_N", 4.5).await, Some(4.5));
        assert!(g.param_list(s).await, "vehicle {s}: whole parameter list");
        assert_eq!(
            g.command(
                s,
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            )
            .await,
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
    }
    eprintln!("3 vehicles: 8-item upload + download, a parameter, the parameter list and a command each at 30% loss in {:.1} s", t.elapsed().as_secs_f64());
    let _ = stop.send(());
    h.await.unwrap().unwrap();
}
