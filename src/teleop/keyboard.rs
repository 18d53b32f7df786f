//! The terminal's keyboard as an intervention device, for the simulation (`pact teleop --device
//! keyboard`): no hardware needed to feel the task, check axis directions or record a few
//! demonstrations by hand. Not offered on the real arm: a terminal reports presses, not
//! releases, so it has no dead-man behaviour worth trusting near hardware.
//!
//! Keys: `w`/`s` move the tool +x/-x, `a`/`d` +y/-y, `r`/`f` up/down, `j`/`l` roll, `i`/`k`
//! pitch, `q`/`e` yaw, space toggles the gripper. A terminal repeats a held key (after a
//! delay of a few hundred ms, then some 30 times a second), so a key keeps its motion for
//! `hold_ms` after each press: holding a key moves steadily, letting go stops within that.
//! Any motion key held, or the gripper toggled, takes over from the policy. The session's
//! commands ([`Command`]): Enter success, `x` failure, `n` reset now, `p` pause and resume,
//! Ctrl-D quit (Ctrl-C too). Times are the session clock's, so a replay holds keys exactly.

use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::clock::Clock;
use super::{
    Command, Commands, Hand, InterventionSource, PersonDevice, TakeoverReason, spawn_reader,
};
use crate::env::{Action, Observation};

impl KeyboardConfig {
    /// The section's rules; the error names the field.
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        if !(0.0..=1.0).contains(&self.speed) {
            return Err(("keyboard.speed", format!("must be in [0, 1], got {}", self.speed)));
        }
        if !(1..=5_000).contains(&self.hold_ms) {
            return Err(("keyboard.hold_ms", format!("must be in 1..=5000, got {}", self.hold_ms)));
        }
        Ok(())
    }
}
#[cfg(test)]
use crate::env::ACTION_DIM;

/// Keyboard settings (`[keyboard]` in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyboardConfig {
    /// Action magnitude of a held key (1 = the full per-step translation or rotation).
    pub speed: f64,
    /// How long one press keeps its motion, ms: longer than the terminal's repeat interval.
    pub hold_ms: u64,
}

impl Default for KeyboardConfig {
    /// `[keyboard]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "keyboard")
    }
}

/// What a byte from the terminal asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// Twist component 0-5 (dx, dy, dz, roll, pitch, yaw), positive or negative.
    Move {
        component: usize,
        positive: bool,
    },
    ToggleGripper,
    Command(Command),
}

/// The help line for the session's command keys (the keyboard's, and a SpaceMouse person's).
pub const COMMAND_KEYS_HELP: &str = "Enter success, x failure, n reset, p pause, Ctrl-D quit";

/// The help line for the keyboard's motion keys, shown before [`COMMAND_KEYS_HELP`].
pub const MOTION_KEYS_HELP: &str =
    "w/s x, a/d y, r/f z, j/l roll, i/k pitch, q/e yaw, space gripper";

/// The key a byte is, if any.
pub fn key_of(byte: u8) -> Option<Key> {
    let mv = |component, positive| Some(Key::Move { component, positive });
    let command = |command| Some(Key::Command(command));
    match byte.to_ascii_lowercase() {
        b'\r' | b'\n' => command(Command::Success),
        b'x' => command(Command::Failure),
        b'n' => command(Command::ResetNow),
        b'p' => command(Command::Pause),
        // Ctrl-D: in raw mode a byte, not the end of input.
        0x04 => command(Command::Quit),
        b'w' => mv(0, true),
        b's' => mv(0, false),
        b'a' => mv(1, true),
        b'd' => mv(1, false),
        b'r' => mv(2, true),
        b'f' => mv(2, false),
        b'l' => mv(3, true),
        b'j' => mv(3, false),
        b'i' => mv(4, true),
        b'k' => mv(4, false),
        b'q' => mv(5, true),
        b'e' => mv(5, false),
        b' ' => Some(Key::ToggleGripper),
        _ => None,
    }
}

/// The last press of each motion key (component, sign), and gripper toggles not yet taken.
#[derive(Debug, Clone, Default)]
pub struct Presses {
    last: [[Option<Instant>; 2]; 6],
    toggles: u32,
}

