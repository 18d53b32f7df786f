//! [`PersonEnv`]: the robot's env as a person's session runs it, in real time, with their
//! commands deciding where episodes end.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::status::StatusLine;
use super::{Controller, Outcome, Session, SuccessJudge};
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};
use crate::robot::safety::SafetyCounts;
use crate::teleop::Command;

/// How often a start that waits for the objects to be arranged repeats its prompt.
pub const ARRANGE_REMINDER: Duration = Duration::from_secs(30);

/// A mark that ends the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mark {
    Success,
    Failure,
    Reset,
}

/// `inner` with the person's session around every step (see the `person` module).
pub struct PersonEnv {
    inner: Box<dyn Env>,
    session: Arc<Session>,
    line: StatusLine,
    paused: bool,
    /// A mark given while paused, applied at the next step.
    pending: Option<Mark>,
    step: usize,
    safety: Option<SafetyCounts>,
}

impl PersonEnv {
    pub fn new(inner: Box<dyn Env>, session: Arc<Session>) -> Self {
        let line = StatusLine::new(session.config().status_line);
        let control_hz = inner.spec().control_hz;
        let horizon = inner.spec().horizon_steps;
        session.update_status(|s| {
            s.control_hz = control_hz;
            s.horizon_steps = horizon;
        });
        Self { inner, session, line, paused: false, pending: None, step: 0, safety: None }
    }

    /// Takes the commands that arrived: marks (the first one counts), pause toggles, quit.
    fn take_commands(&mut self) -> Option<Mark> {
        let mut mark = self.pending.take();
        for command in self.session.commands.take() {
            match command {
                Command::Success => mark = mark.or(Some(Mark::Success)),
                Command::Failure => mark = mark.or(Some(Mark::Failure)),
                Command::ResetNow => mark = mark.or(Some(Mark::Reset)),
                Command::Pause => self.paused = !self.paused,
                Command::Quit => self.session.stop(),
            }
        }
        mark
    }

    /// Holds the loop while paused, the clock running (a replay's input keeps arriving).
    fn wait_while_paused(&mut self) -> Result<(), EnvError> {
        while self.paused {
            self.session.update_status(|s| s.controller = Controller::Paused);
            self.line.draw(&self.session.status(), false);
            self.session.clock.tick();
            if let Some(mark) = self.take_commands() {
                self.pending = Some(mark);
            }
            if self.paused && self.session.clock.replay_finished() {
                // The recorded session ended paused (a person stopping with Ctrl-C, which no
                // device records): the replay stops there too.
                tracing::info!(
                    "the replayed input ended while paused: stopping as the session did"
                );
                self.session.stop();
            }
            if self.session.stopped() {
                return Err(EnvError::Interrupted);
            }
            if !self.paused {
                self.session.clock.settle();
                self.session.update_status(|s| s.controller = Controller::Policy);
            }
        }
        Ok(())
    }

    /// Holds the episode's start while the person arranges the task's objects, the arm holding
    /// at its start pose, until they mark success (their success key or button: "ready").
    /// Nothing else starts it: failure and reset marks are ignored here, a pause changes
    /// nothing (the arm holds either way), quit stops the run. A reset that does not come
    /// keeps the arm holding and repeats the prompt every [`ARRANGE_REMINDER`]; a replay
    /// that ends before it stops the run, as the recorded session did.
    fn wait_for_arrangement(&mut self, what: &str) -> Result<(), EnvError> {
        tracing::info!("{what}; then mark success to start the episode");
        self.session.update_status(|s| s.controller = Controller::Arranging);
        let mut reminded = Instant::now();
        loop {
            self.line.draw(&self.session.status(), false);
            self.session.clock.tick();
            for command in self.session.commands.take() {
                match command {
                    Command::Success => {
                        self.session.clock.settle();
                        self.session.update_status(|s| s.controller = Controller::Policy);
                        return Ok(());
                    }
                    Command::Quit => self.session.stop(),
                    Command::Failure | Command::ResetNow | Command::Pause => {}
                }
            }
            if self.session.clock.replay_finished() {
                tracing::info!("the replayed input ended before the objects were arranged");
                self.session.stop();
            }
            if self.session.stopped() {
                return Err(EnvError::Interrupted);
            }
            if reminded.elapsed() >= ARRANGE_REMINDER {
                tracing::warn!("still waiting: {what}; then mark success (the arm holds)");
                reminded = Instant::now();
            }
        }
    }

    /// A safety notice when the inner env's safety layer changed a command this step.
    fn safety_notice(&mut self) -> Option<String> {
        let now = self.inner.safety_counts()?;
        let before = self.safety.replace(now).unwrap_or_default();
        let rules = [
            ("e-stop", before.estop, now.estop),
            ("a non-finite target", before.non_finite, now.non_finite),
            ("a joint limit", before.joint_limit, now.joint_limit),
            ("the joint step limit", before.joint_step, now.joint_step),
            ("the workspace", before.workspace, now.workspace),
            ("the TCP speed limit", before.tcp_speed, now.tcp_speed),
        ];
        rules
            .iter()
            .find(|(_, was, is)| is > was)
            .map(|(rule, _, is)| format!("safety: {rule} cut a command ({is} so far)"))
    }
}

