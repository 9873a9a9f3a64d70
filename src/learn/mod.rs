//! The learned agent (the paper, sections 3-4): network, optimiser, replay,
//! DQN, presets, model files and the per-vehicle policy. `agent` knows
//! nothing of MAVLink: it sees state vectors and returns actions.

pub mod dqn;
pub mod kernels;
pub mod model;
pub mod nn;
pub mod optim;
pub mod replay;

use serde::{Deserialize, Serialize};

use crate::core::policy::{Policy, VehicleView};
use crate::core::sensors::{Frame, ObsSpec, SensorKind};
use crate::core::sim::Action;
use dqn::{DqnConfig, Epsilon, Head, Init, Loss, QNet, QScratch};
use optim::OptimConfig;

/// A named learner configuration: hyper-parameters plus state layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    pub name: String,
    pub dqn: DqnConfig,
    pub frame: Frame,
    pub preview: Vec<usize>,
    #[serde(default)]
    pub slot_velocity: bool,
    #[serde(default)]
    pub fine_scale: Option<f64>,
    #[serde(default)]
    pub squash: bool,
}

impl Preset {
    /// The paper, exactly: absolute state, single-output network, RMSProp.
    pub fn paper() -> Preset {
        Preset {
            name: "paper".into(),
            dqn: DqnConfig::paper(),
            frame: Frame::Absolute,
            preview: vec![],
            slot_velocity: false,
            fine_scale: None,
            squash: false,
        }
    }

    /// What learns better and faster here; every change is listed in the README.
    pub fn tuned() -> Preset {
        let mut d = DqnConfig::paper();
        d.head = Head::Multi;
        d.init = Init::FanIn;
        d.optim = OptimConfig::Adam {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            lr_decay: 0.999_998,
            lr_min: 5e-5,
        };
        d.loss = Loss::Huber { delta: 1.0 };
        d.gamma = 0.98;
        d.batch = 64;
        d.target_sync = Some(1000);
        d.double = true;
        d.n_step = 3;
        d.epsilon = Epsilon {
            start: 1.0,
            end: 0.05,
            decay_episodes: 150,
        };
        d.updates_per_transition = 0.25;
        // The greedy policy swings between checkpoints 25 episodes apart;
        // validating and shipping a slow average of the weights (a window
        // of about 5000 updates) steadies it.
        d.polyak = Some(2e-4);
        Preset {
            name: "tuned".into(),
            dqn: d,
            frame: Frame::Relative,
            // Up to 4 s of the vehicle's own future slot: long enough to
            // start braking before a corner at 4.75 m/s (the acute star).
            preview: vec![2, 5, 10, 15, 20, 30, 40],
            slot_velocity: true,
            fine_scale: Some(1.0),
            squash: true,
        }
    }

    pub fn by_name(name: &str) -> Option<Preset> {
        match name {
            "paper" => Some(Preset::paper()),
            "tuned" => Some(Preset::tuned()),
            _ => None,
        }
    }

    pub fn obs_spec(&self, sensor: SensorKind, base: &ObsSpec) -> ObsSpec {
        ObsSpec {
            sensor,
            frame: self.frame,
            preview: self.preview.clone(),
            slot_velocity: self.slot_velocity,
            fine_scale: self.fine_scale,
            squash: self.squash,
            ..base.clone()
        }
    }
}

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
