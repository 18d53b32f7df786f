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
//!
//! That is the `expert` profile: every deviation is caught after exactly the delay, and the
//! corrections are the task expert's. The `human_like` profile ([`HumanLikeConfig`]) makes
//! the person fallible, so the corrective actions PACT learns from are not an oracle's: a
//! reaction delay drawn per deviation, some reactions late and some deviations missed,
//! needless takeovers while the policy is fine, noisier and partly misdirected corrections,
//! and some handbacks before the task is back on track. The `watcher` profile keeps those
//! corrections but notices as a person watching the arm does: only what the arm *did* (the
//! executed motion, [`super::noticing`]), after a notice delay, never the policy's proposal.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::noticing::{Look, NoticeTimes, ProgressWindow, Reaction, Sight, SightRules};
use super::{InterventionSource, TakeoverReason};
use crate::env::gripper::GripperCommand;
use crate::env::{ACTION_DIM, Action, Observation};
use crate::task::TaskExpert;
use crate::task::operator::{HumanLikeConfig, OperatorConfig, OperatorProfile};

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
    /// Goal distance over the last `stall_window_steps + 1` watched steps (the expert and
    /// human-like profiles'; the watcher's `Sight` keeps its own).
    progress: ProgressWindow,
    started: Option<TakeoverReason>,
    /// With `started`: steps between the deviation's first step and the takeover.
    onset_steps_before: Option<u32>,
    /// How long the current deviation must last before a takeover (`None`: it is missed).
    reaction_steps: Option<usize>,
    /// The current takeover's misdirection (unit vector) and whether it hands back early.
    takeover_direction: Option<[f64; 3]>,
    hand_back_early: bool,
    /// The `watcher` profile: what it sees of the executed motion, its timing, the deviation it
    /// is reacting to.
    watching: Option<Watching>,
    /// The episode's step: `intervene` calls since the reset.
    step: usize,
}

/// A `watcher` operator's eyes and timing.
struct Watching {
    sight: Sight,
    times: NoticeTimes,
    pending: Option<Pending>,
}

/// A visible deviation the watcher is reacting to.
#[derive(Debug, Clone, Copy)]
struct Pending {
    reason: TakeoverReason,
    /// The first step whose executed motion went wrong.
    onset_step: usize,
    /// Steps it has been visible so far.
    visible_steps: usize,
    reaction: Reaction,
    /// The step at which the person noticed it.
    noticed_step: Option<usize>,
}

impl ScriptedOperator {
    /// `control_hz`: the control loop's rate, to count the watcher's seconds in steps.
    pub fn new(
        config: OperatorConfig,
        control_hz: f64,
        mode: Mode,
        expert: Box<dyn TaskExpert>,
    ) -> Self {
        let stall_window_steps = config.stall_window_steps;
        let watching = (config.profile == OperatorProfile::Watcher).then(|| Watching {
            sight: Sight::new(SightRules {
                cos_threshold: config.deviation_cos_threshold,
                corridor_m: config.watcher.corridor_m,
                min_motion_m: config.watcher.min_motion_m,
                stall_window_steps: config.stall_window_steps,
                stall_min_progress_m: config.stall_min_progress_m,
                max_contact_force_n: config.max_contact_force_n,
            }),
            times: NoticeTimes { config: config.watcher, control_hz },
            pending: None,
        });
        Self {
            config,
            mode,
            expert,
            rng: StdRng::seed_from_u64(0),
            speed: 1.0,
            hesitation_left: 0,
            deviation_steps: 0,
            takeover_steps: None,
            progress: ProgressWindow::new(stall_window_steps),
            started: None,
            onset_steps_before: None,
            reaction_steps: None,
            takeover_direction: None,
            hand_back_early: false,
            watching,
            step: 0,
        }
    }

    /// The fallible person's habits: the human-like profile's, and the watcher's corrections.
    fn human_like(&self) -> Option<&HumanLikeConfig> {
        matches!(self.config.profile, OperatorProfile::HumanLike | OperatorProfile::Watcher)
            .then_some(&self.config.human_like)
    }

