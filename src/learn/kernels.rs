//! Dense-layer kernels for the agent's small fixed network.
//!
//! One shape covers forward and backward passes (the backward pass feeds it
//! transposed operands, see `nn`):
//! * `matmul_acc`: C[m x n] (+)= A[m x k] . B[k x n], A with arbitrary
//!   strides, B and C row-major. Register-blocked: R rows of A times a block
//!   of W columns of B stay in registers across the whole k loop, so each
//!   loaded B vector feeds R fused multiply-adds.
//!
//! Three implementations: AVX-512 and AVX2+FMA with explicit intrinsics, and
//! a portable baseline. The best one the CPU supports is picked once at run
//! time, so the binary runs on any x86-64 (or other) machine and uses the
//! wide units where they exist. Tests check every available one against a
//! naive f64 reference.
//!
//! Determinism is promised per instruction set: each kernel is a fixed
//! sequence of operations, so the same inputs give the same bits on every
//! machine that runs the same kernel. The three kernels do not agree bit for
//! bit with each other (AVX2 and AVX-512 fuse multiply and add, and sum in
//! a different order), so a training run reproduces exactly only on a
//! machine whose `isa()` is the same; its JSON summary records it.

use std::sync::OnceLock;

type AccFn = unsafe fn(&[f32], isize, isize, usize, usize, &[f32], usize, &mut [f32], Start<'_>);

/// Where each output's sum starts: at zero, at what C holds, or at one row
/// of n values shared by every row (a layer's bias, so the forward pass
/// need not copy it into C first). The sum from there is the same chain of
/// operations in k order whichever it is.
#[derive(Clone, Copy)]
pub enum Start<'a> {
    Zero,
    C,
    Row(&'a [f32]),
}

/// Which instruction set the kernels run with (reported by benchmarks).
pub fn isa() -> &'static str {
    kernels().0
}

fn kernels() -> &'static (&'static str, AccFn) {
    static K: OnceLock<(&'static str, AccFn)> = OnceLock::new();
    K.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return ("avx512f", acc_avx512 as AccFn);
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return ("avx2+fma", acc_avx2 as AccFn);
            }
        }
        ("baseline", acc_base as AccFn)
    })
}

/// C (+)= A . B. `accumulate = false` overwrites C, `true` adds to it.
/// A is m x k with row stride `rsa` and column stride `csa`.
#[allow(clippy::too_many_arguments)]
pub fn matmul_acc(
    a: &[f32],
    rsa: isize,
    csa: isize,
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    accumulate: bool,
) {
    let start = if accumulate { Start::C } else { Start::Zero };
    matmul_from(a, rsa, csa, m, k, b, n, c, start)
}

/// C = A . B with each sum started at `start` (`Start::Row`: at least n
/// values); the same bits as filling C's rows with that row and adding.
#[allow(clippy::too_many_arguments)]
pub fn matmul_from(
    a: &[f32],
    rsa: isize,
    csa: isize,
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    start: Start<'_>,
) {
    assert!(b.len() >= k * n && c.len() >= m * n);
    if let Start::Row(r) = start {
        assert!(r.len() >= n, "start row");
    }
    if m > 0 && k > 0 {
        let last = (m - 1) as isize * rsa + (k - 1) as isize * csa;
        assert!(
            rsa >= 0 && csa >= 0 && (last as usize) < a.len(),
            "A extent"
        );
    }
    // SAFETY: the kernels only index within the extents asserted above; the
    // function pointer was chosen for features this CPU reported.
    unsafe { (kernels().1)(a, rsa, csa, m, k, b, n, c, start) }
}

