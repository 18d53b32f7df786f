//! Raw command-line arguments, exactly as clap parses them. Nothing here is validated beyond
//! syntax; `cli::resolve` turns them into the settings the commands run from.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(name = "pact", version, about = "Human-in-the-loop RL (HIL-SERL + PACT) for the Galaxea A1X")]
pub struct Args {
    #[command(subcommand)]
    pub command: CommandArgs,
}

#[derive(Debug, Subcommand)]
pub enum CommandArgs {
    /// Record demonstrations with the simulated operator into an MCAP file.
    Demo(DemoArgs),
    /// Run a scripted policy (random or biased) with the operator supervising, into MCAP.
    Rollout(RolloutArgs),
    /// Train a policy with RLPD-SAC, the simulated operator intervening (HIL-SERL).
    Train(TrainArgs),
    /// Evaluate a checkpoint's policy alone on held-out seeds.
    Eval(EvalArgs),
    /// Summarise a recording: episodes, steps, success and interventions.
    Inspect(InspectArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AlgoArg {
    /// RLPD-SAC with human interventions, the baseline.
    HilSerl,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BackendArg {
    Flex,
    Ndarray,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RuntimeArg {
    /// Actor and learner threads (HIL-SERL's layout).
    Async,
    /// One thread, a fixed number of learner steps per env step: reproducible from the seed.
    Sync,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Task to simulate (default: the config's, else insertion).
    #[arg(long)]
    pub task: Option<String>,
    #[arg(long, value_enum, default_value = "hil-serl")]
    pub algo: AlgoArg,
    /// TOML config file over the task's defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Env steps to train for (default: training.max_env_steps).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Demonstrations (MCAP from `pact demo`); recorded with the operator when absent.
    #[arg(long, value_name = "FILE")]
    pub demos: Option<PathBuf>,
    /// Run directory (default: runs/<task>-train, or a fresh -N suffix).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Continue the run whose checkpoint this is (a run directory or its checkpoint/).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "task"])]
    pub resume: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "async")]
    pub runtime: RuntimeArg,
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A checkpoint directory (or the run directory holding checkpoint/).
    #[arg(long, value_name = "DIR")]
    pub checkpoint: PathBuf,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Master seed of the evaluation seeds (default: the run's; never a training seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Record the evaluation episodes to this MCAP file.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    #[arg(long)]
    pub force: bool,
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

/// Options every simulation command shares.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Task to simulate (default: the config's, else insertion).
    #[arg(long)]
    pub task: Option<String>,
    /// TOML config file; anything it leaves out takes the task's embedded default.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Master seed (default: the config's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output MCAP file (default: runs/<task>-<command>.mcap, never overwriting).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Replace --out if it exists.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Successful demonstrations to record (default: the config's demo.episodes).
    #[arg(long)]
    pub episodes: Option<usize>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    Random,
    Biased,
}

#[derive(Debug, clap::Args)]
pub struct RolloutArgs {
    #[command(flatten)]
    pub run: RunArgs,
    #[arg(long, value_enum, default_value = "random")]
    pub policy: PolicyArg,
    #[arg(long, default_value_t = 5)]
    pub episodes: usize,
    /// Let the policy run alone (no operator).
    #[arg(long)]
    pub no_operator: bool,
}

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Read a truncated file (crash mid-recording) and show its complete episodes.
    #[arg(long)]
    pub recover: bool,
    /// Also print every step of this episode.
    #[arg(long, value_name = "N")]
    pub episode: Option<u64>,
}
