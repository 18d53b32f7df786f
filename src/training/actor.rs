//! The acting side of training: the learned policy as a [`Policy`], kept current through a
//! watch channel the learner publishes to. Its actions are the agent's (`env::action`): the
//! twist from the actor, the gripper from the grasp critic where the task learns it.

use std::sync::Arc;

use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use tokio::sync::watch;

use crate::env::action::{AGENT_ACTION_DIM, env_action};
use crate::env::gripper::GripperCommand;
use crate::env::{Action, Observation};
use crate::rl::sac::Sac;
use crate::rollout::policy::Policy;
use crate::training::learner::PolicySnapshot;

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
    /// In `Sample` mode, the chance of a uniformly random gripper command (`extensions.grasp_epsilon`).
    grasp_epsilon: f64,
}

impl SacPolicy {
    pub fn new(snapshot: Arc<PolicySnapshot>, device: Device, mode: ActionMode) -> Self {
        Self {
            snapshot,
            updates: None,
            device,
            mode,
            rng: StdRng::seed_from_u64(0),
            random_actions_left: 0,
            grasp_epsilon: 0.0,
        }
    }

    /// Explores the gripper: in `Sample` mode, a uniformly random command with probability
    /// `epsilon` per step.
    pub fn with_grasp_epsilon(mut self, epsilon: f64) -> Self {
        self.grasp_epsilon = epsilon;
        self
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
            let random: Vec<f32> =
                (0..AGENT_ACTION_DIM).map(|_| self.rng.random_range(-1.0..=1.0)).collect();
            let gripper = match self.snapshot.grasp_critic {
                Some(_) => GripperCommand::ALL[self.rng.random_range(0..GripperCommand::COUNT)],
                None => GripperCommand::Close,
            };
            return env_action(&random, gripper);
        }
        let mut state = observation.state_vector();
        self.snapshot.normalizer.apply(&mut state);
        let dim = state.len();
        let states = Tensor::<2>::from_data(TensorData::new(state, [1, dim]), &self.device);
        // The gripper: the grasp critic's greedy command (HIL-SERL acts greedily on it, in
        // training and evaluation alike); "close" for tasks that lock the gripper.
        let gripper = match &self.snapshot.grasp_critic {
            Some(_)
                if self.mode == ActionMode::Sample
                    && self.grasp_epsilon > 0.0
                    && self.rng.random_bool(self.grasp_epsilon) =>
            {
                GripperCommand::ALL[self.rng.random_range(0..GripperCommand::COUNT)]
            }
            Some(critic) => critic.greedy(states.clone())[0],
            None => GripperCommand::Close,
        };
        let action = match self.mode {
            ActionMode::Mean => Sac::mean_action(&self.snapshot.actor, states),
            ActionMode::Sample => {
                let noise: Vec<f32> =
                    (0..AGENT_ACTION_DIM).map(|_| StandardNormal.sample(&mut self.rng)).collect();
                let noise = Tensor::<2>::from_data(
                    TensorData::new(noise, [1, AGENT_ACTION_DIM]),
                    &self.device,
                );
                Sac::sample_action(&self.snapshot.actor, states, noise)
            }
        };
        env_action(&action.into_data().try_to_vec::<f32>().expect("float actions"), gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::gripper::GripperCommand;

    /// A policy over a fresh learner for a learned-gripper task, acting on one observation.
    fn commands(mode: ActionMode, epsilon: f64, steps: usize) -> Vec<GripperCommand> {
        let mut config =
            crate::config::Config { task: crate::task::TaskName::Pick, ..Default::default() };
        config.sac.hidden_dims = vec![16, 16];
        let observation = Observation {
            tcp_in_base: nalgebra::Isometry3::identity(),
            tcp_velocity_in_base: [0.0; 6],
            gripper_width_m: 0.04,
            gripper_closed: false,
            joint_positions_rad: [0.0; 6],
            task_features: vec![0.1, 0.2],
            contact_force_n: 0.0,
            frames: Default::default(),
            image_features: None,
        };
        let dim = observation.state_vector().len();
        let learner = crate::training::learner::Learner::new(
            &config,
            dim,
            AGENT_ACTION_DIM,
            &[],
            &crate::nn::device::cpu(),
        )
        .unwrap();
        let mut policy =
            SacPolicy::new(Arc::new(learner.snapshot()), learner.sac.inner_device().clone(), mode)
                .with_grasp_epsilon(epsilon);
        policy.reset(5);
        (0..steps)
            .map(|_| GripperCommand::from_action(policy.act(&observation).gripper()))
            .collect()
    }

    #[test]
    fn the_gripper_explores_only_in_training_and_only_with_epsilon() {
        let count = |commands: &[GripperCommand], c: GripperCommand| {
            commands.iter().filter(|x| **x == c).count()
        };
        // Greedy: one command, whatever the critic's argmax is, in either mode.
        for mode in [ActionMode::Sample, ActionMode::Mean] {
            let greedy = commands(mode, 0.0, 50);
            assert!(greedy.iter().all(|c| *c == greedy[0]), "{mode:?}: {greedy:?}");
        }
        // Evaluation ignores epsilon.
        let mean = commands(ActionMode::Mean, 1.0, 50);
        assert!(mean.iter().all(|c| *c == mean[0]));
        // Epsilon 1 in training: uniform over the three (300 draws, each about 100).
        let explored = commands(ActionMode::Sample, 1.0, 300);
        for c in GripperCommand::ALL {
            assert!((70..=130).contains(&count(&explored, c)), "{c:?}: {}", count(&explored, c));
        }
    }
}
