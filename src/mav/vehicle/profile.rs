//! A mission path as a vehicle can fly it, the way autopilots fly
//! waypoints: a polyline at a constant speed asks for an infinite
//! acceleration at every corner and at the start, which no vehicle gives,
//! so the slot would run away from it there. Instead the slot starts (but
//! for a speed change in flight, entered at the speed it had) and ends at
//! rest, speeds up and slows down at a limited acceleration
//! (ArduPilot's WPNAV_ACCEL, PX4's MPC_ACC_HOR), and goes round each corner
//! on a circular arc that passes within a tolerance of the waypoint
//! (WPNAV_RADIUS, NAV_ACC_RAD), at the speed whose centripetal acceleration
//! is that same limit; a reversal, or a tolerance of 0, stops at the corner.
//! On straight legs long enough it flies the mission speed. So every
//! acceleration the slot asks for stays within the limit: with the limit
//! within what the vehicle can give in every direction the slot is
//! feasible, and the agent can stay on it.

use crate::core::sim::Vec2;

/// The slot's path and its motion along it.
#[derive(Debug, Clone, PartialEq)]
pub struct PathProfile {
    /// The first point (the whole path when it has one).
    start: Vec2,
    pieces: Vec<Piece>,
    phases: Vec<Phase>,
    /// Arc length at each input point: the corner's arc midpoint (the
    /// path's closest point to it), or the point itself.
    item_s: Vec<f64>,
    length: f64,
    duration: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    Line {
        a: Vec2,
        u: Vec2,
    },
    /// Centre, radius, start angle and turn direction (+1 counter-clockwise
    /// in the x-y plane).
    Arc {
        c: Vec2,
        r: f64,
        phi0: f64,
        dir: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    s0: f64,
    len: f64,
    shape: Shape,
}

/// Constant acceleration from time `t0`, arc length `s0` and speed `v0`
/// for `dur` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Phase {
    t0: f64,
    s0: f64,
    v0: f64,
    acc: f64,
    dur: f64,
}

/// Where the path's speed is capped: the start and end (0), a corner's arc
/// (flown at one speed from end to end) or a corner without one (0 for a
/// stop; the cruise speed when the legs are in line).
struct Node {
    cap: f64,
    /// Arc length of the arc flown at this node (0 for none).
    arc: f64,
}

impl PathProfile {
    /// The profile of the polyline `points` at cruise `speed` (m/s), with
    /// `accel` (m/s^2) the most the slot asks for and corners within
    /// `tolerance` (m) of their waypoint.
    pub fn new(points: &[Vec2], speed: f64, accel: f64, tolerance: f64) -> PathProfile {
        PathProfile::moving(points, 0.0, speed, accel, tolerance)
    }

