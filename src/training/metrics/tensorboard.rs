//! TensorBoard event files beside `metrics.jsonl`: every numeric field of every metrics row
//! as a scalar, so `tensorboard --logdir runs/` shows a run's curves with nothing to convert.
//!
//! The format is TensorFlow's record file of `Event` protobufs (`tensorflow/core/util/
//! event.proto`, `summary.proto`): each record is
//! `u64 length (LE) | u32 masked CRC-32C of the length | data | u32 masked CRC-32C of the data`,
//! the first event carries `file_version = "brain.Event:2"`, and each later one a `Summary` of
//! `simple_value` scalars at a step. Only the fields written here are declared.
//!
//! Tags are `<row kind>/<field>` (`update/critic_loss`, `episode/success_rate_last20`), the
//! few nested fields joined by `/`; booleans are 0 or 1; arrays and strings are left to the
//! JSON log. The step is the row's `env_steps` (learner rows without one: `learner_steps`).
//! A resumed run writes a new file that opens with a `SessionLog` START at the checkpoint's
//! env steps + 1, which tells TensorBoard to drop what earlier files logged from that step on
//! (the same rows `metrics.jsonl` drops).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use prost::Message;

use super::unix_s;

/// Subdirectory of a run directory that holds the event files.
pub const DIR: &str = "tensorboard";

#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "What", tags = "3, 5, 6")]
    pub what: Option<What>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
    #[prost(message, tag = "6")]
    SessionLog(SessionLog),
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    /// A member of summary.proto's `value` oneof: `optional`, so 0.0 is written too.
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct SessionLog {
    /// 1 = START.
    #[prost(int32, tag = "1")]
    pub status: i32,
}

const SESSION_START: i32 = 1;

/// TFRecord's CRC: CRC-32C, rotated right by 15 and offset.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One record of the file format.
pub fn record(data: &[u8]) -> Vec<u8> {
    let length = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&length);
    out.extend_from_slice(&masked_crc32c(&length).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// Splits a file into its records' data, checking both CRCs of each; an error names the
/// record and what is wrong.
pub fn read_records(bytes: &[u8]) -> Result<Vec<Vec<u8>>, String> {
    let mut records = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let header = bytes
            .get(at..at + 12)
            .ok_or_else(|| format!("record {}: truncated header", records.len()))?;
        let length = u64::from_le_bytes(header[..8].try_into().expect("8 bytes")) as usize;
        if u32::from_le_bytes(header[8..12].try_into().expect("4 bytes"))
            != masked_crc32c(&header[..8])
        {
            return Err(format!("record {}: length CRC mismatch", records.len()));
        }
        let data = bytes
            .get(at + 12..at + 12 + length)
            .ok_or_else(|| format!("record {}: truncated data", records.len()))?;
        let crc = bytes
            .get(at + 12 + length..at + 16 + length)
            .ok_or_else(|| format!("record {}: truncated CRC", records.len()))?;
        if u32::from_le_bytes(crc.try_into().expect("4 bytes")) != masked_crc32c(data) {
            return Err(format!("record {}: data CRC mismatch", records.len()));
        }
        records.push(data.to_vec());
        at += 16 + length;
    }
    Ok(records)
}

