//! The paper's vehicle model (section 2.1): a planar point mass driven by a
//! piecewise-constant acceleration, integrated exactly over the control
//! period, and the paper's reward (eq. 1, shifted by +1 and clipped).
//!
//! Pure functions over explicit state and one parameter struct (rapier style):
//! no I/O, no clock, no RNG. The same inputs give the same bits.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

pub type Vec2 = Vector2<f64>;

/// The paper's discrete action set A = {→, ←, ↑, ↓, □}, in the paper's order.
/// x is north and y east (NED, as MAVLink's local frame); the arrows follow the
/// paper's figure axes (→ = +x, ↑ = +y).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    PosX = 0,
    NegX = 1,
    PosY = 2,
    NegY = 3,
    Idle = 4,
}

impl Action {
    pub const COUNT: usize = 5;
    pub const ALL: [Action; 5] = [
        Action::PosX,
        Action::NegX,
        Action::PosY,
        Action::NegY,
        Action::Idle,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// Panics only on a programming error (index >= 5), never on input data:
    /// callers turn untrusted indices into actions with [`Action::try_from_index`].
    pub fn from_index(i: usize) -> Action {
        Self::ALL[i]
    }

    pub fn try_from_index(i: usize) -> Option<Action> {
        Self::ALL.get(i).copied()
    }

    /// Unit direction of the action (zero for idle).
    pub fn direction(self) -> Vec2 {
        match self {
            Action::PosX => Vec2::new(1.0, 0.0),
            Action::NegX => Vec2::new(-1.0, 0.0),
            Action::PosY => Vec2::new(0.0, 1.0),
            Action::NegY => Vec2::new(0.0, -1.0),
            Action::Idle => Vec2::zeros(),
        }
    }

    /// Acceleration commanded by the action, m/s^2.
    pub fn acceleration(self, a_max: f64) -> Vec2 {
        self.direction() * a_max
    }

    /// The action whose acceleration vector is nearest to `u`: how a
    /// continuous controller is quantised to the paper's action set.
    pub fn nearest(u: Vec2, a_max: f64) -> Action {
        let mut best = Action::Idle;
        let mut best_d = f64::INFINITY;
        for a in Self::ALL {
            let d = (u - a.acceleration(a_max)).norm_squared();
            if d < best_d {
                best_d = d;
                best = a;
            }
        }
        best
    }

    pub fn symbol(self) -> &'static str {
        match self {
            Action::PosX => "+x",
            Action::NegX => "-x",
            Action::PosY => "+y",
            Action::NegY => "-y",
            Action::Idle => "none",
        }
    }
}

/// Simulation parameters shared by every vehicle of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimParams {
    /// Control period, s. The control input is held constant over it.
    pub dt: f64,
    /// Acceleration magnitude of a discrete action and bound of a continuous one, m/s^2.
    pub a_max: f64,
    /// Control steps per episode (the paper: 400).
    pub episode_steps: usize,
    /// Half side of the square around the formation centre where vehicles
    /// start at rest, m (default 10, i.e. a 20 m square).
    pub spawn_half_width: f64,
    /// Formation time at the first step of an episode, s.
    pub start_time: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            dt: 0.1,
            a_max: 2.0,
            episode_steps: 400,
            spawn_half_width: 10.0,
            start_time: 0.0,
        }
    }
}

impl SimParams {
    /// Formation time at control step `k`.
    pub fn time_at(&self, k: usize) -> f64 {
        self.start_time + k as f64 * self.dt
    }
}

/// Position and velocity of one vehicle in the local frame (m, m/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    pub pos: Vec2,
    pub vel: Vec2,
}

impl VehicleState {
    pub fn at_rest(pos: Vec2) -> Self {
        VehicleState {
            pos,
            vel: Vec2::zeros(),
        }
    }
}

/// Clamps a continuous acceleration to the disc of radius `a_max`
/// (direction kept). Non-finite input means "no acceleration": a NaN from
/// a broken setpoint must never reach the state.
pub fn clamp_accel(u: Vec2, a_max: f64) -> Vec2 {
    if !u.x.is_finite() || !u.y.is_finite() {
        return Vec2::zeros();
    }
    let n = u.norm();
    if n > a_max {
        u * (a_max / n)
    } else {
        u
    }
}

/// Advances one vehicle by `dt` under constant acceleration `u`.
///
/// The double integrator x'' = u has the exact solution for constant u:
///   p(t+dt) = p + v dt + u dt^2 / 2,   v(t+dt) = v + u dt,
/// so there is no integration error to tune away, whatever dt is.
#[inline]
pub fn integrate(s: &mut VehicleState, u: Vec2, dt: f64) {
    s.pos += s.vel * dt + u * (0.5 * dt * dt);
    s.vel += u * dt;
}

/// One control step with a discrete action.
#[inline]
pub fn step(s: &mut VehicleState, a: Action, p: &SimParams) {
    integrate(s, a.acceleration(p.a_max), p.dt);
}

/// One control step with a continuous acceleration, clamped to `a_max`.
#[inline]
pub fn step_continuous(s: &mut VehicleState, u: Vec2, p: &SimParams) {
    integrate(s, clamp_accel(u, p.a_max), p.dt);
}

/// The paper's normalised reward: r = -|p - slot| (eq. 1), then r + 1,
/// clipped to [-1, 1] (section 4.3). At most 1 per step, so at most 400
/// per 400-step episode.
#[inline]
pub fn reward(pos: Vec2, slot: Vec2) -> f64 {
    reward_from_distance((pos - slot).norm())
}

