//! `[operator]`: the scripted operator's skill and habits. The task experts read its gains,
//! noise and tolerances; the scripted operator (`teleop::scripted`) its reaction, takeover rules
//! and profile, expert or human-like (`[operator.human_like]`).

use serde::{Deserialize, Serialize};

use crate::util::validate::{FieldCheck, at_least_one};

/// The simulated operator: a task-aware controller with human-like imperfection that records
/// demonstrations and, during training, takes over from the policy as a person would.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorConfig {
    /// Fraction of the remaining position error the operator tries to close per step (the
    /// action still saturates at `control.max_translation_m_per_step`).
    pub translation_gain: f64,
    /// Fraction of the remaining rotation error closed per step.
    pub rotation_gain: f64,
    /// Per-episode speed factor drawn uniformly in [min, max]: people differ from run to run.
    pub speed_range: [f64; 2],
    /// Std of Gaussian noise added to every action component (action units), at full speed.
    pub noise_std: f64,
    /// Noise floor near the goal, where a person slows down (action units).
    pub fine_noise_std: f64,
    /// Chance per step of starting a hesitation (near-zero actions).
    pub hesitation_probability: f64,
    /// A hesitation lasts a uniformly drawn number of steps in [min, max].
    pub hesitation_steps: [usize; 2],
    /// Lateral error below which the peg is lined up with the hole and may descend.
    pub align_tolerance_m: f64,
    /// Height above the board at which the operator lines the peg up before descending.
    pub approach_height_m: f64,
    /// Steps between the policy first deviating and the operator taking over.
    pub reaction_delay_steps: usize,
    /// A takeover lasts at least this many steps.
    pub min_takeover_steps: usize,
    /// Deviation: the policy's translation points away from the operator's by more than this
    /// (cosine of the angle; 0 = more than 90 degrees off) ...
    pub deviation_cos_threshold: f64,
    /// ... while moving at least this fast (action units).
    pub deviation_min_speed: f64,
    /// Deviation: distance to the goal shrank by less than `stall_min_progress_m` over this window.
    pub stall_window_steps: usize,
    /// See `stall_window_steps`.
    pub stall_min_progress_m: f64,
    /// Deviation: pressing into the board harder than this before the peg is in.
    pub max_contact_force_n: f64,
    /// Back on track (hand back): lateral error below this ...
    pub on_track_lateral_m: f64,
    /// ... and yaw error below this.
    pub on_track_yaw_rad: f64,
    /// `expert`: the task expert's corrections, a takeover exactly `reaction_delay_steps`
    /// after each deviation began; `human-like`: a fallible simulated person
    /// (`[operator.human_like]`); `person`: a real one, with `intervention_device` (`[person]`).
    pub profile: crate::task::operator::OperatorProfile,
    pub human_like: crate::task::operator::HumanLikeConfig,
    pub watcher: WatcherConfig,
}

impl Default for OperatorConfig {
    /// `[operator]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "operator")
    }
}

/// `operator.profile`, spelled as on the command line (`--operator human-like`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorProfile {
    /// The task expert's corrections after exactly `reaction_delay_steps`.
    #[default]
    Expert,
    /// A fallible person ([`HumanLikeConfig`]). Configs written before the spelling was the
    /// command line's say `human_like`, which still reads.
    #[serde(alias = "human_like")]
    HumanLike,
    /// A person watching what the arm does ([`WatcherConfig`]): deviations noticed from the
    /// executed motion after a notice delay, corrections as [`HumanLikeConfig`]'s.
    Watcher,
    /// A person with `intervention_device` (`[person]`): demonstrations and takeovers are
    /// theirs, in real time.
    Person,
}

/// `[operator.human_like]`: how a supervising person falls short of the expert. Probabilities
/// are per deviation, per watched step or per takeover, as each field says.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanLikeConfig {
    /// Reaction delay, steps, drawn uniformly in [min, max] for every deviation (replaces
    /// `operator.reaction_delay_steps`).
    pub reaction_delay_steps: [usize; 2],
    /// Chance per deviation that the reaction comes late, by extra steps drawn uniformly in
    /// `late_extra_steps`.
    pub late_probability: f64,
    pub late_extra_steps: [usize; 2],
    /// Chance per deviation that it is missed: no takeover until it ends.
    pub miss_probability: f64,
    /// Chance per watched step without a deviation of a needless takeover.
    pub false_alarm_probability: f64,
    /// Extra Gaussian noise on every corrective action component (action units).
    pub correction_noise_std: f64,
    /// Fraction by which each takeover's translations are bent towards a direction drawn at
    /// random for that takeover (0: the expert's direction).
    pub correction_suboptimality: f64,
    /// Chance per takeover of handing back as soon as `min_takeover_steps` have passed,
    /// whether or not the task is back on track.
    pub early_handback_probability: f64,
}

impl Default for HumanLikeConfig {
    /// `[operator.human_like]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "operator.human_like")
    }
}

