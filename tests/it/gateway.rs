//! Gateway mode in memory: a SITL swarm in external control and one
//! `AgentLink` per vehicle on a second link, with injected link time and
//! exact simulation steps. The same machines `swarmgate sitl` and
//! `swarmgate agent` run; the sockets are tested in tests/py.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use swarmgate::config::sitl::Control;
use swarmgate::core::sensors::SensorKind;
use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
use swarmgate::mav::companion::{AgentLink, COMPID};
use swarmgate::mav::swarm::Swarm;
use swarmgate::mav::vehicle::Mode;
use swarmgate::service::build_swarm;

use crate::swarm::{options, wp, P0};

const GCS: u32 = 0;
const AGENTS: u32 = 1;

struct Net {
    swarm: Swarm,
    agents: Vec<Option<AgentLink>>,
    aseq: Vec<u8>,
    now: u64,
    gseq: u8,
    /// What the GCS link received: (sysid, compid, message).
    rx: Vec<(u8, u8, MavMessage)>,
    /// Frames between the swarm and the agents lost with this probability
    /// (each direction, seeded).
    loss: f64,
    rng: rand_chacha::ChaCha8Rng,
}

fn agent(sysid: u8, o: &swarmgate::service::SitlOptions) -> AgentLink {
    let model = swarmgate::learn::shipped_model(SensorKind::Localization).unwrap();
    let f = o.library.get("figure-eight-5").unwrap().clone();
    AgentLink::new(
        sysid,
        o.library.clone(),
        f,
        sysid as usize - 1,
        &model,
        false,
    )
}

impl Net {
    fn new(n: usize, flavour: &str) -> Net {
        let mut o = options(n, flavour);
        o.config.swarm.control = Control::External;
        let mut swarm = build_swarm(&o);
        swarm.router.add_link(GCS);
        swarm.router.add_link(AGENTS);
        Net {
            swarm,
            agents: (1..=n as u8).map(|s| Some(agent(s, &o))).collect(),
            aseq: vec![0; n],
            now: 0,
            gseq: 0,
            rx: vec![],
            loss: 0.0,
            rng: rand::SeedableRng::seed_from_u64(7),
        }
    }

    fn a(&self, sysid: u8) -> &AgentLink {
        self.agents[sysid as usize - 1].as_ref().unwrap()
    }

    /// Moves frames until every queue is empty.
    fn pump(&mut self) {
        loop {
            let mut moved = false;
            while let Some(o) = self.swarm.poll_transmit() {
                moved = true;
                let frames = parse_datagram(&o.bytes, &mut ParseStats::default());
                for f in frames {
                    let Ok(m) = f.decode() else { continue };
                    if o.links.contains(&GCS) {
                        self.rx.push((f.sysid, f.compid, m.clone()));
                    }
                    if o.links.contains(&AGENTS) && !lose(&mut self.rng, self.loss) {
                        for a in self.agents.iter_mut().flatten() {
                            a.handle_message(self.now, f.sysid, f.compid, &m);
                        }
                    }
                }
            }
            for (i, a) in self.agents.iter_mut().enumerate() {
                let Some(a) = a else { continue };
                while let Some(m) = a.poll_transmit() {
                    moved = true;
                    let h = MavHeader {
                        system_id: a.sysid as u32,
                        component_id: COMPID,
                        sequence: self.aseq[i],
                    };
                    self.aseq[i] = self.aseq[i].wrapping_add(1);
                    let f = codec::encode_frame(h, &m);
                    if !lose(&mut self.rng, self.loss) {
                        self.swarm.handle_frame(self.now, AGENTS, &f);
                    }
                }
            }
            if !moved {
                return;
            }
        }
    }

