//! Runs episodes: the policy proposes, the intervention source may override, the env steps,
//! and every step is recorded with both actions. Shared by `pact demo`, `pact rollout`,
//! evaluation and the actor of the training loop.

pub mod policy;

use crate::env::{Action, Env, EnvError};
use crate::recording::{Episode, EpisodeMode, EpisodeSummary, PoseRecord, StepRecord};
use crate::rollout::policy::Policy;
use crate::teleop::InterventionSource;

#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    #[error("episode {episode}, step {step}: {cause}")]
    Env { episode: u64, step: u32, cause: EnvError },
    #[error("episode {episode}, step {step}: no policy is running and the operator did not act")]
    NoAction { episode: u64, step: u32 },
    #[error("interrupted")]
    Interrupted,
}

/// SplitMix64: well-spread, independent seeds from one master seed.
pub fn derive_seed(master: u64, stream: u64) -> u64 {
    let mut z =
        master ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed streams: demos (`demos::demo_seed`), training episodes, validation episodes (the
/// periodic evaluations, which pick the best checkpoint), confirmation episodes (where the best
/// checkpoint meets the final one) and test episodes (the final evaluation and `pact eval`)
/// never share a seed, so the reported test success is not the one the best checkpoint was
/// chosen on.
const TRAIN_SEEDS: u64 = 0x78A1;
const EVAL_SEEDS: u64 = 0xE7A1;
const VALIDATION_SEEDS: u64 = 0x7A11;
/// The end-of-training comparison of the best checkpoint with the final one: validation
/// seeds that no periodic evaluation (which chose the best) has drawn.
const CONFIRMATION_SEEDS: u64 = 0xC0F1;
/// The report's shared takeover episodes (`report::matched`): one sequence for every run.
const MATCHED_SEEDS: u64 = 0x3A7C;

pub fn train_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, TRAIN_SEEDS), index)
}

pub fn eval_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, EVAL_SEEDS), index)
}

pub fn validation_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, VALIDATION_SEEDS), index)
}

pub fn confirmation_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, CONFIRMATION_SEEDS), index)
}

/// The `index`-th reset seed of the report's shared takeover episodes, the same for every run
/// and apart from every run's training, validation and test seeds.
pub fn matched_seed(index: u64) -> u64 {
    derive_seed(derive_seed(0, MATCHED_SEEDS), index)
}

/// The run-wide index of actor `actor`'s `local`-th episode: the actor in the high 32 bits, so
/// actor 0's episodes are numbered 0, 1, 2, ... as a one-actor run's, and no two actors' ever
/// share an index (nor, through [`train_seed`], a reset seed). The learner keys an episode's
/// transitions, segments and receipts by it.
pub fn actor_episode_index(actor: u32, local: u64) -> u64 {
    (u64::from(actor) << 32) | local
}

/// The actor and its own episode count back from [`actor_episode_index`].
pub fn split_episode_index(index: u64) -> (u32, u64) {
    ((index >> 32) as u32, index & 0xFFFF_FFFF)
}

/// Salts that keep the env, policy and operator random streams apart.
const POLICY_STREAM: u64 = 1;
const OPERATOR_STREAM: u64 = 2;

/// Runs one episode from `env.reset(seed)` to success or the horizon.
///
/// `policy: None` is a demonstration: the operator must act every step. `should_stop` is polled
/// every step (Ctrl-C); a stopped episode is returned as `Interrupted` and never recorded.
pub fn run_episode(
    env: &mut dyn Env,
    policy: Option<&mut dyn Policy>,
    operator: Option<&mut dyn InterventionSource>,
    episode: u64,
    seed: u64,
    should_stop: &dyn Fn() -> bool,
) -> Result<Episode, RolloutError> {
    run_episode_with(env, policy, operator, episode, seed, should_stop, &mut |_| {})
}

