//! Recording demonstrations with the operator: shared by `pact demo` and by `pact train` when it
//! is given no demo file.

use std::path::Path;

use crate::config::Config;
use crate::env::{Env, Frames};
use crate::recording::{Episode, RecordingError, RecordingWriter, RunHeader};
use crate::rollout::policy::{Policy, RandomPolicy};
use crate::rollout::{RolloutError, derive_seed, run_episode};
use crate::task::TaskName;
use crate::teleop::scripted::Mode;
use crate::vision::VisionConfig;
use crate::world::make_operator;
use crate::world::sim::SimEnv;

/// Demonstration attempt `index` of a run with master seed `master` resets with this seed.
pub fn demo_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, 0xDE30), index)
}

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Rollout(#[from] RolloutError),
}

/// What a recording session produced. The file is always finished (readable without
/// recovery), also when `interrupted`.
pub struct Demonstrations {
    pub episodes: Vec<Episode>,
    pub attempts: usize,
    pub interrupted: bool,
}

/// Records successful demonstrations of `config.task` into `path` until there are `wanted`, at
/// most `max_attempts` attempts; `on_attempt(attempt, seed, episode)` sees every attempt.
pub fn record(
    config: &Config,
    path: &Path,
    overwrite: bool,
    wanted: usize,
    max_attempts: usize,
    on_attempt: &mut dyn FnMut(usize, u64, &Episode),
    should_stop: &dyn Fn() -> bool,
) -> Result<Demonstrations, DemoError> {
    let (env, operator) = crate::world::make_supervised(config, Mode::Demonstrate)?;
    record_in(config, env, operator, path, overwrite, wanted, max_attempts, on_attempt, should_stop)
}

/// [`record`] in an env and with an operator made beforehand from `config` (an env wrapped
/// for what the recording is for).
#[allow(clippy::too_many_arguments)]
pub fn record_in(
    config: &Config,
    mut env: Box<dyn Env>,
    mut operator: Box<dyn crate::teleop::InterventionSource>,
    path: &Path,
    overwrite: bool,
    wanted: usize,
    max_attempts: usize,
    on_attempt: &mut dyn FnMut(usize, u64, &Episode),
    should_stop: &dyn Fn() -> bool,
) -> Result<Demonstrations, DemoError> {
    if config.vision.observations == crate::vision::ObservationMode::Pixels {
        // Pixel models learn from what the cameras saw: the episodes keep the frames (and
        // the recording their JPEGs).
        env.attach_cameras(&config.vision.cameras, config.vision.image_size_px)?;
    }
    let mut writer = writer_for(config, env.as_ref(), "demo", path, overwrite)?;
    let mut out = Demonstrations { episodes: Vec::new(), attempts: 0, interrupted: false };
    while out.episodes.len() < wanted && out.attempts < max_attempts {
        let seed = demo_seed(config.seed, out.attempts as u64);
        match run_episode(
            env.as_mut(),
            None,
            Some(operator.as_mut()),
            out.episodes.len() as u64,
            seed,
            should_stop,
        ) {
            Ok(episode) => {
                out.attempts += 1;
                on_attempt(out.attempts, seed, &episode);
                if episode.summary.success {
                    writer.write_episode(&episode.steps, &episode.summary)?;
                    out.episodes.push(episode);
                }
            }
            Err(RolloutError::Interrupted) => {
                out.interrupted = true;
                break;
            }
            Err(error) => {
                writer.finish()?;
                return Err(error.into());
            }
        }
    }
    writer.finish()?;
    Ok(out)
}

/// A recording of `env`'s episodes made by `command`, with its frames and scene.
fn writer_for(
    config: &Config,
    env: &dyn Env,
    command: &str,
    path: &Path,
    overwrite: bool,
) -> Result<RecordingWriter, DemoError> {
    let mut writer = RecordingWriter::create(
        path,
        &RunHeader::new(command, config.to_toml(), env.spec()),
        overwrite,
    )?
    .with_frames(config.vision.frame_recording());
    writer.set_scene(env.body_shapes())?;
    Ok(writer)
}

/// The seed of rollout `index` of [`record_rollouts`]: a stream apart from the demonstrations'.
fn rollout_seed(master: u64, index: u64) -> u64 {
    derive_seed(derive_seed(master, 0x5011_0775), index)
}

/// Records `episodes` rollouts of a uniformly random policy alone in `env`, every one kept,
/// into `path`: the states a learning policy visits and a demonstration never shows (the
/// gripper closed on nothing, the arm wandering).
pub fn record_rollouts(
    config: &Config,
    mut env: Box<dyn Env>,
    path: &Path,
    overwrite: bool,
    episodes: usize,
    should_stop: &dyn Fn() -> bool,
) -> Result<Demonstrations, DemoError> {
    env.attach_cameras(&config.vision.cameras, config.vision.image_size_px)?;
    let mut writer = writer_for(config, env.as_ref(), "rollouts", path, overwrite)?;
    let mut out = Demonstrations { episodes: Vec::new(), attempts: 0, interrupted: false };
    let mut policy = RandomPolicy::new();
    for index in 0..episodes {
        let seed = rollout_seed(config.seed, index as u64);
        match run_episode(env.as_mut(), Some(&mut policy), None, index as u64, seed, should_stop) {
            Ok(episode) => {
                out.attempts += 1;
                writer.write_episode(&episode.steps, &episode.summary)?;
                out.episodes.push(episode);
            }
            Err(RolloutError::Interrupted) => {
                out.interrupted = true;
                break;
            }
            Err(error) => {
                writer.finish()?;
                return Err(error.into());
            }
        }
    }
    writer.finish()?;
    Ok(out)
}

/// `vision::pretrain`'s filming ([`crate::vision::pretrain::Film`]): every step's frames (the
/// first observation's and each step's) of `task`'s demonstrations and random-policy rollouts
/// under the scripted operator, in simulation.
pub fn film(
    task: TaskName,
    vision: &VisionConfig,
    seed: u64,
    should_stop: &dyn Fn() -> bool,
) -> Result<Vec<Frames>, String> {
    let env_error = |e: &dyn std::fmt::Display| e.to_string();
    let mut config = Config::for_task(task).map_err(|e| env_error(&e))?;
    config.vision.cameras = vision.cameras.clone();
    config.vision.image_size_px = vision.image_size_px;
    let pretrain = &vision.pretrain;
    let mut frames = Vec::new();
    for (mode, episodes) in [
        (Mode::Demonstrate, pretrain.demos_per_task),
        (Mode::Supervise, pretrain.rollouts_per_task),
    ] {
        let (mut env, expert) = SimEnv::with_expert(&config).map_err(|e| env_error(&e))?;
        env.attach_cameras(&vision.cameras, vision.image_size_px).map_err(|e| env_error(&e))?;
        let mut operator = make_operator(&config, expert, mode);
        let mut policy = RandomPolicy::new();
        for episode in 0..episodes {
            let episode_seed =
                derive_seed(seed, (mode == Mode::Supervise) as u64 * 1_000_000 + episode as u64);
            let policy = (mode == Mode::Supervise).then_some(&mut policy as &mut dyn Policy);
            let recorded = run_episode(
                &mut env,
                policy,
                Some(operator.as_mut()),
                episode as u64,
                episode_seed,
                should_stop,
            )
            .map_err(|e| env_error(&e))?;
            frames.extend(recorded.steps.iter().map(|s| s.frames.clone()));
            if let Some(last) = recorded.steps.last() {
                frames.push(last.next_frames.clone());
            }
        }
    }
    Ok(frames)
}
