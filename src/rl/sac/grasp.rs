//! HIL-SERL's grasp critic: a discrete Q-network over the three gripper commands (0 close,
//! 1 stay, 2 open; `env::gripper`), for the tasks whose gripper the policy learns. The
//! continuous actor outputs the 6-D twist; the agent's gripper command is this critic's argmax.
//!
//! Read top to bottom: [`double_dqn_targets`] is the target (pure, on host slices),
//! [`GraspCritic::update`] one MSE step towards it, then a Polyak step of its own target
//! network. It shares nothing with the continuous critics and the actor but the batch: an
//! update of one never moves the other (tested).
//!
//! Beyond HIL-SERL (our extension of PACT's preference idea to the gripper): rows where the
//! operator's gripper command had another effect than the policy's proposal may carry a
//! large-margin loss ([`crate::pact::gripper::gripper_margin_loss`]), so that the critic
//! ranks the operator's command above the policy's at the states where they disagreed. The
//! TD target alone cannot: it credits the policy's wrong command with the value of the help it
//! summoned.

use burn::module::Module;
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use serde::Serialize;

use super::polyak_module;
use crate::env::gripper::GripperCommand;
use crate::nn::scalar;
use crate::nn::{Mlp, linear};
use crate::pact::gripper::gripper_margin_loss;

/// Q(s, .) over the gripper commands: the actor/critic MLP shape on the state, 3 outputs.
#[derive(Module, Debug)]
pub struct GraspQNetwork {
    trunk: Mlp,
    head: Linear,
}

impl GraspQNetwork {
    pub fn new(state_dim: usize, hidden: &[usize], rng: &mut StdRng, device: &Device) -> Self {
        let last = *hidden.last().expect("at least one hidden layer");
        Self {
            trunk: Mlp::new(state_dim, hidden, rng, device),
            head: linear(last, GripperCommand::COUNT, rng, device),
        }
    }

    /// [batch, 3]
    pub fn forward(&self, states: Tensor<2>) -> Tensor<2> {
        self.head.forward(self.trunk.forward(states))
    }

    /// The greedy command per state row.
    pub fn greedy(&self, states: Tensor<2>) -> Vec<GripperCommand> {
        let q = self.forward(states).into_data().try_to_vec::<f32>().expect("float q");
        q.chunks(GripperCommand::COUNT)
            .map(|row| GripperCommand::from_index(argmax(row)).expect("three outputs"))
            .collect()
    }
}

/// Index of the largest value (the first, on ties).
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = i;
        }
    }
    best
}

/// The double-DQN target per row:
/// `y = (r + grasp_penalty * toggled) + gamma (1 - done) Q_target(s', argmax_a Q(s', a))`:
/// the online network picks the next command, the target network values it. `next_online` and
/// `next_target` are row-major [rows, 3].
pub fn double_dqn_targets(
    rewards: &[f32],
    toggled: &[bool],
    terminals: &[f32],
    next_online: &[f32],
    next_target: &[f32],
    gamma: f64,
    grasp_penalty: f64,
) -> Vec<f32> {
    let n = GripperCommand::COUNT;
    (0..rewards.len())
        .map(|row| {
            let best = argmax(&next_online[row * n..(row + 1) * n]);
            let penalty = if toggled[row] { grasp_penalty } else { 0.0 };
            let bootstrap =
                gamma * (1.0 - terminals[row] as f64) * next_target[row * n + best] as f64;
            (rewards[row] as f64 + penalty + bootstrap) as f32
        })
        .collect()
}

/// What a grasp-critic step measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct GraspCriticMetrics {
    pub grasp_loss: f32,
    /// Mean Q(s, a) of the batch's commands.
    pub grasp_q_mean: f32,
    /// Mean double-DQN target.
    pub grasp_target_mean: f32,
    /// Fraction of the batch whose command toggled the gripper (penalised).
    pub grasp_toggle_ratio: f32,
    /// The margin loss on the rows with a gripper preference (measured whether or not it is
    /// applied; 0 without such rows).
    pub grasp_preference_loss: f32,
    /// Fraction of the batch with a gripper preference.
    pub grasp_preference_ratio: f32,
    /// Of those rows, the fraction whose greedy command has the operator's effect (is not
    /// dispreferred); 1 without such rows.
    pub grasp_preference_agreement: f32,
}

/// A batch's grasp-critic inputs: next to the states the continuous critics see, the
/// discrete command, the toggle flag, reward and termination per row (host side).
pub struct GraspInputs {
    pub actions: Vec<u8>,
    pub toggled: Vec<bool>,
    pub rewards: Vec<f32>,
    pub terminals: Vec<f32>,
    /// Per row, the commands the operator's is preferred to (bit mask; 0 = no preference).
    pub dispreferred: Vec<u8>,
    /// The margin loss: applied (weight lambda_g > 0) or only measured (weight 0).
    pub preference_weight: f64,
    pub preference_margin: f64,
}

/// The grasp critic, its target network and optimiser.
pub struct GraspCritic {
    /// Online network, on the autodiff device.
    pub network: GraspQNetwork,
    /// Target network (inner device).
    pub target: GraspQNetwork,
    optimizer: ModuleOptimizer,
    learning_rate: f64,
    tau: f64,
    gamma: f64,
    penalty: f64,
}

