//! The time and address types every MAVLink machine shares. Time is always
//! injected: the machines below the service never read a clock.

/// Time since a clock's origin, microseconds. Which clock (link or
/// simulation) is said where each value is held.
pub type Micros = u64;

/// A MAVLink address (system, component): who a message is from or for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    pub sysid: u8,
    pub compid: u8,
}
