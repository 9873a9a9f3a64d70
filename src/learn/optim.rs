//! Optimisers over a flat parameter vector.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum OptimConfig {
    /// Keras RMSprop: a = rho a + (1 - rho) g^2;  w -= lr g / (sqrt(a) + eps).
    Rmsprop { lr: f32, rho: f32, eps: f32 },
    /// Adam with bias correction; `lr_decay` multiplies lr every update.
    Adam {
        lr: f32,
        beta1: f32,
        beta2: f32,
        eps: f32,
        lr_decay: f32,
        lr_min: f32,
    },
}

#[derive(Debug, Clone)]
pub struct Optimizer {
    pub config: OptimConfig,
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
    lr: f32,
}

impl Optimizer {
    pub fn new(config: OptimConfig, n: usize) -> Optimizer {
        let lr = match config {
            OptimConfig::Rmsprop { lr, .. } | OptimConfig::Adam { lr, .. } => lr,
        };
        Optimizer {
            config,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
            lr,
        }
    }

    pub fn learning_rate(&self) -> f32 {
        self.lr
    }

    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        self.t += 1;
        match self.config {
            OptimConfig::Rmsprop { rho, eps, .. } => {
                rmsprop(params, grad, &mut self.v, self.lr, rho, eps)
            }
            OptimConfig::Adam {
                beta1,
                beta2,
                eps,
                lr_decay,
                lr_min,
                ..
            } => {
                let t = self.t as i32;
                let c1 = 1.0 - beta1.powi(t);
                let c2 = 1.0 - beta2.powi(t);
                let step = self.lr * c2.sqrt() / c1;
                let k = AdamStep {
                    beta1,
                    beta2,
                    eps,
                    step,
                };
                adam(params, grad, &mut self.m, &mut self.v, k);
                self.lr = (self.lr * lr_decay).max(lr_min);
            }
        }
    }
}

/// One Adam update's constants.
#[derive(Clone, Copy)]
struct AdamStep {
    beta1: f32,
    beta2: f32,
    eps: f32,
    step: f32,
}

