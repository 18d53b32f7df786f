//! The acting side of training: the learned policy as a [`Policy`], kept current through a
//! watch channel the learner publishes to, and the conversion of recorded steps into replay
//! transitions.
//!
//! The agent's action space is the env's minus the gripper: in the paper's hybrid setting the
//! continuous actor outputs the 6-D end-effector twist and the gripper is handled apart:
//! locked closed for insertion and press, the grasp critic's greedy command for the
//! learned-gripper tasks (pick, pick & place, assembly).

use std::sync::Arc;

use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use tokio::sync::watch;

use crate::env::gripper::GripperCommand;
use crate::env::{ACTION_DIM, Action, Observation};
use crate::learner::PolicySnapshot;
use crate::pact::preference::dispreferred_gripper_commands;
use crate::policy::Policy;
use crate::recording::StepRecord;
use crate::replay::Transition;
use crate::sac::Sac;

/// The actor network's output size: the TCP twist.
pub const AGENT_ACTION_DIM: usize = 6;

/// Agent action (twist) and gripper command to env action.
pub fn env_action(agent: &[f32], gripper: GripperCommand) -> Action {
    let mut a = [0.0; ACTION_DIM];
    for (out, v) in a.iter_mut().zip(agent) {
        *out = *v as f64;
    }
    a[ACTION_DIM - 1] = gripper.action_value();
    Action(a)
}

/// The grasp critic's action for a recorded step: the executed command, except that an
/// operator's step that left the gripper as it was counts as "stay" (a person holding the
/// close button, or the scripted operator, changes nothing by it).
pub fn grasp_action(step: &StepRecord) -> GripperCommand {
    let command = GripperCommand::from_action(step.executed_action[ACTION_DIM - 1]);
    let operator_step = step.intervention || step.policy_action.is_none();
    if operator_step && !step.gripper_toggled { GripperCommand::Stay } else { command }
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
        grasp_action: grasp_action(step).index() as u8,
        gripper_toggled: step.gripper_toggled,
        dispreferred_grasp_actions: dispreferred_grasp_actions(step),
    }
}

/// The gripper commands an operator step prefers its own to (bit mask over the grasp critic's
/// indices; see [`dispreferred_gripper_commands`]): 0 on the policy's own steps, in
/// demonstrations (no policy ran) and where the policy's proposal had the operator's effect.
pub fn dispreferred_grasp_actions(step: &StepRecord) -> u8 {
    match (&step.policy_action, step.intervention) {
        (Some(policy), true) => dispreferred_gripper_commands(
            step.gripper_closed,
            grasp_action(step),
            GripperCommand::from_action(policy[ACTION_DIM - 1]),
        ),
        _ => 0,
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
    /// In `Sample` mode, the chance of a uniformly random gripper command (`sac.grasp_epsilon`).
    grasp_epsilon: f64,
}

impl SacPolicy {
    pub fn new(snapshot: Arc<PolicySnapshot>, device: Device, mode: ActionMode) -> Self {
        Self { snapshot, updates: None, device, mode, rng: StdRng::seed_from_u64(0), random_actions_left: 0, grasp_epsilon: 0.0 }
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
            let random: Vec<f32> = (0..AGENT_ACTION_DIM).map(|_| self.rng.random_range(-1.0..=1.0)).collect();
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
            Some(_) if self.mode == ActionMode::Sample && self.grasp_epsilon > 0.0 && self.rng.random_bool(self.grasp_epsilon) => {
                GripperCommand::ALL[self.rng.random_range(0..GripperCommand::COUNT)]
            }
            Some(critic) => critic.greedy(states.clone())[0],
            None => GripperCommand::Close,
        };
        let action = match self.mode {
            ActionMode::Mean => Sac::mean_action(&self.snapshot.actor, states),
            ActionMode::Sample => {
                let noise: Vec<f32> = (0..AGENT_ACTION_DIM).map(|_| StandardNormal.sample(&mut self.rng)).collect();
                let noise = Tensor::<2>::from_data(TensorData::new(noise, [1, AGENT_ACTION_DIM]), &self.device);
                Sac::sample_action(&self.snapshot.actor, states, noise)
            }
        };
        env_action(&action.into_data().try_to_vec::<f32>().expect("float actions"), gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::PoseRecord;

    /// An open gripper at step `t`: the policy proposed `policy`, the operator (if `intervening`)
    /// executed `executed`.
    fn step(intervening: bool, policy: Option<GripperCommand>, executed: GripperCommand, closed: bool) -> StepRecord {
        let action = |g: GripperCommand| {
            let mut a = vec![0.1; ACTION_DIM];
            a[ACTION_DIM - 1] = g.action_value();
            a
        };
        StepRecord {
            episode: 3,
            step: 7,
            state: vec![0.0; 4],
            proprio: vec![0.0; 7],
            policy_action: policy.map(action),
            executed_action: action(executed),
            intervention: intervening,
            takeover_start: false,
            takeover_reason: None,
            deviation_onset_step: None,
            reward: 0.0,
            terminated: false,
            truncated: false,
            next_state: vec![0.0; 4],
            next_proprio: vec![0.0; 7],
            tcp_in_base: PoseRecord { position_m: [0.0; 3], quaternion_wxyz: [1.0, 0.0, 0.0, 0.0] },
            contact_force_n: 0.0,
            workspace_clipped: false,
            gripper_toggled: executed.toggles(closed),
            gripper_closed: closed,
            frames: Default::default(),
            next_frames: Default::default(),
            body_poses_in_world: None,
        }
    }

    #[test]
    fn operator_steps_that_disagree_with_the_policy_carry_a_gripper_preference() {
        use GripperCommand::{Close, Open, Stay};
        // At the grasp point the operator closes while the policy would stay open.
        let t = transition(&step(true, Some(Stay), Close, false));
        assert_eq!((t.grasp_action, t.dispreferred_grasp_actions), (0, 0b110));
        // In transit the operator keeps it closed (its "close" changes nothing, so it is
        // "stay"), the policy would let go.
        let t = transition(&step(true, Some(Open), Close, true));
        assert_eq!((t.grasp_action, t.dispreferred_grasp_actions), (1, 0b100));
        // The policy's own step, a demonstration, and agreement: no preference.
        assert_eq!(transition(&step(false, Some(Open), Open, true)).dispreferred_grasp_actions, 0);
        assert_eq!(transition(&step(true, None, Close, false)).dispreferred_grasp_actions, 0);
        assert_eq!(transition(&step(true, Some(Close), Close, false)).dispreferred_grasp_actions, 0);
    }

    /// A policy over a fresh learner for a learned-gripper task, acting on one observation.
    fn commands(mode: ActionMode, epsilon: f64, steps: usize) -> Vec<GripperCommand> {
        let mut config = crate::config::Config { task: crate::task::TaskName::Pick, ..Default::default() };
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
        let learner = crate::learner::Learner::new(&config, dim, AGENT_ACTION_DIM, &[], &crate::device::cpu()).unwrap();
        let mut policy = SacPolicy::new(Arc::new(learner.snapshot()), learner.sac.inner_device().clone(), mode).with_grasp_epsilon(epsilon);
        policy.reset(5);
        (0..steps).map(|_| GripperCommand::from_action(policy.act(&observation).gripper())).collect()
    }

    #[test]
    fn the_gripper_explores_only_in_training_and_only_with_epsilon() {
        let count = |commands: &[GripperCommand], c: GripperCommand| commands.iter().filter(|x| **x == c).count();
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
