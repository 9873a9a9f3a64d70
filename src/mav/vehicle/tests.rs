//! Unit tests of the vehicle's pieces (command results, modes, failsafes,
//! flight) on one vehicle with injected time: no swarm, router or socket.

use super::*;
use crate::core::formation::SetName;

const GCS: Peer = Peer {
    sysid: 255,
    compid: 190,
};

/// What a swarm hands a vehicle at one instant; one clock for all three.
fn ctx<'a>(
    lib: &'a FormationSet,
    running: &'a BTreeMap<String, u64>,
    now_us: u64,
    gcs_hb: Option<u64>,
) -> Ctx<'a> {
    Ctx {
        link_us: now_us,
        sim_us: now_us,
        clock_us: now_us,
        gcs_heartbeat_us: gcs_hb,
        library: lib,
        running,
    }
}

/// One vehicle and the clocks and library a swarm would hand it.
struct Bench {
    v: Vehicle,
    lib: FormationSet,
    running: BTreeMap<String, u64>,
    sim_us: u64,
    gcs_hb: Option<u64>,
}

impl Bench {
    fn new(flavour: Flavour) -> Bench {
        let cfg = VehicleConfig {
            flavour,
            home: [47.0, 8.0, 500.0],
            spawn: Vec2::zeros(),
            takeoff_alt: 5.0,
            mission_speed: 3.0,
            rates: BTreeMap::new(),
            formation: "figure-eight-5".into(),
            seat: Default::default(),
            dt: 0.1,
            a_max: 2.0,
            external: false,
            boot_unix_us: 0,
        };
        Bench {
            v: Vehicle::new(1, 0, cfg),
            lib: FormationSet::embedded(SetName::Test).unwrap(),
            running: BTreeMap::new(),
            sim_us: 0,
            gcs_hb: None,
        }
    }

    fn cmd(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
        self.v.run_command(
            &ctx,
            GCS,
            Command {
                command,
                p,
                int_xy: None,
            },
        )
    }

    fn mode(&mut self, m: Mode) -> MavResult {
        let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
        self.v.set_mode(&ctx, m)
    }

    /// Flies `secs` of simulation time with the agent commanding `accel`.
    fn fly(&mut self, secs: f64, accel: Vec2) {
        for _ in 0..(secs / self.v.cfg.dt).round() as usize {
            self.sim_us += (self.v.cfg.dt * 1e6) as u64;
            let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
            self.v.step(&ctx, accel);
        }
    }

    /// STATUSTEXTs sent since the last call.
    fn texts(&mut self) -> Vec<String> {
        let mut out = vec![];
        while let Some((_, m)) = self.v.poll_transmit() {
            if let MavMessage::STATUSTEXT(s) = m {
                out.push(s.text.to_str().unwrap_or("").to_string());
            }
        }
        out
    }

    fn airborne(&mut self, alt: f32) {
        assert_eq!(self.mode(Mode::Guided), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(arm(self), MavResult::MAV_RESULT_ACCEPTED);
        // ArduPilot's param7 is above home, PX4's AMSL.
        let p7 = match self.v.cfg.flavour {
            Flavour::ArduPilot => alt,
            Flavour::Px4 => alt + self.v.cfg.home[2] as f32,
        };
        let r = self.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., p7]);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        self.fly(20.0, Vec2::zeros());
        assert!((self.v.alt - alt as f64).abs() < 0.1, "alt {}", self.v.alt);
        self.texts();
    }
}

fn arm(b: &mut Bench) -> MavResult {
    b.cmd(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1., 0., 0., 0., 0., 0., 0.],
    )
}

