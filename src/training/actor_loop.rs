//! The actor loop, written once for every runtime and link: episodes with the learned policy
//! acting and the operator supervising, every step sent up the link as it happens, then the
//! episode with its PACT annotation (localised here, on the acting side, where the whole
//! episode and the frozen progress model are at hand).

use std::sync::Arc;

use burn::tensor::Device;

use crate::config::Config;
use crate::pact::{self, progress::ProgressModel};
use crate::recording::StepRecord;
use crate::rl::transitions;
use crate::rollout::{RolloutError, actor_episode_index, run_episode_with, train_seed};
use crate::teleop::scripted::Mode;
use crate::training::actor::{ActionMode, SacPolicy};
use crate::vision::observation::{PixelEncoder, PixelEnv};

use super::TrainError;
use super::link::{ActorEnd, FinishedEpisode, Upward};

/// Where an actor starts: the run's counts (zeros, or a resumed checkpoint's) and what its
/// policy needs.
pub(super) struct ActorStart {
    /// The device the policy acts on (the learner's inner, non-autodiff device).
    pub(super) device: Device,
    /// Random actions still owed before the policy acts (`training_starts` minus what the
    /// replay already holds).
    pub(super) warmup: usize,
    /// This actor's id: its episodes are numbered `rollout::actor_episode_index(actor, n)`.
    pub(super) actor: u32,
    /// Episodes the learner already has from this actor (a resumed run's count).
    pub(super) episodes: u64,
    pub(super) pixel_encoder: Option<Arc<PixelEncoder>>,
}

