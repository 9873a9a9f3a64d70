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
//! width, so the AVX2 and AVX-512 code here each match either dense
//! kernel; each runs where its dense kernel would.
//!
//! Rows go four at a time over the inputs nonzero in any of the four (a
//! zero that another row's nonzero brings in adds a signed zero too), so
//! each weight vector loaded still feeds four rows, as in the dense
//! kernel's blocks; it wins by leaving out the inputs all four have at
//! zero, which in a formation flight is 40% of them. Weights must be finite
//! (0 x inf is NaN in the dense kernel, skipped here).

use std::sync::OnceLock;

type SparseFn = unsafe fn(&Layer<'_>, &mut [f32], &mut SkipScratch);

/// A layer's operands: A [m x k], B [k x n], the bias [n], ReLU or not.
pub(crate) struct Layer<'a> {
    a: &'a [f32],
    m: usize,
    k: usize,
    b: &'a [f32],
    n: usize,
    bias: &'a [f32],
    relu: bool,
}

fn kernel() -> SparseFn {
    static K: OnceLock<SparseFn> = OnceLock::new();
    *K.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            match super::kernels::isa() {
                "avx512f" => return x86::sparse_avx512 as SparseFn,
                // Either dense kernel fuses multiply and add, so this CPU
                // has AVX2 and FMA.
                "baseline" => {}
                _ => return x86::sparse_avx2 as SparseFn,
            }
        }
        sparse_base as SparseFn
    })
}

/// The nonzero inputs of one row or group of rows, reused across rows
/// and calls.
#[derive(Debug, Default, Clone)]
pub struct SkipScratch {
    /// A row's nonzero values, in k order.
    vals: Vec<f32>,
    /// The offset into B of each value's weight row (k * n).
    offs: Vec<u32>,
    /// The inputs (k) nonzero in any row of a group, in order.
    cols: Vec<u32>,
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
    let l = Layer {
        a,
        m,
        k,
        b,
        n,
        bias,
        relu,
    };
    skip_with(kernel(), &l, c, sc)
}

fn skip_with(f: SparseFn, l: &Layer<'_>, c: &mut [f32], sc: &mut SkipScratch) {
    let Layer {
        a,
        m,
        k,
        b,
        n,
        bias,
        ..
    } = *l;
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n && bias.len() >= n);
    assert!(k * n <= u32::MAX as usize, "weight offsets fit 32 bits");
    // Eight entries past k: the vector scan stores whole vectors.
    sc.vals.resize(k + 8, 0.0);
    sc.offs.resize(k + 8, 0);
    sc.cols.resize(k + 8, 0);
    // SAFETY: the kernels index A, B, C and the bias within the extents
    // asserted above and the scratch within the k + 8 entries just sized;
    // the caller chose the function for features this CPU reported.
    unsafe { f(l, c, sc) }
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

