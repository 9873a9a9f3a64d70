//! The frame parser: any datagram, and any byte stream cut anywhere.
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmgate::mav::codec::{parse_datagram, ParseStats, StreamParser};

fuzz_target!(|data: &[u8]| {
    let mut st = ParseStats::default();
    for f in parse_datagram(data, &mut st) {
        let _ = f.decode();
        let _ = f.target();
        assert_eq!(f.bytes.len() >= 8, true);
    }
    // The same bytes as a TCP stream, cut where the first byte says.
    let cut = data.first().map(|&b| b as usize % 17 + 1).unwrap_or(1);
    let mut p = StreamParser::default();
    let mut n = 0;
    for chunk in data.chunks(cut) {
        n += p.push(chunk).len();
    }
    let _ = n;
});