/// Acts until the run has `max_env_steps` (all actors together, as the link counts them) or
/// until `should_stop`; returns whether it was stopped early.
/// An env or annotation failure is sent up the link as `Failed` and returned. With a
/// `progress` model the actor annotates its episodes (in process); without one the learner
/// does (a remote actor).
pub(super) fn act(
    config: &Config,
    progress: Option<&ProgressModel>,
    link: &mut dyn ActorEnd,
    start: ActorStart,
    should_stop: &dyn Fn() -> bool,
) -> Result<bool, TrainError> {
    let (env, mut operator) = crate::world::make_supervised(config, Mode::Supervise)?;
    let mut env = PixelEnv::wrap(env, start.pixel_encoder.as_ref())?;
    let policies = link.policies();
    let first = policies.borrow().clone();
    let mut policy = SacPolicy::new(first, start.device, ActionMode::Sample)
        .following(policies)
        .with_random_warmup(start.warmup)
        .with_grasp_epsilon(config.extensions.grasp_epsilon);
    let watching = crate::world::person::open_session()
        .filter(|_| crate::world::is_person(config))
        .filter(|_| progress.is_some_and(|model| !model.reads_images()));
    let mut local = start.episodes;
    while link.env_steps() < config.training.max_env_steps {
        if should_stop() {
            return Ok(true);
        }
        // The first send that fails ends what this episode sends; the episode itself runs to
        // its end (the env is left as an episode end leaves it).
        let mut failure: Option<TrainError> = None;
        let mut so_far: Vec<StepRecord> = Vec::new();
        let mut on_step = |step: &StepRecord| {
            if failure.is_none()
                && let Err(e) = link.send(Upward::Transition(transitions::transition(step)))
            {
                failure = Some(e);
            }
            // A person watching sees the progress model's p_t as the episode goes (a state
            // model: a pixel one would encode every frame again at each step).
            if let (Some(session), Some(model)) = (&watching, progress) {
                so_far.push(step.clone());
                if let Ok(p) = model.predict(&so_far)
                    && let Some(&last) = p.last()
                {
                    session.show_progress(f64::from(last));
                }
            }
        };
        let index = actor_episode_index(start.actor, local);
        let result = run_episode_with(
            env.as_mut(),
            Some(&mut policy),
            Some(operator.as_mut()),
            index,
            train_seed(config.seed, index),
            should_stop,
            &mut on_step,
        );
        if let Some(e) = failure {
            return Err(e);
        }
        let episode = match result {
            Ok(episode) => episode,
            Err(RolloutError::Interrupted) => return Ok(true),
            Err(e) => {
                let _ = link.send(Upward::Failed { actor: start.actor, message: e.to_string() });
                return Err(e.into());
            }
        };
        let annotation = match progress
            .map(|progress| pact::annotate(&episode.steps, progress, &config.pact))
            .transpose()
            .map(Option::flatten)
        {
            Ok(annotation) => annotation,
            Err(e) => {
                let _ = link.send(Upward::Failed { actor: start.actor, message: e.to_string() });
                return Err(e.into());
            }
        };
        link.send(Upward::Episode(Box::new(FinishedEpisode {
            episode,
            annotation,
            safety: env.safety_counts(),
        })))?;
        local += 1;
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use tokio::sync::watch;

    use super::{ActorStart, act};
    use crate::config::Config;
    use crate::env::Env;
    use crate::env::action::AGENT_ACTION_DIM;
    use crate::pact::progress::ProgressModel;
    use crate::recording::StepRecord;
    use crate::training::TrainError;
    use crate::training::learner::{Learner, PolicySnapshot};
    use crate::training::link::{ActorEnd, Upward};
    use crate::world::sim::SimEnv;

    /// A link that records what the actor sends, and refuses every send from `fail_at` on.
    struct Recorder {
        policies: watch::Receiver<Arc<PolicySnapshot>>,
        /// What was sent, in order.
        log: Vec<Sent>,
        fail_at: Option<usize>,
        /// Sends refused.
        refused: usize,
    }

    #[derive(Debug, PartialEq)]
    enum Sent {
        Transition,
        Episode { steps: usize },
        Failed,
    }

    impl ActorEnd for Recorder {
        fn env_steps(&self) -> u64 {
            self.log.iter().filter(|s| **s == Sent::Transition).count() as u64
        }

        fn policies(&self) -> watch::Receiver<Arc<PolicySnapshot>> {
            self.policies.clone()
        }

        fn send(&mut self, message: Upward) -> Result<(), TrainError> {
            if self.fail_at.is_some_and(|at| self.log.len() >= at) {
                self.refused += 1;
                return Err(TrainError::ThreadDied("learner"));
            }
            self.log.push(match message {
                Upward::Transition(_) => Sent::Transition,
                Upward::Episode(finished) => Sent::Episode { steps: finished.episode.steps.len() },
                Upward::Failed { .. } => Sent::Failed,
            });
            Ok(())
        }
    }

    fn setup(dir: &std::path::Path) -> (Config, ProgressModel, Recorder, ActorStart) {
        let mut config = Config::default();
        config.training.max_env_steps = 150;
        let demos = crate::training::demos::record(
            &config,
            &dir.join("demos.mcap"),
            false,
            2,
            6,
            &mut |_, _, _| {},
            &|| false,
        )
        .unwrap()
        .episodes;
        let steps: Vec<&[StepRecord]> = demos.iter().map(|e| e.steps.as_slice()).collect();
        let mut progress = config.pact.progress.clone();
        progress.train_steps = 20;
        let device = crate::nn::device::cpu();
        let model = ProgressModel::train(&steps, &progress, config.sac.gamma, 1, &device).unwrap();
        let (env, _) = SimEnv::with_expert(&config).unwrap();
        let learner =
            Learner::new(&config, env.spec().state_dim(), AGENT_ACTION_DIM, &[], &device).unwrap();
        let (_, policies) = watch::channel(Arc::new(learner.snapshot()));
        let start = ActorStart {
            device: learner.sac.inner_device().clone(),
            warmup: 1_000,
            actor: 0,
            episodes: 0,
            pixel_encoder: None,
        };
        (config, model, Recorder { policies, log: Vec::new(), fail_at: None, refused: 0 }, start)
    }

    #[test]
    fn each_episode_is_sent_after_all_its_transitions_until_the_budget() {
        let dir = tempfile::tempdir().unwrap();
        let (config, model, mut link, start) = setup(dir.path());
        let stopped = act(&config, Some(&model), &mut link, start, &|| false).unwrap();
        assert!(!stopped);
        let mut transitions_since_episode = 0;
        let mut total = 0;
        for sent in &link.log {
            match sent {
                Sent::Transition => transitions_since_episode += 1,
                Sent::Episode { steps } => {
                    assert_eq!(
                        *steps, transitions_since_episode,
                        "an episode follows exactly its own transitions"
                    );
                    total += transitions_since_episode;
                    transitions_since_episode = 0;
                }
                Sent::Failed => panic!("nothing failed"),
            }
        }
        assert_eq!(transitions_since_episode, 0, "the run ends on a whole episode");
        assert!(total >= config.training.max_env_steps as usize, "acted {total} env steps");
        assert!(matches!(link.log.last(), Some(Sent::Episode { .. })));
    }

    #[test]
    fn a_link_that_refuses_ends_the_actor_with_its_error_and_nothing_more_is_sent() {
        let dir = tempfile::tempdir().unwrap();
        let (config, model, mut link, start) = setup(dir.path());
        link.fail_at = Some(10);
        let error = act(&config, Some(&model), &mut link, start, &|| false).unwrap_err();
        assert!(matches!(error, TrainError::ThreadDied("learner")), "{error}");
        assert_eq!(link.log, (0..10).map(|_| Sent::Transition).collect::<Vec<_>>());
        assert_eq!(link.refused, 1, "the actor stops sending at the first refusal");
    }

    #[test]
    fn a_stop_before_the_first_step_sends_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let (config, model, mut link, start) = setup(dir.path());
        assert!(act(&config, Some(&model), &mut link, start, &|| true).unwrap());
        assert!(link.log.is_empty());
    }
}