    /// A new deviation began: how long it must last before this operator takes over.
    fn draw_reaction(&mut self) -> Option<usize> {
        let Some(h) = self.human_like().copied() else {
            return Some(self.config.reaction_delay_steps);
        };
        if self.rng.random_bool(h.miss_probability) {
            return None;
        }
        let [lo, hi] = h.reaction_delay_steps;
        let mut delay = self.rng.random_range(lo..=hi);
        if self.rng.random_bool(h.late_probability) {
            let [lo, hi] = h.late_extra_steps;
            delay += self.rng.random_range(lo..=hi);
        }
        Some(delay)
    }

    /// Takes control now, for `reason`; `onset_steps_before` as the trait describes.
    fn take_over(&mut self, reason: TakeoverReason, onset_steps_before: Option<u32>) {
        self.takeover_steps = Some(1);
        self.started = Some(reason);
        self.onset_steps_before = onset_steps_before;
        self.hesitation_left = 0;
        if let Some(h) = self.human_like().copied() {
            let normal = Normal::new(0.0, 1.0).expect("unit normal");
            let v: [f64; 3] = std::array::from_fn(|_| normal.sample(&mut self.rng));
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            self.takeover_direction = Some([v[0] / n, v[1] / n, v[2] / n]);
            self.hand_back_early = self.rng.random_bool(h.early_handback_probability);
        }
    }

    /// The person's action while correcting: the expert's as [`Self::human_action`] gives it,
    /// and for a human-like operator bent towards the takeover's direction and noisier.
    fn corrective_action(&mut self, observation: &Observation) -> Action {
        let mut action = self.human_action(observation);
        let (Some(h), Some(direction)) = (self.human_like().copied(), self.takeover_direction)
        else {
            return action;
        };
        let speed = action.translation().norm();
        let noise =
            Normal::new(0.0, h.correction_noise_std.max(1e-12)).expect("validated noise std");
        for (i, value) in action.0[..ACTION_DIM - 1].iter_mut().enumerate() {
            if i < 3 {
                *value = (1.0 - h.correction_suboptimality) * *value
                    + h.correction_suboptimality * speed * direction[i];
            }
            *value = (*value + noise.sample(&mut self.rng)).clamp(-1.0, 1.0);
        }
        action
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
        let noise_std = if self.expert.fine_phase(observation) {
            self.config.fine_noise_std
        } else {
            self.config.noise_std
        };
        let noise = Normal::new(0.0, noise_std).expect("noise std is validated non-negative");
        for value in &mut action.0[..ACTION_DIM - 1] {
            *value = (*value * scale + noise.sample(&mut self.rng)).clamp(-1.0, 1.0);
        }
        action
    }

    /// The deviation the policy shows this step, if any.
    fn deviation(
        &mut self,
        step: usize,
        observation: &Observation,
        policy_action: &Action,
    ) -> Option<TakeoverReason> {
        self.progress.push(step, self.expert.goal_distance_m(observation));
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
            && proposed.dot(&wanted) / (proposed.norm() * wanted.norm())
                < self.config.deviation_cos_threshold
        {
            return Some(TakeoverReason::Away);
        }
        self.progress.stalled_since(self.config.stall_min_progress_m).map(|_| TakeoverReason::Stall)
    }
}

