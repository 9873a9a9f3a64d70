//! The mission microservice fed arbitrary message sequences (well-formed
//! frames with arbitrary payloads of the mission messages) and timeouts.
//! Invariants: the stored mission, fence and rally points are always ones
//! that validated, and an upload always ends within the retry bound once
//! its peer falls silent.
#![no_main]
use libfuzzer_sys::fuzz_target;
use mavlink::MavHeader;
use swarmgate::mav::codec::{encode_raw, parse_datagram, ParseStats};
use swarmgate::mav::fence;
use swarmgate::mav::mission::{self, Missions, Peer, ITEM_TIMEOUT_US, MAX_RETRIES};

const IDS: [u32; 9] = [39, 40, 41, 43, 44, 45, 47, 51, 73];

fuzz_target!(|data: &[u8]| {
    let mut m = Missions::default();
    let mut now = 0u64;
    let mut rest = data;
    while rest.len() >= 3 {
        let (op, peer, len) = (rest[0], rest[1], rest[2] as usize);
        let body = &rest[3..(3 + len).min(rest.len())];
        rest = &rest[(3 + len).min(rest.len())..];
        let from = Peer {
            sysid: 250 + peer % 3,
            compid: 190,
        };
        if op % 4 == 0 {
            now += body.first().copied().unwrap_or(1) as u64 * 10_000;
            m.handle_timeout(now);
        } else {
            let id = IDS[op as usize % IDS.len()];
            let h = MavHeader {
                system_id: from.sysid as u32,
                component_id: 190,
                sequence: 0,
            };
            let Some(f) = encode_raw(h, id, body) else {
                continue;
            };
            for fr in parse_datagram(&f, &mut ParseStats::default()) {
                match fr.decode() {
                    Ok(msg) => {
                        m.handle(now, from, &msg);
                    }
                    Err(_) if id == 39 || id == 73 => m.handle_undecodable_item(from, "fuzz"),
                    Err(_) => {}
                }
            }
        }
        while m.poll_transmit().is_some() {}
        while m.poll_event().is_some() {}
        for it in &m.items {
            assert!(
                mission::validate(it).is_ok(),
                "an invalid item was stored: {it:?}"
            );
        }
        for it in &m.fence {
            assert!(fence::validate_fence_item(it).is_ok(), "an invalid fence item: {it:?}");
        }
        assert!(fence::validate_fence_plan(&m.fence).is_ok(), "an invalid fence plan");
        for it in &m.rally {
            assert!(fence::validate_rally_item(it).is_ok(), "an invalid rally point: {it:?}");
        }
    }
    // Silence: any upload ends within the bound.
    now += (MAX_RETRIES as u64 + 2) * ITEM_TIMEOUT_US;
    for _ in 0..=MAX_RETRIES + 2 {
        m.handle_timeout(now);
        now += ITEM_TIMEOUT_US;
    }
    assert!(!m.uploading(), "an upload outlived its retries");
});
