//! A small fully connected network with hand-written layers over the
//! register-blocked kernels in `kernels` (runtime CPU dispatch).
//!
//! Why not an autodiff framework: the network is tiny and fixed (the paper's
//! 128-64-32 ReLU MLP; 256-128-64 in `tuned`), and a general framework was measured 2.7-4.7x slower
//! than hand-written layers on it (README, "Speed"). Forward and backward are the
//! textbook formulas below, checked against finite differences in tests.
//!
//! Layout: every matrix is row-major. A batch X is [rows x in]. Layer l
//! stores its weights transposed, Wt_l [in x out] (so a forward pass streams
//! contiguous rows of Wt, see `kernels`), and its bias b_l [out]; hidden
//! layers apply ReLU, the last layer is linear. All parameters live in one
//! flat vector (layer by layer: Wt then b) so optimisers see one slice.
//! Model files store PyTorch's [out x in] and transpose on save and load.

use rand::Rng;

use super::kernels::{matmul_acc, matmul_from, Start};
use super::sparse::{matmul_skip_zeros, SkipScratch};

/// Shapes of a network: `sizes[0]` inputs, `sizes[last]` outputs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shape {
    pub sizes: Vec<usize>,
}

impl Shape {
    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }
    pub fn input(&self) -> usize {
        self.sizes[0]
    }
    pub fn output(&self) -> usize {
        *self.sizes.last().expect("at least two sizes")
    }
    /// (weight offset, bias offset) of layer l in the flat parameter vector.
    pub fn offsets(&self, l: usize) -> (usize, usize) {
        let mut o = 0;
        for j in 0..l {
            o += self.sizes[j] * self.sizes[j + 1] + self.sizes[j + 1];
        }
        (o, o + self.sizes[l] * self.sizes[l + 1])
    }
    pub fn param_count(&self) -> usize {
        (0..self.layers())
            .map(|j| self.sizes[j] * self.sizes[j + 1] + self.sizes[j + 1])
            .sum()
    }
}

/// Network parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    pub shape: Shape,
    pub params: Vec<f32>,
}

/// Activations kept from a forward pass for the backward pass, and scratch
/// buffers; reused across calls so the hot loop does not allocate.
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    /// acts[0] is the input, acts[l + 1] the output of layer l (post-ReLU for hidden layers).
    acts: Vec<Vec<f32>>,
    /// Gradient buffers w.r.t. layer outputs, ping-ponged during backward.
    d_a: Vec<f32>,
    d_b: Vec<f32>,
    d_t: Vec<f32>,
    /// The rows' nonzero inputs, for `matmul_skip_zeros`.
    nz: SkipScratch,
    rows: usize,
}

/// dst[c x r] = src[r x c]^T.
fn transpose(src: &[f32], r: usize, c: usize, dst: &mut Vec<f32>) {
    dst.clear();
    dst.resize(r * c, 0.0);
    for i in 0..r {
        let row = &src[i * c..(i + 1) * c];
        for (j, v) in row.iter().enumerate() {
            dst[j * r + i] = *v;
        }
    }
}

impl Mlp {
    /// Keras' "uniform" initialisation (the paper's): weights uniform in
    /// [-scale, scale] (Keras 1 used 0.05), biases zero.
    pub fn uniform(sizes: &[usize], scale: f32, rng: &mut impl Rng) -> Mlp {
        let shape = Shape {
            sizes: sizes.to_vec(),
        };
        let mut params = vec![0.0; shape.param_count()];
        for l in 0..shape.layers() {
            let (w, b) = shape.offsets(l);
            for p in &mut params[w..b] {
                *p = rng.random_range(-scale..=scale);
            }
        }
        Mlp { shape, params }
    }

    /// Glorot/He-style uniform init scaled by fan-in (for non-paper presets).
    pub fn fan_in(sizes: &[usize], rng: &mut impl Rng) -> Mlp {
        let shape = Shape {
            sizes: sizes.to_vec(),
        };
        let mut params = vec![0.0; shape.param_count()];
        for l in 0..shape.layers() {
            let (w, b) = shape.offsets(l);
            let lim = (6.0 / shape.sizes[l] as f32).sqrt();
            for p in &mut params[w..b] {
                *p = rng.random_range(-lim..=lim);
            }
        }
        Mlp { shape, params }
    }

