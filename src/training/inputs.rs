//! What a run trains from, made or found before its first env step: the demonstrations
//! (recorded now with the operator, or read), the frozen pixel encoder of a pixel run, and the
//! progress model f_psi (trained on the demonstrations, or loaded).

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::config::Config;
use crate::pact::progress::{ProgressError, ProgressModel};
use crate::recording::{self, Episode};
use crate::rollout::derive_seed;
use crate::training::demos;
use crate::vision::keypoints::KeypointError;
use crate::vision::observation::{ENCODER_FILE, PixelEncoder};
use crate::vision::{ObservationMode, PolicyFeatures, pretrain};

use super::{TrainError, TrainObserver, TrainSettings, io_error};

/// Why the demonstrations a run was given cannot train it.
#[derive(Debug, thiserror::Error)]
pub enum DemoInputError {
    #[error("--demos {path}: it holds `{holds}` episodes, this run trains `{trains}`")]
    OtherTask { path: PathBuf, holds: String, trains: crate::task::TaskName },
    #[error("{path}: no successful demonstration episode in it")]
    NoSuccess { path: PathBuf },
}

/// What a run was preparing when it was stopped, and what of it was kept.
#[derive(Debug)]
pub enum Preparing {
    Demonstrations { kept: usize, wanted: usize, partial: PathBuf },
    Keypoints { camera: &'static str, step: usize },
    ProgressModel { step: usize, of: usize },
}

impl std::fmt::Display for Preparing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Demonstrations { kept, wanted, partial } => write!(
                f,
                "while recording demonstrations: {kept} of {wanted} kept in {} (not used; the run starts over when run again)",
                partial.display()
            ),
            Self::Keypoints { camera, step } => write!(
                f,
                "while pretraining the {camera} camera's keypoints (step {step}); nothing was cached"
            ),
            Self::ProgressModel { step, of } => write!(
                f,
                "while fitting the progress model (step {step} of {of}); the demonstrations are kept in the run directory"
            ),
        }
    }
}

/// Demonstration episodes and the file they are in: read from a recording, or recorded now
/// with the operator into `run_dir/demos.mcap`.
pub(super) fn demonstrations(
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
                return Err(DemoInputError::OtherTask {
                    path: path.to_path_buf(),
                    holds: recording.header.task,
                    trains: config.task,
                }
                .into());
            }
            recording.episodes.into_iter().filter(|e| e.summary.success).collect()
        }
        None => {
            if path.exists() {
                observer
                    .on_message(&format!("using the demonstrations already in {}", path.display()));
                recording::read(&path, false)?.episodes
            } else {
                record_demos(config, &path, observer, should_stop)?
            }
        }
    };
    if episodes.is_empty() {
        return Err(DemoInputError::NoSuccess { path }.into());
    }
    let transitions: usize = episodes.iter().map(|e| e.steps.len()).sum();
    observer.on_message(&format!(
        "{}, {} in the demo buffer",
        crate::util::plural::count(episodes.len(), "demonstration"),
        crate::util::plural::count(transitions, "transition")
    ));
    Ok((episodes, path))
}