#[test]
fn takeoff_results_follow_the_flavour() {
    use MavResult::*;
    // Disarmed: ArduPilot refuses; PX4 selects AUTO.TAKEOFF and climbs
    // once armed (QGroundControl's order: take-off, then arm).
    let mut b = Bench::new(Flavour::ArduPilot);
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 10.]);
    assert_eq!(r, MAV_RESULT_FAILED);
    let mut b = Bench::new(Flavour::Px4);
    let r = b.cmd(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [-1., 0., 0., f32::NAN, f32::NAN, f32::NAN, 508.],
    );
    assert_eq!(r, MAV_RESULT_ACCEPTED);
    assert_eq!(b.v.mode, Mode::Takeoff);
    b.fly(5.0, Vec2::zeros());
    assert_eq!(b.v.alt, 0.0, "climbed disarmed");
    assert_eq!(arm(&mut b), MAV_RESULT_ACCEPTED);
    b.fly(10.0, Vec2::zeros());
    assert!((b.v.alt - 8.0).abs() < 0.1, "{}", b.v.alt);
    assert_eq!(b.v.mode, Mode::Loiter, "AUTO.TAKEOFF ends in Hold");
    // ArduPilot takes off in GUIDED only.
    let mut b = Bench::new(Flavour::ArduPilot);
    assert_eq!(arm(&mut b), MAV_RESULT_ACCEPTED);
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 10.]);
    assert_eq!(r, MAV_RESULT_FAILED);
    assert!(b.texts().iter().any(|t| t.contains("switch to GUIDED")));
    // PX4 climbs to MIS_TAKEOFF_ALT when param7 is NaN (as MAVSDK sends it).
    let mut b = Bench::new(Flavour::Px4);
    assert_eq!(arm(&mut b), MAV_RESULT_ACCEPTED);
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    assert_eq!(r, MAV_RESULT_ACCEPTED);
    assert_eq!(b.v.mode, Mode::Takeoff);
    b.fly(10.0, Vec2::zeros());
    assert!((b.v.alt - 5.0).abs() < 0.1, "{}", b.v.alt);
    // Out of range (AMSL; home is at 500 m).
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 5000.]);
    assert_eq!(r, MAV_RESULT_DENIED);
    // PX4's param7 is AMSL, as QGroundControl sends it: 512 m is 12 m up.
    let mut b = Bench::new(Flavour::Px4);
    assert_eq!(arm(&mut b), MAV_RESULT_ACCEPTED);
    let r = b.cmd(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [-1., 0., 0., f32::NAN, f32::NAN, f32::NAN, 512.],
    );
    assert_eq!(r, MAV_RESULT_ACCEPTED);
    b.fly(20.0, Vec2::zeros());
    assert!((b.v.alt - 12.0).abs() < 0.1, "{}", b.v.alt);
    // Below home plus MIS_TAKEOFF_ALT (a height sent as if relative):
    // raised to the minimum, and said so.
    let mut b = Bench::new(Flavour::Px4);
    assert_eq!(arm(&mut b), MAV_RESULT_ACCEPTED);
    b.texts();
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 10.]);
    assert_eq!(r, MAV_RESULT_ACCEPTED);
    assert!(b
        .texts()
        .iter()
        .any(|t| t.contains("Using minimum takeoff altitude: 5.00 m")));
    b.fly(10.0, Vec2::zeros());
    assert!((b.v.alt - 5.0).abs() < 0.1, "{}", b.v.alt);
}

#[test]
fn arming_and_disarming_refusals() {
    use MavResult::*;
    let mut b = Bench::new(Flavour::ArduPilot);
    assert_eq!(b.mode(Mode::Land), MAV_RESULT_ACCEPTED);
    assert_eq!(arm(&mut b), MAV_RESULT_FAILED, "LAND is not armable");
    // Forced (param2 = 21196) arms anyway.
    let forced = b.cmd(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1., 21196., 0., 0., 0., 0., 0.],
    );
    assert_eq!(forced, MAV_RESULT_ACCEPTED);
    let nan = b.cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN; 7]);
    assert_eq!(nan, MAV_RESULT_UNSUPPORTED);
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(8.0);
    let disarm = b.cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.; 7]);
    assert_eq!(disarm, MAV_RESULT_FAILED, "no disarm in the air");
    assert!(b.v.armed);
}

