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
pub mod rollout;
pub mod sparse;

use crate::core::policy::{Policy, VehicleView};
use crate::core::sensors::{ObsSpec, SensorKind, Square};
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
/// thousand private copies of a 55-190 KB network no longer fit any cache,
/// and every decision then streamed its weights from main memory.
///
/// Over an ensemble of independently trained networks that read one state
/// layout ([`ensemble`]), it decides by the greedy action of the members' Q
/// values summed in member order, so the decision is reproducible, and one
/// member decides exactly as a lone network does. Members trained from
/// different seeds err on different formations, and their sum errs less.
///
/// [`shared`]: AgentPolicy::shared
/// [`ensemble`]: AgentPolicy::ensemble
pub struct AgentPolicy {
    nets: Vec<std::sync::Arc<QNet>>,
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
        AgentPolicy::ensemble(vec![net], spec)
    }
    /// An instance over every member of a model file.
    pub fn of_model(m: &model::Model) -> AgentPolicy {
        AgentPolicy::ensemble(m.nets(), &m.info.obs)
    }
    /// An instance over an ensemble's members (at least one), in order.
    pub fn ensemble(nets: Vec<std::sync::Arc<QNet>>, spec: &ObsSpec) -> AgentPolicy {
        assert!(!nets.is_empty(), "an agent needs at least one network");
        AgentPolicy {
            nets,
            sc: QScratch::default(),
            spec: spec.clone(),
            buf: Vec::new(),
        }
    }

    /// The Q values of every action for a state vector already in the
    /// frame the members decide in, summed over the members in order.
    fn q_sum(&mut self, state: &[f32]) -> [f32; Action::COUNT] {
        let mut q = [0.0f32; Action::COUNT];
        for net in &self.nets {
            net.q_all(state, 1, &mut self.sc);
            for (sum, v) in q.iter_mut().zip(&self.sc.q) {
                *sum += *v;
            }
        }
        q
    }

    fn greedy(&mut self, state: &[f32]) -> Action {
        if let [net] = self.nets.as_slice() {
            return net.greedy(state, &mut self.sc);
        }
        Action::from_index(dqn::argmax(&self.q_sum(state)))
    }

    /// Greedy action for a state vector.
    pub fn decide(&mut self, obs: &[f32]) -> Action {
        if !self.spec.symmetric {
            return self.greedy(obs);
        }
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        buf.extend_from_slice(obs);
        let g = self.spec.canonicalise(&mut buf);
        let a = g.to_world(self.greedy(&buf));
        self.buf = buf;
        a
    }

    /// The members' summed Q values of the five actions (paper order) for
    /// a world-frame state, as [`decide`](Self::decide) ranks them.
    pub fn q_values(&mut self, obs: &[f32]) -> [f32; Action::COUNT] {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        buf.extend_from_slice(obs);
        let g = self.spec.canonicalise(&mut buf);
        let q = self.q_sum(&buf);
        self.buf = buf;
        let mut world = [0.0f32; Action::COUNT];
        for c in Action::ALL {
            world[g.to_world(c).index()] = q[c.index()];
        }
        world
    }
}

impl Policy for AgentPolicy {
    fn act(&mut self, view: &VehicleView<'_>) -> Action {
        self.decide(view.obs)
    }
}

/// The decisions of many agent instances over one model's weights, in one
/// forward pass per member: each vehicle's state vector is a row of the
/// batch. A row's result depends on that row alone, and is bit for bit what
/// [`AgentPolicy::decide`] gives on the same state (every kernel sums each
/// output in the same order whatever the row count, and members are summed
/// in member order), so batching changes how fast the agents decide, never
/// what: nothing one vehicle sees reaches another's decision. A single-row
/// forward loads every weight once per multiply-add; four rows share each
/// load.
pub struct AgentBatch {
    nets: Vec<std::sync::Arc<QNet>>,
    spec: ObsSpec,
    states: Vec<f32>,
    syms: Vec<Square>,
    actions: Vec<Action>,
    sc: QScratch,
    sum: Vec<f32>,
}

impl AgentBatch {
    pub fn new(net: std::sync::Arc<QNet>, spec: &ObsSpec) -> AgentBatch {
        AgentBatch::ensemble(vec![net], spec)
    }
    /// Rows decided by every member of a model file.
    pub fn of_model(m: &model::Model) -> AgentBatch {
        AgentBatch::ensemble(m.nets(), &m.info.obs)
    }
    /// Rows decided by an ensemble's members (at least one), in order.
    pub fn ensemble(nets: Vec<std::sync::Arc<QNet>>, spec: &ObsSpec) -> AgentBatch {
        assert!(!nets.is_empty(), "an agent needs at least one network");
        AgentBatch {
            nets,
            spec: spec.clone(),
            states: Vec::new(),
            syms: Vec::new(),
            actions: Vec::new(),
            sc: QScratch::default(),
            sum: Vec::new(),
        }
    }

    /// Starts a new round of decisions.
    pub fn clear(&mut self) {
        self.states.clear();
        self.syms.clear();
        self.actions.clear();
    }

