use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use super::images::{self, FrameRecording};
use super::{EPISODE_TOPIC, EpisodeSummary, METRICS_TOPIC, RUN_TOPIC, RecordingError, RunHeader, STEP_TOPIC, StepRecord, schema};

/// Writes a recording, one whole episode at a time (see the module invariant).
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    step_channel: u16,
    episode_channel: u16,
    metrics_channel: u16,
    sequence: u32,
    /// Message time: run time at the control rate, so recordings are deterministic.
    step_period_ns: u64,
    time_ns: u64,
    episodes_written: usize,
    frames: FrameRecording,
    /// The CompressedImage schema and each camera's channel, added with the first frame.
    image_schema: Option<u16>,
    camera_channels: Vec<(crate::camera::CameraName, u16)>,
}

impl RecordingWriter {
    /// Creates `path` (refusing to replace an existing file unless `overwrite`) and writes the
    /// run header.
    pub fn create(path: &Path, header: &RunHeader, overwrite: bool) -> Result<Self, RecordingError> {
        let file = super::create_file(path, overwrite)?;
        let mcap_error = |e: mcap::McapError| RecordingError::Write { path: path.to_path_buf(), detail: e.to_string() };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("pact {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mcap_error)?;
        let mut channel = |topic: &str, name: &str, schema: serde_json::Value| -> Result<u16, RecordingError> {
            let schema_id = writer
                .add_schema(name, "jsonschema", schema.to_string().as_bytes())
                .map_err(mcap_error)?;
            writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(mcap_error)
        };
        let run_channel = channel(RUN_TOPIC, "pact.RunHeader", schema::run_header())?;
        let step_channel = channel(STEP_TOPIC, "pact.Step", schema::step())?;
        let episode_channel = channel(EPISODE_TOPIC, "pact.Episode", schema::episode())?;
        let metrics_channel = channel(METRICS_TOPIC, "pact.Metrics", schema::metrics())?;
        let mut this = Self {
            path: path.to_path_buf(),
            writer,
            step_channel,
            episode_channel,
            metrics_channel,
            sequence: 0,
            step_period_ns: (1e9 / header.control_hz).round() as u64,
            // Message times are the recording's start on the wall clock plus run time at the
            // control rate, so viewers (Foxglove) show when it was recorded, not 1970.
            time_ns: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64),
            episodes_written: 0,
            frames: FrameRecording::default(),
            image_schema: None,
            camera_channels: Vec::new(),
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

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn episodes_written(&self) -> usize {
        self.episodes_written
    }

    /// Writes an episode's steps and summary, then closes the chunk and flushes the file.
    pub fn write_episode(&mut self, steps: &[StepRecord], summary: &EpisodeSummary) -> Result<(), RecordingError> {
        for step in steps {
            self.write_json(self.step_channel, step)?;
            if self.frames.records(step.step) {
                for (camera, frame) in step.frames.iter() {
                    let channel = self.camera_channel(*camera)?;
                    let message = images::compressed_image(*camera, &images::jpeg(frame, self.frames.jpeg_quality), self.time_ns);
                    self.write_json(channel, &message)?;
                }
            }
            self.time_ns += self.step_period_ns;
        }
        self.write_json(self.episode_channel, summary)?;
        self.flush()?;
        self.episodes_written += 1;
        Ok(())
    }

    /// Writes one metrics record (a JSON object; `kind` is added) at the current run time. It
    /// reaches the disk with the next episode.
    pub fn write_metrics<T: serde::Serialize>(&mut self, kind: &str, record: &T) -> Result<(), RecordingError> {
        let mut value = serde_json::to_value(record).expect("metrics serialise");
        if let serde_json::Value::Object(map) = &mut value {
            map.insert("kind".into(), kind.into());
        }
        self.write_json(self.metrics_channel, &value)
    }

    /// Writes the summary section and footer. Without it the file still holds every episode
    /// written so far, readable with recovery.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| self.error(e))?;
        Ok(())
    }

    fn write_json<T: serde::Serialize>(&mut self, channel_id: u16, value: &T) -> Result<(), RecordingError> {
        let data = serde_json::to_vec(value).expect("recording types always serialise");
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time: self.time_ns, publish_time: self.time_ns };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &data).map_err(|e| self.error(e))
    }

    fn camera_channel(&mut self, camera: crate::camera::CameraName) -> Result<u16, RecordingError> {
        if let Some(&(_, channel)) = self.camera_channels.iter().find(|(c, _)| *c == camera) {
            return Ok(channel);
        }
        let schema = match self.image_schema {
            Some(id) => id,
            None => {
                let schema = images::compressed_image_schema().to_string();
                let id = self.writer.add_schema("foxglove.CompressedImage", "jsonschema", schema.as_bytes()).map_err(|e| self.error(e))?;
                *self.image_schema.insert(id)
            }
        };
        let channel = self.writer.add_channel(schema, &images::topic(camera), "json", &BTreeMap::new()).map_err(|e| self.error(e))?;
        self.camera_channels.push((camera, channel));
        Ok(channel)
    }

    fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|e| self.error(e))
    }

    fn error(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Write { path: self.path.clone(), detail: e.to_string() }
    }
}