    fn send(&mut self, msg: MavMessage) {
        let f = codec::encode_frame(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: self.gseq,
            },
            &msg,
        );
        self.gseq = self.gseq.wrapping_add(1);
        self.swarm.handle_frame(self.now, GCS, &f);
        self.pump();
    }

    fn wait(&mut self, us: u64) {
        let end = self.now + us;
        while self.now < end {
            let agents = self.agents.iter().flatten().map(|a| a.poll_timeout()).min();
            let next = self
                .swarm
                .poll_timeout()
                .into_iter()
                .chain(agents)
                .min()
                .unwrap_or(end)
                .clamp(self.now + 1, end);
            self.now = next;
            self.swarm.handle_timeout(self.now, 1_000_000);
            for a in self.agents.iter_mut().flatten() {
                a.handle_timeout(self.now);
            }
            self.pump();
        }
    }

    fn fly(&mut self, steps: usize) {
        for _ in 0..steps {
            self.swarm.step(self.now);
            self.wait(self.swarm.step_us);
        }
    }

    fn command(&mut self, sys: u8, comp: u8, cmd: MavCmd, p: [f32; 7]) -> Vec<(u8, u8, MavResult)> {
        self.rx.clear();
        self.send(swarmgate::mav::command_long((sys, comp), cmd, p, 0));
        self.rx
            .drain(..)
            .filter_map(|(s, c, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some((s, c, a.result)),
                _ => None,
            })
            .collect()
    }

    /// Uploads to the agent component of `sysid`.
    fn upload(&mut self, sysid: u8, items: &[MISSION_ITEM_INT_DATA]) -> MavMissionResult {
        self.rx.clear();
        self.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: sysid,
            target_component: COMPID,
            ..Default::default()
        }));
        for _ in 0..100 {
            let rx: Vec<_> = self.rx.drain(..).collect();
            for (s, c, m) in rx {
                if (s, c) != (sysid, COMPID) {
                    continue;
                }
                match m {
                    MavMessage::MISSION_REQUEST_INT(r) => {
                        let mut it = items[r.seq as usize].clone();
                        it.target_system = sysid;
                        it.target_component = COMPID;
                        self.send(MavMessage::MISSION_ITEM_INT(it));
                    }
                    MavMessage::MISSION_ACK(a) => return a.mavtype,
                    _ => {}
                }
            }
            self.wait(100_000);
        }
        panic!("upload to agent {sysid} never ended");
    }

    /// Distance of each vehicle from the slot its agent flies.
    /// The GCS launches every ArduPilot vehicle (GUIDED, arm, take-off to
    /// 10 m, each acknowledged by all `n`) and lets them climb; the agents
    /// switch nothing yet.
    fn launch_ardupilot(&mut self, n: usize) {
        for (cmd, p) in [
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            (
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
            ),
        ] {
            let acks = self.command(0, 1, cmd, p);
            assert_eq!(acks.len(), n, "{cmd:?}: {acks:?}");
        }
        self.fly(60);
    }

    fn errors(&self) -> Vec<f64> {
        self.swarm
            .vehicles
            .iter()
            .map(|v| {
                let a = self.a(v.sysid);
                (a.slot_pos.expect("agent flying") - v.state.pos).norm()
            })
            .collect()
    }
}

fn lose(rng: &mut rand_chacha::ChaCha8Rng, p: f64) -> bool {
    use rand::Rng;
    p > 0.0 && rng.random::<f64>() < p
}

fn all_accepted(acks: &[(u8, u8, MavResult)], n: usize) {
    let from_agents: Vec<_> = acks.iter().filter(|a| a.1 == COMPID).collect();
    assert_eq!(from_agents.len(), n, "{acks:?}");
    assert!(
        from_agents
            .iter()
            .all(|a| a.2 == MavResult::MAV_RESULT_ACCEPTED),
        "{acks:?}"
    );
}

#[test]
fn waypoint_missions_uploaded_to_the_agents_fly_and_a_bad_upload_keeps_the_old_one() {
    let mut n = Net::new(3, "ardupilot");
    // The GCS launches the autopilots; the agents switch nothing yet.
    n.launch_ardupilot(3);
    // The agent's own parameters: FORM_ASSEMBLE 5 s, answered by component 191.
    for s in 1..=3u8 {
        n.rx.clear();
        n.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 5.0,
            target_system: s,
            target_component: COMPID,
            param_id: "FORM_ASSEMBLE".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
        assert!(n.rx.iter().any(|(sy, c, m)| (*sy, *c) == (s, COMPID)
            && matches!(m, MavMessage::PARAM_VALUE(v) if v.param_value == 5.0)));
    }
    // One waypoint mission per agent (item 0 is home in the ArduPilot flavour).
    let east = |s: u8| (s as f64 - 2.0) * 4.0;
    for s in 1..=3u8 {
        let items = [wp(0, 0.0, 0.0), wp(1, 10.0, east(s)), wp(2, 30.0, east(s))];
        assert_eq!(n.upload(s, &items), MavMissionResult::MAV_MISSION_ACCEPTED);
        assert_eq!(n.a(s).missions.items.len(), 3);
    }
    // The autopilots' own missions are untouched.
    assert!(n.swarm.vehicles.iter().all(|v| v.missions.items.is_empty()));
    // A bad upload (an unsupported command) is refused; the plan stays.
    let mut bad = wp(1, 5.0, 5.0);
    bad.command = MavCmd::MAV_CMD_DO_SET_SERVO;
    assert_eq!(
        n.upload(2, &[wp(0, 0.0, 0.0), bad]),
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    );
    assert_eq!(n.a(2).missions.items.len(), 3);
    // (Uploads took link time without simulation steps, a pause no real
    // clock has: fly a little so the agents' clock rate estimate is true.)
    n.fly(20);
    // One broadcast start to every agent component.
    let acks = n.command(0, COMPID, MavCmd::MAV_CMD_MISSION_START, P0);
    all_accepted(&acks, 3);
    let epochs: Vec<_> = (1..=3).map(|s| n.a(s).started.unwrap().epoch_us).collect();
    let spread = epochs.iter().max().unwrap() - epochs.iter().min().unwrap();
    assert!(spread < 5_000, "{epochs:?}");
    assert!(n.a(1).started.unwrap().unix, "SYSTEM_TIME gives Unix time");
    n.fly(50);
    // In GUIDED, assembling at the first waypoints.
    for v in &n.swarm.vehicles {
        assert_eq!(v.mode, Mode::Guided);
        assert!((v.state.pos - swarmgate::core::sim::Vec2::new(10.0, east(v.sysid))).norm() < 2.0);
    }
    n.fly(250);
    let e = n.errors();
    assert!(e.iter().all(|&d| d < 1.0), "slot errors {e:?}");
    for v in &n.swarm.vehicles {
        let end = swarmgate::core::sim::Vec2::new(30.0, east(v.sysid));
        assert!(
            (v.state.pos - end).norm() < 1.0,
            "{}: {}",
            v.sysid,
            v.state.pos
        );
    }
}

