//! Recorded device input: what a person's device delivered and when, replayed through the
//! device's own reader in place of the device node, or recorded from it.
//!
//! **The file** (`--device-events FILE`, written by `--record-device-events FILE`) is JSON
//! lines. The first is a header naming the device; every other line is one read from it, the
//! time since the session's clock started and the bytes, as hex (`"hex"`, any device) or as
//! text (`"text"`, the keyboard's keys):
//!
//! ```text
//! {"format":"pact-device-events","version":1,"device":"keyboard"}
//! {"t_s":1.0,"text":"rrrr"}
//! {"t_s":2.5,"hex":"0d"}
//! ```
//!
//! A gamepad's lines hold whole `struct input_event` records (24 bytes each), as the evdev
//! node delivers them. Everything in the file is checked before the session starts: times
//! finite, non-negative and in order, bytes present and well-formed, the whole file bounded.
//!
//! **Replay** runs on the virtual clock ([`super::clock::Clock::virtual_time`]): the reader
//! hands the device the bytes of each line once the clock has reached its time, and the clock's
//! tick waits until the device has taken them in. So the input of the line at `t_s` is in the
//! device's state from the control step at that time on, exactly, on every run. After the last
//! line the device stays connected and idle, as a person who let go.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::InterventionDevice;
use super::clock::Clock;
use super::gamepad::EVENT_BYTES;

/// The header's `format`.
pub const FORMAT: &str = "pact-device-events";
pub const VERSION: u32 = 1;
/// A recorded session's file may be this long (some hours of a person's input).
pub const MAX_FILE_BYTES: u64 = 64 << 20;

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    version: u32,
    device: InterventionDevice,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Line {
    t_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    hex: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    text: Option<String>,
}

/// One read from the device: at `at` since the session's start, these bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceEvent {
    pub at: Duration,
    pub bytes: Vec<u8>,
}

/// A device event file that cannot be replayed: the file, the line (1-based) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{}: {reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct EventFileError {
    pub path: PathBuf,
    pub line: Option<usize>,
    pub reason: String,
}

/// The events of `path`, checked, for `device`.
pub fn read_events(
    path: &Path,
    device: InterventionDevice,
) -> Result<Vec<DeviceEvent>, EventFileError> {
    let error = |line: Option<usize>, reason: String| EventFileError {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let text = crate::util::bounded::read_to_string(path, MAX_FILE_BYTES)
        .map_err(|e| error(None, e.to_string()))?;
    parse_events(&text, device).map_err(|(line, reason)| error(line, reason))
}

/// [`read_events`] on the file's text; the error's line is 1-based.
pub fn parse_events(
    text: &str,
    device: InterventionDevice,
) -> Result<Vec<DeviceEvent>, (Option<usize>, String)> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, first) = lines.next().ok_or((None, "empty: no header line".to_string()))?;
    let header: Header = serde_json::from_str(first).map_err(|e| {
        (Some(1), format!("not a device event header ({e}); expected {}", example_header(device)))
    })?;
    if header.format != FORMAT || header.version != VERSION {
        return Err((
            Some(1),
            format!(
                "format {:?} version {}, expected {FORMAT:?} version {VERSION}",
                header.format, header.version
            ),
        ));
    }
    if header.device != device {
        return Err((
            Some(1),
            format!(
                "recorded from the {}, but the session's device is the {}",
                header.device.name(),
                device.name()
            ),
        ));
    }
    let mut events: Vec<DeviceEvent> = Vec::new();
    for (index, raw) in lines {
        let at_line = |reason: String| (Some(index + 1), reason);
        let line: Line = serde_json::from_str(raw).map_err(|e| at_line(e.to_string()))?;
        if !(line.t_s.is_finite() && line.t_s >= 0.0 && line.t_s < 1e7) {
            return Err(at_line(format!("t_s must be seconds in [0, 1e7), got {}", line.t_s)));
        }
        let at = Duration::from_secs_f64(line.t_s);
        if let Some(last) = events.last()
            && at < last.at
        {
            return Err(at_line(format!(
                "t_s {} is before the previous line's {}: lines must be in time order",
                line.t_s,
                last.at.as_secs_f64()
            )));
        }
        let bytes = match (line.hex, line.text) {
            (Some(hex), None) => decode_hex(&hex).map_err(at_line)?,
            (None, Some(text)) => text.into_bytes(),
            _ => return Err(at_line("needs exactly one of \"hex\" and \"text\"".into())),
        };
        if bytes.is_empty() {
            return Err(at_line("holds no bytes".into()));
        }
        if device == InterventionDevice::Gamepad && !bytes.len().is_multiple_of(EVENT_BYTES) {
            return Err(at_line(format!(
                "{} bytes: a gamepad delivers whole {EVENT_BYTES}-byte input_event records",
                bytes.len()
            )));
        }
        events.push(DeviceEvent { at, bytes });
    }
    Ok(events)
}

