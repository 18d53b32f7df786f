//! A gamepad as the person's intervention device, through Linux's evdev interface
//! (`/dev/input/eventN`), with the SpaceMouse's takeover semantics.
//!
//! - **Discovery**: the first input device whose key capabilities include `BTN_GAMEPAD`
//!   (0x130, the kernel's mark of a gamepad), unless `gamepad.device` names one.
//! - **Events**: the kernel's `struct input_event` records, 24 bytes on 64-bit Linux:
//!   a `timeval` (16 bytes), `u16 type`, `u16 code`, `i32 value`, native-endian. `EV_ABS`
//!   moves an axis, `EV_KEY` a button; the rest is ignored.
//! - **Axes**: the kernel's gamepad layout (Documentation/input/gamepad.rst): left stick
//!   `ABS_X/ABS_Y`, right stick `ABS_RX/ABS_RY`, analog triggers `ABS_Z/ABS_RZ`, d-pad
//!   `ABS_HAT0X/ABS_HAT0Y`. Each is normalised by the range the device reports (`EVIOCGABS`):
//!   sticks and d-pad to [-1, 1] about their centre, triggers to [0, 1].
//! - **Mapping** (`[gamepad]`): each twist component (dx, dy, dz, rx, ry, rz) reads a named
//!   input, `-` to flip it; `triggers` is the right trigger minus the left. One button closes
//!   the gripper, one opens it; others send the session's commands (success, failure, reset
//!   now, pause, quit), each once per press.
//! - **Intervention**: a mapped axis beyond the dead-band, or a gripper button, means the
//!   person has the arm. A device that disappears ends the takeover, warns once, and from then
//!   on asks the arm to hold until it is back.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use super::{
    Command, Commands, Hand, InterventionSource, PersonDevice, TakeoverReason, spawn_reader,
};
use crate::env::{Action, Observation};

impl GamepadConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        if !(0.0..1.0).contains(&self.dead_band) {
            return Err((
                "gamepad.dead_band",
                format!("must be in [0, 1), got {}", self.dead_band),
            ));
        }
        if !(self.gain > 0.0 && self.gain.is_finite()) {
            return Err(("gamepad.gain", format!("must be positive, got {}", self.gain)));
        }
        let buttons = self.buttons();
        for (i, (field, button)) in buttons.iter().enumerate() {
            if let Some((other, _)) = buttons[..i].iter().find(|(_, b)| b == button) {
                return Err((
                    "gamepad.buttons",
                    format!("{field} and {other} are both {button:?}: each button has one job"),
                ));
            }
        }
        Ok(())
    }
}
#[cfg(test)]
use crate::env::ACTION_DIM;

/// Bytes of one `struct input_event` on 64-bit Linux.
pub const EVENT_BYTES: usize = 24;
const EV_KEY: u16 = 0x01;
const EV_ABS: u16 = 0x03;
/// `BTN_GAMEPAD` = `BTN_SOUTH`.
pub const BTN_GAMEPAD: u16 = 0x130;
/// Absolute axis codes go up to `ABS_MAX`.
pub const ABS_COUNT: usize = 0x40;

/// One evdev event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputEvent {
    pub kind: u16,
    pub code: u16,
    pub value: i32,
}

impl InputEvent {
    /// The kernel's record of this event (a zero timestamp), as a device node delivers it.
    pub fn to_bytes(self) -> [u8; EVENT_BYTES] {
        let mut out = [0u8; EVENT_BYTES];
        out[16..18].copy_from_slice(&self.kind.to_ne_bytes());
        out[18..20].copy_from_slice(&self.code.to_ne_bytes());
        out[20..24].copy_from_slice(&self.value.to_ne_bytes());
        out
    }

    pub fn from_bytes(record: &[u8; EVENT_BYTES]) -> Self {
        Self {
            kind: u16::from_ne_bytes([record[16], record[17]]),
            code: u16::from_ne_bytes([record[18], record[19]]),
            value: i32::from_ne_bytes([record[20], record[21], record[22], record[23]]),
        }
    }
}

/// A named analog input of the kernel's gamepad layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    LeftX,
    LeftY,
    RightX,
    RightY,
    LeftTrigger,
    RightTrigger,
    /// The right trigger minus the left one.
    Triggers,
    HatX,
    HatY,
}

impl Input {
    const ALL: [Input; 9] = [
        Input::LeftX,
        Input::LeftY,
        Input::RightX,
        Input::RightY,
        Input::LeftTrigger,
        Input::RightTrigger,
        Input::Triggers,
        Input::HatX,
        Input::HatY,
    ];

