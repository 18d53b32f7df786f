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

pub mod actor;
mod actor_loop;
pub mod checkpoint;
pub mod demos;
pub mod evaluation;
pub mod grpc;
mod inputs;
pub mod learner;
mod learner_loop;
pub mod link;
pub mod memory;
pub mod metrics;
mod periodic_eval;
mod run;
pub mod run_dir;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;

use burn::tensor::Device;
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use crate::env::action::AGENT_ACTION_DIM;
use crate::rl::transitions;

use crate::config::Config;
use crate::env::{Env, ROBOT_STATE_DIM};
use crate::pact::progress::{ProgressError, ProgressModel};
use crate::recording::{self, RecordingWriter, RunHeader};
use crate::rl::replay::Transition;
use crate::rollout::RolloutError;
use crate::training::evaluation::{EvalError, EvalOutputs, EvalReport, EvalSeeds, evaluate};
use crate::training::learner::{Learner, PolicySnapshot};
use crate::training::metrics::MetricsLog;
use crate::training::run_dir::{Claim, Provenance, RunDir, Source, fresh_path};
use crate::vision::ObservationMode;
use crate::world::sim::SimEnv;

use actor_loop::ActorStart;
use learner_loop::LearnerLoop;
use link::{Channel, Inline, Pacing, Upward};
use run::Run;
pub use run::{
    BestConfirmation, BestEval, BestPoint, EpisodeDiagnostics, EvalPoint, Progress, best_stays,
    improves_on,
};

#[derive(Debug, Clone)]
pub enum RuntimeMode {
    /// Actor threads and a learner thread in this process (HIL-SERL's layout).
    Async,
    /// One thread, reproducible from the seed.
    Sync,
    /// The learner here, serving actors in other processes over gRPC (`pact learner`).
    Remote(grpc::ServeSettings),
}

