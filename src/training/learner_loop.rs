//! The learner loop, written once for every runtime: it takes what an actor sends up the link
//! (transitions as they happen, then each finished episode with its PACT annotation), updates
//! RLPD-SAC, and publishes the policy every `param_sync_interval` learner steps.
//!
//! The sync runtime calls [`LearnerLoop::receive`] and [`LearnerLoop::updates_for_env_step`]
//! inline from the actor's link; the async runtime runs [`LearnerLoop::serve`] on its own
//! thread, draining a bounded channel between updates.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::{mpsc, watch};

use crate::rl::replay::Transition;
use crate::rl::transitions;
use crate::training::learner::{Learner, PolicySnapshot};

use super::link::{FinishedEpisode, Upward};
use super::run::Run;
use super::{TrainError, TrainObserver};

/// Learner steps between update-metric lines in metrics.jsonl.
const UPDATE_LOG_INTERVAL: u64 = 50;

pub(super) struct LearnerLoop<'a> {
    run: &'a mut Run,
    learner: &'a mut Learner,
    observer: &'a mut dyn TrainObserver,
    publish: watch::Sender<Arc<PolicySnapshot>>,
    /// Told each actor's episode count at every checkpoint (remote actors forget what is in
    /// one).
    committed: Option<Arc<watch::Sender<BTreeMap<u32, u64>>>>,
}

impl<'a> LearnerLoop<'a> {
    pub(super) fn new(
        run: &'a mut Run,
        learner: &'a mut Learner,
        observer: &'a mut dyn TrainObserver,
        publish: watch::Sender<Arc<PolicySnapshot>>,
    ) -> Self {
        Self { run, learner, observer, publish, committed: None }
    }

    /// Reports each checkpoint's per-actor episode counts on `committed`.
    pub(super) fn reporting_commits(
        mut self,
        committed: Arc<watch::Sender<BTreeMap<u32, u64>>>,
    ) -> Self {
        self.committed = Some(committed);
        self
    }

    /// Takes one message from an actor.
    pub(super) fn receive(
        &mut self,
        message: Upward,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<(), TrainError> {
        match message {
            Upward::Transition(transition) => {
                self.learner.add(&transition)?;
                self.run.progress.env_steps += 1;
                Ok(())
            }
            Upward::Episode(finished) => self.finish_episode(*finished, should_stop),
            Upward::Failed { actor, message } => Err(TrainError::ActorFailed { actor, message }),
        }
    }

    /// Env steps received so far (the resumed run's included).
    pub(super) fn env_steps(&self) -> u64 {
        self.run.progress.env_steps
    }

    /// Whether the replay holds enough online transitions (`training_starts`) to learn from.
    pub(super) fn ready(&self) -> bool {
        self.learner.online.len() >= self.run.config.training.training_starts
    }

    /// The sync runtime's schedule: `learner_steps_per_env_step` updates after an env step,
    /// once the learner is ready.
    pub(super) fn updates_for_env_step(&mut self) -> Result<(), TrainError> {
        if self.ready() {
            for _ in 0..self.run.config.training.learner_steps_per_env_step {
                self.update()?;
            }
        }
        Ok(())
    }

    /// One learner step: update, log every `UPDATE_LOG_INTERVAL` steps, publish every
    /// `param_sync_interval`.
    pub(super) fn update(&mut self) -> Result<(), TrainError> {
        let metrics = self.learner.step()?;
        if self.learner.steps.is_multiple_of(UPDATE_LOG_INTERVAL) {
            self.run.log_update(self.learner.steps, &metrics)?;
        }
        if self.learner.steps.is_multiple_of(self.run.config.training.param_sync_interval) {
            self.publish.send_replace(Arc::new(self.learner.snapshot()));
        }
        Ok(())
    }

    /// The learner's side of a finished episode: apply its annotation (segments, preference
    /// pairs), measure the critic bias, log, then evaluate (beside the learner) and checkpoint
    /// when due.
    fn finish_episode(
        &mut self,
        finished: FinishedEpisode,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<(), TrainError> {
        let FinishedEpisode { episode, annotation, safety } = finished;
        let learner = &mut *self.learner;
        if let Some(annotation) = &annotation {
            learner.annotate(annotation);
        }
        learner.penalise_takeovers(&episode.steps);
        let transitions: Vec<Transition> =
            episode.steps.iter().map(transitions::transition).collect();
        let profile = learner.q_profile(&transitions);
        let bias = Learner::critic_bias(&profile, &transitions, |step| {
            annotation.as_ref().is_some_and(|a| a.segment_at(step).is_some())
        });
        // The report draws Q against G_t on intervention-containing successful episodes (the
        // paper's case studies); only those carry the profile, to keep the log small.
        let profile = (episode.summary.success && episode.summary.takeovers > 0).then_some(profile);
        self.run.on_episode(
            &episode,
            annotation.as_ref(),
            (bias, profile),
            safety,
            learner.steps,
            self.observer,
        )?;
        self.run.maybe_evaluate(learner, self.observer, should_stop)?;
        if self.run.checkpoint_due() {
            // A checkpoint holds every evaluation of the moments before it: a run resumed from
            // it misses no point of its learning curve.
            self.run.finish_evaluation(self.observer, should_stop)?;
            self.run.checkpoint(learner, true)?;
            // The actors go on with the checkpoint's policy, as the actors of a run resumed from
            // it start with it: a resumed sync run then acts as the uninterrupted one (every
            // other draw is seeded by step or episode), not from a snapshot up to
            // `param_sync_interval` steps older.
            self.publish.send_replace(Arc::new(learner.snapshot()));
            if let Some(committed) = &self.committed {
                committed.send_replace(self.run.receipts.clone());
            }
        }
        Ok(())
    }

    /// The async runtime's learner thread: drain what has arrived, then update (once ready),
    /// until every actor has hung up; `learner_steps` tells the actors' pacing how far it is.
    /// Returns whether the run was stopped early.
    pub(super) fn serve(
        mut self,
        mut receiver: mpsc::Receiver<Upward>,
        learner_steps: &AtomicU64,
        should_stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<bool, TrainError> {
        loop {
            let mut received = false;
            loop {
                match receiver.try_recv() {
                    Ok(message) => {
                        self.receive(message, should_stop)?;
                        received = true;
                    }
                    Err(mpsc::error::TryRecvError::Empty) => break,
                    Err(mpsc::error::TryRecvError::Disconnected) => return Ok(should_stop()),
                }
            }
            if should_stop() {
                // Keep draining until the actor, which polls the same flag, hangs up.
                std::thread::sleep(std::time::Duration::from_millis(1));
                continue;
            }
            if self.ready() {
                self.update()?;
                learner_steps.store(self.learner.steps, Ordering::SeqCst);
            } else if !received {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
    }
}
