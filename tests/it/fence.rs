//! Fences and rally points through the mission protocol (mission_type 1
//! and 2): uploaded, downloaded equal, refused without losing what is
//! stored, kept across a restart, and an uploaded fence drives the
//! geofence failsafe.

use mavlink::dialects::common::*;
use swarmgate::mav::vehicle::Mode;

use crate::swarm::*;

const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;
const RALLY: MavMissionType = MavMissionType::MAV_MISSION_TYPE_RALLY;

/// An item `north`, `east` metres from the swarm's home.
fn at(
    seq: u16,
    cmd: MavCmd,
    p1: f32,
    north: f64,
    east: f64,
    t: MavMissionType,
) -> MISSION_ITEM_INT_DATA {
    let mut it = wp(seq, north, east);
    it.command = cmd;
    it.param1 = p1;
    it.frame = MavFrame::MAV_FRAME_GLOBAL;
    it.mission_type = t;
    it
}

fn upload_as(
    g: &mut Gcs,
    sysid: u8,
    t: MavMissionType,
    items: &[MISSION_ITEM_INT_DATA],
) -> MavMissionResult {
    g.take();
    g.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: sysid,
        target_component: 1,
        mission_type: t,
        opaque_id: 0,
    }));
    for _ in 0..200 {
        for (s, m) in g.take() {
            match m {
                MavMessage::MISSION_REQUEST_INT(r) if s == sysid => {
                    assert_eq!(r.mission_type, t, "requests name the type being uploaded");
                    let mut it = items[r.seq as usize].clone();
                    it.target_system = sysid;
                    g.send(MavMessage::MISSION_ITEM_INT(it));
                }
                MavMessage::MISSION_ACK(a) if s == sysid => {
                    assert_eq!(a.mission_type, t);
                    return a.mavtype;
                }
                _ => {}
            }
        }
        g.wait(100_000);
    }
    panic!("upload never ended");
}

fn download(g: &mut Gcs, sysid: u8, t: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
    g.take();
    g.send(MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: sysid,
            target_component: 1,
            mission_type: t,
        },
    ));
    g.wait(50_000);
    let count = g
        .take()
        .into_iter()
        .find_map(|(_, m)| match m {
            MavMessage::MISSION_COUNT(c) if c.mission_type == t => Some(c.count),
            _ => None,
        })
        .expect("MISSION_COUNT");
    let mut out = vec![];
    for seq in 0..count {
        g.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: sysid,
            target_component: 1,
            mission_type: t,
        }));
        g.wait(50_000);
        out.extend(g.take().into_iter().filter_map(|(_, m)| match m {
            MavMessage::MISSION_ITEM_INT(it) => Some(it),
            _ => None,
        }));
    }
    out
}

fn same(a: &[MISSION_ITEM_INT_DATA], b: &[MISSION_ITEM_INT_DATA]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            (
                x.seq,
                x.command,
                x.frame,
                x.x,
                x.y,
                x.param1,
                x.mission_type,
            ) == (
                y.seq,
                y.command,
                y.frame,
                y.x,
                y.y,
                y.param1,
                y.mission_type,
            )
        })
}

/// A 50 m inclusion circle around home, a 10 m exclusion triangle 20 m
/// east and a return point.
fn fence_plan() -> Vec<MISSION_ITEM_INT_DATA> {
    use MavCmd::*;
    let ex = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
    vec![
        at(0, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 50.0, 0.0, 0.0, FENCE),
        at(1, ex, 3.0, -5.0, 15.0, FENCE),
        at(2, ex, 3.0, 5.0, 15.0, FENCE),
        at(3, ex, 3.0, 0.0, 25.0, FENCE),
        at(4, MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 1.0, 1.0, FENCE),
    ]
}