const R: usize = 4;
const W: usize = 16;

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn acc_body(
    a: &[f32],
    rsa: isize,
    csa: isize,
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    start: Start<'_>,
) {
    let (rsa, csa) = (rsa as usize, csa as usize);
    let nb = n / W * W;
    let mut r0 = 0;
    while r0 + R <= m {
        let mut j0 = 0;
        while j0 < nb {
            let mut acc = [[0f32; W]; R];
            for (rr, row) in acc.iter_mut().enumerate() {
                match start {
                    Start::Zero => {}
                    Start::C => row.copy_from_slice(&c[(r0 + rr) * n + j0..(r0 + rr) * n + j0 + W]),
                    Start::Row(b0) => row.copy_from_slice(&b0[j0..j0 + W]),
                }
            }
            for kk in 0..k {
                let bv: &[f32; W] = b[kk * n + j0..kk * n + j0 + W].try_into().unwrap();
                for (rr, row) in acc.iter_mut().enumerate() {
                    let x = a[(r0 + rr) * rsa + kk * csa];
                    for (o, w) in row.iter_mut().zip(bv) {
                        *o += x * *w;
                    }
                }
            }
            for (rr, row) in acc.iter().enumerate() {
                c[(r0 + rr) * n + j0..(r0 + rr) * n + j0 + W].copy_from_slice(row);
            }
            j0 += W;
        }
        r0 += R;
    }
    // Leftover rows, and leftover columns of every row.
    for r in 0..m {
        let j_start = if r < r0 { nb } else { 0 };
        for j in j_start..n {
            let mut s = match start {
                Start::Zero => 0.0,
                Start::C => c[r * n + j],
                Start::Row(b0) => b0[j],
            };
            for kk in 0..k {
                s += a[r * rsa + kk * csa] * b[kk * n + j];
            }
            c[r * n + j] = s;
        }
    }
}

