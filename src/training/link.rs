//! The link between an actor and the learner: what crosses it and its in-process ends.
//!
//! Upward, an actor sends every transition as it happens, then each finished episode with its
//! PACT annotation and the env's safety counts (after all its transitions), or why it failed.
//! Downward, the learner publishes versioned policy snapshots on a `watch` channel (the latest
//! wins: an actor never acts on a queue of stale ones). Two ends exist:
//! - [`Inline`]: the sync runtime; sending runs the learner loop on the same thread, so a run
//!   is reproducible from its seed;
//! - [`Channel`]: the async runtime; a bounded channel to the learner thread, with pacing that
//!   keeps a simulated actor from running ahead of the learner (the bound is the
//!   backpressure: a slow learner slows the actor, never grows memory).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::{mpsc, watch};

use crate::pact::EpisodeAnnotation;
use crate::recording::Episode;
use crate::rl::replay::Transition;
use crate::robot::safety::SafetyCounts;
use crate::training::learner::PolicySnapshot;

use super::TrainError;
use super::learner_loop::LearnerLoop;

/// What an actor sends the learner.
pub enum Upward {
    Transition(Transition),
    /// A finished episode, sent after all its transitions.
    Episode(Box<FinishedEpisode>),
    /// The actor stopped on this error (its message: the error itself stays with the actor's
    /// thread, which returns it).
    Failed {
        actor: u32,
        message: String,
    },
}

/// A finished episode with what the actor worked out about it.
pub struct FinishedEpisode {
    pub episode: Episode,
    /// PACT's segments and preference pairs (episodes with a takeover, PACT arms only).
    pub annotation: Option<EpisodeAnnotation>,
    /// Commands the env's safety layer changed so far (cumulative).
    pub safety: Option<SafetyCounts>,
}

/// An actor's end of the link.
pub trait ActorEnd {
    /// Env steps the run has so far, every actor's (the budget `max_env_steps` is the run's).
    fn env_steps(&self) -> u64;
    /// The learner's policy snapshots, newest first to be read.
    fn policies(&self) -> watch::Receiver<Arc<PolicySnapshot>>;
    /// Delivers `message`. An error means the learner cannot take more: it failed (inline, its
    /// own error) or is gone (a channel; the learner's own error explains why).
    fn send(&mut self, message: Upward) -> Result<(), TrainError>;
}

/// The sync runtime's end: the learner loop runs inside `send`, an env step then
/// `learner_steps_per_env_step` updates.
pub(super) struct Inline<'l, 'a> {
    pub(super) learner: &'l mut LearnerLoop<'a>,
    pub(super) policies: watch::Receiver<Arc<PolicySnapshot>>,
    pub(super) should_stop: &'l dyn Fn() -> bool,
}

impl ActorEnd for Inline<'_, '_> {
    fn env_steps(&self) -> u64 {
        self.learner.env_steps()
    }

    fn policies(&self) -> watch::Receiver<Arc<PolicySnapshot>> {
        self.policies.clone()
    }

    fn send(&mut self, message: Upward) -> Result<(), TrainError> {
        let env_step = matches!(message, Upward::Transition(_));
        self.learner.receive(message, self.should_stop)?;
        if env_step {
            self.learner.updates_for_env_step()?;
        }
        Ok(())
    }
}

/// The async runtime's actor end: a bounded channel to the learner thread.
pub(super) struct Channel<'s> {
    pub(super) sender: mpsc::Sender<Upward>,
    pub(super) policies: watch::Receiver<Arc<PolicySnapshot>>,
    pub(super) pacing: Pacing,
    pub(super) should_stop: &'s (dyn Fn() -> bool + Sync),
    /// The run's env steps when this process began.
    pub(super) start_env_steps: u64,
    /// Transitions sent by this process, every actor's (each actor's end holds a clone).
    pub(super) sent: Arc<AtomicU64>,
}

impl ActorEnd for Channel<'_> {
    fn env_steps(&self) -> u64 {
        self.start_env_steps + self.sent.load(Ordering::SeqCst)
    }

    fn policies(&self) -> watch::Receiver<Arc<PolicySnapshot>> {
        self.policies.clone()
    }

    fn send(&mut self, message: Upward) -> Result<(), TrainError> {
        let env_step = matches!(message, Upward::Transition(_));
        self.sender.blocking_send(message).map_err(|_| TrainError::ThreadDied("learner"))?;
        if env_step {
            let sent = self.sent.fetch_add(1, Ordering::SeqCst) + 1;
            self.pacing.wait(sent, self.should_stop);
        }
        Ok(())
    }
}

