//! A recording as a `LeRobotDataset` in LeRobot's on-disk format v3.0 (lerobot 0.4), which
//! LeRobot's policies, its HIL-SERL replay buffer and the Hugging Face Hub read:
//!
//! ```text
//! OUT/
//!   meta/info.json                         fps, features (dtype, shape, names), totals
//!   meta/stats.json                        per-feature statistics ([`super::stats`])
//!   meta/tasks.parquet                     the task's instruction, indexed as pandas wrote it
//!   meta/episodes/chunk-000/file-000.parquet   one row per episode: length, where its frames
//!                                          are, its own statistics (`stats/<feature>/<stat>`)
//!   data/chunk-000/file-NNN.parquet        one row per step, files of about 100 MB
//!   videos/observation.images.<camera>/chunk-000/file-000.mp4   when cameras were recorded
//! ```
//!
//! A row of `data` is one env step t: `observation.state` s_t (the recording's state vector,
//! its names in `info.json`), `action` the executed action a_t, `next.reward` r_t,
//! `next.done` (the episode ends after this step, by success or the horizon), `next.success`,
//! `next.truncated`, and in LeRobot's `complementary_info.*` namespace the intervention flag,
//! the takeover start t_h, the grasp penalty on the steps that toggled the gripper
//! (`discrete_penalty`, HIL-SERL's) and (supervised recordings) the action the policy
//! proposed. An action's last component is the gripper as LeRobot's HIL-SERL encodes it, the
//! index its grasp critic gathers Q-values by: 0 close, 1 stay, 2 open (the grasp critic's
//! own action here too, `rl::transitions::grasp_action`). Episodes
//! are renumbered from 0 in recording order; the recording's own numbers and reset seeds stay in
//! the episode rows (`pact/episode`, `pact/seed`). Camera frames go to one MP4 per camera with
//! the episodes back to back (`--cameras video`, LeRobot's default layout), or into the data
//! rows as PNG images (`--cameras images`, no encoder needed).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::ImageEncoder;
use serde_json::{Value, json};

use super::ExportError;
use super::mp4::{Mp4Writer, VideoCodec};
use super::stats::{ComponentStats, PixelHistogram, vector_json};
use super::table::{Column, Table};
use crate::camera::{CameraName, Frame};
use crate::env::ACTION_DIM;
use crate::env::gripper::GripperCommand;
use crate::recording::{self, Recording, StepRecord, Truncation};
use crate::rl::transitions::grasp_action;

pub const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's defaults: files per chunk folder, and the sizes at which it starts a new file.
const CHUNKS_SIZE: usize = 1000;
const DATA_FILE_SIZE_MB: usize = 100;
const VIDEO_FILE_SIZE_MB: usize = 200;
const ROBOT_TYPE: &str = "galaxea_a1x";
/// Steps whose camera frames are decoded at a time (a long run's frames would not fit).
const STEPS_PER_READ: usize = 2000;

pub const STATE: &str = "observation.state";
pub const ACTION: &str = "action";
pub const REWARD: &str = "next.reward";
pub const DONE: &str = "next.done";
pub const SUCCESS: &str = "next.success";
pub const TRUNCATED: &str = "next.truncated";
pub const INTERVENTION: &str = "complementary_info.is_intervention";
pub const TAKEOVER_START: &str = "complementary_info.takeover_start";
pub const POLICY_ACTION: &str = "complementary_info.policy_action";
pub const DISCRETE_PENALTY: &str = "complementary_info.discrete_penalty";

/// A camera's feature key.
pub fn camera_key(camera: CameraName) -> String {
    format!("observation.images.{}", camera.as_str())
}

/// What happens to recorded camera frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraExport {
    /// One MP4 per camera (LeRobot's `video` features); needs FFmpeg.
    Video(VideoCodec),
    /// PNG images in the data rows (LeRobot's `image` features).
    Images,
    /// Left out.
    Skip,
}

#[derive(Debug, Clone)]
pub struct LeRobotOptions {
    /// The dataset folder to write.
    pub out: PathBuf,
    /// Replace an existing dataset folder at `out`.
    pub overwrite: bool,
    /// Export a truncated recording's complete episodes.
    pub recover: bool,
    pub cameras: CameraExport,
}

