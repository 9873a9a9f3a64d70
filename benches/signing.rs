//! MAVLink 2 signing cost per frame: signing one
//! outgoing LOCAL_POSITION_NED frame, and verifying one incoming signed
//! frame (signature and replay check), single thread.
//! Run: `cargo bench --bench signing`.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use std::hint::black_box;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use swarmgate::mav::msg::*;
use swarmgate::mav::signing::{Key, Policy, Signing};

fn frame() -> Vec<u8> {
    codec::encode(
        mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 123_456,
            x: 1.5,
            y: -2.25,
            z: -10.0,
            vx: 0.5,
            vy: 0.25,
            vz: 0.0,
        }),
    )
}

fn bench(c: &mut Criterion) {
    let key = Key::from_passphrase("bench");
    let f = frame();
    let mut g = c.benchmark_group("signing");
    g.throughput(Throughput::Elements(1));
    let mut tx = Signing::new(key, Policy::Require, 0);
    let mut now = 100_000_000_000u64;
    g.bench_function("sign_local_position_ned", |b| {
        b.iter(|| {
            now += 1;
            black_box(tx.sign(black_box(&f), now))
        })
    });
    let mut rx = Signing::new(key, Policy::Require, 1);
    let clock = now;
    g.bench_function("verify_local_position_ned", |b| {
        b.iter_batched(
            || {
                now += 1;
                parse_datagram(&tx.sign(&f, now), &mut ParseStats::default()).remove(0)
            },
            |fr| black_box(rx.check(&fr, clock)),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
