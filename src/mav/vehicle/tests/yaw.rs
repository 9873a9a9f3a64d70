//! Heading: ArduCopter's CONDITION_YAW, PX4's reposition heading, the yaw
//! fields of setpoints, the automatic yaw and what the telemetry reports.

use super::*;
use std::f64::consts::PI;

fn deg(b: &Bench) -> f64 {
    b.v.yaw.to_degrees().rem_euclid(360.0)
}

fn yaw(b: &mut Bench, p: [f32; 4]) -> MavResult {
    b.cmd(
        MavCmd::MAV_CMD_CONDITION_YAW,
        [p[0], p[1], p[2], p[3], 0., 0., 0.],
    )
}

/// Sends one setpoint and flies one control period on it.
fn setpoint(b: &mut Bench, frame: MavFrame, mask: u16, vel: (f32, f32), yaw: f32, rate: f32) {
    let ctx = ctx(&b.lib, &b.running, b.sim_us, b.gcs_hb);
    b.v.on_setpoint_local(
        &ctx,
        &SET_POSITION_TARGET_LOCAL_NED_DATA {
            coordinate_frame: frame,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            vx: vel.0,
            vy: vel.1,
            yaw,
            yaw_rate: rate,
            ..Default::default()
        },
    );
    let a = b.v.external_setpoint(&ctx).unwrap_or_else(Vec2::zeros);
    b.fly(0.1, a);
}

/// Velocity only (position, acceleration ignored), with or without the
/// heading and the turn rate.
const VEL: u16 = 0b0000_1101_1100_0111;
const VEL_YAW: u16 = 0b0000_1001_1100_0111;
const VEL_RATE: u16 = 0b0000_0101_1100_0111;

