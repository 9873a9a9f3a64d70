//! swarmgate: a MAVLink 2 UAV swarm simulator and gateway whose vehicles are
//! driven into time-varying formations by deep-Q-network agents (Conde,
//! Llata, Torre-Ferrero). See ARCHITECTURE.md for the map.
//!
//! Six layers, each importing only those before it:
//! `core` (simulation, sensors, formations, environment, baseline policies)
//! -> `learn` (network, DQN, model bytes) -> `mav` (MAVLink machines, sans-IO)
//! -> `config` (files and flags compiled into validated plans, no I/O)
//! -> `service` (sockets, clocks, files) -> `app` (the commands).

pub mod app;
pub mod config;
pub mod core;
pub mod learn;
pub mod mav;
pub mod service;