#[derive(Debug, Clone)]
pub struct ExportSummary {
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub fps: u32,
    pub cameras: Vec<CameraName>,
    pub data_files: usize,
    /// Set when a truncated recording's complete episodes were exported.
    pub truncation: Option<Truncation>,
    /// Where `--force` moved the earlier export that was at `out`.
    pub replaced: Option<PathBuf>,
}

/// Writes the recording at `recording_path` as a LeRobot dataset at `options.out`.
pub fn export(
    recording_path: &Path,
    options: &LeRobotOptions,
) -> Result<ExportSummary, ExportError> {
    // A training run's directory stands for its episode logs, read as one.
    let logs = crate::training::run_dir::recordings_at(recording_path);
    if logs.is_empty() {
        return Err(ExportError::Unsupported {
            path: recording_path.to_path_buf(),
            detail: "holds no episode log (episodes.mcap)".into(),
        });
    }
    let recording = recording::read_all(&logs, options.recover)?;
    if recording.episodes.is_empty() {
        return Err(ExportError::Empty { path: recording_path.to_path_buf() });
    }
    let fps = whole_fps(recording.header.control_hz).ok_or_else(|| ExportError::Unsupported {
        path: recording_path.to_path_buf(),
        detail: format!(
            "recorded at {} Hz; LeRobot datasets have a whole number of frames per second",
            recording.header.control_hz
        ),
    })?;
    let out = absolute(&options.out)?;
    for log in &logs {
        refuse_input_inside(log, &out)?;
    }
    check_replaceable(&out, options.overwrite)?;
    let staging = staging_path(&out);
    if staging.exists() {
        std::fs::remove_dir_all(&staging)
            .map_err(|source| ExportError::Io { path: staging.clone(), cause: source })?;
    }
    match write_dataset(&recording, &logs, fps, &staging, options) {
        Ok(mut summary) => {
            let io_error = |source| ExportError::Io { path: out.clone(), cause: source };
            // An earlier export is moved aside whole, never deleted.
            if out.exists() {
                let aside = crate::training::run_dir::aside_path(&out, "replaced");
                std::fs::rename(&out, &aside).map_err(io_error)?;
                summary.replaced = Some(aside);
            }
            std::fs::rename(&staging, &out).map_err(io_error)?;
            summary.out = options.out.clone();
            Ok(summary)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// `path` made absolute (without resolving links below what exists), so that `.` or `..` name
/// a folder that has a parent and a name.
fn absolute(path: &Path) -> Result<PathBuf, ExportError> {
    let io_error = |source| ExportError::Io { path: path.to_path_buf(), cause: source };
    if path.exists() {
        return std::fs::canonicalize(path).map_err(io_error);
    }
    let absolute = std::path::absolute(path).map_err(io_error)?;
    match (absolute.parent(), absolute.file_name()) {
        (Some(parent), Some(name)) if parent.exists() => {
            Ok(std::fs::canonicalize(parent).map_err(io_error)?.join(name))
        }
        _ => Ok(absolute),
    }
}

/// An export writes a new folder and may move an old one aside: neither may hold the recording
/// it reads.
fn refuse_input_inside(recording: &Path, out: &Path) -> Result<(), ExportError> {
    let input = std::fs::canonicalize(recording)
        .map_err(|source| ExportError::Io { path: recording.to_path_buf(), cause: source })?;
    if input.starts_with(out) {
        return Err(ExportError::Unsupported {
            path: out.to_path_buf(),
            detail: format!(
                "--out would hold the recording being exported ({}): choose a new folder for the dataset",
                recording.display()
            ),
        });
    }
    Ok(())
}

/// The control rate as LeRobot's integer fps, if it is one.
fn whole_fps(control_hz: f64) -> Option<u32> {
    let rounded = control_hz.round();
    ((control_hz - rounded).abs() < 1e-9 && (1.0..=10_000.0).contains(&rounded))
        .then_some(rounded as u32)
}

/// `out` may be written: it does not exist, or `overwrite` and it is an earlier export (or an
/// empty folder). Anything else is kept: `--force` must not delete a folder that is not ours.
fn check_replaceable(out: &Path, overwrite: bool) -> Result<(), ExportError> {
    if !out.exists() {
        return Ok(());
    }
    if !overwrite {
        return Err(ExportError::Exists { path: out.to_path_buf() });
    }
    let empty = std::fs::read_dir(out).map(|mut d| d.next().is_none()).unwrap_or(false);
    if out.join("meta/info.json").is_file() || empty {
        return Ok(());
    }
    Err(ExportError::Unsupported {
        path: out.to_path_buf(),
        detail: "exists and is not a LeRobot dataset (no meta/info.json); --force replaces only an earlier export: choose another --out".into(),
    })
}

/// The sibling folder an export is written into before it is renamed to `out`.
fn staging_path(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    out.with_file_name(format!(".{name}.partial"))
}

/// `chunk-CCC/file-FFF` of the n-th file of a kind.
fn chunk_file(n: usize) -> (usize, usize) {
    (n / CHUNKS_SIZE, n % CHUNKS_SIZE)
}

fn chunk_file_path(dir: &Path, prefix: &str, n: usize, extension: &str) -> PathBuf {
    let (chunk, file) = chunk_file(n);
    dir.join(format!("{prefix}/chunk-{chunk:03}/file-{file:03}.{extension}"))
}

/// The recording (its `logs`) read again with the frames of the episodes at `batch`
/// (positions) decoded.
fn read_framed(
    recording: &Recording,
    logs: &[PathBuf],
    batch: &[usize],
) -> Result<Recording, ExportError> {
    let wanted: Vec<u64> = batch.iter().map(|&i| recording.episodes[i].summary.episode).collect();
    let recover = recording.truncation.is_some();
    Ok(recording::read_all_with_frames(logs, recover, &wanted)?)
}

/// The cameras the first step of `framed`'s first episode holds, with their frame sizes.
fn recorded_cameras(framed: &Recording) -> Vec<(CameraName, u32, u32)> {
    let step = framed.episodes.first().and_then(|e| e.steps.first());
    step.map(|s| s.frames.iter().map(|(name, frame)| (*name, frame.width, frame.height)).collect())
        .unwrap_or_default()
}

/// The data rows of the file being filled.
#[derive(Default)]
struct Rows {
    state: Vec<Vec<f32>>,
    action: Vec<Vec<f32>>,
    reward: Vec<f32>,
    done: Vec<bool>,
    success: Vec<bool>,
    truncated: Vec<bool>,
    intervention: Vec<bool>,
    takeover_start: Vec<bool>,
    discrete_penalty: Vec<f32>,
    policy_action: Vec<Vec<f32>>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    images: BTreeMap<CameraName, Vec<Vec<u8>>>,
    /// About what the rows take in the file, uncompressed.
    bytes: usize,
}

impl Rows {
    fn len(&self) -> usize {
        self.index.len()
    }

    fn into_table(self, with_policy_action: bool) -> Result<Table, ExportError> {
        let n = self.len();
        let mut table = Table::new();
        table.push(STATE, Column::F32List(self.state))?;
        table.push(ACTION, Column::F32List(self.action))?;
        table.push(REWARD, Column::F32(self.reward))?;
        table.push(DONE, Column::Bool(self.done))?;
        table.push(SUCCESS, Column::Bool(self.success))?;
        table.push(TRUNCATED, Column::Bool(self.truncated))?;
        table.push(INTERVENTION, Column::Bool(self.intervention))?;
        table.push(TAKEOVER_START, Column::Bool(self.takeover_start))?;
        table.push(DISCRETE_PENALTY, Column::F32(self.discrete_penalty))?;
        if with_policy_action {
            table.push(POLICY_ACTION, Column::F32List(self.policy_action))?;
        }
        for (camera, images) in self.images {
            table.push(camera_key(camera), Column::Image(images))?;
        }
        table.push("timestamp", Column::F32(self.timestamp))?;
        table.push("frame_index", Column::I64(self.frame_index))?;
        table.push("episode_index", Column::I64(self.episode_index))?;
        table.push("index", Column::I64(self.index))?;
        table.push("task_index", Column::I64(vec![0; n]))?;
        Ok(table)
    }
}

/// Every component's values over all frames, for the statistics.
#[derive(Default)]
struct Samples {
    by_feature: BTreeMap<&'static str, Vec<Vec<f64>>>,
}

impl Samples {
    fn add(&mut self, feature: &'static str, values: impl IntoIterator<Item = f64>) {
        let columns = self.by_feature.entry(feature).or_default();
        for (i, v) in values.into_iter().enumerate() {
            if columns.len() <= i {
                columns.push(Vec::new());
            }
            columns[i].push(v);
        }
    }

    /// Each feature's per-component statistics and its sample count.
    fn stats(&self) -> FeatureStats {
        self.by_feature
            .iter()
            .map(|(feature, columns)| {
                let count = columns.first().map_or(0, Vec::len) as u64;
                let stats = columns.iter().map(|c| ComponentStats::of(&mut c.clone())).collect();
                (feature.to_string(), (stats, count))
            })
            .collect()
    }

    fn json(&self) -> BTreeMap<String, Value> {
        self.stats()
            .into_iter()
            .map(|(feature, (stats, count))| (feature, vector_json(&stats, count)))
            .collect()
    }

    /// Adds `other`'s samples after this one's.
    fn extend(&mut self, other: Samples) {
        for (feature, columns) in other.by_feature {
            let mine = self.by_feature.entry(feature).or_default();
            if mine.is_empty() {
                *mine = columns;
            } else {
                for (column, more) in mine.iter_mut().zip(columns) {
                    column.extend(more);
                }
            }
        }
    }
}

/// Per feature: each component's statistics (a camera's: per colour channel), and the sample
/// count (a camera's: frames).
type FeatureStats = BTreeMap<String, (Vec<ComponentStats>, u64)>;

/// Where one exported episode's frames went.
struct EpisodeRow {
    length: usize,
    data_file: usize,
    from_index: usize,
    /// Per camera (video export): the episode's start and end in the camera's MP4, seconds.
    video_span_s: Vec<(f64, f64)>,
    source_episode: u64,
    seed: u64,
    mode: String,
    success: bool,
    takeovers: u32,
    /// The episode's own statistics of the vector features (LeRobot's `stats/...` columns).
    stats: FeatureStats,
}

fn write_dataset(
    recording: &Recording,
    logs: &[PathBuf],
    fps: u32,
    dir: &Path,
    options: &LeRobotOptions,
) -> Result<ExportSummary, ExportError> {
    let header = &recording.header;
    let batches = batches(recording);
    // The penalty the recording's run put on toggling the gripper; a header this version
    // cannot read gives the default's.
    let grasp_penalty = crate::config::Config::from_toml_str(&header.config_toml, "run header")
        .map_or_else(
            |_| crate::config::Config::default().sac.grasp_penalty,
            |c| c.sac.grasp_penalty,
        ) as f32;
    // The first batch's frames show which cameras were recorded; a camera-less recording is
    // then read no more than once again.
    let mut first_framed = match options.cameras {
        CameraExport::Skip => None,
        _ => Some(read_framed(recording, logs, &batches[0])?),
    };
    let cameras = first_framed.as_ref().map(recorded_cameras).unwrap_or_default();
    let with_policy_action =
        recording.episodes.iter().all(|e| e.steps.iter().all(|s| s.policy_action.is_some()));
    let mut videos = Vec::new();
    if let CameraExport::Video(codec) = options.cameras {
        for &(camera, width, height) in &cameras {
            let path = chunk_file_path(dir, &format!("videos/{}", camera_key(camera)), 0, "mp4");
            videos.push(Mp4Writer::create(&path, width, height, fps, codec)?);
        }
    }
    let mut histograms: Vec<PixelHistogram> =
        cameras.iter().map(|_| PixelHistogram::default()).collect();
    let mut samples = Samples::default();
    let mut rows = Rows::default();
    let mut episode_rows = Vec::new();
    let mut data_files = 0;
    let mut index = 0usize;

    for (b, batch) in batches.iter().enumerate() {
        let framed = match (cameras.is_empty(), b) {
            (true, _) => None,
            (false, 0) => first_framed.take(),
            (false, _) => Some(read_framed(recording, logs, batch)?),
        };
        for &i in batch {
            let episode = &recording.episodes[i];
            let steps = match &framed {
                // The same file read again: the same episodes in the same order.
                Some(framed) => &framed.episodes[i].steps,
                None => &episode.steps,
            };
            let episode_index = episode_rows.len();
            let mut video_span_s = Vec::new();
            for video in &videos {
                let from = video.frames() as f64 / f64::from(fps);
                video_span_s.push((from, from + steps.len() as f64 / f64::from(fps)));
            }
            episode_rows.push(EpisodeRow {
                length: steps.len(),
                data_file: data_files,
                from_index: index,
                video_span_s,
                source_episode: episode.summary.episode,
                seed: episode.summary.seed,
                mode: episode.summary.mode.to_string(),
                success: episode.summary.success,
                takeovers: episode.summary.takeovers,
                stats: FeatureStats::new(),
            });
            let mut episode_samples = Samples::default();
            let mut episode_histograms: Vec<PixelHistogram> =
                cameras.iter().map(|_| PixelHistogram::default()).collect();
            for step in steps {
                add_row(
                    &mut rows,
                    &mut episode_samples,
                    step,
                    episode_index,
                    index,
                    fps,
                    with_policy_action,
                    grasp_penalty,
                );
                for (c, &(camera, _, _)) in cameras.iter().enumerate() {
                    let frame = camera_frame(recording, step, camera)?;
                    episode_histograms[c].add(&frame.rgb);
                    match options.cameras {
                        CameraExport::Video(_) => videos[c].push(frame)?,
                        CameraExport::Images => {
                            let png = png(frame);
                            rows.bytes += png.len();
                            rows.images.entry(camera).or_default().push(png);
                        }
                        CameraExport::Skip => {}
                    }
                }
                index += 1;
            }
            if let Some(row) = episode_rows.last_mut() {
                row.stats = episode_samples.stats();
                for (c, &(camera, _, _)) in cameras.iter().enumerate() {
                    let h = &episode_histograms[c];
                    row.stats.insert(camera_key(camera), (h.channels().to_vec(), h.frames()));
                }
            }
            samples.extend(episode_samples);
            for (global, episode) in histograms.iter_mut().zip(&episode_histograms) {
                global.merge(episode);
            }
            // Files end at episode boundaries, once past LeRobot's size.
            if rows.bytes >= DATA_FILE_SIZE_MB << 20 {
                std::mem::take(&mut rows)
                    .into_table(with_policy_action)?
                    .write(&chunk_file_path(dir, "data", data_files, "parquet"))?;
                data_files += 1;
            }
        }
    }
    if rows.len() > 0 {
        rows.into_table(with_policy_action)?
            .write(&chunk_file_path(dir, "data", data_files, "parquet"))?;
        data_files += 1;
    }
    for video in videos {
        video.finish()?;
    }

    let instruction = header
        .task
        .parse::<crate::task::TaskName>()
        .map(|t| t.instruction().to_string())
        .unwrap_or_else(|_| header.task.clone());
    write_episodes(dir, &episode_rows, &cameras, &instruction)?;
    write_tasks(dir, &instruction)?;
    let mut stats = samples.json();
    for (c, &(camera, _, _)) in cameras.iter().enumerate() {
        stats.insert(camera_key(camera), histograms[c].json());
    }
    write_json(&dir.join("meta/stats.json"), &json!(stats))?;
    let info = info_json(
        recording,
        fps,
        index,
        episode_rows.len(),
        &cameras,
        options.cameras,
        with_policy_action,
    );
    write_json(&dir.join("meta/info.json"), &info)?;
    Ok(ExportSummary {
        out: dir.to_path_buf(),
        episodes: episode_rows.len(),
        frames: index,
        fps,
        cameras: cameras.iter().map(|c| c.0).collect(),
        data_files,
        truncation: recording.truncation,
        replaced: None,
    })
}

/// Episode positions in groups of about [`STEPS_PER_READ`] steps, in order.
fn batches(recording: &Recording) -> Vec<Vec<usize>> {
    let mut batches: Vec<Vec<usize>> = vec![Vec::new()];
    let mut steps = 0;
    for (i, episode) in recording.episodes.iter().enumerate() {
        if steps >= STEPS_PER_READ {
            batches.push(Vec::new());
            steps = 0;
        }
        batches.last_mut().expect("one batch at least").push(i);
        steps += episode.steps.len();
    }
    batches
}

/// An action with its gripper component as LeRobot's discrete index (see the module's docs).
fn lerobot_action(action: &[f64], gripper: GripperCommand) -> Vec<f32> {
    let mut action: Vec<f32> = action.iter().map(|&a| a as f32).collect();
    if let Some(last) = action.get_mut(ACTION_DIM - 1) {
        *last = gripper.index() as f32;
    }
    action
}

#[allow(clippy::too_many_arguments, reason = "one row's every source, named")]
fn add_row(
    rows: &mut Rows,
    samples: &mut Samples,
    step: &StepRecord,
    episode_index: usize,
    index: usize,
    fps: u32,
    with_policy_action: bool,
    grasp_penalty: f32,
) {
    let action = lerobot_action(&step.executed_action, grasp_action(step));
    let penalty = if step.gripper_toggled { grasp_penalty } else { 0.0 };
    let timestamp = step.step as f32 / fps as f32;
    let done = step.terminated || step.truncated;
    samples.add(STATE, step.state.iter().map(|&v| f64::from(v)));
    samples.add(ACTION, action.iter().map(|&v| f64::from(v)));
    samples.add(REWARD, [step.reward as f32 as f64]);
    samples.add(DONE, [f64::from(u8::from(done))]);
    samples.add(SUCCESS, [f64::from(u8::from(step.terminated))]);
    samples.add(TRUNCATED, [f64::from(u8::from(step.truncated))]);
    samples.add(INTERVENTION, [f64::from(u8::from(step.intervention))]);
    samples.add(TAKEOVER_START, [f64::from(u8::from(step.takeover_start))]);
    samples.add(DISCRETE_PENALTY, [f64::from(penalty)]);
    samples.add("timestamp", [f64::from(timestamp)]);
    samples.add("frame_index", [f64::from(step.step)]);
    samples.add("episode_index", [episode_index as f64]);
    samples.add("index", [index as f64]);
    samples.add("task_index", [0.0]);
    if with_policy_action {
        let policy = step.policy_action.as_deref().unwrap_or_default();
        let gripper = policy
            .get(ACTION_DIM - 1)
            .map_or(GripperCommand::Stay, |&g| GripperCommand::from_action(g));
        let proposed = lerobot_action(policy, gripper);
        samples.add(POLICY_ACTION, proposed.iter().map(|&v| f64::from(v)));
        rows.bytes += 4 * proposed.len();
        rows.policy_action.push(proposed);
    }
    rows.bytes += 4 * (step.state.len() + action.len()) + 40;
    rows.state.push(step.state.clone());
    rows.action.push(action);
    rows.reward.push(step.reward as f32);
    rows.done.push(done);
    rows.success.push(step.terminated);
    rows.truncated.push(step.truncated);
    rows.intervention.push(step.intervention);
    rows.takeover_start.push(step.takeover_start);
    rows.discrete_penalty.push(penalty);
    rows.timestamp.push(timestamp);
    rows.frame_index.push(i64::from(step.step));
    rows.episode_index.push(episode_index as i64);
    rows.index.push(index as i64);
}

/// The step's frame from `camera`, or an error saying why the recording lacks it.
fn camera_frame<'s>(
    recording: &Recording,
    step: &'s StepRecord,
    camera: CameraName,
) -> Result<&'s Frame, ExportError> {
    step.frames.iter().find(|(name, _)| *name == camera).map(|(_, frame)| frame).ok_or_else(|| ExportError::Unsupported {
        path: recording.path.clone(),
        detail: format!(
            "episode {} step {} has no {} camera frame (recorded with vision.record_frames_every_steps above 1?); \
             a LeRobot camera feature needs every step's frame: export with --cameras none",
            step.episode,
            step.step,
            camera.as_str()
        ),
    })
}

fn png(frame: &Frame) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(&frame.rgb, frame.width, frame.height, image::ExtendedColorType::Rgb8)
        .map(|_| bytes)
        .expect("a checked RGB frame encodes into memory")
}

