//! A person in the loop (`--operator person`): one person, with one device, demonstrating or
//! supervising the episodes of this process, in real time.
//!
//! A [`Session`] holds what is the person's: the device ([`crate::teleop::PersonDevice`]), the
//! clock the control loop runs on ([`crate::teleop::clock::Clock`]: the wall clock at
//! `control_hz`, or the virtual clock of a replay), the queue of their commands, and what
//! their status line shows. Two handles drive it from the episode loop:
//!
//! - [`PersonOperator`], the [`InterventionSource`]: the device's action when the person has
//!   the arm (a deflection past the dead-band takes over, `takeover_reason = person`; a device
//!   that rests for `person.handback_hold_s` hands back);
//! - [`PersonEnv`], an [`crate::env::Env`] around the robot's env: it paces every step to the
//!   clock, holds the loop while paused, ends the episode where the person marks success,
//!   failure or "reset now", stops the run on quit, and keeps the status line.
//!
//! The rollout loop is the one every operator runs through: a person differs from the
//! scripted operator only in these two handles.

pub mod env;
pub mod status;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::env::{Action, Observation};
use crate::teleop::clock::Clock;
use crate::teleop::{Commands, InterventionSource, PersonDevice, TakeoverReason};

pub use env::PersonEnv;
pub use status::{Controller, Outcome, Status};

/// `[person]`: how a person's session runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonConfig {
    /// A device let go keeps the arm (holding still) this long before the policy has it
    /// back, s: a hand that pauses between two pushes does not hand back in between.
    pub handback_hold_s: f64,
    /// Who says an episode succeeded: `person` (the success key or button; in simulation the
    /// task's rule as well, whichever comes first) or `rule` (the task's rule alone: the
    /// success key then only ends the episode, a failure unless the rule holds).
    pub success: SuccessJudge,
    /// Show the one-line status (who has the arm, episode, step, time left, takeovers, last
    /// outcome) in the terminal, refreshed in place.
    pub status_line: bool,
    /// Replay this recorded device input instead of reading the device, on the virtual clock
    /// (`--device-events`; never in a config file: a resumed run does not replay it again).
    #[serde(skip)]
    pub device_events: Option<std::path::PathBuf>,
    /// Record the device's input to this new file (`--record-device-events`; never in a
    /// config file).
    #[serde(skip)]
    pub record_device_events: Option<std::path::PathBuf>,
    /// Show the simulation in MuJoCo's viewer with the session's overlay (`--view`; never in
    /// a config file).
    #[serde(skip)]
    pub view: bool,
}

impl Default for PersonConfig {
    /// `[person]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "person")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SuccessJudge {
    Person,
    Rule,
}

impl PersonConfig {
    /// The section's rules; the error names the field.
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        if !(self.handback_hold_s.is_finite() && (0.0..=10.0).contains(&self.handback_hold_s)) {
            return Err((
                "person.handback_hold_s",
                format!("must be seconds in [0, 10], got {}", self.handback_hold_s),
            ));
        }
        Ok(())
    }

    /// The hold time in whole control cycles (rounded up, so a hold is never shorter).
    pub fn handback_ticks(&self, control_hz: f64) -> u32 {
        (self.handback_hold_s * control_hz - 1e-9).ceil().max(0.0) as u32
    }
}

/// One person's session: see the module's comment.
pub struct Session {
    config: PersonConfig,
    device: Mutex<Box<dyn PersonDevice>>,
    clock: Clock,
    commands: Commands,
    status: Mutex<Status>,
    /// The run's stop flag (Ctrl-C's): quit raises it.
    stop: Arc<AtomicBool>,
    /// Anything else the session keeps alive while it runs (the terminal reader that gives a
    /// SpaceMouse's person their command keys).
    _keep: Mutex<Vec<Box<dyn Send>>>,
}

impl Session {
    /// A session over `device`, whose commands arrive on `commands`, timed by `clock`.
    pub fn new(
        config: PersonConfig,
        device: Box<dyn PersonDevice>,
        clock: Clock,
        commands: Commands,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            config,
            device: Mutex::new(device),
            clock,
            commands,
            status: Mutex::new(Status::default()),
            stop,
            _keep: Mutex::new(Vec::new()),
        }
    }

    /// Keeps `thing` alive as long as the session.
    pub fn keeping(self, thing: Box<dyn Send>) -> Self {
        self._keep.lock().expect("person session").push(thing);
        self
    }

    pub fn config(&self) -> &PersonConfig {
        &self.config
    }

    /// The progress model's p_t at the latest step, for the status line and the overlay.
    pub fn show_progress(&self, value: f64) {
        self.update_status(|s| s.progress = Some(value));
    }

    /// What the status line shows now.
    pub fn status(&self) -> Status {
        self.status.lock().expect("person status").clone()
    }

    fn update_status(&self, change: impl FnOnce(&mut Status)) {
        change(&mut self.status.lock().expect("person status"));
    }

    fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

/// The person as the episode loop's [`InterventionSource`]; `demonstrating` (a demo: the
/// person always has the arm) or supervising a policy.
pub struct PersonOperator {
    session: Arc<Session>,
    demonstrating: bool,
    handback_ticks: u32,
}

impl PersonOperator {
    pub fn new(session: Arc<Session>, demonstrating: bool, control_hz: f64) -> Self {
        let handback_ticks = session.config.handback_ticks(control_hz);
        session.update_status(|s| s.demonstrating = demonstrating);
        Self { session, demonstrating, handback_ticks }
    }
}

impl InterventionSource for PersonOperator {
    fn reset(&mut self, seed: u64) {
        let mut device = self.session.device.lock().expect("person device");
        device.configure(self.demonstrating, self.handback_ticks);
        device.reset(seed);
        self.session.update_status(|s| {
            s.demonstrating = self.demonstrating;
            s.controller = if self.demonstrating { Controller::Person } else { Controller::Policy };
        });
    }

    fn intervene(&mut self, observation: &Observation, policy_action: &Action) -> Option<Action> {
        let mut device = self.session.device.lock().expect("person device");
        let action = device.intervene(observation, policy_action);
        let took_over = device.takeover_reason().is_some() && !self.demonstrating;
        let in_control = device.in_control() || self.demonstrating;
        drop(device);
        self.session.update_status(|s| {
            s.takeovers += u32::from(took_over);
            if s.controller != Controller::Paused {
                s.controller = if in_control { Controller::Person } else { Controller::Policy };
            }
        });
        action
    }

    fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.session.device.lock().expect("person device").takeover_reason()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hold_time_rounds_up_to_whole_control_cycles() {
        let hold = |s| PersonConfig { handback_hold_s: s, ..PersonConfig::default() };
        assert_eq!(hold(0.0).handback_ticks(10.0), 0);
        assert_eq!(hold(0.5).handback_ticks(10.0), 5);
        assert_eq!(hold(0.51).handback_ticks(10.0), 6);
        assert_eq!(hold(0.3).handback_ticks(10.0), 3, "0.3 * 10 is 3, not 3.0000000000000004");
        assert!(hold(-1.0).validate().is_err() && hold(f64::NAN).validate().is_err());
        assert!(PersonConfig::default().validate().is_ok());
    }
}
