//! The record one training run keeps as it goes, on the learner's side: the rolling
//! progress, the episode log (MCAP) and `metrics.jsonl`, periodic evaluations on validation
//! seeds (the learning curve), the best checkpoint and the regular ones.
//!
//! Everything here is written once per finished episode or logged update, in the order the
//! learner loop sees them, whichever runtime feeds it; a periodic evaluation runs beside the
//! learner (`periodic_eval`) and its point is written when its result comes, with the steps of
//! the moment it evaluated.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::classifier::agreement::Agreement;
use crate::config::Config;
use crate::pact::EpisodeAnnotation;
use crate::pact::segments::SegmentKind;
use crate::recording::{Episode, EpisodeSummary, RecordingWriter};
use crate::rl::sac::UpdateMetrics;
use crate::robot::safety::SafetyCounts;
use crate::rollout::split_episode_index;
use crate::training::checkpoint::{self, CheckpointState};
use crate::training::evaluation::EvalReport;
use crate::training::learner::{CriticBias, Learner, QProfile};
use crate::training::metrics::MetricsLog;
use crate::training::run_dir::{CHECKPOINT_DIR, EXACT_CHECKPOINT_DIR};

use super::periodic_eval::{InFlight, Moment, Outcome};
use super::{Milestone, TrainError, TrainObserver, io_error};

/// The best periodic evaluation so far, whose checkpoint is in `<run>/best/` (`best.json`
/// there).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct BestPoint {
    pub env_steps: u64,
    pub learner_steps: u64,
    pub validation_success_rate: f64,
    pub validation_episodes: usize,
}

/// A periodic evaluation replaces the best checkpoint when it is strictly better (the first of
/// equal ones is kept: fewer rewrites, and no later equal point is known to be better).
pub fn improves_on(best: Option<&BestPoint>, success_rate: f64) -> bool {
    best.is_none_or(|b| success_rate > b.validation_success_rate)
}

/// The best checkpoint against the final one on the same fresh validation seeds at the end of
/// training (`metrics.jsonl`'s `best_confirmation` row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct BestConfirmation {
    /// Where the periodic evaluations had found the best.
    pub best_env_steps: u64,
    pub final_env_steps: u64,
    pub episodes: usize,
    pub best_success_rate: f64,
    pub final_success_rate: f64,
    /// Whether the best stayed `best/`; otherwise the final checkpoint replaced it.
    pub best_stays: bool,
}

/// Whether the periodic evaluations' best stays the best checkpoint after meeting the final
/// one on fresh validation seeds: only where it is strictly better there. It was chosen as the
/// maximum of many noisy evaluations, so its own score overstates it (one pixel insertion
/// run's best, 95% on 20 validation seeds, held 62% on test seeds against its final
/// checkpoint's 92%); on a tie the final one, trained longer, is taken.
pub fn best_stays(best_success_rate: f64, final_success_rate: f64) -> bool {
    best_success_rate > final_success_rate
}

/// The best checkpoint, evaluated on the test seeds at the end of training.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct BestEval {
    #[serde(flatten)]
    pub point: BestPoint,
    pub checkpoint: PathBuf,
    pub test: EvalReport,
}

const BEST_FILE: &str = "best.json";

/// Beside `best/`: the checkpoint of the evaluation in flight, which may replace it.
const CANDIDATE_DIR: &str = "best-candidate";

/// Rolling statistics over the most recent episodes. Serialised with the window in the
/// rolling fields' names (`success_rate_last20`), so a log never passes a window's rate off
/// as the run's.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    pub env_steps: u64,
    pub episodes: u64,
    pub learner_steps: u64,
    /// Episodes the rolling rates below average over (`training.recent_episodes`; the ones
    /// there are until that many have ended).
    pub window: usize,
    /// Success rate over the recent episodes.
    pub success_rate: f64,
    /// Fraction of recent steps under operator control.
    pub intervention_rate: f64,
    /// Takeovers per recent episode.
    pub takeovers_per_episode: f64,
    pub env_steps_per_s: f64,
    pub learner_steps_per_s: f64,
    /// Where a success classifier is the reward: its disagreements with the task's rule over
    /// every episode this process logged (a resumed run counts from its resume).
    pub classifier: Option<Agreement>,
}

