//! Policies: anything that picks one of the paper's actions for one vehicle
//! at one control step. Each vehicle owns its own policy instance (the
//! paper's "a different controller instance on each UAV").
//!
//! A policy is handed a [`VehicleView`]: the learned agent reads only `obs`
//! (its own sensor and its own slot); the baselines may read the true state
//! and the slot track, which is what makes them references, not competitors
//! on equal terms (the oracle in particular knows the whole future).

pub mod beam;
pub mod classical;
mod columns;
pub mod oracle;
pub mod polish;
pub mod random;

use crate::core::formation::SlotTrack;
use crate::core::sim::{Action, SimParams, VehicleState};

pub use beam::{Beam, BeamSearch};
pub use classical::{Classical, ClassicalGains, SlotMotion};
pub use oracle::{Oracle, OracleSetting};
pub use random::RandomPolicy;

/// What one vehicle's controller may see at step `k`.
pub struct VehicleView<'a> {
    /// True state (the baselines' input; the agent uses `obs`).
    pub state: &'a VehicleState,
    /// The vehicle's slot index in the formation.
    pub slot: usize,
    /// Control step within the episode; the slot's current sample is `track.pos(slot, k)`.
    pub k: usize,
    /// The formation's slot trajectories, known in advance.
    pub track: &'a SlotTrack,
    /// The agent's state vector (sensor reading + own slot).
    pub obs: &'a [f32],
    pub params: &'a SimParams,
}

pub trait Policy: Send {
    /// Picks the action for this step.
    fn act(&mut self, view: &VehicleView<'_>) -> Action;
}

/// Every vehicle's controller of one swarm, deciding together for speed
/// only: vehicle `i`'s action must depend on `views[i]` and its own past
/// alone, exactly as if it had its own [`Policy`] instance.
pub trait SwarmPolicy: Send {
    /// Picks `out[i]` for `views[i]`, every vehicle at this step.
    fn act_all(&mut self, views: &[VehicleView<'_>], out: &mut [Action]);
}