impl ScriptedOperator {
    /// The watcher's view of step `step`: the deviation it takes over on now, with the steps
    /// since its onset, or `None`.
    fn watch(
        &mut self,
        step: usize,
        observation: &Observation,
        policy_action: &Action,
    ) -> Option<(TakeoverReason, u32)> {
        // What the gripper is left at is seen; what the policy proposes for it is not.
        let mut keep_gripper = *policy_action;
        keep_gripper.0[ACTION_DIM - 1] = GripperCommand::Stay.action_value();
        let look = Look {
            tcp_in_base_m: observation.tcp_in_base.translation.vector,
            wanted: self.expert.action(observation).translation(),
            goal_distance_m: self.expert.goal_distance_m(observation),
            contact_force_n: observation.contact_force_n,
            gripper_wrong: self.expert.gripper_deviation(observation, &keep_gripper),
        };
        let hard = self.expert.fine_phase(observation) || observation.contact_force_n > 0.0;
        let watching = self.watching.as_mut().expect("the watcher profile");
        let seen = watching.sight.observe(look);
        match (seen, watching.pending.as_mut()) {
            (Some(seen), None) => {
                watching.pending = Some(Pending {
                    reason: seen.reason,
                    onset_step: seen.onset_step,
                    visible_steps: 1,
                    reaction: watching.times.draw(&mut self.rng, hard),
                    noticed_step: None,
                });
            }
            (Some(seen), Some(pending)) => {
                pending.visible_steps += 1;
                pending.onset_step = pending.onset_step.min(seen.onset_step);
            }
            // Gone before the person noticed: nothing to react to.
            (None, Some(pending)) if pending.noticed_step.is_none() => watching.pending = None,
            // Noticed: the reaction runs on whatever the arm does meanwhile.
            (None, _) => {}
        }
        let pending = watching.pending.as_mut()?;
        if pending.noticed_step.is_none()
            && pending.reaction.notice_steps.is_some_and(|n| pending.visible_steps >= n)
        {
            pending.noticed_step = Some(step);
        }
        let noticed = pending.noticed_step?;
        if step < noticed + pending.reaction.reaction_steps {
            return None;
        }
        let taken = (pending.reason, (step - pending.onset_step) as u32);
        watching.pending = None;
        Some(taken)
    }

    /// A needless takeover while the policy is fine, at the fallible person's rate (never for
    /// the expert): the takeover's first corrective action, or `None`.
    fn false_alarm(&mut self, observation: &Observation) -> Option<Action> {
        let p = self.human_like().map_or(0.0, |h| h.false_alarm_probability);
        if p > 0.0 && self.rng.random_bool(p) {
            self.take_over(TakeoverReason::FalseAlarm, None);
            return Some(self.corrective_action(observation));
        }
        None
    }

    /// After a takeover: the watcher looks afresh from step `step` on.
    fn watch_afresh(&mut self, step: usize) {
        if let Some(watching) = self.watching.as_mut() {
            watching.sight.restart(step);
            watching.pending = None;
        }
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
        self.progress.clear();
        self.started = None;
        self.onset_steps_before = None;
        self.reaction_steps = None;
        self.takeover_direction = None;
        self.hand_back_early = false;
        self.step = 0;
        self.watch_afresh(0);
    }

    fn intervene(&mut self, observation: &Observation, policy_action: &Action) -> Option<Action> {
        self.started = None;
        self.onset_steps_before = None;
        let step = self.step;
        self.step += 1;
        if self.mode == Mode::Demonstrate {
            return Some(self.human_action(observation));
        }
        if let Some(steps) = self.takeover_steps {
            if steps >= self.config.min_takeover_steps
                && (self.hand_back_early || self.expert.on_track(observation))
            {
                self.takeover_steps = None;
                self.deviation_steps = 0;
                self.progress.clear();
                self.takeover_direction = None;
                self.hand_back_early = false;
                self.watch_afresh(step);
            } else {
                self.takeover_steps = Some(steps + 1);
                return Some(self.corrective_action(observation));
            }
        }
        if self.watching.is_some() {
            if let Some((reason, onset_steps_before)) = self.watch(step, observation, policy_action)
            {
                self.take_over(reason, Some(onset_steps_before));
                return Some(self.corrective_action(observation));
            }
            // A needless takeover only while nothing is visibly wrong.
            let calm = self.watching.as_ref().is_some_and(|w| w.pending.is_none());
            return if calm { self.false_alarm(observation) } else { None };
        }
        match self.deviation(step, observation, policy_action) {
            Some(reason) => {
                self.deviation_steps += 1;
                if self.deviation_steps == 1 {
                    self.reaction_steps = self.draw_reaction();
                }
                if self.reaction_steps.is_some_and(|delay| self.deviation_steps > delay) {
                    // The deviation has lasted `deviation_steps` steps, this one included.
                    self.take_over(reason, Some(self.deviation_steps as u32 - 1));
                    return Some(self.corrective_action(observation));
                }
                None
            }
            None => {
                self.deviation_steps = 0;
                self.false_alarm(observation)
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
