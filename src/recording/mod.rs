//! Episode recordings in MCAP: demonstrations, rollouts, and later training logs.
//!
//! A file holds JSON channels (JSON Schema encoding, so Foxglove and the official MCAP
//! readers open them without our code):
//! - `/pact/run`: one [`RunHeader`] first: task, command, env spec and the resolved config;
//! - `/pact/step`: one [`StepRecord`] per env step;
//! - `/pact/episode`: one [`EpisodeSummary`] after the steps of each episode;
//! - `/pact/metrics`: training metrics (learner updates, rolling rates), when a run logs them;
//! - `/pact/camera/<name>`: `foxglove.CompressedImage` JPEG frames, when the env has cameras
//!   attached ([`images`]).
//!
//! `pact eval --video` writes one camera's frames as a GIF beside ([`video`]).
//!
//! Invariant: an episode is written whole (its steps, then its summary) and the chunk is closed
//! and flushed before `write_episode` returns. A crash therefore loses at most the episode in
//! progress, and the reader recovers every complete episode from a truncated file.

pub mod foxglove;
pub mod images;
mod reader;
mod schema;
pub mod video;
mod writer;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use reader::{
    Episode, Recording, Truncation, read, read_all, read_all_with_frames, read_with_every_frame,
    read_with_frames,
};
pub use writer::RecordingWriter;

use crate::teleop::TakeoverReason;

/// Creates `path` and its folder, refusing to replace an existing file unless `overwrite`.
fn create_file(path: &std::path::Path, overwrite: bool) -> Result<std::fs::File, RecordingError> {
    if path.exists() && !overwrite {
        return Err(RecordingError::Exists { path: path.to_path_buf() });
    }
    let io_error = |source| RecordingError::Io { path: path.to_path_buf(), source };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io_error)?;
    }
    std::fs::File::create(path).map_err(io_error)
}

pub const RUN_TOPIC: &str = "/pact/run";
pub const STEP_TOPIC: &str = "/pact/step";
pub const EPISODE_TOPIC: &str = "/pact/episode";
pub const METRICS_TOPIC: &str = "/pact/metrics";

/// Written once, first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    pub pact_version: String,
    /// The command that produced the file (`demo`, `rollout`, ...).
    pub command: String,
    pub task: String,
    pub control_hz: f64,
    /// Names of the state vector entries, in order.
    pub state_names: Vec<String>,
    pub action_dim: usize,
    /// The resolved configuration, as TOML.
    pub config_toml: String,
}

impl RunHeader {
    /// The header for a file written by `command` with this resolved config (as TOML) on an
    /// env with this spec.
    pub fn new(command: &str, config_toml: String, spec: &crate::env::EnvSpec) -> Self {
        Self {
            pact_version: env!("CARGO_PKG_VERSION").to_string(),
            command: command.to_string(),
            task: spec.task.to_string(),
            control_hz: spec.control_hz,
            state_names: spec.state_names.clone(),
            action_dim: spec.action_dim,
            config_toml,
        }
    }
}

/// A pose in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    pub position_m: [f64; 3],
    /// (w, x, y, z), w >= 0.
    pub quaternion_wxyz: [f64; 4],
}

impl PoseRecord {
    pub fn isometry(&self) -> nalgebra::Isometry3<f64> {
        crate::env::bodies::pose(self.position_m, self.quaternion_wxyz)
    }
}

impl From<&nalgebra::Isometry3<f64>> for PoseRecord {
    fn from(pose: &nalgebra::Isometry3<f64>) -> Self {
        let p = pose.translation.vector;
        let q = pose.rotation.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        Self { position_m: [p.x, p.y, p.z], quaternion_wxyz: [s * q.w, s * q.i, s * q.j, s * q.k] }
    }
}

