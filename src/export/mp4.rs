//! Camera frames to an MP4 file through an `ffmpeg` process: raw RGB frames in on its standard
//! input, a yuv420p stream out, encoded the way LeRobot encodes its own datasets' videos (a
//! keyframe every 2 frames, so any frame decodes fast; CRF 30). The program is `ffmpeg` on the
//! `PATH`, or `$PACT_FFMPEG`.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use super::ExportError;
use crate::camera::Frame;

/// The video codecs LeRobot decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// AV1 by SVT-AV1: LeRobot's default.
    Av1,
    /// H.264 by x264: larger files, decoded everywhere.
    H264,
}

impl VideoCodec {
    /// The name LeRobot's `info.json` gives it (`video.codec`).
    pub fn as_str(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "av1",
            VideoCodec::H264 => "h264",
        }
    }

    fn encoder(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "libsvtav1",
            VideoCodec::H264 => "libx264",
        }
    }
}

/// The ffmpeg program this machine runs.
pub fn ffmpeg_program() -> String {
    std::env::var("PACT_FFMPEG").ok().filter(|p| !p.is_empty()).unwrap_or_else(|| "ffmpeg".into())
}

pub struct Mp4Writer {
    path: PathBuf,
    program: String,
    child: Child,
    stdin: Option<ChildStdin>,
    /// ffmpeg's standard error, read on its own thread so a chatty encoder cannot block.
    stderr: Option<std::thread::JoinHandle<String>>,
    size: (u32, u32),
    frames: u64,
}

impl Mp4Writer {
    /// Starts encoding `width` x `height` frames at `fps` into `path`.
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: u32,
        codec: VideoCodec,
    ) -> Result<Self, ExportError> {
        let program = ffmpeg_program();
        let video_error = |detail: String| ExportError::Video { program: program.clone(), detail };
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(video_error(format!(
                "frames of {width} x {height} pixels: yuv420p video needs even sizes (export with --cameras images)"
            )));
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|source| ExportError::Io { path: parent.to_path_buf(), cause: source })?;
        }
        let mut child = Command::new(&program)
            .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &fps.to_string(), "-i", "-"])
            .args(["-c:v", codec.encoder(), "-pix_fmt", "yuv420p", "-g", "2", "-crf", "30", "-r", &fps.to_string()])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => video_error(
                    "not found: install FFmpeg (Debian and Ubuntu: `apt install ffmpeg`), point $PACT_FFMPEG at it, or export the frames as images with --cameras images"
                        .into(),
                ),
                _ => video_error(format!("cannot start: {e}")),
            })?;
        let stdin = child.stdin.take();
        let mut stderr_pipe = child.stderr.take().expect("stderr is piped");
        let stderr = std::thread::Builder::new()
            .name("ffmpeg-stderr".into())
            .spawn(move || {
                let mut text = String::new();
                let _ = stderr_pipe.read_to_string(&mut text);
                text
            })
            .map_err(|e| video_error(format!("cannot start its reader thread: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            program,
            child,
            stdin,
            stderr: Some(stderr),
            size: (width, height),
            frames: 0,
        })
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Appends one frame, of the size the file was created for.
    pub fn push(&mut self, frame: &Frame) -> Result<(), ExportError> {
        if (frame.width, frame.height) != self.size {
            return Err(self.error(format!(
                "a frame of {} x {} in a {} x {} video",
                frame.width, frame.height, self.size.0, self.size.1
            )));
        }
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(e) = stdin.write_all(&frame.rgb) {
            // The encoder quit: its own message says why.
            let detail = self.wait_message().unwrap_or_else(|| e.to_string());
            return Err(self.error(detail));
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes the input and waits for the encoder; the file is complete when this returns Ok.
    pub fn finish(mut self) -> Result<u64, ExportError> {
        match self.wait_message() {
            None => Ok(self.frames),
            Some(detail) => Err(self.error(detail)),
        }
    }

    /// Waits for ffmpeg to exit: None on success, else what it said.
    fn wait_message(&mut self) -> Option<String> {
        drop(self.stdin.take());
        let status = self.child.wait();
        let stderr = self.stderr.take().and_then(|h| h.join().ok()).unwrap_or_default();
        match status {
            Ok(status) if status.success() => None,
            Ok(status) => {
                Some(format!("{status} writing {}: {}", self.path.display(), stderr.trim()))
            }
            Err(e) => Some(format!("cannot wait for it: {e}")),
        }
    }

    fn error(&self, detail: String) -> ExportError {
        ExportError::Video { program: self.program.clone(), detail }
    }
}

impl Drop for Mp4Writer {
    /// An unfinished writer (an error elsewhere) stops its encoder rather than leaving it.
    fn drop(&mut self) {
        if self.stdin.is_some() {
            drop(self.stdin.take());
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
