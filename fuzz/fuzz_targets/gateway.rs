//! The gateway agent fed arbitrary frames as if from its vehicle and from
//! ground stations, with timers. Invariant: no panic, setpoints finite.
#![no_main]
use std::sync::{Arc, OnceLock};

use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use swarmgate::learn::model::Model;
use swarmgate::core::formation::{FormationSet, SetName};
use swarmgate::mav::companion::AgentLink;
use swarmgate::mav::codec::{encode_raw, parse_datagram, ParseStats};

fn fixtures() -> &'static (Arc<FormationSet>, Model) {
    static F: OnceLock<(Arc<FormationSet>, Model)> = OnceLock::new();
    F.get_or_init(|| {
        (
            Arc::new(FormationSet::embedded(SetName::Train).expect("library")),
            swarmgate::learn::shipped_model(swarmgate::core::sensors::SensorKind::Localization)
                .expect("model"),
        )
    })
}

const IDS: [u32; 14] = [0, 2, 32, 77, 242, 76, 23, 20, 21, 44, 73, 43, 47, 111];

fuzz_target!(|data: &[u8]| {
    let (lib, model) = fixtures();
    let mut a = AgentLink::new(
        1,
        lib.clone(),
        lib.formations[0].clone(),
        0,
        model,
        data.first().is_some_and(|b| b & 1 == 1),
    );
    let mut now = 0u64;
    let mut rest = data;
    while rest.len() >= 3 {
        let (op, who, len) = (rest[0], rest[1], rest[2] as usize);
        let body = &rest[3..(3 + len).min(rest.len())];
        rest = &rest[(3 + len).min(rest.len())..];
        if op % 5 == 0 {
            now += body.first().copied().unwrap_or(1) as u64 * 10_000;
            a.handle_timeout(now);
        } else {
            let (sys, comp) = if who % 2 == 0 { (1, 1) } else { (255, 190) };
            let id = IDS[op as usize % IDS.len()];
            let h = MavHeader {
                system_id: sys,
                component_id: comp,
                sequence: 0,
            };
            let Some(f) = encode_raw(h, id, body) else {
                continue;
            };
            for fr in parse_datagram(&f, &mut ParseStats::default()) {
                if let Ok(m) = fr.decode() {
                    a.handle_message(now, sys as u8, comp, &m);
                }
            }
        }
        while let Some(m) = a.poll_transmit() {
            if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) = m {
                assert!(s.afx.is_finite() && s.afy.is_finite());
            }
        }
    }
});