#[test]
fn unknown_commands_and_bad_arguments_get_their_result_codes() {
    use MavResult::*;
    let mut b = Bench::new(Flavour::Px4);
    assert_eq!(
        b.cmd(MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, [1.; 7]),
        MAV_RESULT_UNSUPPORTED
    );
    let speed = b.cmd(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1., 50., 0., 0., 0., 0., 0.],
    );
    assert_eq!(speed, MAV_RESULT_DENIED, "50 m/s is out of range");
    let speed = b.cmd(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1., 4., 0., 0., 0., 0., 0.],
    );
    assert_eq!(speed, MAV_RESULT_ACCEPTED);
    assert_eq!(b.v.speed(), 4.0);
    let start = b.cmd(MavCmd::MAV_CMD_MISSION_START, [0.; 7]);
    assert_eq!(start, MAV_RESULT_DENIED, "no mission");
    let interval = b.cmd(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [9999., 1e5, 0., 0., 0., 0., 0.],
    );
    assert_eq!(interval, MAV_RESULT_FAILED, "no such message");
    let mode = b.cmd(MavCmd::MAV_CMD_DO_SET_MODE, [1., 99., 0., 0., 0., 0., 0.]);
    assert_eq!(mode, MAV_RESULT_TEMPORARILY_REJECTED);
}

#[test]
fn standard_modes_are_listed_reported_on_change_and_set() {
    use MavResult::*;
    for f in [Flavour::ArduPilot, Flavour::Px4] {
        let mut b = Bench::new(f);
        let all = b.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [435., 0., 0., 0., 0., 0., 0.],
        );
        assert_eq!(all, MAV_RESULT_ACCEPTED);
        let mut listed = vec![];
        while let Some((_, m)) = b.v.poll_transmit() {
            if let MavMessage::AVAILABLE_MODES(a) = m {
                listed.push(a);
            }
        }
        let n = f.available_modes().len();
        assert_eq!(listed.len(), n, "{f:?}");
        for (i, a) in listed.iter().enumerate() {
            assert_eq!((a.mode_index as usize, a.number_modes as usize), (i + 1, n));
            // Every listed custom mode is one DO_SET_MODE takes back.
            assert!(f.decode_mode(a.custom_mode, None).is_some(), "{f:?} {a:?}");
            let named = !a.mode_name.to_str().unwrap_or("").is_empty();
            let standard = a.standard_mode != MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD;
            assert!(
                named != standard,
                "a name exactly for the non-standard modes: {a:?}"
            );
        }
        // One index only; an index past the end is a bad parameter.
        assert_eq!(
            b.cmd(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [435., 2., 0., 0., 0., 0., 0.]
            ),
            MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            b.cmd(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [435., 99., 0., 0., 0., 0., 0.]
            ),
            MAV_RESULT_DENIED
        );
        b.texts();
        // POSITION_HOLD (standard mode 1) on the ground: LOITER / POSCTL.
        let hold = MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD as u32 as f32;
        assert_eq!(
            b.cmd(
                MavCmd::MAV_CMD_DO_SET_STANDARD_MODE,
                [hold, 0., 0., 0., 0., 0., 0.]
            ),
            MAV_RESULT_ACCEPTED
        );
        let want = match f {
            Flavour::ArduPilot => Mode::Loiter,
            Flavour::Px4 => Mode::Guided,
        };
        assert_eq!(b.v.mode, want);
        // ORBIT is a standard mode neither flavour has: FAILED.
        let orbit = MavStandardMode::MAV_STANDARD_MODE_ORBIT as u32 as f32;
        assert_eq!(
            b.cmd(
                MavCmd::MAV_CMD_DO_SET_STANDARD_MODE,
                [orbit, 0., 0., 0., 0., 0., 0.]
            ),
            MAV_RESULT_FAILED
        );
        // CURRENT_MODE goes out once per change, with the mode commanded.
        let ctx = ctx(&b.lib, &b.running, b.sim_us, b.gcs_hb);
        b.v.handle_timeout(&ctx);
        b.v.handle_timeout(&ctx);
        let mut current = vec![];
        while let Some((_, m)) = b.v.poll_transmit() {
            if let MavMessage::CURRENT_MODE(c) = m {
                current.push(c);
            }
        }
        assert_eq!(current.len(), 1, "{f:?}: {current:?}");
        assert_eq!(
            current[0].standard_mode,
            MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD
        );
        assert_eq!(current[0].custom_mode, f.encode_mode(want));
        assert_eq!(current[0].intended_custom_mode, f.encode_mode(want));
    }
}

