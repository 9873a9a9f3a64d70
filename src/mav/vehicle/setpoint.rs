//! External setpoints (PX4 offboard, ArduPilot guided): the position,
//! velocity or acceleration a SET_POSITION_TARGET_LOCAL_NED or
//! SET_POSITION_TARGET_GLOBAL_INT asks for, by its type_mask, and the
//! freshness rules that end a stream.
//!
//! Accelerations are flown as given (what `swarmgate agent` sends).
//! Velocities and positions are flown by the vehicle's own loops, as an
//! autopilot's position controller flies them: a velocity is reached at up
//! to MPC_ACC_HOR; a position is approached on ArduPilot's square-root
//! curve (linear gain near the target, a constant deceleration of
//! MPC_ACC_HOR before it) at up to the mission speed, plus the velocity
//! the setpoint carries as feed-forward.

use super::*;

/// Position loop gain near the target, 1/s.
const POS_GAIN: f64 = 1.0;

/// What an external setpoint asks for horizontally.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetpointKind {
    Accel(Vec2),
    Velocity(Vec2),
    /// A position (local NED, m) with a velocity feed-forward (zero when
    /// the mask ignores velocity).
    Position {
        pos: Vec2,
        vel: Vec2,
    },
}

/// An external setpoint.
#[derive(Debug, Clone, Copy)]
pub struct Setpoint {
    pub kind: SetpointKind,
    /// Climb rate asked for (m/s up), when the mask carries vz and not z.
    pub climb: Option<f64>,
    /// Simulation time it arrived: the failsafe runs on the vehicle's own
    /// clock, as an autopilot's does, so it means the same at any speed-up.
    pub at_us: u64,
}

/// One SET_POSITION_TARGET_* in local terms: position (north, east, m
/// from the swarm's home; height above home), velocity NED, acceleration,
/// each None where the mask ignores it.
pub(super) struct Asked {
    pub pos: Option<Vec2>,
    pub alt: Option<f64>,
    pub vel: Option<Vec2>,
    pub vz: Option<f64>,
    pub acc: Option<Vec2>,
    /// Heading (rad) and turn rate (rad/s), and whether the frame is a
    /// body frame (ArduPilot reads the heading relative there).
    pub yaw: Option<f64>,
    pub yaw_rate: Option<f64>,
    pub body: bool,
    pub time_boot_ms: u32,
}

/// Which of heading and turn rate the type_mask uses.
fn used_yaw(mask: PositionTargetTypemask) -> [bool; 2] {
    use PositionTargetTypemask as T;
    [
        !mask.contains(T::POSITION_TARGET_TYPEMASK_YAW_IGNORE),
        !mask.contains(T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE),
    ]
}

/// Which parts of a setpoint the type_mask uses: horizontal position,
/// z, horizontal velocity, vz, horizontal acceleration.
fn used(mask: PositionTargetTypemask) -> [bool; 5] {
    use PositionTargetTypemask as T;
    let off = |b: PositionTargetTypemask| !mask.intersects(b);
    [
        off(T::POSITION_TARGET_TYPEMASK_X_IGNORE | T::POSITION_TARGET_TYPEMASK_Y_IGNORE),
        off(T::POSITION_TARGET_TYPEMASK_Z_IGNORE),
        off(T::POSITION_TARGET_TYPEMASK_VX_IGNORE | T::POSITION_TARGET_TYPEMASK_VY_IGNORE),
        off(T::POSITION_TARGET_TYPEMASK_VZ_IGNORE),
        off(T::POSITION_TARGET_TYPEMASK_AX_IGNORE | T::POSITION_TARGET_TYPEMASK_AY_IGNORE),
    ]
}

/// ArduPilot's square-root controller: the speed that closes `d` metres
/// with gain `k` near the target and deceleration `a` before it.
fn sqrt_speed(d: f64, k: f64, a: f64) -> f64 {
    let linear = a / (k * k);
    if d <= linear {
        k * d
    } else {
        (2.0 * a * (d - 0.5 * linear)).sqrt()
    }
}

impl Vehicle {
    /// Seconds without a setpoint before the failsafe (PX4 COM_OF_LOSS_T,
    /// ArduPilot GUID_TIMEOUT).
    pub(super) fn setpoint_timeout_us(&self) -> Micros {
        let s = match self.cfg.flavour {
            Flavour::Px4 => self.params.value(P::COM_OF_LOSS_T),
            Flavour::ArduPilot => self.params.value(P::GUID_TIMEOUT),
        };
        (s.max(0.05) * 1e6) as Micros
    }