fn write_episodes(
    dir: &Path,
    episodes: &[EpisodeRow],
    cameras: &[(CameraName, u32, u32)],
    instruction: &str,
) -> Result<(), ExportError> {
    let ints = |f: &dyn Fn(&EpisodeRow) -> i64| Column::I64(episodes.iter().map(f).collect());
    let mut table = Table::new();
    table.push("episode_index", Column::I64((0..episodes.len() as i64).collect()))?;
    table.push("tasks", Column::TextList(vec![vec![instruction.to_string()]; episodes.len()]))?;
    table.push("length", ints(&|e| e.length as i64))?;
    table.push("data/chunk_index", ints(&|e| chunk_file(e.data_file).0 as i64))?;
    table.push("data/file_index", ints(&|e| chunk_file(e.data_file).1 as i64))?;
    table.push("dataset_from_index", ints(&|e| e.from_index as i64))?;
    table.push("dataset_to_index", ints(&|e| (e.from_index + e.length) as i64))?;
    for (c, (camera, _, _)) in cameras.iter().enumerate() {
        // Images live in the data rows: only videos have episode spans.
        if episodes.iter().all(|e| e.video_span_s.len() > c) {
            let key = camera_key(*camera);
            table.push(format!("videos/{key}/chunk_index"), ints(&|_| 0))?;
            table.push(format!("videos/{key}/file_index"), ints(&|_| 0))?;
            table.push(
                format!("videos/{key}/from_timestamp"),
                Column::F64(episodes.iter().map(|e| e.video_span_s[c].0).collect()),
            )?;
            table.push(
                format!("videos/{key}/to_timestamp"),
                Column::F64(episodes.iter().map(|e| e.video_span_s[c].1).collect()),
            )?;
        }
    }
    table.push("meta/episodes/chunk_index", ints(&|_| 0))?;
    table.push("meta/episodes/file_index", ints(&|_| 0))?;
    table.push("pact/episode", ints(&|e| e.source_episode as i64))?;
    table.push("pact/seed", Column::Text(episodes.iter().map(|e| e.seed.to_string()).collect()))?;
    table.push("pact/mode", Column::Text(episodes.iter().map(|e| e.mode.clone()).collect()))?;
    table.push("pact/success", Column::Bool(episodes.iter().map(|e| e.success).collect()))?;
    table.push("pact/takeovers", ints(&|e| i64::from(e.takeovers)))?;
    // Each episode's own statistics, as LeRobot's writer flattens them: one list column per
    // feature and statistic, `stats/<feature>/<statistic>`, a camera's per colour channel (3
    // values, which LeRobot's dataset tools read back as its (3, 1, 1)). Every episode has the
    // same features (the recording's).
    if let Some(first) = episodes.first() {
        for feature in first.stats.keys() {
            let stat = |name: &str, f: &dyn Fn(&ComponentStats) -> f64| {
                let rows = episodes
                    .iter()
                    .map(|e| {
                        e.stats
                            .get(feature)
                            .map_or_else(Vec::new, |(c, _)| c.iter().map(f).collect())
                    })
                    .collect();
                (format!("stats/{feature}/{name}"), Column::F64List(rows))
            };
            let mut columns = vec![
                stat("min", &|c| c.min),
                stat("max", &|c| c.max),
                stat("mean", &|c| c.mean),
                stat("std", &|c| c.std),
            ];
            for (k, (key, _)) in super::stats::QUANTILES.iter().enumerate() {
                columns.push(stat(key, &|c| c.quantiles[k]));
            }
            for (name, column) in columns {
                table.push(name, column)?;
            }
            let counts = episodes
                .iter()
                .map(|e| vec![e.stats.get(feature).map_or(0, |(_, n)| *n as i64)])
                .collect();
            table.push(format!("stats/{feature}/count"), Column::I64List(counts))?;
        }
    }
    table.write(&chunk_file_path(dir, "meta/episodes", 0, "parquet"))
}

