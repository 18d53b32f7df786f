//! Recording demonstrations with the operator: shared by `pact demo` and by `pact train` when it
//! is given no demo file.

use std::path::Path;

use crate::config::Config;
use crate::recording::{Episode, RecordingError, RecordingWriter, RunHeader};
use crate::rollout::{RolloutError, derive_seed, run_episode};
use crate::teleop::scripted::Mode;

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
    let (mut env, expert) = crate::robot::make_env(config)?;
    if config.vision.observations == crate::vision::ObservationMode::Pixels {
        // Pixel models learn from what the cameras saw: the episodes keep the frames (and
        // the recording their JPEGs).
        env.attach_cameras(&config.vision.cameras, config.vision.image_size_px)?;
    }
    let mut operator = crate::robot::make_operator(config, expert, Mode::Demonstrate)?;
    let mut writer = RecordingWriter::create(path, &RunHeader::new("demo", config, env.spec()), overwrite)?.with_frames(config.vision.frame_recording());
    writer.set_scene(env.body_shapes())?;
    let mut out = Demonstrations { episodes: Vec::new(), attempts: 0, interrupted: false };
    while out.episodes.len() < wanted && out.attempts < max_attempts {
        let seed = demo_seed(config.seed, out.attempts as u64);
        match run_episode(env.as_mut(), None, Some(operator.as_mut()), out.episodes.len() as u64, seed, should_stop) {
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