    pub(super) fn setpoint_fresh(&self, sim_us: u64) -> bool {
        self.setpoint
            .is_some_and(|s| sim_us.saturating_sub(s.at_us) <= self.setpoint_timeout_us())
    }

    /// The mode in which setpoints are flown.
    pub(super) fn setpoint_mode(&self) -> bool {
        match self.cfg.flavour {
            Flavour::Px4 => self.mode == Mode::Offboard,
            Flavour::ArduPilot => self.mode == Mode::Guided,
        }
    }

    /// The acceleration to fly this step, if a setpoint is in force. A
    /// stream that stopped trips the failsafe once: PX4 falls back to
    /// AUTO.LOITER, ArduPilot holds position in GUIDED. ArduPilot keeps a
    /// position target without a stream (only its velocity and
    /// acceleration targets time out).
    pub fn external_setpoint(&mut self, ctx: &Ctx<'_>) -> Option<Vec2> {
        if !(self.setpoint_mode() && self.agent_active()) {
            return None;
        }
        let sp = self.setpoint?;
        let standing = self.cfg.flavour == Flavour::ArduPilot
            && matches!(sp.kind, SetpointKind::Position { .. });
        if standing || self.setpoint_fresh(ctx.sim_us) {
            self.braking = false;
            if let Some(c) = sp.climb {
                self.alt_target = (self.alt + c * self.cfg.dt).max(0.0);
            }
            return Some(self.setpoint_accel(sp.kind));
        }
        self.setpoint = None;
        self.stats.setpoint_timeouts += 1;
        self.statustext(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Setpoint timeout: holding position",
        );
        match self.cfg.flavour {
            Flavour::Px4 => {
                self.set_mode(ctx, Mode::Loiter);
            }
            Flavour::ArduPilot => self.brake_and_hold(),
        }
        None
    }

    /// The vehicle's own position and velocity loops.
    fn setpoint_accel(&self, kind: SetpointKind) -> Vec2 {
        let a = self.params.value(P::MPC_ACC_HOR).max(0.1);
        let vel_loop = |v_sp: Vec2| {
            let u = (v_sp - self.state.vel) / self.cfg.dt;
            if u.norm() > a {
                u * (a / u.norm())
            } else {
                u
            }
        };
        match kind {
            SetpointKind::Accel(u) => u,
            SetpointKind::Velocity(v) => vel_loop(v),
            SetpointKind::Position { pos, vel } => {
                let e = pos - self.state.pos;
                let d = e.norm();
                let v = if d > 1e-9 {
                    e * (sqrt_speed(d, POS_GAIN, a).min(self.speed()) / d)
                } else {
                    Vec2::zeros()
                };
                vel_loop(v + vel)
            }
        }
    }

    pub(super) fn on_setpoint_local(
        &mut self,
        ctx: &Ctx<'_>,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) {
        use MavFrame::*;
        let [p, z, v, vz, acc] = used(m.type_mask);
        let [yaw_on, rate_on] = used_yaw(m.type_mask);
        // Body axes turn with the heading ATTITUDE reports.
        let yaw = self.yaw;
        let (c, s) = (yaw.cos(), yaw.sin());
        let body =
            |x: f32, y: f32| Vec2::new(c * x as f64 - s * y as f64, s * x as f64 + c * y as f64);
        let ned = |x: f32, y: f32| Vec2::new(x as f64, y as f64);
        let in_body = matches!(
            m.coordinate_frame,
            MAV_FRAME_BODY_NED | MAV_FRAME_BODY_OFFSET_NED
        );
        let pos = match m.coordinate_frame {
            MAV_FRAME_LOCAL_NED => ned(m.x, m.y),
            MAV_FRAME_LOCAL_OFFSET_NED => self.state.pos + ned(m.x, m.y),
            _ if in_body => self.state.pos + body(m.x, m.y),
            _ => {
                self.stats.setpoints_refused += 1;
                return;
            }
        };
        let v2 = |x: f32, y: f32| if in_body { body(x, y) } else { ned(x, y) };
        let alt = match m.coordinate_frame {
            MAV_FRAME_LOCAL_NED => -(m.z as f64),
            _ => self.alt - m.z as f64,
        };
        let asked = Asked {
            pos: p.then_some(pos),
            alt: z.then_some(alt),
            vel: v.then(|| v2(m.vx, m.vy)),
            vz: vz.then_some(m.vz as f64),
            acc: acc.then(|| v2(m.afx, m.afy)),
            yaw: yaw_on.then_some(m.yaw as f64),
            yaw_rate: rate_on.then_some(m.yaw_rate as f64),
            body: in_body,
            time_boot_ms: m.time_boot_ms,
        };
        self.on_setpoint(ctx, asked);
    }

