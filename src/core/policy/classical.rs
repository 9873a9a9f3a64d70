//! A classical tracking controller quantised to the paper's action set:
//! u = a_slot + kp (p_slot - p) + kd (v_slot - v), then the action whose
//! acceleration is nearest to u. It is what a control engineer would try
//! first; the learned agent should beat it.

use serde::{Deserialize, Serialize};

use super::{Policy, VehicleView};
use crate::core::sim::{Action, Vec2};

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

impl Policy for Classical {
    fn act(&mut self, v: &VehicleView<'_>) -> Action {
        Action::nearest(self.command(v), v.params.a_max)
    }
}
