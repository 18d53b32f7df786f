//! Raw command-line arguments, exactly as clap parses them. Nothing here is validated beyond
//! syntax; `cli::resolve` turns them into the settings the commands run from.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(
    name = "pact",
    version = crate::util::LONG_VERSION,
    about = "Human-in-the-loop RL (HIL-SERL + PACT) for the Galaxea A1X"
)]
pub struct Args {
    #[command(subcommand)]
    pub command: CommandArgs,
}

#[derive(Debug, Subcommand)]
pub enum CommandArgs {
    /// Record demonstrations, the scripted operator's or a person's (--operator person), into
    /// an MCAP file.
    Demo(DemoArgs),
    /// Run a scripted policy (random or biased) with the operator supervising, into MCAP.
    Rollout(RolloutArgs),
    /// Train a policy (PACT by default, or HIL-SERL / an ablation), the simulated operator
    /// intervening.
    Train(TrainCommandArgs),
    /// Train as `pact train` does, with the actors in other processes or on other machines
    /// (`pact actor`), over gRPC.
    Learner(LearnerArgs),
    /// Act for a learner started with `pact learner`: the simulation or a real arm, the
    /// operator intervening; episodes are spooled to disk until the learner has checkpointed
    /// them.
    Actor(ActorArgs),
    /// Evaluate a checkpoint's policy alone on held-out seeds.
    Eval(EvalArgs),
    /// Summarise a recording: episodes, steps, success and interventions.
    Inspect(InspectArgs),
    /// The PACT progress model: train it on demonstrations, or plot it over an episode.
    #[command(subcommand)]
    Progress(ProgressArgs),
    /// The pixel encoder: pretrain its keypoint heads on simulated frames (cached).
    #[command(subcommand)]
    Encoder(EncoderArgs),
    /// A success classifier from both cameras' frames (HIL-SERL's reward on a real arm): train
    /// it on labelled episodes, or measure it on others.
    #[command(subcommand)]
    Classifier(ClassifierArgs),
    /// The paper's experiments in simulation: run (or reuse) the grid of trainings, then write
    /// report.md, results.json and figures with intervals over seeds.
    Report(ReportArgs),
    /// Drive the arm by hand with a teleoperation device, to check a setup.
    Teleop(TeleopArgs),
    /// Render the simulated wrist and side cameras over one expert episode, as PNG files.
    Render(RenderArgs),
    /// Watch the simulation in MuJoCo's viewer: a checkpoint's policy acting, a recording
    /// replayed, or a scripted policy; the operator supervising or not (build with
    /// `--features viewer`).
    View(ViewArgs),
    /// Learning curves of run directories as one PNG: success and intervention rate, Q and
    /// target Q, losses, temperature and entropy over env steps; runs that differ only in the
    /// seed drawn as a mean with a 95% band.
    Plot(PlotArgs),
    /// Convert a recording to another tool's dataset format: LeRobot's LeRobotDataset v3.0
    /// (parquet data and metadata, MP4 videos of the recorded cameras).
    Export(ExportArgs),
    /// The configuration: print it resolved, with every field's comment.
    #[command(subcommand)]
    Config(ConfigCommandArgs),
    /// Print a completion script for SHELL to stdout (e.g. `pact completions bash >
    /// ~/.local/share/bash-completion/completions/pact`).
    Completions(CompletionsArgs),
}