    pub(super) fn on_setpoint_global(
        &mut self,
        ctx: &Ctx<'_>,
        m: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
    ) {
        use MavFrame::*;
        let [p, z, v, vz, acc] = used(m.type_mask);
        let [yaw_on, rate_on] = used_yaw(m.type_mask);
        let home_alt = match m.coordinate_frame {
            MAV_FRAME_GLOBAL | MAV_FRAME_GLOBAL_INT => self.cfg.home[2],
            // Flat terrain at home's height: above terrain is above home.
            MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => 0.0,
            _ => {
                self.stats.setpoints_refused += 1;
                return;
            }
        };
        let (lat, lon) = (m.lat_int as f64 * 1e-7, m.lon_int as f64 * 1e-7);
        let on_globe = (-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon);
        if p && !on_globe {
            self.stats.setpoints_refused += 1;
            return;
        }
        let asked = Asked {
            pos: p.then(|| self.geo.to_local(lat, lon)),
            alt: z.then_some(m.alt as f64 - home_alt),
            vel: v.then(|| Vec2::new(m.vx as f64, m.vy as f64)),
            vz: vz.then_some(m.vz as f64),
            acc: acc.then(|| Vec2::new(m.afx as f64, m.afy as f64)),
            yaw: yaw_on.then_some(m.yaw as f64),
            yaw_rate: rate_on.then_some(m.yaw_rate as f64),
            body: false,
            time_boot_ms: m.time_boot_ms,
        };
        self.on_setpoint(ctx, asked);
    }

    /// Stores a setpoint: a position (with its velocity as feed-forward)
    /// over a velocity over an acceleration, as both autopilots rank them.
    fn on_setpoint(&mut self, ctx: &Ctx<'_>, m: Asked) {
        let kind = match (m.pos, m.vel, m.acc) {
            (Some(pos), vel, _) => Some(SetpointKind::Position {
                pos,
                vel: vel.unwrap_or_else(Vec2::zeros),
            }),
            (None, Some(v), _) => Some(SetpointKind::Velocity(v)),
            (None, None, Some(a)) => Some(SetpointKind::Accel(a)),
            (None, None, None) => None,
        };
        let finite = |v: Option<Vec2>| v.is_none_or(|v| v.x.is_finite() && v.y.is_finite());
        let finite = finite(m.pos)
            && finite(m.vel)
            && finite(m.acc)
            && m.alt.is_none_or(f64::is_finite)
            && m.vz.is_none_or(f64::is_finite)
            && m.yaw.is_none_or(f64::is_finite)
            && m.yaw_rate.is_none_or(f64::is_finite);
        // ArduPilot takes setpoints only in GUIDED; PX4 takes them in any
        // mode (the stream must run before OFFBOARD is entered).
        let mode_ok = self.cfg.flavour == Flavour::Px4 || self.mode == Mode::Guided;
        let Some(kind) = kind.filter(|_| finite && mode_ok) else {
            self.stats.setpoints_refused += 1;
            return;
        };
        self.stats.setpoints += 1;
        if let Some(&(_, sent)) = self.lpn_sent.iter().rev().find(|e| e.0 == m.time_boot_ms) {
            if self.setpoint_latency_us.len() < 100_000 {
                self.setpoint_latency_us
                    .push(ctx.link_us.saturating_sub(sent).min(u32::MAX as u64) as u32);
            }
        }
        if let Some(alt) = m.alt {
            self.alt_target = alt.max(0.0);
        }
        self.setpoint_yaw(m.yaw, m.yaw_rate, m.body);
        self.setpoint = Some(Setpoint {
            kind,
            climb: if m.alt.is_none() {
                m.vz.map(|vz| -vz)
            } else {
                None
            },
            at_us: ctx.sim_us,
        });
    }
}
