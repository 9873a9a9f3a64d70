//! The swarm as a sans-IO machine, driven by an in-memory GCS with injected
//! link time and exact simulation steps: no sockets, no sleeps.

// Frame 6 (GLOBAL_RELATIVE_ALT_INT) is deprecated but what MAVSDK sends.
#![allow(deprecated)]

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use swarmgate::mav::swarm::Swarm;
use swarmgate::service::{build_swarm, SitlOptions};

const GCS_LINK: u32 = 0;

pub fn options(vehicles: usize, flavour: &str) -> SitlOptions {
    let mut o = SitlOptions::shipped(vehicles).unwrap();
    o.config.swarm.flavour = flavour.parse().unwrap();
    o
}

/// A ground station on link 0 with its own clock.
pub struct Gcs {
    pub swarm: Swarm,
    pub now: u64,
    seq: u8,
    /// Every message the GCS link received, with its sender.
    pub rx: Vec<(u8, MavMessage)>,
    pub raw_rx: Vec<codec::RawFrame>,
    /// Drop every k-th frame in both directions (0 = no loss).
    pub drop_every: usize,
    n: usize,
}

impl Gcs {
    pub fn new(vehicles: usize, flavour: &str) -> Gcs {
        Gcs::with(&options(vehicles, flavour))
    }

    pub fn with(o: &SitlOptions) -> Gcs {
        let mut swarm = build_swarm(o);
        swarm.router.add_link(GCS_LINK);
        Gcs {
            swarm,
            now: 0,
            seq: 0,
            rx: vec![],
            raw_rx: vec![],
            drop_every: 0,
            n: 0,
        }
    }

    fn lose(&mut self) -> bool {
        self.n += 1;
        self.drop_every > 0 && self.n.is_multiple_of(self.drop_every)
    }