#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Watch this checkpoint's policy (its mean action) act; a checkpoint directory or the run
    /// directory holding checkpoint/. Its config is used (--task and --config are ignored).
    #[arg(long, value_name = "DIR", conflicts_with = "replay")]
    pub checkpoint: Option<PathBuf>,
    /// Replay a recording: each episode reset to its seed and driven by its executed actions,
    /// under the config it was recorded with.
    #[arg(long, value_name = "FILE.mcap")]
    pub replay: Option<PathBuf>,
    /// With --replay: only this episode.
    #[arg(long, value_name = "N", requires = "replay")]
    pub episode: Option<u64>,
    /// Without --checkpoint or --replay: the scripted policy that drives.
    #[arg(long, value_enum, default_value = "random")]
    pub policy: PolicyArg,
    /// The scripted operator supervises and takes over (a checkpoint's policy runs alone
    /// unless this is given; a scripted policy is supervised unless --no-operator is).
    #[arg(long, conflicts_with = "no_operator")]
    pub operator: bool,
    /// A scripted policy runs alone.
    #[arg(long)]
    pub no_operator: bool,
    /// Episodes to show (default: every episode of a replay, else 3).
    #[arg(long, value_parser = at_least_one())]
    pub episodes: Option<usize>,
    /// Playback speed relative to the control rate (2 = twice as fast as the arm would move).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// The burn backend a checkpoint's networks run on.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// Run directories (each with its config.toml and metrics.jsonl; running or crashed runs
    /// too).
    #[arg(required = true, value_name = "RUN_DIR")]
    pub runs: Vec<PathBuf>,
    /// The PNG to write (default: RUN_DIR/curves.png for one run, curves.png here for several).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Replace --out if it exists.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The MCAP recording (`pact demo`, `pact rollout`, `pact eval --record`, a training run's
    /// episodes.mcap).
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// The dataset format.
    #[arg(long, value_enum, default_value_t = ExportFormatArg::Lerobot)]
    pub format: ExportFormatArg,
    /// The dataset folder to write (default: the recording's name without .mcap, beside it).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace --out if it holds an earlier export.
    #[arg(long)]
    pub force: bool,
    /// Recorded camera frames: MP4 videos (needs FFmpeg), PNG images in the data files, or none.
    #[arg(long, value_enum, default_value_t = CameraExportArg::Video)]
    pub cameras: CameraExportArg,
    /// The video codec for --cameras video.
    #[arg(long, value_enum, default_value_t = VideoCodecArg::Av1)]
    pub video_codec: VideoCodecArg,
    /// Export a truncated recording's (crash mid-recording) complete episodes.
    #[arg(long)]
    pub recover: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormatArg {
    /// LeRobot's LeRobotDataset, format v3.0 (lerobot 0.4).
    Lerobot,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraExportArg {
    /// One MP4 per camera, the episodes back to back (LeRobot's video features).
    Video,
    /// PNG images in the data rows (LeRobot's image features); no encoder needed.
    Images,
    /// Leave the frames out.
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VideoCodecArg {
    /// AV1 (SVT-AV1), LeRobot's default.
    Av1,
    /// H.264 (x264).
    H264,
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommandArgs {
    /// Print the resolved configuration (shared defaults, the task's file, --config) as TOML
    /// with the comments that document each field; a value that differs from the shared
    /// default names the layer that set it. The output is itself a valid --config file.
    Show(ConfigArgs),
}

#[derive(Debug, clap::Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Frame size in pixels (square).
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Write the frames of every this many env steps.
    #[arg(long, default_value_t = 10)]
    pub every: usize,
    /// Output directory (default: runs/<task>-frames, or a fresh -N suffix).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct TeleopArgs {
    /// The teleoperation device (default: the config's intervention_device).
    #[arg(long, value_enum)]
    pub device: Option<DeviceArg>,
    /// What to drive: the simulation, the emulated arm, or the real A1X.
    #[arg(long, value_enum, default_value = "sim")]
    pub robot: RobotArg,
    /// TOML config file (the [spacemouse], [safety] and [a1x] settings, say).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The task whose scene the simulation shows (default: the config's, else insertion).
    #[arg(long, value_parser = task_names())]
    pub task: Option<String>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Show the simulation in MuJoCo's viewer while driving it (build with `--features viewer`).
    #[arg(long)]
    pub view: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AlgoArg {
    /// PACT: counterfactual critic correction and the preference loss.
    Pact,
    /// RLPD-SAC with human interventions, the baseline (every PACT part off).
    HilSerl,
    /// Ablation C1: PACT without the critic-side correction.
    PactNoCorrection,
    /// Ablation C2: PACT without the actor-side preference loss.
    PactNoPreference,
    /// HIL-SERL plus behaviour cloning of the operator's action at takeover states: the
    /// control that separates imitation from preference.
    HilSerlBc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RobotArg {
    /// The MuJoCo simulation.
    Sim,
    /// The real-arm path against the in-process emulated A1X.
    A1xEmulated,
    /// The real A1X over SocketCAN (build with `--features socketcan`).
    A1x,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DeviceArg {
    /// A 3Dconnexion SpaceMouse (hidraw).
    Spacemouse,
    /// A gamepad (evdev; `[gamepad]` in the config maps it).
    Gamepad,
    /// The terminal's keyboard (simulation and the emulated arm only).
    Keyboard,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BackendArg {
    /// burn-flex (the faster here, measured by `cargo bench --bench learner`).
    Flex,
    /// burn-ndarray (deprecated in burn 0.22); needs a build with `--features ndarray`.
    Ndarray,
    /// burn-wgpu on the default GPU adapter (Vulkan on Linux); needs a build with `--features wgpu`.
    Wgpu,
    /// burn-cuda on the first CUDA GPU; needs a build with `--features cuda`.
    Cuda,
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
    #[command(flatten)]
    pub config: ConfigArgs,
    /// The algorithm: PACT, the HIL-SERL baseline, an ablation, or the imitation control.
    #[arg(long, value_enum, default_value = "pact")]
    pub algo: AlgoArg,
    /// What to drive: the MuJoCo simulation, or the real-arm path (A1X driver, CAN frames,
    /// safety layer) against the emulated arm, in real time (default: the config's robot).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
    /// A trained progress model (from `pact progress train`); trained on the demos when absent.
    #[arg(long, value_name = "DIR")]
    pub progress_model: Option<PathBuf>,
    /// A success classifier (from `pact classifier train`): its judgement of the frames after
    /// each step is the reward and the episode's success, the env's own judge logged beside it
    /// (default: the config's classifier.reward_model).
    #[arg(long, value_name = "DIR")]
    pub reward_classifier: Option<PathBuf>,
    /// What the policy, critics and progress model observe: the task state, or the cameras'
    /// frames and proprioception (default: the config's vision.observations). Not with
    /// --resume (a run keeps what it observes) or --demos (files carry no frames to encode).
    #[arg(long, value_enum)]
    pub obs: Option<ObsArg>,
    /// Who demonstrates and supervises: the expert operator, the fallible human-like one, the
    /// watcher who notices only what the arm does, or a person (default: the config's
    /// operator.profile). Not with --resume.
    #[arg(long, value_enum)]
    pub operator: Option<OperatorArg>,
    #[command(flatten)]
    pub person: PersonArgs,
    /// Env steps to train for (default: training.max_env_steps). The episode in progress at
    /// the budget is finished, so a run ends up to one episode past it.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Demonstrations (MCAP from `pact demo`); recorded with the operator when absent.
    #[arg(long, value_name = "FILE")]
    pub demos: Option<PathBuf>,
    /// Run directory (default: runs/<task>-train, or a fresh -N suffix); `--out` names it too,
    /// as every other command's output.
    #[arg(long, value_name = "DIR", visible_alias = "out")]
    pub run_dir: Option<PathBuf>,
    /// Continue the run whose checkpoint this is (a run directory or its checkpoint/).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "task"])]
    pub resume: Option<PathBuf>,
    /// Start over in a --run-dir that already holds a run: its content is moved aside to
    /// <DIR>-replaced (never deleted). Without it such a directory is refused.
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// The burn backend the networks run on.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

/// `pact train`: a run's options, and how its actors run in this process.
#[derive(Debug, clap::Args)]
pub struct TrainCommandArgs {
    #[command(flatten)]
    pub train: TrainArgs,
    /// Simulated actors feeding the learner, each with its own env and seeds; the env steps
    /// are their total (async runtime; default: training.actors).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Actor and learner threads in this process (async, the default) or one reproducible
    /// thread (sync).
    #[arg(long, value_enum)]
    pub runtime: Option<RuntimeArg>,
    /// Do nothing, successfully, where --run-dir already holds this run (task, algorithm,
    /// seed, budget) finished with its final evaluation: a scheduler's requeue or a second
    /// submission of a grid keeps the finished run. Not with --resume.
    #[arg(long, requires = "run_dir", conflicts_with = "resume")]
    pub skip_if_finished: bool,
    /// Where --run-dir holds this run (the same config) with a checkpoint the sync runtime took
    /// between episodes (a killed run's last periodic one; a stopped run's, whose own is
    /// inside an episode, kept in checkpoint-exact/), resume it from there: it goes on exactly
    /// as the uninterrupted run would have. Otherwise (no such checkpoint, another config) it
    /// starts as without this option (with --force, the old run moved aside first). Sync
    /// runtime only.
    #[arg(long, requires = "run_dir", conflicts_with = "resume")]
    pub resume_if_exact: bool,
}

#[derive(Debug, clap::Args)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub train: TrainArgs,
    /// Address to serve actors on.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:50051")]
    pub listen: std::net::SocketAddr,
    /// The run's token, which every actor must present (else --token-file, else PACT_TOKEN).
    #[arg(long)]
    pub token: Option<String>,
    /// A file whose first line is the token.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// TLS: the server's certificate chain, PEM (with --tls-key); plaintext without.
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// TLS: the server's private key, PEM.
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct ActorArgs {
    /// The learner's URL: http://HOST:PORT, or https:// with TLS.
    #[arg(long, value_name = "URL")]
    pub learner: String,
    /// The run's token (else --token-file, else PACT_TOKEN).
    #[arg(long)]
    pub token: Option<String>,
    /// A file whose first line is the token.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// What this actor drives (default: the learner's config's robot).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
    /// Where the run's success classifier is on this machine (default: the path in the
    /// learner's config, classifier.reward_model).
    #[arg(long, value_name = "DIR")]
    pub reward_classifier: Option<PathBuf>,
    /// Who supervises this actor's episodes (default: the learner's config's operator).
    #[arg(long, value_enum)]
    pub operator: Option<OperatorArg>,
    #[command(flatten)]
    pub person: PersonArgs,
    /// Rejoin as this actor id (a restarted actor with its spool); default: a new id.
    #[arg(long)]
    pub actor_id: Option<u32>,
    /// A config file this actor expects: refused by the learner if it differs (the learner's
    /// config is used either way).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Where episodes wait until the learner has checkpointed them (one folder per actor id).
    #[arg(long, value_name = "DIR")]
    pub spool: Option<PathBuf>,
    /// With a real arm, episodes spooled while the learner is unreachable before the actor
    /// stops acting too.
    #[arg(long, default_value_t = 200)]
    pub spool_max_episodes: usize,
    /// TLS: the CA certificate the learner's is checked against, PEM.
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// TLS: the name the learner's certificate must carry (default: the URL's host).
    #[arg(long)]
    pub tls_domain: Option<String>,
    /// The burn backend the networks run on.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A checkpoint directory (or the run directory holding checkpoint/).
    #[arg(long, value_name = "DIR")]
    pub checkpoint: PathBuf,
    /// Evaluation episodes, each on its own held-out seed.
    #[arg(long, default_value_t = 50, value_parser = at_least_one())]
    pub episodes: usize,
    /// Master seed of the evaluation seeds (default: the run's; never a training seed).
    #[arg(long, value_parser = seed())]
    pub seed: Option<u64>,
    /// Record the evaluation episodes to this MCAP file (with the cameras' frames as
    /// foxglove.CompressedImage, every `vision.record_frames_every_steps` steps).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Write the evaluation episodes as an animated GIF from one camera.
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
    /// The camera the video shows.
    #[arg(long, value_enum, default_value = "side")]
    pub video_camera: CameraArg,
    /// Overwrite existing --record / --video files.
    #[arg(long)]
    pub force: bool,
    /// A person watches in real time (--device), judges each episode with the success,
    /// failure and reset keys, and may take over (such an episode is no success of the
    /// policy's); without it the task's rule judges and nobody takes over.
    #[arg(long, value_enum)]
    pub operator: Option<WatcherArg>,
    #[command(flatten)]
    pub person: PersonArgs,
    /// The burn backend the networks run on.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
    /// What to evaluate on (default: the robot the checkpoint was trained on).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
    /// A success classifier (from `pact classifier train`): its judgement of the frames after
    /// each step is the reward and the episode's success, the env's own judge logged beside it
    /// (default: the run's classifier.reward_model).
    #[arg(long, value_name = "DIR")]
    pub reward_classifier: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OperatorArg {
    /// The task expert's corrections, every deviation caught after the reaction delay.
    Expert,
    /// Variable and missed reactions, needless takeovers, noisy partly misdirected
    /// corrections, early handbacks (`[operator.human_like]`).
    HumanLike,
    /// A person watching what the arm does: deviations noticed from the executed motion only,
    /// after a notice delay and a reaction time, with the human-like corrections
    /// (`[operator.watcher]`).
    Watcher,
    /// You, with --device (keyboard, gamepad or SpaceMouse), in real time: take over by moving
    /// the device, mark success, failure or reset, pause, quit (`[person]`).
    Person,
}

/// Who may watch an evaluation besides the task's rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WatcherArg {
    /// You, with --device, in real time.
    Person,
}

/// How the person operates (`--operator person`, or the real arm).
#[derive(Debug, Clone, clap::Args)]
pub struct PersonArgs {
    /// The person's device (default: the config's intervention_device).
    #[arg(long, value_enum)]
    pub device: Option<DeviceArg>,
    /// Replay the device input recorded in FILE (by --record-device-events, or written by
    /// hand: JSON lines, see the README) instead of reading the device, on a virtual clock:
    /// each input lands on the same control step on every run.
    #[arg(long, value_name = "FILE")]
    pub device_events: Option<PathBuf>,
    /// Record the device's input, timed, to FILE (a new file) for --device-events.
    #[arg(long, value_name = "FILE", conflicts_with = "device_events")]
    pub record_device_events: Option<PathBuf>,
    /// Watch the simulation in MuJoCo's viewer, the session's status over it (who has the arm,
    /// the episode, the time left, takeovers, the last outcome); build with `--features
    /// viewer`; `pact train` with `--runtime sync` (the window lives on the main thread).
    #[arg(long)]
    pub view: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ObsArg {
    /// The privileged task state.
    State,
    /// Camera frames and proprioception only.
    Pixels,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraArg {
    /// On the gripper, looking along the tool.
    Wrist,
    /// Beside the table, looking at the workspace.
    Side,
}

/// Where a run's config comes from: the options `cli::resolve_config` reads.
#[derive(Debug, Default, clap::Args)]
pub struct ConfigArgs {
    /// Task to simulate (default: the config's, else insertion).
    #[arg(long, value_parser = task_names())]
    pub task: Option<String>,
    /// TOML config file; anything it leaves out takes the task's embedded default.
    #[arg(long = "config", id = "config", value_name = "FILE")]
    pub file: Option<PathBuf>,
    /// Master seed (default: the config's).
    #[arg(long, value_parser = seed())]
    pub seed: Option<u64>,
}

/// Options every recording command shares.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// What to drive: the MuJoCo simulation, the real-arm path against the emulated arm, or
    /// the real A1X with a SpaceMouse operator (default: the config's robot).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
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
    #[arg(long, value_parser = at_least_one())]
    pub episodes: Option<usize>,
    /// Who demonstrates: the scripted expert, or a person with --device (default: the
    /// config's operator.profile).
    #[arg(long, value_enum)]
    pub operator: Option<OperatorArg>,
    /// What the demonstrations are for: a state run, or a pixel run (each step then keeps
    /// both cameras' frames). On the arm, every task but insertion takes pixels (default:
    /// the config's vision.observations).
    #[arg(long, value_enum)]
    pub obs: Option<ObsArg>,
    #[command(flatten)]
    pub person: PersonArgs,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    /// Uniform random actions.
    Random,
    /// Drifts sideways and up, so the operator has to take over.
    Biased,
}

#[derive(Debug, clap::Args)]
pub struct RolloutArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// The scripted policy that drives.
    #[arg(long, value_enum, default_value = "random")]
    pub policy: PolicyArg,
    /// Episodes to run.
    #[arg(long, default_value_t = 5, value_parser = at_least_one())]
    pub episodes: usize,
    /// Let the policy run alone (no operator).
    #[arg(long)]
    pub no_operator: bool,
}

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The MCAP recording, or a training run's directory (its episode logs read as one: a
    /// resumed run's episodes in order, each once).
    pub file: PathBuf,
    /// Read a truncated file (crash mid-recording) and show its complete episodes.
    #[arg(long)]
    pub recover: bool,
    /// Also print every step of this episode.
    #[arg(long, value_name = "N")]
    pub episode: Option<u64>,
}

#[derive(Debug, Subcommand)]
pub enum ProgressArgs {
    /// Train f_psi on demonstrations and report its fit (and, with --holdout, held-out demos).
    Train(ProgressTrainArgs),
    /// Plot f_psi's predicted progress over one episode of a recording, with the detected
    /// segments and the interventions marked (PNG).
    Inspect(ProgressInspectArgs),
}

#[derive(Debug, Subcommand)]
pub enum ClassifierArgs {
    /// Train on labelled episodes with frames (a success is the frames after a step that ended
    /// its episode as one: the task's rule in simulation, the person's mark on the arm), the
    /// threshold chosen on the last episodes for precision.
    Train(ClassifierTrainArgs),
    /// Precision and recall at the saved threshold on other labelled episodes.
    Eval(ClassifierEvalArgs),
}

#[derive(Debug, clap::Args)]
pub struct ClassifierTrainArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Labelled recordings with both cameras (default: classifier.episodes demonstrations and
    /// classifier.rollouts random-policy rollouts recorded in simulation into the output
    /// directory).
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub recordings: Vec<PathBuf>,
    /// Output directory (default: runs/<task>-classifier, or a fresh -N suffix).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace a classifier already in the output directory.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, clap::Args)]
pub struct ClassifierEvalArgs {
    /// The classifier's directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Labelled recordings (default: --episodes demonstrations and --rollouts random-policy
    /// rollouts of the classifier's task recorded in simulation on seeds its training never
    /// drew).
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub recordings: Vec<PathBuf>,
    #[arg(long, default_value_t = 20, value_parser = at_least_one())]
    pub episodes: usize,
    /// Rollouts of a random policy alone (no operator) recorded beside the demonstrations
    /// (default: the config's classifier.rollouts).
    #[arg(long, value_name = "N")]
    pub rollouts: Option<usize>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

#[derive(Debug, Subcommand)]
pub enum EncoderArgs {
    /// Train the keypoint heads once on simulated frames of every task (no labels, no
    /// simulator state), into the cache `pact train --obs pixels` reads, and draw their
    /// keypoints on an expert episode of --task.
    Pretrain(EncoderPretrainArgs),
}

#[derive(Debug, clap::Args)]
pub struct EncoderPretrainArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Output directory (default: the cache's entry for these settings).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Train again even if the entry exists.
    #[arg(long)]
    pub force: bool,
    /// The burn backend the networks run on.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendArg,
}

#[derive(Debug, clap::Args)]
pub struct ProgressTrainArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Demonstrations (MCAP); recorded with the operator into the output directory when absent.
    #[arg(long, value_name = "FILE")]
    pub demos: Option<PathBuf>,
    /// Keep the last N demonstrations out of training and report the fit on them.
    #[arg(long, default_value_t = 0)]
    pub holdout: usize,
    /// What the model observes: the task state, or the cameras' frames and proprioception
    /// (demos are then recorded with the cameras, and --demos is refused).
    #[arg(long, value_enum)]
    pub obs: Option<ObsArg>,
    /// Output directory (default: runs/<task>-progress, or a fresh -N suffix).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct ProgressInspectArgs {
    /// An MCAP recording (a training run's episodes.mcap, a rollout or demos).
    pub file: PathBuf,
    /// The progress model: its directory, or a run directory holding progress/.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Episode to plot (default: the first with a takeover, else the first).
    #[arg(long, value_name = "N")]
    pub episode: Option<u64>,
    /// Output PNG (default: next to the recording, <stem>-episode-<N>-progress.png).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Read a truncated recording (crash mid-recording) up to its last complete episode.
    #[arg(long)]
    pub recover: bool,
}

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Tasks, comma-separated (default: all five).
    #[arg(long = "tasks", alias = "task", value_delimiter = ',', value_parser = task_names())]
    pub tasks: Vec<String>,
    /// TOML config file every run starts from (layered over each task's embedded config).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Algorithms to compare.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "pact,hil-serl,pact-no-correction,pact-no-preference,hil-serl-bc"
    )]
    pub algos: Vec<AlgoArg>,
    /// Tasks the ablations (pact-no-correction, pact-no-preference) and hil-serl-bc run on
    /// (Table 4).
    #[arg(long, value_delimiter = ',', default_value = "insertion")]
    pub ablation_tasks: Vec<String>,
    /// Seeds per (task, algorithm): 0 to N - 1 (default 10; 2 with --quick).
    #[arg(long, value_name = "N")]
    pub seeds: Option<u64>,
    /// Env steps per run, every task (default: the report's budget per task).
    #[arg(long)]
    pub steps: Option<u64>,
    /// A small grid (2 seeds, short budgets) that writes every table and figure in minutes.
    #[arg(long)]
    pub quick: bool,
    /// What the learned models observe.
    #[arg(long, value_enum, default_value = "state")]
    pub obs: ObsArg,
    /// Who supervises the runs (default: each task config's operator.profile, the expert).
    #[arg(long, value_enum)]
    pub operator: Option<OperatorArg>,
    /// One grid per value of a config key, side by side in one report: KEY=V1,V2,... (e.g.
    /// operator.watcher.notice_delay_s=0.3,1,2); each value's grid in OUT/KEY=V/.
    #[arg(long, value_name = "KEY=V1,V2,...")]
    pub sweep: Option<String>,
    /// Runs at once (each is one process on one core, in the reproducible sync runtime).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Output directory: one run directory per (task, algorithm, seed), the report beside.
    #[arg(long, value_name = "DIR", default_value = "runs/report")]
    pub out: PathBuf,
    /// Write the grid as a plan for a scheduler instead of running it, DIR its output:
    /// DIR/plan.jsonl (each run's `pact train` command), DIR/commands.txt (one command per
    /// line, for GNU parallel) and DIR/slurm.sh (a Slurm job array). Then `--collect DIR`.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "jobs"])]
    pub plan: Option<PathBuf>,
    /// Write the report of the plan in DIR (written by --plan, or by a local grid into its
    /// --out as it starts) from the runs that have finished, and say which are not finished
    /// and how to resubmit only those. The grid is the plan's.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with_all = [
            "plan", "tasks", "config", "algos", "ablation_tasks", "seeds", "steps", "quick",
            "obs", "operator", "sweep", "jobs", "out",
        ]
    )]
    pub collect: Option<PathBuf>,
}

/// The five task names, for `--task`'s help, its completions and its check.
fn task_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(crate::task::TaskName::ALL.map(|t| t.as_str()))
}