    /// The same profile entered at speed `v0` (m/s) along the first leg
    /// rather than from rest: a speed change in flight goes on from the
    /// slot's present motion, as the autopilots blend it. The slot slows
    /// to the cruise speed at the limit when it is faster; when the path is
    /// too short to stop from `v0` at the limit, it starts slower.
    pub fn moving(points: &[Vec2], v0: f64, speed: f64, accel: f64, tolerance: f64) -> PathProfile {
        let v = if speed.is_finite() {
            speed.max(1e-3)
        } else {
            1.0
        };
        let a = if accel.is_finite() {
            accel.max(1e-3)
        } else {
            1.0
        };
        let tol = if tolerance.is_finite() {
            tolerance.max(0.0)
        } else {
            0.0
        };
        // Repeated points add nothing to the geometry; each still gets its
        // arc length.
        let mut pts: Vec<Vec2> = Vec::with_capacity(points.len());
        let mut of_input = Vec::with_capacity(points.len());
        for p in points {
            if pts.last().is_none_or(|q: &Vec2| (p - q).norm() > 1e-9) {
                pts.push(*p);
            }
            of_input.push(pts.len() - 1);
        }
        let mut pieces = Vec::new();
        let entry = if v0.is_finite() { v0.max(0.0) } else { 0.0 };
        let mut nodes = vec![Node {
            cap: entry,
            arc: 0.0,
        }];
        let mut lines = Vec::new();
        let mut point_s = vec![0.0; pts.len()];
        let mut s = 0.0;
        let mut cursor = pts.first().copied().unwrap_or_else(Vec2::zeros);
        for j in 1..pts.len() {
            let p = pts[j];
            if j + 1 == pts.len() {
                lines.push(line_to(p, &mut s, &mut pieces, &mut cursor));
                point_s[j] = s;
                nodes.push(Node { cap: 0.0, arc: 0.0 });
                break;
            }
            let (l_in, l_out) = ((p - pts[j - 1]).norm(), (pts[j + 1] - p).norm());
            let (u_in, u_out) = ((p - pts[j - 1]) / l_in, (pts[j + 1] - p) / l_out);
            let turn = u_in.dot(&u_out).clamp(-1.0, 1.0).acos();
            let half = turn / 2.0;
            // A corner cut by e = r (1/cos(half) - 1) stays within the
            // tolerance; no wider than the cruise speed needs, and its
            // tangent points no further out than half of either leg.
            let cut = 1.0 / half.cos() - 1.0;
            let mut r = if cut > 0.0 { tol / cut } else { f64::INFINITY };
            r = r.min(v * v / a);
            let mut d = r * half.tan();
            let d_max = 0.5 * l_in.min(l_out);
            if d > d_max {
                d = d_max;
                r = d / half.tan();
            }
            if turn < 1e-9 {
                lines.push(line_to(p, &mut s, &mut pieces, &mut cursor));
                point_s[j] = s;
                nodes.push(Node { cap: v, arc: 0.0 });
            } else if !(r.is_finite() && r > 1e-6 && d > 1e-9) {
                lines.push(line_to(p, &mut s, &mut pieces, &mut cursor));
                point_s[j] = s;
                nodes.push(Node { cap: 0.0, arc: 0.0 });
            } else {
                let start = p - u_in * d;
                lines.push(line_to(start, &mut s, &mut pieces, &mut cursor));
                let dir = if u_in.x * u_out.y - u_in.y * u_out.x >= 0.0 {
                    1.0
                } else {
                    -1.0
                };
                let normal = Vec2::new(-u_in.y, u_in.x) * dir;
                let c = start + normal * r;
                let phi0 = (start.y - c.y).atan2(start.x - c.x);
                let arc = r * turn;
                pieces.push(Piece {
                    s0: s,
                    len: arc,
                    shape: Shape::Arc { c, r, phi0, dir },
                });
                point_s[j] = s + arc / 2.0;
                s += arc;
                cursor = p + u_out * d;
                nodes.push(Node {
                    cap: v.min((a * r).sqrt()),
                    arc,
                });
            }
        }
        let item_s = of_input.iter().map(|&k| point_s[k]).collect();
        let phases = motion(&nodes, &lines, v, a);
        let duration = phases.last().map_or(0.0, |p| p.t0 + p.dur);
        PathProfile {
            start: pts.first().copied().unwrap_or_else(Vec2::zeros),
            pieces,
            phases,
            item_s,
            length: s,
            duration,
        }
    }

    /// Seconds from the start to the end, at rest.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The path's length, m.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Arc length at each input point.
    pub fn item_s(&self) -> &[f64] {
        &self.item_s
    }

    /// Arc length flown `t` seconds after the start.
    pub fn s_at(&self, t: f64) -> f64 {
        if t.is_nan() || t <= 0.0 {
            return 0.0;
        }
        if t >= self.duration {
            return self.length;
        }
        let k = self.phases.partition_point(|p| p.t0 <= t).saturating_sub(1);
        let Some(p) = self.phases.get(k) else {
            return 0.0;
        };
        let tau = (t - p.t0).clamp(0.0, p.dur);
        (p.s0 + p.v0 * tau + 0.5 * p.acc * tau * tau).clamp(0.0, self.length)
    }

