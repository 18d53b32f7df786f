//! Checkpoints: everything a run needs to continue exactly where it stopped: the four networks
//! (online actor, critics, target critics, temperature; plus the grasp critic and its target
//! for learned-gripper tasks, and the policy average where `extensions.policy_average_rate` keeps
//! one), the optimiser states (three, four with a grasp critic), both replay buffers (with
//! their PACT segment labels), the preference buffer, the normaliser, the counters
//! and the config; in pixel mode also the frozen pixel encoder the states came from
//! (`pixel_encoder.json`), so an evaluation sees what training saw.
//!
//! Written atomically: into `<dir>.partial`, then renamed over `<dir>` (the previous checkpoint
//! is moved aside to `<dir>.old` first and removed last), so at any instant one complete
//! checkpoint exists; when a crash between the two renames leaves only `<dir>.old`, loading
//! uses it. Every file's size and CRC-32 are in `manifest.json`, written last; loading checks
//! each file against it before reading anything, and names the one that differs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::module::Module;
use serde::{Deserialize, Serialize};

use crate::env::ROBOT_STATE_DIM;
use crate::nn::Normalizer;
use crate::pact::preference::PreferenceBuffer;
use crate::rl::replay::ReplayBuffer;
use crate::training::learner::Learner;
use crate::vision::observation::{ENCODER_FILE, PixelEncoder};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot write checkpoint {path}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {path}: {detail}")]
    Invalid { path: PathBuf, detail: String },
}

/// Why a checkpoint could not be loaded into a learner built for it.
#[derive(Debug, thiserror::Error)]
pub enum LoadLearnerError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("the env its config describes: {0}")]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Replay(#[from] crate::rl::replay::ReplayError),
}

/// Counters and metadata (state.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    pub pact_version: String,
    pub config_toml: String,
    pub env_steps: u64,
    pub episodes: u64,
    pub learner_steps: u64,
    pub normalizer: Normalizer,
    /// Episodes received from each actor (by actor id), so a resumed run's actors go on where
    /// theirs left off, without repeating or skipping an episode. Empty in checkpoints from
    /// before several actors: all `episodes` were actor 0's.
    #[serde(default)]
    pub receipts: std::collections::BTreeMap<u32, u64>,
    /// The run's wall-clock seconds up to this checkpoint, over every process that trained it
    /// (0 in checkpoints from before it was kept).
    #[serde(default)]
    pub wall_s: f64,
    /// The first periodic evaluation at >= 90% success before this checkpoint, so a resumed
    /// run reports when it first got there.
    #[serde(default)]
    pub reached_90: Option<crate::training::Milestone>,
    /// Taken by the sync runtime between two episodes (every periodic checkpoint, and the last
    /// of a run that reached its budget), not by a stop inside an episode nor by the async
    /// runtime: the run resumed from it goes on exactly as the uninterrupted run would have.
    /// `false` in checkpoints from before it was recorded.
    #[serde(default)]
    pub resumes_exactly: bool,
}

impl CheckpointState {
    /// Episodes received per actor; a checkpoint from before several actors counts all its
    /// episodes as actor 0's.
    pub fn receipts(&self) -> std::collections::BTreeMap<u32, u64> {
        match (self.receipts.is_empty(), self.episodes) {
            (true, episodes) if episodes > 0 => [(0, episodes)].into(),
            _ => self.receipts.clone(),
        }
    }
}

/// The checkpoint's table of contents (manifest.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub pact_version: String,
    /// File name -> its size and checksum.
    pub files: std::collections::BTreeMap<String, FileDigest>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileDigest {
    pub bytes: u64,
    pub crc32: u32,
}

const MANIFEST: &str = "manifest.json";

/// A file's size and CRC-32.
pub fn digest_file(path: &Path) -> Result<FileDigest, CheckpointError> {
    use std::io::Read;
    let mut file =
        std::fs::File::open(path).map_err(|e| invalid(path, format!("cannot read: {e}")))?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file.read(&mut buffer).map_err(|e| invalid(path, format!("cannot read: {e}")))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
        bytes += n as u64;
    }
    Ok(FileDigest { bytes, crc32: hasher.finalize() })
}

/// Writes the manifest of every file now in `dir`.
fn write_manifest(dir: &Path) -> Result<(), CheckpointError> {
    let mut files = std::collections::BTreeMap::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        let name =
            path.file_name().expect("a directory entry has a name").to_string_lossy().into_owned();
        files.insert(name, digest_file(&path)?);
    }
    write_json(
        &dir.join(MANIFEST),
        &Manifest { pact_version: env!("CARGO_PKG_VERSION").into(), files },
    )
}