/// A seed as a config file can hold it: TOML integers are signed 64-bit.
fn seed() -> clap::builder::RangedU64ValueParser<u64> {
    clap::builder::RangedU64ValueParser::<u64>::new().range(0..=i64::MAX as u64)
}

/// A count that must be at least 1 (`--episodes 0` would measure nothing and say it did).
fn at_least_one() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(1..)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn train(argv: &[&str]) -> Result<TrainArgs, clap::Error> {
        let args = Args::try_parse_from(["pact", "train"].iter().chain(argv))?;
        match args.command {
            CommandArgs::Train(train) => Ok(train.train),
            other => panic!("parsed as {other:?}"),
        }
    }

    #[test]
    fn learner_takes_no_in_process_runtime_options() {
        for flag in [["--actors", "2"], ["--runtime", "sync"]] {
            let argv = ["pact", "learner", "--token", "0123456789", flag[0], flag[1]];
            let error = Args::try_parse_from(argv).unwrap_err().to_string();
            assert!(error.contains("unexpected argument"), "{flag:?}: {error}");
        }
        let argv = ["pact", "train", "--actors", "2", "--runtime", "async"];
        assert!(Args::try_parse_from(argv).is_ok());
    }

    #[test]
    fn task_flags_take_the_five_tasks_and_list_them() {
        assert_eq!(
            train(&["--task", "pick-place"]).unwrap().config.task.as_deref(),
            Some("pick-place")
        );
        let error = train(&["--task", "juggling"]).unwrap_err().to_string();
        for task in crate::task::TaskName::ALL {
            assert!(error.contains(task.as_str()), "{error}");
        }
        let teleop = Args::try_parse_from(["pact", "teleop", "--task", "press"]);
        assert!(teleop.is_ok());
    }

    #[test]
    fn a_seed_past_what_a_config_holds_is_refused_by_its_flag() {
        let error = train(&["--seed", "18446744073709551615"]).unwrap_err().to_string();
        assert!(error.contains("--seed") && error.contains("9223372036854775807"), "{error}");
        assert_eq!(
            train(&["--seed", "9223372036854775807"]).unwrap().config.seed,
            Some(i64::MAX as u64)
        );
    }

    #[test]
    fn zero_episodes_are_refused_where_they_would_measure_nothing() {
        for command in [&["eval", "--checkpoint", "run"][..], &["demo"], &["rollout"]] {
            let argv = ["pact"].iter().chain(command).chain(&["--episodes", "0"]);
            let error = Args::try_parse_from(argv).unwrap_err().to_string();
            assert!(error.contains("0 is not in 1.."), "{command:?}: {error}");
            let argv = ["pact"].iter().chain(command).chain(&["--episodes", "1"]);
            assert!(Args::try_parse_from(argv).is_ok(), "{command:?}");
        }
    }

    #[test]
    fn the_shared_config_options_parse_into_config_args() {
        let train = train(&["--task", "press", "--config", "my.toml", "--seed", "7"]).unwrap();
        assert_eq!(train.config.task.as_deref(), Some("press"));
        assert_eq!(train.config.file.as_deref(), Some(std::path::Path::new("my.toml")));
        assert_eq!(train.config.seed, Some(7));
    }

    #[test]
    fn resume_refuses_a_new_config_or_task_but_takes_a_seed() {
        for other in [["--config", "my.toml"], ["--task", "press"]] {
            let err = train(&["--resume", "runs/x", other[0], other[1]]).unwrap_err();
            assert_eq!(err.kind(), clap::error::ErrorKind::ArgumentConflict, "{other:?}");
        }
        let train = train(&["--resume", "runs/x", "--seed", "3"]).unwrap();
        assert_eq!(
            (train.resume.as_deref(), train.config.seed),
            (Some(std::path::Path::new("runs/x")), Some(3))
        );
    }
}