#[test]
fn a_formation_that_does_not_fit_is_reported_once_not_per_request() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(6.0);
    // figure-eight-5 has 5 slots; slot 7 cannot fly it.
    b.v.params.set_internal(P::FORM_SLOT, 7.0);
    for _ in 0..50 {
        assert_eq!(b.mode(Mode::Formation), MavResult::MAV_RESULT_DENIED);
    }
    let texts = b.texts();
    let errors: Vec<_> = texts
        .iter()
        .filter(|t| t.starts_with("Formation:"))
        .collect();
    assert_eq!(errors.len(), 1, "{texts:?}");
    assert!(errors[0].contains("has 5 slots, slot 7"), "{texts:?}");
    // Fixed: accepted, and the end of the condition is said once.
    b.v.params.set_internal(P::FORM_SLOT, 2.0);
    for _ in 0..5 {
        assert_eq!(b.mode(Mode::Formation), MavResult::MAV_RESULT_ACCEPTED);
    }
    let texts = b.texts();
    let ends = texts
        .iter()
        .filter(|t| t.contains("slot available again"))
        .count();
    assert_eq!(ends, 1, "{texts:?}");
}

#[test]
fn formation_mode_needs_the_air_and_offboard_needs_setpoints() {
    use MavResult::*;
    let mut b = Bench::new(Flavour::Px4);
    assert_eq!(b.mode(Mode::Formation), MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(b.mode(Mode::Offboard), MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(b.texts().iter().any(|t| t.contains("no setpoint stream")));
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(6.0);
    assert_eq!(b.mode(Mode::Formation), MAV_RESULT_ACCEPTED);
    assert!(matches!(b.v.target, Target::Formation { .. }));
    // A formation that is not in the library is refused, not flown.
    b.v.params.set_internal(P::FORM_ID, 999.0);
    assert_eq!(b.mode(Mode::Formation), MAV_RESULT_DENIED);
}

#[test]
fn gcs_loss_failsafe_fires_once_on_the_vehicle_clock_and_clears() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.v.params.set_internal(P::FS_GCS_ENABLE, 1.0);
    b.v.params.set_internal(P::FS_GCS_TIMEOUT, 5.0);
    b.airborne(10.0);
    // Away from home, so RTL has somewhere to go.
    b.v.state.pos = Vec2::new(40.0, 0.0);
    b.gcs_hb = Some(b.sim_us);
    b.fly(4.9, Vec2::zeros());
    assert!(!b.v.gcs_failsafe, "not before FS_GCS_TIMEOUT");
    b.fly(0.3, Vec2::zeros());
    assert!(b.v.gcs_failsafe);
    assert_eq!(b.v.mode, Mode::Rtl, "FS_GCS_ENABLE 1 = RTL");
    let texts = b.texts();
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.starts_with("GCS failsafe"))
            .count(),
        1,
        "{texts:?}"
    );
    b.fly(5.0, Vec2::zeros());
    assert!(b.texts().iter().all(|t| !t.starts_with("GCS failsafe")));
    // A heartbeat clears it.
    b.gcs_hb = Some(b.sim_us);
    b.fly(0.1, Vec2::zeros());
    assert!(!b.v.gcs_failsafe);
}

/// Flies on from the moment a hold was commanded at speed `v0` north:
/// the vehicle's own braking, then the position holder (the agent's
/// tracking of its hold point, as the swarm does it). Returns the north
/// positions and velocities over 30 s.
fn after_hold(b: &mut Bench) -> (Vec<f64>, Vec<f64>) {
    let (mut xs, mut vs) = (vec![], vec![]);
    for _ in 0..300 {
        let hold = b.v.target.at(b.sim_us);
        let a = (hold - b.v.state.pos) * 1.5 - b.v.state.vel * 2.5;
        b.fly(0.1, a);
        xs.push(b.v.state.pos.x);
        vs.push(b.v.state.vel.x);
    }
    (xs, vs)
}

