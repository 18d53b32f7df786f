//! Recordings out to other tools' dataset formats (`pact export`). One format today: LeRobot's
//! `LeRobotDataset` v3.0 ([`lerobot`]), the layout Hugging Face's LeRobot trains from.
//!
//! - [`table`]: a columnar table written as one Parquet file, in the layout pyarrow writes;
//! - [`mp4`]: camera frames encoded to MP4 by an `ffmpeg` process;
//! - [`stats`]: the per-feature statistics LeRobot normalises with.
//!
//! Invariant: an export is written into a sibling folder and renamed into place only when
//! complete, so a failed or interrupted export never leaves a half-written dataset at `--out`.

pub mod lerobot;
pub mod mp4;
mod stats;
mod table;

use std::path::PathBuf;

use crate::recording::RecordingError;

/// Errors exporting a recording. Every one names the file or the tool involved.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("cannot write {path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{path} already exists; pass --force to replace it or choose another --out")]
    Exists { path: PathBuf },
    #[error("cannot write Parquet file {path}: {detail}")]
    Parquet { path: PathBuf, detail: String },
    #[error("{path} holds no complete episode: nothing to export")]
    Empty { path: PathBuf },
    #[error("{path}: {detail}")]
    Unsupported { path: PathBuf, detail: String },
    #[error("video encoding ({program}): {detail}")]
    Video { program: String, detail: String },
    /// A bug in the exporter (columns of different lengths and the like), not bad input.
    #[error("internal error in the exporter: {0}")]
    Internal(String),
}