/// Checks every file the manifest lists (and that nothing it needs is missing).
pub fn verify(dir: &Path) -> Result<Manifest, CheckpointError> {
    let path = dir.join(MANIFEST);
    if !path.is_file() {
        return Err(invalid(
            dir,
            "no manifest.json: not a complete checkpoint (or one from a pact before checksums)",
        ));
    }
    let manifest: Manifest = read_json(&path)?;
    for (name, expected) in &manifest.files {
        let file = dir.join(name);
        if !file.is_file() {
            return Err(invalid(&file, "listed in manifest.json but missing"));
        }
        let found = digest_file(&file)?;
        if found != *expected {
            return Err(invalid(
                &file,
                format!(
                    "corrupt: {} bytes with CRC-32 {:08x}, manifest.json says {} bytes with {:08x}",
                    found.bytes, found.crc32, expected.bytes, expected.crc32
                ),
            ));
        }
    }
    Ok(manifest)
}

/// The checkpoint to read at `dir`: `dir` itself, or the `.old` a save interrupted between
/// its two renames left behind.
pub fn resolve(dir: &Path) -> PathBuf {
    let old = dir.with_extension("old");
    if !dir.is_dir() && old.is_dir() { old } else { dir.to_path_buf() }
}

const NETWORKS: [&str; 4] = ["actor", "critics", "target_critics", "temperature"];
/// The grasp critic's networks, in checkpoints of learned-gripper tasks.
const GRASP_NETWORKS: [&str; 2] = ["grasp_critic", "grasp_target"];

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.to_path_buf(), source }
}

fn invalid(path: &Path, detail: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid { path: path.to_path_buf(), detail: detail.to_string() }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut writer = std::io::BufWriter::new(file);
    serde_json::to_writer(&mut writer, value).map_err(|e| invalid(path, e))?;
    let file = writer.into_inner().map_err(|e| invalid(path, e))?;
    file.sync_all().map_err(io(path))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CheckpointError> {
    let text = std::fs::read(path).map_err(|source| CheckpointError::Invalid {
        path: path.to_path_buf(),
        detail: format!("cannot read: {source}"),
    })?;
    serde_json::from_slice(&text)
        .map_err(|e| invalid(path, format!("not a valid checkpoint file: {e}")))
}

/// Saves `learner` and `state` as `dir`, atomically.
pub fn save(dir: &Path, learner: &Learner, state: &CheckpointState) -> Result<(), CheckpointError> {
    let partial = dir.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(io(&partial))?;
    let sac = &learner.sac;
    let network = |name: &str| partial.join(format!("{name}.bpk"));
    let record_error = |path: PathBuf| move |e: burn::store::RecordError| invalid(&path, e);
    sac.actor.clone().save_file(network("actor")).map_err(record_error(network("actor")))?;
    sac.critics.clone().save_file(network("critics")).map_err(record_error(network("critics")))?;
    sac.target_critics
        .clone()
        .save_file(network("target_critics"))
        .map_err(record_error(network("target_critics")))?;
    sac.temperature
        .clone()
        .save_file(network("temperature"))
        .map_err(record_error(network("temperature")))?;
    if let Some(grasp) = &sac.grasp {
        grasp
            .network
            .clone()
            .save_file(network("grasp_critic"))
            .map_err(record_error(network("grasp_critic")))?;
        grasp
            .target
            .clone()
            .save_file(network("grasp_target"))
            .map_err(record_error(network("grasp_target")))?;
    }
    if let Some(average) = &sac.policy_average {
        average
            .actor
            .clone()
            .save_file(network("actor_average"))
            .map_err(record_error(network("actor_average")))?;
        if let Some(grasp) = &average.grasp {
            grasp
                .clone()
                .save_file(network("grasp_average"))
                .map_err(record_error(network("grasp_average")))?;
        }
    }
    for (name, optimizer) in sac.optimizers() {
        let path = partial.join(format!("{name}_optimizer.bpk"));
        optimizer.save(&path).map_err(record_error(path.clone()))?;
    }
    write_json(&partial.join("replay_online.json"), &learner.online)?;
    write_json(&partial.join("replay_demo.json"), &learner.demo)?;
    write_json(&partial.join("preferences.json"), &learner.preferences)?;
    write_json(&partial.join("state.json"), state)?;
    if let Some(encoder) = &learner.pixel_encoder {
        let path = partial.join(ENCODER_FILE);
        encoder.save(&path).map_err(|e| invalid(&path, e))?;
    }
    write_manifest(&partial)?;
    replace(dir, &partial)
}

/// Puts the complete checkpoint directory `with` in the place of `dir`: the previous one is
/// moved aside to `<dir>.old` first and removed last, so at any instant one complete
/// checkpoint exists (loading takes `<dir>.old` where a crash left only that).
pub fn replace(dir: &Path, with: &Path) -> Result<(), CheckpointError> {
    let old = dir.with_extension("old");
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(with, dir).map_err(io(dir))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Keeps the checkpoint `dir` (or the `.old` a crash mid-save left) as `keep` too, so the next
/// save over `dir` leaves it whole: its files hard-linked, without copying their bytes (copied
/// where the file system has no links), into `<keep>.partial`, then renamed over `keep`.
pub fn keep_copy(dir: &Path, keep: &Path) -> Result<(), CheckpointError> {
    let dir = resolve(dir);
    let partial = keep.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(io(&partial))?;
    for entry in std::fs::read_dir(&dir).map_err(io(&dir))? {
        let from = entry.map_err(io(&dir))?.path();
        let to = partial.join(from.file_name().expect("a directory entry has a name"));
        if std::fs::hard_link(&from, &to).is_err() {
            std::fs::copy(&from, &to).map_err(io(&to))?;
        }
    }
    replace(keep, &partial)
}

/// The frozen pixel encoder a pixel-mode checkpoint was trained through (None in state mode).
pub fn read_pixel_encoder(dir: &Path) -> Result<Option<PixelEncoder>, CheckpointError> {
    let path = resolve(dir).join(ENCODER_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    PixelEncoder::load(&path).map(Some).map_err(|e| invalid(&path, e))
}

/// Reads the counters of a checkpoint (no networks).
pub fn read_state(dir: &Path) -> Result<CheckpointState, CheckpointError> {
    let dir = resolve(dir);
    if !dir.is_dir() {
        return Err(invalid(&dir, "no such checkpoint directory"));
    }
    read_json(&dir.join("state.json"))
}

/// Why a run directory's checkpoint is not one to go on from exactly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotExact {
    #[error("no checkpoint to go on from ({0})")]
    NoCheckpoint(String),
    #[error(
        "its checkpoint was taken by a stop inside an episode or by the async runtime, so going on from it is not the uninterrupted run"
    )]
    NotBetweenEpisodes,
    #[error("its checkpoint is of another config")]
    OtherConfig,
    #[error("its checkpoint is at its budget ({0} env steps): the run trained to its end")]
    AtBudget(u64),
}

