//! The paper's world, with no I/O and no clock: the exact point-mass
//! simulation and reward, sensors and state vectors, formations (file text
//! -> compiled expressions -> sampled slot tracks), the episode environment,
//! seeded random streams and the baseline policies.

pub mod diag;
pub mod env;
pub mod formation;
pub mod generate;
pub mod policy;
pub mod rng;
pub mod sensors;
pub mod sim;
pub mod solo;