/// `[operator.watcher]`: a person who notices deviations from the executed motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatcherConfig {
    /// The median time a visible deviation lasts before the person notices it, s: the profile's
    /// one main knob.
    pub notice_delay_s: f64,
    /// The notice delay's standard deviation over its mean (log-normal).
    pub notice_delay_cv: f64,
    /// After noticing, the takeover follows a simple visual reaction time drawn uniformly in
    /// [min, max], s.
    pub reaction_time_s: [f64; 2],
    /// How far the tool must drift off the line it should move along to be seen, m.
    pub corridor_m: f64,
    /// Executed motion per step below which its direction is not judged, m.
    pub min_motion_m: f64,
    /// Chance per deviation that it is missed until it ends, in free motion ...
    pub miss_probability: f64,
    /// ... and in fine motion near contact (the object hidden by the gripper).
    pub hard_miss_probability: f64,
    /// The notice delay's factor in fine motion near contact.
    pub hard_notice_factor: f64,
}

impl Default for WatcherConfig {
    /// `[operator.watcher]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "operator.watcher")
    }
}

impl WatcherConfig {
    /// The table's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.notice_delay_s >= 0.0 && self.notice_delay_s <= 30.0) {
            return Err((
                "operator.watcher.notice_delay_s",
                format!("must be in [0, 30] s, got {}", self.notice_delay_s),
            ));
        }
        if !(self.notice_delay_cv >= 0.0 && self.notice_delay_cv <= 3.0) {
            return Err((
                "operator.watcher.notice_delay_cv",
                format!("must be in [0, 3], got {}", self.notice_delay_cv),
            ));
        }
        let [lo, hi] = self.reaction_time_s;
        if !(lo >= 0.0 && lo <= hi && hi <= 5.0) {
            return Err((
                "operator.watcher.reaction_time_s",
                format!("must be [min, max] s with 0 <= min <= max <= 5, got [{lo}, {hi}]"),
            ));
        }
        for (field, m) in [
            ("operator.watcher.corridor_m", self.corridor_m),
            ("operator.watcher.min_motion_m", self.min_motion_m),
        ] {
            if !(m > 0.0 && m <= 1.0) {
                return Err((field, format!("must be in (0, 1] m, got {m}")));
            }
        }
        for (field, p) in [
            ("operator.watcher.miss_probability", self.miss_probability),
            ("operator.watcher.hard_miss_probability", self.hard_miss_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err((field, format!("must be in [0, 1], got {p}")));
            }
        }
        if !(self.hard_notice_factor >= 1.0 && self.hard_notice_factor <= 10.0) {
            return Err((
                "operator.watcher.hard_notice_factor",
                format!("must be in [1, 10], got {}", self.hard_notice_factor),
            ));
        }
        Ok(())
    }
}

impl HumanLikeConfig {
    /// The table's own rules; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, [lo, hi]) in [
            ("operator.human_like.reaction_delay_steps", self.reaction_delay_steps),
            ("operator.human_like.late_extra_steps", self.late_extra_steps),
        ] {
            if lo > hi {
                return Err((
                    field,
                    format!("must be [min, max] with min <= max, got [{lo}, {hi}]"),
                ));
            }
        }
        for (field, p) in [
            ("operator.human_like.late_probability", self.late_probability),
            ("operator.human_like.miss_probability", self.miss_probability),
            ("operator.human_like.false_alarm_probability", self.false_alarm_probability),
            ("operator.human_like.correction_suboptimality", self.correction_suboptimality),
            ("operator.human_like.early_handback_probability", self.early_handback_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err((field, format!("must be in [0, 1], got {p}")));
            }
        }
        if !(0.0..=1.0).contains(&self.correction_noise_std) {
            return Err((
                "operator.human_like.correction_noise_std",
                format!("must be in [0, 1] (action units), got {}", self.correction_noise_std),
            ));
        }
        Ok(())
    }
}

impl OperatorConfig {
    /// The section's rules and its `human_like` table's; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        if !(self.speed_range[0] > 0.0
            && self.speed_range[0] <= self.speed_range[1]
            && self.speed_range[1] <= 1.0)
        {
            return Err((
                "operator.speed_range",
                "must be [min, max] with 0 < min <= max <= 1 (a fraction of full speed)".into(),
            ));
        }
        for (field, std) in [
            ("operator.noise_std", self.noise_std),
            ("operator.fine_noise_std", self.fine_noise_std),
        ] {
            if !(0.0..=1.0).contains(&std) {
                return Err((field, format!("must be in [0, 1] (action units), got {std}")));
            }
        }
        if self.hesitation_steps[0] > self.hesitation_steps[1] {
            return Err(("operator.hesitation_steps", "must be [min, max] with min <= max".into()));
        }
        if !(0.0..=1.0).contains(&self.hesitation_probability) {
            return Err(("operator.hesitation_probability", "must be in [0, 1]".into()));
        }
        at_least_one("operator.stall_window_steps", self.stall_window_steps)?;
        self.human_like.validate()?;
        self.watcher.validate()
    }
}