/// `meta/tasks.parquet` as pandas writes a frame indexed by the task strings: LeRobot reads
/// the task of a frame as the index label of its `task_index` row.
fn write_tasks(dir: &Path, instruction: &str) -> Result<(), ExportError> {
    let mut table = Table::new();
    table.push("task_index", Column::I64(vec![0]))?;
    table.push("__index_level_0__", Column::Text(vec![instruction.to_string()]))?;
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "pact", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    table.set_metadata("pandas", pandas.to_string());
    table.write(&dir.join("meta/tasks.parquet"))
}

fn info_json(
    recording: &Recording,
    fps: u32,
    frames: usize,
    episodes: usize,
    cameras: &[(CameraName, u32, u32)],
    export: CameraExport,
    with_policy_action: bool,
) -> Value {
    let header = &recording.header;
    let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
    let action_names: Vec<String> = if header.action_dim == crate::env::ACTION_DIM {
        // The last is LeRobot's discrete gripper index, not the recording's command.
        let mut names: Vec<String> =
            crate::env::ACTION_NAMES.iter().map(|s| s.to_string()).collect();
        names[ACTION_DIM - 1] = "gripper_index".into();
        names
    } else {
        (0..header.action_dim).map(|i| format!("action_{i}")).collect()
    };
    let mut features = serde_json::Map::new();
    features.insert(STATE.into(), json!({"dtype": "float32", "shape": [header.state_names.len()], "names": header.state_names}));
    features.insert(
        ACTION.into(),
        json!({"dtype": "float32", "shape": [header.action_dim], "names": action_names}),
    );
    for (key, dtype) in [
        (REWARD, "float32"),
        (DONE, "bool"),
        (SUCCESS, "bool"),
        (TRUNCATED, "bool"),
        (INTERVENTION, "bool"),
        (TAKEOVER_START, "bool"),
        (DISCRETE_PENALTY, "float32"),
    ] {
        features.insert(key.into(), scalar(dtype));
    }
    if with_policy_action {
        features.insert(
            POLICY_ACTION.into(),
            json!({"dtype": "float32", "shape": [header.action_dim], "names": action_names}),
        );
    }
    for &(camera, width, height) in cameras {
        let feature = match export {
            CameraExport::Video(codec) => json!({
                "dtype": "video",
                "shape": [height, width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": height,
                    "video.width": width,
                    "video.codec": codec.as_str(),
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": false,
                },
            }),
            _ => {
                json!({"dtype": "image", "shape": [height, width, 3], "names": ["height", "width", "channels"]})
            }
        };
        features.insert(camera_key(camera), feature);
    }
    for (key, dtype) in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        features.insert(key.into(), scalar(dtype));
    }
    let videos = matches!(export, CameraExport::Video(_)) && !cameras.is_empty();
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_MB,
        "video_files_size_in_mb": VIDEO_FILE_SIZE_MB,
        "fps": fps,
        "splits": {"train": format!("0:{episodes}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": if videos { json!("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4") } else { Value::Null },
        "features": features,
        "pact": {"version": env!("CARGO_PKG_VERSION"), "source": recording.path.display().to_string(), "command": header.command, "task": header.task},
    })
}

