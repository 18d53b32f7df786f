//! `[sac]`: RLPD-style SAC and HIL-SERL's grasp critic.

use serde::{Deserialize, Serialize};

use crate::util::validate::{
    FieldCheck, MAX_BATCH_SIZE, MAX_LEARNING_RATE, MAX_TEMPERATURE, MAX_WIDTH, at_least_one,
    in_open_closed,
};

/// RLPD-style SAC, shared by HIL-SERL and PACT (paper appendix, hyperparameter table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SacConfig {
    /// Discount factor gamma.
    pub gamma: f64,
    /// Target network update rate tau (Polyak).
    pub tau: f64,
    /// Batch size: half online, half demo (256 = 128 replay + 128 demo).
    pub batch_size: usize,
    /// Actor learning rate.
    pub actor_lr: f64,
    /// Critic learning rate.
    pub critic_lr: f64,
    /// Temperature learning rate.
    pub temperature_lr: f64,
    /// Adam epsilon, set explicitly (burn's default is 1e-5, PyTorch's and JAX's 1e-8).
    pub adam_epsilon: f64,
    /// SAC temperature initialisation alpha_0.
    pub initial_temperature: f64,
    /// Target entropy per action dimension: -|A|/2 overall.
    pub target_entropy_per_action_dim: f64,
    /// Critic ensemble size.
    pub critic_ensemble_size: usize,
    /// Actor / critic hidden sizes.
    pub hidden_dims: Vec<usize>,
    /// Critic-to-actor update ratio: critic steps per actor step.
    pub critic_actor_ratio: usize,
    /// Bounds of the actor's log standard deviation.
    pub log_std_range: [f64; 2],
    /// Subtract alpha log pi(a'|s') in the Bellman target (soft backup). Off, as the paper's
    /// Eq. 1 (r + gamma Q_tgt(s', a'), no entropy term) and HIL-SERL's agents
    /// (`backup_entropy=False`): the soft term would also shift Q away from the Monte Carlo
    /// return the critic-bias diagnostics compare it with.
    pub backup_entropy: bool,
    /// Grasp critic (learned-gripper tasks): reward added on steps whose gripper command
    /// changes the gripper's state (HIL-SERL's grasp_penalty).
    pub grasp_penalty: f64,
    /// Grasp critic learning rate (Adam, the critics' epsilon; target rate tau as above).
    pub grasp_critic_lr: f64,
}

impl Default for SacConfig {
    /// `[sac]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "sac")
    }
}

impl SacConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(("sac.gamma", format!("must be in [0, 1), got {}", self.gamma)));
        }
        in_open_closed("sac.tau", self.tau, 1.0)?;
        if !(2..=MAX_BATCH_SIZE).contains(&self.batch_size) {
            return Err((
                "sac.batch_size",
                format!(
                    "must be 2 (half online, half demo) to {MAX_BATCH_SIZE}, got {}",
                    self.batch_size
                ),
            ));
        }
        if self.hidden_dims.is_empty() || self.hidden_dims.iter().any(|&w| w == 0 || w > MAX_WIDTH)
        {
            return Err((
                "sac.hidden_dims",
                format!("must be one or more widths from 1 to {MAX_WIDTH}"),
            ));
        }
        if !(1..=16).contains(&self.critic_ensemble_size) {
            return Err((
                "sac.critic_ensemble_size",
                format!("must be 1 to 16, got {}", self.critic_ensemble_size),
            ));
        }
        at_least_one("sac.critic_actor_ratio", self.critic_actor_ratio)?;
        in_open_closed("sac.initial_temperature", self.initial_temperature, MAX_TEMPERATURE)?;
        for (field, lr) in [
            ("sac.actor_lr", self.actor_lr),
            ("sac.critic_lr", self.critic_lr),
            ("sac.temperature_lr", self.temperature_lr),
            ("sac.grasp_critic_lr", self.grasp_critic_lr),
        ] {
            in_open_closed(field, lr, MAX_LEARNING_RATE)?;
        }
        in_open_closed("sac.adam_epsilon", self.adam_epsilon, 1.0)?;
        if !(self.target_entropy_per_action_dim.abs() <= 10.0) {
            return Err((
                "sac.target_entropy_per_action_dim",
                format!("must be in [-10, 10], got {}", self.target_entropy_per_action_dim),
            ));
        }
        if !(self.grasp_penalty <= 0.0 && self.grasp_penalty > -1.0) {
            return Err((
                "sac.grasp_penalty",
                format!(
                    "must be in (-1, 0] (a small cost per gripper toggle), got {}",
                    self.grasp_penalty
                ),
            ));
        }
        if !(self.log_std_range[0] < self.log_std_range[1]) {
            return Err(("sac.log_std_range", "must be [min, max] with min < max".into()));
        }
        Ok(())
    }
}