#[inline]
pub fn reward_from_distance(d: f64) -> f64 {
    (1.0 - d).clamp(-1.0, 1.0)
}

/// The two closest points and their distance (None for fewer than two).
/// Points are swept in order of x, so a call costs n log n, not n^2; a
/// non-finite point gives a NaN distance.
pub fn closest_pair(points: &[Vec2]) -> Option<(f64, usize, usize)> {
    if points.len() < 2 {
        return None;
    }
    if let Some(i) = points
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Some((f64::NAN, i, i));
    }
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x));
    let mut best = (f64::INFINITY, 0, 1);
    for (a, &i) in order.iter().enumerate() {
        for &j in &order[a + 1..] {
            let dx = points[j].x - points[i].x;
            if dx >= best.0 {
                break;
            }
            let d = dx.hypot(points[j].y - points[i].y);
            if d < best.0 {
                best = (d, i.min(j), i.max(j));
            }
        }
    }
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_matches_closed_form_over_many_steps() {
        // Constant acceleration for n steps must equal the closed form at t = n dt.
        let p = SimParams::default();
        let u = Vec2::new(2.0, -0.5);
        let mut s = VehicleState {
            pos: Vec2::new(1.0, 2.0),
            vel: Vec2::new(-0.3, 0.7),
        };
        let s0 = s;
        let n = 400;
        for _ in 0..n {
            integrate(&mut s, u, p.dt);
        }
        let t = n as f64 * p.dt;
        let pos = s0.pos + s0.vel * t + u * (0.5 * t * t);
        let vel = s0.vel + u * t;
        assert!((s.pos - pos).norm() < 1e-9, "{:?} vs {:?}", s.pos, pos);
        assert!((s.vel - vel).norm() < 1e-12);
    }

    #[test]
    fn integrator_piecewise_constant_matches_hand_computation() {
        // +x for one step from rest, then idle for one step, dt = 0.1, a = 2:
        // after step 1: x = 0.5*2*0.01 = 0.01, v = 0.2; after step 2: x = 0.03, v = 0.2.
        let p = SimParams::default();
        let mut s = VehicleState::at_rest(Vec2::zeros());
        step(&mut s, Action::PosX, &p);
        assert!((s.pos.x - 0.01).abs() < 1e-15 && (s.vel.x - 0.2).abs() < 1e-15);
        step(&mut s, Action::Idle, &p);
        assert!((s.pos.x - 0.03).abs() < 1e-15 && (s.vel.x - 0.2).abs() < 1e-15);
        assert_eq!(s.pos.y, 0.0);
    }

    #[test]
    fn reward_hand_values() {
        let o = Vec2::zeros();
        assert_eq!(reward(o, o), 1.0);
        assert!((reward(o, Vec2::new(0.3, 0.4)) - 0.5).abs() < 1e-15); // d = 0.5
        assert_eq!(reward(o, Vec2::new(3.0, 4.0)), -1.0); // 1 - 5 clipped
        assert!((reward(o, Vec2::new(1.5, 0.0)) + 0.5).abs() < 1e-15);
        assert_eq!(reward(o, Vec2::new(2.0, 0.0)), -1.0);
    }

    #[test]
    fn clamp_keeps_direction_and_rejects_nan() {
        let u = clamp_accel(Vec2::new(3.0, 4.0), 2.0);
        assert!((u.norm() - 2.0).abs() < 1e-12);
        assert!((u.x / u.y - 0.75).abs() < 1e-12);
        assert_eq!(clamp_accel(Vec2::new(0.5, 0.5), 2.0), Vec2::new(0.5, 0.5));
        assert_eq!(clamp_accel(Vec2::new(f64::NAN, 1.0), 2.0), Vec2::zeros());
        assert_eq!(
            clamp_accel(Vec2::new(f64::INFINITY, 1.0), 2.0),
            Vec2::zeros()
        );
    }

    #[test]
    fn closest_pair_matches_all_pairs() {
        let pts: Vec<Vec2> = (0..40)
            .map(|i| {
                let t = i as f64;
                Vec2::new((t * 1.7).sin() * 9.0, (t * 0.9).cos() * 7.0)
            })
            .collect();
        let (d, i, j) = closest_pair(&pts).unwrap();
        let mut want = f64::INFINITY;
        for a in 0..pts.len() {
            for b in a + 1..pts.len() {
                want = want.min((pts[a] - pts[b]).norm());
            }
        }
        assert!((d - want).abs() < 1e-12 && ((pts[i] - pts[j]).norm() - d).abs() < 1e-12);
        assert!(closest_pair(&pts[..1]).is_none());
        assert!(closest_pair(&[Vec2::zeros(), Vec2::new(f64::NAN, 0.0)])
            .unwrap()
            .0
            .is_nan());
    }

    #[test]
    fn nearest_quantisation() {
        assert_eq!(Action::nearest(Vec2::new(1.9, 0.2), 2.0), Action::PosX);
        assert_eq!(Action::nearest(Vec2::new(0.1, -3.0), 2.0), Action::NegY);
        assert_eq!(Action::nearest(Vec2::new(0.5, 0.5), 2.0), Action::Idle);
        for a in Action::ALL {
            assert_eq!(Action::from_index(a.index()), a);
        }
        assert_eq!(Action::try_from_index(5), None);
    }
}