#[test]
fn a_restarted_agent_rejoins_in_phase_and_a_pilot_switch_is_respected() {
    let mut n = Net::new(3, "px4");
    for s in 1..=3u8 {
        let mut arm = [f32::NAN; 7];
        arm[0] = 1.0;
        assert_eq!(
            n.command(s, 1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm)[0].2,
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            n.command(s, 1, MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7])[0].2,
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    n.fly(60);
    // Way 1: the library formation (the default, FORM_ID -1).
    let acks = n.command(0, COMPID, MavCmd::MAV_CMD_MISSION_START, P0);
    all_accepted(&acks, 3);
    n.fly(400);
    assert!(n.swarm.vehicles.iter().all(|v| v.mode == Mode::Offboard));
    let e = n.errors();
    assert!(e.iter().all(|&d| d < 1.0), "slot errors {e:?}");
    // Agent 1 dies: its vehicle leaves OFFBOARD within COM_OF_LOSS_T.
    let saved = n.agents[0].take().unwrap().saved();
    n.fly(15);
    assert_eq!(n.swarm.vehicles[0].mode, Mode::Loiter);
    assert!(n.swarm.vehicles[1..]
        .iter()
        .all(|v| v.mode == Mode::Offboard));
    n.fly(50);
    // Restarted from its state (as --state does through JSON): the same
    // start, so the same slot at the same formation time.
    let saved: swarmgate::mav::companion::Saved =
        serde_json::from_str(&serde_json::to_string(&saved).unwrap()).unwrap();
    let o = options(3, "px4");
    let mut a = agent(1, &o);
    a.restore(&saved).unwrap();
    n.agents[0] = Some(a);
    n.fly(200);
    assert_eq!(n.swarm.vehicles[0].mode, Mode::Offboard);
    assert_eq!(n.a(1).started, saved.started);
    // Agents read the vehicle clock at the instant the broadcast arrives
    // from SYSTEM_TIME (a running clock, not a state stamp): they agree
    // to a few ms.
    let d = n
        .a(1)
        .started
        .unwrap()
        .epoch_us
        .abs_diff(n.a(2).started.unwrap().epoch_us);
    assert!(d < 5_000, "epochs {d} us apart");
    let e = n.errors();
    assert!(e.iter().all(|&d| d < 1.0), "slot errors after rejoin {e:?}");
    // A pilot takes vehicle 2 to AUTO.LOITER: its agent stands by.
    n.command(
        2,
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    n.fly(100);
    assert_eq!(n.swarm.vehicles[1].mode, Mode::Loiter);
    assert!(!n.a(2).engaged);
    assert!(n.a(1).engaged && n.a(3).engaged);
}

#[test]
fn the_formation_converges_with_20_percent_telemetry_and_setpoint_loss() {
    let mut means = vec![];
    for loss in [0.0, 0.2] {
        let mut n = Net::new(5, "ardupilot");
        n.launch_ardupilot(5);
        let acks = n.command(0, COMPID, MavCmd::MAV_CMD_MISSION_START, P0);
        all_accepted(&acks, 5);
        // From now on the agents' link loses frames both ways: the
        // telemetry they fly from and the setpoints they send.
        n.loss = loss;
        n.fly(300);
        let mut sum = 0.0;
        let mut k = 0;
        for _ in 0..100 {
            n.fly(1);
            let e = n.errors();
            sum += e.iter().sum::<f64>();
            k += e.len();
        }
        let mean = sum / k as f64;
        means.push(mean);
        assert!(n.swarm.vehicles.iter().all(|v| v.mode == Mode::Guided));
    }
    eprintln!(
        "mean distance to slot: lossless {:.3} m, 20% loss {:.3} m",
        means[0], means[1]
    );
    assert!(means[1] < 1.0, "{means:?}");
}
