//! HIL-SERL training: the actor (env + learned policy + intervening operator) and the learner
//! (RLPD-SAC), run either
//! - **asynchronously**, as in HIL-SERL: a named actor thread streams
//!   transitions over a bounded channel to a named learner thread, which publishes parameters
//!   back every `param_sync_interval` learner steps; or
//! - **synchronously**: one thread, `learner_steps_per_env_step` updates after every env step,
//!   parameters published on the same schedule. A run is then reproducible from its seed.
//!
//! Both share everything else: demonstrations first (recorded with the operator unless given),
//! then the progress model f_psi trained on them (or loaded), `training_starts` random
//! transitions, every episode written to the run's MCAP log, metrics to `metrics.jsonl`,
//! PACT's episode annotation (segments, preference pairs) made on the acting side after every
//! episode with a takeover and applied by the learner, periodic evaluations (the learning
//! curve), checkpoints every `checkpoint_interval_env_steps` and at the end (or on stop), and a
//! final evaluation on seeds the run never trained on.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use burn::tensor::Device;
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use crate::actor::{self, AGENT_ACTION_DIM, ActionMode, SacPolicy};
use crate::checkpoint::{self, CheckpointState};
use crate::config::Config;
use crate::demos;
use crate::env::sim::SimEnv;
use crate::env::{Env, ROBOT_STATE_DIM};
use crate::evaluation::{EvalError, EvalOutputs, EvalReport, EvalSeeds, evaluate};
use crate::learner::{Learner, PolicySnapshot};
use crate::metrics::MetricsLog;
use crate::run_dir::{Claim, Provenance, RunDir, Source};
use crate::pact::progress::{ProgressError, ProgressModel};
use crate::pact::segments::SegmentKind;
use crate::pact::{self, Algo, EpisodeAnnotation};
use crate::learner::{CriticBias, QProfile};
use crate::safety::SafetyCounts;
use crate::recording::{self, Episode, EpisodeSummary, RecordingWriter, RunHeader};
use crate::replay::Transition;
use crate::rollout::{RolloutError, derive_seed, run_episode_with};
use crate::sac::UpdateMetrics;
use crate::teleop::scripted::Mode;
use crate::vision::keypoints::KeypointError;
use crate::vision::{ObservationMode, PolicyFeatures, pretrain};
use crate::vision::observation::{ENCODER_FILE, PixelEncoder, PixelEnv};

/// Seed streams: demos (`demos::demo_seed`), training episodes, validation episodes (the
/// periodic evaluations, which pick the best checkpoint) and test episodes (the final
/// evaluation and `pact eval`) never share a seed, so the reported test success is not the
/// one the best checkpoint was chosen on.
const TRAIN_SEEDS: u64 = 0x78A1;
const EVAL_SEEDS: u64 = 0xE7A1;
const VALIDATION_SEEDS: u64 = 0x7A11;

pub fn train_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, TRAIN_SEEDS), index)
}

pub fn eval_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, EVAL_SEEDS), index)
}

pub fn validation_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, VALIDATION_SEEDS), index)
}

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

/// The best checkpoint, evaluated on the test seeds at the end of training.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct BestEval {
    #[serde(flatten)]
    pub point: BestPoint,
    pub checkpoint: PathBuf,
    pub test: EvalReport,
}

const BEST_FILE: &str = "best.json";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuntimeMode {
    Async,
    Sync,
}

