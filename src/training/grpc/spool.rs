//! An actor's spool: each finished episode on disk until the learner reports it checkpointed,
//! so neither a dropped link, nor a learner restarted from its checkpoint, nor the actor's own
//! restart loses one. One file per episode, `<index>.json`, written to a `.partial` file,
//! synced and renamed: a crash leaves whole files or a `.partial` the next open discards.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("the actor's spool {path}: {source}")]
pub struct SpoolError {
    path: PathBuf,
    source: std::io::Error,
}

pub(super) struct Spool {
    dir: PathBuf,
    held: BTreeSet<u64>,
}

impl Spool {
    /// Opens (or creates) the spool in `dir`.
    pub(super) fn open(dir: &Path) -> Result<Self, SpoolError> {
        let error = |source| SpoolError { path: dir.to_path_buf(), source };
        std::fs::create_dir_all(dir).map_err(error)?;
        let mut held = BTreeSet::new();
        for entry in std::fs::read_dir(dir).map_err(error)? {
            let path = entry.map_err(error)?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            if name.ends_with(".partial") {
                std::fs::remove_file(&path)
                    .map_err(|source| SpoolError { path: path.clone(), source })?;
            } else if let Some(index) =
                name.strip_suffix(".json").and_then(|n| n.parse::<u64>().ok())
            {
                held.insert(index);
            }
        }
        Ok(Self { dir: dir.to_path_buf(), held })
    }

    fn path(&self, index: u64) -> PathBuf {
        self.dir.join(format!("{index:010}.json"))
    }

    /// Keeps episode `index`, durably, before anything is sent.
    pub(super) fn put(&mut self, index: u64, bytes: &[u8]) -> Result<(), SpoolError> {
        let path = self.path(index);
        let partial = path.with_extension("json.partial");
        let error = |source| SpoolError { path: partial.clone(), source };
        let mut file = std::fs::File::create(&partial).map_err(error)?;
        file.write_all(bytes).map_err(error)?;
        file.sync_all().map_err(error)?;
        std::fs::rename(&partial, &path)
            .map_err(|source| SpoolError { path: path.clone(), source })?;
        self.held.insert(index);
        Ok(())
    }

    pub(super) fn read(&self, index: u64) -> Result<Vec<u8>, SpoolError> {
        let path = self.path(index);
        std::fs::read(&path).map_err(|source| SpoolError { path, source })
    }

    /// Forgets every episode before `committed` (the learner's checkpoint holds them).
    pub(super) fn forget_before(&mut self, committed: u64) -> Result<(), SpoolError> {
        let forgotten: Vec<u64> = self.held.range(..committed).copied().collect();
        for index in forgotten {
            let path = self.path(index);
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => return Err(SpoolError { path, source }),
            }
            self.held.remove(&index);
        }
        Ok(())
    }

    /// The first held episode at or after `index`.
    pub(super) fn first_from(&self, index: u64) -> Option<u64> {
        self.held.range(index..).next().copied()
    }

    pub(super) fn last(&self) -> Option<u64> {
        self.held.last().copied()
    }

    pub(super) fn len(&self) -> usize {
        self.held.len()
    }

    pub(super) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Ties the spool to `run`, the learner's run: a spool holding episodes of another run is
    /// refused (they would be stored into a run they are not of); an empty one is taken over.
    pub(super) fn bind_to_run(&self, run: &SpoolRun) -> Result<(), Box<ForeignSpool>> {
        let path = self.dir.join(RUN_FILE);
        let held =
            std::fs::read(&path).ok().and_then(|b| serde_json::from_slice::<SpoolRun>(&b).ok());
        match held {
            Some(held) if held.run_id != run.run_id && !self.held.is_empty() => {
                return Err(Box::new(ForeignSpool {
                    dir: self.dir.clone(),
                    held,
                    serving: run.clone(),
                }));
            }
            Some(held) if held.run_id == run.run_id => return Ok(()),
            _ => {}
        }
        let write = || -> std::io::Result<()> {
            let partial = path.with_extension("json.partial");
            std::fs::write(&partial, serde_json::to_vec_pretty(run).expect("a run id serialises"))?;
            std::fs::rename(&partial, &path)
        };
        write().map_err(|source| Box::new(ForeignSpool::unwritable(&self.dir, run, source)))
    }
}

/// The spool's record of whose episodes it holds (`run.json` in the spool).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct SpoolRun {
    pub run_id: String,
    pub task: String,
    pub learner: String,
}

const RUN_FILE: &str = "run.json";

#[derive(Debug, thiserror::Error)]
#[error(
    "the spool {dir} holds episodes of another run (`{}` run {} at {}); this learner serves `{}` run {}: give this actor another --spool, or move that one away once its learner has them",
    held.task, held.run_id, held.learner, serving.task, serving.run_id
)]
pub struct ForeignSpool {
    dir: PathBuf,
    held: SpoolRun,
    serving: SpoolRun,
}

impl ForeignSpool {
    fn unwritable(dir: &Path, run: &SpoolRun, source: std::io::Error) -> Self {
        // Not foreign, but the same outcome: the spool cannot say whose it is.
        let held = SpoolRun {
            run_id: format!("(unknown: cannot write {}: {source})", dir.join(RUN_FILE).display()),
            task: run.task.clone(),
            learner: run.learner.clone(),
        };
        Self { dir: dir.to_path_buf(), held, serving: run.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::{Spool, SpoolRun};

    #[test]
    fn a_spool_holding_another_runs_episodes_is_refused_and_an_empty_one_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let run = |id: &str| SpoolRun {
            run_id: id.into(),
            task: "press".into(),
            learner: "http://10.0.0.2:50051".into(),
        };
        let mut spool = Spool::open(dir.path()).unwrap();
        spool.bind_to_run(&run("aaaa")).unwrap();
        spool.put(0, b"episode 0").unwrap();
        spool.bind_to_run(&run("aaaa")).unwrap();
        let error = spool.bind_to_run(&run("bbbb")).unwrap_err().to_string();
        assert!(
            error.contains("holds episodes of another run (`press` run aaaa")
                && error.contains("serves `press` run bbbb"),
            "{error}"
        );
        spool.forget_before(1).unwrap();
        spool.bind_to_run(&run("bbbb")).unwrap();
        let reopened = Spool::open(dir.path()).unwrap();
        assert_eq!(reopened.len(), 0, "run.json is not an episode");
        assert!(reopened.bind_to_run(&run("bbbb")).is_ok());
    }

    #[test]
    fn episodes_outlive_the_spool_until_committed() {
        let dir = tempfile::tempdir().unwrap();
        let mut spool = Spool::open(dir.path()).unwrap();
        for index in 0..4 {
            spool.put(index, format!("episode {index}").as_bytes()).unwrap();
        }
        // A crash mid-write leaves a partial file, which the next open discards.
        std::fs::write(dir.path().join("0000000004.json.partial"), "half").unwrap();
        drop(spool);
        let mut spool = Spool::open(dir.path()).unwrap();
        assert_eq!((spool.len(), spool.last()), (4, Some(3)));
        assert!(!dir.path().join("0000000004.json.partial").exists());
        assert_eq!(spool.read(2).unwrap(), b"episode 2");
        spool.forget_before(2).unwrap();
        assert_eq!(spool.first_from(0), Some(2));
        assert_eq!(spool.first_from(3), Some(3));
        assert_eq!(spool.first_from(4), None);
        assert!(spool.read(1).is_err(), "forgotten on disk too");
        let error = spool.read(9).unwrap_err().to_string();
        assert!(error.contains("0000000009.json"), "{error}");
    }
}