    fn name(self) -> &'static str {
        match self {
            Input::LeftX => "left_x",
            Input::LeftY => "left_y",
            Input::RightX => "right_x",
            Input::RightY => "right_y",
            Input::LeftTrigger => "left_trigger",
            Input::RightTrigger => "right_trigger",
            Input::Triggers => "triggers",
            Input::HatX => "hat_x",
            Input::HatY => "hat_y",
        }
    }
}

/// A named button of the kernel's gamepad layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Button {
    /// A on Xbox pads, cross on PlayStation ones.
    South,
    East,
    North,
    West,
    LeftShoulder,
    RightShoulder,
    Select,
    Start,
    Mode,
}

impl Button {
    /// Its bit in [`Readings::buttons`].
    pub fn bit(self) -> u16 {
        1 << (self.code() - BTN_GAMEPAD)
    }

    pub fn code(self) -> u16 {
        match self {
            Button::South => 0x130,
            Button::East => 0x131,
            Button::North => 0x133,
            Button::West => 0x134,
            Button::LeftShoulder => 0x136,
            Button::RightShoulder => 0x137,
            Button::Select => 0x13a,
            Button::Start => 0x13b,
            Button::Mode => 0x13c,
        }
    }
}

/// Gamepad settings (`[gamepad]` in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GamepadConfig {
    /// The evdev node (`/dev/input/eventN`, or a stable udev name); unset, the first gamepad.
    #[serde(default)]
    pub device: Option<PathBuf>,
    /// Normalised deflection below which an axis reads 0 (and does not take over). Sticks
    /// rest less precisely than a SpaceMouse: 0.15.
    pub dead_band: f64,
    /// Gain on the mapped twist (1: full deflection = full action).
    pub gain: f64,
    /// For each twist component (dx, dy, dz, rx, ry, rz): the input it reads, `-` in front to
    /// flip it. The default: left stick forward = +x and left = +y, the triggers up and down,
    /// the right stick roll and pitch, the d-pad yaw.
    pub axis_map: [SignedInput; 6],
    pub close_button: Button,
    pub open_button: Button,
    /// The session's commands, one press each: the episode succeeded, failed for good, ends
    /// now (reset); pause or resume; stop the run (a training checkpoints).
    pub success_button: Button,
    pub failure_button: Button,
    pub reset_button: Button,
    pub pause_button: Button,
    pub quit_button: Button,
}

impl GamepadConfig {
    /// Every mapped button with its field's name.
    fn buttons(&self) -> [(&'static str, Button); 7] {
        [
            ("close_button", self.close_button),
            ("open_button", self.open_button),
            ("success_button", self.success_button),
            ("failure_button", self.failure_button),
            ("reset_button", self.reset_button),
            ("pause_button", self.pause_button),
            ("quit_button", self.quit_button),
        ]
    }

    /// The commands whose buttons went down between the held-button bits `before` and
    /// `after` ([`Readings::buttons`]).
    pub fn pressed_commands(&self, before: u16, after: u16) -> Vec<Command> {
        [
            (self.success_button, Command::Success),
            (self.failure_button, Command::Failure),
            (self.reset_button, Command::ResetNow),
            (self.pause_button, Command::Pause),
            (self.quit_button, Command::Quit),
        ]
        .into_iter()
        .filter(|(button, _)| after & button.bit() != 0 && before & button.bit() == 0)
        .map(|(_, command)| command)
        .collect()
    }
}

impl Default for GamepadConfig {
    /// `[gamepad]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "gamepad")
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GamepadError {
    #[error(
        "gamepad.axis_map entry {0:?} is not an input (one of {1}, optionally with a leading -)"
    )]
    BadAxis(String, String),
    #[error(
        "no gamepad among the input devices ({0}); is it plugged in, and readable (udev rule)?"
    )]
    NotFound(String),
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
}

/// An entry of `axis_map`: an input, flipped when written with a leading `-`. Parsed once,
/// when the config is read (a bad name is a config error naming it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct SignedInput {
    pub input: Input,
    pub flipped: bool,
}

impl SignedInput {
    pub fn parse(entry: &str) -> Result<Self, GamepadError> {
        let (flipped, name) = match entry.strip_prefix('-') {
            Some(rest) => (true, rest),
            None => (false, entry),
        };
        Input::ALL
            .iter()
            .find(|i| i.name() == name)
            .map(|&input| Self { input, flipped })
            .ok_or_else(|| {
                GamepadError::BadAxis(
                    entry.to_string(),
                    Input::ALL.iter().map(|i| i.name()).collect::<Vec<_>>().join(", "),
                )
            })
    }

