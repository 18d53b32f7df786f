use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::read::Options;

use super::{EPISODE_TOPIC, EpisodeSummary, RUN_TOPIC, RecordingError, RunHeader, STEP_TOPIC, StepRecord};

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// One complete episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub summary: EpisodeSummary,
    pub steps: Vec<StepRecord>,
}

/// What a truncated file lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncation {
    pub file_bytes: u64,
    /// Steps of the episode in progress when the writer stopped (dropped).
    pub dropped_steps: usize,
}

/// A whole recording, checked: every episode has all its steps in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub path: PathBuf,
    pub header: RunHeader,
    pub episodes: Vec<Episode>,
    /// Set when the file had no footer and `recover` was asked for.
    pub truncation: Option<Truncation>,
}

/// Reads and checks a recording. A truncated file (a crash mid-recording) is an error unless
/// `recover`, in which case its complete episodes are returned and `truncation` says what was
/// dropped. Damage anywhere else is always an error naming the file and what is wrong.
pub fn read(path: &Path, recover: bool) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })?;
    if !bytes.starts_with(MCAP_MAGIC) {
        return Err(RecordingError::NotMcap { path: path.to_path_buf() });
    }
    let complete = bytes.len() >= 2 * MCAP_MAGIC.len() && bytes.ends_with(MCAP_MAGIC);
    let corrupt = |detail: String| RecordingError::Corrupt { path: path.to_path_buf(), detail };

    let stream = mcap::MessageStream::new_with_options(&bytes, Options::IgnoreEndMagic | Options::ValidateChunkCrcs)
        .map_err(|e| corrupt(e.to_string()))?;
    let mut header: Option<RunHeader> = None;
    let mut episodes = Vec::new();
    let mut pending: BTreeMap<u64, Vec<StepRecord>> = BTreeMap::new();
    for (index, message) in stream.enumerate() {
        let message = match message {
            Ok(message) => message,
            // A file without its end stops mid-record: everything before is good.
            Err(_) if !complete => break,
            Err(e) => return Err(corrupt(format!("record after message {index}: {e}"))),
        };
        let topic = message.channel.topic.as_str();
        let parse_error = |e: serde_json::Error| corrupt(format!("message {index} on {topic}: {e}"));
        match topic {
            RUN_TOPIC => header = Some(serde_json::from_slice(&message.data).map_err(parse_error)?),
            STEP_TOPIC => {
                let step: StepRecord = serde_json::from_slice(&message.data).map_err(parse_error)?;
                let steps = pending.entry(step.episode).or_default();
                if step.step as usize != steps.len() {
                    return Err(corrupt(format!(
                        "episode {} step {} follows {} steps (steps must be consecutive from 0)",
                        step.episode,
                        step.step,
                        steps.len()
                    )));
                }
                steps.push(step);
            }
            EPISODE_TOPIC => {
                let summary: EpisodeSummary = serde_json::from_slice(&message.data).map_err(parse_error)?;
                let steps = pending.remove(&summary.episode).unwrap_or_default();
                if steps.len() != summary.steps as usize {
                    return Err(corrupt(format!(
                        "episode {} summary says {} steps but the file holds {}",
                        summary.episode,
                        summary.steps,
                        steps.len()
                    )));
                }
                episodes.push(Episode { summary, steps });
            }
            _ => {} // other channels (future additions) are not ours to check
        }
    }
    let header = header.ok_or_else(|| corrupt(format!("no {RUN_TOPIC} header message: not a pact recording, or cut before its first record")))?;
    let dropped_steps: usize = pending.values().map(Vec::len).sum();
    if complete {
        if dropped_steps > 0 {
            return Err(corrupt(format!("{dropped_steps} steps belong to no episode summary")));
        }
        return Ok(Recording { path: path.to_path_buf(), header, episodes, truncation: None });
    }
    let file_bytes = bytes.len() as u64;
    if !recover {
        return Err(RecordingError::Truncated { path: path.to_path_buf(), file_bytes, complete_episodes: episodes.len() });
    }
    Ok(Recording { path: path.to_path_buf(), header, episodes, truncation: Some(Truncation { file_bytes, dropped_steps }) })
}
