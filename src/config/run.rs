//! The sections of a run as a whole, `[training]` and `[demo]`: they are read by the layers above
//! the composed config (training, the commands), so they are declared with it.

use serde::{Deserialize, Serialize};

use crate::util::validate::{FieldCheck, MAX_REPLAY_CAPACITY, at_least_one};

/// `pact demo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Successful demonstrations to record (the paper uses 20 per task).
    pub episodes: usize,
    /// Give up after this many attempts in total.
    pub max_attempts: usize,
}

impl Default for DemoConfig {
    /// `[demo]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "demo")
    }
}

/// The actor/learner loop (paper appendix, "Training framework").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    /// Env steps to train for (the default budget of `pact train`).
    pub max_env_steps: u64,
    /// The budget instead when the models observe pixels (`--obs pixels`), for tasks that need
    /// more env steps from cameras than from the state; unset, `max_env_steps`.
    #[serde(default)]
    pub pixel_max_env_steps: Option<u64>,
    /// Initial transitions collected before learning starts.
    pub training_starts: usize,
    /// The actor takes the learner's parameters every this many learner steps.
    pub param_sync_interval: u64,
    /// Demonstrations recorded with the operator when no demo file is given.
    pub demo_episodes: usize,
    /// Online replay capacity (transitions).
    pub replay_capacity: usize,
    /// Learner steps per env step in synchronous mode.
    pub learner_steps_per_env_step: usize,
    /// Bounded actor -> learner channel, transitions.
    pub channel_capacity: usize,
    /// Simulated actors feeding the one learner (async runtime), each its own env, operator
    /// and episode seeds; the env-step budget is theirs together.
    pub actors: usize,
    /// Save a checkpoint every this many env steps (and at the end, and on Ctrl-C).
    pub checkpoint_interval_env_steps: u64,
    /// Episodes that the success and intervention rates on the progress bar average over.
    pub recent_episodes: usize,
    /// Evaluation episodes at the end of `pact train` (0: none), on the test seeds; as many
    /// on fresh validation seeds confirm or replace the best checkpoint before that.
    pub final_eval_episodes: usize,
    /// Threads the CPU backend's kernels use (rayon's pool); 0 leaves rayon's default.
    pub compute_threads: usize,
    /// Evaluate the policy (no operator, mean action, held-out seeds) every this many env
    /// steps during training (0: never); the learning curve behind "env steps to 90%".
    pub eval_interval_env_steps: u64,
    /// Episodes per periodic evaluation.
    pub eval_episodes: usize,
}

impl Default for TrainingConfig {
    /// `[training]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "training")
    }
}

impl TrainingConfig {
    /// The section's own rules (those against `[sac]` are the config's); the error names the
    /// field.
    pub fn validate(&self) -> FieldCheck {
        if !(1..=64).contains(&self.actors) {
            return Err(("training.actors", format!("must be 1 to 64, got {}", self.actors)));
        }
        if self.param_sync_interval == 0 {
            return Err(("training.param_sync_interval", "must be at least 1".into()));
        }
        at_least_one("training.channel_capacity", self.channel_capacity)?;
        // A rate over no episodes is no rate.
        at_least_one("training.recent_episodes", self.recent_episodes)?;
        if !(1..=MAX_REPLAY_CAPACITY).contains(&self.replay_capacity) {
            return Err((
                "training.replay_capacity",
                format!("must be 1 to {MAX_REPLAY_CAPACITY}, got {}", self.replay_capacity),
            ));
        }
        if self.learner_steps_per_env_step == 0 {
            return Err((
                "training.learner_steps_per_env_step",
                "must be at least 1 (with 0 the sync runtime never learns)".into(),
            ));
        }
        if self.demo_episodes == 0 {
            return Err(("training.demo_episodes", "RLPD needs demonstrations: at least 1".into()));
        }
        if self.eval_interval_env_steps > 0 && self.eval_episodes == 0 {
            return Err((
                "training.eval_episodes",
                "must be at least 1 when eval_interval_env_steps is set".into(),
            ));
        }
        Ok(())
    }
}

impl DemoConfig {
    /// The section's rules; the error names the field.
    pub fn validate(&self) -> FieldCheck {
        if self.max_attempts < self.episodes {
            return Err(("demo.max_attempts", "must be at least demo.episodes".into()));
        }
        Ok(())
    }
}
