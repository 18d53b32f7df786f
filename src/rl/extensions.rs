//! `[extensions]`: the options beyond the paper and HIL-SERL, fenced here. Each is off by
//! default and each was added for a measured reason on the tasks that set it (their embedded
//! configs say what it measured; docs/lab/pick-place-2026-12-16.md has the runs). What they do
//! lives in their own modules: the policy average in `rl::sac::average`, gripper exploration in
//! `training::actor`, the takeover penalty in `training::learner`, the gripper's margin loss in
//! `pact::gripper`.

use serde::{Deserialize, Serialize};

use crate::util::validate::{FieldCheck, MAX_LOSS_WEIGHT};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtensionsConfig {
    /// Rate of an exponential moving average of the actor's (and the grasp critic's)
    /// parameters, `avg <- rate * online + (1 - rate) * avg` after every actor step, which
    /// evaluations, the best checkpoint and `pact eval` run instead of the online networks
    /// (training still acts with the online ones); 0: off, as the paper and HIL-SERL deploy the
    /// online actor. On pick & place, seed 0's online policy swung 2.5 times as much between
    /// periodic evaluations and averaged 7 points lower over the last 15,000 env steps.
    pub policy_average_rate: f64,
    /// With a policy average, also evaluate the online policy at every periodic evaluation, on
    /// the same seeds (`online_success_rate` in the eval curve): what the averaging changes, at
    /// twice the evaluation time.
    pub evaluate_online_policy: bool,
    /// Exploration of the gripper in training: with this probability per step the agent's
    /// gripper command is drawn uniformly from close / stay / open instead of the grasp
    /// critic's argmax (HIL-SERL acts greedily: 0). Evaluation is always greedy. On pick &
    /// place the operator always released the object itself, so a greedy grasp critic never
    /// tried "open" over the plate.
    pub grasp_epsilon: f64,
    /// Reward taken off the policy's last step before each takeover (RLIF's intervention
    /// reward, added to the task reward; 0: off). With a sparse task reward and an operator
    /// who finishes what the policy leaves, a stall that summons the operator is otherwise worth
    /// as much as doing the work. Applied by the learner once the episode has ended, for every
    /// algorithm alike.
    pub takeover_penalty: f64,
    /// Weight lambda_g of the grasp critic's margin loss on operator steps whose gripper command
    /// had another effect than the policy's proposal (the paper's preference loss covers the
    /// continuous action only). For tasks with a learned gripper, applied to every algorithm
    /// alike (as every option here); 0 only measures it. Alone it did not help pick & place; pick & place and
    /// assembly set it to 1.0 with the takeover penalty and gripper exploration.
    pub gripper_preference_weight: f64,
    /// The margin m by which the operator's gripper command is to outrank the dispreferred ones
    /// in Q (the returns are in [0, 1]).
    pub gripper_preference_margin: f64,
}

impl Default for ExtensionsConfig {
    /// `[extensions]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "extensions")
    }
}

impl ExtensionsConfig {
    /// The section's rules; the error names the field.
    pub fn validate(&self) -> FieldCheck {
        if !(0.0..1.0).contains(&self.policy_average_rate) {
            return Err((
                "extensions.policy_average_rate",
                format!(
                    "must be in [0, 1) (0: evaluate the online actor), got {}",
                    self.policy_average_rate
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.grasp_epsilon) {
            return Err((
                "extensions.grasp_epsilon",
                format!("must be a probability in [0, 1], got {}", self.grasp_epsilon),
            ));
        }
        if !(0.0..=1.0).contains(&self.takeover_penalty) {
            return Err((
                "extensions.takeover_penalty",
                format!(
                    "must be in [0, 1] (the task reward is 1 on success), got {}",
                    self.takeover_penalty
                ),
            ));
        }
        if !(0.0..=MAX_LOSS_WEIGHT).contains(&self.gripper_preference_weight) {
            return Err((
                "extensions.gripper_preference_weight",
                format!(
                    "must be in [0, {MAX_LOSS_WEIGHT}], got {}",
                    self.gripper_preference_weight
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.gripper_preference_margin) {
            return Err((
                "extensions.gripper_preference_margin",
                format!(
                    "must be in [0, 1] (returns lie in [0, 1]), got {}",
                    self.gripper_preference_margin
                ),
            ));
        }
        Ok(())
    }
}