#[test]
fn gcs_loss_and_pilot_holds_brake_to_the_stopping_point_and_never_turn_back() {
    let v0 = 5.0;
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        for case in ["pilot hold", "GCS loss"] {
            let mut b = Bench::new(flavour);
            b.airborne(10.0);
            b.gcs_hb = Some(b.sim_us);
            // Cruising north at 5 m/s (the agent's doing), 40 m from home.
            b.v.state.pos = Vec2::new(40.0, 0.0);
            b.v.state.vel = Vec2::new(v0, 0.0);
            if case == "pilot hold" {
                assert_eq!(b.mode(Mode::Loiter), MavResult::MAV_RESULT_ACCEPTED);
            } else {
                b.v.params.set_internal(P::FS_GCS_ENABLE, 3.0);
                b.v.params.set_internal(P::FS_GCS_TIMEOUT, 1.0);
                // The agent keeps the speed until the failsafe fires.
                while !b.v.gcs_failsafe {
                    let a = (Vec2::new(v0, 0.0) - b.v.state.vel) * 10.0;
                    b.fly(0.1, a);
                }
                assert_eq!(b.v.mode, Mode::Loiter, "{flavour:?}");
            }
            let x0 = b.v.state.pos.x;
            let (xs, vs) = after_hold(&mut b);
            let f = format!("{flavour:?}, {case}");
            // Braking at a_max: v0^2 / (2 a_max) = 6.25 m, within a step.
            let stop = v0 * v0 / (2.0 * b.v.cfg.a_max);
            let peak = xs.iter().copied().fold(f64::MIN, f64::max);
            assert!(
                (peak - x0 - stop).abs() < v0 * 0.1,
                "{f}: stopped {:.2} m on",
                peak - x0
            );
            // Never turning back, and held there, damped.
            assert!(vs.iter().all(|&v| v > -0.05), "{f}: flew back");
            let low = xs
                .iter()
                .skip_while(|&&x| x < peak - 1e-9)
                .copied()
                .fold(f64::MAX, f64::min);
            assert!(
                low > peak - 0.2,
                "{f}: swung back to {low:.2} from {peak:.2} (x0 {x0:.2}, first {:.2})",
                xs[0]
            );
            assert!((xs[299] - peak).abs() < 0.2 && vs[299].abs() < 0.01, "{f}");
        }
    }
}

#[test]
fn gcs_loss_failsafe_never_fires_on_the_ground_or_when_off() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.v.params.set_internal(P::FS_GCS_ENABLE, 1.0);
    b.gcs_hb = Some(0);
    b.fly(30.0, Vec2::zeros());
    assert!(!b.v.gcs_failsafe, "on the ground");
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    b.gcs_hb = Some(b.sim_us);
    b.fly(30.0, Vec2::zeros());
    assert!(!b.v.gcs_failsafe, "FS_GCS_ENABLE = 0");
    assert_eq!(b.v.mode, Mode::Guided);
}

#[test]
fn fence_breach_picks_fence_action_and_reports_return() {
    let mut b = Bench::new(Flavour::Px4);
    b.v.params.set_internal(P::FENCE_ENABLE, 1.0);
    b.v.params.set_internal(P::FENCE_ALT_MAX, 20.0);
    b.v.params.set_internal(P::FENCE_ACTION, 2.0);
    assert_eq!(b.mode(Mode::Guided), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(arm(&mut b), MavResult::MAV_RESULT_ACCEPTED);
    // PX4's take-off altitude is AMSL: home is at 500 m.
    let r = b.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 530.]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    // 2.5 m/s up: past the 20 m ceiling after 8 s, on the step it happens.
    let mut t_breach = None;
    for k in 1..=100 {
        b.fly(0.1, Vec2::zeros());
        if b.v.fence_breach.is_some() {
            t_breach = Some(k);
            break;
        }
    }
    assert_eq!(t_breach, Some(81), "alt {}", b.v.alt);
    assert_eq!(b.v.fence_breach, Some("altitude"));
    assert_eq!(b.v.mode, Mode::Land, "FENCE_ACTION 2 = LAND");
    assert!(b
        .texts()
        .iter()
        .any(|t| t.contains("Fence breach: altitude")));
    b.fly(20.0, Vec2::zeros());
    assert_eq!(b.v.fence_breach, None);
    assert!(b.texts().iter().any(|t| t.contains("back inside")));
}

