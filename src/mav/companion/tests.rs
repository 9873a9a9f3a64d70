//! Unit tests of the companion agent with injected time.

use super::*;
use crate::core::formation::SetName;

fn link(start: bool) -> AgentLink {
    let lib = Arc::new(FormationSet::embedded(SetName::Train).unwrap());
    let f = lib.formations[0].clone();
    let model =
        crate::learn::shipped_model(crate::core::sensors::SensorKind::Localization).unwrap();
    AgentLink::new(1, lib, f, 0, &model, start)
}

fn heartbeat(autopilot: MavAutopilot, custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn state(ms: u32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms,
        z: -10.0,
        ..Default::default()
    })
}

fn mode_requests(out: &[MavMessage]) -> Vec<(f32, f32)> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                Some((c.param2, c.param3))
            }
            _ => None,
        })
        .collect()
}

fn drain(l: &mut AgentLink) -> Vec<MavMessage> {
    std::iter::from_fn(|| l.poll_transmit()).collect()
}

#[test]
fn refused_mode_switches_back_off_and_shutdown_hands_the_vehicle_back() {
    let mut l = link(true);
    let mut asked_at = vec![];
    for k in 0..600u64 {
        let now = k * 100_000;
        l.handle_message(
            now,
            1,
            1,
            &heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 5),
        );
        l.handle_message(now, 1, 1, &state((k * 100) as u32));
        if !mode_requests(&drain(&mut l)).is_empty() {
            asked_at.push(now / 100_000);
            let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                result: MavResult::MAV_RESULT_DENIED,
                ..Default::default()
            });
            l.handle_message(now, 1, 1, &ack);
        }
    }
    let gaps: Vec<u64> = asked_at.windows(2).map(|w| w[1] - w[0]).collect();
    assert_eq!(gaps[..4], [20, 40, 80, 160], "{asked_at:?}");
    assert!(gaps[4..].iter().all(|&g| g == 160), "{gaps:?}");
    assert_eq!(l.stats.mode_refusals as usize, asked_at.len());
    // In GUIDED now: on shutdown it asks for LOITER (5).
    l.handle_message(
        60_000_000,
        1,
        1,
        &heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4),
    );
    drain(&mut l);
    l.release();
    assert_eq!(mode_requests(&drain(&mut l)), vec![(5.0, 0.0)]);
}

#[test]
fn an_unknown_autopilot_is_not_flown_and_a_pilot_switch_stands_the_agent_by() {
    let mut l = link(true);
    for k in 0..50u64 {
        l.handle_message(
            k * 100_000,
            1,
            1,
            &heartbeat(MavAutopilot::MAV_AUTOPILOT_GENERIC, 0),
        );
        l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
    }
    let out = drain(&mut l);
    assert!(out
        .iter()
        .all(|m| !matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
    assert!(mode_requests(&out).is_empty());
    // PX4 in OFFBOARD (main mode 6): setpoints flow; then a pilot picks
    // POSCTL (main mode 3): the agent stops and does not ask again.
    let px4 = |main: u32| heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, main << 16);
    for k in 50..60u64 {
        l.handle_message(k * 100_000, 1, 1, &px4(6));
        l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
    }
    assert!(drain(&mut l)
        .iter()
        .any(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
    for k in 60..100u64 {
        l.handle_message(k * 100_000, 1, 1, &px4(3));
        l.handle_message(k * 100_000, 1, 1, &state((k * 100) as u32));
    }
    let out = drain(&mut l);
    assert!(!l.engaged);
    assert!(mode_requests(&out).is_empty());
    assert!(out
        .iter()
        .all(|m| !matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
}

#[test]
fn a_slot_out_of_the_agents_range_is_flown_by_the_catch_up_guard_reported_once() {
    let mut l = link(true);
    let px4 = heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, 6 << 16);
    let at = |ms: u32, x: f32, y: f32| {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x,
            y,
            z: -10.0,
            ..Default::default()
        })
    };
    // 500 m north of every slot of the formation, for 5 s.
    for k in 0..50u64 {
        l.handle_message(k * 100_000, 1, 1, &px4);
        l.handle_message(k * 100_000, 1, 1, &at((k * 100) as u32, 500.0, 0.0));
    }
    let out = drain(&mut l);
    let texts = |out: &[MavMessage], says: &str| {
        (out.iter())
            .filter(|m| matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains(says)))
            .count()
    };
    assert_eq!(texts(&out, "catch-up"), 1);
    assert_eq!(l.stats.guard_engagements, 1);
    assert!(l.guarded && l.stats.guard_steps >= 45, "{:?}", l.stats);
    // Every setpoint heads south, at the action's full acceleration.
    let south: Vec<f32> = (out.iter())
        .filter_map(|m| match m {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => Some(p.afx),
            _ => None,
        })
        .collect();
    assert!(
        south.len() >= 45 && south.iter().all(|&a| a == -2.0),
        "{south:?}"
    );
    // On its slot: the agent again, said once.
    for k in 50..80u64 {
        let p = l.slot_pos.unwrap();
        l.handle_message(k * 100_000, 1, 1, &px4);
        l.handle_message(
            k * 100_000,
            1,
            1,
            &at((k * 100) as u32, p.x as f32, p.y as f32),
        );
    }
    let out = drain(&mut l);
    assert!(!l.guarded);
    assert_eq!(texts(&out, "Agent back on its slot"), 1);
    assert_eq!(texts(&out, "catch-up"), 0);
    assert_eq!(l.stats.guard_engagements, 1);
}

/// Found by `cargo fuzz run gateway`: a SYSTEM_TIME with a Unix time
/// past i64 overflowed the offset.
#[test]
fn regression_fuzz_system_time_out_of_range() {
    let mut l = link(false);
    for unix in [u64::MAX, 1u64 << 63, 5] {
        let m = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: unix,
            time_boot_ms: u32::MAX,
        });
        l.handle_message(0, 1, 1, &m);
    }
    assert!(l.unix_offset_us.is_none());
}

#[test]
fn saved_state_round_trips_and_bad_state_is_refused() {
    let mut l = link(false);
    l.params.set_internal(P::FORM_CENTRE, 1.0);
    l.missions.items = vec![MISSION_ITEM_INT_DATA {
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        x: 120_000,
        y: -50_000,
        z: -10.0,
        ..Default::default()
    }];
    l.started = Some(Started {
        epoch_us: 1_700_000_000_000_000,
        unix: true,
        mission_from: Some(0),
    });
    let saved = l.saved();
    let mut back = link(false);
    back.restore(&saved).unwrap();
    assert_eq!(back.saved(), saved);
    assert_eq!(back.rejoin, saved.started);
    let mut wrong = saved.clone();
    wrong.mission[0].replace_range(0..2, "00");
    assert!(link(false)
        .restore(&wrong)
        .unwrap_err()
        .contains("mission item 0"));
    let mut other = saved.clone();
    other.sysid = 2;
    assert!(link(false).restore(&other).is_err());
}

#[test]
fn regression_the_next_deadline_is_never_in_the_past_once_telemetry_flows() {
    // A deadline in the past wakes a runner at once, every time: the
    // gateway's runner then spun once a millisecond for nothing.
    let mut l = link(true);
    for k in 0..200u64 {
        let now = k * 100_000;
        l.handle_message(now, 1, 1, &heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, 0));
        l.handle_message(now, 1, 1, &state(k as u32 * 100));
        l.handle_timeout(now);
        drain(&mut l);
        let next = l.poll_timeout();
        assert!(
            next > now,
            "step {k}: next deadline {next} is not after {now}"
        );
    }
}