#[test]
fn a_fence_and_rally_points_upload_download_equal_and_a_bad_one_keeps_them() {
    for flavour in ["ardupilot", "px4"] {
        let mut g = Gcs::new(1, flavour);
        let fence = fence_plan();
        assert_eq!(
            upload_as(&mut g, 1, FENCE, &fence),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        assert!(same(&download(&mut g, 1, FENCE), &fence), "{flavour}");
        let rally = vec![at(
            0,
            MavCmd::MAV_CMD_NAV_RALLY_POINT,
            0.0,
            30.0,
            0.0,
            RALLY,
        )];
        assert_eq!(
            upload_as(&mut g, 1, RALLY, &rally),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        assert!(same(&download(&mut g, 1, RALLY), &rally));
        // The mission is a plan of its own and stays empty.
        assert!(download(&mut g, 1, MavMissionType::MAV_MISSION_TYPE_MISSION).is_empty());
        // A polygon that claims four vertices and has three: refused at
        // param1, the stored fence unchanged.
        let mut bad = fence_plan();
        for it in &mut bad[1..4] {
            it.param1 = 4.0;
        }
        assert_eq!(
            upload_as(&mut g, 1, FENCE, &bad),
            MavMissionResult::MAV_MISSION_INVALID_PARAM1
        );
        assert!(same(&download(&mut g, 1, FENCE), &fence));
        // A waypoint in a fence: not a fence item.
        let mut wrong = fence_plan();
        wrong[0].command = MavCmd::MAV_CMD_NAV_WAYPOINT;
        assert_eq!(
            upload_as(&mut g, 1, FENCE, &wrong),
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        );
        // The fence and rally points survive a restart (--state).
        let saved = g.swarm.vehicles[0].take_saved().expect("state changed");
        let mut h = Gcs::new(1, flavour);
        h.swarm.vehicles[0].restore(&saved).unwrap();
        assert!(same(&download(&mut h, 1, FENCE), &fence));
        assert!(same(&download(&mut h, 1, RALLY), &rally));
        // Clearing the fence leaves the rally points.
        g.send(MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: FENCE,
        }));
        g.wait(50_000);
        assert!(download(&mut g, 1, FENCE).is_empty());
        assert_eq!(download(&mut g, 1, RALLY).len(), 1);
    }
}

#[test]
fn flying_out_of_an_uploaded_fence_runs_the_fence_action() {
    for flavour in ["ardupilot", "px4"] {
        let mut g = Gcs::new(1, flavour);
        if flavour == "px4" {
            g.px4_takeoff(1);
            g.fly(80);
        } else {
            g.launch();
        }
        assert_eq!(
            upload_as(&mut g, 1, FENCE, &fence_plan()),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        // PX4 sends integer parameters bytewise.
        let int = |v: i32| {
            if flavour == "px4" {
                f32::from_bits(v as u32)
            } else {
                v as f32
            }
        };
        g.set_param(1, "FENCE_ENABLE", int(1));
        g.set_param(1, "FENCE_RADIUS", 1000.0);
        g.set_param(1, "FENCE_ACTION", int(3)); // hold
        g.fly(20);
        assert_eq!(
            g.swarm.vehicles[0].fence_breach, None,
            "{flavour}: inside at home"
        );
        // The formation 80 m north: out through the 50 m inclusion circle.
        g.set_param(1, "FORM_ORIG_N", 80.0);
        let follow = if flavour == "px4" {
            [1.0, 4.0, 8.0]
        } else {
            [1.0, 23.0, 0.0]
        };
        g.ok(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [follow[0], follow[1], follow[2], 0.0, 0.0, 0.0, 0.0],
        );
        for _ in 0..400 {
            g.fly(1);
            if g.swarm.vehicles[0].fence_breach.is_some() {
                break;
            }
        }
        let v = &g.swarm.vehicles[0];
        assert_eq!(
            v.fence_breach,
            Some("inclusion"),
            "{flavour}: {:?} at {} alt {}",
            v.mode,
            v.state.pos,
            v.alt
        );
        assert_eq!(v.mode, Mode::Loiter);
        assert!(v.state.pos.norm() > 45.0, "breached at {}", v.state.pos);
    }
}
