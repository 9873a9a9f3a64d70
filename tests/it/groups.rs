//! Large swarms in one network: formations that scale to the swarm, groups
//! flying their own formations at their own origins, the compact spawn.

use mavlink::dialects::common::{MavCmd, MavMessage};
use swarmgate::config::sitl::SitlConfig;
use swarmgate::core::sim::closest_pair;
use swarmgate::mav::params::P;

use crate::swarm::{options, Gcs};

/// Launches, switches every vehicle to the formation mode (ArduCopter's
/// custom mode 23 here) and flies `steps` control steps.
fn fly_formation(g: &mut Gcs, steps: usize) {
    g.launch();
    g.ok(
        0,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.fly(steps);
}

fn statustexts(g: &Gcs) -> Vec<String> {
    crate::swarm_flight::statustexts(&g.rx)
}

#[test]
fn sixty_vehicles_fly_the_default_formation_from_a_compact_grid() {
    let o = options(60, "ardupilot");
    let mut g = Gcs::with(&o);
    // The spawn is a grid of 8 columns at 3 m, not a 177 m row.
    let spawn: Vec<_> = g.swarm.vehicles.iter().map(|v| v.state.pos).collect();
    let extent = spawn
        .iter()
        .flat_map(|p| [p.x.abs(), p.y.abs()])
        .fold(0.0, f64::max);
    assert!(extent <= 12.0, "spawn reaches {extent} m from home");
    assert!((closest_pair(&spawn).unwrap().0 - 3.0).abs() < 1e-9);
    fly_formation(&mut g, 900);
    let texts = statustexts(&g);
    assert!(
        !texts.iter().any(|t| t.contains("slots")),
        "a vehicle did not fit: {texts:?}"
    );
    // Every vehicle flies the scaling figure-eight for 60.
    for v in &g.swarm.vehicles {
        assert_eq!(v.params.value(P::FORM_N), 60.0);
    }
    let e = g.swarm.slot_errors();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let worst = e.iter().copied().fold(0.0, f64::max);
    assert!(
        mean < 0.5 && worst < 2.0,
        "mean {mean:.2} m, worst {worst:.2} m"
    );
    let pos: Vec<_> = g.swarm.vehicles.iter().map(|v| v.state.pos).collect();
    let (sep, i, j) = closest_pair(&pos).unwrap();
    assert!(sep > 1.0, "vehicles {i} and {j} are {sep:.2} m apart");
}

const GROUPS: &str = "[swarm]\nvehicles = 17\n\n[[group]]\nformation = \"figure-eight-5\"\nvehicles = 5\n\n[[group]]\nformation = \"ring\"\nvehicles = 12\norigin = [0.0, 80.0]\n";

#[test]
fn groups_fly_their_own_formations_at_their_own_origins() {
    let mut o = options(17, "ardupilot");
    o.config = SitlConfig::from_toml_str("groups.toml", GROUPS).unwrap();
    assert!(o.config.seats(&o.library).is_ok());
    let mut g = Gcs::with(&o);
    let v6 = &g.swarm.vehicles[5];
    assert_eq!(v6.params.value(P::FORM_SLOT), 0.0);
    assert_eq!(v6.params.value(P::FORM_N), 12.0);
    assert_eq!(v6.params.value(P::FORM_ORIG_E), 80.0);
    fly_formation(&mut g, 900);
    let e = g.swarm.slot_errors();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    assert!(mean < 0.5, "mean distance to slot {mean:.2} m ({e:?})");
    // The ring's twelve are around their origin, 80 m east; the
    // figure-eight's five around home.
    let centre = |r: std::ops::Range<usize>| {
        let n = r.len() as f64;
        g.swarm.vehicles[r]
            .iter()
            .map(|v| v.state.pos)
            .fold(swarmgate::core::sim::Vec2::zeros(), |a, p| a + p)
            / n
    };
    assert!((centre(5..17) - swarmgate::core::sim::Vec2::new(0.0, 80.0)).norm() < 1.0);
    assert!(centre(0..5).norm() < 6.0);
}

#[test]
fn a_group_its_formation_does_not_allow_is_refused_at_its_line() {
    let o = options(8, "ardupilot");
    let text = "[swarm]\nvehicles = 8\n\n[[group]]\nformation = \"ring\"\nvehicles = 3\n\n[[group]]\nformation = \"figure-eight-5\"\nvehicles = 5\n[[group]]\nformation = \"acute-star-5\"\nvehicles = 0\n";
    let e = SitlConfig::from_toml_str("g.toml", text).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("g.toml:13") && msg.contains("group[2].vehicles"),
        "{msg}"
    );
    let text = "[swarm]\nvehicles = 9\n\n[[group]]\nformation = \"ring\"\nvehicles = 3\n\n[[group]]\nformation = \"figure-eight-5\"\nvehicles = 6\n";
    let plan = SitlConfig::compile("g.toml", text, &Default::default()).unwrap();
    let errs = plan.config.seats(&o.library).unwrap_err();
    assert_eq!(errs.len(), 1);
    let err = plan.error(&errs[0].0, errs[0].1.clone());
    assert_eq!((err.line, err.key.as_str()), (10, "group[1].vehicles"));
    assert!(err.message.contains("for 5 vehicles, not 6"), "{err}");
}