#[inline(always)]
fn adam_body(params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) {
    for (((p, g), m), v) in params.iter_mut().zip(grad).zip(m).zip(v) {
        *m = k.beta1 * *m + (1.0 - k.beta1) * g;
        *v = k.beta2 * *v + (1.0 - k.beta2) * g * g;
        *p -= k.step * *m / (v.sqrt() + k.eps);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn adam_avx512(params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) {
    adam_body(params, grad, m, v, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn adam_avx2(params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) {
    adam_body(params, grad, m, v, k)
}

/// The element-wise Adam update, compiled for the widest vector unit the
/// CPU has, as [`rmsprop`] is. Rust never fuses a multiply and an add, so
/// every variant computes the same bits.
fn adam(params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: each variant runs only where the CPU reports its features.
        match super::kernels::isa() {
            "avx512f" => return unsafe { adam_avx512(params, grad, m, v, k) },
            "avx2+fma" => return unsafe { adam_avx2(params, grad, m, v, k) },
            _ => {}
        }
    }
    adam_body(params, grad, m, v, k)
}

#[inline(always)]
fn rmsprop_body(params: &mut [f32], grad: &[f32], acc: &mut [f32], lr: f32, rho: f32, eps: f32) {
    for ((p, g), a) in params.iter_mut().zip(grad).zip(acc) {
        let next = rho * *a + (1.0 - rho) * g * g;
        // The average of a parameter whose gradient stays zero (a dead ReLU
        // unit) decays geometrically into the subnormal range, where every
        // operation on it is many times slower; flush it to zero there.
        // Below 1e-30 the step lr * g / (sqrt(a) + eps) is unchanged in f32.
        *a = if next < 1e-30 { 0.0 } else { next };
        *p -= lr * g / (a.sqrt() + eps);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn rmsprop_avx512(
    params: &mut [f32],
    grad: &[f32],
    acc: &mut [f32],
    lr: f32,
    rho: f32,
    eps: f32,
) {
    rmsprop_body(params, grad, acc, lr, rho, eps)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rmsprop_avx2(
    params: &mut [f32],
    grad: &[f32],
    acc: &mut [f32],
    lr: f32,
    rho: f32,
    eps: f32,
) {
    rmsprop_body(params, grad, acc, lr, rho, eps)
}

/// The element-wise RMSProp update, compiled for the widest vector unit the
/// CPU has (sqrt and division per parameter are a large share of an update).
fn rmsprop(params: &mut [f32], grad: &[f32], acc: &mut [f32], lr: f32, rho: f32, eps: f32) {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: each variant runs only where the CPU reports its features.
        match super::kernels::isa() {
            "avx512f" => return unsafe { rmsprop_avx512(params, grad, acc, lr, rho, eps) },
            "avx2+fma" => return unsafe { rmsprop_avx2(params, grad, acc, lr, rho, eps) },
            _ => {}
        }
    }
    rmsprop_body(params, grad, acc, lr, rho, eps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmsprop_first_step_by_hand() {
        // a = 0.1 g^2 -> step = lr g / (sqrt(0.1) |g| + eps) = lr / sqrt(0.1) sign(g)
        let mut o = Optimizer::new(
            OptimConfig::Rmsprop {
                lr: 0.01,
                rho: 0.9,
                eps: 1e-8,
            },
            2,
        );
        let mut p = [1.0f32, -1.0];
        o.step(&mut p, &[2.0, -0.5]);
        let s = 0.01 / 0.1f32.sqrt();
        assert!(
            (p[0] - (1.0 - s)).abs() < 1e-6 && (p[1] - (-1.0 + s)).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn regression_rmsprop_average_went_subnormal_and_stalled_updates() {
        let mut o = Optimizer::new(
            OptimConfig::Rmsprop {
                lr: 5e-6,
                rho: 0.9,
                eps: 1e-8,
            },
            1,
        );
        let mut p = [0.5f32];
        o.step(&mut p, &[1.0]);
        for _ in 0..2000 {
            o.step(&mut p, &[0.0]);
            assert!(
                o.v[0] == 0.0 || o.v[0].is_normal(),
                "subnormal average {}",
                o.v[0]
            );
        }
        assert_eq!(o.v[0], 0.0);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut o = Optimizer::new(
            OptimConfig::Adam {
                lr: 0.05,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                lr_decay: 1.0,
                lr_min: 0.0,
            },
            1,
        );
        let mut p = [3.0f32];
        for _ in 0..500 {
            let g = [2.0 * (p[0] - 1.0)];
            o.step(&mut p, &g);
        }
        assert!((p[0] - 1.0).abs() < 1e-2, "{p:?}");
    }
    #[test]
    fn adam_vector_variants_give_the_scalar_bits() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        // An odd length exercises the vector loops' tails; tiny values the
        // subnormal range.
        let n = 1001;
        let mut draw = |scale: f32| -> Vec<f32> {
            (0..n)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    1 => 1e-39 * rng.random_range(-1.0f32..1.0),
                    _ => scale * rng.random_range(-1.0f32..1.0),
                })
                .collect()
        };
        let (p0, g, m0) = (draw(1.0), draw(10.0), draw(0.1));
        let v0: Vec<f32> = draw(0.01).iter().map(|x| x.abs()).collect();
        let k = AdamStep {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 1e-3 * 0.001f32.sqrt() / 0.1,
        };
        let (mut p1, mut m1, mut v1) = (p0.clone(), m0.clone(), v0.clone());
        adam_body(&mut p1, &g, &mut m1, &mut v1, k);
        let (mut p2, mut m2, mut v2) = (p0.clone(), m0.clone(), v0.clone());
        adam(&mut p2, &g, &mut m2, &mut v2, k);
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&p1), bits(&p2), "{}", super::super::kernels::isa());
        assert_eq!(bits(&m1), bits(&m2));
        assert_eq!(bits(&v1), bits(&v2));
        assert_ne!(bits(&p1), bits(&p0), "the update moved nothing");
    }
}
