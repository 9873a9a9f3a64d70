//! The swarm machine in flight: external setpoints (PX4 offboard, ArduPilot
//! guided), RTL and land, the GCS-loss and fence failsafes, through the
//! in-memory ground station of `swarm.rs`.

use mavlink::dialects::common::*;

use crate::swarm::*;

fn accel_setpoint(target: u8, ax: f32, ay: f32, mask: PositionTargetTypemask) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        afx: ax,
        afy: ay,
        type_mask: mask,
        target_system: target,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

fn accel_only() -> PositionTargetTypemask {
    swarmgate::mav::vehicle::accel_only_typemask()
}

fn external(flavour: &str) -> Gcs {
    let mut o = options(2, flavour);
    o.config.swarm.control = swarmgate::config::sitl::Control::External;
    Gcs::with(&o)
}

#[test]
fn px4_offboard_needs_a_setpoint_stream_and_fails_safe_when_it_stops() {
    let mut g = external("px4");
    g.px4_takeoff(1);
    g.fly(60);
    let v = &g.swarm.vehicles[0];
    assert!(
        v.alt > 9.5 && v.state.vel.norm() < 0.05,
        "hover: alt {} vel {}",
        v.alt,
        v.state.vel
    );
    // No stream yet: OFFBOARD (main mode 6) is refused.
    let a = g.command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // Stream 2 m/s^2 north at 10 Hz, then switch: accepted, and flown.
    g.send(accel_setpoint(1, 2.0, 0.0, accel_only()));
    g.ok(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    for _ in 0..20 {
        g.send(accel_setpoint(1, 2.0, 0.0, accel_only()));
        g.fly(1);
    }
    let v = &g.swarm.vehicles[0];
    assert!(
        (v.state.vel.x - 4.0).abs() < 0.3 && v.state.vel.y.abs() < 1e-9,
        "vel {}",
        v.state.vel
    );
    // A setpoint in a frame the autopilots do not take is ignored and counted.
    let mut bad = accel_setpoint(1, -2.0, 0.0, accel_only());
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = &mut bad {
        m.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
    }
    g.send(bad);
    assert_eq!(g.swarm.vehicles[0].stats.setpoints_refused, 1);
    // The stream stops: after COM_OF_LOSS_T (1 s) the vehicle leaves
    // OFFBOARD for AUTO.LOITER and stops.
    g.take();
    g.fly(15);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.mode, swarmgate::mav::vehicle::Mode::Loiter);
    assert_eq!(v.stats.setpoint_timeouts, 1);
    assert!(g.take().iter().any(|(_, m)| matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains("Setpoint timeout"))));
    g.fly(100);
    assert!(
        g.swarm.vehicles[0].state.vel.norm() < 0.3,
        "still moving: {}",
        g.swarm.vehicles[0].state.vel
    );
    // Vehicle 2 never saw a setpoint and never moved.
    assert_eq!(g.swarm.vehicles[1].state.pos, g.swarm.vehicles[1].cfg.spawn);
}