impl Presses {
    pub fn press(&mut self, key: Key, at: Instant) {
        match key {
            Key::Move { component, positive } => {
                self.last[component][usize::from(positive)] = Some(at)
            }
            Key::ToggleGripper => self.toggles += 1,
            Key::Command(_) => {}
        }
    }

    /// The twist at `now`: each component the speed in the direction pressed within `hold`
    /// (both directions at once cancel).
    pub fn twist(&self, now: Instant, hold: Duration, speed: f64) -> [f64; 6] {
        let live =
            |at: Option<Instant>| at.is_some_and(|t| now.saturating_duration_since(t) <= hold);
        std::array::from_fn(|c| {
            speed
                * (f64::from(u8::from(live(self.last[c][1])))
                    - f64::from(u8::from(live(self.last[c][0]))))
        })
    }
}

/// Puts the terminal on standard input into raw mode (bytes as typed, no echo; Ctrl-C still
/// interrupts) and restores it when dropped.
#[cfg(unix)]
struct RawTerminal {
    saved: libc::termios,
}

#[cfg(unix)]
impl RawTerminal {
    fn enter() -> std::io::Result<Self> {
        // SAFETY: tcgetattr/tcsetattr on fd 0 with a termios we own; a zeroed termios is a
        // valid value for tcgetattr to overwrite.
        unsafe {
            let mut saved: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut saved) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            let mut raw = saved;
            raw.c_lflag &= !(libc::ICANON | libc::ECHO);
            raw.c_cc[libc::VMIN] = 1;
            raw.c_cc[libc::VTIME] = 0;
            if libc::tcsetattr(0, libc::TCSANOW, &raw) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Self { saved })
        }
    }
}

#[cfg(unix)]
impl Drop for RawTerminal {
    fn drop(&mut self) {
        // SAFETY: restores the attributes read in `enter` on the same fd.
        unsafe {
            libc::tcsetattr(0, libc::TCSANOW, &self.saved);
        }
    }
}

/// The person at the keyboard, as an [`InterventionSource`].
pub struct KeyboardOperator {
    config: KeyboardConfig,
    clock: Clock,
    presses: Arc<Mutex<Presses>>,
    connected: Arc<AtomicBool>,
    hand: Hand,
    toggles_taken: u32,
    #[cfg(unix)]
    _terminal: Option<RawTerminal>,
}

impl KeyboardOperator {
    /// Reads key bytes from `source` on a named thread (standard input, a replay, or recorded
    /// bytes in tests), stamped with `clock`; command keys go to `commands`. End-of-file or an
    /// error is a disconnect.
    pub fn spawn(
        config: KeyboardConfig,
        mut source: Box<dyn Read + Send>,
        clock: Clock,
        commands: Commands,
    ) -> Self {
        let presses = Arc::new(Mutex::new(Presses::default()));
        let (p, stamp) = (presses.clone(), clock.clone());
        let mut byte = [0u8; 1];
        let connected = spawn_reader("keyboard", move || {
            let read = source.read_exact(&mut byte).is_ok();
            match key_of(byte[0]).filter(|_| read) {
                Some(Key::Command(command)) => commands.push(command),
                Some(key) => p.lock().expect("keyboard presses").press(key, stamp.now()),
                None => {}
            }
            read
        });
        Self {
            config,
            clock,
            presses,
            connected,
            hand: Hand::new("keyboard"),
            toggles_taken: 0,
            #[cfg(unix)]
            _terminal: None,
        }
    }

    /// The terminal on standard input, in raw mode while this lives; `record` wraps the
    /// terminal's bytes on their way in (an event recorder) when given.
    pub fn open(
        config: KeyboardConfig,
        clock: Clock,
        commands: Commands,
        record: impl FnOnce(Box<dyn Read + Send>) -> Box<dyn Read + Send>,
    ) -> std::io::Result<Self> {
        #[cfg(unix)]
        let terminal = RawTerminal::enter()?;
        let mut operator = Self::spawn(config, record(Box::new(std::io::stdin())), clock, commands);
        #[cfg(unix)]
        {
            operator._terminal = Some(terminal);
        }
        Ok(operator)
    }

    /// Always in control (`pact teleop`, demonstrations): no key held holds the arm.
    pub fn demonstrating(mut self, on: bool) -> Self {
        self.hand.demonstrating(on);
        self
    }
}