#[test]
fn a_swarm_fewer_than_its_fixed_formations_slots_is_refused_by_its_flag() {
    let o = options(4, "ardupilot");
    let flags = swarmgate::config::sitl::SitlFlags {
        vehicles: Some(4),
        formation: Some("figure-eight-5".into()),
        ..Default::default()
    };
    let plan = SitlConfig::compile("g.toml", "", &flags).unwrap();
    let errs = plan.config.seats(&o.library).unwrap_err();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].0, "swarm.formation");
    assert!(errs[0].1.contains("for 5 vehicles, not 4"), "{errs:?}");
    // Five fly it; a scaling formation takes any count it allows.
    let mut five = plan.config.clone();
    five.swarm.vehicles = 5;
    assert!(five.seats(&o.library).is_ok());
    five.swarm.vehicles = 4;
    five.swarm.formation = "ring".into();
    assert!(five.seats(&o.library).is_ok());
}

#[test]
fn a_count_the_formation_does_not_allow_is_refused_over_mavlink_once() {
    let mut g = Gcs::new(3, "ardupilot");
    let ring = g.swarm.library.index_of("ring").unwrap();
    g.launch();
    g.set_param(1, "FORM_ID", ring as f32);
    g.set_param(1, "FORM_N", 1.0);
    g.take();
    for _ in 0..3 {
        g.send(swarmgate::mav::command_long(
            (1, 1),
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0,
        ));
    }
    // ArduCopter answers a mode change it refuses with FAILED.
    let acks: Vec<_> =
        g.rx.iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .collect();
    assert_eq!(
        acks,
        [mavlink::dialects::common::MavResult::MAV_RESULT_FAILED; 3]
    );
    let texts = statustexts(&g);
    let said: Vec<_> = texts.iter().filter(|t| t.contains("not 1")).collect();
    assert_eq!(said.len(), 1, "{texts:?}");
    // The same vehicle flies the ring with a count it allows.
    g.set_param(1, "FORM_N", 3.0);
    let acks = g.command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 23.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(
        acks[0].1.result,
        mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn a_swarm_split_into_groups_starts_each_group_beside_its_own_formation() {
    let o = options(600, "ardupilot");
    let cfgs = swarmgate::service::vehicle_configs(&o.config, &o.library, 0.1, 2.0, 0);
    assert_eq!(cfgs.len(), 600);
    let origins: Vec<[f64; 2]> = cfgs.iter().map(|c| c.seat.origin).collect();
    let mut groups = origins.clone();
    groups.dedup();
    assert!(groups.len() >= 3, "{groups:?}");
    let spacing = o.config.swarm.spacing;
    for g in &groups {
        let mine: Vec<_> = cfgs.iter().filter(|c| c.seat.origin == *g).collect();
        // A compact grid around the group's own origin: no vehicle further
        // from it than the grid's half diagonal.
        let side = (mine.len() as f64).sqrt().ceil() * spacing;
        for c in &mine {
            let d = ((c.spawn.x - g[0]).powi(2) + (c.spawn.y - g[1]).powi(2)).sqrt();
            assert!(
                d <= side,
                "spawn {:?} is {d:.0} m from its origin {g:?}",
                c.spawn
            );
        }
    }
    // Every start point is its own.
    let pts: Vec<_> = cfgs.iter().map(|c| c.spawn).collect();
    let (d, _, _) = closest_pair(&pts).unwrap();
    assert!(d >= spacing - 1e-9, "{d}");
}