/// The state of the checkpoint `dir` (or the `.old` a crash mid-save left) where a run of
/// `config_toml` resumed from it goes on exactly as the uninterrupted one would have: it
/// passes its checksums, is of the same config, was taken by the sync runtime between
/// episodes, and is short of the budget. A killed run's checkpoint is its last periodic one
/// and qualifies; a stopped run's (Ctrl-C, SIGTERM) holds the first part of the episode it was
/// in, and does not.
pub fn exact_resume_point(
    dir: &Path,
    config_toml: &str,
    max_env_steps: u64,
) -> Result<CheckpointState, NotExact> {
    let dir = resolve(dir);
    let state = verify(&dir)
        .and_then(|_| read_state(&dir))
        .map_err(|e| NotExact::NoCheckpoint(e.to_string()))?;
    if state.config_toml != config_toml {
        return Err(NotExact::OtherConfig);
    }
    if !state.resumes_exactly {
        return Err(NotExact::NotBetweenEpisodes);
    }
    if state.env_steps >= max_env_steps {
        return Err(NotExact::AtBudget(state.env_steps));
    }
    Ok(state)
}

/// A checkpoint's networks in a learner built for them from `config` (the checkpoint's own),
/// the checkpoint's counts, and the spec of the env its policy sees (a pixel checkpoint's
/// states are its encoder's features).
pub fn load_learner(
    config: &crate::config::Config,
    dir: &Path,
    device: &burn::tensor::Device,
) -> Result<(Learner, CheckpointState, crate::env::EnvSpec), LoadLearnerError> {
    let env = crate::world::sim::SimEnv::new(config)?;
    let spec = match read_pixel_encoder(dir)? {
        Some(encoder) => encoder.env_spec(crate::env::Env::spec(&env)),
        None => crate::env::Env::spec(&env).clone(),
    };
    let mut learner =
        Learner::new(config, spec.state_dim(), crate::env::action::AGENT_ACTION_DIM, &[], device)?;
    let state = load(dir, &mut learner)?;
    Ok((learner, state, spec))
}

