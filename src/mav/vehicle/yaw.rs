//! Heading. The point mass the agents fly has no attitude, so yaw changes
//! nothing in the flight; but ground stations draw it, scripts turn the
//! vehicle (ArduPilot's MAV_CMD_CONDITION_YAW, PX4's reposition heading,
//! the yaw fields of a setpoint) and body-frame setpoints turn with it.
//! It follows the autopilots' automatic yaw: the nose points where the
//! vehicle goes (ArduCopter's WP_YAW_BEHAVIOR 2, PX4's MPC_YAW_MODE 0)
//! until a command fixes it, at up to the flavour's slew rate.

use super::*;

/// What the heading does from step to step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawMode {
    /// Face the direction of travel when moving, hold it otherwise.
    Course,
    /// Hold the present heading (PX4 offboard without a yaw).
    Hold,
    /// Turn `left` radians more (signed, clockwise positive) at `rate`
    /// rad/s, then hold: ArduCopter's fixed yaw.
    Turn { left: f64, rate: f64 },
    /// Turn the shorter way to this heading at the slew rate, then hold it.
    To(f64),
    /// Turn at this rate (rad/s, clockwise positive), up to the slew rate.
    Rate(f64),
}

/// `a` wrapped to (-pi, pi].
pub(super) fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a.rem_euclid(t);
    if w > std::f64::consts::PI {
        w - t
    } else {
        w
    }
}

impl Vehicle {
    /// The fastest the heading turns, rad/s: ArduCopter's ATC_SLEW_YAW
    /// (60 deg/s), PX4's MPC_YAWRAUTO_MAX (45 deg/s).
    pub(super) fn yaw_slew(&self) -> f64 {
        match self.cfg.flavour {
            Flavour::ArduPilot => 60f64.to_radians(),
            Flavour::Px4 => 45f64.to_radians(),
        }
    }

    /// Turns the heading by one control period of `dt` s. A vehicle on
    /// the ground does not turn.
    pub(super) fn step_yaw(&mut self, dt: f64) {
        if !self.in_air() {
            return;
        }
        let max = self.yaw_slew() * dt;
        let toward = |from: f64, to: f64| from + wrap_pi(to - from).clamp(-max, max);
        self.yaw = match self.yaw_mode {
            YawMode::Course => match self.course() {
                Some(c) => toward(self.yaw, c),
                None => self.yaw,
            },
            YawMode::Hold => self.yaw,
            YawMode::Turn { left, rate } => {
                let step = left.clamp(-rate * dt, rate * dt);
                self.yaw_mode = YawMode::Turn {
                    left: left - step,
                    rate,
                };
                self.yaw + step
            }
            YawMode::To(t) => toward(self.yaw, t),
            YawMode::Rate(r) => self.yaw + r.clamp(-max / dt, max / dt) * dt,
        };
        self.yaw = wrap_pi(self.yaw);
    }

    /// ArduCopter's MAV_CMD_CONDITION_YAW (as `set_fixed_yaw`): param1 the
    /// angle in degrees (0 to 360), param2 the rate in deg/s (0 or more
    /// than the slew rate: the slew rate), param3 the direction (-1
    /// counter-clockwise; for an absolute angle 0 is the shorter way),
    /// param4 1 for an angle relative to the heading, 0 absolute. Taken in
    /// every mode, as ArduCopter does (the modes that fly themselves obey
    /// it; here every mode does).
    pub(super) fn cmd_condition_yaw(&mut self, p: [f32; 4]) -> MavResult {
        let [angle, rate, dir, rel] = p.map(f64::from);
        if !((0.0..=360.0).contains(&angle) && (rel == 0.0 || rel == 1.0)) {
            return MavResult::MAV_RESULT_FAILED;
        }
        let dir = dir as i8;
        let left = if rel == 1.0 {
            angle.to_radians() * if dir >= 0 { 1.0 } else { -1.0 }
        } else {
            let d = wrap_pi(angle.to_radians() - self.yaw);
            if dir < 0 && d > 0.0 {
                d - std::f64::consts::TAU
            } else if dir > 0 && d < 0.0 {
                d + std::f64::consts::TAU
            } else {
                d
            }
        };
        let slew = self.yaw_slew();
        let rate = if rate > 0.0 {
            rate.to_radians().min(slew)
        } else {
            slew
        };
        self.yaw_mode = YawMode::Turn { left, rate };
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The heading a setpoint asks for: its yaw (relative to the heading
    /// in the body frames on ArduPilot), else its yaw rate; without
    /// either ArduPilot goes back to its automatic yaw and PX4 holds.
    pub(super) fn setpoint_yaw(&mut self, yaw: Option<f64>, rate: Option<f64>, body: bool) {
        let ardupilot = self.cfg.flavour == Flavour::ArduPilot;
        self.yaw_mode = match (yaw, rate) {
            (Some(y), _) if body && ardupilot => YawMode::To(wrap_pi(self.yaw + y)),
            (Some(y), _) => YawMode::To(wrap_pi(y)),
            (None, Some(r)) => YawMode::Rate(r),
            (None, None) if ardupilot => YawMode::Course,
            (None, None) => YawMode::Hold,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapping_keeps_the_half_open_circle() {
        use std::f64::consts::PI;
        for (a, w) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (1.5 * PI, -0.5 * PI),
            (-0.25, -0.25),
        ] {
            assert!((wrap_pi(a) - w).abs() < 1e-12, "{a} -> {}", wrap_pi(a));
        }
    }
}