/// `outcome` as `mark` ends it under `judge` (a step that already ended keeps its end).
fn apply_mark(outcome: &mut StepOutcome, mark: Mark, judge: SuccessJudge) {
    if outcome.done() {
        return;
    }
    match (mark, judge) {
        (Mark::Success, SuccessJudge::Person) => {
            outcome.success = true;
            outcome.terminated = true;
            outcome.reward = 1.0;
        }
        // Under the rule the success key only ends the episode; the rule said no.
        (Mark::Success, SuccessJudge::Rule) | (Mark::Reset, _) => outcome.truncated = true,
        // A failure for good: terminal, nothing to bootstrap from.
        (Mark::Failure, _) => outcome.terminated = true,
    }
}

fn outcome_of(outcome: &StepOutcome, mark: Option<Mark>) -> Outcome {
    match (outcome.success, mark) {
        (true, _) => Outcome::Success,
        (false, Some(Mark::Failure)) => Outcome::Failure,
        (false, Some(Mark::Reset | Mark::Success)) => Outcome::Reset,
        (false, None) => Outcome::TimeUp,
    }
}

impl Env for PersonEnv {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        // Marks meant for the episode that ended go; a pause or a quit still counts.
        self.take_commands();
        self.pending = None;
        if self.session.stopped() {
            return Err(EnvError::Interrupted);
        }
        let observation = self.inner.reset(seed)?;
        if let Some(what) = self.inner.arrangement() {
            self.wait_for_arrangement(&what)?;
        }
        self.safety = self.inner.safety_counts();
        self.step = 0;
        self.session.clock.settle();
        self.session.update_status(|s| {
            s.episode += 1;
            s.step = 0;
        });
        self.line.draw(&self.session.status(), true);
        Ok(observation)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        self.wait_while_paused()?;
        let started = Instant::now();
        let mut outcome = self.inner.step(action)?;
        let late =
            !self.session.clock.is_virtual() && started.elapsed() > self.session.clock.period();
        self.session.clock.tick();
        self.step += 1;
        let mark = self.take_commands();
        if let Some(mark) = mark {
            apply_mark(&mut outcome, mark, self.session.config().success);
        }
        let notice = self.safety_notice().or_else(|| {
            outcome
                .workspace_clipped
                .then(|| "workspace: the target was held at the box's edge".to_string())
        });
        let step = self.step;
        let ended = outcome.done().then(|| outcome_of(&outcome, mark));
        let tcp = outcome.observation.tcp_in_base.translation.vector;
        self.session.update_status(|s| {
            s.step = step;
            s.tcp_in_base_m = Some([tcp.x, tcp.y, tcp.z]);
            s.late_cycles += u64::from(late);
            if let Some(notice) = notice {
                s.notice = Some((notice, Instant::now()));
            }
            s.last_outcome = ended.or(s.last_outcome);
        });
        let status = self.session.status();
        match ended {
            // After an episode's line the cursor stays on a fresh row for the command's own
            // output; the next reset draws the status again.
            Some(ended) => self.line.print(&format!(
                "episode {}: {} after {} ({:.1} s), {} so far",
                status.episode,
                ended.as_str(),
                crate::util::plural::count(step as u64, "step"),
                step as f64 / status.control_hz,
                crate::util::plural::count(u64::from(status.takeovers), "takeover"),
            )),
            None => self.line.draw(&status, false),
        }
        Ok(outcome)
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.inner.reset_summary()
    }

    fn safety_counts(&self) -> Option<SafetyCounts> {
        self.inner.safety_counts()
    }

    fn attach_cameras(
        &mut self,
        cameras: &[crate::camera::CameraName],
        size_px: u32,
    ) -> Result<(), EnvError> {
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

    fn running() -> StepOutcome {
        StepOutcome::sparse(Observation::at_rest(), false, 5, 100, false, false)
    }

    #[test]
    fn marks_end_the_episode_as_the_judge_says() {
        // mark, judge -> (success, terminated, truncated, reward)
        let cases = [
            (Mark::Success, SuccessJudge::Person, (true, true, false, 1.0)),
            (Mark::Success, SuccessJudge::Rule, (false, false, true, 0.0)),
            (Mark::Failure, SuccessJudge::Person, (false, true, false, 0.0)),
            (Mark::Failure, SuccessJudge::Rule, (false, true, false, 0.0)),
            (Mark::Reset, SuccessJudge::Person, (false, false, true, 0.0)),
        ];
        for (mark, judge, expected) in cases {
            let mut outcome = running();
            apply_mark(&mut outcome, mark, judge);
            assert_eq!(
                (outcome.success, outcome.terminated, outcome.truncated, outcome.reward),
                expected,
                "{mark:?} under {judge:?}"
            );
            assert!(outcome.done());
        }
        // A step the rule already ended keeps its end: a late failure key does not undo it.
        let mut succeeded = StepOutcome::sparse(Observation::at_rest(), true, 5, 100, false, false);
        apply_mark(&mut succeeded, Mark::Failure, SuccessJudge::Person);
        assert!(succeeded.success && succeeded.terminated);
        assert_eq!(outcome_of(&succeeded, Some(Mark::Failure)), Outcome::Success);
        assert_eq!(outcome_of(&running(), None), Outcome::TimeUp);
    }
}
