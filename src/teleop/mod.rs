//! Human intervention: whoever can take the arm from the policy.
//!
//! In simulation that is the scripted operator ([`scripted::ScriptedOperator`]); on the real
//! arm a person with a SpaceMouse ([`spacemouse::SpaceMouseOperator`]) or a gamepad
//! ([`gamepad::GamepadOperator`]), and in simulation also the terminal's keyboard
//! ([`keyboard::KeyboardOperator`]). All implement [`InterventionSource`], so the rollout loop
//! never knows which one it has; the person's devices share their takeover rules ([`Hand`]),
//! send the person's [`Command`]s (success, failure, reset, pause, quit) the same way, and read
//! time from a session [`clock::Clock`], live or replaying recorded input ([`replay`]).

pub mod clock;
pub mod gamepad;
pub mod keyboard;
pub mod noticing;
pub mod replay;
pub mod scripted;
pub mod spacemouse;

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// The device a person intervenes with on the real arm (and in `pact teleop`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InterventionDevice {
    /// A 3Dconnexion SpaceMouse (hidraw), as the paper's operators used.
    #[default]
    Spacemouse,
    /// A gamepad (evdev): sticks, triggers and d-pad for the twist, buttons for the gripper
    /// and for marking success.
    Gamepad,
    /// The terminal's keyboard: simulation and the emulated arm only.
    Keyboard,
}

impl InterventionDevice {
    /// Its name as configs, the command line and device event files spell it.
    pub fn name(self) -> &'static str {
        match self {
            InterventionDevice::Spacemouse => "spacemouse",
            InterventionDevice::Gamepad => "gamepad",
            InterventionDevice::Keyboard => "keyboard",
        }
    }
}

use crate::env::{ACTION_DIM, Action, Observation};

/// Why an operator took over, logged at the first step of each takeover.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TakeoverReason {
    /// The policy moved away from where the operator would go.
    Away,
    /// The policy made too little progress for a while.
    Stall,
    /// The policy pressed the held object hard into the scene.
    Force,
    /// The policy gave a gripper command the operator would not (closing away from the
    /// object, opening while carrying it off the goal).
    Grasp,
    /// A person moved the device past its dead-band (their reason is their own). Recordings
    /// made before the name was `person` say `manual`, which still reads.
    #[serde(alias = "manual")]
    Person,
    /// A needless takeover: the human-like simulated operator stepped in while the policy was
    /// doing fine.
    FalseAlarm,
}

impl TakeoverReason {
    /// Its name as recordings spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            TakeoverReason::Away => "away",
            TakeoverReason::Stall => "stall",
            TakeoverReason::Force => "force",
            TakeoverReason::Grasp => "grasp",
            TakeoverReason::Person => "person",
            TakeoverReason::FalseAlarm => "false_alarm",
        }
    }
}

impl std::fmt::Display for TakeoverReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Anything that can override the policy.
pub trait InterventionSource {
    /// A new episode starts (seeded, so a scripted operator is reproducible).
    fn reset(&mut self, seed: u64);
    /// Given the observation and the action the policy proposes, the operator's action if the
    /// operator is in control this step, or `None` to let the policy's action through.
    fn intervene(&mut self, observation: &Observation, policy_action: &Action) -> Option<Action>;
    /// The reason for the takeover that began at the last `intervene` call, if one began.
    fn takeover_reason(&self) -> Option<TakeoverReason> {
        None
    }
    /// For the takeover that began at the last `intervene` call: how many steps before it the
    /// deviation the operator reacted to began (0: at the takeover step itself). `None` when
    /// no takeover began, or when the source cannot know (a person; a needless takeover).
    fn deviation_onset_steps_before(&self) -> Option<u32> {
        None
    }
}

/// What a person asks of the session besides moving the arm: the keys and buttons a device
/// maps to these (`keyboard`, `[gamepad]`), read by the session (`person::PersonEnv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// The episode has succeeded: it ends here, a success.
    Success,
    /// The episode has failed for good (the object fell, the part broke): it ends here as a
    /// terminal failure.
    Failure,
    /// End the episode now and reset, neither success nor failure (truncated, as at the horizon).
    ResetNow,
    /// Pause the control loop, or resume it.
    Pause,
    /// Stop the run as Ctrl-C does: the episode in progress is dropped, a training saves its
    /// checkpoint.
    Quit,
}

/// The queue a device's reader pushes the person's commands to and the session takes them
/// from.
#[derive(Debug, Clone, Default)]
pub struct Commands(Arc<Mutex<VecDeque<Command>>>);

impl Commands {
    pub fn push(&self, command: Command) {
        self.0.lock().expect("person commands").push_back(command);
    }

    /// Every command pushed since the last call, oldest first.
    pub fn take(&self) -> Vec<Command> {
        self.0.lock().expect("person commands").drain(..).collect()
    }
}

/// A device a person holds, as the session drives it: an [`InterventionSource`] that can be
/// told whether the person is demonstrating and how long a let-go device keeps the arm.
pub trait PersonDevice: InterventionSource + Send {
    /// `demonstrating`: always in control; `handback_ticks`: control cycles the device must
    /// rest before the policy has the arm back.
    fn configure(&mut self, demonstrating: bool, handback_ticks: u32);
    /// Whether the person has the arm after the last `intervene`.
    fn in_control(&self) -> bool;
}

