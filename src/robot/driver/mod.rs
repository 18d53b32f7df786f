//! Arm drivers: what stands between the env and a physical (or emulated) arm.
//!
//! Layers, top to bottom:
//! - [`ArmDriver`]: the lifecycle every arm offers (connect, enable, stream joint targets,
//!   read joint state, gripper, hold, release, health, reset);
//! - [`sim::SimArmDriver`]: the MuJoCo arm, stepped in real time on its own thread;
//! - [`a1x::A1xDriver`]: the Galaxea A1X, speaking its CAN-FD frames ([`a1x::codec`]) from a
//!   dedicated named thread that streams setpoints at `stream_hz` and watches the feedback;
//! - [`transport::Transport`]: raw frames in and out, so SocketCAN (`socketcan.rs`, built
//!   with `--features socketcan`), a serial adapter or the in-process [`emulator`] are
//!   interchangeable.

pub mod a1x;
pub mod emulator;
#[cfg(feature = "socketcan")]
pub mod socketcan;
pub mod transport;

use std::time::{Duration, Instant};

pub use transport::{CanFrame, Transport, TransportError};

use crate::robot::arm::ARM_DOF;

/// Where a driver is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverState {
    /// Not talking to the arm yet.
    Disconnected,
    /// Feedback arrives; motors not enabled.
    Connected,
    /// Enabled and holding or following targets.
    Enabled,
    /// A fault: holding the last measured position, refusing motion until `reset`.
    Faulted,
    /// Motors released (limp). The arm has no brakes: this is not a safe stop.
    Released,
}

impl std::fmt::Display for DriverState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DriverState::Disconnected => "disconnected",
            DriverState::Connected => "connected",
            DriverState::Enabled => "enabled",
            DriverState::Faulted => "faulted",
            DriverState::Released => "released",
        })
    }
}

/// Why a driver faulted.
#[derive(Debug, Clone, PartialEq, serde::Serialize, thiserror::Error)]
pub enum Fault {
    #[error("no joint feedback for {age_ms:.0} ms (limit {limit_ms:.0} ms)")]
    FeedbackTimeout { age_ms: f64, limit_ms: f64 },
    #[error(
        "joint feedback has not changed for {unchanged_ms:.0} ms while the arm was commanded to move (a released or frozen arm)"
    )]
    FrozenFeedback { unchanged_ms: f64 },
    #[error("joint {joint} reports {value_rad:.3} rad, outside its limits")]
    OutOfRange { joint: usize, value_rad: f64 },
    #[error("the transport failed: {0}")]
    Transport(String),
    #[error("the e-stop is pressed")]
    EStop,
}

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("{operation} needs the driver {needed}, it is {state}")]
    WrongState { operation: &'static str, needed: &'static str, state: DriverState },
    #[error("driver faulted ({0}); it holds the last measured position until reset")]
    Faulted(Fault),
    #[error("no joint feedback from the arm within {waited_ms} ms of connecting")]
    NoFeedback { waited_ms: u64 },
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Codec(#[from] a1x::codec::CodecError),
    #[error("joint target {joint} is not finite")]
    NonFinite { joint: usize },
    #[error("simulated arm: {0}")]
    Sim(String),
}

/// Joint feedback, in the driver's (offset-corrected) joint frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    pub q_rad: [f64; ARM_DOF],
    pub dq_rad_per_s: [f64; ARM_DOF],
    pub effort: [f64; ARM_DOF],
    /// Time since this feedback arrived.
    pub age: Duration,
}

/// What `health` reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Health {
    pub state: DriverState,
    pub fault: Option<Fault>,
    pub feedback_age_ms: Option<f64>,
    /// Frames that failed to decode (wrong length, unknown id ...), ever.
    pub bad_frames: u64,
    pub commands_sent: u64,
}

/// The lifecycle every arm offers.
pub trait ArmDriver: Send {
    /// Opens the link and waits for the first feedback.
    fn connect(&mut self) -> Result<(), DriverError>;
    /// Enables the motors, streaming the current position as the setpoint first (the arm has
    /// no brakes: a setpoint elsewhere would jump).
    fn enable(&mut self) -> Result<(), DriverError>;
    /// New joint targets, reached over `over` by interpolation from the current setpoint.
    fn stream_joint_targets(
        &mut self,
        q_target_rad: [f64; ARM_DOF],
        over: Duration,
    ) -> Result<(), DriverError>;
    /// The latest joint feedback.
    fn joint_state(&self) -> Result<JointState, DriverError>;
    /// Gripper command in [-1 closed, 1 open].
    fn gripper(&mut self, command: f64) -> Result<(), DriverError>;
    /// Holds the last measured position (the safe stop).
    fn hold(&mut self) -> Result<(), DriverError>;
    /// Releases the motors (limp). Not a safe stop.
    fn release(&mut self) -> Result<(), DriverError>;
    fn health(&self) -> Health;
    /// Clears a fault once feedback is fresh again; the arm keeps holding.
    fn reset(&mut self) -> Result<(), DriverError>;
}

/// A linear move of the setpoint from `from` to `to` over `over`, started at `start`: what a
/// driver's streaming loop follows between two control ticks.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Motion {
    pub from: [f64; ARM_DOF],
    pub to: [f64; ARM_DOF],
    pub start: Instant,
    pub over: Duration,
}

impl Motion {
    pub fn at(&self, now: Instant) -> [f64; ARM_DOF] {
        let s = if self.over.is_zero() {
            1.0
        } else {
            ((now - self.start).as_secs_f64() / self.over.as_secs_f64()).min(1.0)
        };
        std::array::from_fn(|j| self.from[j] + s * (self.to[j] - self.from[j]))
    }
}