    fn sign(self) -> f64 {
        if self.flipped { -1.0 } else { 1.0 }
    }
}

impl TryFrom<String> for SignedInput {
    type Error = GamepadError;
    fn try_from(entry: String) -> Result<Self, GamepadError> {
        Self::parse(&entry)
    }
}

impl From<SignedInput> for String {
    fn from(axis: SignedInput) -> String {
        format!("{}{}", if axis.flipped { "-" } else { "" }, axis.input.name())
    }
}

/// An axis's range as the device reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AbsRange {
    pub min: i32,
    pub max: i32,
}

impl AbsRange {
    /// `raw` in [-1, 1] about the centre, or, for a trigger (`from_zero`), in [0, 1] from `min`.
    pub fn normalise(self, raw: i32, from_zero: bool) -> f64 {
        let span = f64::from(self.max) - f64::from(self.min);
        if span <= 0.0 {
            return 0.0;
        }
        let unit = (f64::from(raw) - f64::from(self.min)) / span;
        if from_zero { unit.clamp(0.0, 1.0) } else { (2.0 * unit - 1.0).clamp(-1.0, 1.0) }
    }
}

/// The kernel's default ranges where the device reports none: xpad's sticks and triggers.
fn default_range(code: usize) -> AbsRange {
    match code {
        0x02 | 0x05 => AbsRange { min: 0, max: 1023 },
        0x10..=0x17 => AbsRange { min: -1, max: 1 },
        _ => AbsRange { min: -32768, max: 32767 },
    }
}

/// The device's latest state.
#[derive(Debug, Clone, PartialEq)]
pub struct Readings {
    /// Raw value per absolute axis code; `None` until the axis has moved.
    pub abs: [Option<i32>; ABS_COUNT],
    /// Reported ranges per axis code.
    pub ranges: [Option<AbsRange>; ABS_COUNT],
    /// Buttons held, as bits from `BTN_GAMEPAD` (bit i = code 0x130 + i).
    pub buttons: u16,
}

impl Default for Readings {
    fn default() -> Self {
        Self { abs: [None; ABS_COUNT], ranges: [None; ABS_COUNT], buttons: 0 }
    }
}

impl Readings {
    pub fn apply(&mut self, event: InputEvent) {
        match event.kind {
            EV_ABS if (event.code as usize) < ABS_COUNT => {
                self.abs[event.code as usize] = Some(event.value)
            }
            EV_KEY if (BTN_GAMEPAD..BTN_GAMEPAD + 16).contains(&event.code) => {
                let bit = 1u16 << (event.code - BTN_GAMEPAD);
                if event.value != 0 { self.buttons |= bit } else { self.buttons &= !bit }
            }
            _ => {}
        }
    }

    pub fn pressed(&self, button: Button) -> bool {
        self.buttons & button.bit() != 0
    }

    fn axis(&self, code: usize, from_zero: bool) -> f64 {
        let range = self.ranges[code].unwrap_or_else(|| default_range(code));
        // An axis that has not moved sits at rest: centred, or a released trigger.
        self.abs[code].map_or(0.0, |raw| range.normalise(raw, from_zero))
    }

    /// The named input, normalised.
    pub fn input(&self, input: Input) -> f64 {
        match input {
            Input::LeftX => self.axis(0x00, false),
            Input::LeftY => self.axis(0x01, false),
            Input::RightX => self.axis(0x03, false),
            Input::RightY => self.axis(0x04, false),
            Input::LeftTrigger => self.axis(0x02, true),
            Input::RightTrigger => self.axis(0x05, true),
            Input::Triggers => self.axis(0x05, true) - self.axis(0x02, true),
            Input::HatX => self.axis(0x10, false),
            Input::HatY => self.axis(0x11, false),
        }
    }
}

impl GamepadConfig {
    fn dead_banded(&self, v: f64) -> f64 {
        if v.abs() < self.dead_band {
            0.0
        } else {
            (v - self.dead_band * v.signum()) / (1.0 - self.dead_band)
        }
    }

    /// The TCP twist (action units) the readings ask for: normalised, dead-banded, mapped.
    pub fn twist(&self, r: &Readings) -> [f64; 6] {
        self.axis_map.map(|axis| {
            (self.dead_banded(r.input(axis.input)) * axis.sign() * self.gain).clamp(-1.0, 1.0)
        })
    }