#[test]
fn condition_yaw_turns_at_its_rate_either_way_and_holds() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    assert_eq!(
        yaw(&mut b, [90., 30., 0., 0.]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.fly(1.0, Vec2::zeros());
    assert!((deg(&b) - 30.0).abs() < 0.5, "{}", deg(&b));
    b.fly(5.0, Vec2::zeros());
    assert!((deg(&b) - 90.0).abs() < 1e-6, "{}", deg(&b));
    // The telemetry reports it.
    match b.v.message(30, b.sim_us) {
        Some(MavMessage::ATTITUDE(a)) => assert!((a.yaw as f64 - PI / 2.0).abs() < 1e-5),
        m => panic!("{m:?}"),
    }
    match b.v.message(33, b.sim_us) {
        Some(MavMessage::GLOBAL_POSITION_INT(g)) => assert_eq!(g.hdg, 9000),
        m => panic!("{m:?}"),
    }
    match b.v.message(74, b.sim_us) {
        Some(MavMessage::VFR_HUD(h)) => assert_eq!(h.heading, 90),
        m => panic!("{m:?}"),
    }
    // 45 relative, counter-clockwise, at the default (slew) rate.
    assert_eq!(
        yaw(&mut b, [45., 0., -1., 1.]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.fly(0.5, Vec2::zeros());
    assert!((deg(&b) - 60.0).abs() < 0.5, "60 deg/s: {}", deg(&b));
    b.fly(2.0, Vec2::zeros());
    assert!((deg(&b) - 45.0).abs() < 1e-6, "{}", deg(&b));
    // Absolute 0 clockwise goes the long way round, through 180.
    assert_eq!(
        yaw(&mut b, [0., 60., 1., 0.]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.fly(2.0, Vec2::zeros());
    assert!((deg(&b) - 165.0).abs() < 0.5, "{}", deg(&b));
    b.fly(5.0, Vec2::zeros());
    assert!(deg(&b) < 1e-6 || deg(&b) > 360.0 - 1e-6, "{}", deg(&b));
    // Out of range: FAILED, as ArduCopter answers, and nothing turns.
    let before = b.v.yaw;
    assert_eq!(
        yaw(&mut b, [400., 0., 0., 0.]),
        MavResult::MAV_RESULT_FAILED
    );
    assert_eq!(yaw(&mut b, [10., 0., 0., 2.]), MavResult::MAV_RESULT_FAILED);
    assert_eq!(
        yaw(&mut b, [f32::NAN, 0., 0., 0.]),
        MavResult::MAV_RESULT_FAILED
    );
    b.fly(1.0, Vec2::zeros());
    assert_eq!(b.v.yaw, before);
    // PX4 turns by a reposition's heading and does not know the command.
    let mut p = Bench::new(Flavour::Px4);
    p.airborne(10.0);
    assert_eq!(
        yaw(&mut p, [90., 0., 0., 0.]),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
}

#[test]
fn the_nose_follows_the_course_until_a_heading_is_set_and_a_mode_change_frees_it() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    assert!(deg(&b).abs() < 1e-9);
    // East at 2 m/s: the nose turns east at the slew rate.
    for _ in 0..30 {
        setpoint(&mut b, MavFrame::MAV_FRAME_LOCAL_NED, VEL, (0., 2.), 0., 0.);
    }
    assert!((deg(&b) - 90.0).abs() < 1e-6, "{}", deg(&b));
    // Forward in the body frame is now east.
    let p0 = b.v.state.pos;
    for _ in 0..20 {
        setpoint(&mut b, MavFrame::MAV_FRAME_BODY_NED, VEL, (2., 0.), 0., 0.);
    }
    let d = b.v.state.pos - p0;
    assert!(d.y > 3.0 && d.x.abs() < 0.05, "{d:?}");
    // A heading in the setpoint: flying east, facing north.
    for _ in 0..30 {
        setpoint(
            &mut b,
            MavFrame::MAV_FRAME_LOCAL_NED,
            VEL_YAW,
            (0., 2.),
            0.,
            0.,
        );
    }
    assert!(deg(&b) < 1e-6 || deg(&b) > 360.0 - 1e-6, "{}", deg(&b));
    // A turn rate: 20 deg/s for a second.
    for _ in 0..10 {
        setpoint(
            &mut b,
            MavFrame::MAV_FRAME_LOCAL_NED,
            VEL_RATE,
            (0., 2.),
            0.,
            -0.35,
        );
    }
    assert!(
        (deg(&b) - (360.0 - 0.35f64.to_degrees())).abs() < 0.01,
        "{}",
        deg(&b)
    );
    // A mode change brings back the automatic yaw.
    assert_eq!(b.mode(Mode::Loiter), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(b.v.yaw_mode, super::super::yaw::YawMode::Course);
}

#[test]
fn px4_turns_to_a_repositions_heading_and_keeps_its_destination() {
    let mut b = Bench::new(Flavour::Px4);
    b.airborne(10.0);
    assert_eq!(b.mode(Mode::Loiter), MavResult::MAV_RESULT_ACCEPTED);
    let here = b.v.state.pos;
    let ctx = ctx(&b.lib, &b.running, b.sim_us, b.gcs_hb);
    // QGroundControl's "Change heading": no position, no height, a heading
    // (in radians, as PX4's navigator reads it and MAVSDK sends it).
    let r = b.v.run_command(
        &ctx,
        GCS,
        Command {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            p: [
                -1.0,
                1.0,
                0.0,
                (PI / 2.0) as f32,
                f32::NAN,
                f32::NAN,
                f32::NAN,
            ],
            int_xy: None,
        },
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    b.fly(1.0, Vec2::zeros());
    assert!((deg(&b) - 45.0).abs() < 0.5, "45 deg/s: {}", deg(&b));
    b.fly(2.0, Vec2::zeros());
    assert!((deg(&b) - 90.0).abs() < 1e-5, "{}", deg(&b));
    assert!((b.v.target.at(b.sim_us) - here).norm() < 1e-6);
}