#[test]
fn the_fence_circle_is_centred_on_each_vehicles_own_home() {
    let mut b = Bench::new(Flavour::ArduPilot);
    // The end vehicle of a long spawn row: 370 m from the swarm's origin.
    let home = Vec2::new(0.0, 370.0);
    b.v.cfg.spawn = home;
    b.v.state.pos = home;
    b.v.params.set_internal(P::FENCE_ENABLE, 1.0);
    b.v.params.set_internal(P::FENCE_RADIUS, 300.0);
    b.airborne(10.0);
    assert_eq!(b.v.fence_breach, None, "no breach on take-off at home");
    // 301 m from its own home (and 69 m from the origin): a breach.
    b.v.state.pos = home + Vec2::new(0.0, -301.0);
    b.fly(0.1, Vec2::zeros());
    assert_eq!(b.v.fence_breach, Some("circle"));
}

#[test]
fn the_agent_flies_only_in_the_air_and_within_a_max() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.fly(2.0, Vec2::new(1.0, 0.0));
    assert_eq!(b.v.state.pos, Vec2::zeros(), "nothing moves on the ground");
    b.airborne(6.0);
    let start = b.v.state.pos;
    // 5 m/s^2 asked, a_max = 2 m/s^2 given: x = a t^2 / 2 from rest.
    b.fly(2.0, Vec2::new(5.0, 0.0));
    assert!(
        (b.v.state.pos.x - start.x - 4.0).abs() < 1e-9,
        "{}",
        b.v.state.pos.x
    );
    assert!((b.v.accel.x - 2.0).abs() < 1e-12);
}

/// A mission item in the local frame (x north, y east, m; z up).
fn local_item(seq: u16, command: MavCmd, n: f64, e: f64, up: f64) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        seq,
        command,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        x: (n * 1e4) as i32,
        y: (e * 1e4) as i32,
        z: -up as f32,
        autocontinue: 1,
        ..Default::default()
    }
}

impl Bench {
    /// Flies `secs` with a tracking controller standing in for the agent,
    /// returning every message the vehicle sent.
    fn fly_tracking(&mut self, secs: f64) -> Vec<MavMessage> {
        let mut sent = vec![];
        let dt = self.v.cfg.dt;
        for _ in 0..(secs / dt).round() as usize {
            let dt_us = (dt * 1e6) as u64;
            let slot = self.v.target.at(self.sim_us);
            let slot_vel = (self.v.target.at(self.sim_us + dt_us) - slot) / dt;
            let u = (slot - self.v.state.pos) * 2.0 + (slot_vel - self.v.state.vel) * 3.0;
            self.sim_us += dt_us;
            let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
            self.v.step(&ctx, u);
            while let Some((_, m)) = self.v.poll_transmit() {
                sent.push(m);
            }
        }
        sent
    }
}

