//! Property tests: user files never panic the loaders.

use proptest::prelude::*;
use swarmgate::config::Config;
use swarmgate::formation::Formation;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn formation_loader_never_panics_on_any_text(text in "\\PC{0,200}") {
        let _ = Formation::from_toml_str("p.toml", "p", &text);
    }

    #[test]
    fn formation_loader_never_panics_on_any_expression(x in "[-+*/^()tinpi0-9., a-z]{0,40}", n in -3i64..300) {
        let text = format!("vehicles = {n}\n[parametric]\nx = {x:?}\ny = \"t\"\n");
        if let Ok(f) = Formation::from_toml_str("p.toml", "p", &text) {
            // Whatever loaded is finite where it was checked.
            for i in 0..f.vehicles {
                let p = f.position(i, 1.0);
                prop_assert!(p.x.is_finite() && p.y.is_finite());
            }
        }
    }

    #[test]
    fn keyframe_loader_never_panics(ts in proptest::collection::vec(-5.0f64..50.0, 0..6), n in 0usize..4) {
        let mut text = String::from("vehicles = 2\n");
        for t in &ts {
            let slots: Vec<String> = (0..n).map(|i| format!("[{i}, 1]")).collect();
            text += &format!("[[keyframe]]\nt = {t}\nslots = [{}]\n", slots.join(", "));
        }
        let r = Formation::from_toml_str("k.toml", "k", &text);
        let sorted = ts.windows(2).all(|w| w[0] < w[1]);
        prop_assert_eq!(r.is_ok(), !ts.is_empty() && sorted && n == 2);
    }

    #[test]
    fn config_loader_never_panics(text in "\\PC{0,200}") {
        let _ = Config::from_toml_str("c.toml", &text);
    }
}

/// Message ids a GCS sends to vehicles: the handlers' inputs.
const GCS_IDS: &[u32] = &[
    0, 11, 20, 21, 23, 37, 38, 39, 40, 41, 43, 44, 45, 47, 51, 73, 75, 76, 84, 110, 111, 2, 4,
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Arbitrary bytes, and well-formed frames with arbitrary payloads for
    /// the messages vehicles handle, never panic the swarm; the parameter
    /// count never changes and a stored mission is only ever replaced by a
    /// complete, valid one.
    #[test]
    fn network_input_never_panics_the_swarm(
        junk in proptest::collection::vec(any::<u8>(), 0..600),
        msgs in proptest::collection::vec((0usize..23, 1u8..4, proptest::collection::vec(any::<u8>(), 0..60)), 0..120),
        steps in 0usize..30,
    ) {
        use mavlink::dialects::common::MavMessage;
        use mavlink::{MavHeader, Message};
        use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
        let mut g = crate::swarm::Gcs::new(3, "ardupilot");
        let nparams = g.swarm.vehicles[0].params.len();
        g.send_raw(&junk);
        for (k, (idx, target, bytes)) in msgs.iter().enumerate() {
            let id = GCS_IDS[*idx];
            let Some(m) = MavMessage::default_message_from_id(id) else { continue };
            // The default payload with random bytes written over it, target set.
            let mut p = vec![0u8; 255];
            let n = m.ser(mavlink::MavlinkVersion::V2, &mut p);
            let len = n.max(bytes.len()).min(255);
            for (i, b) in bytes.iter().enumerate() {
                p[i] = *b;
            }
            let mut f = codec::encode_raw(MavHeader { system_id: 255, component_id: 190, sequence: k as u8 }, id, &p[..len]).unwrap();
            if let Ok(mut dm) = {
                let mut st = ParseStats::default();
                parse_datagram(&f, &mut st).first().map(|r| r.decode()).unwrap_or(Err(mavlink::error::ParserError::UnknownMessage { id }))
            } {
                if let Some(t) = dm.target_system_id_mut() {
                    *t = *target;
                    f = codec::encode(MavHeader { system_id: 255, component_id: 190, sequence: k as u8 }, &dm);
                }
            }
            let before: Vec<usize> = g.swarm.vehicles.iter().map(|v| v.missions.items.len()).collect();
            g.send_raw(&f);
            for (v, b) in g.swarm.vehicles.iter().zip(&before) {
                // Either unchanged, cleared, or a complete stored plan.
                let now = v.missions.items.len();
                prop_assert!(now == *b || now == 0 || v.missions.items.iter().all(|it| swarmgate::vehicle::mission::validate(it).is_ok()));
            }
            if k % 10 == 0 {
                g.wait(200_000);
            }
        }
        g.fly(steps);
        for v in &g.swarm.vehicles {
            prop_assert_eq!(v.params.len(), nparams);
            prop_assert!(v.state.pos.x.is_finite() && v.state.pos.y.is_finite() && v.alt.is_finite());
        }
    }
}