/// The scalars of one metrics row: (tag, value) for every numeric or boolean leaf.
pub fn scalars(kind: &str, row: &serde_json::Value) -> Vec<(String, f32)> {
    fn walk(prefix: &str, value: &serde_json::Value, out: &mut Vec<(String, f32)>) {
        match value {
            serde_json::Value::Number(n) => {
                if let Some(x) = n.as_f64() {
                    out.push((prefix.to_string(), x as f32));
                }
            }
            serde_json::Value::Bool(b) => out.push((prefix.to_string(), f32::from(u8::from(*b)))),
            serde_json::Value::Object(map) => {
                for (key, v) in map {
                    if key != "kind" && key != "wall_time_s" {
                        walk(&format!("{prefix}/{key}"), v, out);
                    }
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(kind, row, &mut out);
    out
}

/// The step a row is logged at.
fn step_of(row: &serde_json::Value) -> Option<i64> {
    row.get("env_steps")
        .or_else(|| row.get("learner_steps"))
        .and_then(serde_json::Value::as_u64)
        .map(|s| s as i64)
}

pub struct EventWriter {
    path: PathBuf,
    writer: BufWriter<File>,
    last_step: i64,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing). `resumed_after`: the env steps of the
    /// checkpoint a resumed run continues from; what earlier files logged past it is dropped
    /// by TensorBoard.
    pub fn create(dir: &Path, resumed_after: Option<u64>) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let now = unix_s();
        let host = std::env::var("HOSTNAME")
            .ok()
            .filter(|h| !h.is_empty() && !h.contains('/'))
            .unwrap_or_else(|| "pact".into());
        // The name TensorBoard looks for; the pid and a per-process count keep two files of
        // one second apart.
        static OPENED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = OPENED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = dir.join(format!(
            "events.out.tfevents.{}.{host}.{}.{n}",
            now as u64,
            std::process::id()
        ));
        let file = std::fs::OpenOptions::new().create_new(true).write(true).open(&path)?;
        let mut writer = Self { path, writer: BufWriter::new(file), last_step: 0 };
        writer.write_event(Event {
            wall_time: now,
            step: 0,
            what: Some(What::FileVersion("brain.Event:2".into())),
        })?;
        if let Some(env_steps) = resumed_after {
            let step = env_steps as i64 + 1;
            writer.write_event(Event {
                wall_time: now,
                step,
                what: Some(What::SessionLog(SessionLog { status: SESSION_START })),
            })?;
            writer.last_step = step;
        }
        writer.writer.flush()?;
        Ok(writer)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Logs the scalars of one metrics row and flushes.
    pub fn write_row(&mut self, kind: &str, row: &serde_json::Value) -> std::io::Result<()> {
        let value: Vec<SummaryValue> = scalars(kind, row)
            .into_iter()
            .map(|(tag, v)| SummaryValue { tag, simple_value: Some(v) })
            .collect();
        if value.is_empty() {
            return Ok(());
        }
        let step = step_of(row).unwrap_or(self.last_step);
        self.last_step = step;
        // The row's own time (MetricsLog stamps it), so both files agree.
        let wall_time =
            row.get("wall_time_s").and_then(serde_json::Value::as_f64).unwrap_or_else(unix_s);
        self.write_event(Event { wall_time, step, what: Some(What::Summary(Summary { value })) })?;
        self.writer.flush()
    }

    fn write_event(&mut self, event: Event) -> std::io::Result<()> {
        self.writer.write_all(&record(&event.encode_to_vec()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc_matches_tensorflow() {
        // CRC-32C check value (RFC 3720 B.4): "123456789" -> 0xE3069283; masked by hand:
        // rotr(0xE3069283, 15) = 0x2507C60D, + 0xA282EAD8 = 0xC78AB0E5.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(masked_crc32c(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn rows_become_flat_tags_and_read_back_from_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = EventWriter::create(dir.path(), None).unwrap();
        let row = serde_json::json!({"kind": "update", "env_steps": 300, "critic": {"critic_loss": 0.5, "applied": true}, "segment_windows": [[1, 2, 3]], "algo": "pact", "q": 0.0});
        writer.write_row("update", &row).unwrap();
        writer.write_row("note", &serde_json::json!({"text": "no numbers"})).unwrap();
        let bytes = std::fs::read(writer.path()).unwrap();
        let events: Vec<Event> = read_records(&bytes)
            .unwrap()
            .iter()
            .map(|r| Event::decode(r.as_slice()).unwrap())
            .collect();
        assert_eq!(events.len(), 2, "a row without a number writes nothing");
        assert_eq!(events[0].what, Some(What::FileVersion("brain.Event:2".into())));
        assert_eq!(events[1].step, 300);
        let Some(What::Summary(summary)) = &events[1].what else { panic!("a summary") };
        let tags: Vec<(&str, f32)> =
            summary.value.iter().map(|v| (v.tag.as_str(), v.simple_value.unwrap())).collect();
        assert_eq!(
            tags,
            [
                ("update/critic/applied", 1.0),
                ("update/critic/critic_loss", 0.5),
                ("update/env_steps", 300.0),
                ("update/q", 0.0)
            ]
        );
        // A zero is on the wire (proto3 would drop a plain 0.0 float).
        assert!(
            SummaryValue { tag: "q".into(), simple_value: Some(0.0) }.encode_to_vec().len() > 3
        );
    }

    #[test]
    fn a_resumed_file_starts_a_session_past_the_checkpoint_and_corruption_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let writer = EventWriter::create(dir.path(), Some(5_000)).unwrap();
        let mut bytes = std::fs::read(writer.path()).unwrap();
        let events: Vec<Event> = read_records(&bytes)
            .unwrap()
            .iter()
            .map(|r| Event::decode(r.as_slice()).unwrap())
            .collect();
        assert_eq!(
            (events[1].step, events[1].what.clone()),
            (5_001, Some(What::SessionLog(SessionLog { status: 1 })))
        );
        let last = bytes.len() - 6;
        bytes[last] ^= 0xff;
        assert_eq!(read_records(&bytes).unwrap_err(), "record 1: data CRC mismatch");
        assert_eq!(read_records(&bytes[..bytes.len() - 2]).unwrap_err(), "record 1: truncated CRC");
    }
}
