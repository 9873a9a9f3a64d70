//! The beam search's arithmetic over many states at once: the states'
//! fields as columns side by side, so that the square roots and the sums,
//! most of the search's time when done one state after another, run as
//! vector instructions.
//!
//! Every function here computes, for each state, exactly the operations of
//! the scalar code it stands for ([`crate::core::sim::step`], the distance
//! to the slot, [`crate::core::sim::reward_from_distance`], the beam's
//! optimistic bound) in the same order. Rust never fuses a multiply and an
//! add and never re-associates, and IEEE square roots are exact, so the
//! results are the scalar code's to the bit on every instruction set
//! (tested in `beam` and `oracle`).

use crate::core::sim::{self, Vec2, VehicleState};

/// Runs `$body` compiled for the widest vector unit the CPU reports.
macro_rules! widest {
    ($(#[$doc:meta])* fn $name:ident = $body:ident($($arg:ident: $ty:ty),* $(,)?)) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub(super) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512dq,avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn wide512($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn wide256($($arg: $ty),*) {
                    $body($($arg),*)
                }
                // SAFETY: each variant runs only where the CPU reports its
                // features.
                if std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512dq")
                {
                    return unsafe { wide512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") {
                    return unsafe { wide256($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

/// States as columns: position, velocity, and the (clipped, raw) return so
/// far.
#[derive(Default, Debug, Clone)]
pub(super) struct States {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    pub r0: Vec<f64>,
    pub r1: Vec<f64>,
    /// The merge cell of each state, filled by [`expand`]: position and
    /// velocity rounded to their cells.
    pub cell: [Vec<i64>; 4],
}

impl States {
    pub fn clear(&mut self) {
        for c in self.cols_mut() {
            c.clear();
        }
    }

    pub fn push(&mut self, st: &VehicleState, ret: (f64, f64)) {
        self.x.push(st.pos.x);
        self.y.push(st.pos.y);
        self.vx.push(st.vel.x);
        self.vy.push(st.vel.y);
        self.r0.push(ret.0);
        self.r1.push(ret.1);
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn state(&self, i: usize) -> VehicleState {
        VehicleState {
            pos: Vec2::new(self.x[i], self.y[i]),
            vel: Vec2::new(self.vx[i], self.vy[i]),
        }
    }

    pub fn ret(&self, i: usize) -> (f64, f64) {
        (self.r0[i], self.r1[i])
    }

    pub fn key(&self, i: usize) -> (i64, i64, i64, i64) {
        let [a, b, c, d] = &self.cell;
        (a[i], b[i], c[i], d[i])
    }

    fn resize(&mut self, n: usize) {
        for c in self.cols_mut() {
            c.resize(n, 0.0);
        }
        for c in &mut self.cell {
            c.resize(n, 0);
        }
    }

    fn cols_mut(&mut self) -> [&mut Vec<f64>; 6] {
        [
            &mut self.x,
            &mut self.y,
            &mut self.vx,
            &mut self.vy,
            &mut self.r0,
            &mut self.r1,
        ]
    }
}

/// One sampled step of the beam's lookahead: its time ahead, the slot
/// there, the reach of any acceleration by then, and how many steps it
/// stands for.
#[derive(Clone, Copy, Debug)]
pub(super) struct Sample {
    pub tau: f64,
    pub tx: f64,
    pub ty: f64,
    pub reach: f64,
    pub w: f64,
}

/// One step of every state in `from` under each of the five accelerations
/// `acc`: `to[a]` holds the children under `acc[a]`, in `from`'s order,
/// with their returns after the step towards `target` and their merge
/// cells: position rounded to `cell.0` and velocity to `cell.1`.
pub(super) fn expand(
    from: &States,
    acc: &[Vec2; 5],
    dt: f64,
    target: Vec2,
    cell: (f64, f64),
    to: &mut [States; 5],
) {
    let n = from.len();
    for (u, out) in acc.iter().zip(to.iter_mut()) {
        out.resize(n);
        expand_one(from, *u, dt, target, cell, out);
    }
}

#[inline(always)]
fn expand_body(from: &States, u: Vec2, dt: f64, target: Vec2, cell: (f64, f64), out: &mut States) {
    let n = from.len();
    let (x, y, vx, vy) = (&from.x[..n], &from.y[..n], &from.vx[..n], &from.vy[..n]);
    let (r0, r1) = (&from.r0[..n], &from.r1[..n]);
    let States {
        x: ox,
        y: oy,
        vx: ovx,
        vy: ovy,
        r0: or0,
        r1: or1,
        cell: [cx, cy, cvx, cvy],
    } = out;
    let (ox, oy, ovx, ovy) = (&mut ox[..n], &mut oy[..n], &mut ovx[..n], &mut ovy[..n]);
    let (or0, or1) = (&mut or0[..n], &mut or1[..n]);
    let (cx, cy, cvx, cvy) = (&mut cx[..n], &mut cy[..n], &mut cvx[..n], &mut cvy[..n]);
    let (mp, mv) = cell;
    // sim::integrate: pos += vel dt + u (0.5 dt dt); vel += u dt.
    let h = 0.5 * dt * dt;
    let (hx, hy, dx, dy) = (u.x * h, u.y * h, u.x * dt, u.y * dt);
    for i in 0..n {
        let px = x[i] + (vx[i] * dt + hx);
        let py = y[i] + (vy[i] * dt + hy);
        ox[i] = px;
        oy[i] = py;
        let (wx, wy) = (vx[i] + dx, vy[i] + dy);
        ovx[i] = wx;
        ovy[i] = wy;
        cx[i] = round(px / mp);
        cy[i] = round(py / mp);
        cvx[i] = round(wx / mv);
        cvy[i] = round(wy / mv);
        let (ex, ey) = (px - target.x, py - target.y);
        let d = (ex * ex + ey * ey).sqrt();
        or0[i] = r0[i] + sim::reward_from_distance(d);
        or1[i] = r1[i] - d;
    }
}

widest! {
    /// [`expand`] for one acceleration.
    fn expand_one = expand_body(
        from: &States,
        u: Vec2,
        dt: f64,
        target: Vec2,
        cell: (f64, f64),
        out: &mut States,
    )
}

/// States per block of [`bounds`]: the block's columns stay in the
/// first-level cache across the samples.
const BLOCK: usize = 256;

/// Every state's optimistic (clipped, raw) reward over `samples` into `ub`
/// and `raw` (resized to the states' count).
pub(super) fn bounds(s: &States, samples: &[Sample], ub: &mut Vec<f64>, raw: &mut Vec<f64>) {
    let n = s.len();
    ub.clear();
    ub.resize(n, 0.0);
    raw.clear();
    raw.resize(n, 0.0);
    bounds_wide(s, samples, ub, raw);
}

#[inline(always)]
fn bounds_body(s: &States, samples: &[Sample], ub: &mut [f64], raw: &mut [f64]) {
    let n = s.len().min(ub.len()).min(raw.len());
    let mut lo = 0;
    while lo < n {
        let hi = (lo + BLOCK).min(n);
        let (px, py, vx, vy) = (&s.x[lo..hi], &s.y[lo..hi], &s.vx[lo..hi], &s.vy[lo..hi]);
        let (ub, raw) = (&mut ub[lo..hi], &mut raw[lo..hi]);
        let m = hi - lo;
        let (px, py, vx, vy) = (&px[..m], &py[..m], &vx[..m], &vy[..m]);
        let (ub, raw) = (&mut ub[..m], &mut raw[..m]);
        for smp in samples {
            for i in 0..m {
                let ex = px[i] + vx[i] * smp.tau - smp.tx;
                let ey = py[i] + vy[i] * smp.tau - smp.ty;
                let d = ((ex * ex + ey * ey).sqrt() - smp.reach).max(0.0);
                ub[i] += smp.w * sim::reward_from_distance(d);
                raw[i] -= smp.w * d;
            }
        }
        lo = hi;
    }
}

widest! {
    /// [`bounds`] on zeroed outputs.
    fn bounds_wide = bounds_body(s: &States, samples: &[Sample], ub: &mut [f64], raw: &mut [f64])
}

/// `x.round() as i64` (half away from zero, saturating), without the libm
/// call that `round` is on baseline x86-64, where it took 7.5% of the
/// search's time. Below 2^52 in magnitude `x - trunc(x)` is exact, so the result is
/// the same for every x; above, x is already an integer. Without
/// branches: which way a state's coordinate rounds is a coin toss
/// to the branch predictor, and its misses were a quarter of the search.
#[inline(always)]
pub(super) fn round(x: f64) -> i64 {
    let i = x as i64;
    let f = x - i as f64;
    i.saturating_add((f >= 0.5) as i64)
        .saturating_sub((f <= -0.5) as i64)
}

/// Distance from (qx, qy) to the diamond {|x| + |y| <= r} (r > 0), as
/// `oracle::distance_to_diamond` computes it, without its branches: which
/// side of the diamond a slot lies on changes along a lookahead, and the
/// branch predictor missed those changes.
#[inline(always)]
fn diamond(qx: f64, qy: f64, r: f64) -> f64 {
    let (x, y) = (qx.abs(), qy.abs());
    let (side_x, side_y) = (x - y >= r, y - x >= r);
    let a = if side_x { x - r } else { x };
    let b = if side_y { y - r } else { y };
    let corner = (a * a + b * b).sqrt();
    let edge = (x + y - r) * std::f64::consts::FRAC_1_SQRT_2;
    let d = if side_x || side_y { corner } else { edge };
    if x + y <= r {
        0.0
    } else {
        d
    }
}

/// What the diamond bound needs of one search state: the state, the first
/// step ahead, the step length, half of a_max, the slack added to the
/// radius, and the slot's positions from that step on.
pub(super) struct Coasting<'a> {
    pub s: &'a VehicleState,
    pub j0: usize,
    pub dt: f64,
    pub half_a: f64,
    pub slack: f64,
    pub tx: &'a [f64],
    pub ty: &'a [f64],
}

#[inline(always)]
fn diamond_body(c: &Coasting<'_>, d: &mut [f64]) {
    let n = d.len().min(c.tx.len()).min(c.ty.len());
    let (tx, ty, d) = (&c.tx[..n], &c.ty[..n], &mut d[..n]);
    let (px, py, vx, vy) = (c.s.pos.x, c.s.pos.y, c.s.vel.x, c.s.vel.y);
    let (j0, dt, half_a, slack) = (c.j0, c.dt, c.half_a, c.slack);
    for i in 0..n {
        let tau = (j0 + i) as f64 * dt;
        let (cx, cy) = (px + vx * tau, py + vy * tau);
        let r = half_a * tau * tau + slack;
        d[i] = diamond(tx[i] - cx, ty[i] - cy, r);
    }
}

widest! {
    /// For steps j0, j0 + 1, ... ahead of `c.s` (one per slot position in
    /// `c.tx`, `c.ty`): the distance from the slot to the diamond of everything any
    /// action sequence can reach from the coasting point, its radius
    /// a_max tau^2 / 2 plus `slack`.
    fn diamond_distances = diamond_body(c: &Coasting<'_>, d: &mut [f64])
}