#[derive(Debug, Clone)]
pub struct TrainSettings {
    pub config: Config,
    /// Where the run writes (created if missing).
    pub run_dir: PathBuf,
    /// Demonstrations to use instead of recording new ones.
    pub demos: Option<PathBuf>,
    /// Continue from this checkpoint directory.
    pub resume: Option<PathBuf>,
    /// Start over in a `run_dir` that already holds a run, moving its content aside (without
    /// this, such a directory is refused unless resuming).
    pub replace_existing: bool,
    /// A trained progress model (directory from `pact progress train`); else the run's own
    /// (`run_dir/progress`), trained on the demonstrations when absent.
    pub progress_model: Option<PathBuf>,
    pub mode: RuntimeMode,
    pub device: Device,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    #[error("evaluation: {0}")]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Demo(#[from] crate::demos::DemoError),
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    #[error(transparent)]
    Replay(#[from] crate::replay::ReplayError),
    #[error(transparent)]
    Learner(#[from] crate::learner::StepError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Progress(#[from] ProgressError),
    #[error(transparent)]
    RunDir(#[from] crate::run_dir::RunDirError),
    #[error(transparent)]
    Memory(#[from] crate::memory::MemoryError),
    #[error(transparent)]
    Pixels(#[from] crate::vision::observation::PixelError),
    #[error(transparent)]
    Pretrain(#[from] crate::vision::pretrain::PretrainError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("demonstrations: {0}")]
    Demos(String),
    /// Stopped (Ctrl-C, SIGTERM) before the first env step of training: nothing to
    /// checkpoint yet; says what was kept.
    #[error("interrupted before training began: {0}")]
    InterruptedBeforeTraining(String),
    #[error("the {0} thread stopped unexpectedly")]
    ThreadDied(&'static str),
    #[error("actor: {0}")]
    Actor(String),
}

/// Rolling statistics over the most recent episodes.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Progress {
    pub env_steps: u64,
    pub episodes: u64,
    pub learner_steps: u64,
    /// Success rate over the recent episodes.
    pub success_rate: f64,
    /// Fraction of recent steps under operator control.
    pub intervention_rate: f64,
    /// Takeovers per recent episode.
    pub takeovers_per_episode: f64,
    pub env_steps_per_s: f64,
    pub learner_steps_per_s: f64,
}

/// What the command layer is told as training goes (progress bar, console).
pub trait TrainObserver: Send {
    fn on_start(&mut self, _total_env_steps: u64, _start: &Progress) {}
    fn on_progress(&mut self, _progress: &Progress) {}
    fn on_message(&mut self, _message: &str) {}
}

/// Observes nothing (tests).
pub struct Quiet;
impl TrainObserver for Quiet {}

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct TrainReport {
    pub env_steps: u64,
    pub episodes: u64,
    pub learner_steps: u64,
    pub wall_s: f64,
    pub stopped_early: bool,
    pub checkpoint: PathBuf,
    pub final_eval: Option<EvalReport>,
    /// The best periodic evaluation's checkpoint on the final evaluation's seeds.
    #[serde(default)]
    pub best_eval: Option<BestEval>,
    /// The first periodic evaluation that reached 90% success.
    pub reached_90: Option<Milestone>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Milestone {
    pub env_steps: u64,
    pub wall_s: f64,
}

/// One point of the learning curve.
#[derive(Debug, Clone, Serialize)]
pub struct EvalPoint {
    pub env_steps: u64,
    pub learner_steps: u64,
    pub wall_s: f64,
    #[serde(flatten)]
    pub report: EvalReport,
    /// With a policy average (which `report` evaluates) and `training.evaluate_online_policy`,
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
    fn new(annotation: Option<&EpisodeAnnotation>, critic_bias: CriticBias, safety: Option<SafetyCounts>) -> Self {
        let mut d = Self { critic_bias, safety_interventions: safety.map(|c| c.interventions()), ..Self::default() };
        if let Some(a) = annotation {
            d.segments = a.segments.len() as u32;
            d.preference_pairs = a.pairs.len() as u32;
            for s in &a.segments {
                d.segment_lengths.push(s.segment.len() as u32);
                d.segment_windows.push([s.segment.start as u32, s.segment.end as u32, s.segment.intervention_step as u32]);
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
        let n = self.episodes.len().max(1) as f64;
        let steps: u32 = self.episodes.iter().map(|e| e.1).sum();
        progress.success_rate = self.episodes.iter().filter(|e| e.0).count() as f64 / n;
        progress.intervention_rate = self.episodes.iter().map(|e| e.2).sum::<u32>() as f64 / steps.max(1) as f64;
        progress.takeovers_per_episode = self.episodes.iter().map(|e| e.3).sum::<u32>() as f64 / n;
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io { path: path.to_path_buf(), source }
}

/// Demonstration episodes and the file they are in: read from a recording, or recorded now
/// with the operator into `run_dir/demos.mcap`.
fn demonstrations(
    settings: &TrainSettings,
    demos: Option<&Path>,
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<(Vec<Episode>, PathBuf), TrainError> {
    let config = &settings.config;
    // Only a finished recording is ever named demos.mcap (see `record_demos`).
    let path = demos.map(Path::to_path_buf).unwrap_or_else(|| settings.run_dir.join("demos.mcap"));
    let episodes: Vec<Episode> = match demos {
        Some(path) => {
            let recording = recording::read(path, false)?;
            if recording.header.task != config.task.as_str() {
                return Err(TrainError::Demos(format!(
                    "{} holds `{}` episodes, this run trains `{}`",
                    path.display(),
                    recording.header.task,
                    config.task
                )));
            }
            recording.episodes.into_iter().filter(|e| e.summary.success).collect()
        }
        None => {
            if path.exists() {
                observer.on_message(&format!("using the demonstrations already in {}", path.display()));
                recording::read(&path, false)?.episodes
            } else {
                record_demos(config, &path, observer, should_stop)?
            }
        }
    };
    if episodes.is_empty() {
        return Err(TrainError::Demos("no successful demonstration episodes".into()));
    }
    let transitions: usize = episodes.iter().map(|e| e.steps.len()).sum();
    observer.on_message(&format!("{} demonstrations, {transitions} transitions in the demo buffer", episodes.len()));
    Ok((episodes, path))
}

/// The progress model and its directory: the one given, else the run's own
/// (`run_dir/progress`), else trained now on the demonstrations and saved there.
fn progress_model(
    settings: &TrainSettings,
    given: Option<&Path>,
    demos: &[Episode],
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<(ProgressModel, PathBuf), TrainError> {
    let own = settings.run_dir.join("progress");
    let dir = given.map(Path::to_path_buf).unwrap_or(own.clone());
    if ProgressModel::exists(&dir) {
        observer.on_message(&format!("progress model: {}", dir.display()));
        let model = ProgressModel::load(&dir, &settings.device)?;
        return Ok((model, dir));
    }
    if given.is_some() {
        return Err(ProgressError::File { path: dir, detail: "no progress_model.json / progress_model.bpk here".into() }.into());
    }
    let config = &settings.config;
    let episodes: Vec<&[recording::StepRecord]> = demos.iter().map(|e| e.steps.as_slice()).collect();
    let (progress, gamma, seed) = (&config.pact.progress, config.sac.gamma, derive_seed(config.seed, 0x9A06));
    let fitted = match config.vision.observations {
        // Eq. 2 as the paper: ResNet-18 residuals of both cameras and proprioception.
        ObservationMode::Pixels => ProgressModel::train_on_frames(&episodes, &config.vision.progress_backbone(), progress, gamma, seed, &settings.device, should_stop),
        ObservationMode::State => ProgressModel::train_until(&episodes, progress, gamma, seed, &settings.device, should_stop),
    };
    let model = fitted
    .map_err(|error| match error {
        ProgressError::Interrupted { step } => TrainError::InterruptedBeforeTraining(format!(
            "while fitting the progress model (step {step} of {}); the demonstrations are kept in the run directory",
            config.pact.progress.train_steps
        )),
        error => error.into(),
    })?;
    model.save(&own)?;
    let r = &model.meta.report;
    observer.on_message(&format!(
        "progress model trained on {} demos ({} steps): loss {:.4} -> {:.4} -> {}",
        r.episodes,
        r.transitions,
        r.initial_loss,
        r.final_loss,
        own.display()
    ));
    Ok((model, own))
}

/// The run's frozen pixel encoder: the one in the run directory (a resumed run), else made now
/// and saved there: the pretrained keypoint heads (from the cache, or pretrained once into it),
/// or principal components fitted on the demonstrations' frames. It rewrites the
/// demonstrations' states as pixel states (their frames are in memory only while recorded).
fn pixel_encoder(settings: &TrainSettings, demos: &mut [Episode], observer: &mut dyn TrainObserver, should_stop: &dyn Fn() -> bool) -> Result<PixelEncoder, TrainError> {
    let vision = &settings.config.vision;
    let path = settings.run_dir.join(ENCODER_FILE);
    if path.is_file() {
        observer.on_message(&format!("pixel encoder: {}", path.display()));
        return Ok(PixelEncoder::load(&path)?);
    }
    let started = Instant::now();
    let encoder = match vision.policy_features {
        PolicyFeatures::Keypoints => {
            let pretrained = pretrain::cached_or_pretrain(vision, &settings.device, &mut |line| observer.on_message(line), should_stop).map_err(|error| match error {
                pretrain::PretrainError::Keypoints { source: KeypointError::Interrupted { step }, camera } => {
                    TrainError::InterruptedBeforeTraining(format!("while pretraining the {camera} camera's keypoints (step {step}); nothing was cached"))
                }
                error => error.into(),
            })?;
            let encoder = PixelEncoder::from_pretrained(&pretrained)?;
            encoder.restate_episodes(demos)?;
            encoder
        }
        PolicyFeatures::Components => PixelEncoder::fit_and_restate(vision.policy_backbone(), &vision.cameras, vision.image_size_px, vision.policy_components, demos)?,
    };
    encoder.save(&path)?;
    observer.on_message(&format!("pixel encoder ready in {:.1} s: {} -> {}", started.elapsed().as_secs_f64(), encoder.describe(), path.display()));
    Ok(encoder)
}

/// Records into `<path stem>.partial.mcap` and renames it to `path` once the recording is
/// finished (all wanted demonstrations, or every attempt made), so an interrupted recording is
/// never taken for a complete one.
fn record_demos(config: &Config, path: &Path, observer: &mut dyn TrainObserver, should_stop: &dyn Fn() -> bool) -> Result<Vec<Episode>, TrainError> {
    let wanted = config.training.demo_episodes;
    let attempts = config.demo.max_attempts.max(wanted);
    let partial = path.with_extension("partial.mcap");
    let demos = demos::record(config, &partial, true, wanted, attempts, &mut |_, _, _| {}, should_stop)?;
    if demos.interrupted {
        return Err(TrainError::InterruptedBeforeTraining(format!(
            "while recording demonstrations: {} of {wanted} kept in {} (not used; the run starts over when run again)",
            demos.episodes.len(),
            partial.display()
        )));
    }
    std::fs::rename(&partial, path).map_err(io_error(path))?;
    observer.on_message(&format!(
        "recorded {} demonstrations in {} attempts -> {}",
        demos.episodes.len(),
        demos.attempts,
        path.display()
    ));
    Ok(demos.episodes)
}

/// The state one run carries between its parts.
struct Run {
    config: Config,
    checkpoint_dir: PathBuf,
    metrics: MetricsLog,
    /// The run's episode log; taken to be finished at the end.
    episodes_log: Option<RecordingWriter>,
    recent: Recent,
    progress: Progress,
    started: Instant,
    start_env_steps: u64,
    start_learner_steps: u64,
    last_checkpoint_env_steps: u64,
    /// Env steps of the next periodic evaluation.
    next_eval_env_steps: u64,
    reached_90: Option<Milestone>,
    best_dir: PathBuf,
    best: Option<BestPoint>,
}

impl Run {
    /// Logs a finished episode: to the MCAP log (with its annotation, if any), the metrics
    /// file and the observer.
    fn on_episode(
        &mut self,
        episode: &Episode,
        annotation: Option<&EpisodeAnnotation>,
        (critic_bias, q_profile): (CriticBias, Option<QProfile>),
        safety: Option<SafetyCounts>,
        learner_steps: u64,
        observer: &mut dyn TrainObserver,
    ) -> Result<(), TrainError> {
        let log = self.episodes_log.as_mut().expect("open while training");
        log.write_episode(&episode.steps, &episode.summary)?;
        if let Some(annotation) = annotation {
            log.write_metrics("annotation", annotation)?;
        }
        let mut diagnostics = EpisodeDiagnostics::new(annotation, critic_bias, safety);
        diagnostics.q_profile = q_profile;
        self.recent.push(&episode.summary);
        self.progress.episodes += 1;
        self.progress.learner_steps = learner_steps;
        self.recent.fill(&mut self.progress);
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        self.progress.env_steps_per_s = (self.progress.env_steps - self.start_env_steps) as f64 / elapsed;
        self.progress.learner_steps_per_s = (learner_steps - self.start_learner_steps) as f64 / elapsed;
        let record = EpisodeRecord {
            env_steps: self.progress.env_steps,
            learner_steps,
            summary: &episode.summary,
            progress: &self.progress,
            diagnostics: &diagnostics,
        };
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("episode", &record).map_err(io_error(&metrics_path))?;
        self.episodes_log.as_mut().expect("open while training").write_metrics("progress", &self.progress)?;
        observer.on_progress(&self.progress);
        Ok(())
    }

    fn log_update(&mut self, learner_steps: u64, metrics: &UpdateMetrics) -> Result<(), TrainError> {
        let record = UpdateRecord { learner_steps, env_steps: self.progress.env_steps, metrics };
        self.episodes_log.as_mut().expect("open while training").write_metrics("update", &record)?;
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("update", &record).map_err(io_error(&metrics_path))
    }

    fn checkpoint_state(&self, learner: &Learner) -> CheckpointState {
        CheckpointState {
            pact_version: env!("CARGO_PKG_VERSION").to_string(),
            config_toml: self.config.to_toml(),
            env_steps: self.progress.env_steps,
            episodes: self.progress.episodes,
            learner_steps: learner.steps,
            normalizer: learner.normalizer.clone(),
        }
    }

    fn checkpoint(&mut self, learner: &Learner) -> Result<(), TrainError> {
        checkpoint::save(&self.checkpoint_dir, learner, &self.checkpoint_state(learner))?;
        self.last_checkpoint_env_steps = self.progress.env_steps;
        Ok(())
    }

    /// Keeps `learner` as the best checkpoint when `report` improves on the best so far.
    fn maybe_keep_best(&mut self, learner: &Learner, report: &EvalReport) -> Result<(), TrainError> {
        if !improves_on(self.best.as_ref(), report.success_rate) {
            return Ok(());
        }
        checkpoint::save(&self.best_dir, learner, &self.checkpoint_state(learner))?;
        let best = BestPoint {
            env_steps: self.progress.env_steps,
            learner_steps: learner.steps,
            validation_success_rate: report.success_rate,
            validation_episodes: report.episodes,
        };
        let path = self.best_dir.join(BEST_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(&best).expect("serialises")).map_err(io_error(&path))?;
        self.best = Some(best);
        Ok(())
    }

    /// The periodic evaluation, when due: the policy alone on held-out seeds.
    fn maybe_evaluate(&mut self, learner: &Learner, observer: &mut dyn TrainObserver, should_stop: &dyn Fn() -> bool) -> Result<(), TrainError> {
        if self.progress.env_steps < self.next_eval_env_steps {
            return Ok(());
        }
        self.next_eval_env_steps = next_eval_after(self.progress.env_steps, self.config.training.eval_interval_env_steps);
        let episodes = self.config.training.eval_episodes;
        let validate = |snapshot: &PolicySnapshot| match evaluate(&self.config, snapshot, episodes, EvalSeeds::Validation, EvalOutputs::default(), should_stop) {
            Err(EvalError::Rollout(RolloutError::Interrupted)) => Ok(None),
            other => other.map(Some),
        };
        let Some(report) = validate(&learner.deployed_snapshot())? else { return Ok(()) };
        let online_success_rate = match (&learner.sac.policy_average, self.config.training.evaluate_online_policy) {
            (Some(_), true) => match validate(&learner.snapshot())? {
                Some(online) => Some(online.success_rate),
                None => return Ok(()),
            },
            _ => None,
        };
        self.maybe_keep_best(learner, &report)?;
        let point = EvalPoint {
            env_steps: self.progress.env_steps,
            learner_steps: learner.steps,
            wall_s: self.started.elapsed().as_secs_f64(),
            report,
            online_success_rate,
        };
        if point.report.success_rate >= 0.9 && self.reached_90.is_none() {
            self.reached_90 = Some(Milestone { env_steps: point.env_steps, wall_s: point.wall_s });
        }
        let online = online_success_rate.map_or(String::new(), |r| format!(" (online policy {:.0}%)", 100.0 * r));
        observer.on_message(&format!(
            "eval at {} env steps: success {:.0}% over {} held-out episodes{online}",
            point.env_steps,
            100.0 * point.report.success_rate,
            point.report.episodes
        ));
        let metrics_path = self.metrics.path().to_path_buf();
        self.metrics.write("eval_curve", &point).map_err(io_error(&metrics_path))?;
        self.episodes_log.as_mut().expect("open while training").write_metrics("eval_curve", &point)?;
        Ok(())
    }

    fn checkpoint_due(&self) -> bool {
        self.progress.env_steps - self.last_checkpoint_env_steps >= self.config.training.checkpoint_interval_env_steps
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

/// Learner steps between update-metric lines in metrics.jsonl.
const UPDATE_LOG_INTERVAL: u64 = 50;

/// Trains until `max_env_steps` or until `should_stop` turns true; always leaves a checkpoint.
pub fn train(settings: &TrainSettings, observer: &mut dyn TrainObserver, should_stop: &(dyn Fn() -> bool + Sync)) -> Result<TrainReport, TrainError> {
    let config = settings.config.clone();
    let claim = match (&settings.resume, settings.replace_existing) {
        (Some(_), _) => Claim::Resume,
        (None, true) => Claim::Replace,
        (None, false) => Claim::New,
    };
    // Held to the end of this function: no other process writes this run meanwhile.
    let run_dir = RunDir::claim(&settings.run_dir, claim)?;
    if let Some(aside) = run_dir.replaced() {
        observer.on_message(&format!("--force: the run that was in {} is now in {}", settings.run_dir.display(), aside.display()));
    }
    // A resume needs its checkpoint before anything is recorded or trained for it.
    let resumed_state = settings.resume.as_deref().map(checkpoint::read_state).transpose()?;
    let config_path = settings.run_dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml()).map_err(io_error(&config_path))?;

    let (env, _) = SimEnv::with_expert(&config)?;
    let pixels = config.vision.observations == ObservationMode::Pixels;
    // Pixel mode: the robot's state, then the encoder's features in place of the task's.
    let state_dim = if pixels { ROBOT_STATE_DIM + config.vision.policy_feature_dim() } else { env.spec().state_dim() };
    // Before anything is recorded: a run the machine cannot hold is refused now, not killed
    // for memory hours in.
    if let Some(available) = crate::memory::available_bytes() {
        crate::memory::MemoryPlan::of(&config, state_dim, AGENT_ACTION_DIM).check(available)?;
    }
    // A resume trains on the demonstrations and progress model the run started with: the
    // recorded ones unless others are named, and those are checked against the record.
    let recorded = if settings.resume.is_some() { run_dir.provenance()? } else { None };
    let demos_path = settings.demos.clone().or_else(|| recorded.as_ref().map(|p| p.demos.path.clone()));
    let (mut demo_episodes, demos_path) = demonstrations(settings, demos_path.as_deref(), observer, should_stop)?;
    let pixel_encoder = if pixels { Some(Arc::new(pixel_encoder(settings, &mut demo_episodes, observer, should_stop)?)) } else { None };
    // A pixel run resumed reads its demonstrations without their frames: its demo buffer, in
    // pixel states, comes from the checkpoint alone.
    let demos: Vec<Transition> = match (pixels, &settings.resume) {
        (true, Some(_)) => Vec::new(),
        _ => demo_episodes.iter().flat_map(|e| e.steps.iter().map(actor::transition)).collect(),
    };
    let given_progress = settings
        .progress_model
        .clone()
        .or_else(|| recorded.as_ref().and_then(|p| p.progress_model.path.parent().map(Path::to_path_buf)));
    let (progress_model, progress_dir) = progress_model(settings, given_progress.as_deref(), &demo_episodes, observer, should_stop)?;
    let provenance = Provenance {
        pact_version: env!("CARGO_PKG_VERSION").into(),
        demos: Source::of(&demos_path)?,
        progress_model: Source::of(&progress_dir.join("progress_model.bpk"))?,
    };
    match &recorded {
        Some(recorded) => recorded.check(&provenance)?,
        None => run_dir.write_provenance(&provenance)?,
    }
    let mut learner = Learner::new(&config, state_dim, AGENT_ACTION_DIM, &demos, &settings.device)?;
    learner.pixel_encoder = pixel_encoder.clone();
    let checkpoint_dir = settings.run_dir.join("checkpoint");
    let mut progress = Progress::default();
    let metrics_path = settings.run_dir.join("metrics.jsonl");
    let metrics = match &resumed_state {
        Some(state) => {
            let (log, dropped) = MetricsLog::open_resumed(&metrics_path, state.env_steps).map_err(io_error(&metrics_path))?;
            if dropped > 0 {
                observer.on_message(&format!(
                    "dropped {dropped} metrics rows past the checkpoint ({} env steps) from {}",
                    state.env_steps,
                    metrics_path.display()
                ));
            }
            log
        }
        None => MetricsLog::open(&metrics_path).map_err(io_error(&metrics_path))?,
    };
    if let Some(resume) = &settings.resume {
        let state = checkpoint::load(resume, &mut learner)?;
        progress.env_steps = state.env_steps;
        progress.episodes = state.episodes;
        progress.learner_steps = state.learner_steps;
        observer.on_message(&format!(
            "resumed from {} at {} env steps, {} episodes, {} learner steps",
            resume.display(),
            state.env_steps,
            state.episodes,
            state.learner_steps
        ));
    }
    let episodes_path = fresh_path(&settings.run_dir, "episodes", Some("mcap"));
    // A fresh run never inherits a best checkpoint (a replaced run's was moved aside with it).
    let best_dir = settings.run_dir.join("best");
    let mut run = Run {
        metrics,
        episodes_log: Some(RecordingWriter::create(&episodes_path, &RunHeader::new("train", &config, &pixel_encoder.as_ref().map_or_else(|| env.spec().clone(), |e| e.env_spec(env.spec()))), false)?),
        recent: Recent::new(config.training.recent_episodes),
        started: Instant::now(),
        start_env_steps: progress.env_steps,
        start_learner_steps: progress.learner_steps,
        last_checkpoint_env_steps: progress.env_steps,
        next_eval_env_steps: next_eval_after(progress.env_steps, config.training.eval_interval_env_steps),
        reached_90: None,
        progress,
        checkpoint_dir,
        best: read_best(&best_dir)?,
        best_dir,
        config: config.clone(),
    };
    observer.on_message(&format!("algorithm: {}", Algo::of(&config.pact)));
    observer.on_start(config.training.max_env_steps, &run.progress);

    let trained = match settings.mode {
        RuntimeMode::Sync => train_sync(&mut run, &mut learner, &progress_model, observer, should_stop),
        RuntimeMode::Async => train_async(&mut run, &mut learner, &progress_model, observer, should_stop),
    };
    let mut stopped = match trained {
        Ok(stopped) => stopped,
        // A failed run (a divergence, a lost device) keeps its last checkpoint as it is (the
        // networks now may be unusable) and its episode log readable to the end.
        Err(error) => {
            if let Some(log) = run.episodes_log.take() {
                let _ = log.finish();
            }
            return Err(error);
        }
    };
    run.checkpoint(&learner)?;
    run.episodes_log.take().expect("open until here").finish()?;

    let final_eval = if stopped || config.training.final_eval_episodes == 0 {
        None
    } else {
        observer.on_message(&format!("evaluating on {} held-out seeds", config.training.final_eval_episodes));
        let report = final_test(&config, &learner.deployed_snapshot(), should_stop)?;
        stopped |= report.is_none();
        if let Some(report) = &report {
            let metrics_path = run.metrics.path().to_path_buf();
            run.metrics.write("eval", report).map_err(io_error(&metrics_path))?;
        }
        report
    };
    let best_eval = match (&run.best, &final_eval) {
        (Some(best), Some(_)) if !stopped => {
            observer.on_message(&format!(
                "evaluating the best checkpoint ({:.0}% on validation seeds at {} env steps) on the same {} held-out seeds",
                100.0 * best.validation_success_rate,
                best.env_steps,
                config.training.final_eval_episodes
            ));
            let mut best_learner = Learner::new(&config, state_dim, AGENT_ACTION_DIM, &[], &settings.device)?;
            checkpoint::load(&run.best_dir, &mut best_learner)?;
            let test = final_test(&config, &best_learner.deployed_snapshot(), should_stop)?;
            stopped |= test.is_none();
            match test {
                Some(test) => {
                    let best_eval = BestEval { point: *best, checkpoint: run.best_dir.clone(), test };
                    let metrics_path = run.metrics.path().to_path_buf();
                    run.metrics.write("best_eval", &best_eval).map_err(io_error(&metrics_path))?;
                    Some(best_eval)
                }
                None => None,
            }
        }
        _ => None,
    };
    let report = TrainReport {
        env_steps: run.progress.env_steps,
        episodes: run.progress.episodes,
        learner_steps: learner.steps,
        wall_s: run.started.elapsed().as_secs_f64(),
        stopped_early: stopped,
        checkpoint: run.checkpoint_dir.clone(),
        final_eval,
        best_eval,
        reached_90: run.reached_90,
    };
    let report_path = settings.run_dir.join("report.json");
    let text = serde_json::to_string_pretty(&report).expect("the report serialises");
    std::fs::write(&report_path, text).map_err(io_error(&report_path))?;
    Ok(report)
}

/// A final evaluation on the test seeds; `None` when Ctrl-C interrupted it (the training is
/// complete and saved; the report then says the run was stopped and carries no evaluation).
fn final_test(config: &Config, snapshot: &PolicySnapshot, should_stop: &dyn Fn() -> bool) -> Result<Option<EvalReport>, TrainError> {
    match evaluate(config, snapshot, config.training.final_eval_episodes, EvalSeeds::Test, EvalOutputs::default(), should_stop) {
        Ok(report) => Ok(Some(report)),
        Err(EvalError::Rollout(RolloutError::Interrupted)) => Ok(None),
        Err(error) => Err(error.into()),
    }
}

/// The best point a resumed run had kept, if any.
fn read_best(best_dir: &Path) -> Result<Option<BestPoint>, TrainError> {
    let path = best_dir.join(BEST_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    serde_json::from_str(&text).map(Some).map_err(|e| TrainError::Io { path: path.clone(), source: std::io::Error::new(std::io::ErrorKind::InvalidData, e) })
}

/// `dir/name`, or `dir/stem-N.ext` (`dir/stem-N` without `ext`) for the first N that does not
/// exist yet: runs, logs and recordings never overwrite one another (a resumed run keeps its
/// old log).
pub fn fresh_path(dir: &Path, stem: &str, ext: Option<&str>) -> PathBuf {
    let name = |suffix: String| match ext {
        Some(ext) => dir.join(format!("{stem}{suffix}.{ext}")),
        None => dir.join(format!("{stem}{suffix}")),
    };
    std::iter::once(String::new())
        .chain((1..).map(|n| format!("-{n}")))
        .map(name)
        .find(|path| !path.exists())
        .expect("some suffix is free")
}

/// One thread: env step, then learner steps. Returns whether it was stopped early.
fn train_sync(
    run: &mut Run,
    learner: &mut Learner,
    progress: &ProgressModel,
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<bool, TrainError> {
    let config = run.config.clone();
    let (env, expert) = crate::robot::make_env(&config)?;
    let mut env = PixelEnv::wrap(env, learner.pixel_encoder.as_ref())?;
    let mut operator = crate::robot::make_operator(&config, expert, Mode::Supervise)?;
    let inner = learner.sac.inner_device().clone();
    let (publish, updates) = watch::channel(Arc::new(learner.snapshot()));
    let warmup = config.training.training_starts.saturating_sub(learner.online.len());
    let mut policy = SacPolicy::new(Arc::new(learner.snapshot()), inner, ActionMode::Sample)
        .following(updates)
        .with_random_warmup(warmup)
        .with_grasp_epsilon(config.sac.grasp_epsilon);
    while run.progress.env_steps < config.training.max_env_steps {
        if should_stop() {
            return Ok(true);
        }
        let index = run.progress.episodes;
        let mut failure: Option<TrainError> = None;
        let env_steps = &mut run.progress.env_steps;
        let mut update_log: Vec<(u64, UpdateMetrics)> = Vec::new();
        let mut on_step = |step: &recording::StepRecord| {
            if failure.is_some() {
                return;
            }
            *env_steps += 1;
            if let Err(e) = learner.add(&actor::transition(step)) {
                failure = Some(e.into());
                return;
            }
            if learner.online.len() < config.training.training_starts {
                return;
            }
            for _ in 0..config.training.learner_steps_per_env_step {
                match learner.step() {
                    Ok(metrics) => {
                        if learner.steps.is_multiple_of(UPDATE_LOG_INTERVAL) {
                            update_log.push((learner.steps, metrics));
                        }
                        if learner.steps.is_multiple_of(config.training.param_sync_interval) {
                            publish.send_replace(Arc::new(learner.snapshot()));
                        }
                    }
                    Err(e) => {
                        failure = Some(e.into());
                        return;
                    }
                }
            }
        };
        let episode = match run_episode_with(env.as_mut(), Some(&mut policy), Some(operator.as_mut()), index, train_seed(config.seed, index), should_stop, &mut on_step) {
            Ok(episode) => episode,
            Err(RolloutError::Interrupted) => return Ok(true),
            Err(e) => return Err(e.into()),
        };
        if let Some(e) = failure {
            return Err(e);
        }
        for (steps, metrics) in &update_log {
            run.log_update(*steps, metrics)?;
        }
        let annotation = pact::annotate(&episode.steps, progress, &config.pact)?;
        finish_episode(run, learner, &episode, annotation.as_ref(), env.safety_counts(), observer, should_stop)?;
    }
    Ok(false)
}

/// The learner's side of a finished episode, in both runtimes: apply its annotation, measure
/// the critic bias, log, then evaluate and checkpoint when due.
fn finish_episode(
    run: &mut Run,
    learner: &mut Learner,
    episode: &Episode,
    annotation: Option<&EpisodeAnnotation>,
    safety: Option<SafetyCounts>,
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<(), TrainError> {
    if let Some(annotation) = annotation {
        learner.annotate(annotation);
    }
    learner.penalise_takeovers(&episode.steps);
    let transitions: Vec<Transition> = episode.steps.iter().map(actor::transition).collect();
    let profile = learner.q_profile(&transitions);
    let bias = Learner::critic_bias(&profile, &transitions, annotation);
    // The report draws Q against G_t on intervention-containing successful episodes (the
    // paper's case studies); only those carry the profile, to keep the log small.
    let profile = (episode.summary.success && episode.summary.takeovers > 0).then_some(profile);
    run.on_episode(episode, annotation, (bias, profile), safety, learner.steps, observer)?;
    run.maybe_evaluate(learner, observer, should_stop)?;
    if run.checkpoint_due() {
        run.checkpoint(learner)?;
    }
    Ok(())
}

/// Messages from the actor thread.
enum ActorMessage {
    Transition(Transition),
    /// A finished episode, after all its transitions, with its PACT annotation and the env's
    /// safety counts.
    Episode(Box<(Episode, Option<EpisodeAnnotation>, Option<SafetyCounts>)>),
    Failed(String),
}

/// Actor thread and learner thread, HIL-SERL style. Returns whether it was stopped early.
fn train_async(
    run: &mut Run,
    learner: &mut Learner,
    progress: &ProgressModel,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<bool, TrainError> {
    let config = run.config.clone();
    let (sender, receiver) = mpsc::channel::<ActorMessage>(config.training.channel_capacity);
    let (publish, updates) = watch::channel(Arc::new(learner.snapshot()));
    let learner_steps = Arc::new(AtomicU64::new(learner.steps));
    let pacing = Pacing {
        learner_steps: learner_steps.clone(),
        start_learner_steps: learner.steps,
        collected_before: learner.online.len() as u64,
        training_starts: config.training.training_starts as u64,
        env_steps_per_learner_step: 1.0 / config.training.learner_steps_per_env_step.max(1) as f64,
        slack: config.training.param_sync_interval,
    };
    let actor_start = ActorStart {
        device: learner.sac.inner_device().clone(),
        warmup: config.training.training_starts.saturating_sub(learner.online.len()),
        env_steps: run.progress.env_steps,
        episodes: run.progress.episodes,
        pixel_encoder: learner.pixel_encoder.clone(),
    };

    std::thread::scope(|scope| -> Result<bool, TrainError> {
        let actor_config = config.clone();
        let actor = std::thread::Builder::new()
            .name("pact-actor".into())
            // Stepping the env is blocking work, so the actor is a plain thread on tokio's
            // bounded mpsc and watch channels (their blocking ends).
            .spawn_scoped(scope, move || actor_loop(&actor_config, progress, sender, updates, actor_start, pacing, should_stop))
            .expect("spawn the actor thread");
        let learner_thread = std::thread::Builder::new()
            .name("pact-learner".into())
            .spawn_scoped(scope, move || learner_loop(run, learner, observer, receiver, publish, learner_steps, should_stop))
            .expect("spawn the learner thread");
        let learned = learner_thread.join().map_err(|_| TrainError::ThreadDied("learner"))?;
        let acted = actor.join().map_err(|_| TrainError::ThreadDied("actor"))?;
        // A learner failure explains an actor that lost its channel, so report it first.
        let stopped = learned?;
        acted?;
        Ok(stopped)
    })
}

/// The learner thread: drain transitions into the buffers, update, publish; until the actor
/// hangs up. Returns whether the run was stopped early.
fn learner_loop(
    run: &mut Run,
    learner: &mut Learner,
    observer: &mut dyn TrainObserver,
    mut receiver: mpsc::Receiver<ActorMessage>,
    publish: watch::Sender<Arc<PolicySnapshot>>,
    learner_steps: Arc<AtomicU64>,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<bool, TrainError> {
    let config = run.config.clone();
    loop {
        let mut received = false;
        loop {
            match receiver.try_recv() {
                Ok(ActorMessage::Transition(t)) => {
                    learner.add(&t)?;
                    run.progress.env_steps += 1;
                    received = true;
                }
                Ok(ActorMessage::Episode(finished)) => {
                    let (episode, annotation, safety) = *finished;
                    finish_episode(run, learner, &episode, annotation.as_ref(), safety, observer, should_stop)?;
                    received = true;
                }
                Ok(ActorMessage::Failed(message)) => return Err(TrainError::Actor(message)),
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => return Ok(should_stop()),
            }
        }
        if should_stop() {
            // Keep draining until the actor, which polls the same flag, hangs up.
            std::thread::sleep(std::time::Duration::from_millis(1));
            continue;
        }
        if learner.online.len() >= config.training.training_starts {
            let metrics = learner.step()?;
            learner_steps.store(learner.steps, Ordering::SeqCst);
            if learner.steps.is_multiple_of(UPDATE_LOG_INTERVAL) {
                run.log_update(learner.steps, &metrics)?;
            }
            if learner.steps.is_multiple_of(config.training.param_sync_interval) {
                publish.send_replace(Arc::new(learner.snapshot()));
            }
        } else if !received {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
}

/// Keeps a simulated actor from running ahead of the learner: past the warm-up, at most
/// `slack` env steps beyond `learner_steps_per_env_step`. (On the real arm the control rate
/// paces the actor and the learner simply keeps up.)
struct Pacing {
    learner_steps: Arc<AtomicU64>,
    start_learner_steps: u64,
    collected_before: u64,
    training_starts: u64,
    env_steps_per_learner_step: f64,
    slack: u64,
}

impl Pacing {
    fn wait(&self, collected_this_run: u64, should_stop: &dyn Fn() -> bool) {
        while !should_stop() {
            let learned = self.learner_steps.load(Ordering::SeqCst) - self.start_learner_steps;
            if may_act(self.collected_before, collected_this_run, self.training_starts, learned, self.env_steps_per_learner_step, self.slack) {
                return;
            }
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
fn may_act(collected_before: u64, collected_this_run: u64, training_starts: u64, learned: u64, env_steps_per_learner_step: f64, slack: u64) -> bool {
    let learning_began_at = training_starts.max(collected_before);
    let collected = collected_before + collected_this_run;
    if collected <= learning_began_at {
        return true;
    }
    collected - learning_began_at <= (learned as f64 * env_steps_per_learner_step) as u64 + slack
}

struct ActorStart {
    device: Device,
    warmup: usize,
    env_steps: u64,
    episodes: u64,
    pixel_encoder: Option<Arc<PixelEncoder>>,
}

/// The actor thread: episodes with the learned policy and the supervising operator, every step
/// sent to the learner as it happens.
fn actor_loop(
    config: &Config,
    progress: &ProgressModel,
    sender: mpsc::Sender<ActorMessage>,
    updates: watch::Receiver<Arc<PolicySnapshot>>,
    start: ActorStart,
    pacing: Pacing,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<(), TrainError> {
    let (env, expert) = crate::robot::make_env(config)?;
    let mut env = PixelEnv::wrap(env, start.pixel_encoder.as_ref())?;
    let mut operator = crate::robot::make_operator(config, expert, Mode::Supervise)?;
    let first = updates.borrow().clone();
    let mut policy = SacPolicy::new(first, start.device, ActionMode::Sample)
        .following(updates)
        .with_random_warmup(start.warmup)
        .with_grasp_epsilon(config.sac.grasp_epsilon);
    let (mut env_steps, mut index) = (start.env_steps, start.episodes);
    while env_steps < config.training.max_env_steps && !should_stop() {
        let mut learner_gone = false;
        let mut on_step = |step: &recording::StepRecord| {
            env_steps += 1;
            learner_gone |= sender.blocking_send(ActorMessage::Transition(actor::transition(step))).is_err();
            pacing.wait(env_steps - start.env_steps, should_stop);
        };
        let result = run_episode_with(env.as_mut(), Some(&mut policy), Some(operator.as_mut()), index, train_seed(config.seed, index), should_stop, &mut on_step);
        let episode = match result {
            Ok(episode) => episode,
            Err(RolloutError::Interrupted) => return Ok(()),
            Err(e) => {
                let _ = sender.blocking_send(ActorMessage::Failed(e.to_string()));
                return Err(e.into());
            }
        };
        let annotation = match pact::annotate(&episode.steps, progress, &config.pact) {
            Ok(annotation) => annotation,
            Err(e) => {
                let _ = sender.blocking_send(ActorMessage::Failed(e.to_string()));
                return Err(e.into());
            }
        };
        if learner_gone || sender.blocking_send(ActorMessage::Episode(Box::new((episode, annotation, env.safety_counts())))).is_err() {
            return Err(TrainError::ThreadDied("learner"));
        }
        index += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{BestPoint, improves_on, may_act, next_eval_after, train_seed, validation_seed, eval_seed};

    #[test]
    fn the_best_checkpoint_moves_only_on_a_strictly_better_evaluation() {
        let best = BestPoint { env_steps: 5_000, learner_steps: 4_900, validation_success_rate: 0.6, validation_episodes: 20 };
        assert!(improves_on(None, 0.0), "the first evaluation is the best so far, even at 0%");
        assert!(improves_on(Some(&best), 0.65));
        assert!(!improves_on(Some(&best), 0.6), "the first of equals is kept");
        assert!(!improves_on(Some(&best), 0.55));
    }

    #[test]
    fn training_validation_and_test_seeds_differ() {
        for index in 0..200 {
            let (train, validation, test) = (train_seed(0, index), validation_seed(0, index), eval_seed(0, index));
            for other in 0..200 {
                assert_ne!(validation, eval_seed(0, other));
                assert_ne!(validation, train_seed(0, other));
            }
            assert_ne!(train, test);
        }
    }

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
        // (before the fix the actor waited for 30,000 learner steps).
        assert!(may_act(30_000, 0, 100, 0, 1.0, 50));
        assert!(may_act(30_000, 50, 100, 0, 1.0, 50));
        assert!(!may_act(30_000, 51, 100, 0, 1.0, 50));
        assert!(may_act(30_000, 1_050, 100, 1_000, 1.0, 50));
        // Resumed inside the warm-up (60 held): free up to training_starts.
        assert!(may_act(60, 40, 100, 0, 1.0, 50));
        assert!(may_act(60, 90, 100, 0, 1.0, 50));
        assert!(!may_act(60, 91, 100, 0, 1.0, 50));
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