    /// Whether the person is using the pad: a mapped axis beyond the dead-band, or a gripper
    /// button.
    pub fn engaged(&self, r: &Readings) -> bool {
        r.pressed(self.close_button)
            || r.pressed(self.open_button)
            || self.axis_map.iter().any(|axis| r.input(axis.input).abs() >= self.dead_band)
    }
}

/// Whether bit `bit` is set in a sysfs capability bitmap (`capabilities/key`: hex words, most
/// significant first, each as wide as the kernel's `long`, 64 bits here).
pub fn capability_bit(bitmap: &str, bit: usize) -> bool {
    let words: Vec<u64> =
        bitmap.split_whitespace().rev().filter_map(|w| u64::from_str_radix(w, 16).ok()).collect();
    words.get(bit / 64).is_some_and(|w| w >> (bit % 64) & 1 == 1)
}

/// Gamepads among `sys_class_input` (normally /sys/class/input): their /dev/input nodes and
/// names.
pub fn discover(sys_class_input: &Path) -> Result<Vec<(PathBuf, String)>, GamepadError> {
    let entries = std::fs::read_dir(sys_class_input).map_err(|e| GamepadError::Io {
        path: sys_class_input.to_path_buf(),
        detail: e.to_string(),
    })?;
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with("event") {
            continue;
        }
        let Ok(keys) = std::fs::read_to_string(entry.path().join("device/capabilities/key")) else {
            continue;
        };
        if capability_bit(&keys, BTN_GAMEPAD as usize) {
            let label = std::fs::read_to_string(entry.path().join("device/name"))
                .map(|n| n.trim().to_string())
                .unwrap_or_default();
            found.push((Path::new("/dev/input").join(&name), label));
        }
    }
    found.sort();
    Ok(found)
}

/// The ranges the device reports for each axis (`EVIOCGABS`); axes it lacks stay `None`.
#[cfg(target_os = "linux")]
fn axis_ranges(file: &std::fs::File) -> [Option<AbsRange>; ABS_COUNT] {
    use std::os::fd::AsRawFd;
    /// `struct input_absinfo`: value, minimum, maximum, fuzz, flat, resolution.
    #[repr(C)]
    #[derive(Default)]
    struct AbsInfo([i32; 6]);
    std::array::from_fn(|code| {
        // _IOR('E', 0x40 + code, struct input_absinfo): read, 24 bytes, type 'E'.
        let request = (2u64 << 30)
            | ((std::mem::size_of::<AbsInfo>() as u64) << 16)
            | (u64::from(b'E') << 8)
            | (0x40 + code as u64);
        let mut info = AbsInfo::default();
        // SAFETY: EVIOCGABS writes one input_absinfo into `info`, which is exactly that size
        // and lives for the call; a device without the axis returns an error and writes nothing.
        let status =
            unsafe { libc::ioctl(file.as_raw_fd(), request as _, &mut info as *mut AbsInfo) };
        (status >= 0 && info.0[2] > info.0[1])
            .then_some(AbsRange { min: info.0[1], max: info.0[2] })
    })
}

#[cfg(not(target_os = "linux"))]
fn axis_ranges(_file: &std::fs::File) -> [Option<AbsRange>; ABS_COUNT] {
    [None; ABS_COUNT]
}

/// The person with a gamepad, as an [`InterventionSource`].
pub struct GamepadOperator {
    config: GamepadConfig,
    readings: Arc<Mutex<Readings>>,
    connected: Arc<AtomicBool>,
    hand: Hand,
}

impl GamepadOperator {
    /// Reads events from `source` (an evdev node, a replay, or recorded bytes in tests) on a
    /// named thread, with the axis ranges `ranges`; command buttons go to `commands` as they
    /// go down. An error or end-of-file is a disconnect.
    pub fn spawn(
        config: GamepadConfig,
        ranges: [Option<AbsRange>; ABS_COUNT],
        mut source: Box<dyn Read + Send>,
        commands: Commands,
    ) -> Self {
        let readings = Arc::new(Mutex::new(Readings { ranges, ..Readings::default() }));
        let (r, mapping) = (readings.clone(), config.clone());
        let mut record = [0u8; EVENT_BYTES];
        let connected = spawn_reader("gamepad", move || {
            let read = source.read_exact(&mut record).is_ok();
            if read {
                let mut readings = r.lock().expect("gamepad readings");
                let before = readings.buttons;
                readings.apply(InputEvent::from_bytes(&record));
                for command in mapping.pressed_commands(before, readings.buttons) {
                    commands.push(command);
                }
            }
            read
        });
        Self { config, readings, connected, hand: Hand::new("gamepad") }
    }

