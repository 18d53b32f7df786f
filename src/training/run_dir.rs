//! A training run's directory and who owns it.
//!
//! Invariants:
//! - one process at a time: a run holds an advisory lock on `run_dir/.lock` for its whole life
//!   (the OS drops it when the process dies, so a crash never leaves a stale lock);
//! - a directory that already holds a run is only ever continued (`--resume`) or replaced as a
//!   whole (`--force`: the old content is moved aside to a fresh `<name>-replaced[-N]` beside
//!   it, never deleted and never mixed with the new run's files);
//! - a start that failed before its first checkpoint (a port in use, a full disk, a crash)
//!   holds no run to continue: a new start takes the directory without `--force`, moving what
//!   the failed one wrote aside to `<name>-unstarted[-N]` and keeping its demonstrations,
//!   progress model and pixel encoder when the config is the same (they are what it would make
//!   again).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::training::checkpoint::{FileDigest, digest_file};

/// What a run was started from (`run_dir/run.json`), written once the inputs are settled and
/// checked by every resume, so a resumed run trains on exactly what it began with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The run's identity: random, fixed at its first start (empty in runs started before it
    /// was recorded, which get one at their next resume).
    #[serde(default)]
    pub run_id: String,
    pub pact_version: String,
    pub demos: Source,
    pub progress_model: Source,
}

/// An input file and its size and checksum at the start of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Source {
    pub path: PathBuf,
    pub digest: FileDigest,
}

impl Source {
    pub fn of(path: &Path) -> Result<Self, RunDirError> {
        let digest = digest_file(path).map_err(|e| RunDirError::Input { detail: e.to_string() })?;
        Ok(Self { path: path.to_path_buf(), digest })
    }
}

pub const PROVENANCE_FILE: &str = "run.json";

/// The lock file inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// The checkpoint inside a run directory; a run that has one can be resumed.
pub const CHECKPOINT_DIR: &str = "checkpoint";

/// Where a stop's checkpoint, which holds part of an episode, replaced one that resumes
/// exactly: that one, for `train --resume-if-exact`, until the next periodic checkpoint.
pub const EXACT_CHECKPOINT_DIR: &str = "checkpoint-exact";

/// What a failed start made that a new start with the same config would make again.
const REUSABLE_INPUTS: [&str; 3] =
    ["demos.mcap", "progress", crate::vision::observation::ENCODER_FILE];

/// How a run takes its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim<'a> {
    /// A new run (its config as TOML): the directory must be missing, empty, or hold a start
    /// that never reached its first checkpoint.
    New { config_toml: &'a str },
    /// Continue the run already there.
    Resume,
    /// Start over: whatever is there is moved aside first.
    Replace,
}

#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error(
        "{path} already holds a run ({found}); continue it with `--resume {path}`, or start over with `--force` (its content is then moved aside, not deleted)"
    )]
    Occupied { path: PathBuf, found: String },
    #[error(
        "{path} is in use by another pact process{holder}; wait for it to finish or choose another --run-dir"
    )]
    Locked { path: PathBuf, holder: String },
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{detail}")]
    Input { detail: String },
    #[error(
        "--resume: the {what} is not the one this run started with: {now} is {now_bytes} bytes with CRC-32 {now_crc:08x}, run.json recorded {then} with {then_bytes} bytes and {then_crc:08x}"
    )]
    Changed {
        what: &'static str,
        now: PathBuf,
        now_bytes: u64,
        now_crc: u32,
        then: PathBuf,
        then_bytes: u64,
        then_crc: u32,
    },
}

