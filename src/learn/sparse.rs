//! The forward pass of a hidden layer over ReLU outputs, skipping their
//! zeros.
//!
//! Most of a trained network's hidden activations are exactly zero: 63-71%
//! of the shipped localization model's first hidden layer and 67-71% of
//! its second (`cargo bench --bench decide` over F_test flights, and a
//! 250-vehicle SITL flight). A product with a
//! zero adds a signed zero, which leaves any nonzero sum as it was, so the
//! chain of operations over the nonzero inputs alone, in the same k order,
//! gives the dense kernel's bits for every output that is not zero, and a
//! zero for every one that is (its sign aside, which ReLU and the next
//! layer's skip both ignore). Per instruction set that means: fused
//! multiply-adds in the columns the dense kernel covers with SIMD blocks
//! (the first n/16*16) and a rounded multiply then an add in the rest,
//! as `kernels` does; the portable baseline multiplies then adds in every
//! column. A fused multiply-add's result does not depend on the vector
//! width, so the AVX2 code here matches both the AVX2 and AVX-512 dense
//! kernels.
//!
//! Each row is its own pass (the rows' nonzeros differ), so the weights are
//! not reused from registers across rows as in the dense kernel; it wins by
//! doing a third of the work. Weights must be finite (0 x inf is NaN in the
//! dense kernel, skipped here).

use std::sync::OnceLock;

type SparseFn =
    unsafe fn(&[f32], usize, usize, &[f32], usize, &mut [f32], &[f32], bool, &mut SkipScratch);

fn kernel() -> SparseFn {
    static K: OnceLock<SparseFn> = OnceLock::new();
    *K.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if super::kernels::isa() != "baseline" {
                // Either dense kernel fuses multiply and add, so this CPU
                // has AVX2 and FMA.
                return x86::sparse_avx2 as SparseFn;
            }
        }
        sparse_base as SparseFn
    })
}

/// One row's nonzero inputs, reused across rows and calls.
#[derive(Debug, Default, Clone)]
pub struct SkipScratch {
    /// The nonzero values, in k order.
    vals: Vec<f32>,
    /// The offset into B of each value's weight row (k * n).
    offs: Vec<u32>,
}

/// C[m x n] = bias + A[m x k] . B[k x n] (all row-major), then ReLU if
/// `relu`, over A's nonzero entries only. The same bits as
/// `kernels::matmul_from` with `Start::Row(bias)` (and a ReLU after) for
/// finite B, up to the sign of zero outputs.
#[allow(clippy::too_many_arguments)]
pub fn matmul_skip_zeros(
    a: &[f32],
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    bias: &[f32],
    relu: bool,
    sc: &mut SkipScratch,
) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n && bias.len() >= n);
    assert!(k * n <= u32::MAX as usize, "weight offsets fit 32 bits");
    // Eight entries past k: the vector scan stores whole vectors.
    sc.vals.resize(k + 8, 0.0);
    sc.offs.resize(k + 8, 0);
    // SAFETY: the kernels index A, B, C and the bias within the extents
    // asserted above and the scratch within the k + 8 entries just sized;
    // the function was chosen for features this CPU reported.
    unsafe { kernel()(a, m, k, b, n, c, bias, relu, sc) }
}

/// Row `row`'s nonzero values and their weight offsets into `vals` and
/// `offs` (at least `row.len()` long), in order; returns how many.
/// Branch-free: a row's zeros fall where the inputs put them, which no
/// predictor guesses.
#[inline(always)]
fn nonzeros(row: &[f32], n: usize, from: usize, vals: &mut [f32], offs: &mut [u32]) -> usize {
    let mut cnt = 0;
    for (j, v) in row.iter().enumerate().skip(from) {
        vals[cnt] = *v;
        offs[cnt] = (j * n) as u32;
        cnt += (*v != 0.0) as usize;
    }
    cnt
}

