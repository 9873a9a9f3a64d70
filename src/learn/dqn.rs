//! Deep Q-learning (the paper, sections 3.5-4.3).
//!
//! One network learns from the transitions of every vehicle (they share one
//! replay memory); at run time each vehicle runs its own instance. The update,
//! step by step, for a minibatch of B transitions (s, a, r, s'):
//!
//! 1. Target: y = r + gamma * max_a' Q_target(s', a') (for n-step returns,
//!    r is the discounted sum of n rewards and gamma becomes gamma^n). With the paper's
//!    single-output network Q(s, a) this is a forward pass over B x 5 rows
//!    (every s' paired with every one-hot a'); with a multi-output head, B
//!    rows giving 5 values each. `Q_target` is the online network itself in
//!    the paper, a periodically synced copy when `target_sync` is set; with
//!    `double`, a' is chosen by the online network and valued by the target.
//! 2. Prediction: Q(s, a) for the B pairs, keeping activations.
//! 3. Loss: 0.5 (y - Q)^2 averaged over the batch (the paper's eq. 5), or
//!    Huber; dLoss/dQ = (Q - y) / B (clipped to +-delta for Huber).
//! 4. Backward through the network and one optimiser step.
//!
//! With demonstrations (`demo`, after DQfD: Hester et al., "Deep
//! Q-learning from Demonstrations", AAAI 2018), a second memory holds an
//! expert's transitions (never overwritten by the learner's own; it only
//! grows, with learner roll-in, see `app::demos`); a share of every minibatch comes from it,
//! and on those rows a large-margin loss
//! max_a [Q(s, a) + m (a != a_E)] - Q(s, a_E), weighted by lambda, joins the
//! TD loss, so the expert's action must lead every other by m.
//!
//! Episodes end on a time limit and time is not in the state, so the last
//! transition is bootstrapped like any other (no terminal mask), which is
//! also what the paper's loss says.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::nn::{Mlp, Workspace};
use super::optim::{OptimConfig, Optimizer};
use super::replay::{Batch, Replay};
use crate::core::sim::Action;