/// A claimed run directory; the claim (the lock) lasts as long as this value.
#[derive(Debug)]
pub struct RunDir {
    path: PathBuf,
    /// Where `Claim::Replace` moved the previous content, if there was any.
    replaced: Option<PathBuf>,
    /// Where a new claim moved a failed start's content, and the inputs it kept of it.
    restarted: Option<(PathBuf, Vec<&'static str>)>,
    _lock: File,
}

impl RunDir {
    pub fn claim(path: &Path, claim: Claim) -> Result<Self, RunDirError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RunDirError::Io { path, cause: source }
        };
        let found = run_entries(path).map_err(io(path))?;
        let (mut replaced, mut restarted) = (None, None);
        if !found.is_empty() {
            match claim {
                Claim::New { config_toml } if !has_checkpoint(path) => {
                    let previous = std::fs::read_to_string(path.join("config.toml")).ok();
                    let keep: &[&'static str] = if previous.as_deref() == Some(config_toml) {
                        &REUSABLE_INPUTS
                    } else {
                        &[]
                    };
                    // A start that made nothing but its config is simply taken over.
                    let made_more =
                        found.iter().any(|name| name != "config.toml" && !keep.contains(&&**name));
                    if made_more {
                        restarted = Some(move_aside(path, "unstarted", keep)?);
                    }
                }
                Claim::New { .. } => {
                    let found = match found.len() {
                        1..=3 => found.join(", "),
                        n => format!("{}, ... {n} entries", found[..3].join(", ")),
                    };
                    return Err(RunDirError::Occupied { path: path.to_path_buf(), found });
                }
                Claim::Resume => {}
                Claim::Replace => replaced = Some(move_aside(path, "replaced", &[])?.0),
            }
        }
        std::fs::create_dir_all(path).map_err(io(path))?;
        let lock = lock(path)?;
        Ok(Self { path: path.to_path_buf(), replaced, restarted, _lock: lock })
    }

    /// Where a new claim moved a start that never checkpointed, and what it kept of it.
    pub fn restarted(&self) -> Option<(&Path, &[&'static str])> {
        self.restarted.as_ref().map(|(aside, kept)| (aside.as_path(), kept.as_slice()))
    }

    pub fn replaced(&self) -> Option<&Path> {
        self.replaced.as_deref()
    }

    /// The run's recorded provenance, if it has one.
    pub fn provenance(&self) -> Result<Option<Provenance>, RunDirError> {
        let path = self.path.join(PROVENANCE_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read(&path)
            .map_err(|source| RunDirError::Io { path: path.clone(), cause: source })?;
        serde_json::from_slice(&text).map(Some).map_err(|e| RunDirError::Input {
            detail: format!("{}: not a valid run record: {e}", path.display()),
        })
    }

    pub fn write_provenance(&self, provenance: &Provenance) -> Result<(), RunDirError> {
        let path = self.path.join(PROVENANCE_FILE);
        let text = serde_json::to_string_pretty(provenance).expect("provenance serialises");
        std::fs::write(&path, text).map_err(|source| RunDirError::Io { path, cause: source })
    }
}

impl Provenance {
    /// A fresh run identity: 64 random bits as hex.
    pub fn new_run_id() -> String {
        format!("{:016x}", rand::random::<u64>())
    }

    /// Whether `now` (a resume's inputs) matches what the run started with.
    pub fn check(&self, now: &Provenance) -> Result<(), RunDirError> {
        for (what, then, now) in [
            ("demonstrations file", &self.demos, &now.demos),
            ("progress model", &self.progress_model, &now.progress_model),
        ] {
            if then.digest != now.digest {
                return Err(RunDirError::Changed {
                    what,
                    now: now.path.clone(),
                    now_bytes: now.digest.bytes,
                    now_crc: now.digest.crc32,
                    then: then.path.clone(),
                    then_bytes: then.digest.bytes,
                    then_crc: then.digest.crc32,
                });
            }
        }
        Ok(())
    }
}

/// Whether `dir` holds a checkpoint (a run that reached one).
pub fn has_checkpoint(dir: &Path) -> bool {
    dir.join(CHECKPOINT_DIR).join("state.json").is_file()
}

/// Moves `dir` whole to a fresh `<name>-<suffix>[-N]` beside it (under its lock, so a live run
/// is never moved under its feet), then moves the entries named in `keep` that it held back
/// into a fresh `dir`. Returns where it went and what came back.
fn move_aside(
    dir: &Path,
    suffix: &str,
    keep: &[&'static str],
) -> Result<(PathBuf, Vec<&'static str>), RunDirError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RunDirError::Io { path, cause: source }
    };
    let lock = lock(dir)?;
    let aside = aside_path(dir, suffix);
    std::fs::rename(dir, &aside).map_err(io(dir))?;
    drop(lock);
    let mut kept = Vec::new();
    for &entry in keep {
        let from = aside.join(entry);
        if from.exists() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
            std::fs::rename(&from, dir.join(entry)).map_err(io(&from))?;
            kept.push(entry);
        }
    }
    Ok((aside, kept))
}