    pub fn send(&mut self, msg: MavMessage) {
        let f = codec::encode_frame(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: self.seq,
            },
            &msg,
        );
        self.seq = self.seq.wrapping_add(1);
        if self.lose() {
            return;
        }
        self.swarm.handle_frame(self.now, GCS_LINK, &f);
        self.collect();
    }

    pub fn send_raw(&mut self, bytes: &[u8]) {
        let mut st = ParseStats::default();
        for f in parse_datagram(bytes, &mut st) {
            self.swarm.handle_frame(self.now, GCS_LINK, &f);
        }
        self.collect();
    }

    fn collect(&mut self) {
        while let Some(o) = self.swarm.poll_transmit() {
            if !o.links.contains(&GCS_LINK) || self.lose() {
                continue;
            }
            let mut st = ParseStats::default();
            for f in parse_datagram(&o.bytes, &mut st) {
                if let Ok(m) = f.decode() {
                    self.rx.push((f.sysid, m));
                }
                self.raw_rx.push(f);
            }
        }
    }

    /// Advances link time by `us` (timers fire), without simulation steps.
    pub fn wait(&mut self, us: u64) {
        let end = self.now + us;
        while self.now < end {
            let next = self
                .swarm
                .poll_timeout()
                .unwrap_or(end)
                .clamp(self.now + 1, end);
            self.now = next;
            self.swarm.handle_timeout(self.now, 1_000_000);
            self.collect();
        }
    }

    /// `n` simulation steps, 100 ms of link time each (real time).
    pub fn fly(&mut self, n: usize) {
        for _ in 0..n {
            self.swarm.step(self.now);
            self.wait(self.swarm.step_us);
        }
    }

    pub fn take(&mut self) -> Vec<(u8, MavMessage)> {
        std::mem::take(&mut self.rx)
    }

    pub fn command(&mut self, target: u8, cmd: MavCmd, p: [f32; 7]) -> Vec<(u8, COMMAND_ACK_DATA)> {
        self.take();
        self.send(swarmgate::mav::command_long((target, 1), cmd, p, 0));
        self.take()
            .into_iter()
            .filter_map(|(s, m)| match m {
                MavMessage::COMMAND_ACK(a) => Some((s, a)),
                _ => None,
            })
            .collect()
    }

    pub fn ok(&mut self, target: u8, cmd: MavCmd, p: [f32; 7]) {
        let acks = self.command(target, cmd, p);
        assert!(!acks.is_empty(), "no ack for {cmd:?}");
        for (s, a) in acks {
            assert_eq!(a.command, cmd);
            assert_eq!(
                a.result,
                MavResult::MAV_RESULT_ACCEPTED,
                "vehicle {s} refused {cmd:?}"
            );
            assert_eq!((a.target_system, a.target_component), (255, 190));
        }
    }

    pub fn set_param(&mut self, target: u8, name: &str, v: f32) -> Vec<MavMessage> {
        self.take();
        self.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: v,
            target_system: target,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
        self.take().into_iter().map(|(_, m)| m).collect()
    }

    /// Arms and takes off one vehicle as MAVSDK does with PX4: every unused
    /// parameter NaN, the altitude from MIS_TAKEOFF_ALT.
    pub fn px4_takeoff(&mut self, sysid: u8) {
        let mut arm = [f32::NAN; 7];
        arm[0] = 1.0;
        self.ok(sysid, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
        self.ok(sysid, MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    }

    /// Arms every vehicle in GUIDED and takes off to 10 m.
    pub fn launch(&mut self) {
        self.ok(
            0,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        self.ok(
            0,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        self.ok(
            0,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
        );
        self.fly(60);
        for v in &self.swarm.vehicles {
            assert!(
                (v.alt - 10.0).abs() < 0.2,
                "vehicle {} at {} m",
                v.sysid,
                v.alt
            );
        }
    }
}

pub const P0: [f32; 7] = [0.0; 7];

#[test]
fn every_vehicle_heartbeats_with_its_own_sysid_and_sequence() {
    let mut g = Gcs::new(4, "ardupilot");
    g.wait(3_000_000);
    let mut seqs: std::collections::BTreeMap<u8, Vec<u8>> = Default::default();
    for f in &g.raw_rx {
        seqs.entry(f.sysid).or_default().push(f.seq);
    }
    assert_eq!(seqs.keys().copied().collect::<Vec<_>>(), vec![1, 2, 3, 4]);
    for (s, q) in &seqs {
        // Each system's own counter runs 0, 1, 2, ... with no gaps.
        let want: Vec<u8> = (0..q.len()).map(|i| i as u8).collect();
        assert_eq!(q, &want, "sysid {s}");
    }
    let hbs: Vec<_> =
        g.rx.iter()
            .filter_map(|(s, m)| match m {
                MavMessage::HEARTBEAT(h) => Some((*s, h.autopilot, h.custom_mode)),
                _ => None,
            })
            .collect();
    // 1 Hz over 3 s: at least 3 per vehicle.
    for s in 1..=4 {
        let n = hbs.iter().filter(|h| h.0 == s).count();
        assert!(n >= 3, "sysid {s}: {n} heartbeats");
    }
    assert!(hbs
        .iter()
        .all(|h| h.1 == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA && h.2 == 0));
}

#[test]
fn parameters_list_read_set_and_refusals() {
    let mut g = Gcs::new(2, "ardupilot");
    g.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 2,
        target_component: 1,
    }));
    let vals: Vec<PARAM_VALUE_DATA> = g
        .take()
        .into_iter()
        .filter_map(|(s, m)| match m {
            MavMessage::PARAM_VALUE(v) if s == 2 => Some(v),
            _ => None,
        })
        .collect();
    let count = vals[0].param_count as usize;
    assert_eq!(vals.len(), count);
    assert!(vals
        .iter()
        .enumerate()
        .all(|(i, v)| v.param_index as usize == i));
    // Set answers with PARAM_VALUE holding the new value.
    let r = g.set_param(2, "MPC_XY_CRUISE", 6.5);
    assert!(
        matches!(&r[..], [MavMessage::PARAM_VALUE(v)] if v.param_value == 6.5 && v.param_id.to_str().unwrap() == "MPC_XY_CRUISE"),
        "{r:?}"
    );
    // Unknown names: PARAM_ERROR; NaN: refused, current value returned.
    let r = g.set_param(2, "NO_SUCH_PARAM", 1.0);
    assert!(
        matches!(&r[..], [MavMessage::PARAM_ERROR(e)] if e.error == MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST),
        "{r:?}"
    );
    let r = g.set_param(2, "MPC_XY_CRUISE", f32::NAN);
    assert!(
        matches!(&r[0], MavMessage::PARAM_VALUE(v) if v.param_value == 6.5),
        "{r:?}"
    );
    assert!(r.iter().any(|m| matches!(m, MavMessage::PARAM_ERROR(_))));
    // Persistent for the run, per vehicle.
    g.send(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "MPC_XY_CRUISE".into(),
    }));
    let r = g.take();
    assert!(
        matches!(&r[..], [(1, MavMessage::PARAM_VALUE(v))] if v.param_value == 3.0),
        "{r:?}"
    );
    // Parameter count never changes.
    g.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 2,
        target_component: 1,
    }));
    assert_eq!(g.take().len(), count);
}