unsafe fn sparse_base(l: &Layer<'_>, c: &mut [f32], sc: &mut SkipScratch) {
    let Layer {
        a,
        m,
        k,
        b,
        n,
        bias,
        relu,
    } = *l;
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
    use super::{nonzeros, Layer, SkipScratch};
    use core::arch::x86_64::*;

    /// One instruction set's blocks of columns: `groups` covers the first
    /// nb columns of ROWS rows over the inputs nonzero in any of them,
    /// `row` those of one row over its own nonzeros.
    pub trait Width {
        unsafe fn groups(x: Group, nb: usize);
        unsafe fn row(x: Row, nb: usize);
    }

    /// A group's rows (k apart), k, the union of their nonzero inputs and
    /// its length, C at the group's first row, n, B and the rest.
    pub type Group = (*const f32, usize, *const u32, usize, *mut f32, usize, Ops);
    /// A row's nonzero values, their weight offsets, how many, C at the
    /// row, B and the rest.
    pub type Row = (*const f32, *const u32, usize, *mut f32, Ops);

    /// Rows ROWS at a time over the inputs nonzero in any of them
    /// (`Width::groups`), the last m % ROWS row by row over their own
    /// (`Width::row`), then the dense kernel's tail columns: multiply,
    /// round, add (a zero input adds a signed zero).
    #[inline(always)]
    unsafe fn sparse_with<W: Width>(l: &Layer<'_>, c: &mut [f32], sc: &mut SkipScratch) {
        let Layer {
            a,
            m,
            k,
            b,
            n,
            bias,
            relu,
        } = *l;
        let nb = n / 16 * 16;
        let ops = (b.as_ptr(), bias.as_ptr(), relu);
        let mg = m / ROWS * ROWS;
        for r0 in (0..mg).step_by(ROWS) {
            let rows = a.as_ptr().add(r0 * k);
            let len = union8::<ROWS>(rows, k, &mut sc.cols);
            let out = c.as_mut_ptr().add(r0 * n);
            W::groups((rows, k, sc.cols.as_ptr(), len, out, n, ops), nb);
            for r in r0..r0 + ROWS {
                for j in nb..n {
                    let mut s = bias[j];
                    for kk in &sc.cols[..len] {
                        let kk = *kk as usize;
                        s += a[r * k + kk] * b[kk * n + j];
                    }
                    c[r * n + j] = if relu { s.max(0.0) } else { s };
                }
            }
        }
        for r in mg..m {
            let row = &a[r * k..(r + 1) * k];
            let len = nonzeros8(row, n, &mut sc.vals, &mut sc.offs);
            let out = c.as_mut_ptr().add(r * n);
            W::row((sc.vals.as_ptr(), sc.offs.as_ptr(), len, out, ops), nb);
            for j in nb..n {
                let mut s = bias[j];
                for (x, w) in sc.vals[..len].iter().zip(&sc.offs) {
                    s += x * b[*w as usize + j];
                }
                *out.add(j) = if relu { s.max(0.0) } else { s };
            }
        }
    }

    /// Measured slower on a Zen 3 core: every row alone over its own
    /// nonzeros (1.11 against 0.94-1.02 us per row and network at 250
    /// rows: each weight vector feeds one FMA, from the second-level
    /// cache); pairs of rows over 32 columns (the same as fours, within
    /// the noise); blocks of columns run over chunks of rows padded to
    /// their longest list, and prefetching weight rows ahead (both slower
    /// than one row alone).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sparse_avx2(l: &Layer<'_>, c: &mut [f32], sc: &mut SkipScratch) {
        sparse_with::<Avx2>(l, c, sc)
    }

    /// With 16-lane vectors: on a core with 512-bit units the AVX2 code
    /// does the dense AVX-512 kernel's work in more instructions, and ran
    /// at 0.85x its speed on a Zen 5 core.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub unsafe fn sparse_avx512(l: &Layer<'_>, c: &mut [f32], sc: &mut SkipScratch) {
        sparse_with::<Avx512>(l, c, sc)
    }

    pub struct Avx2;

    /// Four rows by 16 columns (two 8-lane vectors): eight independent
    /// chains of FMAs, what the two FMA units' latency needs in flight; a
    /// row alone 64 columns at a time.
    impl Width for Avx2 {
        #[inline(always)]
        unsafe fn groups(x: Group, nb: usize) {
            for j0 in (0..nb).step_by(16) {
                group::<F8, 4, 2>(x, j0);
            }
        }

        #[inline(always)]
        unsafe fn row(x: Row, nb: usize) {
            let mut j0 = 0;
            while j0 + 64 <= nb {
                block::<F8, 8>(x, j0);
                j0 += 64;
            }
            while j0 < nb {
                block::<F8, 2>(x, j0);
                j0 += 16;
            }
        }
    }

    pub struct Avx512;

    /// Four rows by 64 columns (four 16-lane vectors): 16 accumulators of
    /// the 32 zmm registers, each weight row's four vectors feeding four
    /// rows; a row alone 128 columns at a time. Rows in eights by 32
    /// columns (the dense kernel's block) measured the same within the
    /// noise on a Zen 5 core (a little faster in the forward-pass bench,
    /// not in a SITL run), so both widths keep one group size.
    impl Width for Avx512 {
        #[inline(always)]
        unsafe fn groups(x: Group, nb: usize) {
            let mut j0 = 0;
            while j0 + 64 <= nb {
                group::<F16, 4, 4>(x, j0);
                j0 += 64;
            }
            while j0 < nb {
                group::<F16, 4, 1>(x, j0);
                j0 += 16;
            }
        }

        #[inline(always)]
        unsafe fn row(x: Row, nb: usize) {
            let mut j0 = 0;
            while j0 + 128 <= nb {
                block::<F16, 8>(x, j0);
                j0 += 128;
            }
            while j0 < nb {
                block::<F16, 1>(x, j0);
                j0 += 16;
            }
        }
    }

    /// Rows a group runs side by side, in both widths.
    const ROWS: usize = 4;

    /// B, the bias, ReLU.
    pub type Ops = (*const f32, *const f32, bool);

    /// One vector width's operations: a fused multiply-add and plain
    /// loads and stores (ReLU on the way out).
    trait Lanes {
        type V: Copy;
        const W: usize;
        unsafe fn zero() -> Self::V;
        unsafe fn load(p: *const f32) -> Self::V;
        unsafe fn splat(p: *const f32) -> Self::V;
        unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
        unsafe fn store(p: *mut f32, v: Self::V, relu: bool);
    }

    /// 8 lanes, AVX2 and FMA.
    struct F8;

    impl Lanes for F8 {
        type V = __m256;
        const W: usize = 8;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            _mm256_setzero_ps()
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m256 {
            _mm256_loadu_ps(p)
        }
        #[inline(always)]
        unsafe fn splat(p: *const f32) -> __m256 {
            _mm256_broadcast_ss(&*p)
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m256, b: __m256, c: __m256) -> __m256 {
            _mm256_fmadd_ps(a, b, c)
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m256, relu: bool) {
            let y = if relu {
                _mm256_max_ps(v, _mm256_setzero_ps())
            } else {
                v
            };
            _mm256_storeu_ps(p, y)
        }
    }

    /// 16 lanes, AVX-512F.
    struct F16;

    impl Lanes for F16 {
        type V = __m512;
        const W: usize = 16;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            _mm512_setzero_ps()
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m512 {
            _mm512_loadu_ps(p)
        }
        #[inline(always)]
        unsafe fn splat(p: *const f32) -> __m512 {
            _mm512_set1_ps(*p)
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
            _mm512_fmadd_ps(a, b, c)
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m512, relu: bool) {
            let y = if relu {
                _mm512_max_ps(v, _mm512_setzero_ps())
            } else {
                v
            };
            _mm512_storeu_ps(p, y)
        }
    }

    /// The inputs nonzero in any of R rows of A (k apart from `rows`),
    /// into `cols` (k + 8 entries), in order; returns how many.
    #[inline(always)]
    unsafe fn union8<const R: usize>(rows: *const f32, k: usize, cols: &mut [u32]) -> usize {
        let k8 = k / 8 * 8;
        let op = cols.as_mut_ptr();
        let zero = _mm256_setzero_ps();
        let mut cnt = 0;
        let mut j = 0;
        while j < k8 {
            let mut any = 0;
            for r in 0..R {
                let x = _mm256_loadu_ps(rows.add(r * k + j));
                any |= _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>(x, zero));
            }
            let at = _mm256_loadu_si256(POSITIONS[any as usize].as_ptr() as *const __m256i);
            let idx = _mm256_add_epi32(at, _mm256_set1_epi32(j as i32));
            _mm256_storeu_si256(op.add(cnt) as *mut __m256i, idx);
            cnt += any.count_ones() as usize;
            j += 8;
        }
        for j in k8..k {
            cols[cnt] = j as u32;
            let nonzero = (0..R).any(|r| *rows.add(r * k + j) != 0.0);
            cnt += nonzero as usize;
        }
        cnt
    }

    /// Columns j0..j0+W*V of R rows over the inputs nonzero in any of
    /// them: the dense kernel's block of rows with the inputs zero in all
    /// of them left out. Neighbouring vehicles' activations are alike, so
    /// 4 rows share most of their nonzeros (in F_test flights 156 of 256
    /// inputs are nonzero in some row of 4, 94 in each), and each weight
    /// vector loaded feeds R FMAs.
    #[inline(always)]
    unsafe fn group<L: Lanes, const R: usize, const V: usize>(x: Group, j0: usize) {
        let (rows, k, cols, len, out, n, (b, bias, relu)) = x;
        let mut acc = [[L::zero(); V]; R];
        for s in acc.iter_mut() {
            for (v, x) in s.iter_mut().enumerate() {
                *x = L::load(bias.add(j0 + L::W * v));
            }
        }
        let bj = b.add(j0);
        for t in 0..len {
            let kk = *cols.add(t) as usize;
            let mut w = [L::zero(); V];
            for (v, x) in w.iter_mut().enumerate() {
                *x = L::load(bj.add(kk * n + L::W * v));
            }
            for (r, s) in acc.iter_mut().enumerate() {
                let x = L::splat(rows.add(r * k + kk));
                for (v, s) in s.iter_mut().enumerate() {
                    *s = L::fmadd(x, w[v], *s);
                }
            }
        }
        for (r, s) in acc.iter().enumerate() {
            for (v, x) in s.iter().enumerate() {
                L::store(out.add(r * n + j0 + L::W * v), *x, relu);
            }
        }
    }

    /// Columns j0..j0+W*V of one row: each sum from the bias by one FMA
    /// per nonzero input, in k order.
    #[inline(always)]
    unsafe fn block<L: Lanes, const V: usize>(x: Row, j0: usize) {
        let (vals, offs, len, out, (b, bias, relu)) = x;
        let mut acc = [L::zero(); V];
        for (v, s) in acc.iter_mut().enumerate() {
            *s = L::load(bias.add(j0 + L::W * v));
        }
        let bj = b.add(j0);
        for t in 0..len {
            let x = L::splat(vals.add(t));
            let w = bj.add(*offs.add(t) as usize);
            for (v, s) in acc.iter_mut().enumerate() {
                *s = L::fmadd(x, L::load(w.add(L::W * v)), *s);
            }
        }
        for (v, s) in acc.iter().enumerate() {
            L::store(out.add(j0 + L::W * v), *s, relu);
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
    use crate::learn::kernels::{self, matmul_from, Start};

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

    /// The kernel `matmul_skip_zeros` picks, and every SIMD one this CPU
    /// can run.
    fn simd() -> Vec<(&'static str, SparseFn)> {
        let mut v: Vec<(&str, SparseFn)> = vec![("picked", kernel())];
        #[cfg(target_arch = "x86_64")]
        {
            if kernels::isa() != "baseline" {
                v.push(("avx2", x86::sparse_avx2));
            }
            if kernels::isa() == "avx512f" {
                v.push(("avx512", x86::sparse_avx512));
            }
        }
        v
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
            (9, 200, 100),
            (13, 50, 144),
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
                // Every SIMD kernel this CPU runs against the dense kernel
                // it picks: a fused multiply-add does not depend on the
                // vector width.
                for (isa, f) in simd() {
                    let mut skip = vec![f32::NAN; m * n];
                    let mut nz = SkipScratch::default();
                    let l = Layer {
                        a: &a,
                        m,
                        k,
                        b: &b,
                        n,
                        bias: &bias,
                        relu,
                    };
                    skip_with(f, &l, &mut skip, &mut nz);
                    for (i, (x, y)) in skip.iter().zip(&dense).enumerate() {
                        // Zeros may differ in sign only.
                        let same = x.to_bits() == y.to_bits() || (*x == 0.0 && *y == 0.0);
                        assert!(same, "{isa} {m}x{k}x{n} relu {relu} at {i}: {x} vs {y}");
                    }
                }
            }
        }
    }

    fn scratch(k: usize) -> SkipScratch {
        SkipScratch {
            vals: vec![0.0; k + 8],
            offs: vec![0; k + 8],
            cols: Vec::new(),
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
        let l = Layer {
            a: &a,
            m,
            k,
            b: &b,
            n,
            bias: &bias,
            relu: false,
        };
        unsafe { sparse_base(&l, &mut c, &mut scratch(k)) };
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