impl InterventionSource for KeyboardOperator {
    fn reset(&mut self, _seed: u64) {
        self.hand.reset();
    }

    fn intervene(&mut self, _observation: &Observation, _policy_action: &Action) -> Option<Action> {
        let presses = self.presses.lock().expect("keyboard presses").clone();
        let twist = presses.twist(
            self.clock.now(),
            Duration::from_millis(self.config.hold_ms),
            self.config.speed.clamp(0.0, 1.0),
        );
        let toggles = presses.toggles - self.toggles_taken;
        self.toggles_taken = presses.toggles;
        let gripper = (toggles % 2 == 1).then(|| -self.hand.gripper());
        let engaged = toggles > 0 || twist.iter().any(|v| *v != 0.0);
        self.hand.tick(self.connected.load(Ordering::SeqCst), engaged, gripper, twist)
    }

    fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.hand.takeover_reason()
    }
}

impl PersonDevice for KeyboardOperator {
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

    #[test]
    fn keys_map_to_signed_components_and_a_press_lasts_its_hold() {
        assert_eq!(key_of(b'W'), Some(Key::Move { component: 0, positive: true }));
        assert_eq!(key_of(b'e'), Some(Key::Move { component: 5, positive: false }));
        assert_eq!(key_of(b' '), Some(Key::ToggleGripper));
        assert_eq!(key_of(b'z'), None);
        for (byte, command) in [
            (b'\r', Command::Success),
            (b'\n', Command::Success),
            (b'X', Command::Failure),
            (b'n', Command::ResetNow),
            (b'p', Command::Pause),
            (0x04, Command::Quit),
        ] {
            assert_eq!(key_of(byte), Some(Key::Command(command)), "{byte:#x}");
        }
        let t0 = Instant::now();
        let mut presses = Presses::default();
        for byte in *b"wd" {
            presses.press(key_of(byte).unwrap(), t0);
        }
        let hold = Duration::from_millis(150);
        assert_eq!(
            presses.twist(t0 + Duration::from_millis(100), hold, 0.5),
            [0.5, -0.5, 0.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(presses.twist(t0 + Duration::from_millis(200), hold, 0.5), [0.0; 6], "released");
        // Both directions of one axis at once cancel.
        presses.press(key_of(b's').unwrap(), t0);
        assert_eq!(presses.twist(t0, hold, 0.5)[0], 0.0);
    }

    #[test]
    fn a_held_key_takes_over_space_toggles_the_gripper_and_a_closed_input_holds() {
        struct Typed(Vec<u8>, Arc<AtomicBool>);
        impl Read for Typed {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                if !self.0.is_empty() {
                    buf[0] = self.0.remove(0);
                    return Ok(1);
                }
                while !self.1.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(2));
                }
                Ok(0)
            }
        }
        let close = Arc::new(AtomicBool::new(false));
        let commands = Commands::default();
        let mut operator = KeyboardOperator::spawn(
            KeyboardConfig { hold_ms: 60_000, speed: 0.25 },
            Box::new(Typed(b"r p".to_vec(), close.clone())),
            Clock::wall(10.0),
            commands.clone(),
        );
        let observation = Observation::at_rest();
        let deadline = Instant::now() + Duration::from_secs(5);
        // Wait until both bytes are read: the toggle is then part of the first action.
        let mut taken = Vec::new();
        while taken.is_empty() {
            assert!(Instant::now() < deadline, "nothing read");
            std::thread::sleep(Duration::from_millis(1));
            taken = commands.take();
        }
        assert_eq!(taken, vec![Command::Pause], "p is a command, not a motion");
        let action = operator.intervene(&observation, &Action::ZERO).expect("in control");
        assert_eq!(operator.takeover_reason(), Some(TakeoverReason::Person));
        assert_eq!(
            (action.0[2], action.0[ACTION_DIM - 1]),
            (0.25, 1.0),
            "r moves up; space opens the closed gripper: {action:?}"
        );
        // The terminal goes away: the arm holds, the gripper as last commanded.
        close.store(true, Ordering::SeqCst);
        while operator.connected.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(1));
        }
        let hold = operator.intervene(&observation, &Action::ZERO).unwrap();
        assert_eq!((hold.0[..6].to_vec(), hold.0[ACTION_DIM - 1]), (vec![0.0; 6], 1.0));
    }
}
