//! The simulated operator: a person with a SpaceMouse, as a task-aware controller.
//!
//! It acts through the same action space as the policy, with a person's imperfection: a speed
//! that differs from episode to episode, hand tremor (Gaussian noise, smaller during fine
//! motion) and occasional hesitation (a few near-still steps).
//!
//! In [`Mode::Demonstrate`] it is always in control (recording demos). In [`Mode::Supervise`]
//! it watches the policy and takes over as a person would:
//! - a *deviation* is the policy moving away from where the operator would go, stalling,
//!   pressing hard into the scene, or a gripper command the operator would not give;
//! - the operator notices it only once it has lasted `reaction_delay_steps` steps: with a
//!   deviation starting at step t0 and persisting, the takeover begins at t0 + delay;
//! - it keeps control for at least `min_takeover_steps` and until the task is back on track,
//!   then hands back and starts watching afresh.

use std::collections::VecDeque;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::{InterventionSource, TakeoverReason};
use crate::config::OperatorConfig;
use crate::env::{ACTION_DIM, Action, Observation};
use crate::task::TaskExpert;

/// How much of a normal action a hesitating person still produces.
const HESITATION_SCALE: f64 = 0.05;
/// Below this expert speed (action units) the direction test is meaningless and skipped.
const MIN_EXPERT_SPEED: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Demonstrate,
    Supervise,
}

pub struct ScriptedOperator {
    config: OperatorConfig,
    mode: Mode,
    expert: Box<dyn TaskExpert>,
    rng: StdRng,
    speed: f64,
    hesitation_left: usize,
    /// Consecutive steps the current deviation has lasted.
    deviation_steps: usize,
    /// Steps executed by the operator in the current takeover.
    takeover_steps: Option<usize>,
    /// Goal distance over the last `stall_window_steps + 1` watched steps.
    goal_history_m: VecDeque<f64>,
    started: Option<TakeoverReason>,
    /// With `started`: steps between the deviation's first step and the takeover.
    onset_steps_before: Option<u32>,
}

impl ScriptedOperator {
    pub fn new(config: OperatorConfig, mode: Mode, expert: Box<dyn TaskExpert>) -> Self {
        Self {
            config,
            mode,
            expert,
            rng: StdRng::seed_from_u64(0),
            speed: 1.0,
            hesitation_left: 0,
            deviation_steps: 0,
            takeover_steps: None,
            goal_history_m: VecDeque::new(),
            started: None,
            onset_steps_before: None,
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether the operator is in control after the last `intervene` call.
    pub fn in_control(&self) -> bool {
        self.mode == Mode::Demonstrate || self.takeover_steps.is_some()
    }

    /// What a person would do now: the expert's action at this episode's speed, with tremor
    /// and hesitation.
    fn human_action(&mut self, observation: &Observation) -> Action {
        let mut action = self.expert.action(observation);
        let mut scale = self.speed;
        if self.hesitation_left > 0 {
            self.hesitation_left -= 1;
            scale *= HESITATION_SCALE;
        } else if self.rng.random_bool(self.config.hesitation_probability) {
            let [lo, hi] = self.config.hesitation_steps;
            self.hesitation_left = self.rng.random_range(lo..=hi).saturating_sub(1);
            scale *= HESITATION_SCALE;
        }
        let noise_std =
            if self.expert.fine_phase(observation) { self.config.fine_noise_std } else { self.config.noise_std };
        let noise = Normal::new(0.0, noise_std).expect("noise std is validated non-negative");
        for value in &mut action.0[..ACTION_DIM - 1] {
            *value = (*value * scale + noise.sample(&mut self.rng)).clamp(-1.0, 1.0);
        }
        action
    }

    /// The deviation the policy shows this step, if any.
    fn deviation(&mut self, observation: &Observation, policy_action: &Action) -> Option<TakeoverReason> {
        self.goal_history_m.push_back(self.expert.goal_distance_m(observation));
        while self.goal_history_m.len() > self.config.stall_window_steps + 1 {
            self.goal_history_m.pop_front();
        }
        if observation.contact_force_n > self.config.max_contact_force_n {
            return Some(TakeoverReason::Force);
        }
        if self.expert.gripper_deviation(observation, policy_action) {
            return Some(TakeoverReason::Grasp);
        }
        let wanted = self.expert.action(observation).translation();
        let proposed = policy_action.translation();
        if proposed.norm() >= self.config.deviation_min_speed
            && wanted.norm() >= MIN_EXPERT_SPEED
            && proposed.dot(&wanted) / (proposed.norm() * wanted.norm()) < self.config.deviation_cos_threshold
        {
            return Some(TakeoverReason::Away);
        }
        if self.goal_history_m.len() == self.config.stall_window_steps + 1 {
            let progress_m = self.goal_history_m.front().unwrap() - self.goal_history_m.back().unwrap();
            if progress_m < self.config.stall_min_progress_m {
                return Some(TakeoverReason::Stall);
            }
        }
        None
    }
}

impl InterventionSource for ScriptedOperator {
    fn reset(&mut self, seed: u64) {
        self.rng = StdRng::seed_from_u64(seed);
        let [lo, hi] = self.config.speed_range;
        self.speed = self.rng.random_range(lo..=hi);
        self.hesitation_left = 0;
        self.deviation_steps = 0;
        self.takeover_steps = None;
        self.goal_history_m.clear();
        self.started = None;
        self.onset_steps_before = None;
    }

    fn intervene(&mut self, observation: &Observation, policy_action: &Action) -> Option<Action> {
        self.started = None;
        self.onset_steps_before = None;
        if self.mode == Mode::Demonstrate {
            return Some(self.human_action(observation));
        }
        if let Some(steps) = self.takeover_steps {
            if steps >= self.config.min_takeover_steps && self.expert.on_track(observation) {
                self.takeover_steps = None;
                self.deviation_steps = 0;
                self.goal_history_m.clear();
            } else {
                self.takeover_steps = Some(steps + 1);
                return Some(self.human_action(observation));
            }
        }
        match self.deviation(observation, policy_action) {
            Some(reason) => {
                self.deviation_steps += 1;
                if self.deviation_steps > self.config.reaction_delay_steps {
                    self.takeover_steps = Some(1);
                    self.started = Some(reason);
                    // The deviation has lasted `deviation_steps` steps, this one included.
                    self.onset_steps_before = Some(self.deviation_steps as u32 - 1);
                    self.hesitation_left = 0;
                    return Some(self.human_action(observation));
                }
                None
            }
            None => {
                self.deviation_steps = 0;
                None
            }
        }
    }

    fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.started
    }

    fn deviation_onset_steps_before(&self) -> Option<u32> {
        self.onset_steps_before
    }
}
