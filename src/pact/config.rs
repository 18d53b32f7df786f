//! `[pact]`: the PACT parts (the correction, the preference loss, the progress model, segment
//! localisation).

use serde::{Deserialize, Serialize};

use super::Algo;
use crate::util::validate::{
    FieldCheck, MAX_LEARNING_RATE, MAX_LOSS_WEIGHT, MAX_REPLAY_CAPACITY, MAX_WIDTH, at_least_one,
    in_open_closed,
};

/// PACT on top of the HIL-SERL learner (paper sections 3.2-3.4 and the appendix table). With
/// both switches off the learner is exactly HIL-SERL; the progress model and segment
/// localisation still run then, as diagnostics (they only label data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PactConfig {
    /// Which learner runs (`--algo`): PACT, HIL-SERL, or one of the ablations. It decides the
    /// three switches ([`Algo::critic_correction`], [`Algo::preference_loss`],
    /// [`Algo::preference_repulsion`]); nothing else sets them.
    pub algo: Algo,
    /// Correction decay rate beta in omega(t) = exp(-beta (t_r - t) / (t_r - t_a)).
    pub correction_decay_rate: f64,
    /// Preference batch size.
    pub preference_batch_size: usize,
    /// Preference loss weight lambda_pref.
    pub preference_weight: f64,
    /// epsilon in the repulsion term 1 / (||tanh(mu) - a_pi||^2 + epsilon). The paper gives
    /// none; 1.0 bounds the repulsion term by 1 (the attraction term's size one action unit
    /// away) and its gradient by 4 + 4/epsilon^2 = 8 per dimension (Proposition 1).
    pub preference_epsilon: f64,
    /// Preference pairs kept (oldest dropped first).
    pub preference_capacity: usize,
    /// Which episodes the progress model localises segments in: the paper's section 3.2 says
    /// intervention-containing *successful* ones, its Algorithm 1 every episode with an
    /// intervention. Default: Algorithm 1's (`any_intervention`). Preference pairs are taken at
    /// every takeover either way.
    pub localise_in: LocaliseIn,
    pub progress: ProgressConfig,
    pub segments: SegmentConfig,
}

impl Default for PactConfig {
    /// `[pact]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "pact")
    }
}

/// `pact.localise_in`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocaliseIn {
    /// Every episode with a takeover (Algorithm 1).
    #[default]
    AnyIntervention,
    /// Only episodes with a takeover that end in success (section 3.2).
    Successful,
}

/// The progress model f_psi (Eq. 2-3, appendix "Progress Model Training").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgressConfig {
    /// Output size d_p of the proprioceptive encoder g_prop (linear, on q_t - q_0).
    pub proprio_embedding_dim: usize,
    /// Output size of the task-state encoder (linear, on the simulation's task features
    /// x_t - x_0; 0 disables it).
    pub task_embedding_dim: usize,
    /// Head widths, each Linear -> LayerNorm -> ReLU, then a sigmoid output.
    pub hidden_dims: Vec<usize>,
    /// Pseudo-label loss weight lambda_prog.
    pub progress_weight: f64,
    /// Monte Carlo return loss weight lambda_mc.
    pub mc_weight: f64,
    /// Terminal segment |T_end| as a fraction of the episode.
    pub terminal_fraction: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Full-batch gradient steps on the demonstrations.
    pub train_steps: usize,
}

impl Default for ProgressConfig {
    /// `[pact.progress]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "pact.progress")
    }
}

/// Suboptimal segment localisation (Eq. 4-5, appendix "Suboptimal Segment Localization").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    /// Regression window W_reg, steps.
    pub regression_window_steps: usize,
    /// Regression threshold delta_reg (progress units).
    pub regression_threshold: f64,
    /// Recovery length K: consecutive progress increases that end a segment.
    pub recovery_steps: usize,
    /// Fallback window W_fb, steps: the segment when no anomaly precedes t_h.
    pub fallback_window_steps: usize,
}

impl Default for SegmentConfig {
    /// `[pact.segments]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "pact.segments")
    }
}

impl PactConfig {
    /// The section's rules and its tables'; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        if !(self.correction_decay_rate >= 0.0 && self.correction_decay_rate.is_finite()) {
            return Err((
                "pact.correction_decay_rate",
                format!("must be finite and >= 0, got {}", self.correction_decay_rate),
            ));
        }
        if !(self.preference_epsilon > 0.0 && self.preference_epsilon.is_finite()) {
            return Err((
                "pact.preference_epsilon",
                format!(
                    "must be positive (it bounds the repulsion), got {}",
                    self.preference_epsilon
                ),
            ));
        }
        if !(0.0..=MAX_LOSS_WEIGHT).contains(&self.preference_weight) {
            return Err((
                "pact.preference_weight",
                format!("must be in [0, {MAX_LOSS_WEIGHT}], got {}", self.preference_weight),
            ));
        }
        at_least_one("pact.preference_batch_size", self.preference_batch_size)?;
        if !(1..=MAX_REPLAY_CAPACITY).contains(&self.preference_capacity) {
            return Err((
                "pact.preference_capacity",
                format!("must be 1 to {MAX_REPLAY_CAPACITY}, got {}", self.preference_capacity),
            ));
        }
        self.progress.validate()?;
        self.segments.validate()
    }
}

impl ProgressConfig {
    /// The `[pact.progress]` table's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        if self.hidden_dims.is_empty() || self.hidden_dims.iter().any(|&w| w == 0 || w > MAX_WIDTH)
        {
            return Err((
                "pact.progress.hidden_dims",
                format!("must be one or more widths from 1 to {MAX_WIDTH}"),
            ));
        }
        if !(1..=MAX_WIDTH).contains(&self.proprio_embedding_dim) {
            return Err((
                "pact.progress.proprio_embedding_dim",
                format!("must be 1 to {MAX_WIDTH}, got {}", self.proprio_embedding_dim),
            ));
        }
        if self.task_embedding_dim > MAX_WIDTH {
            return Err((
                "pact.progress.task_embedding_dim",
                format!("must be at most {MAX_WIDTH}, got {}", self.task_embedding_dim),
            ));
        }
        in_open_closed("pact.progress.terminal_fraction", self.terminal_fraction, 1.0)?;
        // Without a step the model is its initialisation, and its loss (a mean over no steps)
        // NaN.
        at_least_one("pact.progress.train_steps", self.train_steps)?;
        for (field, weight) in [
            ("pact.progress.progress_weight", self.progress_weight),
            ("pact.progress.mc_weight", self.mc_weight),
        ] {
            if !(0.0..=MAX_LOSS_WEIGHT).contains(&weight) {
                return Err((field, format!("must be in [0, {MAX_LOSS_WEIGHT}], got {weight}")));
            }
        }
        in_open_closed("pact.progress.learning_rate", self.learning_rate, MAX_LEARNING_RATE)
    }
}

impl SegmentConfig {
    /// The `[pact.segments]` table's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x >= 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        at_least_one("pact.segments.regression_window_steps", self.regression_window_steps)?;
        at_least_one("pact.segments.recovery_steps", self.recovery_steps)?;
        if !(self.regression_threshold >= 0.0 && self.regression_threshold < 1.0) {
            return Err((
                "pact.segments.regression_threshold",
                format!("must be in [0, 1), got {}", self.regression_threshold),
            ));
        }
        Ok(())
    }
}
