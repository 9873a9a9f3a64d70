//! A classical tracking controller quantised to the paper's action set:
//! u = a_slot + kp (p_slot - p) + kd (v_slot - v), then the action whose
//! acceleration is nearest to u. It is what a control engineer would try
//! first; the learned agent should beat it.

use serde::{Deserialize, Serialize};

use super::{Policy, VehicleView};
use crate::core::sim::{Action, Vec2, VehicleState};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassicalGains {
    /// Position gain, 1/s^2.
    pub kp: f64,
    /// Velocity gain, 1/s.
    pub kd: f64,
}

impl Default for ClassicalGains {
    /// Chosen by a grid search on the training set only
    /// (scripts/tune-classical.sh: kp 0.5..16, kd 1..16, 10 seeds each).
    /// Returns plateau around kd = 1.3 kp for kp 6..12; (6, 8) is inside it.
    /// Such high gains look odd for a continuous controller; quantised to
    /// bang-bang actions they mostly set the switching line.
    fn default() -> Self {
        ClassicalGains { kp: 6.0, kd: 8.0 }
    }
}

pub struct Classical {
    pub gains: ClassicalGains,
}

impl Classical {
    pub fn new(gains: ClassicalGains) -> Self {
        Classical { gains }
    }

    /// The continuous command before quantisation (used by tests and by the
    /// gateway, which may send it unquantised).
    pub fn command(&self, v: &VehicleView<'_>) -> Vec2 {
        let (p, vel) = (v.track.pos(v.slot, v.k), v.track.vel(v.slot, v.k));
        v.track.acc(v.slot, v.k)
            + (p - v.state.pos) * self.gains.kp
            + (vel - v.state.vel) * self.gains.kd
    }
}

/// A slot's position, velocity and acceleration at one instant.
#[derive(Debug, Clone, Copy)]
pub struct SlotMotion {
    pub pos: Vec2,
    pub vel: Vec2,
    pub acc: Vec2,
}

impl ClassicalGains {
    /// The command that brings a vehicle back to a slot from any distance:
    /// a square-root controller, as autopilots fly to a far position
    /// (ArduPilot's `sqrt_controller`). Within `brake (kd / kp)^2` m of the
    /// slot it is the tracking law above; farther out it closes at most at
    /// `max_closing` m/s, and never faster than it can stop from at
    /// `brake` m/s^2. The plain law asks a closing speed of kp / kd times
    /// the distance (225 m/s at 300 m): a vehicle then runs at full
    /// acceleration, cannot brake in time and swings past its slot, again
    /// and again.
    pub fn approach(
        &self,
        slot: SlotMotion,
        s: &VehicleState,
        brake: f64,
        max_closing: f64,
    ) -> Vec2 {
        let e = slot.pos - s.pos;
        let d = e.norm();
        let k = self.kp / self.kd;
        let linear = brake / (k * k);
        // The cap never cuts into the linear part: the law stays continuous.
        let closing = if d <= linear {
            k * d
        } else {
            (2.0 * brake * (d - linear / 2.0))
                .sqrt()
                .min(max_closing.max(k * linear))
        };
        let toward = if d > 1e-9 { e / d } else { Vec2::zeros() };
        let want = slot.vel + toward * closing;
        slot.acc + (want - s.vel) * self.kd
    }
}

impl Policy for Classical {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        Action::nearest(self.command(v), v.params.a_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sim::{step, SimParams};

    /// Flies one vehicle from rest at `from` after a slot circling the
    /// origin at 3.5 m/s (r = 20 m), with the quantised `law`; the
    /// distances to the slot, one per step.
    fn fly(from: Vec2, secs: f64, law: impl Fn(SlotMotion, &VehicleState) -> Vec2) -> Vec<f64> {
        let p = SimParams::default();
        let (r, w) = (20.0, 3.5 / 20.0);
        let slot = |t: f64| SlotMotion {
            pos: Vec2::new(r * (w * t).cos(), r * (w * t).sin()),
            vel: Vec2::new(-r * w * (w * t).sin(), r * w * (w * t).cos()),
            acc: Vec2::new(-r * w * w * (w * t).cos(), -r * w * w * (w * t).sin()),
        };
        let mut s = VehicleState::at_rest(from);
        (0..(secs / p.dt) as usize)
            .map(|k| {
                let m = slot(k as f64 * p.dt);
                let a = Action::nearest(law(m, &s), p.a_max);
                let d = (m.pos - s.pos).norm();
                step(&mut s, a, &p);
                d
            })
            .collect()
    }

    #[test]
    fn near_its_slot_the_approach_is_the_tracking_law() {
        let g = ClassicalGains::default();
        let s = VehicleState {
            pos: Vec2::new(0.4, -0.3),
            vel: Vec2::new(0.2, 0.1),
        };
        let slot = SlotMotion {
            pos: Vec2::new(1.0, 0.5),
            vel: Vec2::new(1.0, 0.0),
            acc: Vec2::new(0.0, 0.3),
        };
        let plain = slot.acc + (slot.pos - s.pos) * g.kp + (slot.vel - s.vel) * g.kd;
        assert!((g.approach(slot, &s, 1.0, 12.0) - plain).norm() < 1e-9);
    }

    #[test]
    fn from_hundreds_of_metres_the_approach_arrives_once_where_the_plain_law_swings_past() {
        let g = ClassicalGains::default();
        let from = Vec2::new(-300.0, 120.0);
        let approach = fly(from, 120.0, |m, s| g.approach(m, s, 1.0, 12.0));
        let arrived = approach
            .iter()
            .position(|&d| d < 3.0)
            .expect("never arrived");
        // Straight in at 12 m/s, with speeding up and braking: under a minute.
        assert!(arrived < 600, "arrived after {arrived} steps");
        let after = approach[arrived..].iter().cloned().fold(0.0, f64::max);
        assert!(after < 3.0, "swung {after:.1} m off after arriving");
        // The plain law, from the same place, arrives and swings far past.
        let plain = fly(from, 120.0, |m, s| {
            m.acc + (m.pos - s.pos) * g.kp + (m.vel - s.vel) * g.kd
        });
        let first = plain.iter().position(|&d| d < 3.0).unwrap_or(plain.len());
        let swing = plain[first..].iter().cloned().fold(0.0, f64::max);
        assert!(swing > 10.0, "the plain law swung only {swing:.1} m");
    }
}
