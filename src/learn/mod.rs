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
use crate::core::sensors::{ObsSpec, SensorKind};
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

/// One vehicle's controller: its own instance, greedy on its own state
/// vector only (in the canonical frame when the state is `symmetric`, the
/// action turned back to the world). The weights are read-only, so the
/// instances made from one model share them in memory ([`shared`]): a
/// thousand private copies of the 55 KB network no longer fit any cache,
/// and every decision then streamed its weights from main memory.
///
/// [`shared`]: AgentPolicy::shared
pub struct AgentPolicy {
    net: std::sync::Arc<QNet>,
    sc: QScratch,
    spec: ObsSpec,
    buf: Vec<f32>,
}

impl AgentPolicy {
    pub fn new(net: QNet, spec: &ObsSpec) -> AgentPolicy {
        AgentPolicy::shared(std::sync::Arc::new(net), spec)
    }
    /// An instance over weights other instances also read.
    pub fn shared(net: std::sync::Arc<QNet>, spec: &ObsSpec) -> AgentPolicy {
        AgentPolicy {
            net,
            sc: QScratch::default(),
            spec: spec.clone(),
            buf: Vec::new(),
        }
    }
    /// Greedy action for a state vector.
    pub fn decide(&mut self, obs: &[f32]) -> Action {
        if !self.spec.symmetric {
            return self.net.greedy(obs, &mut self.sc);
        }
        self.buf.clear();
        self.buf.extend_from_slice(obs);
        let g = self.spec.canonicalise(&mut self.buf);
        g.to_world(self.net.greedy(&self.buf, &mut self.sc))
    }
}

impl Policy for AgentPolicy {
    fn act(&mut self, view: &VehicleView<'_>) -> Action {
        self.decide(view.obs)
    }
}