#[allow(clippy::too_many_arguments)]
unsafe fn acc_base(
    a: &[f32],
    rsa: isize,
    csa: isize,
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    c: &mut [f32],
    start: Start<'_>,
) {
    acc_body(a, rsa, csa, m, k, b, n, c, start)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Start;
    use core::arch::x86_64::*;

    /// `f::<r>(args)` for the r (up to 7) rows left after blocks of 8.
    macro_rules! rows_left {
        ($r:expr, $f:ident, $args:expr) => {
            match $r {
                0 => {}
                1 => $f::<1>($args),
                2 => $f::<2>($args),
                3 => $f::<3>($args),
                4 => $f::<4>($args),
                5 => $f::<5>($args),
                6 => $f::<6>($args),
                _ => $f::<7>($args),
            }
        };
    }

    /// A strip's or a masked tail's operands: A, its strides, the first
    /// row, k, B, n, the first column (a strip: the columns it covers), C,
    /// the start, the tail's lane mask.
    type Operands<'a, M> = (
        *const f32,
        usize,
        usize,
        usize,
        usize,
        *const f32,
        usize,
        usize,
        *mut f32,
        Start<'a>,
        M,
    );

    /// C[rows r0..r0+RR, cols j0..j0+16V] (+)= A . B with AVX-512: RR x V
    /// accumulators of 16 lanes stay in registers over the whole k loop.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block512<const RR: usize, const V: usize>(
        a: *const f32,
        rsa: usize,
        csa: usize,
        r0: usize,
        k: usize,
        b: *const f32,
        n: usize,
        j0: usize,
        c: *mut f32,
        start: Start<'_>,
    ) {
        let mut acc = [[_mm512_setzero_ps(); V]; RR];
        for (rr, row) in acc.iter_mut().enumerate() {
            for (v, x) in row.iter_mut().enumerate() {
                match start {
                    Start::Zero => {}
                    Start::C => *x = _mm512_loadu_ps(c.add((r0 + rr) * n + j0 + 16 * v)),
                    Start::Row(b0) => *x = _mm512_loadu_ps(b0.as_ptr().add(j0 + 16 * v)),
                }
            }
        }
        for kk in 0..k {
            let mut bv = [_mm512_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm512_loadu_ps(b.add(kk * n + j0 + 16 * v));
            }
            for (rr, row) in acc.iter_mut().enumerate() {
                let x = _mm512_set1_ps(*a.add((r0 + rr) * rsa + kk * csa));
                for (v, acc_v) in row.iter_mut().enumerate() {
                    *acc_v = _mm512_fmadd_ps(x, bv[v], *acc_v);
                }
            }
        }
        for (rr, row) in acc.iter().enumerate() {
            for (v, x) in row.iter().enumerate() {
                _mm512_storeu_ps(c.add((r0 + rr) * n + j0 + 16 * v), *x);
            }
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn acc_avx512(
        a: &[f32],
        rsa: isize,
        csa: isize,
        m: usize,
        k: usize,
        b: &[f32],
        n: usize,
        c: &mut [f32],
        start: Start<'_>,
    ) {
        let (rsa, csa) = (rsa as usize, csa as usize);
        let (ap, bp, cp) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        let nb = n / 16 * 16;
        let m8 = m / 8 * 8;
        let mut j0 = 0;
        while j0 < nb {
            // 8 rows x 32 columns = 16 accumulators of the 32 zmm registers:
            // per k, 2 vector loads and 8 broadcasts feed 16 FMAs. One
            // vector (16 columns) where two do not fit.
            let mut r0 = 0;
            if j0 + 32 <= nb {
                while r0 < m8 {
                    block512::<8, 2>(ap, rsa, csa, r0, k, bp, n, j0, cp, start);
                    r0 += 8;
                }
                j0 += 32;
            } else {
                while r0 < m8 {
                    block512::<8, 1>(ap, rsa, csa, r0, k, bp, n, j0, cp, start);
                    r0 += 8;
                }
                j0 += 16;
            }
        }
        // The rows left over (a batch of 5 vehicles is all left over, one
        // of 250 leaves 2) in one strip, as many columns at a time as keep
        // at least eight independent sums in flight: fewer would wait on
        // each fused multiply-add's latency. Each output is the same chain
        // of FMAs in k order as in an 8-row block.
        let strip = (ap, rsa, csa, m8, k, bp, n, nb, cp, start, ());
        match m - m8 {
            0 => {}
            1 => strip512::<1, 8>(strip),
            2 => strip512::<2, 4>(strip),
            3 => strip512::<3, 4>(strip),
            4 => strip512::<4, 4>(strip),
            5 => strip512::<5, 4>(strip),
            6 => strip512::<6, 4>(strip),
            _ => strip512::<7, 2>(strip),
        }
        if nb < n {
            tail512(ap, rsa, csa, m, k, bp, n, nb, cp, start);
        }
    }

    /// The columns j0..n (fewer than 16: the Q head's 5 outputs) of every
    /// row, as masked vectors of 16 lanes. The same arithmetic as the
    /// plain loop, lane by lane: a multiply rounded, then an add, in k
    /// order (not fused), so each output keeps its bits whichever kernel
    /// runs and whatever rows share the call.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tail512(
        a: *const f32,
        rsa: usize,
        csa: usize,
        m: usize,
        k: usize,
        b: *const f32,
        n: usize,
        j0: usize,
        c: *mut f32,
        start: Start<'_>,
    ) {
        let mask = ((1u32 << (n - j0)) - 1) as __mmask16;
        let mut r0 = 0;
        // Eight rows side by side: eight independent chains of adds.
        while r0 + 8 <= m {
            tail_rows512::<8>((a, rsa, csa, r0, k, b, n, j0, c, start, mask));
            r0 += 8;
        }
        // The rest in one pass, so their chains of adds interleave too.
        let args = (a, rsa, csa, r0, k, b, n, j0, c, start, mask);
        rows_left!(m - r0, tail_rows512, args);
    }

    /// Rows r0..r0+RR over the first nb columns: blocks of 16V columns,
    /// then narrower ones for what is left.
    #[inline(always)]
    unsafe fn strip512<const RR: usize, const V: usize>(x: Operands<'_, ()>) {
        let (a, rsa, csa, r0, k, b, n, nb, c, start, ()) = x;
        let mut j0 = 0;
        while j0 + 16 * V <= nb {
            block512::<RR, V>(a, rsa, csa, r0, k, b, n, j0, c, start);
            j0 += 16 * V;
        }
        if V > 4 {
            while j0 + 64 <= nb {
                block512::<RR, 4>(a, rsa, csa, r0, k, b, n, j0, c, start);
                j0 += 64;
            }
        }
        if V > 2 {
            while j0 + 32 <= nb {
                block512::<RR, 2>(a, rsa, csa, r0, k, b, n, j0, c, start);
                j0 += 32;
            }
        }
        while j0 < nb {
            block512::<RR, 1>(a, rsa, csa, r0, k, b, n, j0, c, start);
            j0 += 16;
        }
    }

    #[inline(always)]
    unsafe fn tail_rows512<const RR: usize>(x: Operands<'_, __mmask16>) {
        let (a, rsa, csa, r0, k, b, n, j0, c, start, mask) = x;
        let mut acc = [_mm512_setzero_ps(); RR];
        for (rr, x) in acc.iter_mut().enumerate() {
            match start {
                Start::Zero => {}
                Start::C => *x = _mm512_maskz_loadu_ps(mask, c.add((r0 + rr) * n + j0)),
                Start::Row(b0) => *x = _mm512_maskz_loadu_ps(mask, b0.as_ptr().add(j0)),
            }
        }
        for kk in 0..k {
            let bv = _mm512_maskz_loadu_ps(mask, b.add(kk * n + j0));
            for (rr, x) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*a.add((r0 + rr) * rsa + kk * csa));
                *x = _mm512_add_ps(*x, _mm512_mul_ps(av, bv));
            }
        }
        for (rr, x) in acc.iter().enumerate() {
            _mm512_mask_storeu_ps(c.add((r0 + rr) * n + j0), mask, *x);
        }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block256<const RR: usize, const V: usize>(
        a: *const f32,
        rsa: usize,
        csa: usize,
        r0: usize,
        k: usize,
        b: *const f32,
        n: usize,
        j0: usize,
        c: *mut f32,
        start: Start<'_>,
    ) {
        let mut acc = [[_mm256_setzero_ps(); V]; RR];
        for (rr, row) in acc.iter_mut().enumerate() {
            for (v, x) in row.iter_mut().enumerate() {
                match start {
                    Start::Zero => {}
                    Start::C => *x = _mm256_loadu_ps(c.add((r0 + rr) * n + j0 + 8 * v)),
                    Start::Row(b0) => *x = _mm256_loadu_ps(b0.as_ptr().add(j0 + 8 * v)),
                }
            }
        }
        for kk in 0..k {
            let mut bv = [_mm256_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm256_loadu_ps(b.add(kk * n + j0 + 8 * v));
            }
            for (rr, row) in acc.iter_mut().enumerate() {
                let x = _mm256_set1_ps(*a.add((r0 + rr) * rsa + kk * csa));
                for (v, acc_v) in row.iter_mut().enumerate() {
                    *acc_v = _mm256_fmadd_ps(x, bv[v], *acc_v);
                }
            }
        }
        for (rr, row) in acc.iter().enumerate() {
            for (v, x) in row.iter().enumerate() {
                _mm256_storeu_ps(c.add((r0 + rr) * n + j0 + 8 * v), *x);
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn acc_avx2(
        a: &[f32],
        rsa: isize,
        csa: isize,
        m: usize,
        k: usize,
        b: &[f32],
        n: usize,
        c: &mut [f32],
        start: Start<'_>,
    ) {
        let (rsa, csa) = (rsa as usize, csa as usize);
        let (ap, bp, cp) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        let nb = n / 16 * 16;
        let m4 = m / 4 * 4;
        let mut j0 = 0;
        while j0 < nb {
            let mut r0 = 0;
            while r0 < m4 {
                block256::<4, 2>(ap, rsa, csa, r0, k, bp, n, j0, cp, start);
                r0 += 4;
            }
            j0 += 16;
        }
        // A row left over (a batch of 5 vehicles, or one) runs 64 columns
        // at a time: eight independent sums in flight instead of two, so it
        // is not bound by the latency of each fused multiply-add. Each
        // output is the same chain of FMAs in k order as in a 4-row block.
        for r0 in m4..m {
            let mut j0 = 0;
            while j0 + 64 <= nb {
                block256::<1, 8>(ap, rsa, csa, r0, k, bp, n, j0, cp, start);
                j0 += 64;
            }
            while j0 < nb {
                block256::<1, 2>(ap, rsa, csa, r0, k, bp, n, j0, cp, start);
                j0 += 16;
            }
        }
        let mut j0 = nb;
        while j0 < n {
            let w = (n - j0).min(8);
            tail256(ap, rsa, csa, m, k, bp, n, j0, w, cp, start);
            j0 += w;
        }
    }

    /// `tail512` with 8 lanes: columns j0..j0+w (w <= 8) of every row,
    /// lanes past w masked off, multiply then add in k order as the scalar
    /// fallback does.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tail256(
        a: *const f32,
        rsa: usize,
        csa: usize,
        m: usize,
        k: usize,
        b: *const f32,
        n: usize,
        j0: usize,
        w: usize,
        c: *mut f32,
        start: Start<'_>,
    ) {
        let lanes: [i32; 8] = std::array::from_fn(|l| if l < w { -1 } else { 0 });
        let mask = _mm256_loadu_si256(lanes.as_ptr() as *const __m256i);
        let mut r0 = 0;
        while r0 + 8 <= m {
            tail_rows256::<8>((a, rsa, csa, r0, k, b, n, j0, c, start, mask));
            r0 += 8;
        }
        let args = (a, rsa, csa, r0, k, b, n, j0, c, start, mask);
        rows_left!(m - r0, tail_rows256, args);
    }

    #[inline(always)]
    unsafe fn tail_rows256<const RR: usize>(x: Operands<'_, __m256i>) {
        let (a, rsa, csa, r0, k, b, n, j0, c, start, mask) = x;
        let mut acc = [_mm256_setzero_ps(); RR];
        for (rr, x) in acc.iter_mut().enumerate() {
            match start {
                Start::Zero => {}
                Start::C => *x = _mm256_maskload_ps(c.add((r0 + rr) * n + j0), mask),
                Start::Row(b0) => *x = _mm256_maskload_ps(b0.as_ptr().add(j0), mask),
            }
        }
        for kk in 0..k {
            let bv = _mm256_maskload_ps(b.add(kk * n + j0), mask);
            for (rr, x) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*a.add((r0 + rr) * rsa + kk * csa));
                *x = _mm256_add_ps(*x, _mm256_mul_ps(av, bv));
            }
        }
        for (rr, x) in acc.iter().enumerate() {
            _mm256_maskstore_ps(c.add((r0 + rr) * n + j0), mask, *x);
        }
    }
}
#[cfg(target_arch = "x86_64")]
use x86::{acc_avx2, acc_avx512};

