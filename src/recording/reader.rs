use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::read::Options;

use super::images::{self, CAMERA_TOPIC_PREFIX};
use super::{
    EPISODE_TOPIC, EpisodeSummary, RUN_TOPIC, RecordingError, RunHeader, STEP_TOPIC, StepRecord,
};
use crate::camera::{CameraName, Frame};

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// MCAP record opcodes this reader looks at before the mcap crate does.
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
/// The largest decompression ratio a chunk may claim. JSON steps compress 5-10x; a claim far
/// beyond is a damaged size field.
const MAX_CHUNK_RATIO: u64 = 1000;

/// The little-endian u64 at `at`, if `bytes` holds it.
fn u64_le(bytes: &[u8], at: usize) -> Option<u64> {
    bytes.get(at..at.checked_add(8)?).map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
}

/// Walks the top-level records and refuses a chunk whose claimed uncompressed size is out of
/// all proportion to its compressed size: the mcap crate reserves that size before checking
/// anything, so one damaged field would abort the process on a failed allocation instead of
/// giving an error. A record that runs past the end (a truncated file) ends the walk; the
/// reader proper handles truncation.
fn check_chunk_sizes(bytes: &[u8]) -> Result<(), String> {
    let mut pos = MCAP_MAGIC.len();
    while let (Some(&opcode), Some(len)) = (bytes.get(pos), u64_le(bytes, pos + 1)) {
        let start = pos + 9;
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|len| start.checked_add(len))
            .filter(|&end| end <= bytes.len())
        else {
            break;
        };
        let content = &bytes[start..end];
        if opcode == OP_CHUNK {
            check_chunk(content)
                .map_err(|problem| format!("the chunk at byte {pos}: {problem}"))?;
        }
        if opcode == OP_FOOTER {
            break;
        }
        pos = end;
    }
    Ok(())
}

/// One chunk record's content: its claimed sizes in proportion, and its records' checksum
/// right, before anything parses them (the mcap crate parses records while it decompresses
/// and checks the checksum at the end, so damaged compressed bytes could reach its parser as
/// record lengths of any size).
fn check_chunk(content: &[u8]) -> Result<(), String> {
    use std::io::Read;
    let (Some(uncompressed), Some(crc_bytes), Some(name_len)) =
        (u64_le(content, 16), content.get(24..28), content.get(28..32))
    else {
        return Err("header cut short".into());
    };
    let crc = u32::from_le_bytes(crc_bytes.try_into().expect("4 bytes"));
    let name_len = u32::from_le_bytes(name_len.try_into().expect("4 bytes")) as usize;
    let name = content.get(32..32 + name_len).ok_or("header cut short")?;
    let compressed = u64_le(content, 32 + name_len).ok_or("header cut short")?;
    let data = usize::try_from(compressed)
        .ok()
        .and_then(|n| content.get(40 + name_len..(40 + name_len).checked_add(n)?))
        .ok_or_else(|| {
            format!("claims {compressed} compressed bytes, more than the record holds")
        })?;
    if uncompressed > compressed.max(1).saturating_mul(MAX_CHUNK_RATIO) {
        return Err(format!(
            "claims {uncompressed} bytes uncompressed from {compressed} compressed (a damaged size field)"
        ));
    }
    let mut hasher = crc32fast::Hasher::new();
    let mut produced = 0u64;
    let mut feed = |reader: &mut dyn Read| -> Result<(), String> {
        let mut buffer = [0u8; 64 * 1024];
        // One byte past the claim, to tell "too long" from "exactly right".
        let mut limited = reader.take(uncompressed + 1);
        loop {
            let n = limited.read(&mut buffer).map_err(|e| format!("cannot decompress: {e}"))?;
            if n == 0 {
                return Ok(());
            }
            hasher.update(&buffer[..n]);
            produced += n as u64;
        }
    };
    match name {
        b"" => feed(&mut &data[..])?,
        b"zstd" => feed(
            &mut zstd::stream::read::Decoder::new(data)
                .map_err(|e| format!("cannot decompress: {e}"))?,
        )?,
        // Other compressions are not built in; the mcap reader names them.
        _ => return Ok(()),
    }
    if produced != uncompressed {
        return Err(format!("decompresses to {produced} bytes, its header says {uncompressed}"));
    }
    if crc != 0 && hasher.finalize() != crc {
        return Err("its records do not match their checksum".into());
    }
    Ok(())
}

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
    read_inner(path, recover, FramesOf::These(&[]))
}

