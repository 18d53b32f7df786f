//! The commands, each run from validated settings (never from clap types).

pub mod actor;
pub mod demo;
pub mod encoder;
pub mod eval;
pub mod export;
pub mod inspect;
pub mod plot;
pub mod progress;
pub mod render;
pub mod report;
pub mod rollout;
pub mod teleop;
pub mod train;
pub mod view;

use std::path::PathBuf;

use crate::config::Config;
use crate::rollout::policy::ScriptedPolicy;
pub(crate) use crate::util::plural::count;

/// Where a command writes its recording.
#[derive(Debug, Clone)]
pub struct Output {
    pub path: PathBuf,
    /// Replace an existing file.
    pub overwrite: bool,
}

/// `pact plot`: the run directories and the PNG to write.
#[derive(Debug, Clone)]
pub struct PlotSettings {
    pub runs: Vec<PathBuf>,
    pub output: Output,
}

#[derive(Debug, Clone)]
pub struct DemoSettings {
    pub config: Config,
    pub output: Output,
}

#[derive(Debug, Clone)]
pub struct RolloutSettings {
    pub config: Config,
    pub output: Output,
    pub policy: ScriptedPolicy,
    pub episodes: usize,
    /// The scripted operator watches and may take over.
    pub supervised: bool,
}

pub use crate::training::TrainSettings;

/// What `pact view` shows.
#[derive(Debug, Clone)]
pub enum ViewSource {
    /// A checkpoint's policy, its mean action.
    Checkpoint { dir: PathBuf, device: burn::tensor::Device },
    /// A recording's episodes (all, or one), re-simulated from their seeds and actions.
    Replay { path: PathBuf, episode: Option<u64> },
    /// A scripted policy.
    Scripted(ScriptedPolicy),
}

#[derive(Debug, Clone)]
pub struct ViewSettings {
    pub config: Config,
    pub source: ViewSource,
    /// The scripted operator supervises (not for replays).
    pub supervised: bool,
    pub episodes: Option<usize>,
    pub speed: f64,
}

#[derive(Debug, Clone)]
pub struct EvalSettings {
    /// The checkpoint's own config (with any --seed applied).
    pub config: Config,
    pub checkpoint: PathBuf,
    pub episodes: usize,
    pub record: Option<Output>,
    pub video: Option<VideoOutput>,
    pub device: burn::tensor::Device,
}

/// A GIF of one camera's view.
#[derive(Debug, Clone)]
pub struct VideoOutput {
    pub output: Output,
    pub camera: crate::camera::CameraName,
}

#[derive(Debug, Clone)]
pub struct RenderSettings {
    pub config: Config,
    /// Square frame size, pixels.
    pub size: u32,
    /// Frames of every this many env steps are written.
    pub every: usize,
    pub out: PathBuf,
}

/// `pact export`: the recording and where its dataset goes.
#[derive(Debug, Clone)]
pub struct ExportSettings {
    pub file: PathBuf,
    pub options: crate::export::lerobot::LeRobotOptions,
}

#[derive(Debug, Clone)]
pub struct InspectSettings {
    pub file: PathBuf,
    pub recover: bool,
    pub episode: Option<u64>,
}

#[derive(Debug, Clone)]
pub struct EncoderPretrainSettings {
    pub config: Config,
    /// The entry to write; unset, the cache's entry for the config's key.
    pub out: Option<PathBuf>,
    /// Train again even if the entry exists.
    pub force: bool,
    pub device: burn::tensor::Device,
}

#[derive(Debug, Clone)]
pub struct ProgressTrainSettings {
    pub config: Config,
    /// Demonstrations; recorded into `out/demos.mcap` when absent.
    pub demos: Option<PathBuf>,
    /// The last `holdout` demonstrations are kept out of training and evaluated on.
    pub holdout: usize,
    pub out: PathBuf,
}

#[derive(Debug, Clone)]
pub struct ProgressInspectSettings {
    pub file: PathBuf,
    /// The progress model's directory.
    pub model: PathBuf,
    pub episode: Option<u64>,
    pub out: PathBuf,
    pub recover: bool,
}

#[derive(Debug, Clone)]
pub struct ReportSettings {
    pub tasks: Vec<crate::task::TaskName>,
    /// Config file every run starts from (passed on to `pact train`).
    pub config: Option<PathBuf>,
    pub algos: Vec<crate::pact::Algo>,
    /// Where the ablations (C1, C2) run; the other algorithms run on every task.
    pub ablation_tasks: Vec<crate::task::TaskName>,
    /// Seeds 0..seeds per (task, algorithm).
    pub seeds: u64,
    /// Env steps per run for every task; `None`: the report's budget per task.
    pub steps: Option<u64>,
    /// The small grid.
    pub quick: bool,
    pub observations: crate::vision::ObservationMode,
    /// Overrides every run's operator profile.
    pub operator: Option<crate::task::operator::OperatorProfile>,
    pub jobs: usize,
    pub out: PathBuf,
}

#[derive(Debug, Clone)]
pub struct TeleopSettings {
    /// With `robot` set to what to drive.
    pub config: Config,
    pub seconds: Option<f64>,
    /// Show the simulation in MuJoCo's viewer (feature `viewer`; simulation only).
    pub view: bool,
}

/// A command stopped by Ctrl-C after saving what it had.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by Ctrl-C; {saved}")]
pub struct Interrupted {
    pub saved: String,
}

fn percent(part: usize, whole: usize) -> f64 {
    if whole == 0 { 0.0 } else { 100.0 * part as f64 / whole as f64 }
}