fn write_json(path: &Path, value: &Value) -> Result<(), ExportError> {
    let io_error = |source| ExportError::Io { path: path.to_path_buf(), cause: source };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io_error)?;
    }
    std::fs::write(path, serde_json::to_string_pretty(value).expect("JSON values serialise"))
        .map_err(io_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_must_be_whole() {
        assert_eq!(whole_fps(10.0), Some(10));
        assert_eq!(whole_fps(12.5), None);
        assert_eq!(whole_fps(0.0), None);
    }

    #[test]
    fn files_fill_chunks_of_a_thousand() {
        assert_eq!(chunk_file(0), (0, 0));
        assert_eq!(chunk_file(999), (0, 999));
        assert_eq!(chunk_file(1000), (1, 0));
        assert_eq!(
            chunk_file_path(Path::new("d"), "data", 1001, "parquet"),
            Path::new("d/data/chunk-001/file-001.parquet")
        );
    }

    #[test]
    fn force_replaces_only_an_earlier_export() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("set");
        assert!(check_replaceable(&out, false).is_ok(), "a new folder");
        std::fs::create_dir_all(out.join("notes")).unwrap();
        assert!(matches!(check_replaceable(&out, false), Err(ExportError::Exists { .. })));
        assert!(
            matches!(check_replaceable(&out, true), Err(ExportError::Unsupported { .. })),
            "someone else's folder is kept"
        );
        std::fs::create_dir_all(out.join("meta")).unwrap();
        std::fs::write(out.join("meta/info.json"), "{}").unwrap();
        assert!(check_replaceable(&out, true).is_ok());
        assert_eq!(staging_path(&out), dir.path().join(".set.partial"));
    }
}
