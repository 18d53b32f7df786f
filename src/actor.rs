//! The acting side of training: the learned policy as a [`Policy`], kept current through a
//! watch channel the learner publishes to, and the conversion of recorded steps into replay
//! transitions.
//!
//! The agent's action space is the env's minus the gripper: in the paper's hybrid setting the
//! continuous actor outputs the 6-D end-effector twist and the gripper is handled apart (locked
//! closed for insertion; a grasp critic for the learned-gripper tasks, not built yet).

use std::sync::Arc;

use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use tokio::sync::watch;

use crate::env::{ACTION_DIM, Action, Observation};
use crate::learner::PolicySnapshot;
use crate::policy::Policy;
use crate::recording::StepRecord;
use crate::replay::Transition;
use crate::sac::Sac;

/// The actor network's output size: the TCP twist.
pub const AGENT_ACTION_DIM: usize = 6;
/// Gripper command sent with every learned action.
const GRIPPER_COMMAND: f64 = -1.0;

/// Agent action (twist) to env action (twist + gripper).
pub fn env_action(agent: &[f32]) -> Action {
    let mut a = [0.0; ACTION_DIM];
    for (out, v) in a.iter_mut().zip(agent) {
        *out = *v as f64;
    }
    a[ACTION_DIM - 1] = GRIPPER_COMMAND;
    Action(a)
}

/// Env action to agent action (drops the gripper).
pub fn agent_action(env: &[f64]) -> Vec<f32> {
    env[..AGENT_ACTION_DIM].iter().map(|v| *v as f32).collect()
}

/// A recorded step as a replay transition.
pub fn transition(step: &StepRecord) -> Transition {
    Transition {
        state: step.state.clone(),
        action: agent_action(&step.executed_action),
        reward: step.reward as f32,
        next_state: step.next_state.clone(),
        terminal: step.terminated,
        episode: step.episode,
        step: step.step,
        intervention: step.intervention,
        policy_action: step.policy_action.as_deref().map(agent_action),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// a = tanh(mu + sigma eps): training.
    Sample,
    /// a = tanh(mu): evaluation.
    Mean,
}

/// The learned policy on the actor's side.
pub struct SacPolicy {
    snapshot: Arc<PolicySnapshot>,
    updates: Option<watch::Receiver<Arc<PolicySnapshot>>>,
    device: Device,
    mode: ActionMode,
    rng: StdRng,
    /// Uniform random actions until this many `act` calls (the initial random transitions).
    random_actions_left: usize,
}

impl SacPolicy {
    pub fn new(snapshot: Arc<PolicySnapshot>, device: Device, mode: ActionMode) -> Self {
        Self { snapshot, updates: None, device, mode, rng: StdRng::seed_from_u64(0), random_actions_left: 0 }
    }

    /// Follows the learner: takes each newly published snapshot before the next action.
    pub fn following(mut self, updates: watch::Receiver<Arc<PolicySnapshot>>) -> Self {
        self.updates = Some(updates);
        self
    }

    /// Acts uniformly at random for the first `steps` actions.
    pub fn with_random_warmup(mut self, steps: usize) -> Self {
        self.random_actions_left = steps;
        self
    }

    pub fn learner_steps(&self) -> u64 {
        self.snapshot.learner_steps
    }

    fn refresh(&mut self) {
        if let Some(updates) = &mut self.updates
            && updates.has_changed().unwrap_or(false)
        {
            self.snapshot = updates.borrow_and_update().clone();
        }
    }
}

impl Policy for SacPolicy {
    fn reset(&mut self, seed: u64) {
        self.rng = StdRng::seed_from_u64(seed);
    }

    fn act(&mut self, observation: &Observation) -> Action {
        self.refresh();
        if self.random_actions_left > 0 {
            self.random_actions_left -= 1;
            let random: Vec<f32> = (0..AGENT_ACTION_DIM).map(|_| self.rng.random_range(-1.0..=1.0)).collect();
            return env_action(&random);
        }
        let mut state = observation.state_vector();
        self.snapshot.normalizer.apply(&mut state);
        let dim = state.len();
        let states = Tensor::<2>::from_data(TensorData::new(state, [1, dim]), &self.device);
        let action = match self.mode {
            ActionMode::Mean => Sac::mean_action(&self.snapshot.actor, states),
            ActionMode::Sample => {
                let noise: Vec<f32> = (0..AGENT_ACTION_DIM).map(|_| StandardNormal.sample(&mut self.rng)).collect();
                let noise = Tensor::<2>::from_data(TensorData::new(noise, [1, AGENT_ACTION_DIM]), &self.device);
                Sac::sample_action(&self.snapshot.actor, states, noise)
            }
        };
        env_action(&action.into_data().try_to_vec::<f32>().expect("float actions"))
    }
}
