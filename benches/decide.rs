//! The agents' batched decision, side by side in one run: each shipped
//! network's forward pass as `nn` runs it (hidden layers skip their
//! inputs' zeros, `learn::sparse`) against the dense kernels over every
//! input, on the same states, checked to give the same Q values.
//!
//! The states are the ones the agents see: the shipped localization
//! ensemble flies every F_test formation from several spawns, and each
//! vehicle's canonical state vector at each step is kept. Batches of 1, 5,
//! 250 and 1,000 rows are drawn from them in order.
//!
//! Run: `cargo bench --bench decide`. Prints, per batch size, microseconds
//! per row for one member network (the best of five runs), dense and
//! skipping zeros, and the ratio.

use std::hint::black_box;
use std::time::Instant;
use swarmgate::core::env::SwarmEnv;
use swarmgate::core::formation::{FormationSet, SetName};
use swarmgate::core::sensors::SensorKind;
use swarmgate::core::sim::{Action, SimParams};
use swarmgate::learn::kernels::{self, matmul_from, Start};
use swarmgate::learn::nn::{Mlp, Workspace};
use swarmgate::learn::{shipped_model, AgentBatch};

/// The forward pass over every input of every layer.
fn dense(m: &Mlp, x: &[f32], rows: usize, bufs: &mut [Vec<f32>; 2]) -> Vec<f32> {
    let s = &m.shape;
    let mut cur = x.to_vec();
    for l in 0..s.layers() {
        let (inp, out) = (s.sizes[l], s.sizes[l + 1]);
        let (wo, bo) = s.offsets(l);
        let y = &mut bufs[l % 2];
        y.resize(rows * out, 0.0);
        let (w, b) = (&m.params[wo..bo], &m.params[bo..bo + out]);
        matmul_from(&cur, inp as isize, 1, rows, inp, w, out, y, Start::Row(b));
        if l + 1 < s.layers() {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        cur.clear();
        cur.extend_from_slice(y);
    }
    cur
}

fn states(rows: usize) -> Vec<f32> {
    let model = shipped_model(SensorKind::Localization).expect("shipped model");
    let spec = model.info.obs.clone();
    let set = FormationSet::embedded(SetName::Test).expect("F_test");
    let params = SimParams {
        dt: model.info.dt,
        a_max: model.info.a_max,
        ..SimParams::default()
    };
    let mut env = SwarmEnv::new(&set, params, spec.clone());
    let mut agents = AgentBatch::of_model(&model);
    let d = spec.dim();
    let mut out = Vec::with_capacity(rows * d);
    let mut seed = 1;
    while out.len() < rows * d {
        env.reset(seed);
        seed += 1;
        while !env.done() && out.len() < rows * d {
            agents.clear();
            for i in 0..env.vehicles() {
                agents.next_row().copy_from_slice(env.observation(i));
            }
            agents.decide();
            let acts: Vec<Action> = (0..env.vehicles()).map(|i| agents.action(i)).collect();
            for i in 0..env.vehicles() {
                let mut s = env.observation(i).to_vec();
                spec.canonicalise(&mut s);
                out.extend_from_slice(&s);
            }
            env.step(&acts);
        }
    }
    out.truncate(rows * d);
    out
}

fn main() {
    let pool_rows = 20_000;
    let pool = states(pool_rows);
    let model = shipped_model(SensorKind::Localization).expect("shipped model");
    let net = &model.net.mlp;
    let d = net.shape.input();
    println!(
        "kernels: {}; {} states from F_test flights",
        kernels::isa(),
        pool_rows
    );
    let mut ws = Workspace::default();
    let mut bufs = [Vec::new(), Vec::new()];
    // What there is to skip: the share of exact zeros in each layer's input.
    let mut zeros = vec![(0usize, 0usize); net.shape.layers()];
    let mut x = pool.clone();
    for (l, z) in zeros.iter_mut().enumerate() {
        z.0 += x.iter().filter(|v| **v == 0.0).count();
        z.1 += x.len();
        let one = Mlp {
            shape: swarmgate::learn::nn::Shape {
                sizes: vec![net.shape.sizes[l], net.shape.sizes[l + 1]],
            },
            params: {
                let (wo, bo) = net.shape.offsets(l);
                net.params[wo..bo + net.shape.sizes[l + 1]].to_vec()
            },
        };
        x = dense(&one, &x, pool_rows, &mut bufs);
        x.iter_mut().for_each(|v| *v = v.max(0.0));
    }
    let shares: Vec<String> = (zeros.iter().enumerate())
        .map(|(l, (z, t))| format!("layer {l} {:.0}%", 100.0 * *z as f64 / *t as f64))
        .collect();
    println!(
        "exact zeros among each layer's inputs: {}",
        shares.join(", ")
    );
    for batch in [1usize, 5, 250, 1000] {
        // Same results first, over the whole pool.
        for chunk in pool.chunks_exact(batch * d) {
            let a = net.forward(chunk, batch, &mut ws).to_vec();
            let b = dense(net, chunk, batch, &mut bufs);
            assert!(
                a.iter()
                    .zip(&b)
                    .all(|(x, y)| x.to_bits() == y.to_bits() || (*x == 0.0 && *y == 0.0)),
                "the two forward passes disagree at batch {batch}"
            );
        }
        let reps = (200_000 / batch).max(1);
        // The best of five runs: this machine's neighbours come and go.
        let time = |f: &mut dyn FnMut(&[f32])| {
            let chunks: Vec<&[f32]> = pool.chunks_exact(batch * d).collect();
            (0..5)
                .map(|_| {
                    let t0 = Instant::now();
                    for r in 0..reps {
                        f(black_box(chunks[r % chunks.len()]));
                    }
                    t0.elapsed().as_secs_f64() * 1e6 / (reps * batch) as f64
                })
                .fold(f64::INFINITY, f64::min)
        };
        let t_dense = time(&mut |x| {
            black_box(dense(net, x, batch, &mut bufs));
        });
        let t_skip = time(&mut |x| {
            black_box(net.forward(x, batch, &mut ws));
        });
        println!(
            "batch {batch:>4}: dense {t_dense:.3} us/row, skipping zeros {t_skip:.3} us/row, {:.2}x",
            t_dense / t_skip
        );
    }
}
