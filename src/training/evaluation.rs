//! Evaluation: the policy's mean action alone (no exploration, no operator) on held-out seeds,
//! for `pact eval`, the periodic learning-curve points and the final report of `pact train`;
//! or, for `pact eval --operator person`, watched by a person in real time, who judges each
//! episode and may take over (an episode with a takeover is no success of the policy's).
//!
//! Optional outputs: the episodes as a recording (with camera frames when cameras are on) and
//! one camera's view as a GIF.

use std::sync::Arc;

use serde::Serialize;

use crate::camera::CameraName;
use crate::classifier::agreement::Agreement;
use crate::config::Config;
use crate::env::EnvError;
use crate::recording::video::GifWriter;
use crate::recording::{RecordingError, RecordingWriter};
use crate::rollout::{RolloutError, run_episode};
use crate::rollout::{confirmation_seed, eval_seed, validation_seed};
use crate::training::actor::{ActionMode, SacPolicy};
use crate::training::learner::PolicySnapshot;
use crate::vision::observation::PixelEnv;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("--video needs the env's cameras: {0}")]
    Cameras(EnvError),
}

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    /// Episodes the policy succeeded in alone.
    pub successes: usize,
    /// Episodes a supervising person took over in (0 unsupervised).
    #[serde(default)]
    pub taken_over: usize,
    pub success_rate: f64,
    pub mean_length: f64,
    pub mean_success_length: f64,
    /// Where a success classifier judged the episodes (`successes` are its): the episodes the
    /// policy succeeded in alone by the task's rule, and the two judges' disagreements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule_successes: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub classifier: Option<Agreement>,
}

impl EvalReport {
    /// Where a success classifier judged the episodes: the task's rule's success rate.
    pub fn rule_success_rate(&self) -> Option<f64> {
        self.rule_successes.map(|n| n as f64 / self.episodes.max(1) as f64)
    }
}

/// Which held-out seeds an evaluation runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalSeeds {
    /// The periodic evaluations during training, which choose the best checkpoint.
    Validation,
    /// The best checkpoint against the final one at the end of training, on seeds the
    /// periodic evaluations that chose it never drew.
    Confirmation,
    /// The final evaluation and `pact eval`: never used to choose anything.
    Test,
}

impl EvalSeeds {
    pub fn seed(self, master: u64, index: u64) -> u64 {
        match self {
            EvalSeeds::Validation => validation_seed(master, index),
            EvalSeeds::Confirmation => confirmation_seed(master, index),
            EvalSeeds::Test => eval_seed(master, index),
        }
    }
}

/// Where an evaluation writes besides its report.
#[derive(Default)]
pub struct EvalOutputs<'a> {
    /// Every episode, steps and summaries (and camera frames when cameras are on).
    pub record: Option<&'a mut RecordingWriter>,
    /// This camera's frames, every step of every episode.
    pub video: Option<(&'a mut GifWriter, CameraName)>,
}

/// The cameras an evaluation attaches: the config's, plus the video's if it is not among them;
/// none when nothing would keep their frames.
fn cameras_wanted(config: &Config, outputs: &EvalOutputs) -> Vec<CameraName> {
    let recorded = outputs.record.is_some() && config.vision.record_frames_every_steps > 0;
    let mut cameras = if recorded { config.vision.cameras.clone() } else { Vec::new() };
    if let Some((_, camera)) = &outputs.video
        && !cameras.contains(camera)
    {
        cameras.push(*camera);
    }
    cameras
}

/// Who watches an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watcher {
    /// Nobody: the task's rule judges (the training's evaluations, `pact eval`).
    Nobody,
    /// A person in their session (`config`'s device): real time, their marks ending episodes,
    /// their takeovers recorded.
    Person,
}