/// The takeover rules every device a person holds shares: any input past the device's
/// dead-band (`engaged`) takes over; letting go hands back once the device has rested for
/// `handback_ticks` control cycles, the arm holding still meanwhile (unless demonstrating,
/// when the person always has the arm and an untouched device holds it); the gripper keeps
/// its last command; and a device that goes away ends the takeover, warns once and holds the
/// arm.
#[derive(Debug, Clone)]
pub struct Hand {
    device: &'static str,
    in_control: bool,
    warned: bool,
    started: Option<TakeoverReason>,
    /// -1 closed, +1 open.
    gripper: f64,
    demonstrating: bool,
    handback_ticks: u32,
    /// Cycles the device has rested while the person still has the arm.
    resting_ticks: u32,
}

impl Hand {
    /// `device` names it in the disconnect warning.
    pub fn new(device: &'static str) -> Self {
        Self {
            device,
            in_control: false,
            warned: false,
            started: None,
            gripper: -1.0,
            demonstrating: false,
            handback_ticks: 0,
            resting_ticks: 0,
        }
    }

    pub fn demonstrating(&mut self, on: bool) {
        self.demonstrating = on;
    }

    /// See [`PersonDevice::configure`].
    pub fn configure(&mut self, demonstrating: bool, handback_ticks: u32) {
        self.demonstrating = demonstrating;
        self.handback_ticks = handback_ticks;
    }

    pub fn in_control(&self) -> bool {
        self.in_control
    }

    pub fn reset(&mut self) {
        self.in_control = false;
        self.started = None;
        self.resting_ticks = 0;
    }

    /// One control tick: the action the person commands, or `None` to let the policy's through.
    /// `gripper`: a new gripper command this tick (-1 close, +1 open), if any.
    pub fn tick(
        &mut self,
        connected: bool,
        engaged: bool,
        gripper: Option<f64>,
        twist: [f64; 6],
    ) -> Option<Action> {
        self.started = None;
        let mut action = [0.0; ACTION_DIM];
        if !connected {
            if !self.warned {
                tracing::warn!(
                    "the {} disconnected: the takeover ends and the arm holds until it is back",
                    self.device
                );
                self.warned = true;
            }
            self.in_control = false;
            action[ACTION_DIM - 1] = self.gripper;
            return Some(Action(action));
        }
        if !engaged && !self.demonstrating {
            if self.in_control && self.resting_ticks < self.handback_ticks {
                // Let go: hold still until the device has rested for the hold time.
                self.resting_ticks += 1;
                action[ACTION_DIM - 1] = self.gripper;
                return Some(Action(action));
            }
            self.in_control = false;
            self.resting_ticks = 0;
            return None;
        }
        self.resting_ticks = 0;
        if !self.in_control {
            self.started = Some(TakeoverReason::Person);
            self.in_control = true;
        }
        if let Some(command) = gripper {
            self.gripper = command;
        }
        action[..6].copy_from_slice(&twist);
        action[ACTION_DIM - 1] = self.gripper;
        Some(Action(action))
    }

    /// The gripper's last command.
    pub fn gripper(&self) -> f64 {
        self.gripper
    }

    /// `Person` on the tick a takeover began.
    pub fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.started
    }
}

/// Runs `read_once` on a thread named `pact-<device>` until it returns false (the device's end
/// of file or an error); the returned flag is true until then. Each person-held device reads
/// its node this way, so a device that goes away always looks the same to [`Hand`].
pub fn spawn_reader(
    device: &str,
    mut read_once: impl FnMut() -> bool + Send + 'static,
) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let connected = std::sync::Arc::new(AtomicBool::new(true));
    let flag = connected.clone();
    std::thread::Builder::new()
        .name(format!("pact-{device}"))
        .spawn(move || {
            while read_once() {}
            flag.store(false, Ordering::SeqCst);
        })
        .unwrap_or_else(|e| panic!("spawn the {device} reader: {e}"));
    connected
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letting_go_hands_back_only_after_the_hold_time_and_the_arm_holds_meanwhile() {
        let mut hand = Hand::new("test");
        hand.configure(false, 2);
        let push = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
        // tick: engaged?, expected (in control, twist x), takeover began?
        let cases = [
            (false, None, false),
            (true, Some(0.5), true),
            (false, Some(0.0), false),
            (false, Some(0.0), false),
            (false, None, false),
            (true, Some(0.5), true),
            (false, Some(0.0), false),
            (true, Some(0.5), false),
        ];
        for (tick, (engaged, expected, began)) in cases.into_iter().enumerate() {
            let action =
                hand.tick(true, engaged, None, push.map(|v| if engaged { v } else { 0.0 }));
            assert_eq!(action.map(|a| a.0[0]), expected, "tick {tick}");
            assert_eq!(hand.takeover_reason().is_some(), began, "tick {tick}");
            assert_eq!(hand.in_control(), expected.is_some(), "tick {tick}");
        }
        // Without a hold time, letting go hands back at once.
        let mut quick = Hand::new("test");
        assert!(quick.tick(true, true, None, push).is_some());
        assert!(quick.tick(true, false, None, [0.0; 6]).is_none());
    }

    #[test]
    fn commands_are_taken_once_in_order() {
        let commands = Commands::default();
        let pusher = commands.clone();
        pusher.push(Command::Pause);
        pusher.push(Command::Success);
        assert_eq!(commands.take(), vec![Command::Pause, Command::Success]);
        assert!(commands.take().is_empty());
    }
}
