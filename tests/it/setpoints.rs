//! Position and velocity setpoints (what MAVSDK's offboard plugin and
//! pymavlink guided scripts send), flown by the vehicle's own loops within
//! MPC_ACC_HOR and the mission speed, in both flavours, through the
//! in-memory ground station of `swarm.rs`.

use mavlink::dialects::common::*;
use swarmgate::mav::vehicle::Mode;

use crate::swarm::*;

type T = PositionTargetTypemask;

fn ignore_all_but(keep: T) -> T {
    T::all() & !keep & !T::POSITION_TARGET_TYPEMASK_FORCE_SET
}

fn local(target: u8, mask: T, frame: MavFrame, p: [f32; 3], v: [f32; 3]) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: p[0],
        y: p[1],
        z: p[2],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        type_mask: mask,
        target_system: target,
        target_component: 1,
        coordinate_frame: frame,
        ..Default::default()
    })
}

fn pos_mask() -> T {
    ignore_all_but(
        T::POSITION_TARGET_TYPEMASK_X_IGNORE
            | T::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | T::POSITION_TARGET_TYPEMASK_Z_IGNORE,
    )
}

fn vel_mask() -> T {
    ignore_all_but(
        T::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
    )
}

/// Vehicle 1 of 2 airborne at 10 m in its setpoint mode (PX4 OFFBOARD
/// with a hold stream leading in, ArduPilot GUIDED).
fn airborne(flavour: &str) -> Gcs {
    let mut g = Gcs::new(2, flavour);
    if flavour == "px4" {
        g.px4_takeoff(1);
        g.fly(80);
    } else {
        g.launch();
    }
    let v = &g.swarm.vehicles[0];
    assert!(
        v.alt > 9.5 && v.state.vel.norm() < 0.05,
        "hover: alt {} vel {}",
        v.alt,
        v.state.vel
    );
    if flavour == "px4" {
        let here = v.state.pos;
        let hold = local(
            1,
            pos_mask(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [here.x as f32, here.y as f32, -10.0],
            [0.0; 3],
        );
        g.send(hold);
        g.ok(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }
    g
}

/// Flies `n` steps, sending `msg` before each `every` steps (0: never);
/// returns the largest speed and acceleration seen.
fn fly_with(g: &mut Gcs, msg: &MavMessage, n: usize, every: usize) -> (f64, f64) {
    let dt = g.swarm.step_us as f64 * 1e-6;
    let (mut speed, mut acc): (f64, f64) = (0.0, 0.0);
    for i in 0..n {
        if every > 0 && i % every == 0 {
            g.send(msg.clone());
        }
        let before = g.swarm.vehicles[0].state.vel;
        g.fly(1);
        let v = g.swarm.vehicles[0].state.vel;
        speed = speed.max(v.norm());
        acc = acc.max((v - before).norm() / dt);
    }
    (speed, acc)
}

#[test]
fn a_streamed_velocity_setpoint_is_reached_within_the_acceleration_limit() {
    for flavour in ["px4", "ardupilot"] {
        let mut g = airborne(flavour);
        let sp = local(
            1,
            vel_mask(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [0.0; 3],
            [3.0, -1.0, -0.5],
        );
        let alt0 = g.swarm.vehicles[0].alt;
        let (_, acc) = fly_with(&mut g, &sp, 100, 2);
        let v = &g.swarm.vehicles[0];
        assert!(
            (v.state.vel - nalgebra::Vector2::new(3.0, -1.0)).norm() < 0.01,
            "{flavour}: vel {}",
            v.state.vel
        );
        // 0.5 m/s up for 10 s.
        assert!(
            (v.alt - alt0 - 5.0).abs() < 0.2,
            "{flavour}: climbed {}",
            v.alt - alt0
        );
        let limit = v.params.value(swarmgate::mav::params::P::MPC_ACC_HOR);
        assert!(acc <= limit + 1e-6, "{flavour}: {acc} m/s² over {limit}");
        assert_eq!(
            v.mode,
            if flavour == "px4" {
                Mode::Offboard
            } else {
                Mode::Guided
            }
        );
    }
}

#[test]
fn a_position_setpoint_is_flown_to_without_overshoot_within_speed_and_acceleration() {
    for flavour in ["px4", "ardupilot"] {
        let mut g = airborne(flavour);
        let start = g.swarm.vehicles[0].state.pos;
        let goal = start + nalgebra::Vector2::new(40.0, 25.0);
        let sp = local(
            1,
            pos_mask(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [goal.x as f32, goal.y as f32, -15.0],
            [0.0; 3],
        );
        // PX4 needs the stream; ArduPilot keeps a position target sent once.
        let every = if flavour == "px4" { 2 } else { 0 };
        g.send(sp.clone());
        let mut closest = f64::INFINITY;
        let mut overshoot: f64 = 0.0;
        let (mut speed, mut acc): (f64, f64) = (0.0, 0.0);
        for _ in 0..60 {
            let (s, a) = fly_with(&mut g, &sp, 10, every);
            speed = speed.max(s);
            acc = acc.max(a);
            let d = (g.swarm.vehicles[0].state.pos - goal).norm();
            closest = closest.min(d);
            overshoot = overshoot.max(d - closest);
        }
        let v = &g.swarm.vehicles[0];
        let d = (v.state.pos - goal).norm();
        assert!(
            d < 0.05 && v.state.vel.norm() < 0.02,
            "{flavour}: {d} m off, vel {}",
            v.state.vel
        );
        assert!((v.alt - 15.0).abs() < 0.1, "{flavour}: alt {}", v.alt);
        assert!(overshoot < 0.05, "{flavour}: overshot by {overshoot} m");
        let cruise = v.params.value(swarmgate::mav::params::P::MPC_XY_CRUISE);
        let limit = v.params.value(swarmgate::mav::params::P::MPC_ACC_HOR);
        assert!(
            speed <= cruise + 1e-6 && speed > 0.9 * cruise,
            "{flavour}: top speed {speed}"
        );
        assert!(acc <= limit + 1e-6, "{flavour}: {acc} m/s² over {limit}");
        assert_eq!(v.stats.setpoint_timeouts, 0, "{flavour}");
    }
}

#[test]
#[allow(deprecated)] // pymavlink scripts still send the _INT frame numbers
fn an_ardupilot_global_position_target_holds_and_its_velocity_target_times_out() {
    let mut g = airborne("ardupilot");
    let home = g.swarm.vehicles[0].cfg.home;
    // 30 m north of home at 12 m above it, sent once (pymavlink's
    // set_position_target_global_int_send in GUIDED).
    let lat = home[0] + (30.0f64 / 6_378_137.0).to_degrees();
    let sp = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: (lat * 1e7).round() as i32,
        lon_int: (home[1] * 1e7).round() as i32,
        alt: 12.0,
        type_mask: pos_mask(),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ..Default::default()
    });
    g.send(sp);
    g.fly(500);
    let v = &g.swarm.vehicles[0];
    let want = nalgebra::Vector2::new(30.0, 0.0);
    assert!((v.state.pos - want).norm() < 0.1, "at {}", v.state.pos);
    assert!((v.alt - 12.0).abs() < 0.1);
    assert_eq!(v.stats.setpoint_timeouts, 0);
    // A velocity target sent once flies for GUID_TIMEOUT (3 s), then the
    // vehicle brakes and holds.
    let sp = local(
        1,
        vel_mask(),
        MavFrame::MAV_FRAME_LOCAL_NED,
        [0.0; 3],
        [0.0, 2.0, 0.0],
    );
    g.send(sp);
    g.fly(25);
    assert!(g.swarm.vehicles[0].state.vel.y > 1.5);
    g.fly(100);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.stats.setpoint_timeouts, 1);
    assert!(v.state.vel.norm() < 0.05, "vel {}", v.state.vel);
    assert_eq!(v.mode, Mode::Guided);
}

#[test]
fn setpoints_that_cannot_be_flown_are_counted_and_change_nothing() {
    let mut g = airborne("ardupilot");
    let before = g.swarm.vehicles[0].state;
    let refused = g.swarm.vehicles[0].stats.setpoints_refused;
    let bad = [
        // Every part ignored.
        local(
            1,
            T::all(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [5.0; 3],
            [1.0; 3],
        ),
        // A frame neither autopilot takes for a local target.
        local(
            1,
            pos_mask(),
            MavFrame::MAV_FRAME_GLOBAL,
            [5.0, 5.0, -10.0],
            [0.0; 3],
        ),
        // Not a number.
        local(
            1,
            pos_mask(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [f32::NAN, 5.0, -10.0],
            [0.0; 3],
        ),
        local(
            1,
            vel_mask(),
            MavFrame::MAV_FRAME_LOCAL_NED,
            [0.0; 3],
            [1.0, f32::INFINITY, 0.0],
        ),
    ];
    for m in &bad {
        g.send(m.clone());
    }
    g.fly(20);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.stats.setpoints_refused - refused, bad.len() as u64);
    assert!((v.state.pos - before.pos).norm() < 0.01);
    // Outside GUIDED an ArduPilot vehicle ignores even a good one.
    g.ok(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.send(local(
        1,
        vel_mask(),
        MavFrame::MAV_FRAME_LOCAL_NED,
        [0.0; 3],
        [2.0, 0.0, 0.0],
    ));
    g.fly(20);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.stats.setpoints_refused - refused, bad.len() as u64 + 1);
    assert!(v.state.vel.norm() < 0.01);
}
