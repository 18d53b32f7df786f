use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use super::foxglove::{self, StepNote};
use super::images::{self, FrameRecording};
use super::{
    EPISODE_TOPIC, EpisodeSummary, METRICS_TOPIC, RUN_TOPIC, RecordingError, RunHeader, STEP_TOPIC,
    StepRecord, schema,
};

/// Writes a recording, one whole episode at a time (see the module invariant).
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    step_channel: u16,
    episode_channel: u16,
    /// Added with the first metrics record, or by [`Self::declare_metrics`].
    metrics_channel: Option<u16>,
    sequence: u32,
    /// Message time: run time at the control rate, so recordings are deterministic.
    step_period_ns: u64,
    time_ns: u64,
    episodes_written: usize,
    frames: FrameRecording,
    /// Each camera's channels, added with its first frame.
    camera_channels: Vec<CameraChannels>,
    tcp_channel: u16,
    log_channel: u16,
    /// The env's bodies and the transforms and scene channels, once [`Self::set_scene`] gave them.
    scene: Option<SceneChannels>,
}

struct SceneChannels {
    shapes: std::sync::Arc<crate::env::bodies::BodyShapes>,
    transforms: u16,
    scene: u16,
}

impl RecordingWriter {
    /// Creates `path` (refusing to replace an existing file unless `overwrite`) and writes the
    /// run header.
    pub fn create(
        path: &Path,
        header: &RunHeader,
        overwrite: bool,
    ) -> Result<Self, RecordingError> {
        let file = super::create_file(path, overwrite)?;
        let mcap_error = |e: mcap::McapError| RecordingError::Write {
            path: path.to_path_buf(),
            detail: detail(&e),
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("pact {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mcap_error)?;
        let mut channel = |topic: &str, name: &str, schema: &str| {
            add_json_channel(&mut writer, topic, name, schema).map_err(mcap_error)
        };
        let run_channel = channel(RUN_TOPIC, "pact.RunHeader", &schema::run_header().to_string())?;
        let step_channel = channel(STEP_TOPIC, "pact.Step", &schema::step().to_string())?;
        let episode_channel =
            channel(EPISODE_TOPIC, "pact.Episode", &schema::episode().to_string())?;
        let tcp_channel =
            channel(foxglove::TCP_TOPIC, foxglove::POSE_IN_FRAME.0, foxglove::POSE_IN_FRAME.1)?;
        let log_channel = channel(foxglove::LOG_TOPIC, foxglove::LOG.0, foxglove::LOG.1)?;
        let mut this = Self {
            path: path.to_path_buf(),
            writer,
            step_channel,
            episode_channel,
            metrics_channel: None,
            sequence: 0,
            step_period_ns: (1e9 / header.control_hz).round() as u64,
            // Message times are the recording's start on the wall clock plus run time at the
            // control rate, so viewers (Foxglove) show when it was recorded, not 1970.
            time_ns: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            episodes_written: 0,
            frames: FrameRecording::default(),
            camera_channels: Vec::new(),
            tcp_channel,
            log_channel,
            scene: None,
        };
        this.write_json(run_channel, header)?;
        this.flush()?;
        Ok(this)
    }

    /// How the steps' camera frames are recorded from now on (default: every step, JPEG
    /// quality 90). Steps without frames record none either way.
    pub fn with_frames(mut self, frames: FrameRecording) -> Self {
        self.frames = frames;
        self
    }

    /// From now on each episode also carries the env's 3D scene: every body's pose per step
    /// (from the steps' `body_poses_in_world`) and the bodies' shapes at its start. The scene's
    /// MJCF (a simulated task) and the arm's URDF are attached to the file. `None` or an empty
    /// scene (an env that cannot say) records the TCP and log channels only. Once set, later
    /// calls keep the first scene (one file, one env).
    pub fn set_scene(
        &mut self,
        shapes: Option<std::sync::Arc<crate::env::bodies::BodyShapes>>,
    ) -> Result<(), RecordingError> {
        let Some(shapes) = shapes.filter(|s| !s.is_empty() && self.scene.is_none()) else {
            return Ok(());
        };
        let (transforms, scene) =
            Self::add_scene(&mut self.writer, &shapes, self.time_ns).map_err(|e| self.error(e))?;
        self.scene = Some(SceneChannels { shapes, transforms, scene });
        self.flush()
    }

    /// The attachments and the two scene channels of [`Self::set_scene`].
    fn add_scene(
        writer: &mut mcap::Writer<BufWriter<File>>,
        shapes: &crate::env::bodies::BodyShapes,
        now_ns: u64,
    ) -> Result<(u16, u16), mcap::McapError> {
        let mut attach = |name: &str, data: &[u8]| {
            writer.attach(&mcap::Attachment {
                log_time: now_ns,
                create_time: now_ns,
                name: name.to_string(),
                media_type: "application/xml".to_string(),
                data: std::borrow::Cow::Borrowed(data),
            })
        };
        if let Some(mjcf) = &shapes.mjcf {
            attach("scene.xml", mjcf.as_bytes())?;
        }
        attach("a1x.urdf", crate::robot::arm::urdf().as_bytes())?;
        let (transforms, scene) = (foxglove::FRAME_TRANSFORMS, foxglove::SCENE_UPDATE);
        Ok((
            add_json_channel(writer, foxglove::TRANSFORMS_TOPIC, transforms.0, transforms.1)?,
            add_json_channel(writer, foxglove::SCENE_TOPIC, scene.0, scene.1)?,
        ))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn episodes_written(&self) -> usize {
        self.episodes_written
    }

    /// Writes an episode's steps and summary, then closes the chunk and flushes the file.
    pub fn write_episode(
        &mut self,
        steps: &[StepRecord],
        summary: &EpisodeSummary,
    ) -> Result<(), RecordingError> {
        self.write_episode_with_notes(steps, summary, &[])
    }

    /// [`Self::write_episode`], with `notes` on the log channel at their steps beside the lines
    /// the steps imply ([`foxglove::step_notes`]).
    pub fn write_episode_with_notes(
        &mut self,
        steps: &[StepRecord],
        summary: &EpisodeSummary,
        notes: &[StepNote],
    ) -> Result<(), RecordingError> {
        if let Some(scene) = &self.scene {
            let message = foxglove::scene_update(&scene.shapes, self.time_ns);
            self.write_json(scene.scene, &message)?;
        }
        let mut notes: Vec<StepNote> =
            foxglove::step_notes(steps).into_iter().chain(notes.iter().cloned()).collect();
        notes.sort_by_key(|n| n.step);
        let mut notes = notes.into_iter().peekable();
        for step in steps {
            while let Some(note) = notes.next_if(|n| n.step <= step.step) {
                let message = foxglove::log(note.level, &note.message, self.time_ns);
                self.write_json(self.log_channel, &message)?;
            }
            self.write_json(self.step_channel, step)?;
            let tcp = foxglove::pose_in_frame(
                crate::env::bodies::WORLD_FRAME,
                &step.tcp_in_base.isometry(),
                self.time_ns,
            );
            self.write_json(self.tcp_channel, &tcp)?;
            if let (Some(scene), Some(poses)) = (&self.scene, &step.body_poses_in_world)
                && poses.len() == scene.shapes.names.len()
            {
                let message = foxglove::frame_transforms(&scene.shapes, poses, self.time_ns);
                self.write_json(scene.transforms, &message)?;
            }
            if self.frames.records(step.step) {
                self.write_frames(&step.frames)?;
            }
            self.time_ns += self.step_period_ns;
        }
        // What the cameras saw after the last step (a success classifier learns the finished
        // task from it), unless it is that step's own (an episode read back from a file).
        if let Some(last) = steps.last()
            && self.frames.records(last.step)
            && !last.next_frames.is_empty()
            && !std::sync::Arc::ptr_eq(&last.next_frames, &last.frames)
        {
            self.write_frames(&last.next_frames)?;
        }
        self.write_json(self.episode_channel, summary)?;
        self.flush()?;
        self.episodes_written += 1;
        Ok(())
    }

    /// One moment's camera frames (and, where the scene has the camera, its calibration).
    fn write_frames(&mut self, frames: &crate::env::Frames) -> Result<(), RecordingError> {
        for (camera, frame) in frames.iter() {
            let channels = self.camera_channel(*camera)?;
            let message = images::compressed_image(
                *camera,
                &images::jpeg(frame, self.frames.jpeg_quality),
                self.time_ns,
            );
            self.write_json(channels.image, &message)?;
            if let Some((channel, fovy_deg)) = channels.calibration {
                let calibration = foxglove::camera_calibration(
                    camera.as_str(),
                    frame.width,
                    frame.height,
                    fovy_deg,
                    self.time_ns,
                );
                self.write_json(channel, &calibration)?;
            }
        }
        Ok(())
    }

    /// Declares the fields of the metrics records this file will carry, from one sample record
    /// of each kind, in the metrics channel's schema ([`schema::metrics_declared`]). Call it
    /// before the first metrics record: the channel's schema is fixed once a record uses it.
    pub fn declare_metrics(
        &mut self,
        samples: &[(&str, serde_json::Value)],
    ) -> Result<(), RecordingError> {
        if self.metrics_channel.is_some() {
            return Err(RecordingError::Write {
                path: self.path.clone(),
                detail: "metrics declared after the first metrics record".into(),
            });
        }
        self.add_metrics_channel(&schema::metrics_declared(samples)).map(|_| ())
    }

    fn add_metrics_channel(&mut self, schema: &serde_json::Value) -> Result<u16, RecordingError> {
        let channel =
            add_json_channel(&mut self.writer, METRICS_TOPIC, "pact.Metrics", &schema.to_string())
                .map_err(|e| self.error(e))?;
        self.metrics_channel = Some(channel);
        Ok(channel)
    }

    /// Writes one metrics record (a JSON object; `kind` is added) at the current run time. It
    /// reaches the disk with the next episode.
    pub fn write_metrics<T: serde::Serialize>(
        &mut self,
        kind: &str,
        record: &T,
    ) -> Result<(), RecordingError> {
        let mut value = serde_json::to_value(record).expect("metrics serialise");
        if let serde_json::Value::Object(map) = &mut value {
            map.insert("kind".into(), kind.into());
        }
        let channel = match self.metrics_channel {
            Some(channel) => channel,
            None => self.add_metrics_channel(&schema::metrics())?,
        };
        self.write_json(channel, &value)
    }

    /// Writes the summary section and footer. Without it the file still holds every episode
    /// written so far, readable with recovery.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| self.error(e))?;
        Ok(())
    }

    fn write_json<T: serde::Serialize>(
        &mut self,
        channel_id: u16,
        value: &T,
    ) -> Result<(), RecordingError> {
        let data = serde_json::to_vec(value).expect("recording types always serialise");
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: self.time_ns,
            publish_time: self.time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &data).map_err(|e| self.error(e))
    }

    /// The camera's image channel and, where the scene knows how the camera is mounted, its
    /// calibration channel: made with the camera's first frame.
    fn camera_channel(
        &mut self,
        camera: crate::camera::CameraName,
    ) -> Result<CameraChannels, RecordingError> {
        if let Some(channels) = self.camera_channels.iter().find(|c| c.camera == camera) {
            return Ok(*channels);
        }
        // The mcap writer adds each schema once, however many channels name it.
        let (name, schema) = foxglove::COMPRESSED_IMAGE;
        let image = add_json_channel(&mut self.writer, &images::topic(camera), name, schema)
            .map_err(|e| self.error(e))?;
        let mount = self
            .scene
            .as_ref()
            .and_then(|s| s.shapes.cameras.iter().find(|c| c.name == camera.as_str()))
            .map(|c| c.fovy_deg);
        let calibration = match mount {
            Some(fovy_deg) => {
                let (name, schema) = foxglove::CAMERA_CALIBRATION;
                let topic = foxglove::calibration_topic(camera.as_str());
                let channel = add_json_channel(&mut self.writer, &topic, name, schema)
                    .map_err(|e| self.error(e))?;
                Some((channel, fovy_deg))
            }
            None => None,
        };
        let channels = CameraChannels { camera, image, calibration };
        self.camera_channels.push(channels);
        Ok(channels)
    }

    fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|e| self.error(e))
    }

    fn error(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Write { path: self.path.clone(), detail: detail(&e) }
    }
}

/// One camera's channels: its images, and its calibration (with the camera's vertical field of
/// view, degrees) where the scene says how it is mounted.
#[derive(Debug, Clone, Copy)]
struct CameraChannels {
    camera: crate::camera::CameraName,
    image: u16,
    calibration: Option<(u16, f64)>,
}

/// What went wrong writing, in words: the I/O error itself where there is one ("No space left
/// on device"), not the mcap crate's "I/O error from writing, or reading a compression
/// stream" that wraps it.
fn detail(error: &mcap::McapError) -> String {
    match error {
        mcap::McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    }
}

/// A JSON channel on `topic` with its own JSON Schema (`name`, `schema`).
fn add_json_channel(
    writer: &mut mcap::Writer<BufWriter<File>>,
    topic: &str,
    name: &str,
    schema: &str,
) -> Result<u16, mcap::McapError> {
    let id = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
    writer.add_channel(id, topic, "json", &BTreeMap::new())
}