/// The progress model and its directory: the one given, else the run's own
/// (`run_dir/progress`), else trained now on the demonstrations and saved there.
pub(super) fn progress_model(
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
        let pixels = settings.config.vision.observations == ObservationMode::Pixels;
        model.check_fits(&dir, settings.config.task, pixels)?;
        return Ok((model, dir));
    }
    if given.is_some() {
        return Err(ProgressError::File {
            path: dir,
            detail: "no progress_model.json / progress_model.bpk here".into(),
        }
        .into());
    }
    let config = &settings.config;
    let episodes: Vec<&[recording::StepRecord]> =
        demos.iter().map(|e| e.steps.as_slice()).collect();
    let (progress, gamma, seed) =
        (&config.pact.progress, config.sac.gamma, derive_seed(config.seed, 0x9A06));
    let fitted = match config.vision.observations {
        // Eq. 2 as the paper: ResNet-18 residuals of both cameras and proprioception.
        ObservationMode::Pixels => ProgressModel::train_on_frames(
            &episodes,
            &config.vision.progress_backbone(),
            progress,
            gamma,
            seed,
            &settings.device,
            should_stop,
        ),
        ObservationMode::State => ProgressModel::train_until(
            &episodes,
            progress,
            gamma,
            seed,
            &settings.device,
            should_stop,
        ),
    };
    let model = fitted.map_err(|error| match error {
        ProgressError::Interrupted { step } => {
            TrainError::InterruptedBeforeTraining(Preparing::ProgressModel {
                step,
                of: config.pact.progress.train_steps,
            })
        }
        error => error.into(),
    })?;
    let mut model = model;
    model.meta.task = Some(config.task);
    model.save(&own)?;
    let r = &model.meta.report;
    observer.on_message(&format!(
        "progress model trained on {} ({}): loss {:.4} -> {:.4} -> {}",
        crate::util::plural::count(r.episodes, "demo"),
        crate::util::plural::count(r.transitions, "step"),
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
pub(super) fn pixel_encoder(
    settings: &TrainSettings,
    demos: &mut [Episode],
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<PixelEncoder, TrainError> {
    let vision = &settings.config.vision;
    let path = settings.run_dir.join(ENCODER_FILE);
    if path.is_file() {
        observer.on_message(&format!("pixel encoder: {}", path.display()));
        return Ok(PixelEncoder::load(&path)?);
    }
    let started = Instant::now();
    let encoder = match vision.policy_features {
        PolicyFeatures::Keypoints => {
            let pretrained = pretrain::cached_or_pretrain(
                vision,
                &settings.device,
                &mut |task, vision, seed| {
                    crate::training::demos::film(task, vision, seed, should_stop)
                },
                &mut |line| observer.on_message(line),
                should_stop,
            )
            .map_err(|error| match error {
                pretrain::PretrainError::Keypoints {
                    cause: KeypointError::Interrupted { step },
                    camera,
                } => TrainError::InterruptedBeforeTraining(Preparing::Keypoints { camera, step }),
                error => error.into(),
            })?;
            let encoder = PixelEncoder::from_pretrained(&pretrained)?;
            encoder.restate_episodes(demos)?;
            encoder
        }
        PolicyFeatures::Components => PixelEncoder::fit_and_restate(
            vision.policy_backbone(),
            &vision.cameras,
            vision.image_size_px,
            vision.policy_components,
            demos,
        )?,
    };
    encoder.save(&path)?;
    observer.on_message(&format!(
        "pixel encoder ready in {:.1} s: {} -> {}",
        started.elapsed().as_secs_f64(),
        encoder.describe(),
        path.display()
    ));
    Ok(encoder)
}

/// Records into `<path stem>.partial.mcap` and renames it to `path` once the recording is
/// finished (all wanted demonstrations, or every attempt made), so an interrupted recording is
/// never taken for a complete one.
fn record_demos(
    config: &Config,
    path: &Path,
    observer: &mut dyn TrainObserver,
    should_stop: &dyn Fn() -> bool,
) -> Result<Vec<Episode>, TrainError> {
    let wanted = config.training.demo_episodes;
    let attempts = config.demo.max_attempts.max(wanted);
    let partial = path.with_extension("partial.mcap");
    let demos =
        demos::record(config, &partial, true, wanted, attempts, &mut |_, _, _| {}, should_stop)?;
    if demos.interrupted {
        return Err(TrainError::InterruptedBeforeTraining(Preparing::Demonstrations {
            kept: demos.episodes.len(),
            wanted,
            partial,
        }));
    }
    std::fs::rename(&partial, path).map_err(io_error(path))?;
    observer.on_message(&format!(
        "recorded {} in {} -> {}",
        crate::util::plural::count(demos.episodes.len(), "demonstration"),
        crate::util::plural::count(demos.attempts, "attempt"),
        path.display()
    ));
    Ok(demos.episodes)
}