#[test]
fn mission_current_follows_the_item_being_flown_towards_and_items_are_reached_in_order() {
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        let mut b = Bench::new(flavour);
        // ArduPilot: [home, take-off to 10 m, 40 m north, then 20 m east];
        // PX4 stores no home item, so its mission is the last three.
        let home = usize::from(flavour == Flavour::ArduPilot);
        let items = [
            (MavCmd::MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0),
            (MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0),
            (MavCmd::MAV_CMD_NAV_WAYPOINT, 40.0, 0.0, 10.0),
            (MavCmd::MAV_CMD_NAV_WAYPOINT, 40.0, 20.0, 10.0),
        ];
        b.v.missions.items = items[1 - home..]
            .iter()
            .enumerate()
            .map(|(k, &(c, n, e, up))| local_item(k as u16, c, n, e, up))
            .collect();
        let first = home as u16;
        let last = first + 2;
        assert_eq!(b.mode(Mode::Guided), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(arm(&mut b), MavResult::MAV_RESULT_ACCEPTED);
        let r = b.cmd(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        let mut reached = vec![];
        let mut currents = vec![b.v.missions.current];
        let mut climbing_current = None;
        let mut leg_current = None;
        let mut last_state = None;
        for _ in 0..900 {
            for m in b.fly_tracking(0.1) {
                match m {
                    MavMessage::MISSION_ITEM_REACHED(r) => reached.push(r.seq),
                    MavMessage::MISSION_CURRENT(c) => {
                        last_state = Some((c.mission_state, c.total));
                        if currents.last() != Some(&c.seq) {
                            currents.push(c.seq);
                        }
                    }
                    _ => {}
                }
            }
            let cur = b.v.missions.current;
            if b.v.alt > 1.0 && b.v.alt < 8.0 {
                climbing_current.get_or_insert(cur);
            }
            if b.v.alt > 9.5 && b.v.state.pos.x > 10.0 && b.v.state.pos.x < 30.0 {
                leg_current.get_or_insert(cur);
            }
        }
        let f = format!("{flavour:?}: reached {reached:?}, current {currents:?}");
        // Take-off, first leg, second leg: each item current while it is
        // flown towards, reached in order; the last stays current.
        let want: Vec<u16> = (first..=last).collect();
        assert_eq!(reached, want, "{f}");
        assert_eq!(currents, want, "{f}");
        assert_eq!(climbing_current, Some(first), "{f}");
        assert_eq!(leg_current, Some(first + 1), "{f}");
        assert_eq!(
            last_state,
            Some((MissionState::MISSION_STATE_COMPLETE, 3)),
            "{f}"
        );
        // A finished mission started again runs from the top.
        assert_eq!(b.mode(Mode::Guided), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(b.mode(Mode::Auto), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(b.v.missions.current, first, "{f}: restart");
        b.fly_tracking(0.2);
        assert_eq!(b.v.missions.current, first + 1, "{f}: already at altitude");
    }
}

#[test]
fn a_stopped_setpoint_stream_brakes_to_a_stop_and_holds_there() {
    use PositionTargetTypemask as T;
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        let mut b = Bench::new(flavour);
        b.airborne(10.0);
        let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: T::POSITION_TARGET_TYPEMASK_X_IGNORE
                | T::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | T::POSITION_TARGET_TYPEMASK_Z_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE
                | T::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            afx: 1.5,
            ..Default::default()
        };
        let timeout = b.v.setpoint_timeout_us() as f64 * 1e-6;
        let mut xs = vec![];
        // 2 s of 1.5 m/s^2 north, then nothing.
        for k in 0..400 {
            let c = ctx(&b.lib, &b.running, b.sim_us, b.gcs_hb);
            if k < 20 {
                b.v.on_setpoint_local(&c, &sp);
            }
            if k == 1 && flavour == Flavour::Px4 {
                assert_eq!(
                    b.v.set_mode(&c, Mode::Offboard),
                    MavResult::MAV_RESULT_ACCEPTED
                );
            }
            let a = b.v.external_setpoint(&c).unwrap_or_else(|| {
                // What holds the vehicle between setpoints: the tracking
                // controller the SITL flies external vehicles with.
                let slot = b.v.target.at(b.sim_us);
                (slot - b.v.state.pos) * 6.0 - b.v.state.vel * 8.0
            });
            b.sim_us += 100_000;
            let c = ctx(&b.lib, &b.running, b.sim_us, b.gcs_hb);
            b.v.step(&c, a);
            xs.push(b.v.state.pos.x);
        }
        let peak = xs.iter().copied().fold(f64::MIN, f64::max);
        let stop = xs.iter().position(|&x| x >= peak - 1e-9).unwrap();
        let f = format!(
            "{flavour:?}: peak {peak:.2} m at {:.1} s, end {:.2} m",
            stop as f64 * 0.1,
            xs[399]
        );
        // Accelerating for 2 s plus the timeout, then braking at a_max.
        let v_max = 1.5 * (2.0 + timeout);
        assert!(b.v.state.vel.norm() < 1e-6, "{f}");
        assert!(
            (stop as f64 * 0.1) < 2.0 + timeout + v_max / 2.0 + 0.5,
            "{f}"
        );
        // Held where it stopped: no swing back.
        assert!(xs[stop..].iter().all(|&x| x > peak - 0.05), "{f}");
        assert!(b.v.stats.setpoint_timeouts == 1, "{f}");
    }
}

mod goto;
mod yaw;
