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

/// Recorded actions played back in order (a replay), then zero actions if the episode runs on.
pub struct ReplayPolicy {
    actions: Vec<Vec<f64>>,
    next: usize,
}

impl ReplayPolicy {
    pub fn new(actions: Vec<Vec<f64>>) -> Self {
        Self { actions, next: 0 }
    }
}

impl Policy for ReplayPolicy {
    fn reset(&mut self, _seed: u64) {
        self.next = 0;
    }

    fn act(&mut self, _observation: &Observation) -> Action {
        let mut action = [0.0; ACTION_DIM];
        if let Some(recorded) = self.actions.get(self.next) {
            for (a, r) in action.iter_mut().zip(recorded) {
                *a = *r;
            }
        }
        self.next += 1;
        Action(action)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_plays_its_actions_then_holds_still_and_restarts_on_reset() {
        let mut replay = ReplayPolicy::new(vec![
            vec![0.5; ACTION_DIM],
            vec![-1.0, 0.25, 0.0, 0.0, 0.0, 0.0, 1.0],
        ]);
        let observation = Observation::at_rest();
        assert_eq!(replay.act(&observation).0, [0.5; ACTION_DIM]);
        assert_eq!(replay.act(&observation).0, [-1.0, 0.25, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(replay.act(&observation).0, [0.0; ACTION_DIM]);
        replay.reset(0);
        assert_eq!(replay.act(&observation).0, [0.5; ACTION_DIM]);
    }
}