const A: usize = Action::COUNT;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Head {
    /// The paper: input = state + one-hot action, one output Q(s, a).
    Single,
    /// Input = state, one output per action.
    Multi,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Init {
    /// Keras "uniform": U(-scale, scale), zero biases (the paper).
    Uniform { scale: f32 },
    /// U(-sqrt(6 / fan_in), +sqrt(6 / fan_in)).
    FanIn,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Loss {
    /// 0.5 (y - Q)^2 (the paper's eq. 5).
    Mse,
    Huber {
        delta: f32,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Epsilon {
    pub start: f32,
    pub end: f32,
    /// Episodes over which epsilon goes linearly from start to end (0: constant start).
    pub decay_episodes: usize,
}

impl Epsilon {
    pub fn at(&self, episode: usize) -> f32 {
        if self.decay_episodes == 0 {
            return self.start;
        }
        let f = (episode as f32 / self.decay_episodes as f32).min(1.0);
        self.start + (self.end - self.start) * f
    }
}

/// Every hyper-parameter of a learner; presets are values of this type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnConfig {
    pub hidden: Vec<usize>,
    pub head: Head,
    pub init: Init,
    pub optim: OptimConfig,
    pub loss: Loss,
    pub gamma: f32,
    pub batch: usize,
    pub replay_capacity: usize,
    /// Random-policy transitions collected before learning starts.
    pub learn_start: usize,
    pub epsilon: Epsilon,
    /// Updates between target-network syncs; None = no target network.
    pub target_sync: Option<usize>,
    pub double: bool,
    /// Gradient updates per stored transition (the paper: one per agent step).
    pub updates_per_transition: f32,
    /// n-step returns (the paper: 1).
    pub n_step: usize,
    /// Polyak averaging of the online weights, fraction per update (None:
    /// the paper, the policy is the online network). The greedy policy of
    /// the online network swings between nearby checkpoints; the average is
    /// what is validated, kept and shipped.
    #[serde(default)]
    pub polyak: Option<f32>,
    /// Learning from an expert's demonstrations (None: none, the paper).
    #[serde(default)]
    pub demo: Option<Demo>,
    /// Potential-based reward shaping while learning (None: none, the
    /// paper). Evaluation and validation always score the paper's reward.
    #[serde(default)]
    pub shaping: Option<Shaping>,
}

/// Potential-based shaping (Ng, Harada and Russell, 1999): each learning
/// transition's reward r becomes r + gamma * phi(s') - phi(s) with
/// phi(s) = -per_metre * min(d(s), cap), d the distance to the slot. The
/// paper's reward is flat at -1 beyond 2 m, so far from a slot that runs
/// away no action looks better than another; the potential continues the
/// reward's slope beyond the clip. A potential-based term changes no
/// optimal policy of the discounted problem (the n-step sums telescope
/// the same way), only what the learner sees on its way there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shaping {
    /// The potential's slope in reward per metre.
    pub per_metre: f32,
    /// Distances past this many metres count as this far.
    pub cap: f32,
}

impl Shaping {
    fn phi(&self, d: f64) -> f32 {
        -self.per_metre * (d as f32).min(self.cap)
    }
    /// The shaped reward of one step from distance `d0` to `d1`.
    pub fn reward(&self, r: f32, d0: f64, d1: f64, gamma: f32) -> f32 {
        r + gamma * self.phi(d1) - self.phi(d0)
    }
}

/// The reward a learner stores: shaped when the config says so.
pub fn learning_reward(s: Option<Shaping>, r: f32, d0: f64, d1: f64, gamma: f32) -> f32 {
    s.map_or(r, |s| s.reward(r, d0, d1, gamma))
}

/// How demonstrations are gathered and used (the module doc says how the
/// loss uses them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demo {
    /// Episodes the demonstrator flies before training, every vehicle of
    /// each one contributing its transitions.
    pub episodes: usize,
    /// The demonstrator: the whole-episode beam-search oracle at this width.
    pub beam_width: usize,
    /// Updates on demonstrations alone before the first training episode.
    pub pretrain_updates: usize,
    /// Share of each minibatch drawn from the demonstrations afterwards.
    pub fraction: f32,
    /// The margin m by which the expert's action must lead.
    pub margin: f32,
    /// The weight lambda of the margin loss against the TD loss.
    pub weight: f32,
    /// Training episodes between rounds of learner roll-in (0: none): the
    /// learner flies each vehicle to a random step, the expert on from
    /// there, and the expert's part joins the demonstrations.
    #[serde(default)]
    pub rollin_every: usize,
    /// Episodes per roll-in round.
    #[serde(default)]
    pub rollin_episodes: usize,
    /// How much likelier a demonstration (or roll-in) episode is to fly a
    /// formation marked infeasible than a feasible one (1: all alike, as
    /// training episodes draw them).
    #[serde(default = "one")]
    pub infeasible_weight: f32,
    /// Who flies on from the hand-over in roll-in rounds: 0, the beam; n,
    /// the learner itself improved by rollouts of n steps (two candidate
    /// first actions, see `learn::rollout`), one step of approximate policy
    /// iteration per round.
    #[serde(default)]
    pub rollin_rollout: usize,
    /// The reach of the local search that polishes each demonstrator plan
    /// ([`crate::core::policy::polish`]); 0, the beam's plans as found.
    #[serde(default)]
    pub polish: usize,
}

fn one() -> f32 {
    1.0
}

impl DqnConfig {
    /// The paper, section 4, exactly.
    pub fn paper() -> DqnConfig {
        DqnConfig {
            hidden: vec![128, 64, 32],
            head: Head::Single,
            init: Init::Uniform { scale: 0.05 },
            optim: OptimConfig::Rmsprop {
                lr: 5e-6,
                rho: 0.9,
                eps: 1e-8,
            },
            loss: Loss::Mse,
            gamma: 0.95,
            batch: 16,
            replay_capacity: 1_000_000,
            learn_start: 10_000,
            epsilon: Epsilon {
                start: 0.5,
                end: 0.5,
                decay_episodes: 0,
            },
            target_sync: None,
            double: false,
            updates_per_transition: 1.0,
            n_step: 1,
            polyak: None,
            demo: None,
            shaping: None,
        }
    }

    pub fn sizes(&self, state_dim: usize) -> Vec<usize> {
        let mut s = vec![match self.head {
            Head::Single => state_dim + A,
            Head::Multi => state_dim,
        }];
        s.extend(&self.hidden);
        s.push(match self.head {
            Head::Single => 1,
            Head::Multi => A,
        });
        s
    }
}

/// A Q-function: the network plus how states and actions enter it.
#[derive(Debug, Clone, PartialEq)]
pub struct QNet {
    pub mlp: Mlp,
    pub head: Head,
    pub state_dim: usize,
}

/// Scratch for [`QNet`] evaluations, so nothing allocates per decision.
#[derive(Debug, Default, Clone)]
pub struct QScratch {
    ws: Workspace,
    input: Vec<f32>,
    pub q: Vec<f32>,
}

impl QNet {
    pub fn new(cfg: &DqnConfig, state_dim: usize, rng: &mut impl Rng) -> QNet {
        let sizes = cfg.sizes(state_dim);
        let mlp = match cfg.init {
            Init::Uniform { scale } => Mlp::uniform(&sizes, scale, rng),
            Init::FanIn => Mlp::fan_in(&sizes, rng),
        };
        QNet {
            mlp,
            head: cfg.head,
            state_dim,
        }
    }

    /// Q values of all actions for `rows` states: `sc.q` is [rows x 5].
    pub fn q_all(&self, states: &[f32], rows: usize, sc: &mut QScratch) {
        let d = self.state_dim;
        match self.head {
            Head::Single => {
                let y = self
                    .mlp
                    .forward_onehot(&states[..rows * d], rows, A, &mut sc.ws);
                sc.q.clear();
                sc.q.extend_from_slice(y);
            }
            Head::Multi => {
                let y = self.mlp.forward(&states[..rows * d], rows, &mut sc.ws);
                sc.q.clear();
                sc.q.extend_from_slice(y);
            }
        }
    }

    /// The greedy action for one state (ties: the first in the paper's order).
    pub fn greedy(&self, state: &[f32], sc: &mut QScratch) -> Action {
        self.q_all(state, 1, sc);
        Action::from_index(argmax(&sc.q[..A]))
    }
}

pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[best] {
            best = i;
        }
    }
    best
}

