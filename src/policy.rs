//! Whatever proposes actions from observations. The learned SAC actor implements this too;
//! the simple policies here exercise the operator and the rollout loop without a learner.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::env::{ACTION_DIM, Action, Observation};

pub trait Policy {
    /// A new episode starts.
    fn reset(&mut self, seed: u64);
    fn act(&mut self, observation: &Observation) -> Action;
}

/// Uniform random actions in [-1, 1] (gripper included).
pub struct RandomPolicy {
    rng: StdRng,
}

impl RandomPolicy {
    pub fn new() -> Self {
        Self { rng: StdRng::seed_from_u64(0) }
    }
}

impl Default for RandomPolicy {
    fn default() -> Self {
        Self::new()
    }
}

impl Policy for RandomPolicy {
    fn reset(&mut self, seed: u64) {
        self.rng = StdRng::seed_from_u64(seed);
    }

    fn act(&mut self, _observation: &Observation) -> Action {
        Action(std::array::from_fn(|_| self.rng.random_range(-1.0..=1.0)))
    }
}

/// The same action every step: a deliberately biased policy (say, drifting sideways).
pub struct ConstantPolicy(pub Action);

impl Policy for ConstantPolicy {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, _observation: &Observation) -> Action {
        self.0
    }
}

/// The scripted policies `pact rollout` offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScriptedPolicy {
    /// Uniform random actions.
    Random,
    /// Drifts sideways (+y) and slightly up: the operator has to take over.
    Biased,
}

impl std::fmt::Display for ScriptedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ScriptedPolicy::Random => "random",
            ScriptedPolicy::Biased => "biased",
        })
    }
}

impl ScriptedPolicy {
    pub fn build(self) -> Box<dyn Policy> {
        match self {
            ScriptedPolicy::Random => Box::new(RandomPolicy::new()),
            ScriptedPolicy::Biased => {
                let mut action = [0.0; ACTION_DIM];
                action[1] = 0.6;
                action[2] = 0.2;
                action[6] = -1.0;
                Box::new(ConstantPolicy(Action(action)))
            }
        }
    }
}