impl std::fmt::Display for RuntimeMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RuntimeMode::Async => f.write_str("async runtime"),
            RuntimeMode::Sync => f.write_str("sync runtime"),
            RuntimeMode::Remote(serve) => write!(f, "actors over gRPC on {}", serve.listen),
        }
    }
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
    Eval(EvalError),
    #[error(transparent)]
    Demo(#[from] crate::training::demos::DemoError),
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    #[error(transparent)]
    Replay(#[from] crate::rl::replay::ReplayError),
    #[error(transparent)]
    Learner(#[from] crate::training::learner::StepError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Progress(#[from] ProgressError),
    #[error(transparent)]
    RunDir(#[from] crate::training::run_dir::RunDirError),
    #[error(transparent)]
    Memory(#[from] crate::training::memory::MemoryError),
    #[error(transparent)]
    Pixels(#[from] crate::vision::observation::PixelError),
    #[error(transparent)]
    Pretrain(#[from] crate::vision::pretrain::PretrainError),
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error(transparent)]
    Demos(#[from] inputs::DemoInputError),
    /// Stopped (Ctrl-C, SIGTERM) before the first env step of training: nothing to
    /// checkpoint yet; says what was kept.
    #[error("interrupted before training began, {0}")]
    InterruptedBeforeTraining(inputs::Preparing),
    #[error("the {0} thread stopped unexpectedly")]
    ThreadDied(&'static str),
    #[error("actor {actor} stopped: {message}")]
    ActorFailed { actor: u32, message: String },
    #[error(transparent)]
    Serve(#[from] grpc::error::ServeError),
    #[error(transparent)]
    Link(#[from] grpc::error::LinkError),
    #[error(
        "{run_dir} is finished ({env_steps} of its {max_env_steps} env steps trained): nothing to resume, and nothing was changed; train it further with --resume and --steps above {env_steps}"
    )]
    Finished { run_dir: PathBuf, env_steps: u64, max_env_steps: u64 },
    #[error(
        "the sync runtime runs one actor, `training.actors` is {0}: use the async runtime (`--runtime async`) for several"
    )]
    SyncActors(usize),
}

/// By hand, not `#[from]`: that would also make the evaluation's error this one's `source`, and
/// the command line, which prints an error with its chain of sources, would say it twice.
impl From<EvalError> for TrainError {
    fn from(error: EvalError) -> Self {
        Self::Eval(error)
    }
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
    /// What ran, so a report read on its own says so (reports written before these fields
    /// existed read as `None`).
    #[serde(default)]
    pub task: Option<crate::task::TaskName>,
    #[serde(default)]
    pub algorithm: Option<String>,
    /// The master seed, as a string (64-bit seeds do not survive JSON doubles).
    #[serde(default)]
    pub seed: Option<String>,
    /// The pact version that trained it.
    #[serde(default)]
    pub version: Option<String>,
    /// The source revision of the build that wrote this report
    /// ([`crate::util::SOURCE_REVISION`]; a resumed run's last build). `None` in reports
    /// written before it was recorded.
    #[serde(default)]
    pub source_revision: Option<String>,
    /// The run directory, absolute.
    #[serde(default)]
    pub run_dir: Option<PathBuf>,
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

/// A run directory's report file.
pub const REPORT_FILE: &str = "report.json";

/// Larger than any report a run writes (its final evaluation's per-episode figures included).
const MAX_REPORT_BYTES: u64 = 64 << 20;

impl TrainReport {
    /// The report of the run in `run_dir` if that run ended by itself, with its final
    /// evaluation. A run stopped early (Ctrl-C or a kill write the report too, without one), a
    /// missing or unreadable report, or one cut short mid-write are not finished.
    pub fn read_finished(run_dir: &Path) -> Option<Self> {
        let text =
            crate::util::bounded::read_to_string(&run_dir.join(REPORT_FILE), MAX_REPORT_BYTES)
                .ok()?;
        serde_json::from_str::<Self>(&text)
            .ok()
            .filter(|report| !report.stopped_early && report.final_eval.is_some())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Milestone {
    pub env_steps: u64,
    pub wall_s: f64,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io { path: path.to_path_buf(), cause: source }
}
/// Trains until `max_env_steps` or until `should_stop` turns true; always leaves a checkpoint.
pub fn train(
    settings: &TrainSettings,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<TrainReport, TrainError> {
    // The run directory's claim is held to the end: no other process writes this run meanwhile.
    let (_run_dir, mut prepared) = prepare(settings, observer, should_stop)?;
    let (stopped, server) = run_training(settings, &mut prepared, observer, should_stop)?;
    let (final_eval, best_eval, stopped) =
        evaluate_finished(settings, &mut prepared, stopped, observer, should_stop)?;
    write_report(settings, &prepared, final_eval, best_eval, stopped, server.as_ref(), observer)
}

/// What a run trains with once it is set up.
struct Prepared {
    config: Config,
    /// The policy's state size (pixel runs: the robot's state and the encoder's features).
    state_dim: usize,
    learner: Learner,
    progress_model: ProgressModel,
    run: Run,
    /// A remote run's server: its port, bound before anything else was done, what the uploads
    /// must be, and the run's identity.
    remote: Option<Remote>,
}

/// Claims the run directory, checks the memory, finds or makes the demonstrations, the pixel
/// encoder and the progress model, builds the learner (from the checkpoint on a resume) and
/// opens the metrics and the episode recording.
fn prepare(
    settings: &TrainSettings,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<(RunDir, Prepared), TrainError> {
    let config = settings.config.clone();
    if matches!(settings.mode, RuntimeMode::Sync) && config.training.actors > 1 {
        return Err(TrainError::SyncActors(config.training.actors));
    }
    // Before any work: a port in use or a bad certificate is said now, not after the
    // demonstrations and the progress model were made.
    let bound = match &settings.mode {
        RuntimeMode::Remote(serve) => {
            let bound = grpc::server::bind(serve)?;
            observer.on_message(&format!("listening on {} for actors", bound.local_addr()));
            Some(bound)
        }
        _ => None,
    };
    let config_toml = config.to_toml();
    let claim = match (&settings.resume, settings.replace_existing) {
        (Some(_), _) => Claim::Resume,
        (None, true) => Claim::Replace,
        (None, false) => Claim::New { config_toml: &config_toml },
    };
    // Held to the end of this function: no other process writes this run meanwhile.
    let run_dir = RunDir::claim(&settings.run_dir, claim)?;
    if let Some(aside) = run_dir.replaced() {
        observer.on_message(&format!(
            "--force: the run that was in {} is now in {}",
            settings.run_dir.display(),
            aside.display()
        ));
    }
    if let Some((aside, kept)) = run_dir.restarted() {
        observer.on_message(&format!(
            "{} held a start that never reached its first checkpoint: what it wrote is now in {}{}",
            settings.run_dir.display(),
            aside.display(),
            if kept.is_empty() {
                String::new()
            } else {
                format!(", and this start reuses its {} (same config)", kept.join(", "))
            }
        ));
    }
    // A resume needs its checkpoint before anything is recorded or trained for it.
    let resumed_state = settings.resume.as_deref().map(checkpoint::read_state).transpose()?;
    // A finished run has nothing to resume: said before anything of it is touched.
    if let Some(state) = &resumed_state
        && state.env_steps >= config.training.max_env_steps
    {
        return Err(TrainError::Finished {
            run_dir: settings.run_dir.clone(),
            env_steps: state.env_steps,
            max_env_steps: config.training.max_env_steps,
        });
    }
    let config_path = settings.run_dir.join("config.toml");
    std::fs::write(&config_path, &config_toml).map_err(io_error(&config_path))?;

    let (env, _) = SimEnv::with_expert(&config)?;
    let pixels = config.vision.observations == ObservationMode::Pixels;
    // Pixel mode: the robot's state, then the encoder's features in place of the task's.
    let state_dim = if pixels {
        ROBOT_STATE_DIM + config.vision.policy_feature_dim()
    } else {
        env.spec().state_dim()
    };
    // Before anything is recorded: a run the machine cannot hold is refused now, not killed
    // for memory hours in.
    if let Some(available) = crate::training::memory::available_bytes() {
        crate::training::memory::MemoryPlan::of(&config, state_dim, AGENT_ACTION_DIM)
            .check(available)?;
    }
    // A resume trains on the demonstrations and progress model the run started with: the
    // recorded ones unless others are named, and those are checked against the record.
    let recorded = if settings.resume.is_some() { run_dir.provenance()? } else { None };
    let demos_path =
        settings.demos.clone().or_else(|| recorded.as_ref().map(|p| p.demos.path.clone()));
    let (mut demo_episodes, demos_path) =
        inputs::demonstrations(settings, demos_path.as_deref(), observer, should_stop)?;
    let pixel_encoder = if pixels {
        Some(Arc::new(inputs::pixel_encoder(settings, &mut demo_episodes, observer, should_stop)?))
    } else {
        None
    };
    // A pixel run resumed reads its demonstrations without their frames: its demo buffer, in
    // pixel states, comes from the checkpoint alone.
    let demos: Vec<Transition> = match (pixels, &settings.resume) {
        (true, Some(_)) => Vec::new(),
        _ => {
            demo_episodes.iter().flat_map(|e| e.steps.iter().map(transitions::transition)).collect()
        }
    };
    let given_progress = settings.progress_model.clone().or_else(|| {
        recorded.as_ref().and_then(|p| p.progress_model.path.parent().map(Path::to_path_buf))
    });
    let (progress_model, progress_dir) = inputs::progress_model(
        settings,
        given_progress.as_deref(),
        &demo_episodes,
        observer,
        should_stop,
    )?;
    let run_id = match recorded.as_ref().map(|p| p.run_id.clone()) {
        Some(id) if !id.is_empty() => id,
        _ => Provenance::new_run_id(),
    };
    let provenance = Provenance {
        run_id: run_id.clone(),
        pact_version: env!("CARGO_PKG_VERSION").into(),
        demos: Source::of(&demos_path)?,
        progress_model: Source::of(&progress_dir.join("progress_model.bpk"))?,
    };
    match &recorded {
        Some(recorded) => {
            recorded.check(&provenance)?;
            // A run from before run ids were recorded keeps the one it got now.
            if recorded.run_id.is_empty() {
                run_dir.write_provenance(&provenance)?;
            }
        }
        None => run_dir.write_provenance(&provenance)?,
    }
    let mut learner = Learner::new(&config, state_dim, AGENT_ACTION_DIM, &demos, &settings.device)?;
    learner.pixel_encoder = pixel_encoder.clone();
    let metrics_path = settings.run_dir.join("metrics.jsonl");
    let metrics = match &resumed_state {
        Some(state) => {
            let (log, dropped) = MetricsLog::open_resumed(&metrics_path, state.env_steps)
                .map_err(io_error(&metrics_path))?;
            if dropped > 0 {
                observer.on_message(&format!(
                    "dropped {} past the checkpoint ({}) from {}",
                    crate::util::plural::count(dropped, "metrics row"),
                    crate::util::plural::count(state.env_steps, "env step"),
                    metrics_path.display()
                ));
            }
            log
        }
        None => MetricsLog::open(&metrics_path).map_err(io_error(&metrics_path))?,
    };
    let mut loaded = None;
    if let Some(resume) = &settings.resume {
        let state = checkpoint::load(resume, &mut learner)?;
        observer.on_message(&format!(
            "resumed from {} at {}, {}, {}",
            resume.display(),
            crate::util::plural::count(state.env_steps, "env step"),
            crate::util::plural::count(state.episodes, "episode"),
            crate::util::plural::count(state.learner_steps, "learner step")
        ));
        loaded = Some(state);
    }
    let episodes_path = fresh_path(&settings.run_dir, "episodes", Some("mcap"));
    let header = RunHeader::new(
        "train",
        config.to_toml(),
        &pixel_encoder.as_ref().map_or_else(|| env.spec().clone(), |e| e.env_spec(env.spec())),
    );
    let mut episodes_log = RecordingWriter::create(&episodes_path, &header, false)?;
    episodes_log.set_scene(env.body_shapes())?;
    let sync_runtime = matches!(settings.mode, RuntimeMode::Sync);
    let run = Run::open(
        &config,
        &settings.run_dir,
        metrics,
        episodes_log,
        loaded.as_ref(),
        sync_runtime,
    )?;
    observer.on_message(&format!("algorithm: {}", config.pact.algo));
    observer.on_start(config.training.max_env_steps, &run.progress);
    let remote = bound.map(|bound| {
        let frames = pixels.then(|| grpc::upload::FrameSpec {
            cameras: config.vision.cameras.to_vec(),
            size_px: config.vision.image_size_px,
        });
        let upload = grpc::upload::UploadSpec::new(env.spec(), state_dim, frames);
        Remote { bound, upload, run_id }
    });
    let prepared = Prepared { config, state_dim, learner, progress_model, run, remote };
    Ok((run_dir, prepared))
}

/// Runs the chosen runtime to the budget or a stop, then takes the final checkpoint. Returns
/// whether it stopped early, and a remote run's server, which answers actors until the report
/// is written.
fn run_training(
    settings: &TrainSettings,
    prepared: &mut Prepared,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<(bool, Option<grpc::server::Running>), TrainError> {
    let Prepared { learner, progress_model, run, remote, .. } = prepared;
    // A remote run's server answers actors (the run is done) until the report is written.
    let mut server = None;
    let trained = match (&settings.mode, remote.take()) {
        (RuntimeMode::Sync, _) => train_sync(run, learner, progress_model, observer, should_stop),
        (RuntimeMode::Async, _) => train_async(run, learner, progress_model, observer, should_stop),
        (RuntimeMode::Remote(_), Some(remote)) => {
            train_remote(run, learner, progress_model, observer, should_stop, remote).map(
                |(stopped, running)| {
                    server = Some(running);
                    stopped
                },
            )
        }
        (RuntimeMode::Remote(_), None) => unreachable!("a remote run's port is bound in prepare"),
    };
    let stopped = match trained.and_then(|stopped| {
        run.finish_evaluation(observer, should_stop)?;
        Ok(stopped)
    }) {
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
    run.checkpoint(learner, !stopped)?;
    if let Some(server) = &server {
        // Remote actors may now forget every episode they sent.
        server.report_committed(run.receipts.clone());
    }
    run.episodes_log.take().expect("open until here").finish()?;
    Ok((stopped, server))
}

/// The final test of the deployed policy and of the best checkpoint on held-out seeds (none
/// after a stop). Returns them and whether a stop came during them.
fn evaluate_finished(
    settings: &TrainSettings,
    prepared: &mut Prepared,
    mut stopped: bool,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<(Option<EvalReport>, Option<BestEval>, bool), TrainError> {
    let Prepared { config, state_dim, learner, run, .. } = prepared;
    let (config, state_dim, learner) = (&*config, *state_dim, &*learner);
    let episodes = config.training.final_eval_episodes;
    let best_dir = run.best_dir.clone();
    let load_best = || -> Result<Learner, TrainError> {
        let mut best = Learner::new(config, state_dim, AGENT_ACTION_DIM, &[], &settings.device)?;
        checkpoint::load(&best_dir, &mut best)?;
        Ok(best)
    };
    // The best checkpoint meets the final one on fresh validation seeds first (unless it is
    // the final one), and stays only where it is strictly better.
    let mut best_is_final = false;
    if let Some(best) =
        run.best.filter(|b| !stopped && episodes > 0 && b.env_steps < run.progress.env_steps)
    {
        observer.on_message(&format!(
            "the best checkpoint ({:.0}% on validation seeds at {} env steps) against the final one on {}",
            100.0 * best.validation_success_rate,
            best.env_steps,
            crate::util::plural::count(episodes, "fresh validation seed")
        ));
        let on_fresh_seeds = |snapshot: &PolicySnapshot| {
            interruptible(evaluate(
                config,
                snapshot,
                episodes,
                EvalSeeds::Confirmation,
                EvalOutputs::default(),
                evaluation::Watcher::Nobody,
                should_stop,
            ))
        };
        let best_rate = on_fresh_seeds(&load_best()?.deployed_snapshot())?;
        let final_rate = match best_rate {
            Some(_) => on_fresh_seeds(&learner.deployed_snapshot())?,
            None => None,
        };
        match (best_rate, final_rate) {
            (Some(best_report), Some(final_report)) => {
                let confirmation = BestConfirmation {
                    best_env_steps: best.env_steps,
                    final_env_steps: run.progress.env_steps,
                    episodes,
                    best_success_rate: best_report.success_rate,
                    final_success_rate: final_report.success_rate,
                    best_stays: best_stays(best_report.success_rate, final_report.success_rate),
                };
                observer.on_message(&format!(
                    "best {:.0}%, final {:.0}%: {}",
                    100.0 * confirmation.best_success_rate,
                    100.0 * confirmation.final_success_rate,
                    if confirmation.best_stays {
                        "the best checkpoint stays"
                    } else {
                        "the final checkpoint is now the best"
                    }
                ));
                run.settle_best(learner, &confirmation)?;
                best_is_final = !confirmation.best_stays;
            }
            _ => stopped = true,
        }
    }
    let final_eval = if stopped || episodes == 0 {
        None
    } else {
        observer.on_message(&format!(
            "evaluating on {}",
            crate::util::plural::count(config.training.final_eval_episodes, "held-out seed")
        ));
        let report = final_test(config, &learner.deployed_snapshot(), should_stop)?;
        stopped |= report.is_none();
        if let Some(report) = &report {
            let metrics_path = run.metrics.path().to_path_buf();
            run.metrics.write("eval", report).map_err(io_error(&metrics_path))?;
        }
        report
    };
    let best_eval = match (&run.best, &final_eval) {
        // The final checkpoint took the best's place: its test is the final one.
        (Some(best), Some(test)) if best_is_final => {
            let best_eval =
                BestEval { point: *best, checkpoint: run.best_dir.clone(), test: test.clone() };
            let metrics_path = run.metrics.path().to_path_buf();
            run.metrics.write("best_eval", &best_eval).map_err(io_error(&metrics_path))?;
            Some(best_eval)
        }
        (Some(best), Some(_)) if !stopped => {
            observer.on_message(&format!(
                "evaluating the best checkpoint ({:.0}% on validation seeds at {} env steps) on the same {}",
                100.0 * best.validation_success_rate,
                best.env_steps,
                crate::util::plural::count(config.training.final_eval_episodes, "held-out seed")
            ));
            let test = final_test(config, &load_best()?.deployed_snapshot(), should_stop)?;
            stopped |= test.is_none();
            match test {
                Some(test) => {
                    let best_eval =
                        BestEval { point: *best, checkpoint: run.best_dir.clone(), test };
                    let metrics_path = run.metrics.path().to_path_buf();
                    run.metrics.write("best_eval", &best_eval).map_err(io_error(&metrics_path))?;
                    Some(best_eval)
                }
                None => None,
            }
        }
        _ => None,
    };
    Ok((final_eval, best_eval, stopped))
}

/// `report.json`, then (a remote run) the actors' release.
fn write_report(
    settings: &TrainSettings,
    prepared: &Prepared,
    final_eval: Option<EvalReport>,
    best_eval: Option<BestEval>,
    stopped: bool,
    server: Option<&grpc::server::Running>,
    observer: &mut dyn TrainObserver,
) -> Result<TrainReport, TrainError> {
    let Prepared { config, learner, run, .. } = prepared;
    let absolute = |path: &Path| std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let report = TrainReport {
        task: Some(config.task),
        algorithm: Some(config.pact.algo.name().to_string()),
        seed: Some(config.seed.to_string()),
        version: Some(env!("CARGO_PKG_VERSION").to_string()),
        source_revision: Some(crate::util::SOURCE_REVISION.to_string()),
        run_dir: Some(absolute(&settings.run_dir)),
        env_steps: run.progress.env_steps,
        episodes: run.progress.episodes,
        learner_steps: learner.steps,
        wall_s: run.wall_s(),
        stopped_early: stopped,
        checkpoint: absolute(&run.checkpoint_dir),
        final_eval,
        best_eval,
        reached_90: run.reached_90,
    };
    let report_path = settings.run_dir.join(REPORT_FILE);
    let text = serde_json::to_string_pretty(&report).expect("the report serialises");
    std::fs::write(&report_path, text).map_err(io_error(&report_path))?;
    if let Some(server) = &server
        && !stopped
    {
        let unheard = server.release_actors(RELEASE_ACTORS_WAIT);
        if !unheard.is_empty() {
            observer.on_message(&format!(
                "actor(s) {unheard:?} did not ask for the final checkpoint within {} s; they keep their unconfirmed episodes spooled",
                RELEASE_ACTORS_WAIT.as_secs()
            ));
        }
    }
    Ok(report)
}

/// How long a finished remote learner serves on for its actors to hear its final checkpoint.
const RELEASE_ACTORS_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// One thread: the actor loop sends into the learner loop inline, an env step then
/// `learner_steps_per_env_step` updates. Returns whether it was stopped early.
fn train_sync(
    run: &mut Run,
    learner: &mut Learner,
    progress: &ProgressModel,
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<bool, TrainError> {
    let config = run.config.clone();
    let start = actor_start(run, learner, 0);
    let (publish, policies) = watch::channel(Arc::new(learner.snapshot()));
    let mut learner = LearnerLoop::new(run, learner, observer, publish);
    let mut link = Inline { learner: &mut learner, policies, should_stop };
    actor_loop::act(&config, Some(progress), &mut link, start, should_stop)
}

/// An actor thread and a learner thread, HIL-SERL style, over a bounded channel. Returns
/// whether it was stopped early.
fn train_async(
    run: &mut Run,
    learner: &mut Learner,
    progress: &ProgressModel,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<bool, TrainError> {
    let config = run.config.clone();
    let actors = config.training.actors as u32;
    let starts: Vec<ActorStart> =
        (0..actors).map(|actor| actor_start(run, learner, actor)).collect();
    let (sender, receiver) = mpsc::channel::<Upward>(config.training.channel_capacity);
    let (publish, policies) = watch::channel(Arc::new(learner.snapshot()));
    let learner_steps = Arc::new(AtomicU64::new(learner.steps));
    let pacing = Pacing::of(&config, learner, learner_steps.clone());
    let sent = Arc::new(AtomicU64::new(0));
    let links: Vec<Channel> = (0..actors)
        .map(|_| Channel {
            sender: sender.clone(),
            policies: policies.clone(),
            pacing: pacing.clone(),
            should_stop,
            start_env_steps: run.progress.env_steps,
            sent: sent.clone(),
        })
        .collect();
    // The learner returns once every actor's end has hung up.
    drop(sender);
    let learner = LearnerLoop::new(run, learner, observer, publish);

    std::thread::scope(|scope| -> Result<bool, TrainError> {
        let config = &config;
        let mut threads = Vec::new();
        for (mut link, start) in links.into_iter().zip(starts) {
            let name = match actors {
                1 => "pact-actor".to_string(),
                _ => format!("pact-actor-{}", start.actor),
            };
            // Stepping the env is blocking work, so an actor is a plain thread on tokio's
            // bounded mpsc and watch channels (their blocking ends). Its link moves in: it
            // hangs up when the actor returns.
            let thread = std::thread::Builder::new()
                .name(name)
                .spawn_scoped(scope, move || {
                    actor_loop::act(config, Some(progress), &mut link, start, should_stop)
                })
                .map_err(|_| TrainError::ThreadDied("actor"))?;
            threads.push(thread);
        }
        let learner_thread = std::thread::Builder::new()
            .name("pact-learner".into())
            .spawn_scoped(scope, move || learner.serve(receiver, &learner_steps, should_stop))
            .expect("spawn the learner thread");
        let learned = learner_thread.join().map_err(|_| TrainError::ThreadDied("learner"))?;
        let acted: Vec<_> = threads
            .into_iter()
            .map(|t| t.join().map_err(|_| TrainError::ThreadDied("actor")))
            .collect();
        // A learner failure explains an actor that lost its channel, so report it first.
        let stopped = learned?;
        for result in acted {
            result??;
        }
        Ok(stopped)
    })
}

/// What a remote run serves with.
struct Remote {
    bound: grpc::server::Bound,
    upload: grpc::upload::UploadSpec,
    run_id: String,
}

/// The learner here, its actors elsewhere: a gRPC server (`grpc::server`) stores their
/// episodes onto the learner loop's bounded channel. Returns whether it was stopped early, and
/// the server, which goes on answering actors until dropped.
fn train_remote(
    run: &mut Run,
    learner: &mut Learner,
    progress: &ProgressModel,
    observer: &mut dyn TrainObserver,
    should_stop: &(dyn Fn() -> bool + Sync),
    remote: Remote,
) -> Result<(bool, grpc::server::Running), TrainError> {
    let Remote { bound, upload, run_id } = remote;
    let config = run.config.clone();
    let (sender, receiver) = mpsc::channel::<Upward>(config.training.channel_capacity);
    let (publish, policies) = watch::channel(Arc::new(learner.snapshot()));
    // A resumed run's receipts are its checkpoint's: committed from the start.
    let (committed, commits) = watch::channel(run.receipts.clone());
    let committed = Arc::new(committed);
    let learner_steps = Arc::new(AtomicU64::new(learner.steps));
    let start = grpc::server::Start {
        config: config.clone(),
        state_dim: learner.sac.state_dim(),
        pixel_encoder: learner.pixel_encoder.clone(),
        progress: progress.clone(),
        env_steps: run.progress.env_steps,
        receipts: run.receipts.clone(),
        queue: sender,
        committed: commits,
        policies,
        pacing: Pacing::of(&config, learner, learner_steps.clone()),
        upload,
        run_id,
    };
    let (local_addr, tls) = (bound.local_addr(), bound.tls());
    let server = grpc::server::start(bound, grpc::Timing::default(), start, committed.clone())?;
    observer.on_message(&format!(
        "serving actors on {local_addr} ({}); waiting for episodes",
        if tls { "TLS" } else { "plaintext, token only" }
    ));
    let learner = LearnerLoop::new(run, learner, observer, publish).reporting_commits(committed);
    let finished = std::sync::atomic::AtomicBool::new(false);
    let stopped = std::thread::scope(|scope| {
        // On Ctrl-C the server stops taking episodes, so the learner loop drains and returns.
        scope.spawn(|| {
            while !should_stop() && !finished.load(std::sync::atomic::Ordering::SeqCst) {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            if should_stop() {
                server.close_queue();
            }
        });
        let served = learner.serve(receiver, &learner_steps, should_stop);
        finished.store(true, std::sync::atomic::Ordering::SeqCst);
        served
    })?;
    Ok((stopped, server))
}

impl Pacing {
    /// Paces simulated actors to `learner_steps_per_env_step` (with `param_sync_interval` env
    /// steps of slack) against `learner_steps`, which the learner loop advances.
    fn of(config: &Config, learner: &Learner, learner_steps: Arc<AtomicU64>) -> Self {
        Pacing {
            learner_steps,
            start_learner_steps: learner.steps,
            collected_before: learner.online.len() as u64,
            training_starts: config.training.training_starts as u64,
            env_steps_per_learner_step: 1.0
                / config.training.learner_steps_per_env_step.max(1) as f64,
            slack: config.training.param_sync_interval,
        }
    }
}

/// Where actor `actor` starts: its episode count, its share of the random warm-up, and the
/// learner's device and encoder.
fn actor_start(run: &Run, learner: &Learner, actor: u32) -> ActorStart {
    let actors = run.config.training.actors.max(1);
    ActorStart {
        device: learner.sac.inner_device().clone(),
        warmup: run
            .config
            .training
            .training_starts
            .saturating_sub(learner.online.len())
            .div_ceil(actors),
        actor,
        episodes: run.receipts.get(&actor).copied().unwrap_or(0),
        pixel_encoder: learner.pixel_encoder.clone(),
    }
}

/// A final evaluation on the test seeds; `None` when Ctrl-C interrupted it (the training is
/// complete and saved; the report then says the run was stopped and carries no evaluation).
fn final_test(
    config: &Config,
    snapshot: &PolicySnapshot,
    should_stop: &dyn Fn() -> bool,
) -> Result<Option<EvalReport>, TrainError> {
    interruptible(evaluate(
        config,
        snapshot,
        config.training.final_eval_episodes,
        EvalSeeds::Test,
        EvalOutputs::default(),
        evaluation::Watcher::Nobody,
        should_stop,
    ))
}

/// An evaluation's report, `None` where a stop (Ctrl-C, or the run ending) interrupted it.
fn interruptible(
    evaluated: Result<EvalReport, EvalError>,
) -> Result<Option<EvalReport>, TrainError> {
    match evaluated {
        Ok(report) => Ok(Some(report)),
        Err(EvalError::Rollout(RolloutError::Interrupted)) => Ok(None),
        Err(error) => Err(error.into()),
    }
}
