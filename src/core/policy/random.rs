//! The uniform random policy: the S = 0 reference of the normalised score.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Policy, VehicleView};
use crate::core::sim::Action;

pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    /// `seed` should be derived per episode and vehicle so runs reproduce.
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            rng: crate::core::rng::stream(seed, "random-policy", 0),
        }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _view: &VehicleView<'_>) -> Action {
        Action::from_index(self.rng.random_range(0..Action::COUNT))
    }
}