/// One env step: the transition (s, a, r, s') plus what the learner and PACT need later.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub episode: u64,
    /// Step index t within the episode, from 0.
    pub step: u32,
    /// State vector s_t (names in the run header).
    pub state: Vec<f32>,
    /// Proprioceptive q_t (joints, gripper width) for the progress model.
    pub proprio: Vec<f32>,
    /// What the policy proposed at s_t; absent in demonstrations (no policy ran).
    pub policy_action: Option<Vec<f64>>,
    /// What the arm executed: the operator's action when intervening, else the policy's.
    pub executed_action: Vec<f64>,
    /// The operator was in control at this step.
    pub intervention: bool,
    /// First step of a continuous takeover (the intervention point t_h).
    pub takeover_start: bool,
    pub takeover_reason: Option<TakeoverReason>,
    /// On a takeover's first step: the step at which the deviation the (scripted) operator
    /// reacted to began, the ground truth the detected segment is scored against. Absent for
    /// a person's takeover, a needless one, and in older recordings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deviation_onset_step: Option<u32>,
    pub reward: f64,
    /// Ended by success.
    pub terminated: bool,
    /// Ended by the horizon.
    pub truncated: bool,
    pub next_state: Vec<f32>,
    pub next_proprio: Vec<f32>,
    /// TCP pose at s_t.
    pub tcp_in_base: PoseRecord,
    /// Contact force on the held object at s_t (N).
    pub contact_force_n: f64,
    /// The TCP target was clipped to the workspace on this step.
    pub workspace_clipped: bool,
    /// The executed gripper command changed the gripper's state (close while open, open while
    /// closed): the steps HIL-SERL's grasp penalty falls on. Absent in older recordings.
    #[serde(default)]
    pub gripper_toggled: bool,
    /// The gripper's commanded state at s_t (true = closed). Absent (false) in older
    /// recordings.
    #[serde(default)]
    pub gripper_closed: bool,
    /// The camera frames at s_t, when cameras are attached. Not in the step message: the
    /// writer puts them on their own `foxglove.CompressedImage` channels.
    #[serde(skip)]
    pub frames: crate::env::Frames,
    /// The frames at s_{t+1} (the next step's `frames`; for the last step, those of the
    /// observation the episode ended on), so a pixel state s_{t+1} can be encoded. Not recorded.
    #[serde(skip)]
    pub next_frames: crate::env::Frames,
    /// Every body's pose in the world frame at s_t (the env's `body_poses_in_world`), for the
    /// recording's 3D channels ([`foxglove`]). Not in the step message.
    #[serde(skip)]
    pub body_poses_in_world: Option<crate::env::bodies::BodyPoses>,
}

#[cfg(test)]
impl StepRecord {
    /// Step `step` of `episode` at `state` (and staying there): no action, reward, flag or
    /// contact; the rest for a test to set.
    pub(crate) fn still(episode: u64, step: u32, state: Vec<f32>) -> Self {
        Self {
            episode,
            step,
            next_state: state.clone(),
            state,
            proprio: vec![0.0; crate::env::PROPRIO_DIM],
            policy_action: None,
            executed_action: vec![0.0; crate::env::ACTION_DIM],
            intervention: false,
            takeover_start: false,
            takeover_reason: None,
            deviation_onset_step: None,
            reward: 0.0,
            terminated: false,
            truncated: false,
            next_proprio: vec![0.0; crate::env::PROPRIO_DIM],
            tcp_in_base: PoseRecord { position_m: [0.0; 3], quaternion_wxyz: [1.0, 0.0, 0.0, 0.0] },
            contact_force_n: 0.0,
            workspace_clipped: false,
            gripper_toggled: false,
            gripper_closed: false,
            frames: Default::default(),
            next_frames: Default::default(),
            body_poses_in_world: None,
        }
    }
}

/// Sets each step's `next_frames` to the next step's `frames` (shared, not copied), and the
/// last step's to its own: what an episode read back without its live env (from a recording,
/// or from the actor link) knows of s_{t+1}'s frames where the frame after the end is not kept
/// (the recording reader then puts the one it has in place).
pub(crate) fn link_next_frames(steps: &mut [StepRecord]) {
    for t in 0..steps.len() {
        steps[t].next_frames = steps.get(t + 1).unwrap_or(&steps[t]).frames.clone();
    }
}

