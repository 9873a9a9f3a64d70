//! Command results per flavour: every refusal the vehicles make carries the
//! code ArduCopter or PX4 sends for it (the README's "Command results").

// GET_MESSAGE_INTERVAL is deprecated, and still what clients send.
#![allow(deprecated)]

use mavlink::dialects::common::*;

use crate::swarm::*;

/// Every refusal the vehicles make, with the code each autopilot sends for
/// it (the README's "Command results" table, read from ArduCopter's and
/// PX4's sources).
#[test]
fn each_refusal_carries_the_code_its_autopilot_sends() {
    use MavCmd::*;
    use MavResult::*;
    const NAN7: [f32; 7] = [f32::NAN; 7];
    let at = |p1: f32, p2: f32| [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0];
    let takeoff = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0];
    // (what, command, params, ArduPilot, PX4), all on a disarmed vehicle
    // on the ground with no mission
    let cases: [(&str, MavCmd, [f32; 7], MavResult, MavResult); 11] = [
        (
            // PX4 only selects AUTO.TAKEOFF; it climbs once armed.
            "take-off disarmed",
            MAV_CMD_NAV_TAKEOFF,
            takeoff,
            MAV_RESULT_FAILED,
            MAV_RESULT_ACCEPTED,
        ),
        (
            "arm param1 2",
            MAV_CMD_COMPONENT_ARM_DISARM,
            at(2.0, 0.0),
            MAV_RESULT_UNSUPPORTED,
            MAV_RESULT_UNSUPPORTED,
        ),
        (
            "unknown mode",
            MAV_CMD_DO_SET_MODE,
            at(1.0, 99.0),
            MAV_RESULT_FAILED,
            MAV_RESULT_TEMPORARILY_REJECTED,
        ),
        (
            "mode not a number",
            MAV_CMD_DO_SET_MODE,
            NAN7,
            MAV_RESULT_DENIED,
            MAV_RESULT_DENIED,
        ),
        (
            "mission start, no mission",
            MAV_CMD_MISSION_START,
            at(0.0, 0.0),
            MAV_RESULT_FAILED,
            MAV_RESULT_DENIED,
        ),
        (
            "no such mission item",
            MAV_CMD_DO_SET_MISSION_CURRENT,
            at(7.0, 0.0),
            MAV_RESULT_FAILED,
            MAV_RESULT_FAILED,
        ),
        (
            "speed 0",
            MAV_CMD_DO_CHANGE_SPEED,
            at(1.0, 0.0),
            MAV_RESULT_DENIED,
            MAV_RESULT_DENIED,
        ),
        (
            "interval of an unknown message",
            MAV_CMD_SET_MESSAGE_INTERVAL,
            at(9999.0, 1e6),
            MAV_RESULT_FAILED,
            MAV_RESULT_FAILED,
        ),
        (
            "request an unknown message",
            MAV_CMD_REQUEST_MESSAGE,
            at(9999.0, 0.0),
            MAV_RESULT_FAILED,
            MAV_RESULT_DENIED,
        ),
        (
            "ask the interval of an unknown message",
            MAV_CMD_GET_MESSAGE_INTERVAL,
            at(9999.0, 0.0),
            MAV_RESULT_FAILED,
            MAV_RESULT_ACCEPTED,
        ),
        (
            // PX4's commander answers by the flags alone; ArduPilot reads
            // bit 0 and refuses on the ground.
            "reposition with a flag other than change-mode",
            MAV_CMD_DO_REPOSITION,
            [-1.0, 3.0, 0.0, f32::NAN, 47.0, 8.0, 520.0],
            MAV_RESULT_FAILED,
            MAV_RESULT_UNSUPPORTED,
        ),
    ];
    for (flavour, pick) in [("ardupilot", 0), ("px4", 1)] {
        let mut g = Gcs::new(1, flavour);
        for (what, cmd, p, ap, px4) in cases {
            let want = if pick == 0 { ap } else { px4 };
            let a = g.command(1, cmd, p);
            assert!(
                a.len() == 1 && a[0].1.command == cmd && a[0].1.result == want,
                "{flavour}, {what}: {:?}, want {want:?}",
                a.iter().map(|x| x.1.result).collect::<Vec<_>>()
            );
        }
    }
}

/// Mode changes, arming and mission starts refused or obeyed per flavour.
#[test]
fn mode_arming_and_mission_start_codes_follow_the_flavour() {
    use MavCmd::*;
    use MavResult::*;
    let at = |p1: f32, p2: f32| [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0];
    for (flavour, pick) in [("ardupilot", 0), ("px4", 1)] {
        let mut g = Gcs::new(1, flavour);
        // LAND and RTL change mode while disarmed on both autopilots.
        g.ok(1, MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]);
        g.ok(1, MAV_CMD_NAV_LAND, [0.0; 7]);
        // Arming where arming is not allowed (LAND): FAILED / TEMPORARILY_REJECTED.
        let a = g.command(1, MAV_CMD_COMPONENT_ARM_DISARM, at(1.0, 0.0));
        let want = [MAV_RESULT_FAILED, MAV_RESULT_TEMPORARILY_REJECTED][pick];
        assert!(
            a[0].1.result == want,
            "{flavour}, arm in LAND: {:?}",
            a[0].1.result
        );
        // Disarming in the air: the same codes.
        let mut g = Gcs::new(1, flavour);
        g.launch();
        let a = g.command(1, MAV_CMD_COMPONENT_ARM_DISARM, at(0.0, 0.0));
        assert!(
            a[0].1.result == want,
            "{flavour}, disarm in the air: {:?}",
            a[0].1.result
        );
        // A mission start with a first item: ArduCopter refuses the
        // parameter (DENIED); PX4 takes it and refuses one past the end.
        assert_eq!(
            upload(
                &mut g,
                1,
                &[wp(0, 0.0, 0.0), wp(1, 10.0, 0.0), wp(2, 10.0, 10.0)]
            ),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        let a = g.command(1, MAV_CMD_MISSION_START, at(5.0, 0.0));
        let want = [MAV_RESULT_DENIED, MAV_RESULT_DENIED][pick];
        assert!(
            a[0].1.result == want,
            "{flavour}, start at item 5: {:?}",
            a[0].1.result
        );
        g.ok(
            1,
            MAV_CMD_MISSION_START,
            at(if pick == 0 { 0.0 } else { 1.0 }, 0.0),
        );
    }
}

/// PX4 arms on MISSION_START; ArduCopter needs the vehicle armed first.
#[test]
fn px4_mission_start_arms_the_vehicle() {
    let mut g = Gcs::new(1, "px4");
    assert_eq!(
        upload(&mut g, 1, &[wp(0, 0.0, 0.0), wp(1, 10.0, 0.0)]),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert!(!g.swarm.vehicles[0].armed);
    g.ok(1, MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
    assert!(g.swarm.vehicles[0].armed);
    assert_eq!(
        g.swarm.vehicles[0].mode,
        swarmgate::mav::vehicle::Mode::Auto
    );
}