    /// Speed along the path `t` seconds after the start, m/s.
    pub fn speed_at(&self, t: f64) -> f64 {
        if t.is_nan() || t < 0.0 || t >= self.duration {
            return 0.0;
        }
        let k = self.phases.partition_point(|p| p.t0 <= t).saturating_sub(1);
        self.phases.get(k).map_or(0.0, |p| {
            (p.v0 + p.acc * (t - p.t0).clamp(0.0, p.dur)).max(0.0)
        })
    }

    /// The point at arc length `s`.
    pub fn pos_at_s(&self, s: f64) -> Vec2 {
        let k = self.pieces.partition_point(|p| p.s0 <= s).saturating_sub(1);
        let Some(p) = self.pieces.get(k) else {
            return self.start;
        };
        let ds = (s - p.s0).clamp(0.0, p.len);
        match p.shape {
            Shape::Line { a, u } => a + u * ds,
            Shape::Arc { c, r, phi0, dir } => {
                let phi = phi0 + dir * ds / r;
                c + Vec2::new(phi.cos(), phi.sin()) * r
            }
        }
    }

    /// The slot `t` seconds after the start.
    pub fn at(&self, t: f64) -> Vec2 {
        self.pos_at_s(self.s_at(t))
    }
}

/// A straight piece from `cursor` to `to` (none when they are one point);
/// moves the cursor and the arc length on and returns the length.
fn line_to(to: Vec2, s: &mut f64, pieces: &mut Vec<Piece>, cursor: &mut Vec2) -> f64 {
    let len = (to - *cursor).norm();
    if len > 1e-12 {
        pieces.push(Piece {
            s0: *s,
            len,
            shape: Shape::Line {
                a: *cursor,
                u: (to - *cursor) / len,
            },
        });
    }
    *s += len;
    *cursor = to;
    len
}