/// [`run_episode`], calling `on_step` with each step as soon as it is taken (the training
/// actor streams transitions to the learner from here).
pub fn run_episode_with(
    env: &mut dyn Env,
    mut policy: Option<&mut dyn Policy>,
    mut operator: Option<&mut dyn InterventionSource>,
    episode: u64,
    seed: u64,
    should_stop: &dyn Fn() -> bool,
    on_step: &mut dyn FnMut(&StepRecord),
) -> Result<Episode, RolloutError> {
    let mode = match (&policy, &operator) {
        (None, _) => EpisodeMode::Demonstration,
        (Some(_), Some(_)) => EpisodeMode::Supervised,
        (Some(_), None) => EpisodeMode::Autonomous,
    };
    let env_error = |step: u32| {
        move |source| match source {
            // Ctrl-C inside the env (a real-arm reset waiting for a person): the same as between steps.
            EnvError::Interrupted => RolloutError::Interrupted,
            source => RolloutError::Env { episode, step, cause: source },
        }
    };
    let mut observation = env.reset(seed).map_err(env_error(0))?;
    if let Some(policy) = policy.as_deref_mut() {
        policy.reset(derive_seed(seed, POLICY_STREAM));
    }
    if let Some(operator) = operator.as_deref_mut() {
        operator.reset(derive_seed(seed, OPERATOR_STREAM));
    }

    let mut steps = Vec::new();
    let mut was_intervening = false;
    let (mut takeovers, mut intervention_steps, mut episode_return) = (0u32, 0u32, 0.0);
    // Where a classifier judges success, whether the env's own judge saw one at any step.
    let mut rule_success: Option<bool> = None;
    loop {
        let step = steps.len() as u32;
        if should_stop() {
            return Err(RolloutError::Interrupted);
        }
        let policy_action = policy.as_deref_mut().map(|p| p.act(&observation));
        let (operator_action, reason, onset_before) = match operator.as_deref_mut() {
            Some(op) => {
                let action = op.intervene(&observation, &policy_action.unwrap_or(Action::ZERO));
                (action, op.takeover_reason(), op.deviation_onset_steps_before())
            }
            None => (None, None, None),
        };
        let executed =
            operator_action.or(policy_action).ok_or(RolloutError::NoAction { episode, step })?;
        let intervention = operator_action.is_some() && policy_action.is_some();
        let takeover_start = intervention && !was_intervening;
        was_intervening = intervention;
        takeovers += takeover_start as u32;
        intervention_steps += intervention as u32;

        let body_poses_in_world = env.body_poses_in_world();
        let outcome = env.step(&executed).map_err(env_error(step))?;
        episode_return += outcome.reward;
        if let Some(rule) = outcome.rule_success {
            rule_success = Some(rule_success.unwrap_or(false) || rule);
        }
        steps.push(StepRecord {
            episode,
            step,
            state: observation.state_vector(),
            proprio: observation.proprio().to_vec(),
            policy_action: policy_action.map(|a| a.0.to_vec()),
            executed_action: executed.validated().map_err(env_error(step))?.0.to_vec(),
            intervention,
            takeover_start,
            takeover_reason: if takeover_start { reason } else { None },
            deviation_onset_step: if takeover_start {
                onset_before.map(|before| step.saturating_sub(before))
            } else {
                None
            },
            reward: outcome.reward,
            terminated: outcome.terminated,
            truncated: outcome.truncated,
            next_state: outcome.observation.state_vector(),
            next_proprio: outcome.observation.proprio().to_vec(),
            tcp_in_base: PoseRecord::from(&observation.tcp_in_base),
            contact_force_n: observation.contact_force_n,
            workspace_clipped: outcome.workspace_clipped,
            gripper_toggled: observation.gripper_closed != outcome.observation.gripper_closed,
            gripper_closed: observation.gripper_closed,
            frames: observation.frames.clone(),
            next_frames: outcome.observation.frames.clone(),
            body_poses_in_world,
        });
        on_step(steps.last().expect("just pushed"));
        let done = outcome.done();
        let success = outcome.success;
        observation = outcome.observation;
        if done {
            let summary = EpisodeSummary {
                episode,
                seed,
                mode,
                steps: steps.len() as u32,
                success,
                episode_return,
                takeovers,
                intervention_steps,
                reset: env.reset_summary(),
                rule_success,
            };
            return Ok(Episode { summary, steps });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_validation_and_test_seeds_differ() {
        for index in 0..200 {
            let (train, validation, test) =
                (train_seed(0, index), validation_seed(0, index), eval_seed(0, index));
            for other in 0..200 {
                assert_ne!(validation, eval_seed(0, other));
                assert_ne!(validation, train_seed(0, other));
            }
            assert_ne!(train, test);
        }
    }

    #[test]
    fn actors_number_their_episodes_apart() {
        assert_eq!(actor_episode_index(0, 7), 7, "actor 0 numbers as a one-actor run");
        assert_eq!(actor_episode_index(2, 7), (2 << 32) + 7);
        assert_eq!(split_episode_index(actor_episode_index(3, 41)), (3, 41));
        let seeds: std::collections::HashSet<u64> = (0..4)
            .flat_map(|actor| (0..100).map(move |e| train_seed(0, actor_episode_index(actor, e))))
            .collect();
        assert_eq!(seeds.len(), 400, "no two actors reset to the same seed");
    }

    #[test]
    fn derived_seeds_differ_per_stream_and_master() {
        let a = derive_seed(0, 0);
        assert_ne!(a, derive_seed(0, 1));
        assert_ne!(a, derive_seed(1, 0));
        assert_eq!(a, derive_seed(0, 0));
    }
}
