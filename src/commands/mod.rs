//! The commands, each run from validated settings (never from clap types).

pub mod actor;
pub mod classifier;
pub mod demo;
pub mod encoder;
pub mod eval;
pub mod export;
pub mod inspect;
pub mod plan;
pub mod plot;
pub mod progress;
pub mod render;
pub mod report;
pub mod rollout;
pub mod sweep;
pub mod teleop;
pub mod train;
pub mod view;

use std::path::PathBuf;

pub(crate) use crate::util::plural::count;

/// Where a command writes its recording.
#[derive(Debug, Clone)]
pub struct Output {
    pub path: PathBuf,
    /// Replace an existing file.
    pub overwrite: bool,
}

pub use crate::training::TrainSettings;

/// A command stopped by Ctrl-C after saving what it had.
#[derive(Debug, thiserror::Error)]
#[error("interrupted (Ctrl-C, or the person quit); {saved}")]
pub struct Interrupted {
    pub saved: String,
}

fn percent(part: usize, whole: usize) -> f64 {
    if whole == 0 { 0.0 } else { 100.0 * part as f64 / whole as f64 }
}