/// The learner: online (and target) network, optimiser, replay memory.
pub struct Dqn {
    pub cfg: DqnConfig,
    pub online: QNet,
    target: Option<QNet>,
    /// The Polyak average of `online` when `cfg.polyak` is set.
    averaged: Option<QNet>,
    opt: Optimizer,
    pub replay: Replay,
    /// The demonstrations, when given: only ever added to (learner roll-in).
    demos: Option<Replay>,
    rng: ChaCha8Rng,
    batch: Batch,
    sc_target: QScratch,
    sc_online: QScratch,
    sc_pred: QScratch,
    y: Vec<f32>,
    d_out: Vec<f32>,
    grad: Vec<f32>,
    pub updates: u64,
    /// Fractional update budget carried between transitions.
    credit: f32,
}

impl Dqn {
    pub fn new(cfg: DqnConfig, state_dim: usize, seed: u64) -> Dqn {
        let mut init_rng = crate::core::rng::stream(seed, "dqn-init", 0);
        let online = QNet::new(&cfg, state_dim, &mut init_rng);
        let target = cfg.target_sync.map(|_| online.clone());
        let averaged = cfg.polyak.map(|_| online.clone());
        let opt = Optimizer::new(cfg.optim, online.mlp.params.len());
        let replay = Replay::new(cfg.replay_capacity, state_dim);
        let n = online.mlp.params.len();
        Dqn {
            cfg,
            online,
            target,
            averaged,
            opt,
            replay,
            demos: None,
            rng: crate::core::rng::stream(seed, "dqn-sample", 0),
            batch: Batch::default(),
            sc_target: QScratch::default(),
            sc_online: QScratch::default(),
            sc_pred: QScratch::default(),
            y: Vec::new(),
            d_out: Vec::new(),
            grad: vec![0.0; n],
            updates: 0,
            credit: 0.0,
        }
    }