#[test]
fn commands_are_acked_with_the_right_result() {
    let mut g = Gcs::new(3, "ardupilot");
    // Take-off before arming: FAILED, as ArduCopter's do_user_takeoff().
    let a = g.command(
        1,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_FAILED);
    // Unsupported command: UNSUPPORTED, id echoed.
    let a = g.command(1, MavCmd::MAV_CMD_DO_SET_SERVO, P0);
    assert_eq!(
        (a[0].1.command, a[0].1.result),
        (
            MavCmd::MAV_CMD_DO_SET_SERVO,
            MavResult::MAV_RESULT_UNSUPPORTED
        )
    );
    // Unknown mode number: FAILED (set_mode() false); an arm param1 that
    // is neither 0 nor 1: UNSUPPORTED.
    let a = g.command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 99.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_FAILED);
    let a = g.command(
        1,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_UNSUPPORTED);
    // Target 0: every vehicle answers for itself.
    let a = g.command(
        0,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mut who: Vec<u8> = a.iter().map(|(s, _)| *s).collect();
    who.sort();
    assert_eq!(who, vec![1, 2, 3]);
    // REQUEST_MESSAGE sends the message itself.
    g.take();
    g.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 242.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 2,
        target_component: 1,
        ..Default::default()
    }));
    let r = g.take();
    assert!(
        r.iter()
            .any(|(s, m)| *s == 2 && matches!(m, MavMessage::HOME_POSITION(_))),
        "{r:?}"
    );
    // AUTOPILOT_VERSION advertises ArduPilot's C-cast parameter encoding.
    g.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 148.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 3,
        target_component: 1,
        ..Default::default()
    }));
    let caps = g.take().into_iter().find_map(|(_, m)| match m {
        MavMessage::AUTOPILOT_VERSION(v) => Some(v.capabilities),
        _ => None,
    });
    assert!(caps
        .unwrap()
        .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST));
}

