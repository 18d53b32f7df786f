//! The periodic evaluation beside the learner: the policy of one moment evaluated on its own
//! named thread (`pact-eval`) while the learner goes on updating, one evaluation at a time.
//!
//! An evaluation is physics-bound (the env stepped through every held-out episode), and in a
//! run the learner is the bottleneck: on the learner's thread an evaluation would stop the
//! updates for its whole length (up to an eighth of an insertion run's training time, while
//! the policy still fails and its episodes run to the horizon). Beside it, the learner waits
//! only where the next evaluation falls due before the last has ended.
//!
//! What an evaluation decides belongs to the moment it saw, never to the one its result comes
//! back in: its learning-curve point carries its snapshot's env and learner steps, and where it
//! could become the best checkpoint, that moment's full checkpoint is written as a candidate
//! before the evaluation starts (renamed to `best/` or removed when the result comes). A run's
//! numbers are those of evaluating on the learner's thread; only the wall clock differs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::config::Config;
use crate::training::evaluation::{EvalOutputs, EvalReport, EvalSeeds, Watcher, evaluate};
use crate::training::learner::PolicySnapshot;

use super::{TrainError, interruptible};

/// What an evaluation was of: the moment its snapshot was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Moment {
    pub(super) env_steps: u64,
    pub(super) learner_steps: u64,
    /// Whether that moment's checkpoint was written as the best candidate.
    pub(super) candidate: bool,
}

/// An evaluation's result: the deployed policy's report, and the online policy's where a
/// policy average is deployed and `extensions.evaluate_online_policy` asks for both.
#[derive(Debug, Clone)]
pub(super) struct Outcome {
    pub(super) deployed: EvalReport,
    pub(super) online: Option<EvalReport>,
}

/// `None`: the run was stopped during the evaluation, which then counts for nothing.
type Finished = Result<Option<Outcome>, TrainError>;

/// The evaluation running now. Dropping it stops the thread at its next env step and waits for
/// it, so no evaluation outlives its run.
pub(super) struct InFlight {
    pub(super) moment: Moment,
    cancel: Arc<AtomicBool>,
    thread: Option<JoinHandle<Finished>>,
}

impl InFlight {
    /// Starts evaluating `deployed` (and `online`, on the same seeds) for `moment`.
    pub(super) fn start(
        config: &Config,
        deployed: PolicySnapshot,
        online: Option<PolicySnapshot>,
        moment: Moment,
    ) -> Result<Self, TrainError> {
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = Arc::clone(&cancel);
        let config = config.clone();
        let thread = std::thread::Builder::new()
            .name("pact-eval".into())
            .spawn(move || {
                let should_stop = || stop.load(Ordering::SeqCst);
                let validate = |snapshot: &PolicySnapshot| {
                    interruptible(evaluate(
                        &config,
                        snapshot,
                        config.training.eval_episodes,
                        EvalSeeds::Validation,
                        EvalOutputs::default(),
                        Watcher::Nobody,
                        &should_stop,
                    ))
                };
                let Some(deployed) = validate(&deployed)? else { return Ok(None) };
                let online = match &online {
                    Some(snapshot) => match validate(snapshot)? {
                        Some(report) => Some(report),
                        None => return Ok(None),
                    },
                    None => None,
                };
                Ok(Some(Outcome { deployed, online }))
            })
            .map_err(|_| TrainError::ThreadDied("periodic evaluation"))?;
        Ok(Self { moment, cancel, thread: Some(thread) })
    }

    pub(super) fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Waits for the result, stopping the evaluation as soon as `should_stop` turns true.
    pub(super) fn wait(
        mut self,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<Option<Outcome>, TrainError> {
        while !self.is_finished() {
            if should_stop() {
                self.cancel.store(true, Ordering::SeqCst);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let thread = self.thread.take().expect("joined only here and in drop");
        match thread.join() {
            Ok(finished) => finished,
            // A panic in the evaluation goes on in the learner's thread, which waits for it.
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            self.cancel.store(true, Ordering::SeqCst);
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::action::AGENT_ACTION_DIM;
    use crate::training::learner::Learner;

    fn snapshot(config: &Config) -> PolicySnapshot {
        let (env, _) = crate::world::make_env(config).unwrap();
        Learner::new(
            config,
            env.spec().state_dim(),
            AGENT_ACTION_DIM,
            &[],
            &crate::nn::device::cpu(),
        )
        .unwrap()
        .deployed_snapshot()
    }

    const MOMENT: Moment = Moment { env_steps: 1_000, learner_steps: 900, candidate: false };

    #[test]
    fn an_evaluation_beside_the_learner_scores_each_policy_it_was_given_on_the_validation_seeds() {
        let mut config = Config::default();
        config.training.eval_episodes = 3;
        let policy = snapshot(&config);
        let inline = evaluate(
            &config,
            &policy,
            3,
            EvalSeeds::Validation,
            EvalOutputs::default(),
            Watcher::Nobody,
            &|| false,
        )
        .unwrap();
        // The deployed and the online policy (here the same) each over eval_episodes episodes,
        // as the same evaluation run inline scores them.
        let beside = InFlight::start(&config, policy.clone(), Some(policy), MOMENT).unwrap();
        assert_eq!(beside.moment, MOMENT);
        let outcome = beside.wait(&|| false).unwrap().expect("not stopped");
        for report in [&outcome.deployed, outcome.online.as_ref().expect("asked for")] {
            assert_eq!(report.episodes, 3);
            assert_eq!(report.successes, inline.successes);
            assert_eq!(report.mean_length, inline.mean_length);
        }
    }

    #[test]
    fn a_stop_during_an_evaluation_leaves_no_result() {
        let mut config = Config::default();
        // Far more episodes than the test could wait for: only the stop ends them.
        config.training.eval_episodes = 100_000;
        let policy = snapshot(&config);
        let evaluation = InFlight::start(&config, policy.clone(), None, MOMENT).unwrap();
        assert!(evaluation.wait(&|| true).unwrap().is_none());
        // Dropped unfinished, an evaluation is stopped and joined.
        drop(InFlight::start(&config, policy, None, MOMENT).unwrap());
    }
}