fn example_header(device: InterventionDevice) -> String {
    serde_json::to_string(&Header { format: FORMAT.into(), version: VERSION, device })
        .expect("a header serialises")
}

fn decode_hex(hex: &str) -> Result<Vec<u8>, String> {
    if !hex.len().is_multiple_of(2) {
        return Err(format!("\"hex\" has an odd number of digits ({})", hex.len()));
    }
    (0..hex.len())
        .step_by(2)
        .map(|i| {
            u8::from_str_radix(&hex[i..i + 2], 16).map_err(|_| {
                format!("\"hex\" has a non-hex digit pair {:?} at {i}", &hex[i..i + 2])
            })
        })
        .collect()
}

fn encode_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Where a replay stands: the clock's time and how many events the device has taken in.
#[derive(Debug)]
struct GateState {
    times: Arc<[Duration]>,
    now: Duration,
    /// Events the device has read and applied (it asked for more after them).
    consumed: usize,
}

/// The virtual clock's hold on a replay: [`Gate::advance_to`] returns once the device has
/// taken in every event due by then.
#[derive(Debug, Clone)]
pub struct Gate(Arc<(Mutex<GateState>, Condvar)>);

/// How long the clock waits for the device to take in its due input before going on without
/// it (a device reader that died would otherwise hold the run forever).
const TAKE_IN_LIMIT: Duration = Duration::from_secs(10);

impl Gate {
    pub fn advance_to(&self, now: Duration) {
        let (state, changed) = &*self.0;
        let mut state = state.lock().expect("replay gate");
        state.now = state.now.max(now);
        changed.notify_all();
        let deadline = std::time::Instant::now() + TAKE_IN_LIMIT;
        loop {
            let due = state.times.partition_point(|t| *t <= state.now);
            if state.consumed >= due {
                return;
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                tracing::error!(
                    "the device did not take in its replayed input within {TAKE_IN_LIMIT:?}: going on without it"
                );
                state.consumed = due;
                return;
            }
            state = changed.wait_timeout(state, left).expect("replay gate").0;
        }
    }

    /// Whether every event has been handed to the device (nothing more will arrive).
    pub fn finished(&self) -> bool {
        let state = self.0.0.lock().expect("replay gate");
        state.consumed >= state.times.len()
    }
}

/// The device's byte source during a replay: blocks until the clock reaches each event's time.
pub struct Replay {
    events: Arc<[DeviceEvent]>,
    gate: Gate,
    /// The event being handed out, and how many of its bytes have been.
    position: usize,
    offset: usize,
}

/// A replay of `events` and the gate its clock waits on.
pub fn replay(events: Vec<DeviceEvent>) -> (Replay, Gate) {
    let times: Arc<[Duration]> = events.iter().map(|e| e.at).collect();
    let gate = Gate(Arc::new((
        Mutex::new(GateState { times, now: Duration::ZERO, consumed: 0 }),
        Condvar::new(),
    )));
    (Replay { events: events.into(), gate: gate.clone(), position: 0, offset: 0 }, gate)
}