/// Whose camera frames a read decodes.
#[derive(Debug, Clone, Copy)]
enum FramesOf<'a> {
    /// The episodes with these numbers.
    These(&'a [u64]),
    /// Every episode's (the whole file's frames in memory).
    Every,
}

impl FramesOf<'_> {
    fn wants(self, episode: u64) -> bool {
        match self {
            FramesOf::These(episodes) => episodes.contains(&episode),
            FramesOf::Every => true,
        }
    }
}

/// The episodes of several recordings of one run, in order, each episode once: `paths` are
/// the logs a run's processes wrote one after another (a resumed run logs to a new file, and
/// may log again the episodes its earlier process recorded after its last checkpoint; the
/// later record is the one the resumed run trained on). The header is the first file's; a
/// truncation only the last file's can be (an earlier process that crashed left a truncated
/// file too, read up to its last complete episode when `recover`).
pub fn read_all(paths: &[PathBuf], recover: bool) -> Result<Recording, RecordingError> {
    read_all_with_frames(paths, recover, &[])
}

/// [`read_all`], with the camera frames of the episodes in `frames_of` decoded (as
/// [`read_with_frames`]).
pub fn read_all_with_frames(
    paths: &[PathBuf],
    recover: bool,
    frames_of: &[u64],
) -> Result<Recording, RecordingError> {
    let Some((first, later)) = paths.split_first() else {
        return Err(RecordingError::Corrupt {
            path: PathBuf::from("(no recording)"),
            detail: "no files to read".into(),
        });
    };
    let mut all = read_inner(first, recover, FramesOf::These(frames_of))?;
    for path in later {
        let next = read_inner(path, recover, FramesOf::These(frames_of))?;
        let again: std::collections::BTreeSet<u64> =
            next.episodes.iter().map(|e| e.summary.episode).collect();
        all.episodes.retain(|e| !again.contains(&e.summary.episode));
        all.episodes.extend(next.episodes);
        all.truncation = next.truncation.or(all.truncation);
    }
    Ok(all)
}

/// [`read`], with the camera frames of the episodes in `frames_of` decoded into their steps'
/// `frames` (and `next_frames`: the next step's, and for the last step the frames recorded
/// after it, or its own in a file that has none). Steps recorded without frames (a camera-less run, or
/// `vision.record_frames_every_steps` skipping them) have none. Decoding is per episode asked
/// for, since a long run's every frame would not fit in memory.
pub fn read_with_frames(
    path: &Path,
    recover: bool,
    frames_of: &[u64],
) -> Result<Recording, RecordingError> {
    read_inner(path, recover, FramesOf::These(frames_of))
}

/// [`read_with_frames`] for every episode of the file: for recordings small enough to hold
/// whole (a success classifier's labelled episodes).
pub fn read_with_every_frame(path: &Path, recover: bool) -> Result<Recording, RecordingError> {
    read_inner(path, recover, FramesOf::Every)
}