    /// Opens `gamepad.device`, or the first gamepad `discover` finds; `record` wraps the
    /// node's bytes on their way in (an event recorder) when given.
    pub fn open(
        config: GamepadConfig,
        commands: Commands,
        record: impl FnOnce(Box<dyn Read + Send>) -> Box<dyn Read + Send>,
    ) -> Result<Self, GamepadError> {
        let path = match &config.device {
            Some(path) => path.clone(),
            None => discover(Path::new("/sys/class/input"))?
                .into_iter()
                .next()
                .map(|(p, _)| p)
                .ok_or_else(|| GamepadError::NotFound("/sys/class/input".into()))?,
        };
        let file = std::fs::File::open(&path)
            .map_err(|e| GamepadError::Io { path: path.clone(), detail: e.to_string() })?;
        let ranges = axis_ranges(&file);
        Ok(Self::spawn(config, ranges, record(Box::new(file)), commands))
    }

    /// Always in control (recording demonstrations, `pact teleop`): an untouched pad holds.
    pub fn demonstrating(mut self, on: bool) -> Self {
        self.hand.demonstrating(on);
        self
    }

    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::SeqCst)
    }
}

impl InterventionSource for GamepadOperator {
    fn reset(&mut self, _seed: u64) {
        self.hand.reset();
    }

    fn intervene(&mut self, _observation: &Observation, _policy_action: &Action) -> Option<Action> {
        let readings = self.readings.lock().expect("gamepad readings").clone();
        let gripper = if readings.pressed(self.config.close_button) {
            Some(-1.0)
        } else if readings.pressed(self.config.open_button) {
            Some(1.0)
        } else {
            None
        };
        self.hand.tick(
            self.connected(),
            self.config.engaged(&readings),
            gripper,
            self.config.twist(&readings),
        )
    }

    fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.hand.takeover_reason()
    }
}

impl PersonDevice for GamepadOperator {
    fn configure(&mut self, demonstrating: bool, handback_ticks: u32) {
        self.hand.configure(demonstrating, handback_ticks);
    }