#[test]
fn a_command_id_the_dialect_lacks_is_answered_unsupported_with_its_id() {
    let mut g = Gcs::new(1, "ardupilot");
    let mut p = [0u8; 33];
    p[28..30].copy_from_slice(&61234u16.to_le_bytes());
    p[30] = 1;
    p[31] = 1;
    let bytes = codec::encode_raw(
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        76,
        &p,
    )
    .unwrap();
    g.send_raw(&bytes);
    let ack = g.raw_rx.iter().find(|f| f.msgid == 77).expect("an ack");
    assert_eq!(codec::raw_u16(ack.payload(), 0), 61234);
    assert_eq!(ack.payload()[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
}

#[test]
fn set_message_interval_changes_a_stream() {
    let mut g = Gcs::new(1, "ardupilot");
    g.ok(
        1,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.take();
    g.wait(2_000_000);
    let n = g
        .take()
        .iter()
        .filter(|(_, m)| matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
        .count();
    assert!(
        (19..=21).contains(&n),
        "{n} LOCAL_POSITION_NED in 2 s at 10 Hz"
    );
    g.ok(
        1,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.wait(2_000_000);
    assert_eq!(
        g.take()
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
            .count(),
        0
    );
    let a = g.command(
        1,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [9999.0, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a[0].1.result, MavResult::MAV_RESULT_FAILED);
}

#[test]
fn library_formation_started_by_parameter_and_mode_converges() {
    let mut g = Gcs::new(5, "ardupilot");
    g.launch();
    // FORM_ID picks the figure-eight by its index in the library.
    let id = g
        .swarm
        .library
        .names()
        .iter()
        .position(|n| *n == "figure-eight-5")
        .unwrap();
    for s in 1..=5 {
        let r = g.set_param(s, "FORM_ID", id as f32);
        assert!(matches!(&r[..], [MavMessage::PARAM_VALUE(_)]), "{r:?}");
    }
    g.ok(
        0,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let hb = g.swarm.vehicles[0].heartbeat();
    assert!(matches!(hb, MavMessage::HEARTBEAT(h) if h.custom_mode == 23));
    g.fly(600);
    let e = g.swarm.slot_errors();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    assert!(
        mean < 1.0,
        "mean distance to slot after 60 s: {mean:.2} m ({e:?})"
    );
    // The streamed target is the slot.
    let v = &g.swarm.vehicles[2];
    let slot = v.target.at(g.swarm.sim_us);
    match v.message(85, g.swarm.sim_us).unwrap() {
        MavMessage::POSITION_TARGET_LOCAL_NED(t) => {
            assert!((t.x as f64 - slot.x).abs() < 1e-3 && (t.y as f64 - slot.y).abs() < 1e-3)
        }
        o => panic!("{o:?}"),
    }
}

pub fn wp(seq: u16, north: f64, east: f64) -> MISSION_ITEM_INT_DATA {
    let g = swarmgate::mav::vehicle::geo::Geo::new([47.397742, 8.545594, 488.0]);
    let (lat, lon) = g.to_global(swarmgate::core::sim::Vec2::new(north, east));
    MISSION_ITEM_INT_DATA {
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: 10.0,
        target_system: 0,
        target_component: 1,
        autocontinue: 1,
        ..Default::default()
    }
}

/// Uploads by the mission protocol, answering requests as a GCS would
/// (and re-sending after its own timeout when frames are lost).
pub fn upload(g: &mut Gcs, sysid: u8, items: &[MISSION_ITEM_INT_DATA]) -> MavMissionResult {
    g.take();
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: sysid,
        target_component: 1,
        ..Default::default()
    });
    g.send(count.clone());
    // Steps of 100 ms since the vehicle last asked for anything: as
    // QGroundControl does, the count goes again after 1.5 s of silence
    // (it may be the frame that was lost).
    let mut quiet = 0;
    for _ in 0..200 {
        quiet += 1;
        for (s, m) in g.take() {
            if s != sysid {
                continue;
            }
            match m {
                MavMessage::MISSION_REQUEST_INT(r) => {
                    quiet = 0;
                    let mut it = items[r.seq as usize].clone();
                    it.target_system = sysid;
                    g.send(MavMessage::MISSION_ITEM_INT(it));
                }
                MavMessage::MISSION_ACK(a) => return a.mavtype,
                _ => {}
            }
        }
        if quiet >= 15 {
            quiet = 0;
            g.send(count.clone());
        }
        g.wait(100_000);
    }
    panic!("upload to {sysid} never ended");
}

#[test]
fn waypoint_missions_start_together_on_a_broadcast_mission_start() {
    let mut g = Gcs::new(3, "ardupilot");
    g.launch();
    for s in 1..=3u8 {
        let e = (s as f64 - 2.0) * 3.0;
        // Item 0 is home in the ArduPilot flavour, as `wp load` sends it.
        let items = [
            wp(0, 0.0, 0.0),
            wp(1, 0.0, e),
            wp(2, 20.0, e),
            wp(3, 20.0, e + 15.0),
        ];
        assert_eq!(
            upload(&mut g, s, &items),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        assert_eq!(g.swarm.vehicles[s as usize - 1].missions.items.len(), 4);
    }
    g.ok(0, MavCmd::MAV_CMD_MISSION_START, P0);
    let epochs: Vec<u64> = g
        .swarm
        .vehicles
        .iter()
        .map(|v| match &v.target {
            swarmgate::mav::vehicle::Target::Path { epoch_us, .. } => *epoch_us,
            o => panic!("{o:?}"),
        })
        .collect();
    assert!(epochs.iter().all(|&e| e == epochs[0]), "{epochs:?}");
    g.take();
    g.fly(300);
    let reached: Vec<(u8, u16)> = g
        .take()
        .into_iter()
        .filter_map(|(s, m)| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => Some((s, r.seq)),
            _ => None,
        })
        .collect();
    for s in 1..=3 {
        let seqs: Vec<u16> = reached.iter().filter(|r| r.0 == s).map(|r| r.1).collect();
        assert_eq!(seqs, vec![1, 2, 3], "vehicle {s}");
    }
    let e = g.swarm.slot_errors();
    assert!(e.iter().all(|&d| d < 1.5), "{e:?}");
}

#[test]
fn a_fast_mission_with_sharp_corners_is_flown_on_its_slot_within_the_acceleration_limit() {
    // A zig-zag at 4.5 m/s with 44-degree corners: a slot at a constant
    // speed would turn on the spot, and no vehicle could stay with it.
    let mut g = Gcs::new(1, "ardupilot");
    g.launch();
    let speed = MISSION_ITEM_INT_DATA {
        seq: 1,
        command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        frame: MavFrame::MAV_FRAME_MISSION,
        param1: 1.0,
        param2: 4.5,
        param3: -1.0,
        target_component: 1,
        autocontinue: 1,
        ..Default::default()
    };
    let corners = [
        (0.0, 0.0),
        (25.0, 10.0),
        (0.0, 20.0),
        (25.0, 30.0),
        (0.0, 40.0),
    ];
    let mut items = vec![wp(0, 0.0, 0.0), speed];
    for (n, e) in corners {
        items.push(wp(items.len() as u16, n, e));
    }
    assert_eq!(
        upload(&mut g, 1, &items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    g.ok(0, MavCmd::MAV_CMD_MISSION_START, P0);
    g.take();
    let accel = g.swarm.vehicles[0]
        .params
        .value(swarmgate::mav::params::P::MPC_ACC_HOR);
    let dt = g.swarm.step_us as f64 * 1e-6;
    let (mut worst, mut fastest, mut hardest) = (0.0f64, 0.0f64, 0.0f64);
    let mut slots = std::collections::VecDeque::new();
    let mut reached = vec![];
    for k in 0..1200 {
        g.fly(1);
        // After the FORM_ASSEMBLE wait of 10 s at the first waypoint.
        if k >= 120 {
            worst = worst.max(g.swarm.slot_errors()[0]);
        }
        let v = &g.swarm.vehicles[0];
        slots.push_back(v.target.at(g.swarm.sim_us));
        if slots.len() == 3 {
            let (a, b, c) = (slots[0], slots[1], slots[2]);
            hardest = hardest.max(((c - b * 2.0 + a) / (dt * dt)).norm());
            fastest = fastest.max((c - b).norm() / dt);
            slots.pop_front();
        }
        reached.extend(g.take().into_iter().filter_map(|(_, m)| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
            _ => None,
        }));
    }
    // The speed item is reached as the mission starts, with the command's ack.
    assert_eq!(reached, vec![2, 3, 4, 5, 6], "every waypoint, in order");
    assert!(fastest > 4.4 && fastest < 4.5 + 1e-6, "cruise {fastest}");
    // Finite differences see a step in acceleration as a little more.
    assert!(
        hardest <= accel * 1.1,
        "the slot asked {hardest} m/s^2 (limit {accel})"
    );
    assert!(worst < 0.3, "the vehicle fell {worst} m behind its slot");
}

#[test]
fn mission_upload_survives_loss_and_a_bad_upload_keeps_the_old_plan() {
    let mut g = Gcs::new(1, "ardupilot");
    g.drop_every = 4; // 25% of frames lost each way
    let items: Vec<_> = (0..8).map(|k| wp(k, k as f64 * 5.0, 0.0)).collect();
    let mut ok = false;
    for _ in 0..10 {
        if upload(&mut g, 1, &items) == MavMissionResult::MAV_MISSION_ACCEPTED {
            ok = true;
            break;
        }
    }
    assert!(ok, "upload never completed at 25% loss");
    g.drop_every = 0;
    assert_eq!(g.swarm.vehicles[0].missions.items.len(), 8);
    let mut bad = items.clone();
    bad[5].command = MavCmd::MAV_CMD_DO_SET_SERVO;
    assert_eq!(
        upload(&mut g, 1, &bad),
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    );
    let mut bad = items.clone();
    bad[3].x = 1_000_000_000;
    assert_eq!(
        upload(&mut g, 1, &bad),
        MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
    );
    let kept = &g.swarm.vehicles[0].missions.items;
    assert_eq!(kept.len(), 8);
    assert!(kept
        .iter()
        .zip(&items)
        .all(|(a, b)| a.x == b.x && a.command == b.command));
}

#[test]
fn garbage_and_frames_for_unknown_systems_are_counted_not_fatal() {
    let mut g = Gcs::new(2, "ardupilot");
    g.send_raw(&[0xFD, 0xFF, 0, 0, 0, 1, 1, 0, 0, 0]);
    g.send_raw(&[0xFE; 300]);
    g.send_raw(b"hello world");
    // A command for system 99 (nobody) is dropped and counted.
    g.command(
        99,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(g.swarm.router.stats.unknown_target, 1);
    // The vehicles still answer.
    g.ok(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
}

#[test]
fn px4_flavour_encodes_modes_and_integer_parameters_like_px4() {
    let mut g = Gcs::new(1, "px4");
    g.wait(1_100_000);
    let hb = g.take().into_iter().find_map(|(_, m)| match m {
        MavMessage::HEARTBEAT(h) => Some(h),
        _ => None,
    });
    assert_eq!(hb.unwrap().autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    g.send(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "FORM_SLOT".into(),
    }));
    let r = g.take();
    // Slot 0 of vehicle 1, encoded bytewise.
    assert!(
        matches!(&r[..], [(1, MavMessage::PARAM_VALUE(v))] if v.param_value.to_bits() == 0 && v.param_type == MavParamType::MAV_PARAM_TYPE_INT32),
        "{r:?}"
    );
    // MAVSDK's PX4 take-off: all params NaN, altitude from MIS_TAKEOFF_ALT.
    g.set_param(1, "MIS_TAKEOFF_ALT", 7.0);
    g.px4_takeoff(1);
    g.fly(60);
    assert!(
        (g.swarm.vehicles[0].alt - 7.0).abs() < 0.2,
        "{}",
        g.swarm.vehicles[0].alt
    );
}

#[test]
fn a_formation_centre_mission_carries_the_library_shape_along_the_path() {
    let mut g = Gcs::new(3, "ardupilot");
    g.launch();
    let names = g
        .swarm
        .library
        .names()
        .iter()
        .map(|s| s.to_string())
        .collect::<Vec<_>>();
    let id = names
        .iter()
        .position(|n| n == "rotating-triangle-3")
        .unwrap();
    // The same centre path for every vehicle (item 0 is home).
    let mut speed = wp(1, 0.0, 0.0);
    speed.command = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
    speed.frame = MavFrame::MAV_FRAME_MISSION;
    speed.param2 = 1.5;
    let centre = [
        wp(0, 0.0, 0.0),
        speed,
        wp(2, 0.0, 0.0),
        wp(3, 25.0, 0.0),
        wp(4, 25.0, 25.0),
    ];
    for s in 1..=3u8 {
        g.set_param(s, "FORM_ID", id as f32);
        g.set_param(s, "FORM_CENTRE", 1.0);
        assert_eq!(
            upload(&mut g, s, &centre),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
    }
    g.ok(0, MavCmd::MAV_CMD_MISSION_START, P0);
    g.fly(600);
    let f = g.swarm.library.get("rotating-triangle-3").unwrap().clone();
    let t = g.swarm.sim_us;
    let slots: Vec<_> = g.swarm.vehicles.iter().map(|v| v.target.at(t)).collect();
    let centre_now = (slots[0] + slots[1] + slots[2]) / 3.0;
    let epoch = match &g.swarm.vehicles[0].target {
        swarmgate::mav::vehicle::Target::Path { epoch_us, .. } => *epoch_us,
        o => panic!("{o:?}"),
    };
    let ft = (t - epoch) as f64 * 1e-6;
    // The slots form the library shape (same offsets from the centre) ...
    for (i, s) in slots.iter().enumerate() {
        let want = f.position(i, ft) - f.centre(ft);
        assert!(((s - centre_now) - want).norm() < 1e-6, "slot {i}");
    }
    // ... whose centre has moved along the path (25 m north, then east).
    let (lat, lon) = (centre[4].x as f64 * 1e-7, centre[4].y as f64 * 1e-7);
    let end =
        swarmgate::mav::vehicle::geo::Geo::new([47.397742, 8.545594, 488.0]).to_local(lat, lon);
    assert!(
        (centre_now - end).norm() < 1.0,
        "centre {centre_now} vs path end {end}"
    );
    // The agent keeps the rotating shape to within a couple of metres
    // (this training formation is tracked less tightly than the figure-eight).
    let e = g.swarm.slot_errors();
    assert!(e.iter().all(|&d| d < 2.5), "{e:?}");
}