fn read_inner(
    path: &Path,
    recover: bool,
    frames_of: FramesOf<'_>,
) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path)
        .map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })?;
    if !bytes.starts_with(MCAP_MAGIC) {
        return Err(RecordingError::NotMcap { path: path.to_path_buf() });
    }
    let complete = bytes.len() >= 2 * MCAP_MAGIC.len() && bytes.ends_with(MCAP_MAGIC);
    let corrupt = |detail: String| RecordingError::Corrupt { path: path.to_path_buf(), detail };

    check_chunk_sizes(&bytes).map_err(corrupt)?;
    let stream = mcap::MessageStream::new_with_options(
        &bytes,
        Options::IgnoreEndMagic | Options::ValidateChunkCrcs,
    )
    .map_err(|e| corrupt(e.to_string()))?;
    let mut header: Option<RunHeader> = None;
    let mut episodes = Vec::new();
    let mut pending: BTreeMap<u64, Vec<StepRecord>> = BTreeMap::new();
    // Frames follow their step's message; decoded ones wait here until the episode ends.
    let mut last_step: Option<(u64, u32)> = None;
    let mut frames: BTreeMap<(u64, u32), Vec<(CameraName, Frame)>> = BTreeMap::new();
    let mut after_last: BTreeMap<(u64, u32), Vec<(CameraName, Frame)>> = BTreeMap::new();
    for (index, message) in stream.enumerate() {
        let message = match message {
            Ok(message) => message,
            // A file without its end stops mid-record: everything before is good.
            Err(_) if !complete => break,
            Err(e) => return Err(corrupt(format!("record after message {index}: {e}"))),
        };
        let topic = message.channel.topic.as_str();
        let parse_error =
            |e: serde_json::Error| corrupt(format!("message {index} on {topic}: {e}"));
        match topic {
            RUN_TOPIC => header = Some(serde_json::from_slice(&message.data).map_err(parse_error)?),
            STEP_TOPIC => {
                let step: StepRecord =
                    serde_json::from_slice(&message.data).map_err(parse_error)?;
                let steps = pending.entry(step.episode).or_default();
                if step.step as usize != steps.len() {
                    return Err(corrupt(format!(
                        "episode {} step {} follows {} steps (steps must be consecutive from 0)",
                        step.episode,
                        step.step,
                        steps.len()
                    )));
                }
                last_step = Some((step.episode, step.step));
                steps.push(step);
            }
            camera if camera.starts_with(CAMERA_TOPIC_PREFIX) => {
                let Some(key) = last_step.filter(|(episode, _)| frames_of.wants(*episode)) else {
                    continue;
                };
                let (name, frame) = images::decode_compressed_image(&message.data)
                    .map_err(|e| corrupt(format!("message {index} on {topic}: {e}")))?;
                // A camera's second frame at a step is what it saw after the episode's last
                // step (the writer adds it there): the last step's next frames.
                let seen = frames.entry(key).or_default();
                if seen.iter().any(|(camera, _)| *camera == name) {
                    after_last.entry(key).or_default().push((name, frame));
                } else {
                    seen.push((name, frame));
                }
            }
            EPISODE_TOPIC => {
                let summary: EpisodeSummary =
                    serde_json::from_slice(&message.data).map_err(parse_error)?;
                let steps = pending.remove(&summary.episode).unwrap_or_default();
                if steps.len() != summary.steps as usize {
                    return Err(corrupt(format!(
                        "episode {} summary says {} steps but the file holds {}",
                        summary.episode,
                        summary.steps,
                        steps.len()
                    )));
                }
                let mut steps = steps;
                if frames_of.wants(summary.episode) {
                    attach_frames(&mut steps, &mut frames, &mut after_last)
                        .map_err(|step| {
                            corrupt(format!(
                                "episode {} step {step} holds a camera's frame twice, and it is not the last step",
                                summary.episode
                            ))
                        })?;
                }
                episodes.push(Episode { summary, steps });
            }
            _ => {} // other channels (future additions) are not ours to check
        }
    }
    let header = header.ok_or_else(|| {
        corrupt(format!(
            "no {RUN_TOPIC} header message: not a pact recording, or cut before its first record"
        ))
    })?;
    let dropped_steps: usize = pending.values().map(Vec::len).sum();
    if complete {
        if dropped_steps > 0 {
            return Err(corrupt(format!("{dropped_steps} steps belong to no episode summary")));
        }
        return Ok(Recording { path: path.to_path_buf(), header, episodes, truncation: None });
    }
    let file_bytes = bytes.len() as u64;
    if !recover {
        return Err(RecordingError::Truncated {
            path: path.to_path_buf(),
            file_bytes,
            complete_episodes: episodes.len(),
        });
    }
    Ok(Recording {
        path: path.to_path_buf(),
        header,
        episodes,
        truncation: Some(Truncation { file_bytes, dropped_steps }),
    })
}

/// Moves an episode's decoded frames into its steps (`frames`, and `next_frames` from the step
/// after; the last step's from the frames recorded after it, else its own). Errs with the step
/// when a step other than the last holds a second frame of a camera.
fn attach_frames(
    steps: &mut [StepRecord],
    frames: &mut BTreeMap<(u64, u32), Vec<(CameraName, Frame)>>,
    after_last: &mut BTreeMap<(u64, u32), Vec<(CameraName, Frame)>>,
) -> Result<(), u32> {
    for step in steps.iter_mut() {
        if let Some(f) = frames.remove(&(step.episode, step.step)) {
            step.frames = f.into();
        }
    }
    super::link_next_frames(steps);
    let Some(&StepRecord { episode, step: last, .. }) = steps.last() else { return Ok(()) };
    let keys: Vec<(u64, u32)> =
        after_last.range((episode, 0)..=(episode, u32::MAX)).map(|(k, _)| *k).collect();
    for key in keys {
        let seen = after_last.remove(&key).expect("listed above");
        if key.1 != last {
            return Err(key.1);
        }
        if let Some(step) = steps.last_mut() {
            step.next_frames = seen.into();
        }
    }
    Ok(())
}
