//! The router and every vehicle machine behind it: arbitrary datagrams on
//! three links, interleaved with timers and simulation steps chosen by the
//! input. Invariants: no panic, parameter count fixed, state finite.
#![no_main]
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use swarmgate::mav::codec::{parse_datagram, ParseStats};
use swarmgate::service::{build_swarm, SitlOptions};

fn options() -> &'static SitlOptions {
    static O: OnceLock<SitlOptions> = OnceLock::new();
    O.get_or_init(|| SitlOptions::shipped(3).expect("shipped defaults"))
}

fuzz_target!(|data: &[u8]| {
    let mut swarm = build_swarm(options());
    for l in 0..3 {
        swarm.router.add_link(l);
    }
    let n = swarm.vehicles[0].params.len();
    let mut now = 0u64;
    // Records: [link/op byte][len byte][len bytes].
    let mut rest = data;
    while rest.len() >= 2 {
        let (op, len) = (rest[0], rest[1] as usize);
        let body = &rest[2..(2 + len).min(rest.len())];
        rest = &rest[(2 + len).min(rest.len())..];
        match op % 5 {
            0..=2 => {
                for f in parse_datagram(body, &mut ParseStats::default()) {
                    swarm.handle_frame(now, (op % 3) as u32, &f);
                }
            }
            3 => {
                now += 1 + body.first().copied().unwrap_or(0) as u64 * 20_000;
                swarm.handle_timeout(now, 1_000_000);
            }
            _ => {
                swarm.step(now);
                now += swarm.step_us;
            }
        }
        while swarm.poll_transmit().is_some() {}
    }
    for v in &swarm.vehicles {
        assert_eq!(v.params.len(), n);
        assert!(v.state.pos.x.is_finite() && v.state.pos.y.is_finite() && v.alt.is_finite());
    }
});