/// What in `dir` says a run lives there, sorted: every entry but the lock (none: missing or
/// empty of run files).
fn run_entries(dir: &Path) -> std::io::Result<Vec<String>> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut found: Vec<String> = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let name = entry?.file_name().to_string_lossy().into_owned();
        if name != LOCK_FILE {
            found.push(name);
        }
    }
    found.sort();
    Ok(found)
}

/// Whether a live process holds `dir`'s lock (a run directory that is being trained). Asks
/// with a shared lock, released at once, so it never makes a file nor blocks a claim for
/// longer than the question.
pub fn in_use(dir: &Path) -> bool {
    let Ok(file) = File::open(dir.join(LOCK_FILE)) else { return false };
    matches!(file.try_lock_shared(), Err(TryLockError::WouldBlock))
}

/// Takes `dir/.lock` without waiting, and writes this process's id into it for the message
/// another process gets.
fn lock(dir: &Path) -> Result<File, RunDirError> {
    let path = dir.join(LOCK_FILE);
    let io = |source| RunDirError::Io { path: path.clone(), cause: source };
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path)
                .ok()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty());
            return Err(RunDirError::Locked {
                path: dir.to_path_buf(),
                holder: holder.map(|pid| format!(" (pid {pid})")).unwrap_or_default(),
            });
        }
        Err(TryLockError::Error(source)) => return Err(io(source)),
    }
    file.set_len(0).map_err(io)?;
    write!(file, "{}", std::process::id()).map_err(io)?;
    Ok(file)
}

/// The recordings a path stands for: a training run's directory its episode logs (none if it
/// has none), a file itself.
pub fn recordings_at(path: &Path) -> Vec<PathBuf> {
    if path.is_dir() { episode_logs(path) } else { vec![path.to_path_buf()] }
}

/// A run's episode logs in the order its processes wrote them: `episodes.mcap`, then
/// `episodes-1.mcap`, `episodes-2.mcap`, ... (each resume starts the next, see
/// [`fresh_path`]), up to the first that is missing.
pub fn episode_logs(dir: &Path) -> Vec<PathBuf> {
    std::iter::once(dir.join("episodes.mcap"))
        .chain((1..).map(|n| dir.join(format!("episodes-{n}.mcap"))))
        .take_while(|path| path.is_file())
        .collect()
}

/// A fresh `<name>-<suffix>[-N]` beside `path`, for what is moved aside instead of deleted.
pub fn aside_path(path: &Path, suffix: &str) -> PathBuf {
    let name =
        path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    fresh_path(path.parent().unwrap_or(Path::new(".")), &format!("{name}-{suffix}"), None)
}

/// `dir/name`, or `dir/stem-N.ext` (`dir/stem-N` without `ext`) for the first N that does not
/// exist yet: runs, logs and recordings never overwrite one another (a resumed run keeps its
/// old log).
pub fn fresh_path(dir: &Path, stem: &str, ext: Option<&str>) -> PathBuf {
    let name = |suffix: String| match ext {
        Some(ext) => dir.join(format!("{stem}{suffix}.{ext}")),
        None => dir.join(format!("{stem}{suffix}")),
    };
    std::iter::once(String::new())
        .chain((1..).map(|n| format!("-{n}")))
        .map(name)
        .find(|path| !path.exists())
        .expect("some suffix is free")
}

#[cfg(test)]
mod tests {
    use super::*;

    const NEW: Claim<'static> = Claim::New { config_toml: "seed = 0" };