impl Serialize for Progress {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(9 + usize::from(self.classifier.is_some())))?;
        map.serialize_entry("env_steps", &self.env_steps)?;
        map.serialize_entry("episodes", &self.episodes)?;
        map.serialize_entry("learner_steps", &self.learner_steps)?;
        map.serialize_entry(&format!("success_rate_last{}", self.window), &self.success_rate)?;
        map.serialize_entry(
            &format!("intervention_rate_last{}", self.window),
            &self.intervention_rate,
        )?;
        map.serialize_entry(
            &format!("takeovers_per_episode_last{}", self.window),
            &self.takeovers_per_episode,
        )?;
        map.serialize_entry("recent_episodes", &self.window)?;
        map.serialize_entry("env_steps_per_s", &self.env_steps_per_s)?;
        map.serialize_entry("learner_steps_per_s", &self.learner_steps_per_s)?;
        if let Some(agreement) = &self.classifier {
            map.serialize_entry("classifier_against_rule", agreement)?;
        }
        map.end()
    }
}

/// One point of the learning curve.
#[derive(Debug, Clone, Serialize)]
pub struct EvalPoint {
    pub env_steps: u64,
    pub learner_steps: u64,
    pub wall_s: f64,
    #[serde(flatten)]
    pub report: EvalReport,
    /// With a policy average (which `report` evaluates) and `extensions.evaluate_online_policy`,
    /// the online policy's success rate on the same seeds: what the averaging changed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub online_success_rate: Option<f64>,
}

/// PACT's per-episode diagnostics, logged with every episode.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EpisodeDiagnostics {
    /// Detected segments and their lengths (steps), by how their anchor was found.
    pub segments: u32,
    pub segment_lengths: Vec<u32>,
    /// Each segment as [t_a, t_r, t_h] (steps of the episode; `pact report` measures the TCP
    /// path over them).
    pub segment_windows: Vec<[u32; 3]>,
    pub recovered_segments: u32,
    pub unrecovered_segments: u32,
    pub fallback_segments: u32,
    /// Preference pairs stored.
    pub preference_pairs: u32,
    /// Commands the safety layer has changed since the actor's env was made (cumulative).
    pub safety_interventions: Option<u64>,
    #[serde(flatten)]
    pub critic_bias: CriticBias,
    /// Q(s_t, a_t) and G_t per step, on successful episodes with a takeover.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_profile: Option<QProfile>,
}

impl EpisodeDiagnostics {
    fn new(
        annotation: Option<&EpisodeAnnotation>,
        critic_bias: CriticBias,
        safety: Option<SafetyCounts>,
    ) -> Self {
        let mut d = Self {
            critic_bias,
            safety_interventions: safety.map(|c| c.interventions()),
            ..Self::default()
        };
        if let Some(a) = annotation {
            d.segments = a.segments.len() as u32;
            d.preference_pairs = a.pairs.len() as u32;
            for s in &a.segments {
                d.segment_lengths.push(s.segment.steps() as u32);
                d.segment_windows.push([
                    s.segment.start as u32,
                    s.segment.end as u32,
                    s.segment.intervention_step as u32,
                ]);
                match s.segment.kind {
                    SegmentKind::Recovered => d.recovered_segments += 1,
                    SegmentKind::Unrecovered => d.unrecovered_segments += 1,
                    SegmentKind::Fallback => d.fallback_segments += 1,
                }
            }
        }
        d
    }
}

/// One learner step's metrics, as logged.
#[derive(Serialize)]
struct UpdateRecord<'a> {
    learner_steps: u64,
    env_steps: u64,
    #[serde(flatten)]
    metrics: &'a UpdateMetrics,
}

#[derive(Serialize)]
struct EpisodeRecord<'a> {
    env_steps: u64,
    learner_steps: u64,
    #[serde(flatten)]
    summary: &'a EpisodeSummary,
    #[serde(flatten)]
    progress: &'a Progress,
    #[serde(flatten)]
    diagnostics: &'a EpisodeDiagnostics,
    /// The actor that ran it (`rollout::actor_episode_index` holds it in `episode` too).
    actor: u32,
    /// With several actors, that actor's own recent rates.
    #[serde(flatten)]
    actor_rates: Option<ActorRates>,
}