#[allow(clippy::too_many_arguments)]
unsafe fn sparse_base(
    a: &[f32],
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    bias: &[f32],
    relu: bool,
    sc: &mut SkipScratch,
) {
    for r in 0..m {
        let row = &a[r * k..(r + 1) * k];
        let cnt = nonzeros(row, n, 0, &mut sc.vals, &mut sc.offs);
        let out = &mut c[r * n..(r + 1) * n];
        out.copy_from_slice(&bias[..n]);
        for (x, o) in sc.vals[..cnt].iter().zip(&sc.offs) {
            let w = &b[*o as usize..*o as usize + n];
            for (o, w) in out.iter_mut().zip(w) {
                *o += x * *w;
            }
        }
        if relu {
            for o in out.iter_mut() {
                *o = o.max(0.0);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{nonzeros, SkipScratch};
    use core::arch::x86_64::*;

    /// Row by row: its nonzero list, then 64 columns at a time (eight
    /// independent chains of FMAs, as many as the two FMA units' latency
    /// needs in flight), each entry one broadcast value and eight weight
    /// vectors. Measured faster than running blocks of columns over groups
    /// of rows to keep the weights in the first-level cache: the weight
    /// rows a row reads ascend, which the prefetcher follows.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn sparse_avx2(
        a: &[f32],
        m: usize,
        k: usize,
        b: &[f32],
        n: usize,
        c: &mut [f32],
        bias: &[f32],
        relu: bool,
        sc: &mut SkipScratch,
    ) {
        let nb = n / 16 * 16;
        let ops = (b.as_ptr(), bias.as_ptr(), relu);
        for r in 0..m {
            let row = &a[r * k..(r + 1) * k];
            let len = nonzeros8(row, n, &mut sc.vals, &mut sc.offs);
            let out = c.as_mut_ptr().add(r * n);
            let x = |j0| (sc.vals.as_ptr(), sc.offs.as_ptr(), len, j0, out, ops);
            let mut j0 = 0;
            while j0 + 64 <= nb {
                block::<8>(x(j0));
                j0 += 64;
            }
            while j0 < nb {
                block::<2>(x(j0));
                j0 += 16;
            }
            // The dense kernel's tail columns: multiply, round, add.
            for j in nb..n {
                let mut s = bias[j];
                for (x, w) in sc.vals[..len].iter().zip(&sc.offs) {
                    s += x * b[*w as usize + j];
                }
                *out.add(j) = if relu { s.max(0.0) } else { s };
            }
        }
    }

    /// B, the bias, ReLU.
    type Ops = (*const f32, *const f32, bool);

    /// Columns j0..j0+8V of one row: each sum from the bias by one FMA per
    /// nonzero input, in k order.
    #[inline(always)]
    unsafe fn block<const V: usize>(x: (*const f32, *const u32, usize, usize, *mut f32, Ops)) {
        let (vals, offs, len, j0, out, (b, bias, relu)) = x;
        let mut acc = [_mm256_setzero_ps(); V];
        for (v, s) in acc.iter_mut().enumerate() {
            *s = _mm256_loadu_ps(bias.add(j0 + 8 * v));
        }
        let bj = b.add(j0);
        for t in 0..len {
            let x = _mm256_broadcast_ss(&*vals.add(t));
            let w = bj.add(*offs.add(t) as usize);
            for (v, s) in acc.iter_mut().enumerate() {
                *s = _mm256_fmadd_ps(x, _mm256_loadu_ps(w.add(8 * v)), *s);
            }
        }
        let zero = _mm256_setzero_ps();
        for (v, s) in acc.iter().enumerate() {
            let y = if relu { _mm256_max_ps(*s, zero) } else { *s };
            _mm256_storeu_ps(out.add(j0 + 8 * v), y);
        }
    }

    /// For each 8-bit mask, the positions of its set bits, in order.
    static POSITIONS: [[u32; 8]; 256] = {
        let mut t = [[0u32; 8]; 256];
        let mut mask = 0;
        while mask < 256 {
            let (mut bit, mut at) = (0, 0);
            while bit < 8 {
                if mask & (1 << bit) != 0 {
                    t[mask][at] = bit as u32;
                    at += 1;
                }
                bit += 1;
            }
            mask += 1;
        }
        t
    };

    /// `nonzeros` eight inputs at a time: compare, take the mask, pack the
    /// values and offsets its bits name into whole vectors, of which the
    /// first popcount entries count (the lists have 8 entries of room past
    /// k for the last).
    #[inline(always)]
    unsafe fn nonzeros8(row: &[f32], n: usize, vals: &mut [f32], offs: &mut [u32]) -> usize {
        let k = row.len();
        let k8 = k / 8 * 8;
        let (rp, vp, op) = (row.as_ptr(), vals.as_mut_ptr(), offs.as_mut_ptr());
        let zero = _mm256_setzero_ps();
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let step = _mm256_mullo_epi32(lane, _mm256_set1_epi32(n as i32));
        let mut cnt = 0;
        let mut j = 0;
        while j < k8 {
            let x = _mm256_loadu_ps(rp.add(j));
            let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>(x, zero)) as usize;
            let at = _mm256_loadu_si256(POSITIONS[mask].as_ptr() as *const __m256i);
            _mm256_storeu_ps(vp.add(cnt), _mm256_permutevar8x32_ps(x, at));
            let off = _mm256_add_epi32(
                _mm256_permutevar8x32_epi32(step, at),
                _mm256_set1_epi32((j * n) as i32),
            );
            _mm256_storeu_si256(op.add(cnt) as *mut __m256i, off);
            cnt += mask.count_ones() as usize;
            j += 8;
        }
        cnt + nonzeros(row, n, k8, &mut vals[cnt..], &mut offs[cnt..])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::kernels::{matmul_from, Start};

    /// Inputs with about 70% exact zeros (some of them -0.0), as ReLU
    /// leaves them.
    fn relu_like(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| {
                let h = (i + salt).wrapping_mul(2_654_435_761) % 1000;
                match h {
                    0..=19 => -0.0,
                    20..=699 => 0.0,
                    _ => (h as f32 - 690.0) / 37.0,
                }
            })
            .collect()
    }

    #[test]
    fn skipping_zeros_gives_the_dense_kernels_bits() {
        let val = |i: usize| ((i * 7919 % 97) as f32 - 48.0) / 50.0;
        for &(m, k, n) in &[
            (1, 256, 128),
            (5, 256, 128),
            (250, 128, 64),
            (3, 64, 5),
            (7, 33, 37),
            (4, 16, 16),
            (2, 0, 16),
        ] {
            let a = relu_like(m * k, n);
            let b: Vec<f32> = (0..k * n).map(|i| val(i + 3)).collect();
            let bias: Vec<f32> = (0..n).map(|i| val(i + 17)).collect();
            for relu in [false, true] {
                let mut dense = vec![f32::NAN; m * n];
                matmul_from(
                    &a,
                    k as isize,
                    1,
                    m,
                    k,
                    &b,
                    n,
                    &mut dense,
                    Start::Row(&bias),
                );
                if relu {
                    for v in &mut dense {
                        *v = v.max(0.0);
                    }
                }
                let mut skip = vec![f32::NAN; m * n];
                let mut nz = SkipScratch::default();
                matmul_skip_zeros(&a, m, k, &b, n, &mut skip, &bias, relu, &mut nz);
                for (i, (x, y)) in skip.iter().zip(&dense).enumerate() {
                    // Zeros may differ in sign only.
                    let same = x.to_bits() == y.to_bits() || (*x == 0.0 && *y == 0.0);
                    assert!(same, "{m}x{k}x{n} relu {relu} at {i}: {x} vs dense {y}");
                }
            }
        }
    }

    fn scratch(k: usize) -> SkipScratch {
        SkipScratch {
            vals: vec![0.0; k + 8],
            offs: vec![0; k + 8],
        }
    }

    #[test]
    fn the_portable_kernel_gives_the_plain_loops_bits() {
        // The baseline dense kernel is this loop over every k, zeros too.
        let val = |i: usize| ((i * 7919 % 97) as f32 - 48.0) / 50.0;
        let (m, k, n) = (6, 96, 21);
        let a = relu_like(m * k, 5);
        let b: Vec<f32> = (0..k * n).map(|i| val(i + 1)).collect();
        let bias: Vec<f32> = (0..n).map(|i| val(i + 2)).collect();
        let mut c = vec![f32::NAN; m * n];
        unsafe { sparse_base(&a, m, k, &b, n, &mut c, &bias, false, &mut scratch(k)) };
        for r in 0..m {
            for j in 0..n {
                let mut s = bias[j];
                for kk in 0..k {
                    s += a[r * k + kk] * b[kk * n + j];
                }
                let x = c[r * n + j];
                assert!(
                    x.to_bits() == s.to_bits() || (x == 0.0 && s == 0.0),
                    "({r}, {j})"
                );
            }
        }
    }

    #[test]
    fn a_row_of_zeros_gives_the_bias() {
        let (k, n) = (40, 20);
        let a = vec![0.0f32; 2 * k];
        let b = vec![f32::MAX; k * n];
        let bias: Vec<f32> = (0..n).map(|i| i as f32 - 10.5).collect();
        let mut c = vec![f32::NAN; 2 * n];
        matmul_skip_zeros(
            &a,
            2,
            k,
            &b,
            n,
            &mut c,
            &bias,
            false,
            &mut SkipScratch::default(),
        );
        assert_eq!(&c[..n], &bias[..]);
        assert_eq!(&c[n..], &bias[..]);
    }
}