/// Runs `episodes` evaluation episodes of the snapshot's mean action.
///
/// Cameras: attached for a video (an env without them is an error) or for a recording that
/// keeps frames (an env without them records the steps only, with a warning).
pub fn evaluate(
    config: &Config,
    snapshot: &PolicySnapshot,
    episodes: usize,
    seeds: EvalSeeds,
    mut outputs: EvalOutputs<'_>,
    watcher: Watcher,
    should_stop: &dyn Fn() -> bool,
) -> Result<EvalReport, EvalError> {
    let (env, mut operator) = match watcher {
        Watcher::Nobody => (crate::world::make_env(config)?.0, None),
        Watcher::Person => {
            let mut config = config.clone();
            config.operator.profile = crate::task::operator::OperatorProfile::Person;
            let (env, operator) =
                crate::world::make_supervised(&config, crate::teleop::scripted::Mode::Supervise)?;
            (env, Some(operator))
        }
    };
    // A pixel policy sees what it was trained on: its encoder's cameras and features.
    let mut env = PixelEnv::wrap(env, snapshot.pixel_encoder.as_ref())?;
    let cameras = cameras_wanted(config, &outputs);
    if !cameras.is_empty() {
        match env.attach_cameras(&cameras, config.vision.image_size_px) {
            Ok(()) => {}
            Err(e) if outputs.video.is_some() => return Err(EvalError::Cameras(e)),
            Err(e) => tracing::warn!("recording the evaluation without camera frames: {e}"),
        }
    }
    if let Some(writer) = outputs.record.as_deref_mut() {
        writer.set_scene(env.body_shapes())?;
    }
    let mut policy =
        SacPolicy::new(Arc::new(snapshot.clone()), snapshot.device.clone(), ActionMode::Mean);
    let (mut successes, mut steps, mut success_steps) = (0usize, 0usize, 0usize);
    let mut taken_over = 0;
    let (mut rule_successes, mut agreement) = (None::<usize>, None::<Agreement>);
    for index in 0..episodes {
        let episode = run_episode(
            env.as_mut(),
            Some(&mut policy),
            match operator.as_mut() {
                Some(operator) => Some(operator.as_mut()),
                None => None,
            },
            index as u64,
            seeds.seed(config.seed, index as u64),
            should_stop,
        )?;
        steps += episode.steps.len();
        taken_over += usize::from(episode.summary.takeovers > 0);
        if episode.summary.success && episode.summary.takeovers == 0 {
            successes += 1;
            success_steps += episode.steps.len();
        }
        if let Some(rule) = episode.summary.rule_success {
            *rule_successes.get_or_insert(0) += usize::from(rule && episode.summary.takeovers == 0);
            agreement.get_or_insert_with(Agreement::default).record(&episode.summary);
        }
        if let Some(writer) = outputs.record.as_deref_mut() {
            writer.write_episode(&episode.steps, &episode.summary)?;
        }
        if let Some((video, camera)) = outputs.video.as_mut() {
            let horizon = env.spec().horizon_steps;
            for step in &episode.steps {
                if let Some((_, frame)) = step.frames.iter().find(|(c, _)| c == camera) {
                    let caption = format!("{}/{horizon}", step.step + 1);
                    video.push(frame, &caption)?;
                }
            }
            let outcome = match episode.summary.success {
                true => format!("{index}: success"),
                false => format!("{index}: failure"),
            };
            video.end_episode(&outcome)?;
        }
    }
    Ok(EvalReport {
        episodes,
        successes,
        taken_over,
        success_rate: successes as f64 / episodes.max(1) as f64,
        mean_length: steps as f64 / episodes.max(1) as f64,
        mean_success_length: success_steps as f64 / successes.max(1) as f64,
        rule_successes,
        classifier: agreement,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Env;

    #[test]
    fn cameras_attach_only_for_what_keeps_frames() {
        let mut config = Config::default();
        let dir = tempfile::tempdir().unwrap();
        let header = crate::recording::RunHeader::new(
            "eval",
            config.to_toml(),
            crate::world::sim::SimEnv::new(&config).unwrap().spec(),
        );
        let mut writer =
            RecordingWriter::create(&dir.path().join("e.mcap"), &header, false).unwrap();
        let mut gif = GifWriter::create(&dir.path().join("e.gif"), 10.0, false).unwrap();
        assert!(cameras_wanted(&config, &EvalOutputs::default()).is_empty());
        assert_eq!(
            cameras_wanted(&config, &EvalOutputs { record: Some(&mut writer), video: None }),
            CameraName::ALL
        );
        config.vision.record_frames_every_steps = 0;
        assert!(
            cameras_wanted(&config, &EvalOutputs { record: Some(&mut writer), video: None })
                .is_empty()
        );
        let outputs =
            EvalOutputs { record: Some(&mut writer), video: Some((&mut gif, CameraName::Side)) };
        assert_eq!(cameras_wanted(&config, &outputs), [CameraName::Side]);
        config.vision.record_frames_every_steps = 1;
        config.vision.cameras = vec![CameraName::Wrist];
        assert_eq!(cameras_wanted(&config, &outputs), [CameraName::Wrist, CameraName::Side]);
    }
}