/// One actor's success and intervention rates over its recent episodes, named with the
/// window like [`Progress`]'s.
#[derive(Debug, Clone, Copy)]
struct ActorRates {
    window: usize,
    actor_success_rate: f64,
    actor_intervention_rate: f64,
}

impl Serialize for ActorRates {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(2))?;
        map.serialize_entry(
            &format!("actor_success_rate_last{}", self.window),
            &self.actor_success_rate,
        )?;
        map.serialize_entry(
            &format!("actor_intervention_rate_last{}", self.window),
            &self.actor_intervention_rate,
        )?;
        map.end()
    }
}

/// Recent-episode window behind `Progress`.
struct Recent {
    window: usize,
    episodes: VecDeque<(bool, u32, u32, u32)>,
}

impl Recent {
    fn new(window: usize) -> Self {
        Self { window: window.max(1), episodes: VecDeque::new() }
    }

    fn push(&mut self, s: &EpisodeSummary) {
        self.episodes.push_back((s.success, s.steps, s.intervention_steps, s.takeovers));
        while self.episodes.len() > self.window {
            self.episodes.pop_front();
        }
    }

    fn fill(&self, progress: &mut Progress) {
        progress.window = self.window;
        let n = self.episodes.len().max(1) as f64;
        let steps: u32 = self.episodes.iter().map(|e| e.1).sum();
        progress.success_rate = self.episodes.iter().filter(|e| e.0).count() as f64 / n;
        progress.intervention_rate =
            self.episodes.iter().map(|e| e.2).sum::<u32>() as f64 / steps.max(1) as f64;
        progress.takeovers_per_episode = self.episodes.iter().map(|e| e.3).sum::<u32>() as f64 / n;
    }
}

/// The state one run carries between its parts.
pub(super) struct Run {
    pub(super) config: Config,
    pub(super) checkpoint_dir: PathBuf,
    pub(super) metrics: MetricsLog,
    /// The run's episode log; taken to be finished at the end.
    pub(super) episodes_log: Option<RecordingWriter>,
    recent: Recent,
    pub(super) progress: Progress,
    /// When this process opened the run.
    started: Instant,
    /// Wall-clock seconds the run had trained before this process (a resumed checkpoint's).
    earlier_wall_s: f64,
    /// Whether the sync runtime trains it: only then does a checkpoint between episodes
    /// resume exactly.
    sync_runtime: bool,
    start_env_steps: u64,
    start_learner_steps: u64,
    last_checkpoint_env_steps: u64,
    /// Env steps of the next periodic evaluation.
    next_eval_env_steps: u64,
    pub(super) reached_90: Option<Milestone>,
    pub(super) best_dir: PathBuf,
    pub(super) best: Option<BestPoint>,
    /// Episodes received per actor (checkpointed: a resumed actor goes on from its count).
    pub(super) receipts: BTreeMap<u32, u64>,
    /// With several actors, each one's recent episodes.
    per_actor: BTreeMap<u32, Recent>,
    /// The periodic evaluation running beside the learner.
    evaluation: Option<InFlight>,
}

/// A log line at the start t_a of each detected segment, for the recording's log channel.
fn segment_notes(annotation: &EpisodeAnnotation) -> Vec<crate::recording::foxglove::StepNote> {
    annotation
        .segments
        .iter()
        .map(|s| crate::recording::foxglove::StepNote {
            step: s.segment.start as u32,
            level: crate::recording::foxglove::LogLevel::Info,
            message: format!(
                "episode {}: {} suboptimal segment [{}, {}] before the takeover at step {}",
                annotation.episode,
                s.segment.kind.as_str(),
                s.segment.start,
                s.segment.end,
                s.segment.intervention_step
            ),
        })
        .collect()
}

