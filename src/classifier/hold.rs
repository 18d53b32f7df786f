//! [`HeldPastSuccess`]: an env whose episodes go on for a while after the task's first success,
//! for recording a success classifier's episodes in simulation. On a real arm a person
//! labelling successes holds the finished task in front of the cameras for a moment (as
//! HIL-SERL's data collection does); here the expert keeps acting, and every step's frames are
//! labelled by the task's rule at that step: the banana still up is a success, dropped is not.
//! The classifier so learns the finished state from many frames rather than from the one at
//! the rule's boundary, and is measured on them.

use std::sync::Arc;

use crate::camera::CameraName;
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};

pub struct HeldPastSuccess {
    inner: Box<dyn Env>,
    hold_steps: usize,
    /// Steps taken since the first success (None before it).
    since_success: Option<usize>,
    step_index: usize,
}

impl HeldPastSuccess {
    /// `inner`, each episode ending `hold_steps` steps after its first success (or at the
    /// horizon, whichever comes first); with 0, as `inner`.
    pub fn new(inner: Box<dyn Env>, hold_steps: usize) -> Self {
        Self { inner, hold_steps, since_success: None, step_index: 0 }
    }
}

impl Env for HeldPastSuccess {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn arrangement(&self) -> Option<String> {
        self.inner.arrangement()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.since_success = None;
        self.step_index = 0;
        self.inner.reset(seed)
    }

    /// Each step keeps the inner env's reward and success (the rule's judgement of the state
    /// after it); only the ending moves: the episode ends with the step `hold_steps` after the
    /// first success, a success if the rule still says so then; the horizon still ends it.
    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        let mut outcome = self.inner.step(action)?;
        self.step_index += 1;
        self.since_success = match self.since_success {
            Some(steps) => Some(steps + 1),
            None if outcome.success => Some(0),
            None => None,
        };
        if let Some(steps) = self.since_success {
            let at_horizon = self.step_index >= self.spec().horizon_steps;
            outcome.terminated = outcome.success && (steps >= self.hold_steps || at_horizon);
            outcome.truncated = !outcome.terminated && (steps >= self.hold_steps || at_horizon);
        }
        Ok(outcome)
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.inner.reset_summary()
    }

    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        self.inner.safety_counts()
    }

    fn attach_cameras(&mut self, cameras: &[CameraName], size_px: u32) -> Result<(), EnvError> {
        self.inner.attach_cameras(cameras, size_px)
    }

    fn body_shapes(&self) -> Option<Arc<crate::env::bodies::BodyShapes>> {
        self.inner.body_shapes()
    }

    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.inner.body_poses_in_world()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An env whose rule says success on the scripted steps (1-based), horizon 8.
    struct Scripted {
        spec: EnvSpec,
        successes: Vec<bool>,
        step: usize,
    }

    impl Scripted {
        fn boxed(successes: &[bool]) -> Box<dyn Env> {
            let spec = EnvSpec {
                task: crate::task::TaskName::Pick,
                state_names: vec!["x".into()],
                action_dim: 7,
                proprio_dim: 0,
                control_hz: 10.0,
                horizon_steps: 8,
            };
            Box::new(Self { spec, successes: successes.to_vec(), step: 0 })
        }
    }

    impl Env for Scripted {
        fn spec(&self) -> &EnvSpec {
            &self.spec
        }
        fn reset(&mut self, _seed: u64) -> Result<Observation, EnvError> {
            self.step = 0;
            Ok(Observation::at_rest())
        }
        fn step(&mut self, _action: &Action) -> Result<StepOutcome, EnvError> {
            self.step += 1;
            let success = self.successes[self.step - 1];
            Ok(StepOutcome::sparse(Observation::at_rest(), success, self.step, 8, false, false))
        }
        fn reset_summary(&self) -> serde_json::Value {
            serde_json::Value::Null
        }
    }

    /// (success, reward, terminated, truncated) of each step until the episode ends.
    fn run(successes: &[bool], hold_steps: usize) -> Vec<(bool, f64, bool, bool)> {
        let mut env = HeldPastSuccess::new(Scripted::boxed(successes), hold_steps);
        env.reset(0).unwrap();
        let mut out = Vec::new();
        loop {
            let o = env.step(&Action::ZERO).unwrap();
            out.push((o.success, o.reward, o.terminated, o.truncated));
            if o.done() {
                return out;
            }
        }
    }

    #[test]
    fn an_episode_goes_on_after_its_first_success_each_step_judged_by_the_rule() {
        let (f, t) = (false, true);
        let no = (false, 0.0, false, false);
        let yes = (true, 1.0, false, false);
        // First success at step 2, held two more steps with a drop between: ends at step 4.
        assert_eq!(run(&[f, t, f, t, f, f, f, f], 2), vec![no, yes, no, (true, 1.0, true, false)]);
        // Dropped at the end of the hold: not a success, ended all the same.
        assert_eq!(
            run(&[f, t, t, f, f, f, f, f], 2),
            vec![no, yes, yes, (false, 0.0, false, true)]
        );
        // The horizon ends a hold that has not run out; hold 0 is the inner env's ending.
        assert_eq!(
            run(&[f, f, f, f, f, f, t, t], 5),
            vec![no, no, no, no, no, no, yes, (true, 1.0, true, false)]
        );
        assert_eq!(run(&[f, t, t, t, f, f, f, f], 0), vec![no, (true, 1.0, true, false)]);
        // No success: the horizon as before.
        assert_eq!(run(&[f; 8].clone(), 3).last(), Some(&(false, 0.0, false, true)));
    }
}
