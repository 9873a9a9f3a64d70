//! Everything MAVLink that does no I/O: the frame codec, endpoint addresses,
//! routing, signing and fault queues, the per-vehicle micro-services
//! (parameters, missions), the vehicle machine, the companion agent and the
//! swarm that holds them. Time comes in as an argument everywhere. (Named
//! `mav` so that `mavlink` keeps meaning the codec crate.)

pub mod codec;
pub mod companion;
pub mod faults;
pub mod fence;
pub mod ftp;
pub mod lookahead;
pub mod mission;
pub mod params;
pub mod router;
pub mod signing;
pub mod swarm;
pub mod time;
pub mod timers;
pub mod url;
pub mod vehicle;

pub use ::mavlink::dialects::common as msg;

/// A COMMAND_LONG with its seven parameters as one array (the shape every
/// sender here has: agents, ground-station test clients).
pub fn command_long(
    target: (u8, u8),
    command: msg::MavCmd,
    p: [f32; 7],
    confirmation: u8,
) -> msg::MavMessage {
    msg::MavMessage::COMMAND_LONG(msg::COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target.0,
        target_component: target.1,
        confirmation,
    })
}