/// Loads a checkpoint into `learner` (built from the checkpoint's config, same shapes).
pub fn load(dir: &Path, learner: &mut Learner) -> Result<CheckpointState, CheckpointError> {
    let dir = &resolve(dir);
    // Checksums first: a damaged file is reported as damaged, not as whatever its parser
    // makes of it.
    verify(dir)?;
    let state = read_state(dir)?;
    for name in NETWORKS {
        let path = dir.join(format!("{name}.bpk"));
        if !path.is_file() {
            return Err(invalid(dir, format!("missing {name}.bpk")));
        }
    }
    let sac = &mut learner.sac;
    let load_error = |name: &str| {
        let path = dir.join(format!("{name}.bpk"));
        move |e: burn::store::RecordError| {
            invalid(&path, format!("cannot load ({e}); is it from this version and config?"))
        }
    };
    sac.actor =
        sac.actor.clone().try_load_file(dir.join("actor.bpk")).map_err(load_error("actor"))?;
    sac.critics = sac
        .critics
        .clone()
        .try_load_file(dir.join("critics.bpk"))
        .map_err(load_error("critics"))?;
    sac.target_critics = sac
        .target_critics
        .clone()
        .try_load_file(dir.join("target_critics.bpk"))
        .map_err(load_error("target_critics"))?;
    sac.temperature = sac
        .temperature
        .clone()
        .try_load_file(dir.join("temperature.bpk"))
        .map_err(load_error("temperature"))?;
    if let Some(grasp) = &mut sac.grasp {
        for name in GRASP_NETWORKS {
            if !dir.join(format!("{name}.bpk")).is_file() {
                return Err(invalid(
                    dir,
                    format!(
                        "missing {name}.bpk (this task learns its gripper: is the checkpoint from another task?)"
                    ),
                ));
            }
        }
        grasp.network = grasp
            .network
            .clone()
            .try_load_file(dir.join("grasp_critic.bpk"))
            .map_err(load_error("grasp_critic"))?;
        grasp.target = grasp
            .target
            .clone()
            .try_load_file(dir.join("grasp_target.bpk"))
            .map_err(load_error("grasp_target"))?;
    }
    // The policy average; a checkpoint from a run without one starts it at the online networks.
    if let Some(mut average) = sac.policy_average.take() {
        average.actor = match dir.join("actor_average.bpk") {
            path if path.is_file() => {
                average.actor.try_load_file(path).map_err(load_error("actor_average"))?
            }
            _ => sac.actor.valid(),
        };
        average.grasp = match (average.grasp, &sac.grasp, dir.join("grasp_average.bpk")) {
            (Some(avg), _, path) if path.is_file() => {
                Some(avg.try_load_file(path).map_err(load_error("grasp_average"))?)
            }
            (Some(_), Some(grasp), _) => Some(grasp.network.valid()),
            (avg, _, _) => avg,
        };
        sac.policy_average = Some(average);
    }
    sac.load_optimizers(|name, optimizer| {
        let path = dir.join(format!("{name}_optimizer.bpk"));
        optimizer.load(&path).map_err(|e| invalid(&path, e))
    })?;
    let mut online: ReplayBuffer = read_json(&dir.join("replay_online.json"))?;
    let mut demo: ReplayBuffer = read_json(&dir.join("replay_demo.json"))?;
    for (name, buffer) in [("replay_online.json", &mut online), ("replay_demo.json", &mut demo)] {
        buffer.check_loaded().map_err(|e| invalid(&dir.join(name), e))?;
        if buffer.state_dim() != sac.state_dim() {
            return Err(invalid(
                &dir.join(name),
                format!("state size {} does not match {}", buffer.state_dim(), sac.state_dim()),
            ));
        }
    }
    let preferences: PreferenceBuffer = read_json(&dir.join("preferences.json"))?;
    let pixel_encoder = read_pixel_encoder(dir)?;
    let expected_dim = pixel_encoder.as_ref().map(|e| ROBOT_STATE_DIM + e.feature_dim());
    if let Some(dim) = expected_dim.filter(|&d| d != sac.state_dim()) {
        return Err(invalid(
            &dir.join(ENCODER_FILE),
            format!("gives states of {dim} values, the networks take {}", sac.state_dim()),
        ));
    }
    learner.pixel_encoder = pixel_encoder.map(Arc::new);
    learner.online = online;
    learner.demo = demo;
    learner.preferences = preferences;
    learner.normalizer = state.normalizer.clone();
    learner.steps = state.learner_steps;
    Ok(state)
}