    /// The network whose greedy policy is validated and saved: the Polyak
    /// average when configured, else the online network.
    pub fn policy_net(&self) -> &QNet {
        self.averaged.as_ref().unwrap_or(&self.online)
    }

    pub fn learning(&self) -> bool {
        self.replay.len() >= self.cfg.learn_start
    }

    /// Stores a transition (return `r`, bootstrap discount `disc`: gamma for
    /// one step, gamma^n for n steps) and runs the updates it pays for;
    /// returns the summed loss and the number of updates run.
    pub fn observe(&mut self, s: &[f32], a: Action, r: f32, disc: f32, s2: &[f32]) -> (f64, u32) {
        self.replay.push(s, a.index() as u8, r, disc, s2);
        if !self.learning() {
            return (0.0, 0);
        }
        self.credit += self.cfg.updates_per_transition;
        let mut loss = 0.0;
        let mut n = 0;
        while self.credit >= 1.0 {
            self.credit -= 1.0;
            loss += self.update() as f64;
            n += 1;
        }
        (loss, n)
    }

    /// Hands the learner its demonstrations (see `DqnConfig::demo`).
    pub fn set_demonstrations(&mut self, demos: Replay) {
        self.demos = (!demos.is_empty()).then_some(demos);
    }

    /// The demonstration memory, to add to (None: none were given).
    pub fn demonstrations_mut(&mut self) -> Option<&mut Replay> {
        self.demos.as_mut()
    }

    /// Demonstration transitions held.
    pub fn demonstrations(&self) -> usize {
        self.demos.as_ref().map_or(0, Replay::len)
    }

    /// Updates on the demonstrations alone (DQfD's pre-training phase);
    /// returns the mean loss.
    pub fn pretrain(&mut self, updates: usize) -> f64 {
        if self.demos.is_none() || updates == 0 {
            return 0.0;
        }
        let b = self.cfg.batch;
        (0..updates)
            .map(|_| self.update_with(b) as f64)
            .sum::<f64>()
            / updates as f64
    }

    /// One minibatch update (steps 1-4 of the module doc); returns the loss.
    pub fn update(&mut self) -> f32 {
        let b = self.cfg.batch;
        let from_demos = match (&self.demos, self.cfg.demo) {
            (Some(_), Some(d)) => ((d.fraction * b as f32).round() as usize).min(b),
            _ => 0,
        };
        self.update_with(from_demos)
    }

