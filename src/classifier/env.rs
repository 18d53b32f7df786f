//! [`ClassifiedEnv`]: an env whose reward and success are a success classifier's judgement of
//! the cameras' frames after each step (HIL-SERL's reward on a real arm; a success is
//! `classifier.consecutive_calls` steps in a row called done, as [`super::first_call`]
//! counts), the env's own judge (the task's rule in simulation, the success key on the arm)
//! logged beside it as `rule_success`. A person's marks, applied outside this env by their
//! session, still end an episode as they say.

use std::sync::Arc;

use super::SuccessClassifier;
use super::first_call::CallRun;
use crate::camera::CameraName;
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};

pub struct ClassifiedEnv {
    inner: Box<dyn Env>,
    classifier: Arc<SuccessClassifier>,
    /// This episode's calls so far.
    calls: CallRun,
    step_index: usize,
}

impl ClassifiedEnv {
    /// `inner` with the classifier's cameras attached at its frame size; a success takes
    /// `consecutive_calls` (at least 1) steps in a row whose frames the classifier calls done.
    pub fn new(
        mut inner: Box<dyn Env>,
        classifier: Arc<SuccessClassifier>,
        consecutive_calls: usize,
    ) -> Result<Self, EnvError> {
        inner.attach_cameras(classifier.cameras(), classifier.image_size_px())?;
        Ok(Self { inner, classifier, calls: CallRun::new(consecutive_calls), step_index: 0 })
    }

    /// Whether `observation`'s frames complete the run of calls that makes a success.
    fn judge(&mut self, observation: &Observation) -> Result<bool, EnvError> {
        let called = self
            .classifier
            .is_success(&observation.frames)
            .map_err(|e| EnvError::Classifier(e.to_string()))?;
        Ok(self.calls.next(called))
    }
}

impl Env for ClassifiedEnv {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn arrangement(&self) -> Option<String> {
        self.inner.arrangement()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.step_index = 0;
        self.calls.restart();
        self.inner.reset(seed)
    }

    /// The classifier decides success on the frames after the step (the last of a run of
    /// `consecutive_calls`); the inner env's own judgement becomes `rule_success`. An inner
    /// success the classifier does not see goes on (a simulated task may be stepped past its
    /// rule's success), to the horizon.
    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        let mut outcome = self.inner.step(action)?;
        self.step_index += 1;
        let success = self.judge(&outcome.observation)?;
        outcome.rule_success = Some(outcome.success);
        outcome.success = success;
        outcome.reward = if success { 1.0 } else { 0.0 };
        outcome.terminated = success;
        outcome.truncated = !success && self.step_index >= self.spec().horizon_steps;
        Ok(outcome)
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.inner.reset_summary()
    }

    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        self.inner.safety_counts()
    }

    /// The classifier reads its cameras at its size: other sizes are refused by the inner env
    /// or, for the same cameras, would starve the classifier, so only its size is accepted.
    fn attach_cameras(&mut self, cameras: &[CameraName], size_px: u32) -> Result<(), EnvError> {
        if size_px != self.classifier.image_size_px() {
            return Err(EnvError::Classifier(format!(
                "the reward classifier reads {} px frames; the run asks for {size_px} px (set vision.image_size_px = {})",
                self.classifier.image_size_px(),
                self.classifier.image_size_px()
            )));
        }
        let mut all: Vec<CameraName> = self.classifier.cameras().to_vec();
        all.extend(cameras.iter().filter(|c| !all.contains(c)).copied().collect::<Vec<_>>());
        self.inner.attach_cameras(&all, size_px)
    }

    fn body_shapes(&self) -> Option<Arc<crate::env::bodies::BodyShapes>> {
        self.inner.body_shapes()
    }

    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.inner.body_poses_in_world()
    }
}
