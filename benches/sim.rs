//! Simulator and baseline speed: vehicle-steps per second
//! on one core for the paper's setup, and the cost of one baseline decision.
//! Run: `cargo bench --bench sim`. Criterion prints "thrpt" in elements/s,
//! where one element is one vehicle-step (one slot position in the
//! `formation` group).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use std::hint::black_box;
use swarmgate::core::env::SwarmEnv;
use swarmgate::core::formation::{FormationSet, SetName};
use swarmgate::core::policy::{
    beam::{plan_episode, BeamSearch},
    Classical, ClassicalGains, Oracle, OracleSetting, Policy, VehicleView,
};
use swarmgate::core::sensors::{ObsSpec, SensorKind};
use swarmgate::core::sim::{self, Action, SimParams, Vec2, VehicleState};

fn env_for(sensor: SensorKind) -> SwarmEnv {
    let set = FormationSet::embedded(SetName::Test)
        .unwrap()
        .select("figure-eight-5")
        .unwrap();
    SwarmEnv::new(&set, SimParams::default(), ObsSpec::paper(sensor))
}

fn bench_env(c: &mut Criterion) {
    let mut g = c.benchmark_group("env");
    for sensor in [SensorKind::Localization, SensorKind::Landmarks] {
        let mut env = env_for(sensor);
        env.reset(1);
        let n = env.vehicles();
        let acts: Vec<Action> = (0..n).map(|i| Action::from_index(i % 5)).collect();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("step_5_vehicles_{sensor}"), |b| {
            b.iter(|| {
                if env.done() {
                    env.reset(1);
                }
                black_box(env.step(black_box(&acts)).0[0])
            })
        });
    }
    let mut env = env_for(SensorKind::Localization);
    g.throughput(Throughput::Elements(1));
    g.bench_function("reset", |b| {
        b.iter(|| black_box(env.reset(black_box(3))[0]))
    });
    g.finish();

    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements(1));
    let p = SimParams::default();
    g.bench_function("integrate_one_vehicle_step", |b| {
        let mut s = VehicleState::at_rest(Vec2::zeros());
        b.iter(|| {
            sim::step(&mut s, black_box(Action::PosX), &p);
            black_box(sim::reward(s.pos, Vec2::zeros()))
        })
    });
    g.finish();

    // Slot positions: one formation expression pair per slot and sample,
    // the evaluator's cost apart from the controller's.
    let mut g = c.benchmark_group("formation");
    let swarm = FormationSet::embedded(SetName::Swarm).unwrap();
    for (name, n) in [("figure-eight", 250), ("disc", 250), ("ring", 5)] {
        let f = swarm.get(name).unwrap().with_vehicles(n).unwrap();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("positions_{name}_{n}"), |b| {
            let mut t = 0.0;
            b.iter(|| {
                t += 0.1;
                let mut s = Vec2::zeros();
                for i in 0..n {
                    s += f.position(i, black_box(t));
                }
                black_box(s)
            })
        });
    }
    g.finish();
}

fn bench_baselines(c: &mut Criterion) {
    let mut env = env_for(SensorKind::Localization);
    env.reset(5);
    for _ in 0..100 {
        env.step(&[Action::Idle; 5]);
    }
    let track = env.current().track.clone();
    let p = env.params.clone();
    let state = env.states()[0];
    let mut g = c.benchmark_group("decision");
    g.bench_function("classical", |b| {
        let mut pol = Classical::new(ClassicalGains::default());
        b.iter(|| {
            let v = VehicleView {
                state: &state,
                slot: 0,
                k: 100,
                track: &track,
                obs: &[],
                params: &p,
            };
            black_box(pol.act(&v))
        })
    });
    for holds in [&[1, 1, 2, 4, 8, 8][..], &[1, 1, 2, 4, 6, 8, 10, 14]] {
        let setting = OracleSetting::new(holds);
        g.bench_function(format!("oracle_{}", setting.name), |b| {
            b.iter_batched(
                || Oracle::new(setting.clone()),
                |mut o| {
                    let v = VehicleView {
                        state: &state,
                        slot: 0,
                        k: 100,
                        track: &track,
                        obs: &[],
                        params: &p,
                    };
                    black_box(o.act(&v))
                },
                BatchSize::SmallInput,
            )
        });
    }
    // The whole-episode beam plans 300 steps from step 100 in one call; it
    // is paid once per vehicle and episode, not per step.
    g.sample_size(10);
    // Polished by the local search at config/ceiling.toml's reach, it
    // shows what `[oracle] polish` adds per vehicle and episode.
    for (name, polish) in [
        ("beam2048_plan_300_steps", 0),
        ("beam2048_polish40_plan_300_steps", 40),
    ] {
        let search = BeamSearch {
            width: 2048,
            gains: ClassicalGains::default(),
            receding: None,
            polish,
        };
        g.bench_function(name, |b| {
            b.iter(|| black_box(plan_episode(&search, &state, &track, 0, 100, &p).1))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_env, bench_baselines);
criterion_main!(benches);
