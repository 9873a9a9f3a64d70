//! `swarmgate sitl --demo`: a built-in pilot that does what a GCS user
//! would (GUIDED, arm, take off, formation mode) so a newcomer sees the
//! swarm fly without a ground station. It drives vehicles through the
//! same command handlers a GCS reaches, not through back doors.

use ::mavlink::dialects::common::{MavCmd, MavResult};

use crate::mav::params::P;
use crate::mav::swarm::Swarm;
use crate::mav::vehicle::{Command, Flavour, Mode};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Start,
    Climbing,
    Formation,
}

pub struct DemoPilot {
    stage: Vec<Stage>,
}

fn cmd(command: MavCmd, p: [f32; 7]) -> Command {
    Command {
        command,
        p,
        int_xy: None,
    }
}

impl DemoPilot {
    pub fn new(n: usize) -> DemoPilot {
        DemoPilot {
            stage: vec![Stage::Start; n],
        }
    }

    pub fn tick(&mut self, swarm: &mut Swarm, link_us: u64) {
        for i in 0..self.stage.len() {
            match self.stage[i] {
                Stage::Start => {
                    let f = swarm.vehicles[i].cfg.flavour;
                    let guided = f.encode_mode(Mode::Guided);
                    // ArduPilot numbers go in param2; PX4 packs main/sub.
                    let (p2, p3) = match f {
                        crate::mav::vehicle::Flavour::ArduPilot => (guided as f32, 0.0),
                        crate::mav::vehicle::Flavour::Px4 => (3.0, 0.0),
                    };
                    swarm.local_command(
                        link_us,
                        i,
                        cmd(
                            MavCmd::MAV_CMD_DO_SET_MODE,
                            [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
                        ),
                    );
                    let a = swarm.local_command(
                        link_us,
                        i,
                        cmd(
                            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                        ),
                    );
                    // ArduPilot reads param7 as the height above home;
                    // PX4 reads it as AMSL, and NaN as MIS_TAKEOFF_ALT.
                    let alt = match swarm.vehicles[i].cfg.flavour {
                        Flavour::ArduPilot => {
                            swarm.vehicles[i].params.value(P::MIS_TAKEOFF_ALT) as f32
                        }
                        Flavour::Px4 => f32::NAN,
                    };
                    let t = swarm.local_command(
                        link_us,
                        i,
                        cmd(
                            MavCmd::MAV_CMD_NAV_TAKEOFF,
                            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt],
                        ),
                    );
                    if a == MavResult::MAV_RESULT_ACCEPTED && t == MavResult::MAV_RESULT_ACCEPTED {
                        self.stage[i] = Stage::Climbing;
                    }
                }
                Stage::Climbing => {
                    let v = &swarm.vehicles[i];
                    if v.alt >= 0.9 * v.params.value(P::MIS_TAKEOFF_ALT) {
                        // All vehicles that reach altitude in the same step
                        // start together; later ones join the running
                        // formation in phase.
                        let f = v.cfg.flavour;
                        let (p2, p3) = match f {
                            crate::mav::vehicle::Flavour::ArduPilot => {
                                (f.encode_mode(Mode::Formation) as f32, 0.0)
                            }
                            crate::mav::vehicle::Flavour::Px4 => (4.0, 8.0),
                        };
                        let r = swarm.local_command(
                            link_us,
                            i,
                            cmd(
                                MavCmd::MAV_CMD_DO_SET_MODE,
                                [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
                            ),
                        );
                        if r == MavResult::MAV_RESULT_ACCEPTED {
                            self.stage[i] = Stage::Formation;
                        }
                    }
                }
                Stage::Formation => {}
            }
        }
    }
}

/// Up to this many vehicles the progress line lists each one's distance.
const LIST_VEHICLES_MAX: usize = 20;

/// One log line: the mean and largest distance to the slot, the closest two
/// airborne vehicles (across networks: they share the sky), and each
/// vehicle's distance for a small swarm (`NET/SYSID` when there are
/// several networks).
pub fn log_progress(swarms: &[&Swarm]) {
    let several = swarms.len() > 1;
    let (mut errs, mut labels, mut airborne) = (vec![], vec![], vec![]);
    for (k, s) in swarms.iter().enumerate() {
        for (v, e) in s.vehicles.iter().zip(s.slot_errors()) {
            errs.push(e);
            labels.push(if several {
                format!("{k}/{}", v.sysid)
            } else {
                v.sysid.to_string()
            });
            if v.in_air() {
                airborne.push(v.state.pos);
            }
        }
    }
    let mean = errs.iter().sum::<f64>() / errs.len().max(1) as f64;
    let worst = errs.iter().copied().fold(0.0, f64::max);
    let sep = crate::core::sim::closest_pair(&airborne)
        .map(|(d, _, _)| format!("{d:.2}"))
        .unwrap_or_else(|| "-".into());
    let per: Vec<String> = if errs.len() <= LIST_VEHICLES_MAX {
        labels
            .iter()
            .zip(&errs)
            .map(|(l, e)| format!("{l}:{e:.2}"))
            .collect()
    } else {
        vec![format!("({} vehicles)", errs.len())]
    };
    let first = swarms.first();
    let mode = first
        .and_then(|s| s.vehicles.first())
        .map(|v| v.cfg.flavour.mode_name(v.mode))
        .unwrap_or("-");
    tracing::info!(
        t = format!("{:.1}s", first.map_or(0, |s| s.sim_us) as f64 * 1e-6),
        mode,
        mean_m = format!("{mean:.2}"),
        max_m = format!("{worst:.2}"),
        min_separation_m = sep,
        "distance to slot ({}:m) {}",
        if several { "net/sysid" } else { "sysid" },
        per.join(" ")
    );
}