/// Keeps a simulated actor from running ahead of the learner: past the warm-up, at most
/// `slack` env steps beyond `learner_steps_per_env_step`. (On the real arm the control rate
/// paces the actor and the learner simply keeps up.)
#[derive(Clone)]
pub(super) struct Pacing {
    pub(super) learner_steps: Arc<AtomicU64>,
    pub(super) start_learner_steps: u64,
    pub(super) collected_before: u64,
    pub(super) training_starts: u64,
    pub(super) env_steps_per_learner_step: f64,
    pub(super) slack: u64,
}

impl Pacing {
    /// Never holds an actor back (its warm-up never ends): for measurements and tests of the
    /// link alone.
    pub(super) fn unpaced() -> Self {
        Self {
            learner_steps: Arc::new(AtomicU64::new(0)),
            start_learner_steps: 0,
            collected_before: 0,
            training_starts: u64::MAX,
            env_steps_per_learner_step: 1.0,
            slack: 0,
        }
    }

    /// Whether an actor may go on, `collected_this_run` env steps into this process.
    pub(super) fn allows(&self, collected_this_run: u64) -> bool {
        let learned =
            self.learner_steps.load(Ordering::SeqCst).saturating_sub(self.start_learner_steps);
        may_act(
            self.collected_before,
            collected_this_run,
            self.training_starts,
            learned,
            self.env_steps_per_learner_step,
            self.slack,
        )
    }

    fn wait(&self, collected_this_run: u64, should_stop: &dyn Fn() -> bool) {
        while !should_stop() && !self.allows(collected_this_run) {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    }
}

/// Whether the actor may take its next env step: always during the warm-up (until
/// `training_starts` transitions are held); after it, while the env steps collected since
/// learning began *in this process* are at most `slack` beyond `learned` (the learner steps of
/// this process) times `env_steps_per_learner_step`. A resumed run starts with its replay full
/// of earlier transitions (`collected_before`), which its learner stepped through before the
/// checkpoint: they are not owed again.
pub(super) fn may_act(
    collected_before: u64,
    collected_this_run: u64,
    training_starts: u64,
    learned: u64,
    env_steps_per_learner_step: f64,
    slack: u64,
) -> bool {
    let learning_began_at = training_starts.max(collected_before);
    let collected = collected_before + collected_this_run;
    if collected <= learning_began_at {
        return true;
    }
    collected - learning_began_at <= (learned as f64 * env_steps_per_learner_step) as u64 + slack
}

#[cfg(test)]
mod tests {
    use super::may_act;

    #[test]
    fn pacing_lets_a_resumed_actor_go_on_at_once() {
        // A fresh run, training_starts 100, slack 50, one env step per learner step: free
        // during the warm-up, then at most 50 steps ahead of the learner.
        assert!(may_act(0, 100, 100, 0, 1.0, 50));
        assert!(may_act(0, 150, 100, 0, 1.0, 50));
        assert!(!may_act(0, 151, 100, 0, 1.0, 50));
        assert!(may_act(0, 151, 100, 1, 1.0, 50));
        // Resumed with 30,000 transitions in the replay and no learner step yet in this
        // process: the slack is free, beyond it the learner must keep up, as in a fresh run
        // (the actor does not wait for the learner to catch up with the whole replay).
        assert!(may_act(30_000, 0, 100, 0, 1.0, 50));
        assert!(may_act(30_000, 50, 100, 0, 1.0, 50));
        assert!(!may_act(30_000, 51, 100, 0, 1.0, 50));
        assert!(may_act(30_000, 1_050, 100, 1_000, 1.0, 50));
        // Resumed inside the warm-up (60 held): free up to training_starts.
        assert!(may_act(60, 40, 100, 0, 1.0, 50));
        assert!(may_act(60, 90, 100, 0, 1.0, 50));
        assert!(!may_act(60, 91, 100, 0, 1.0, 50));
    }
}