    /// Forward pass over `rows` inputs (row-major in `x`); keeps activations
    /// in `ws` for [`backward`](Self::backward). Returns [rows x outputs].
    pub fn forward<'w>(&self, x: &[f32], rows: usize, ws: &'w mut Workspace) -> &'w [f32] {
        let s = &self.shape;
        assert_eq!(x.len(), rows * s.input(), "input length");
        if ws.acts.len() != s.sizes.len() {
            ws.acts = vec![Vec::new(); s.sizes.len()];
        }
        ws.rows = rows;
        ws.acts[0].clear();
        ws.acts[0].extend_from_slice(x);
        for l in 0..s.layers() {
            self.layer_forward(l, ws);
        }
        &ws.acts[s.layers()]
    }

    /// Forward pass over every (state, one-hot action) pair: row r * actions + a
    /// of the result is the network at input [state r, one-hot(a)], exactly
    /// as [`forward`](Self::forward) on that input would give. The first
    /// layer is computed once per state (S Ws + b) and the one-hot part adds
    /// one row of Wt per action, which saves most of the first layer's work
    /// for the paper's Q(s, a) network. No backward pass may follow it.
    pub fn forward_onehot<'w>(
        &self,
        states: &[f32],
        rows: usize,
        actions: usize,
        ws: &'w mut Workspace,
    ) -> &'w [f32] {
        let s = &self.shape;
        let d = s.input() - actions;
        assert_eq!(states.len(), rows * d, "state length");
        let h = s.sizes[1];
        let (wo, bo) = s.offsets(0);
        let w = &self.params[wo..bo];
        if ws.acts.len() != s.sizes.len() {
            ws.acts = vec![Vec::new(); s.sizes.len()];
        }
        // acts[0] holds S Ws + b per state (not an input; backward is not allowed after this).
        let base = &mut ws.acts[0];
        base.resize(rows * h, 0.0);
        // The first d rows of Wt are the state part: a contiguous [d x h] block.
        let bias = Start::Row(&self.params[bo..bo + h]);
        matmul_from(states, d as isize, 1, rows, d, &w[..d * h], h, base, bias);
        let (first, rest) = ws.acts.split_at_mut(1);
        let y = &mut rest[0];
        y.clear();
        for r in 0..rows {
            let u = &first[0][r * h..(r + 1) * h];
            for a in 0..actions {
                let wa = &w[(d + a) * h..(d + a + 1) * h];
                y.extend(u.iter().zip(wa).map(|(x, v)| {
                    let z = x + v;
                    if s.layers() > 1 {
                        z.max(0.0)
                    } else {
                        z
                    }
                }));
            }
        }
        ws.rows = rows * actions;
        for l in 1..s.layers() {
            self.layer_forward(l, ws);
        }
        &ws.acts[s.layers()]
    }

    fn layer_forward(&self, l: usize, ws: &mut Workspace) {
        let s = &self.shape;
        let rows = ws.rows;
        let (inp, out) = (s.sizes[l], s.sizes[l + 1]);
        let (wo, bo) = s.offsets(l);
        let w = &self.params[wo..bo];
        let b = &self.params[bo..bo + out];
        let (prev, rest) = ws.acts.split_at_mut(l + 1);
        let xin = &prev[l];
        let y = &mut rest[0];
        // Y = b + X Wt, each sum started at the bias.
        y.resize(rows * out, 0.0);
        let relu = l + 1 < s.layers();
        if l > 0 && out >= 16 {
            // A hidden layer's inputs are ReLU outputs, mostly zeros: the
            // same bits for a third of the work.
            matmul_skip_zeros(xin, rows, inp, w, out, y, b, relu, &mut ws.nz);
            return;
        }
        matmul_from(xin, inp as isize, 1, rows, inp, w, out, y, Start::Row(b));
        if relu {
            for v in y.iter_mut() {
                *v = v.max(0.0);
            }
        }
    }

    /// Backward pass for the last forward: `d_out` is dLoss/dOutput
    /// [rows x outputs]; writes dLoss/dParams into `grad` (overwriting it).
    pub fn backward(&self, d_out: &[f32], ws: &mut Workspace, grad: &mut [f32]) {
        let s = &self.shape;
        let rows = ws.rows;
        assert_eq!(d_out.len(), rows * s.output());
        assert_eq!(grad.len(), self.params.len());
        let Workspace {
            acts,
            d_a,
            d_b,
            d_t,
            ..
        } = ws;
        d_a.clear();
        d_a.extend_from_slice(d_out);
        for l in (0..s.layers()).rev() {
            let (inp, out) = (s.sizes[l], s.sizes[l + 1]);
            let (wo, bo) = s.offsets(l);
            // d_a holds dL/dY_l. For hidden layers, pass through ReLU: the
            // derivative is 1 where the stored (post-ReLU) output is > 0.
            if l + 1 < s.layers() {
                // Branch-free select: the mask is data-dependent and random,
                // so a branch here mispredicts about half the time.
                for (d, y) in d_a.iter_mut().zip(&acts[l + 1]) {
                    *d = if *y > 0.0 { *d } else { 0.0 };
                }
            }
            let xin = &acts[l];
            // dWt = X^T dY : [inp x rows] * [rows x out]
            let (gw, gb) = grad[wo..bo + out].split_at_mut(bo - wo);
            matmul_acc(xin, 1, inp as isize, inp, rows, d_a, out, gw, false);
            // db = column sums of dY
            gb.fill(0.0);
            for r in 0..rows {
                for (g, d) in gb.iter_mut().zip(&d_a[r * out..(r + 1) * out]) {
                    *g += d;
                }
            }
            if l > 0 {
                // dX = dY Wt^T, computed as dX^T = Wt dY^T so the blocked
                // kernel runs with contiguous operands (dot products with a
                // horizontal sum each were 2x slower), then transposed back.
                let w = &self.params[wo..bo];
                transpose(d_a, rows, out, d_t);
                d_b.clear();
                d_b.resize(rows * inp, 0.0);
                matmul_acc(w, out as isize, 1, inp, out, d_t, rows, d_b, false);
                transpose(d_b, inp, rows, d_a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net(sizes: &[usize]) -> Mlp {
        let mut r = crate::core::rng::stream(1, "nn-test", 0);
        let mut m = Mlp::fan_in(sizes, &mut r);
        // Non-zero biases so their gradients are exercised too.
        for l in 0..m.shape.layers() {
            let (_, b) = m.shape.offsets(l);
            for j in 0..m.shape.sizes[l + 1] {
                m.params[b + j] = 0.05 * ((j % 7) as f32 - 3.0);
            }
        }
        m
    }

    /// Naive forward in f64 for reference.
    fn reference(m: &Mlp, x: &[f32], rows: usize) -> Vec<f64> {
        let s = &m.shape;
        let mut a: Vec<f64> = x.iter().map(|v| *v as f64).collect();
        for l in 0..s.layers() {
            let (inp, out) = (s.sizes[l], s.sizes[l + 1]);
            let (wo, bo) = s.offsets(l);
            let mut y = vec![0.0; rows * out];
            for r in 0..rows {
                for o in 0..out {
                    let mut acc = m.params[bo + o] as f64;
                    for i in 0..inp {
                        acc += m.params[wo + i * out + o] as f64 * a[r * inp + i];
                    }
                    y[r * out + o] = if l + 1 < s.layers() {
                        acc.max(0.0)
                    } else {
                        acc
                    };
                }
            }
            a = y;
        }
        a
    }

    #[test]
    fn forward_matches_naive_reference() {
        let m = net(&[11, 128, 64, 32, 1]);
        let rows = 7;
        let x: Vec<f32> = (0..rows * 11)
            .map(|i| ((i * 37 % 19) as f32 - 9.0) / 9.0)
            .collect();
        let mut ws = Workspace::default();
        let y = m.forward(&x, rows, &mut ws).to_vec();
        let want = reference(&m, &x, rows);
        for (a, b) in y.iter().zip(&want) {
            assert!((*a as f64 - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn onehot_forward_equals_explicit_inputs() {
        let m = net(&[6 + 5, 128, 64, 32, 1]);
        let states: Vec<f32> = (0..3 * 6).map(|i| (i as f32 - 8.0) / 7.0).collect();
        let mut ws = Workspace::default();
        let fast = m.forward_onehot(&states, 3, 5, &mut ws).to_vec();
        let mut x = Vec::new();
        for r in 0..3 {
            for a in 0..5 {
                x.extend_from_slice(&states[r * 6..(r + 1) * 6]);
                x.extend((0..5).map(|j| if j == a { 1.0 } else { 0.0 }));
            }
        }
        let slow = m.forward(&x, 15, &mut ws).to_vec();
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        // Loss = sum_r c_r * y_r with fixed c; dL/dy = c.
        let m = net(&[6, 16, 8, 4, 2]);
        let rows = 5;
        let x: Vec<f32> = (0..rows * 6)
            .map(|i| ((i * 13 % 11) as f32 - 5.0) / 4.0)
            .collect();
        let c: Vec<f32> = (0..rows * 2).map(|i| (i as f32 - 4.0) / 3.0).collect();
        let mut ws = Workspace::default();
        m.forward(&x, rows, &mut ws);
        let mut g = vec![0.0; m.params.len()];
        m.backward(&c, &mut ws, &mut g);
        let loss = |mm: &Mlp| -> f64 {
            reference(mm, &x, rows)
                .iter()
                .zip(&c)
                .map(|(y, c)| y * *c as f64)
                .sum()
        };
        let mut checked = 0;
        for p in (0..m.params.len()).step_by(2) {
            let h = 1e-3f32;
            let mut plus = m.clone();
            plus.params[p] += h;
            let mut minus = m.clone();
            minus.params[p] -= h;
            let fd = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
            // ReLU kinks make a few coordinates non-differentiable at the
            // sampled point; the tolerance is relative to the gradient size.
            assert!(
                (fd - g[p] as f64).abs() <= 2e-3 + 1e-2 * fd.abs(),
                "param {p}: fd {fd} vs analytic {}",
                g[p]
            );
            checked += 1;
        }
        assert!(checked > 100);
    }
}