impl Read for Replay {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let (state, changed) = &*self.gate.0;
        let mut state = state.lock().expect("replay gate");
        if let Some(event) = self.events.get(self.position)
            && self.offset == event.bytes.len()
        {
            // The device asks again: it has applied the whole previous event.
            self.position += 1;
            self.offset = 0;
            state.consumed = self.position;
            changed.notify_all();
        }
        // After the last event the device stays connected and idle.
        while self.events.get(self.position).is_none_or(|event| event.at > state.now) {
            state = changed.wait(state).expect("replay gate");
        }
        let event = &self.events[self.position];
        let n = buf.len().min(event.bytes.len() - self.offset);
        buf[..n].copy_from_slice(&event.bytes[self.offset..self.offset + n]);
        self.offset += n;
        Ok(n)
    }
}

/// A new event file with its header written, ready to record a live device
/// ([`EventLog::recording`]).
pub struct EventLog {
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl EventLog {
    /// Creates `path` (never over an existing file) with the header for `device`.
    pub fn create(path: &Path, device: InterventionDevice) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(path)?;
        let mut out = std::io::BufWriter::new(file);
        writeln!(out, "{}", example_header(device))?;
        out.flush()?;
        Ok(Self { out, path: path.to_path_buf() })
    }

    /// `source` recording into this file, stamped with `clock`.
    pub fn recording<R: Read>(self, source: R, clock: Clock) -> Recorder<R> {
        Recorder { source, clock, log: self, failed: false }
    }
}

/// A live device's byte source that also writes what it delivers to an [`EventLog`], stamped
/// with the session's clock; each line is flushed as it is written, so a crash keeps the input
/// up to it.
pub struct Recorder<R> {
    source: R,
    clock: Clock,
    log: EventLog,
    failed: bool,
}

