//! `pact export FILE.mcap --format lerobot`: a recording as a LeRobot dataset.

use std::path::PathBuf;

use super::count;
use crate::export::lerobot;

/// `pact export`: the recording and where its dataset goes.
#[derive(Debug, Clone)]
pub struct ExportSettings {
    pub file: PathBuf,
    pub options: crate::export::lerobot::LeRobotOptions,
}

pub fn run(settings: &ExportSettings) -> anyhow::Result<()> {
    let summary = lerobot::export(&settings.file, &settings.options)?;
    if let Some(truncation) = summary.truncation {
        println!(
            "warning: {} is truncated; {} of an unfinished episode were left out",
            settings.file.display(),
            count(truncation.dropped_steps as u64, "step")
        );
    }
    let cameras = match summary.cameras.as_slice() {
        [] => "no cameras".to_string(),
        names => {
            format!("cameras {}", names.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", "))
        }
    };
    println!(
        "{}: {}, {} at {} fps, {cameras}, in {} (LeRobotDataset v{})",
        settings.file.display(),
        count(summary.episodes as u64, "episode"),
        count(summary.frames as u64, "frame"),
        summary.fps,
        count(summary.data_files as u64, "data file"),
        &lerobot::CODEBASE_VERSION[1..],
    );
    if let Some(aside) = &summary.replaced {
        println!("--force: the earlier export that was there is now in {}", aside.display());
    }
    println!("-> {}", summary.out.display());
    Ok(())
}