/// One sample record of each kind a run writes to its recording's metrics channel, so the
/// channel's schema names their fields.
fn metrics_samples(window: usize, classified: bool) -> Vec<(&'static str, serde_json::Value)> {
    fn value<T: Serialize>(record: &T) -> serde_json::Value {
        serde_json::to_value(record).expect("metrics serialise")
    }
    let report = EvalReport {
        episodes: 0,
        successes: 0,
        taken_over: 0,
        success_rate: 0.0,
        mean_length: 0.0,
        mean_success_length: 0.0,
        rule_successes: classified.then_some(0),
        classifier: classified.then(Agreement::default),
    };
    let eval = EvalPoint {
        env_steps: 0,
        learner_steps: 0,
        wall_s: 0.0,
        report,
        online_success_rate: Some(0.0),
    };
    let annotation = EpisodeAnnotation {
        episode: 0,
        progress: vec![0.0],
        segments: Vec::new(),
        pairs: Vec::new(),
    };
    vec![
        (
            "update",
            value(&UpdateRecord {
                learner_steps: 0,
                env_steps: 0,
                metrics: &UpdateMetrics::default(),
            }),
        ),
        (
            "progress",
            value(&Progress {
                window,
                classifier: classified.then(Agreement::default),
                ..Progress::default()
            }),
        ),
        ("eval_curve", value(&eval)),
        ("annotation", value(&annotation)),
    ]
}

impl Run {
    /// Opens the run's record, logging to `metrics` and `episodes_log`: fresh, or going on from
    /// the `resumed` checkpoint's counts, wall time and first 90%. A resumed run keeps the best
    /// checkpoint it had (a fresh one never inherits one: a replaced run's was moved aside with
    /// it). A `best/` from after the checkpoint (a kill between the two) is kept too: it beat
    /// every evaluation before it, so the evaluations played again up to its moment cannot
    /// replace it, and the best at the end is the uninterrupted run's.
    pub(super) fn open(
        config: &Config,
        run_dir: &Path,
        metrics: MetricsLog,
        mut episodes_log: RecordingWriter,
        resumed: Option<&CheckpointState>,
        sync_runtime: bool,
    ) -> Result<Self, TrainError> {
        let progress = resumed.map_or_else(Progress::default, |state| Progress {
            env_steps: state.env_steps,
            episodes: state.episodes,
            learner_steps: state.learner_steps,
            ..Progress::default()
        });
        episodes_log.declare_metrics(&metrics_samples(
            config.training.recent_episodes,
            config.classifier.reward_model.is_some(),
        ))?;
        let best_dir = run_dir.join("best");
        // A candidate is only ever the evaluation in flight's: one left by a crash is stale.
        for stale in
            [run_dir.join(CANDIDATE_DIR), run_dir.join(CANDIDATE_DIR).with_extension("partial")]
        {
            if stale.exists() {
                std::fs::remove_dir_all(&stale).map_err(io_error(&stale))?;
            }
        }
        Ok(Self {
            metrics,
            episodes_log: Some(episodes_log),
            recent: Recent::new(config.training.recent_episodes),
            started: Instant::now(),
            earlier_wall_s: resumed.map_or(0.0, |state| state.wall_s),
            sync_runtime,
            start_env_steps: progress.env_steps,
            start_learner_steps: progress.learner_steps,
            last_checkpoint_env_steps: progress.env_steps,
            next_eval_env_steps: next_eval_after(
                progress.env_steps,
                config.training.eval_interval_env_steps,
            ),
            reached_90: resumed.and_then(|state| state.reached_90),
            progress,
            checkpoint_dir: run_dir.join(CHECKPOINT_DIR),
            best: read_best(&best_dir)?,
            best_dir,
            receipts: resumed.map(CheckpointState::receipts).unwrap_or_default(),
            per_actor: BTreeMap::new(),
            evaluation: None,
            config: config.clone(),
        })
    }

