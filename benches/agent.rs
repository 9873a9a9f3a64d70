//! DQN speed, single thread:
//! * `dqn/update_paper_*`: one update as the paper defines it (16 sampled
//!   transitions, 80-row target forward, 16-row forward and backward,
//!   RMSProp step), sampling included;
//! * `dqn/decision_*`: one greedy decision over the 5 actions for one state.
//!
//! Run: `cargo bench --bench agent`. Compare with `benches/torch_dqn.py`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::Rng;
use std::hint::black_box;
use swarmgate::core::sim::Action;
use swarmgate::learn::dqn::{Dqn, DqnConfig, QScratch};
use swarmgate::learn::kernels;
use swarmgate::learn::Preset;

fn filled(cfg: DqnConfig, dim: usize) -> Dqn {
    let mut cfg = cfg;
    cfg.replay_capacity = 100_000;
    cfg.learn_start = 20_000;
    let mut d = Dqn::new(cfg, dim, 1);
    let mut r = swarmgate::core::rng::stream(0, "bench", 0);
    let mut s = vec![0f32; dim];
    let mut s2 = vec![0f32; dim];
    for _ in 0..20_000 {
        s.iter_mut().for_each(|x| *x = r.random_range(-1.0..1.0));
        s2.iter_mut().for_each(|x| *x = r.random_range(-1.0..1.0));
        d.replay.push(
            &s,
            r.random_range(0..5),
            r.random_range(-1.0..1.0),
            0.95,
            &s2,
        );
    }
    d
}

fn bench(c: &mut Criterion) {
    eprintln!("kernels: {}", kernels::isa());
    let mut g = c.benchmark_group("dqn");
    g.throughput(Throughput::Elements(1));
    for (name, dim) in [("localization", 6), ("landmarks", 10)] {
        let mut d = filled(DqnConfig::paper(), dim);
        g.bench_function(format!("update_paper_{name}"), |b| {
            b.iter(|| black_box(d.update()))
        });
        let state: Vec<f32> = (0..dim).map(|i| i as f32 * 0.1).collect();
        let mut sc = QScratch::default();
        g.bench_function(format!("decision_paper_{name}"), |b| {
            b.iter(|| black_box(d.online.greedy(black_box(&state), &mut sc)) as Action)
        });
    }
    let tuned = Preset::tuned();
    let dim = tuned
        .obs_spec(
            swarmgate::core::sensors::SensorKind::Localization,
            &swarmgate::core::sensors::ObsSpec::paper(
                swarmgate::core::sensors::SensorKind::Localization,
            ),
        )
        .dim();
    let mut d = filled(tuned.dqn.clone(), dim);
    g.bench_function("update_tuned_localization", |b| {
        b.iter(|| black_box(d.update()))
    });
    let state: Vec<f32> = (0..dim).map(|i| i as f32 * 0.1).collect();
    let mut sc = QScratch::default();
    g.bench_function("decision_tuned_localization", |b| {
        b.iter(|| black_box(d.online.greedy(black_box(&state), &mut sc)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
