//! Training metrics: one JSON object per line (`metrics.jsonl`), flushed as written, so a
//! crash keeps everything up to the last line and any tool (jq, pandas) reads it. Every row
//! carries its `kind` and `wall_time_s` (Unix time, s); the same numbers go to TensorBoard
//! event files in `tensorboard/` beside it ([`tensorboard`]).

pub mod tensorboard;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

pub struct MetricsLog {
    path: PathBuf,
    writer: BufWriter<File>,
    events: tensorboard::EventWriter,
}

impl MetricsLog {
    /// Appends to `path` (a resumed run continues the same file), with a new TensorBoard
    /// event file in `tensorboard/` beside it.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        Self::open_with_events(path, None)
    }

    fn open_with_events(path: &Path, resumed_after: Option<u64>) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
        let dir = path.parent().unwrap_or(Path::new(".")).join(tensorboard::DIR);
        let events = tensorboard::EventWriter::create(&dir, resumed_after)?;
        Ok(Self { path: path.to_path_buf(), writer: BufWriter::new(file), events })
    }

    /// Opens a resumed run's log after dropping every row the checkpoint does not cover: rows
    /// past `checkpoint_env_steps`, and everything from the first such row (or the final
    /// evaluation) on, so env steps and episode numbers stay monotone across the resume.
    /// Returns the log and the number of rows dropped.
    pub fn open_resumed(path: &Path, checkpoint_env_steps: u64) -> std::io::Result<(Self, usize)> {
        let dropped = if path.exists() {
            let text = std::fs::read_to_string(path)?;
            let lines: Vec<&str> = text.lines().collect();
            let keep = lines
                .iter()
                .position(|line| !covered_by(line, checkpoint_env_steps))
                .unwrap_or(lines.len());
            if keep < lines.len() {
                let kept: String = lines[..keep].iter().flat_map(|line| [*line, "\n"]).collect();
                let tmp = path.with_extension("jsonl.tmp");
                std::fs::write(&tmp, kept)?;
                std::fs::rename(&tmp, path)?;
            }
            lines.len() - keep
        } else {
            0
        };
        Ok((Self::open_with_events(path, Some(checkpoint_env_steps))?, dropped))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `{"kind": kind, "wall_time_s": now, ...record}` as one line and flushes it, and
    /// its numbers to the event file.
    pub fn write<T: Serialize>(&mut self, kind: &str, record: &T) -> std::io::Result<()> {
        let mut value = serde_json::to_value(record).map_err(std::io::Error::other)?;
        if let serde_json::Value::Object(map) = &mut value {
            map.insert("kind".into(), kind.into());
            map.insert("wall_time_s".into(), unix_s().into());
        }
        serde_json::to_writer(&mut self.writer, &value).map_err(std::io::Error::other)?;
        self.writer.write_all(b"\n")?;
        self.writer.flush()?;
        self.events.write_row(kind, &value)
    }
}

/// Now, as Unix time in seconds.
fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Whether a metrics line belongs to the run up to a checkpoint at `env_steps`. A line that
/// does not parse (a crash mid-write) does not.
fn covered_by(line: &str, env_steps: u64) -> bool {
    let Ok(serde_json::Value::Object(row)) = serde_json::from_str::<serde_json::Value>(line) else {
        return false;
    };
    if row.get("kind").and_then(|k| k.as_str()) == Some("eval") {
        return false;
    }
    row.get("env_steps").and_then(|s| s.as_u64()).is_none_or(|s| s <= env_steps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resume_drops_the_rows_after_its_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let rows = [
            r#"{"kind":"episode","episode":0,"env_steps":100}"#,
            r#"{"kind":"update","env_steps":150}"#,
            r#"{"kind":"episode","episode":1,"env_steps":200}"#,
            r#"{"kind":"episode","episode":2,"env_steps":300}"#,
            r#"{"kind":"update","env_steps":250}"#,
            r#"{"kind":"eval","success_rate":1.0}"#,
        ];
        std::fs::write(&path, rows.join("\n") + "\n").unwrap();
        let (mut log, dropped) = MetricsLog::open_resumed(&path, 200).unwrap();
        assert_eq!(dropped, 3);
        log.write("episode", &serde_json::json!({"episode": 2, "env_steps": 290})).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let kept: Vec<&str> = text.lines().collect();
        assert_eq!(kept[..3], rows[..3]);
        let written: serde_json::Value = serde_json::from_str(kept[3]).unwrap();
        assert_eq!(
            (written["env_steps"].as_u64(), written["episode"].as_u64(), written["kind"].as_str()),
            (Some(290), Some(2), Some("episode"))
        );
        assert!(written["wall_time_s"].as_f64().unwrap() > 1.7e9, "Unix time");
        // Each open started an event file; the resumed one opens with a session start.
        assert_eq!(std::fs::read_dir(dir.path().join(tensorboard::DIR)).unwrap().count(), 1);
        // A checkpoint covering everything but the final evaluation drops only that row, and
        // a torn last line goes too.
        std::fs::write(&path, format!("{}\n{}\n{{\"kind\":\"epi", rows[0], rows[5])).unwrap();
        assert_eq!(MetricsLog::open_resumed(&path, 1000).unwrap().1, 2);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), format!("{}\n", rows[0]));
    }
}