    /// Logs a finished episode: to the MCAP log (with its annotation, if any), the metrics
    /// file and the observer.
    pub(super) fn on_episode(
        &mut self,
        episode: &Episode,
        annotation: Option<&EpisodeAnnotation>,
        (critic_bias, q_profile): (CriticBias, Option<QProfile>),
        safety: Option<SafetyCounts>,
        learner_steps: u64,
        observer: &mut dyn TrainObserver,
    ) -> Result<(), TrainError> {
        let log = self.episodes_log.as_mut().expect("open while training");
        let notes = annotation.map(segment_notes).unwrap_or_default();
        log.write_episode_with_notes(&episode.steps, &episode.summary, &notes)?;
        if let Some(annotation) = annotation {
            log.write_metrics("annotation", annotation)?;
        }
        let mut diagnostics = EpisodeDiagnostics::new(annotation, critic_bias, safety);
        diagnostics.q_profile = q_profile;
        self.recent.push(&episode.summary);
        if episode.summary.rule_success.is_some() {
            self.progress
                .classifier
                .get_or_insert_with(Agreement::default)
                .record(&episode.summary);
        }
        let (actor, local) = split_episode_index(episode.summary.episode);
        self.receipts.insert(actor, local + 1);
        let actor_rates = (self.config.training.actors > 1).then(|| {
            let recent = self
                .per_actor
                .entry(actor)
                .or_insert_with(|| Recent::new(self.config.training.recent_episodes));
            recent.push(&episode.summary);
            let mut rates = Progress::default();
            recent.fill(&mut rates);
            ActorRates {
                window: rates.window,
                actor_success_rate: rates.success_rate,
                actor_intervention_rate: rates.intervention_rate,
            }
        });
        self.progress.episodes += 1;
        self.progress.learner_steps = learner_steps;
        self.recent.fill(&mut self.progress);
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        self.progress.env_steps_per_s =
            (self.progress.env_steps - self.start_env_steps) as f64 / elapsed;
        self.progress.learner_steps_per_s =
            (learner_steps - self.start_learner_steps) as f64 / elapsed;
        let record = EpisodeRecord {
            env_steps: self.progress.env_steps,
            learner_steps,
            summary: &episode.summary,
            progress: &self.progress,
            diagnostics: &diagnostics,
            actor,
            actor_rates,
        };
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("episode", &record).map_err(io_error(&metrics_path))?;
        self.episodes_log
            .as_mut()
            .expect("open while training")
            .write_metrics("progress", &self.progress)?;
        observer.on_progress(&self.progress);
        Ok(())
    }

    pub(super) fn log_update(
        &mut self,
        learner_steps: u64,
        metrics: &UpdateMetrics,
    ) -> Result<(), TrainError> {
        let record = UpdateRecord { learner_steps, env_steps: self.progress.env_steps, metrics };
        self.episodes_log
            .as_mut()
            .expect("open while training")
            .write_metrics("update", &record)?;
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("update", &record).map_err(io_error(&metrics_path))
    }

    /// The run's wall-clock seconds so far, over every process that trained it.
    pub(super) fn wall_s(&self) -> f64 {
        self.earlier_wall_s + self.started.elapsed().as_secs_f64()
    }

    /// The counters of a checkpoint taken now; `between_episodes` where no episode is half
    /// done (a stop can come inside one).
    fn checkpoint_state(&self, learner: &Learner, between_episodes: bool) -> CheckpointState {
        CheckpointState {
            pact_version: env!("CARGO_PKG_VERSION").to_string(),
            config_toml: self.config.to_toml(),
            env_steps: self.progress.env_steps,
            episodes: self.progress.episodes,
            learner_steps: learner.steps,
            normalizer: learner.normalizer.clone(),
            receipts: self.receipts.clone(),
            wall_s: self.wall_s(),
            reached_90: self.reached_90,
            resumes_exactly: self.sync_runtime && between_episodes,
        }
    }

    /// Writes the run's checkpoint; `between_episodes` unless a stop came inside an episode.
    /// One that does not resume exactly keeps the last that did beside it (`checkpoint-exact/`),
    /// so a stopped grid run can still go on as if never stopped; one that does makes that
    /// stale, and it goes.
    pub(super) fn checkpoint(
        &mut self,
        learner: &Learner,
        between_episodes: bool,
    ) -> Result<(), TrainError> {
        let state = self.checkpoint_state(learner, between_episodes);
        let exact_dir = self.checkpoint_dir.with_file_name(EXACT_CHECKPOINT_DIR);
        if !state.resumes_exactly
            && checkpoint::read_state(&self.checkpoint_dir).is_ok_and(|s| s.resumes_exactly)
        {
            checkpoint::keep_copy(&self.checkpoint_dir, &exact_dir)?;
        }
        checkpoint::save(&self.checkpoint_dir, learner, &state)?;
        if state.resumes_exactly && exact_dir.exists() {
            std::fs::remove_dir_all(&exact_dir).map_err(io_error(&exact_dir))?;
        }
        self.last_checkpoint_env_steps = self.progress.env_steps;
        Ok(())
    }