/// The motion along the path: every node at the highest speed its cap and
/// the acceleration limit allow both ways (a forward and a backward pass),
/// each leg between two nodes a trapezoid (speed up, cruise, slow down),
/// each arc at its node's speed.
fn motion(nodes: &[Node], lines: &[f64], v: f64, a: f64) -> Vec<Phase> {
    let mut w: Vec<f64> = nodes.iter().map(|n| n.cap).collect();
    for i in 0..lines.len() {
        w[i + 1] = w[i + 1].min((w[i] * w[i] + 2.0 * a * lines[i]).sqrt());
    }
    for i in (0..lines.len()).rev() {
        w[i] = w[i].min((w[i + 1] * w[i + 1] + 2.0 * a * lines[i]).sqrt());
    }
    let mut phases = Vec::new();
    let (mut t, mut s) = (0.0, 0.0);
    let mut push = |v0: f64, acc: f64, dur: f64, len: f64, t: &mut f64, s: &mut f64| {
        if dur > 0.0 && dur.is_finite() {
            phases.push(Phase {
                t0: *t,
                s0: *s,
                v0,
                acc,
                dur,
            });
            *t += dur;
        }
        *s += len;
    };
    for (i, &len) in lines.iter().enumerate() {
        let (mut va, vb) = (w[i], w[i + 1]);
        // Only an entry faster than the cruise speed: slow to it first.
        let mut len = len;
        if va > v {
            let slow = ((va * va - v * v) / (2.0 * a)).clamp(0.0, len);
            push(va, -a, (va - v) / a, slow, &mut t, &mut s);
            len -= slow;
            va = v;
        }
        let peak = v
            .min(((2.0 * a * len + va * va + vb * vb) / 2.0).sqrt())
            .max(va.max(vb));
        let up = ((peak * peak - va * va) / (2.0 * a)).clamp(0.0, len);
        let down = ((peak * peak - vb * vb) / (2.0 * a)).clamp(0.0, len - up);
        let cruise = (len - up - down).max(0.0);
        push(va, a, (peak - va) / a, up, &mut t, &mut s);
        if peak > 0.0 {
            push(peak, 0.0, cruise / peak, cruise, &mut t, &mut s);
        }
        push(peak, -a, (peak - vb) / a, down, &mut t, &mut s);
        let arc = nodes[i + 1].arc;
        if arc > 0.0 {
            let speed = w[i + 1].max(1e-3);
            push(speed, 0.0, arc / speed, arc, &mut t, &mut s);
        }
    }
    phases
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    /// The slot's acceleration, speed and distance from the polyline,
    /// sampled every `dt`: (largest acceleration, largest speed, largest
    /// distance from the nearest waypoint at the closest pass).
    fn sampled(p: &PathProfile, dt: f64) -> (f64, f64, Vec<Vec2>) {
        let n = (p.duration() / dt).ceil() as usize + 2;
        let xs: Vec<Vec2> = (0..=n).map(|k| p.at(k as f64 * dt)).collect();
        let (mut amax, mut vmax) = (0.0f64, 0.0f64);
        for k in 1..xs.len() - 1 {
            let acc = (xs[k + 1] - xs[k] * 2.0 + xs[k - 1]) / (dt * dt);
            amax = amax.max(acc.norm());
            vmax = vmax.max((xs[k + 1] - xs[k]).norm() / dt);
        }
        (amax, vmax, xs)
    }

    fn closest(xs: &[Vec2], q: Vec2) -> f64 {
        xs.iter()
            .map(|x| (x - q).norm())
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_square_is_flown_within_the_limits_and_the_tolerance() {
        let pts = [v(0., 0.), v(60., 0.), v(60., 60.), v(0., 60.), v(0., 0.)];
        for (speed, accel, tol) in [(4.5, 1.0, 1.0), (2.0, 1.0, 1.0), (8.0, 2.0, 3.0)] {
            let p = PathProfile::new(&pts, speed, accel, tol);
            let (amax, vmax, xs) = sampled(&p, 0.01);
            // Finite differences of a piecewise-constant acceleration
            // overshoot by a little at the joins.
            assert!(amax <= accel * 1.05, "{amax} > {accel}");
            assert!(vmax <= speed + 1e-6, "{vmax} > {speed}");
            assert!(
                vmax > speed * 0.99,
                "legs long enough reach {speed}: {vmax}"
            );
            for q in &pts {
                let e = closest(&xs, *q);
                assert!(e <= tol + 1e-3, "{q:?}: {e} > {tol}");
            }
            assert_eq!(p.at(0.0), pts[0]);
            assert!((p.at(p.duration()) - pts[4]).norm() < 1e-9);
            assert!((p.at(p.duration() + 100.0) - pts[4]).norm() < 1e-9);
            // Items at rising arc lengths, the first at 0 and the last at the end.
            let s = p.item_s();
            assert_eq!(s[0], 0.0);
            assert!(s.windows(2).all(|w| w[0] < w[1]), "{s:?}");
            assert!((s[4] - p.length()).abs() < 1e-9);
        }
    }

    #[test]
    fn the_motion_is_continuous_and_never_goes_back() {
        let pts = [
            v(0., 0.),
            v(25., 10.),
            v(0., 20.),
            v(25., 30.),
            v(0., 40.),
            v(30., 60.),
        ];
        let p = PathProfile::new(&pts, 4.5, 1.0, 1.0);
        let mut last = -1.0;
        let mut prev = p.at(0.0);
        for k in 0..=((p.duration() + 1.0) * 1000.0) as usize {
            let t = k as f64 * 1e-3;
            let s = p.s_at(t);
            assert!(s >= last - 1e-12, "s went back at {t}: {s} < {last}");
            last = s;
            let x = p.at(t);
            assert!((x - prev).norm() <= 4.5e-3 + 1e-9, "a jump at {t}");
            prev = x;
        }
        assert!((last - p.length()).abs() < 1e-9);
    }

    #[test]
    fn a_reversal_and_a_zero_tolerance_stop_at_the_waypoint() {
        let back = [v(0., 0.), v(20., 0.), v(0., 0.)];
        let p = PathProfile::new(&back, 4.0, 1.0, 2.0);
        let (amax, _, xs) = sampled(&p, 0.01);
        assert!(amax <= 1.05);
        assert!(closest(&xs, v(20., 0.)) < 1e-4, "it turns at the waypoint");
        let square = [v(0., 0.), v(10., 0.), v(10., 10.)];
        let p = PathProfile::new(&square, 3.0, 1.0, 0.0);
        let (amax, _, xs) = sampled(&p, 0.01);
        assert!(amax <= 1.05);
        // At rest there: the nearest sample 10 ms apart is within a^2 tau^2 / 2.
        assert!(closest(&xs, v(10., 0.)) < 1e-4);
        // Stopping at the corner: each 10 m leg from rest to rest, 4.5 m
        // up to 3 m/s (3 s), 1 m at it, 4.5 m down (3 s).
        let leg = 2.0 * 3.0 / 1.0 + (10.0 - 9.0) / 3.0;
        assert!((p.duration() - 2.0 * leg).abs() < 1e-9, "{}", p.duration());
    }

    #[test]
    fn a_profile_entered_moving_goes_on_at_that_speed_and_ends_at_rest() {
        let pts = [v(0.0, 0.0), v(100.0, 0.0)];
        for (v0, cruise) in [(5.0, 2.0), (1.0, 4.0), (3.0, 3.0)] {
            let p = PathProfile::moving(&pts, v0, cruise, 1.0, 2.0);
            assert!((p.speed_at(0.0) - v0).abs() < 1e-9, "enters at {v0}");
            let dt = 0.01;
            let mut last = p.speed_at(0.0);
            for k in 1..(p.duration() / dt) as usize {
                let sp = p.speed_at(k as f64 * dt);
                assert!((sp - last).abs() <= 1.0 * dt + 1e-9, "a jump at {k}");
                last = sp;
            }
            assert!((p.speed_at(p.duration() / 2.0) - cruise).abs() < 1e-9);
            assert!((p.at(p.duration()) - pts[1]).norm() < 1e-9);
            assert_eq!(p.speed_at(p.duration()), 0.0);
        }
        // Too short to stop from 10 m/s at 1 m/s^2: it starts as fast as
        // still stops at the end.
        let p = PathProfile::moving(&[v(0.0, 0.0), v(8.0, 0.0)], 10.0, 12.0, 1.0, 0.0);
        assert!((p.speed_at(0.0) - 4.0).abs() < 1e-9, "{}", p.speed_at(0.0));
        assert!((p.at(p.duration()) - v(8.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn degenerate_paths_are_safe() {
        let one = PathProfile::new(&[v(3., 4.)], 2.0, 1.0, 1.0);
        assert_eq!(one.at(10.0), v(3., 4.));
        assert_eq!(one.item_s(), &[0.0]);
        let twice = PathProfile::new(
            &[v(0., 0.), v(0., 0.), v(10., 0.), v(10., 0.)],
            2.0,
            1.0,
            1.0,
        );
        assert_eq!(twice.item_s(), &[0.0, 0.0, 10.0, 10.0]);
        assert!((twice.at(1e6) - v(10., 0.)).norm() < 1e-9);
        let line = PathProfile::new(&[v(0., 0.), v(5., 0.), v(10., 0.)], 2.0, 1.0, 1.0);
        // In line: no stop in the middle (from rest to 2 m/s in 2 m, cruise, stop).
        assert!((line.duration() - (2.0 + 6.0 / 2.0 + 2.0)).abs() < 1e-9);
        let bad = PathProfile::new(&[v(0., 0.), v(10., 0.)], f64::NAN, -1.0, f64::NAN);
        assert!(bad.duration().is_finite() && bad.at(1e9) == v(10., 0.));
    }
}