impl<R: Read> Read for Recorder<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.source.read(buf)?;
        if n > 0 && !self.failed {
            let line = Line {
                t_s: self.clock.since_start().as_secs_f64(),
                hex: Some(encode_hex(&buf[..n])),
                text: None,
            };
            let out = &mut self.log.out;
            let written = serde_json::to_string(&line)
                .map_err(std::io::Error::other)
                .and_then(|json| writeln!(out, "{json}"))
                .and_then(|()| out.flush());
            if let Err(e) = written {
                // The session goes on; what was recorded so far stays readable.
                tracing::error!(
                    "{}: stopped recording device events: {e}",
                    self.log.path.display()
                );
                self.failed = true;
            }
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(device: &str) -> String {
        format!("{{\"format\":\"pact-device-events\",\"version\":1,\"device\":\"{device}\"}}\n")
    }

    #[test]
    fn a_well_formed_file_parses_to_timed_bytes() {
        let text =
            header("keyboard") + "{\"t_s\":1.0,\"text\":\"rr\"}\n\n{\"t_s\":1.5,\"hex\":\"0d\"}\n";
        let events = parse_events(&text, InterventionDevice::Keyboard).unwrap();
        assert_eq!(
            events,
            vec![
                DeviceEvent { at: Duration::from_secs(1), bytes: b"rr".to_vec() },
                DeviceEvent { at: Duration::from_millis(1500), bytes: vec![0x0d] },
            ]
        );
    }

    #[test]
    fn every_malformed_line_is_refused_with_its_line_and_reason() {
        let kb = InterventionDevice::Keyboard;
        let cases: &[(&str, String, Option<usize>, &str)] = &[
            ("empty", String::new(), None, "no header"),
            ("not json", "hello\n".into(), Some(1), "not a device event header"),
            ("wrong device", header("gamepad"), Some(1), "recorded from the gamepad"),
            (
                "wrong version",
                "{\"format\":\"pact-device-events\",\"version\":7,\"device\":\"keyboard\"}".into(),
                Some(1),
                "version 7",
            ),
            ("negative time", header("keyboard") + "{\"t_s\":-1,\"text\":\"r\"}", Some(2), "t_s"),
            (
                "out of order",
                header("keyboard") + "{\"t_s\":2,\"text\":\"r\"}\n{\"t_s\":1,\"text\":\"r\"}",
                Some(3),
                "time order",
            ),
            (
                "both",
                header("keyboard") + "{\"t_s\":1,\"text\":\"r\",\"hex\":\"00\"}",
                Some(2),
                "exactly one",
            ),
            ("neither", header("keyboard") + "{\"t_s\":1}", Some(2), "exactly one"),
            ("bad hex", header("keyboard") + "{\"t_s\":1,\"hex\":\"0g\"}", Some(2), "non-hex"),
            ("odd hex", header("keyboard") + "{\"t_s\":1,\"hex\":\"0\"}", Some(2), "odd"),
            ("no bytes", header("keyboard") + "{\"t_s\":1,\"text\":\"\"}", Some(2), "no bytes"),
            (
                "unknown field",
                header("keyboard") + "{\"t_s\":1,\"text\":\"r\",\"x\":1}",
                Some(2),
                "unknown field",
            ),
        ];
        for (name, text, line, reason) in cases {
            let (at, message) = parse_events(text, kb).unwrap_err();
            assert_eq!(at, *line, "{name}: {message}");
            assert!(message.contains(reason), "{name}: {message}");
        }
        let partial = header("gamepad") + "{\"t_s\":1,\"hex\":\"00\"}";
        let (_, message) = parse_events(&partial, InterventionDevice::Gamepad).unwrap_err();
        assert!(message.contains("24-byte"), "{message}");
    }

    #[test]
    fn a_replay_hands_each_event_over_at_its_time_and_the_clock_waits_for_it() {
        let events = vec![
            DeviceEvent { at: Duration::ZERO, bytes: b"a".to_vec() },
            DeviceEvent { at: Duration::from_millis(300), bytes: b"bc".to_vec() },
        ];
        let (mut source, gate) = replay(events);
        let clock = Clock::virtual_time(10.0, Some(gate));
        let seen = Arc::new(Mutex::new(Vec::<(u8, Duration)>::new()));
        let (log, reader_clock) = (seen.clone(), clock.clone());
        std::thread::spawn(move || {
            let mut byte = [0u8; 1];
            while source.read_exact(&mut byte).is_ok() {
                log.lock().unwrap().push((byte[0], reader_clock.since_start()));
            }
        });
        clock.settle();
        assert_eq!(*seen.lock().unwrap(), vec![(b'a', Duration::ZERO)], "due at once");
        clock.tick();
        clock.tick();
        assert_eq!(seen.lock().unwrap().len(), 1, "nothing due before 300 ms");
        clock.tick();
        let seen = seen.lock().unwrap().clone();
        assert_eq!(
            seen.iter().map(|(b, _)| *b).collect::<Vec<_>>(),
            b"abc".to_vec(),
            "both bytes in by the tick that reached 300 ms"
        );
        assert_eq!(seen[2].1, Duration::from_millis(300));
    }

    #[test]
    fn a_recording_replays_to_the_bytes_it_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        let clock = Clock::virtual_time(10.0, None);
        let mut recorder = EventLog::create(&path, InterventionDevice::Keyboard)
            .unwrap()
            .recording(&b"w \r"[..], clock.clone());
        let mut byte = [0u8; 1];
        while recorder.read(&mut byte).unwrap() == 1 {
            clock.tick();
        }
        let events = read_events(&path, InterventionDevice::Keyboard).unwrap();
        assert_eq!(
            events.iter().map(|e| (e.at.as_millis(), e.bytes.clone())).collect::<Vec<_>>(),
            vec![(0, b"w".to_vec()), (100, b" ".to_vec()), (200, b"\r".to_vec())]
        );
        assert!(
            EventLog::create(&path, InterventionDevice::Keyboard).is_err(),
            "never over an existing file"
        );
    }
}