    /// Settles the best checkpoint after `confirmation`: where the final one (`learner`) did
    /// at least as well, it becomes `best/`, its point the confirmation's score.
    pub(super) fn settle_best(
        &mut self,
        learner: &Learner,
        confirmation: &BestConfirmation,
    ) -> Result<(), TrainError> {
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("best_confirmation", confirmation).map_err(io_error(&metrics_path))?;
        if confirmation.best_stays {
            return Ok(());
        }
        self.keep_as_best(learner, confirmation.final_success_rate, confirmation.episodes)
    }

    /// Saves `learner` as `best/`, its point now with this validation score.
    fn keep_as_best(
        &mut self,
        learner: &Learner,
        validation_success_rate: f64,
        validation_episodes: usize,
    ) -> Result<(), TrainError> {
        checkpoint::save(&self.candidate_dir(), learner, &self.checkpoint_state(learner, true))?;
        let best = BestPoint {
            env_steps: self.progress.env_steps,
            learner_steps: learner.steps,
            validation_success_rate,
            validation_episodes,
        };
        self.keep_candidate(best)
    }

    /// The periodic evaluation: concludes the one in flight once it has finished (or, where
    /// the next is due, waits for it: one at a time), then starts the next when due.
    pub(super) fn maybe_evaluate(
        &mut self,
        learner: &Learner,
        observer: &mut dyn TrainObserver,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<(), TrainError> {
        let due = self.progress.env_steps >= self.next_eval_env_steps;
        if self.evaluation.as_ref().is_some_and(|e| due || e.is_finished() || should_stop()) {
            self.finish_evaluation(observer, should_stop)?;
        }
        if !due || should_stop() {
            return Ok(());
        }
        self.next_eval_env_steps =
            next_eval_after(self.progress.env_steps, self.config.training.eval_interval_env_steps);
        // Only where this evaluation could beat the best so far is its moment kept to become
        // `best/`.
        let candidate = improves_on(self.best.as_ref(), 1.0);
        if candidate {
            // At an episode's end: the learner loop evaluates as it takes each finished episode.
            let state = self.checkpoint_state(learner, true);
            checkpoint::save(&self.candidate_dir(), learner, &state)?;
        }
        let online =
            match (&learner.sac.policy_average, self.config.extensions.evaluate_online_policy) {
                (Some(_), true) => Some(learner.snapshot()),
                _ => None,
            };
        let moment =
            Moment { env_steps: self.progress.env_steps, learner_steps: learner.steps, candidate };
        self.evaluation =
            Some(InFlight::start(&self.config, learner.deployed_snapshot(), online, moment)?);
        Ok(())
    }

    /// Waits for the evaluation in flight, if any, and records it: its learning-curve point
    /// and, where it beat the best so far, its moment's checkpoint as `best/`. A stop during
    /// it leaves no point.
    pub(super) fn finish_evaluation(
        &mut self,
        observer: &mut dyn TrainObserver,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<(), TrainError> {
        let Some(evaluation) = self.evaluation.take() else { return Ok(()) };
        let moment = evaluation.moment;
        let outcome = evaluation.wait(should_stop)?;
        match &outcome {
            Some(Outcome { deployed, .. })
                if improves_on(self.best.as_ref(), deployed.success_rate) =>
            {
                self.keep_candidate(BestPoint {
                    env_steps: moment.env_steps,
                    learner_steps: moment.learner_steps,
                    validation_success_rate: deployed.success_rate,
                    validation_episodes: deployed.episodes,
                })?
            }
            _ if moment.candidate => {
                let candidate = self.candidate_dir();
                std::fs::remove_dir_all(&candidate).map_err(io_error(&candidate))?;
            }
            _ => {}
        }
        let Some(Outcome { deployed: report, online }) = outcome else { return Ok(()) };
        let point = EvalPoint {
            env_steps: moment.env_steps,
            learner_steps: moment.learner_steps,
            wall_s: self.wall_s(),
            report,
            online_success_rate: online.map(|r| r.success_rate),
        };
        if point.report.success_rate >= 0.9 && self.reached_90.is_none() {
            self.reached_90 = Some(Milestone { env_steps: point.env_steps, wall_s: point.wall_s });
        }
        let online = point
            .online_success_rate
            .map_or(String::new(), |r| format!(" (online policy {:.0}%)", 100.0 * r));
        let by_rule = point
            .report
            .rule_success_rate()
            .map_or(String::new(), |r| format!(", by the task's rule {:.0}%", 100.0 * r));
        observer.on_message(&format!(
            "eval at {} env steps: success {:.0}% over {}{online}{by_rule}",
            point.env_steps,
            100.0 * point.report.success_rate,
            crate::util::plural::count(point.report.episodes, "held-out episode")
        ));
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("eval_curve", &point).map_err(io_error(&metrics_path))?;
        self.episodes_log
            .as_mut()
            .expect("open while training")
            .write_metrics("eval_curve", &point)?;
        Ok(())
    }

    /// Where the checkpoint of an evaluation's moment waits for its result.
    fn candidate_dir(&self) -> PathBuf {
        self.best_dir.with_file_name(CANDIDATE_DIR)
    }

    /// Makes the candidate checkpoint, the one of `best`'s moment, `best/`: its `best.json`
    /// written inside first, so `best/` is whole at the instant it appears.
    fn keep_candidate(&mut self, best: BestPoint) -> Result<(), TrainError> {
        let candidate = self.candidate_dir();
        let path = candidate.join(BEST_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(&best).expect("serialises"))
            .map_err(io_error(&path))?;
        checkpoint::replace(&self.best_dir, &candidate)?;
        self.best = Some(best);
        Ok(())
    }

    pub(super) fn checkpoint_due(&self) -> bool {
        self.progress.env_steps - self.last_checkpoint_env_steps
            >= self.config.training.checkpoint_interval_env_steps
    }
}

/// The env-step count of the first periodic evaluation after `env_steps`: the next multiple of
/// `interval` (never, for 0).
fn next_eval_after(env_steps: u64, interval: u64) -> u64 {
    match interval {
        0 => u64::MAX,
        interval => (env_steps / interval + 1) * interval,
    }
}

/// The best point a resumed run had kept, if any.
fn read_best(best_dir: &Path) -> Result<Option<BestPoint>, TrainError> {
    let path = best_dir.join(BEST_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    serde_json::from_str(&text).map(Some).map_err(|e| TrainError::Io {
        path: path.clone(),
        cause: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    })
}

#[cfg(test)]
mod tests {
    use super::{BestPoint, best_stays, improves_on, next_eval_after};

    #[test]
    fn the_best_checkpoint_stays_only_where_it_beats_the_final_one() {
        // (best's rate, final's rate, stays): the final one, trained longer, takes ties.
        for (best, last, stays) in
            [(0.9, 0.8, true), (0.8, 0.8, false), (0.62, 0.92, false), (0.02, 0.0, true)]
        {
            assert_eq!(best_stays(best, last), stays, "best {best}, final {last}");
        }
    }

    #[test]
    fn the_best_checkpoint_moves_only_on_a_strictly_better_evaluation() {
        let best = BestPoint {
            env_steps: 5_000,
            learner_steps: 4_900,
            validation_success_rate: 0.6,
            validation_episodes: 20,
        };
        assert!(improves_on(None, 0.0), "the first evaluation is the best so far, even at 0%");
        assert!(improves_on(Some(&best), 0.65));
        assert!(!improves_on(Some(&best), 0.6), "the first of equals is kept");
        assert!(!improves_on(Some(&best), 0.55));
    }

    #[test]
    fn periodic_evaluations_fall_on_multiples_of_the_interval() {
        assert_eq!(next_eval_after(0, 1000), 1000);
        assert_eq!(next_eval_after(999, 1000), 1000);
        // An episode that ends past a multiple evaluates then; the next is the following one.
        assert_eq!(next_eval_after(1003, 1000), 2000);
        assert_eq!(next_eval_after(5000, 0), u64::MAX);
    }
}
