//! swarmgate: a MAVLink 2 UAV swarm simulator and gateway whose vehicles are
//! driven into time-varying formations by deep-Q-network agents (Conde,
//! Llata, Torre-Ferrero). See ARCHITECTURE.md for the map.
//!
//! Data flows `formation` -> `sim` -> `sensors` -> policies (`policy`, later
//! `agent`) -> `eval`; `env` packages the first three as the training and
//! evaluation interface.

pub mod agent;
pub mod cli;
pub mod config;
pub mod diag;
pub mod env;
pub mod eval;
pub mod formation;
pub mod gateway;
pub mod mav;
pub mod plot;
pub mod policy;
pub mod rng;
pub mod sensors;
pub mod service;
pub mod sim;
pub mod swarm;
pub mod vehicle;