    /// The state vector of the next row, for `ObsSpec::observe_at` to fill;
    /// its index is the number of rows before it.
    pub fn next_row(&mut self) -> &mut [f32] {
        let d = self.spec.dim();
        let at = self.states.len();
        self.states.resize(at + d, 0.0);
        self.syms.push(Square::default());
        &mut self.states[at..]
    }

    /// Row `row`'s state vector as filled (before [`decide`](Self::decide)
    /// turns it into the canonical frame).
    pub fn row(&self, row: usize) -> &[f32] {
        let d = self.spec.dim();
        &self.states[row * d..(row + 1) * d]
    }

    /// Decides every row (in the canonical frame when the spec is
    /// `symmetric`, the action turned back to the world).
    pub fn decide(&mut self) {
        let d = self.spec.dim();
        let rows = self.syms.len();
        for (row, g) in self.states.chunks_exact_mut(d).zip(&mut self.syms) {
            *g = self.spec.canonicalise(row);
        }
        self.actions.clear();
        if rows == 0 {
            return;
        }
        let q = if let [net] = self.nets.as_slice() {
            net.q_all(&self.states, rows, &mut self.sc);
            &self.sc.q
        } else {
            self.sum.clear();
            self.sum.resize(rows * Action::COUNT, 0.0);
            for net in &self.nets {
                net.q_all(&self.states, rows, &mut self.sc);
                for (s, v) in self.sum.iter_mut().zip(&self.sc.q) {
                    *s += *v;
                }
            }
            &self.sum
        };
        self.actions.extend(
            (q.chunks_exact(Action::COUNT).zip(&self.syms))
                .map(|(qr, g)| g.to_world(Action::from_index(dqn::argmax(qr)))),
        );
    }

    /// Row `row`'s action after [`decide`](Self::decide).
    pub fn action(&self, row: usize) -> Action {
        self.actions[row]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn an_ensemble_decides_by_its_members_summed_q() {
        let m = shipped_model(SensorKind::Localization).unwrap();
        let net = std::sync::Arc::new(m.net.clone());
        // A second member whose Q head favours `none` by far more than any
        // Q value: the sum must then always choose it.
        let mut biased = m.net.clone();
        let last = biased.mlp.shape.layers() - 1;
        let (_, b) = biased.mlp.shape.offsets(last);
        biased.mlp.params[b + Action::Idle.index()] += 1e6;
        let biased = std::sync::Arc::new(biased);
        let mut one = AgentPolicy::shared(net.clone(), &m.info.obs);
        let mut twice = AgentPolicy::ensemble(vec![net.clone(), net.clone()], &m.info.obs);
        let mut tilted = AgentPolicy::ensemble(vec![net, biased], &m.info.obs);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..500 {
            let s: Vec<f32> = (0..m.info.obs.dim())
                .map(|_| rng.random_range(-2.0..2.0))
                .collect();
            let a = one.decide(&s);
            seen.insert(a.index());
            assert_eq!(twice.decide(&s), a);
            let (q1, q2) = (one.q_values(&s), twice.q_values(&s));
            assert_eq!(
                q2,
                q1.map(|v| v + v),
                "twice one member sums to twice its Q"
            );
            assert_eq!(tilted.decide(&s), Action::Idle);
        }
        assert!(seen.len() > 1, "the states reach only {seen:?}");
    }

    #[test]
    fn batched_decisions_are_each_instances_own_bit_for_bit() {
        for sensor in [SensorKind::Localization, SensorKind::Landmarks] {
            let m = shipped_model(sensor).unwrap();
            let net = std::sync::Arc::new(m.net.clone());
            // A second member: the first one's weights, each moved a little.
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let mut other = m.net.clone();
            for w in &mut other.mlp.params {
                *w *= rng.random_range(0.8..1.2);
            }
            let other = std::sync::Arc::new(other);
            for nets in [vec![net.clone()], vec![net.clone(), other]] {
                let mut batch = AgentBatch::ensemble(nets.clone(), &m.info.obs);
                let mut one = AgentPolicy::ensemble(nets.clone(), &m.info.obs);
                let d = m.info.obs.dim();
                // Row counts around every kernel block size.
                for rows in [1, 3, 4, 5, 8, 9, 17, 250] {
                    let states: Vec<Vec<f32>> = (0..rows)
                        .map(|_| (0..d).map(|_| rng.random_range(-2.0..2.0)).collect())
                        .collect();
                    batch.clear();
                    for s in &states {
                        batch.next_row().copy_from_slice(s);
                    }
                    batch.decide();
                    let mut seen = std::collections::BTreeSet::new();
                    for (r, s) in states.iter().enumerate() {
                        assert_eq!(
                            batch.action(r),
                            one.decide(s),
                            "{sensor:?} {} member(s), row {r} of {rows}",
                            nets.len()
                        );
                        seen.insert(batch.action(r).index());
                    }
                    // Random states reach more than one action, so agreement
                    // above is not agreement on a constant.
                    if rows >= 17 {
                        assert!(seen.len() > 1, "{sensor:?}: one action for {rows} states");
                    }
                }
            }
        }
    }
}