#[cfg(test)]
mod tests {
    use super::*;

    fn naive_acc(
        a: &[f32],
        rsa: usize,
        csa: usize,
        m: usize,
        k: usize,
        b: &[f32],
        n: usize,
    ) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for r in 0..m {
            for j in 0..n {
                for kk in 0..k {
                    c[r * n + j] += a[r * rsa + kk * csa] as f64 * b[kk * n + j] as f64;
                }
            }
        }
        c
    }

    fn available() -> Vec<(&'static str, AccFn)> {
        let mut v: Vec<(&str, AccFn)> = vec![("baseline", acc_base)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                v.push(("avx2", acc_avx2));
            }
            if std::is_x86_feature_detected!("avx512f") {
                v.push(("avx512", acc_avx512));
            }
        }
        v
    }

    #[test]
    fn each_kernel_gives_the_same_bits_every_time_whatever_c_held() {
        // The determinism promise: per instruction set, output bits depend
        // only on the inputs (not on call history or what C held before).
        let val = |i: usize| ((i * 104_729 % 1009) as f32 - 504.0) / 97.0;
        let (m, k, n) = (16, 128, 64);
        let a: Vec<f32> = (0..m * k).map(val).collect();
        let b: Vec<f32> = (0..k * n).map(|i| val(i + 11)).collect();
        for (name, acc) in available() {
            let mut first = vec![0.0f32; m * n];
            unsafe { acc(&a, k as isize, 1, m, k, &b, n, &mut first, Start::Zero) };
            for fill in [0.0f32, -3.5, f32::MAX] {
                let mut c = vec![fill; m * n];
                unsafe { acc(&a, k as isize, 1, m, k, &b, n, &mut c, Start::Zero) };
                let same = c
                    .iter()
                    .zip(&first)
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "{name}: overwrite depends on what C held ({fill})");
            }
        }
    }

    #[test]
    fn outputs_do_not_depend_on_the_rows_sharing_the_call() {
        // The columns past the SIMD blocks are plain f32 sums in k order, so
        // an output does not depend on how many rows share the call: one
        // vehicle's decision is the same alone or in a batch of 250.
        let val = |i: usize| ((i * 7919 % 97) as f32 - 48.0) / 50.0;
        for (name, acc) in available() {
            for &(m, k, n) in &[
                (1, 32, 5),
                (5, 32, 5),
                (9, 17, 21),
                (4, 3, 37),
                (13, 64, 15),
                (17, 64, 5),
                (15, 64, 5),
                (3, 64, 5),
                (5, 26, 256),
                (6, 256, 128),
                (250, 128, 64),
            ] {
                let a: Vec<f32> = (0..m * k).map(val).collect();
                let b: Vec<f32> = (0..k * n).map(|i| val(i + 3)).collect();
                let mut c: Vec<f32> = (0..m * n).map(|i| val(i + 9)).collect();
                let c0 = c.clone();
                unsafe { acc(&a, k as isize, 1, m, k, &b, n, &mut c, Start::C) };
                for r in 0..m {
                    for j in n / 16 * 16..n {
                        let mut s = c0[r * n + j];
                        for kk in 0..k {
                            s += a[r * k + kk] * b[kk * n + j];
                        }
                        assert_eq!(
                            c[r * n + j].to_bits(),
                            s.to_bits(),
                            "{name} {m}x{k}x{n} ({r}, {j})"
                        );
                    }
                    let mut one = c0[r * n..(r + 1) * n].to_vec();
                    unsafe { acc(&a[r * k..], k as isize, 1, 1, k, &b, n, &mut one, Start::C) };
                    let same = (one.iter().zip(&c[r * n..(r + 1) * n]))
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(
                        same,
                        "{name} {m}x{k}x{n}: row {r} alone differs from row {r} of {m}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_start_row_gives_the_bits_of_c_filled_with_it() {
        let val = |i: usize| ((i * 7919 % 97) as f32 - 48.0) / 50.0;
        for (name, acc) in available() {
            for &(m, k, n) in &[
                (1, 26, 256),
                (9, 256, 128),
                (250, 128, 64),
                (17, 64, 5),
                (3, 7, 37),
            ] {
                let a: Vec<f32> = (0..m * k).map(val).collect();
                let b: Vec<f32> = (0..k * n).map(|i| val(i + 3)).collect();
                let row: Vec<f32> = (0..n).map(|i| val(i + 17)).collect();
                let mut filled: Vec<f32> = (0..m).flat_map(|_| row.iter().copied()).collect();
                unsafe { acc(&a, k as isize, 1, m, k, &b, n, &mut filled, Start::C) };
                let mut c = vec![f32::NAN; m * n];
                unsafe { acc(&a, k as isize, 1, m, k, &b, n, &mut c, Start::Row(&row)) };
                let same = c
                    .iter()
                    .zip(&filled)
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "{name} {m}x{k}x{n}");
            }
        }
    }

    #[test]
    fn kernels_match_naive_for_every_shape_and_isa() {
        let fns = available();
        let val = |i: usize| ((i * 7919 % 97) as f32 - 48.0) / 50.0;
        for (name, acc) in fns {
            for &(m, k, n) in &[
                (1, 1, 1),
                (5, 11, 128),
                (16, 128, 64),
                (80, 64, 32),
                (7, 32, 5),
                (3, 17, 33),
                (16, 80, 1),
            ] {
                let a: Vec<f32> = (0..m * k).map(val).collect();
                let b: Vec<f32> = (0..k * n).map(|i| val(i + 5)).collect();
                // Row-major A and transposed (column-major) A.
                for (rsa, csa, at) in [
                    (k, 1, a.clone()),
                    (
                        1,
                        m,
                        (0..m * k)
                            .map(|i| a[(i % m) * k + i / m])
                            .collect::<Vec<_>>(),
                    ),
                ] {
                    let mut c = vec![1.0f32; m * n];
                    unsafe {
                        acc(
                            &at,
                            rsa as isize,
                            csa as isize,
                            m,
                            k,
                            &b,
                            n,
                            &mut c,
                            Start::C,
                        )
                    };
                    let want = naive_acc(&a, k, 1, m, k, &b, n);
                    for (x, y) in c.iter().zip(&want) {
                        assert!(
                            (*x as f64 - (y + 1.0)).abs() < 1e-3,
                            "{name} acc {m}x{k}x{n}: {x} vs {}",
                            y + 1.0
                        );
                    }
                    // Overwrite mode ignores what C held.
                    let mut c = vec![7.0f32; m * n];
                    unsafe {
                        acc(
                            &at,
                            rsa as isize,
                            csa as isize,
                            m,
                            k,
                            &b,
                            n,
                            &mut c,
                            Start::Zero,
                        )
                    };
                    for (x, y) in c.iter().zip(&want) {
                        assert!((*x as f64 - y).abs() < 1e-3, "{name} overwrite {m}x{k}x{n}");
                    }
                }
            }
        }
    }
}