    fn in_control(&self) -> bool {
        self.hand.in_control()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn abs(code: u16, value: i32) -> InputEvent {
        InputEvent { kind: EV_ABS, code, value }
    }

    fn key(code: u16, down: bool) -> InputEvent {
        InputEvent { kind: EV_KEY, code, value: i32::from(down) }
    }

    #[test]
    fn ranges_normalise_sticks_about_the_centre_and_triggers_from_zero() {
        let stick = AbsRange { min: -32768, max: 32767 };
        assert!((stick.normalise(32767, false) - 1.0).abs() < 1e-12);
        assert!((stick.normalise(-32768, false) + 1.0).abs() < 1e-12);
        // A DualShock's 0..255 stick: 128 is (2 * 128/255 - 1) = 0.00392 from centre.
        assert!((AbsRange { min: 0, max: 255 }.normalise(128, false) - 1.0 / 255.0).abs() < 1e-12);
        assert_eq!(AbsRange { min: 0, max: 1023 }.normalise(1023, true), 1.0);
        assert!(
            (AbsRange { min: 0, max: 1023 }.normalise(512, true) - 512.0 / 1023.0).abs() < 1e-12
        );
        assert_eq!(AbsRange { min: 5, max: 5 }.normalise(5, false), 0.0);
    }

    #[test]
    fn events_round_trip_through_the_kernel_record_and_update_the_readings() {
        let event = abs(0x01, -20000);
        assert_eq!(InputEvent::from_bytes(&event.to_bytes()), event);
        let mut r = Readings::default();
        for e in [
            abs(0x01, -32768),
            key(0x130, true),
            key(0x13b, true),
            key(0x13b, false),
            InputEvent { kind: 0, code: 0, value: 0 },
        ] {
            r.apply(e);
        }
        assert!(r.pressed(Button::South) && !r.pressed(Button::Start));
        assert!((r.input(Input::LeftY) + 1.0).abs() < 1e-12);
        // Untouched inputs rest at 0; a trigger at rest is released.
        assert_eq!((r.input(Input::RightX), r.input(Input::Triggers)), (0.0, 0.0));
    }

    #[test]
    fn the_default_map_with_its_dead_band() {
        let config = GamepadConfig::default();
        let mut r = Readings::default();
        // Left stick fully forward (negative y): +x at full speed. Right trigger half in:
        // (0.5 - 0.15) / 0.85 up. A stick resting at 10% deflection reads nothing.
        r.apply(abs(0x01, -32768));
        r.apply(abs(0x05, 512));
        r.apply(abs(0x03, 3277));
        let twist = config.twist(&r);
        assert!((twist[0] - 1.0).abs() < 1e-9, "{twist:?}");
        let up = (512.0 / 1023.0 - 0.15) / 0.85;
        assert!((twist[2] - up).abs() < 1e-9, "{twist:?}");
        assert_eq!((twist[1], twist[3], twist[4], twist[5]), (0.0, 0.0, 0.0, 0.0));
        assert!(config.engaged(&r));
        assert!(!config.engaged(&Readings {
            abs: {
                let mut a = [None; ABS_COUNT];
                a[0x03] = Some(3277);
                a
            },
            ..Readings::default()
        }));
    }

    #[test]
    fn a_bad_axis_name_is_refused_by_name() {
        let text = "[gamepad]\naxis_map = [\"-left_y\", \"-left_x\", \"triggers\", \"right_x\", \"-right_y\", \"dpad\"]\n";
        let err = crate::config::Config::from_toml_str(text, "pad.toml").unwrap_err().to_string();
        assert!(err.contains("\"dpad\"") && err.contains("hat_x"), "{err}");
        // And a good map reads back as it was written.
        let pad = crate::config::Config::from_toml_str(&text.replace("dpad", "-hat_x"), "pad.toml")
            .unwrap()
            .gamepad;
        assert_eq!(pad.axis_map, GamepadConfig::default().axis_map);
    }

    #[test]
    fn capability_bitmaps_name_gamepads() {
        // An Xbox pad's key bitmap (sysfs, most significant word first): bits 0x130.. set in
        // the fifth 64-bit word.
        // 0x7cdb = 0b0111_1100_1101_1011 from bit 48: BTN_SOUTH (0x130), EAST (0x131) and
        // START (0x13b) set, BTN_C (0x132) clear.
        let xpad = "7cdb000000000000 0 0 0 0";
        assert!(
            capability_bit(xpad, BTN_GAMEPAD as usize)
                && capability_bit(xpad, 0x131)
                && capability_bit(xpad, 0x13b)
        );
        assert!(!capability_bit(xpad, 0x132));
        assert!(capability_bit("1 0 0 0 0", 256));
        assert!(!capability_bit("120013 100000000", 0x130), "a keyboard");
    }

    #[test]
    fn a_push_takes_over_a_button_marks_success_once_and_a_disconnect_holds() {
        struct Recorded(std::io::Cursor<Vec<u8>>, Arc<AtomicBool>);
        impl Read for Recorded {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.read(buf)?;
                if n == 0 {
                    // Hold the device open until the test lets it go.
                    while !self.1.load(Ordering::SeqCst) {
                        std::thread::sleep(std::time::Duration::from_millis(2));
                    }
                }
                Ok(n)
            }
        }
        let bytes: Vec<u8> = [abs(0x00, 32767), key(0x130, true), key(0x13b, true)]
            .iter()
            .flat_map(|e| e.to_bytes())
            .collect();
        let unplug = Arc::new(AtomicBool::new(false));
        let commands = Commands::default();
        let mut operator = GamepadOperator::spawn(
            GamepadConfig::default(),
            [None; ABS_COUNT],
            Box::new(Recorded(std::io::Cursor::new(bytes), unplug.clone())),
            commands.clone(),
        );
        let observation = Observation::at_rest();
        // Let the reader apply all three events first.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !operator.readings.lock().unwrap().pressed(Button::Start) {
            assert!(std::time::Instant::now() < deadline, "the events were not read");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let action = operator.intervene(&observation, &Action::ZERO).expect("a takeover");
        // Left stick fully right: -left_x -> dy = -1; A held closes the gripper.
        assert!((action.0[1] + 1.0).abs() < 1e-9 && action.0[ACTION_DIM - 1] == -1.0, "{action:?}");
        assert_eq!(operator.takeover_reason(), Some(TakeoverReason::Person));
        assert_eq!(commands.take(), vec![Command::Success], "start marked success, once");
        unplug.store(true, Ordering::SeqCst);
        while operator.connected() {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let hold = operator.intervene(&observation, &Action::ZERO).unwrap();
        assert_eq!(hold.0[..6], [0.0; 6]);
    }
}