    /// An update whose last `from_demos` rows are demonstrations.
    fn update_with(&mut self, from_demos: usize) -> f32 {
        let b = self.cfg.batch;
        self.batch.s.clear();
        self.batch.s2.clear();
        self.batch.a.clear();
        self.batch.r.clear();
        self.batch.disc.clear();
        let demos = self.demos.as_ref().filter(|_| from_demos > 0);
        let from_demos = if demos.is_some() { from_demos } else { 0 };
        if from_demos < b {
            self.replay
                .sample_more(b - from_demos, &mut self.rng, &mut self.batch);
        }
        if let Some(d) = demos {
            d.sample_more(from_demos, &mut self.rng, &mut self.batch);
        }
        // 1. targets
        let tnet = self.target.as_ref().unwrap_or(&self.online);
        tnet.q_all(&self.batch.s2, b, &mut self.sc_target);
        if self.cfg.double {
            self.online.q_all(&self.batch.s2, b, &mut self.sc_online);
        }
        self.y.clear();
        for j in 0..b {
            let qt = &self.sc_target.q[j * A..(j + 1) * A];
            let next = if self.cfg.double {
                qt[argmax(&self.sc_online.q[j * A..(j + 1) * A])]
            } else {
                qt.iter().copied().fold(f32::NEG_INFINITY, f32::max)
            };
            self.y.push(self.batch.r[j] + self.batch.disc[j] * next);
        }
        // 2. prediction with activations kept
        let d = self.online.state_dim;
        let mut loss = 0.0;
        self.d_out.clear();
        match self.online.head {
            Head::Single => {
                let sc = &mut self.sc_pred;
                sc.input.clear();
                for j in 0..b {
                    sc.input
                        .extend_from_slice(&self.batch.s[j * d..(j + 1) * d]);
                    let a = self.batch.a[j] as usize;
                    sc.input
                        .extend((0..A).map(|k| if k == a { 1.0 } else { 0.0 }));
                }
                let q = self.online.mlp.forward(&sc.input, b, &mut sc.ws);
                for (qj, yj) in q.iter().zip(&self.y) {
                    let (l, g) = loss_and_grad(self.cfg.loss, qj - yj);
                    loss += l;
                    self.d_out.push(g / b as f32);
                }
            }
            Head::Multi => {
                let sc = &mut self.sc_pred;
                let q = self.online.mlp.forward(&self.batch.s, b, &mut sc.ws);
                self.d_out.resize(b * A, 0.0);
                for j in 0..b {
                    let a = self.batch.a[j] as usize;
                    let (l, g) = loss_and_grad(self.cfg.loss, q[j * A + a] - self.y[j]);
                    loss += l;
                    self.d_out[j * A + a] = g / b as f32;
                }
                if let Some(demo) = self.cfg.demo.filter(|_| from_demos > 0) {
                    loss += margin_loss(q, &self.batch.a, b - from_demos..b, demo, &mut self.d_out);
                }
            }
        }
        // 3-4. backward and optimiser step
        self.online
            .mlp
            .backward(&self.d_out, &mut self.sc_pred.ws, &mut self.grad);
        self.opt.step(&mut self.online.mlp.params, &self.grad);
        if let (Some(tau), Some(avg)) = (self.cfg.polyak, self.averaged.as_mut()) {
            for (a, p) in avg.mlp.params.iter_mut().zip(&self.online.mlp.params) {
                *a += tau * (p - *a);
            }
        }
        self.updates += 1;
        if let (Some(every), Some(t)) = (self.cfg.target_sync, self.target.as_mut()) {
            if self.updates.is_multiple_of(every as u64) {
                t.mlp.params.copy_from_slice(&self.online.mlp.params);
            }
        }
        loss / b as f32
    }

    /// Epsilon-greedy action for one state (random before learning starts).
    pub fn act(&mut self, state: &[f32], epsilon: f32, rng: &mut impl Rng) -> Action {
        if !self.learning() || rng.random::<f32>() < epsilon {
            return Action::from_index(rng.random_range(0..A));
        }
        self.online.greedy(state, &mut self.sc_online)
    }

    pub fn learning_rate(&self) -> f32 {
        self.opt.learning_rate()
    }
}

/// DQfD's large-margin loss on rows `rows` of a multi-head output `q`
/// (the expert's actions in `expert`), its gradient added to `d_out`;
/// returns the summed loss, scaled like the TD loss (by 1 / batch).
fn margin_loss(
    q: &[f32],
    expert: &[u8],
    rows: std::ops::Range<usize>,
    demo: Demo,
    d_out: &mut [f32],
) -> f32 {
    let b = expert.len() as f32;
    let mut loss = 0.0;
    for j in rows {
        let ae = expert[j] as usize;
        let row = &q[j * A..(j + 1) * A];
        let (mut best, mut best_v) = (ae, row[ae]);
        for (a, &v) in row.iter().enumerate() {
            let v = if a == ae { v } else { v + demo.margin };
            if v > best_v {
                best = a;
                best_v = v;
            }
        }
        loss += demo.weight * (best_v - row[ae]);
        if best != ae {
            d_out[j * A + best] += demo.weight / b;
            d_out[j * A + ae] -= demo.weight / b;
        }
    }
    loss
}