/// How an episode was driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeMode {
    /// The operator drove every step (no policy).
    Demonstration,
    /// A policy drove, an operator watched and could take over.
    Supervised,
    /// A policy drove alone (evaluation).
    Autonomous,
}

impl std::fmt::Display for EpisodeMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EpisodeMode::Demonstration => "demonstration",
            EpisodeMode::Supervised => "supervised",
            EpisodeMode::Autonomous => "autonomous",
        })
    }
}

/// A u64 as a JSON string, read from a string or a number.
mod seed_as_string {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(seed: &u64, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(seed)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<u64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Seed {
            Number(u64),
            Text(String),
        }
        match Seed::deserialize(deserializer)? {
            Seed::Number(n) => Ok(n),
            Seed::Text(s) => s.parse().map_err(|_| {
                serde::de::Error::custom(format!("seed {s:?} is not a 64-bit unsigned integer"))
            }),
        }
    }
}

/// Written after the steps of each episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub episode: u64,
    /// The env reset seed. Written as a string: seeds use all 64 bits, and JSON readers that
    /// hold numbers as doubles (JavaScript, Foxglove, pandas) would round them; recordings
    /// that wrote it as a number still read.
    #[serde(with = "seed_as_string")]
    pub seed: u64,
    pub mode: EpisodeMode,
    pub steps: u32,
    pub success: bool,
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// Number of separate takeovers (intervention points t_h).
    pub takeovers: u32,
    /// Steps under operator control in supervised episodes.
    pub intervention_steps: u32,
    /// What the reset randomised (object and start poses).
    pub reset: serde_json::Value,
    /// Where a success classifier judged the episode (`success` is its judgement): whether
    /// the env's own judge (the task's rule in simulation) saw a success at any step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule_success: Option<bool>,
}

/// Errors reading or writing a recording. Every one names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot access {path}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path} already exists; pass --force to overwrite it or choose another --out")]
    Exists { path: PathBuf },
    #[error("{path} is not an MCAP file (bad magic bytes at the start)")]
    NotMcap { path: PathBuf },
    #[error(
        "{path} is truncated ({file_bytes} bytes, no MCAP footer): the recording did not finish \
         (crash or kill?). {complete_episodes} complete episodes are recoverable; \
         read it with `pact inspect --recover`"
    )]
    Truncated { path: PathBuf, file_bytes: u64, complete_episodes: usize },
    #[error("{path} is corrupt: {detail}")]
    Corrupt { path: PathBuf, detail: String },
    #[error("{path}: cannot write MCAP: {detail}")]
    Write { path: PathBuf, detail: String },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_is_written_as_a_string_and_read_from_either_form() {
        let summary = EpisodeSummary {
            episode: 3,
            seed: u64::MAX - 1,
            mode: EpisodeMode::Supervised,
            steps: 10,
            success: true,
            episode_return: 1.0,
            takeovers: 1,
            intervention_steps: 4,
            reset: serde_json::Value::Null,
            rule_success: None,
        };
        let json = serde_json::to_value(&summary).unwrap();
        assert_eq!(json["seed"], serde_json::json!("18446744073709551614"));
        assert_eq!(serde_json::from_value::<EpisodeSummary>(json.clone()).unwrap(), summary);
        let mut old = json;
        old["seed"] = serde_json::json!(42u64);
        assert_eq!(serde_json::from_value::<EpisodeSummary>(old.clone()).unwrap().seed, 42);
        old["seed"] = serde_json::json!("-1");
        assert!(
            serde_json::from_value::<EpisodeSummary>(old)
                .unwrap_err()
                .to_string()
                .contains("not a 64-bit unsigned integer")
        );
    }
}
