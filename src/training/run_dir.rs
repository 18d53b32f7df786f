//! A training run's directory and who owns it.
//!
//! Invariants:
//! - one process at a time: a run holds an advisory lock on `run_dir/.lock` for its whole life
//!   (the OS drops it when the process dies, so a crash never leaves a stale lock);
//! - a directory that already holds a run is only ever continued (`--resume`) or replaced as a
//!   whole (`--force`: the old content is moved aside to a fresh `<name>-replaced[-N]` beside
//!   it, never deleted and never mixed with the new run's files).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::training::checkpoint::{FileDigest, digest_file};

/// What a run was started from (`run_dir/run.json`), written once the inputs are settled and
/// checked by every resume, so a resumed run trains on exactly what it began with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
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

/// How a run takes its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// A new run: the directory must be missing or empty.
    New,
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
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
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
    _lock: File,
}

impl RunDir {
    pub fn claim(path: &Path, claim: Claim) -> Result<Self, RunDirError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RunDirError::Io { path, source }
        };
        let found = existing_run(path).map_err(io(path))?;
        let mut replaced = None;
        if let Some(found) = found {
            match claim {
                Claim::New => {
                    return Err(RunDirError::Occupied { path: path.to_path_buf(), found });
                }
                Claim::Resume => {}
                Claim::Replace => {
                    // Taking the lock first keeps a live run from being moved under its feet.
                    let lock = lock(path)?;
                    let name = path
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "run".into());
                    let aside = fresh_path(
                        path.parent().unwrap_or(Path::new(".")),
                        &format!("{name}-replaced"),
                        None,
                    );
                    std::fs::rename(path, &aside).map_err(io(path))?;
                    drop(lock);
                    replaced = Some(aside);
                }
            }
        }
        std::fs::create_dir_all(path).map_err(io(path))?;
        let lock = lock(path)?;
        Ok(Self { path: path.to_path_buf(), replaced, _lock: lock })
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
            .map_err(|source| RunDirError::Io { path: path.clone(), source })?;
        serde_json::from_slice(&text).map(Some).map_err(|e| RunDirError::Input {
            detail: format!("{}: not a valid run record: {e}", path.display()),
        })
    }

    pub fn write_provenance(&self, provenance: &Provenance) -> Result<(), RunDirError> {
        let path = self.path.join(PROVENANCE_FILE);
        let text = serde_json::to_string_pretty(provenance).expect("provenance serialises");
        std::fs::write(&path, text).map_err(|source| RunDirError::Io { path, source })
    }
}

impl Provenance {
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

/// What in `dir` says a run lives there (None: missing or empty of run files).
fn existing_run(dir: &Path) -> std::io::Result<Option<String>> {
    if !dir.exists() {
        return Ok(None);
    }
    let mut found: Vec<String> = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let name = entry?.file_name().to_string_lossy().into_owned();
        if name != LOCK_FILE {
            found.push(name);
        }
    }
    found.sort();
    Ok(match found.len() {
        0 => None,
        1..=3 => Some(found.join(", ")),
        n => Some(format!("{}, ... {n} entries", found[..3].join(", "))),
    })
}

/// Takes `dir/.lock` without waiting, and writes this process's id into it for the message
/// another process gets.
fn lock(dir: &Path) -> Result<File, RunDirError> {
    let path = dir.join(LOCK_FILE);
    let io = |source| RunDirError::Io { path: path.clone(), source };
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

    #[test]
    fn a_new_run_takes_a_missing_or_empty_directory_and_refuses_a_used_one() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        let claimed = RunDir::claim(&dir, Claim::New).unwrap();
        std::fs::write(dir.join("config.toml"), "seed = 0").unwrap();
        drop(claimed);
        let err = RunDir::claim(&dir, Claim::New).unwrap_err().to_string();
        assert!(
            err.contains("already holds a run (config.toml)")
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
        let _first = RunDir::claim(&dir, Claim::New).unwrap();
        for claim in [Claim::Resume, Claim::Replace] {
            let err = RunDir::claim(&dir, claim).unwrap_err().to_string();
            assert!(
                err.contains("in use by another pact process")
                    && err.contains(&format!("pid {}", std::process::id())),
                "{err}"
            );
        }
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