#[test]
fn ardupilot_guided_flies_setpoints_only_in_guided_and_holds_after_the_timeout() {
    let mut g = external("ardupilot");
    // Outside GUIDED, setpoints are ignored.
    g.send(accel_setpoint(1, 1.0, 1.0, accel_only()));
    assert_eq!(g.swarm.vehicles[0].stats.setpoints_refused, 1);
    g.ok(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.ok(
        1,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.ok(
        1,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    g.fly(60);
    for _ in 0..10 {
        g.send(accel_setpoint(1, 0.0, -1.5, accel_only()));
        g.fly(1);
    }
    let v = &g.swarm.vehicles[0];
    assert!((v.state.vel.y + 1.5).abs() < 0.2, "vel {}", v.state.vel);
    // GUID_TIMEOUT is 3 s: still flying the last setpoint after 2 s ...
    g.fly(20);
    assert!(g.swarm.vehicles[0].state.vel.y < -3.0);
    // ... holding (still GUIDED) after it.
    g.fly(150);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.mode, swarmgate::mav::vehicle::Mode::Guided);
    assert!(v.state.vel.norm() < 0.3, "vel {}", v.state.vel);
}

#[test]
fn rtl_flies_home_and_lands_and_land_disarms_on_touchdown() {
    let mut g = Gcs::new(2, "ardupilot");
    g.launch();
    // Fly away in the formation, then return.
    g.ok(
        0,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.fly(150);
    let away = (g.swarm.vehicles[0].state.pos - g.swarm.vehicles[0].cfg.spawn).norm();
    assert!(away > 3.0, "only {away} m from home");
    g.ok(1, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, P0);
    g.ok(2, MavCmd::MAV_CMD_NAV_LAND, P0);
    let hb = g.swarm.vehicles[0].heartbeat();
    assert!(matches!(hb, MavMessage::HEARTBEAT(h) if h.custom_mode == 6));
    g.fly(400);
    let (v1, v2) = (&g.swarm.vehicles[0], &g.swarm.vehicles[1]);
    assert!(
        (v1.state.pos - v1.cfg.spawn).norm() < 1.0,
        "RTL ended {} from home",
        (v1.state.pos - v1.cfg.spawn).norm()
    );
    for v in [v1, v2] {
        assert_eq!(
            v.mode,
            swarmgate::mav::vehicle::Mode::Land,
            "vehicle {}",
            v.sysid
        );
        assert!(
            v.alt < 0.05 && !v.armed,
            "vehicle {}: alt {} armed {}",
            v.sysid,
            v.alt,
            v.armed
        );
    }
    // Disarmed on the ground: take-off is refused until armed again.
    let a = g.command(
        1,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_FAILED);
    // Disarming in the air needs force.
    g.launch();
    let a = g.command(1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, P0);
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_FAILED);
    g.ok(
        1,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

pub fn statustexts(rx: &[(u8, MavMessage)]) -> Vec<String> {
    rx.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect()
}

#[test]
fn gcs_heartbeat_loss_triggers_the_configured_failsafe_once() {
    use swarmgate::mav::vehicle::Mode;
    let mut g = Gcs::new(2, "ardupilot");
    g.launch();
    for s in 1..=2 {
        g.set_param(s, "FS_GCS_ENABLE", 1.0); // RTL
        g.set_param(s, "FS_GCS_TIMEOUT", 2.0);
    }
    // Heartbeats once a second: no failsafe.
    for _ in 0..5 {
        g.send(gcs_heartbeat());
        g.fly(10);
    }
    assert!(g
        .swarm
        .vehicles
        .iter()
        .all(|v| !v.gcs_failsafe && v.mode == Mode::Guided));
    g.take();
    // Silence: after 2 s of vehicle time, RTL, said once.
    g.fly(5);
    assert!(g.swarm.vehicles.iter().all(|v| v.mode == Mode::Guided));
    g.fly(10);
    let texts = statustexts(&g.take());
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.starts_with("GCS failsafe"))
            .count(),
        2,
        "{texts:?}"
    );
    for v in &g.swarm.vehicles {
        // RTL; the vehicles hover over home, so RTL goes straight on to LAND.
        assert!(
            v.gcs_failsafe && matches!(v.mode, Mode::Rtl | Mode::Land),
            "{}: {:?} {} {texts:?}",
            v.sysid,
            v.mode,
            v.gcs_failsafe
        );
    }
    g.fly(20);
    assert!(statustexts(&g.take())
        .iter()
        .all(|t| !t.starts_with("GCS failsafe")));
    // The link comes back: the failsafe clears (the mode stays, as ArduPilot's).
    g.send(gcs_heartbeat());
    g.fly(1);
    assert!(g
        .swarm
        .vehicles
        .iter()
        .all(|v| !v.gcs_failsafe && v.mode == Mode::Land));
    assert!(texts.iter().any(|t| t == "Mode RTL"), "{texts:?}");
}

#[test]
fn a_fence_breach_holds_and_is_reported_in_statustext_and_sys_status() {
    use swarmgate::mav::vehicle::Mode;
    let mut g = Gcs::new(1, "ardupilot");
    g.launch();
    g.set_param(1, "FENCE_ENABLE", 1.0);
    g.set_param(1, "FENCE_RADIUS", 20.0);
    g.set_param(1, "FENCE_ACTION", 3.0); // hold
    let healthy = |g: &mut Gcs| {
        g.take();
        g.wait(1_100_000);
        g.take().into_iter().rev().find_map(|(_, m)| match m {
            MavMessage::SYS_STATUS(s) => Some((
                s.onboard_control_sensors_enabled
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE),
                s.onboard_control_sensors_health
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE),
            )),
            _ => None,
        })
    };
    assert_eq!(healthy(&mut g), Some((true, true)));
    // The formation 40 m north: the vehicle flies out through the fence.
    g.set_param(1, "FORM_ORIG_N", 40.0);
    g.ok(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.take();
    let mut texts = vec![];
    for _ in 0..300 {
        g.fly(1);
        texts.extend(statustexts(&g.take()));
        if g.swarm.vehicles[0].fence_breach.is_some() {
            break;
        }
    }
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.fence_breach, Some("circle"), "{texts:?}");
    assert_eq!(v.mode, Mode::Loiter);
    assert!(
        texts.iter().any(|t| t.starts_with("Fence breach: circle")),
        "{texts:?}"
    );
    assert_eq!(healthy(&mut g), Some((true, false)));
    // It brakes at a_max from the 9 m/s catch-up that crossed the fence at
    // 20 m and holds where it stopped, as PX4's Hold and ArduPilot's Brake
    // do: about v^2 / (2 a_max) = 20 m further out, without flying back.
    g.fly(100);
    let hold = g.swarm.vehicles[0].target.at(g.swarm.sim_us);
    assert!(hold.norm() > 25.0, "hold point {hold}");
    g.fly(300);
    let v = &g.swarm.vehicles[0];
    assert_eq!(v.mode, Mode::Loiter);
    assert!(
        v.state.vel.norm() < 0.3 && (v.state.pos - hold).norm() < 1.0,
        "held at {} vel {} (hold {hold})",
        v.state.pos,
        v.state.vel
    );
}