impl GraspCritic {
    pub fn new(
        state_dim: usize,
        config: &crate::rl::sac::config::SacConfig,
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        let network = GraspQNetwork::new(state_dim, &config.hidden_dims, rng, device);
        Self {
            target: network.valid(),
            network,
            optimizer: AdamConfig::new().with_epsilon(config.adam_epsilon as f32).init(),
            learning_rate: config.grasp_critic_lr,
            tau: config.tau,
            gamma: config.gamma,
            penalty: config.grasp_penalty,
        }
    }

    pub fn optimizer(&self) -> &ModuleOptimizer {
        &self.optimizer
    }

    pub fn set_optimizer(&mut self, optimizer: ModuleOptimizer) {
        self.optimizer = optimizer;
    }

    /// One MSE step of Q(s, a) towards the double-DQN target, then Polyak on the target
    /// network. `states` and `next_states` are the batch's (normalised, inner device).
    pub fn update(
        &mut self,
        states: Tensor<2>,
        next_states: Tensor<2>,
        inputs: &GraspInputs,
    ) -> GraspCriticMetrics {
        let rows = inputs.actions.len();
        let n = GripperCommand::COUNT;
        let host = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().expect("float q");
        let next_online = host(self.network.valid().forward(next_states.clone()));
        let next_target = host(self.target.forward(next_states));
        let targets = double_dqn_targets(
            &inputs.rewards,
            &inputs.toggled,
            &inputs.terminals,
            &next_online,
            &next_target,
            self.gamma,
            self.penalty,
        );
        let inner = states.device();
        let mut one_hot = vec![0.0f32; rows * n];
        for (row, action) in inputs.actions.iter().enumerate() {
            one_hot[row * n + usize::from(*action)] = 1.0;
        }
        // Constants on the inner device, as every batch tensor is.
        let one_hot = Tensor::<2>::from_data(TensorData::new(one_hot, [rows, n]), &inner);
        let y = Tensor::<2>::from_data(TensorData::new(targets.clone(), [rows, 1]), &inner);
        let q_all = self.network.forward(states);
        let q = (q_all.clone() * one_hot.clone()).sum_dim(1);
        let grasp_q_mean = scalar(q.clone().inner().mean());
        let mut loss = (q - y).powf_scalar(2.0).mean();
        let grasp_loss = scalar(loss.clone().inner());
        let preferred_rows: Vec<usize> =
            (0..rows).filter(|&r| inputs.dispreferred[r] != 0).collect();
        let (mut grasp_preference_loss, mut grasp_preference_agreement) = (0.0, 1.0);
        if !preferred_rows.is_empty() {
            let mask: Vec<f32> = inputs
                .dispreferred
                .iter()
                .flat_map(|m| (0..n).map(move |i| f32::from((m >> i) & 1)))
                .collect();
            let dispreferred = Tensor::<2>::from_data(TensorData::new(mask, [rows, n]), &inner);
            let margin = gripper_margin_loss(
                q_all.clone(),
                one_hot,
                dispreferred,
                inputs.preference_margin,
                preferred_rows.len(),
            );
            grasp_preference_loss = scalar(margin.clone().inner());
            let q_host = host(q_all.clone().inner());
            let agree = preferred_rows
                .iter()
                .filter(|&&r| {
                    inputs.dispreferred[r] & (1 << argmax(&q_host[r * n..(r + 1) * n])) == 0
                })
                .count();
            grasp_preference_agreement = agree as f32 / preferred_rows.len() as f32;
            if inputs.preference_weight > 0.0 {
                loss = loss + margin * inputs.preference_weight;
            }
        }
        let mut grads = loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &self.network);
        self.network = self.optimizer.step(self.learning_rate, self.network.clone(), grads);
        self.target = polyak_module(self.target.clone(), &self.network.valid(), self.tau);
        GraspCriticMetrics {
            grasp_loss,
            grasp_q_mean,
            grasp_target_mean: targets.iter().sum::<f32>() / rows.max(1) as f32,
            grasp_toggle_ratio: inputs.toggled.iter().filter(|t| **t).count() as f32
                / rows.max(1) as f32,
            grasp_preference_loss,
            grasp_preference_ratio: preferred_rows.len() as f32 / rows.max(1) as f32,
            grasp_preference_agreement,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_takes_the_first_of_ties() {
        assert_eq!(argmax(&[0.1, 0.3, 0.2]), 1);
        assert_eq!(argmax(&[0.5, 0.5, 0.1]), 0);
        assert_eq!(argmax(&[-1.0, -2.0, -0.5]), 2);
    }

    /// Worked by hand, gamma 0.9, penalty -0.02:
    /// row 0: online picks index 2 (0.7), target there 0.5: y = 0 + 0.9 * 0.5 = 0.45;
    /// row 1: toggled, online picks 0 (1.0), target 0.2: y = 0 - 0.02 + 0.9 * 0.2 = 0.16;
    /// row 2: terminal success: y = 1 (no bootstrap), toggled: 1 - 0.02 = 0.98.
    /// Note row 0: the target network's own max (0.9 at index 0) is not used: double DQN.
    #[test]
    fn double_dqn_target_by_hand() {
        let next_online = [0.1, 0.2, 0.7, 1.0, 0.0, 0.5, 0.3, 0.3, 0.3];
        let next_target = [0.9, 0.1, 0.5, 0.2, 0.8, 0.8, 5.0, 5.0, 5.0];
        let y = double_dqn_targets(
            &[0.0, 0.0, 1.0],
            &[false, true, true],
            &[0.0, 0.0, 1.0],
            &next_online,
            &next_target,
            0.9,
            -0.02,
        );
        let expected = [0.45, 0.16, 0.98];
        for (a, b) in y.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{y:?} vs {expected:?}");
        }
    }
}