    #[test]
    fn a_start_that_never_checkpointed_is_moved_aside_keeping_its_inputs_under_the_same_config() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        std::fs::create_dir_all(dir.join("progress")).unwrap();
        std::fs::write(dir.join("config.toml"), "seed = 0").unwrap();
        std::fs::write(dir.join("demos.mcap"), "demos").unwrap();
        std::fs::write(dir.join("progress/progress_model.bpk"), "model").unwrap();
        std::fs::write(dir.join("metrics.jsonl"), "{}\n").unwrap();
        std::fs::write(dir.join("episodes.mcap"), "episodes").unwrap();
        let claimed = RunDir::claim(&dir, NEW).unwrap();
        let (aside, kept) = claimed.restarted().unwrap();
        assert_eq!(aside, root.path().join("run-unstarted"));
        assert_eq!(kept, ["demos.mcap", "progress"]);
        assert_eq!(std::fs::read_to_string(dir.join("demos.mcap")).unwrap(), "demos");
        assert!(dir.join("progress/progress_model.bpk").is_file());
        assert!(!dir.join("metrics.jsonl").exists() && !dir.join("episodes.mcap").exists());
        // Nothing is deleted: the failed start's own records are beside it.
        assert!(aside.join("metrics.jsonl").is_file() && aside.join("config.toml").is_file());
        drop(claimed);

        // Another config: nothing is reused (the inputs were made for the old one).
        std::fs::write(dir.join("config.toml"), "seed = 0").unwrap();
        let other = RunDir::claim(&dir, Claim::New { config_toml: "seed = 1" }).unwrap();
        let (aside, kept) = other.restarted().unwrap();
        assert_eq!(aside, root.path().join("run-unstarted-1"));
        assert!(kept.is_empty());
        assert!(aside.join("demos.mcap").is_file() && !dir.join("demos.mcap").exists());
        drop(other);

        // A start that wrote only its config is taken over where it is.
        std::fs::write(dir.join("config.toml"), "seed = 0").unwrap();
        let again = RunDir::claim(&dir, NEW).unwrap();
        assert!(again.restarted().is_none() && dir.join("config.toml").is_file());
    }

    #[test]
    fn a_new_run_takes_a_missing_or_empty_directory_and_refuses_a_used_one() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        let claimed = RunDir::claim(&dir, NEW).unwrap();
        std::fs::write(dir.join("config.toml"), "seed = 0").unwrap();
        std::fs::create_dir_all(dir.join(CHECKPOINT_DIR)).unwrap();
        std::fs::write(dir.join(CHECKPOINT_DIR).join("state.json"), "{}").unwrap();
        drop(claimed);
        let err = RunDir::claim(&dir, NEW).unwrap_err().to_string();
        assert!(
            err.contains("already holds a run (checkpoint, config.toml)")
                && err.contains("--resume")
                && err.contains("--force"),
            "{err}"
        );
        // Resuming takes it as it is.
        let resumed = RunDir::claim(&dir, Claim::Resume).unwrap();
        assert!(dir.join("config.toml").exists());
        assert!(resumed.replaced().is_none());
    }

    #[test]
    fn a_second_claim_while_the_first_lives_is_refused_with_the_holder() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        assert!(!in_use(&dir), "a missing directory");
        let first = RunDir::claim(&dir, NEW).unwrap();
        assert!(in_use(&dir));
        for claim in [Claim::Resume, Claim::Replace] {
            let err = RunDir::claim(&dir, claim).unwrap_err().to_string();
            assert!(
                err.contains("in use by another pact process")
                    && err.contains(&format!("pid {}", std::process::id())),
                "{err}"
            );
        }
        // Asking leaves the lock to its holder; once the holder is gone, nobody holds it.
        assert!(in_use(&dir));
        drop(first);
        assert!(!in_use(&dir));
        assert!(RunDir::claim(&dir, Claim::Resume).is_ok());
    }

    #[test]
    fn replacing_moves_the_old_run_aside_whole() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        std::fs::create_dir_all(dir.join("checkpoint")).unwrap();
        std::fs::write(dir.join("metrics.jsonl"), "{}\n").unwrap();
        let claimed = RunDir::claim(&dir, Claim::Replace).unwrap();
        let aside = claimed.replaced().unwrap().to_path_buf();
        assert_eq!(aside, root.path().join("run-replaced"));
        assert!(aside.join("checkpoint").is_dir() && aside.join("metrics.jsonl").is_file());
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "only the lock is in the fresh directory"
        );
        drop(claimed);
        // A second replacement picks the next free name.
        std::fs::write(dir.join("metrics.jsonl"), "{}\n").unwrap();
        assert_eq!(
            RunDir::claim(&dir, Claim::Replace).unwrap().replaced().unwrap(),
            root.path().join("run-replaced-1")
        );
    }
}
