//! The learned agent (the paper, sections 3-4): network, optimiser, replay,
//! DQN, presets, model files and the per-vehicle policy. `agent` knows
//! nothing of MAVLink: it sees state vectors and returns actions.

pub mod dqn;
pub mod kernels;
pub mod model;
pub mod nn;
pub mod optim;
pub mod preset;
pub mod replay;

use crate::core::policy::{Policy, VehicleView};
use crate::core::sensors::SensorKind;
use crate::core::sim::Action;
use dqn::{QNet, QScratch};
pub use preset::Preset;

/// The shipped models (one per sensor input), compiled
/// in so every command finds them without a path. Trained by
/// `scripts/train-models.sh`.
static SHIPPED_LOCALIZATION: &[u8] = include_bytes!("../../models/localization.safetensors");
static SHIPPED_LANDMARKS: &[u8] = include_bytes!("../../models/landmarks.safetensors");

/// The shipped model for a sensor.
pub fn shipped_model(sensor: SensorKind) -> Result<model::Model, model::ModelError> {
    let (name, bytes) = match sensor {
        SensorKind::Localization => (
            "<embedded>/models/localization.safetensors",
            SHIPPED_LOCALIZATION,
        ),
        SensorKind::Landmarks => ("<embedded>/models/landmarks.safetensors", SHIPPED_LANDMARKS),
    };
    model::Model::from_bytes(name, bytes)
}

/// One vehicle's controller: its own copy of the network, greedy on its
/// own state vector only.
pub struct AgentPolicy {
    net: QNet,
    sc: QScratch,
}

impl AgentPolicy {
    pub fn new(net: QNet) -> AgentPolicy {
        AgentPolicy {
            net,
            sc: QScratch::default(),
        }
    }
    /// Greedy action for a state vector.
    pub fn decide(&mut self, obs: &[f32]) -> Action {
        self.net.greedy(obs, &mut self.sc)
    }
}

impl Policy for AgentPolicy {
    fn act(&mut self, view: &VehicleView<'_>) -> Action {
        self.decide(view.obs)
    }
}