/// (loss, dLoss/dQ) for the error e = Q - y.
fn loss_and_grad(loss: Loss, e: f32) -> (f32, f32) {
    match loss {
        Loss::Mse => (0.5 * e * e, e),
        Loss::Huber { delta } => {
            if e.abs() <= delta {
                (0.5 * e * e, e)
            } else {
                (delta * (e.abs() - 0.5 * delta), delta * e.signum())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn shaping_telescopes_over_a_trajectory_and_slopes_beyond_the_clip() {
        let sh = Shaping {
            per_metre: 1.0,
            cap: 20.0,
        };
        let g = 0.98f32;
        // distances along a trajectory, and the paper's rewards there
        let d = [25.0, 18.0, 9.0, 3.0, 1.5, 0.5];
        let r: Vec<f32> = d[1..]
            .iter()
            .map(|&x| crate::core::sim::reward_from_distance(x) as f32)
            .collect();
        let (mut plain, mut shaped, mut disc) = (0.0f32, 0.0f32, 1.0f32);
        for k in 0..r.len() {
            plain += disc * r[k];
            shaped += disc * sh.reward(r[k], d[k], d[k + 1], g);
            disc *= g;
        }
        // sum of shaped = sum of plain + g^n phi(s_n) - phi(s_0)
        let phi = |x: f64| -(x.min(20.0) as f32);
        let want = plain + disc * phi(d[d.len() - 1]) - phi(d[0]);
        assert!((shaped - want).abs() < 1e-4, "{shaped} vs {want}");
        // beyond the clip the plain reward is flat; the shaped one is not
        assert_eq!(r[0], r[1]);
        assert!(sh.reward(-1.0, 10.0, 9.0, g) > sh.reward(-1.0, 10.0, 11.0, g));
        // without shaping a learner stores the paper's reward
        assert_eq!(learning_reward(None, 0.5, 3.0, 2.0, g), 0.5);
    }

    use super::*;

    #[test]
    fn single_and_multi_heads_give_five_values() {
        for head in [Head::Single, Head::Multi] {
            let mut cfg = DqnConfig::paper();
            cfg.head = head;
            let mut r = crate::core::rng::stream(0, "t", 0);
            let q = QNet::new(&cfg, 6, &mut r);
            let mut sc = QScratch::default();
            q.q_all(&[0.1; 12], 2, &mut sc);
            assert_eq!(sc.q.len(), 10);
            assert_eq!(sc.q[..5], sc.q[5..]);
        }
    }

    /// The paper's learner on a one-step problem: gamma 0, a small replay
    /// memory that starts learning after 50 transitions.
    fn one_step_cfg() -> DqnConfig {
        let mut cfg = DqnConfig::paper();
        cfg.gamma = 0.0;
        cfg.learn_start = 50;
        cfg.replay_capacity = 1000;
        cfg
    }

    /// Adam at 1e-3 without decay, for the small learning tests.
    fn plain_adam() -> OptimConfig {
        OptimConfig::Adam {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            lr_decay: 1.0,
            lr_min: 0.0,
        }
    }

    #[test]
    fn dqn_learns_a_one_step_bandit() {
        // Reward 1 for action 2, 0 otherwise, gamma 0: Q(s, 2) must become the greedy choice.
        let mut cfg = one_step_cfg();
        cfg.optim = plain_adam();
        let mut dqn = Dqn::new(cfg, 2, 3);
        let mut rng = crate::core::rng::stream(0, "bandit", 0);
        for _ in 0..3000 {
            let s = [rng.random::<f32>(), rng.random::<f32>()];
            let a = Action::from_index(rng.random_range(0..5));
            let r = if a == Action::PosY { 1.0 } else { 0.0 };
            dqn.observe(&s, a, r, 0.0, &s);
        }
        let mut sc = QScratch::default();
        assert_eq!(dqn.online.greedy(&[0.5, 0.5], &mut sc), Action::PosY);
        assert!((sc.q[2] - 1.0).abs() < 0.2, "{:?}", sc.q);
        // Without averaging the policy is the online network itself.
        assert_eq!(dqn.policy_net().mlp.params, dqn.online.mlp.params);
    }

    #[test]
    fn polyak_average_trails_the_online_network() {
        let mut cfg = one_step_cfg();
        cfg.polyak = Some(0.01);
        let mut dqn = Dqn::new(cfg, 2, 3);
        let init = dqn.policy_net().mlp.params.clone();
        let mut rng = crate::core::rng::stream(0, "polyak", 0);
        for _ in 0..1000 {
            let s = [rng.random::<f32>(), rng.random::<f32>()];
            let a = Action::from_index(rng.random_range(0..5));
            dqn.observe(&s, a, 1.0, 0.0, &s);
        }
        assert!(dqn.updates > 500);
        let (avg, online) = (&dqn.policy_net().mlp.params, &dqn.online.mlp.params);
        let dist =
            |a: &[f32], b: &[f32]| -> f32 { a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum() };
        // Between the start and the online weights, nearer the online ones
        // after many time constants (1 / 0.01 updates each).
        assert!(dist(avg, online) > 0.0);
        assert!(
            dist(avg, online) < dist(&init, online),
            "the average moved towards the online network"
        );
    }

    #[test]
    fn demonstrations_make_the_experts_action_lead_by_the_margin() {
        // Every reward is 0, so TD alone has no reason to prefer any
        // action; the margin loss must make the expert's (PosY) greedy.
        let mut cfg = one_step_cfg();
        cfg.head = Head::Multi;
        cfg.demo = Some(Demo {
            episodes: 1,
            beam_width: 1,
            pretrain_updates: 0,
            fraction: 0.5,
            margin: 0.5,
            weight: 1.0,
            rollin_every: 0,
            rollin_episodes: 0,
            rollin_rollout: 0,
            infeasible_weight: 1.0,
            polish: 0,
        });
        cfg.optim = plain_adam();
        let mut dqn = Dqn::new(cfg, 2, 5);
        let mut rng = crate::core::rng::stream(0, "demo", 0);
        let mut demos = Replay::new(500, 2);
        for _ in 0..500 {
            let s = [rng.random::<f32>(), rng.random::<f32>()];
            demos.push(&s, Action::PosY.index() as u8, 0.0, 0.0, &s);
        }
        dqn.set_demonstrations(demos);
        assert_eq!(dqn.demonstrations(), 500);
        dqn.pretrain(1500);
        let mut sc = QScratch::default();
        for s in [[0.2, 0.7], [0.9, 0.1]] {
            assert_eq!(dqn.online.greedy(&s, &mut sc), Action::PosY, "{:?}", sc.q);
            let lead = sc.q[2]
                - (0..5)
                    .filter(|&a| a != 2)
                    .map(|a| sc.q[a])
                    .fold(f32::MIN, f32::max);
            assert!(
                lead > 0.3,
                "the expert's action leads by {lead}: {:?}",
                sc.q
            );
        }
        // Mixed batches afterwards: agent transitions with reward 0 too.
        for _ in 0..200 {
            let s = [rng.random::<f32>(), rng.random::<f32>()];
            dqn.observe(&s, Action::Idle, 0.0, 0.0, &s);
        }
        assert_eq!(dqn.online.greedy(&[0.5, 0.5], &mut sc), Action::PosY);
    }

    #[test]
    fn huber_gradient_is_clipped() {
        assert_eq!(loss_and_grad(Loss::Huber { delta: 1.0 }, 3.0), (2.5, 1.0));
        assert_eq!(loss_and_grad(Loss::Mse, -2.0), (2.0, -2.0));
    }

    #[test]
    fn epsilon_schedule() {
        let e = Epsilon {
            start: 1.0,
            end: 0.1,
            decay_episodes: 10,
        };
        assert_eq!(e.at(0), 1.0);
        assert!((e.at(5) - 0.55).abs() < 1e-6);
        assert!((e.at(50) - 0.1).abs() < 1e-6);
    }
}
