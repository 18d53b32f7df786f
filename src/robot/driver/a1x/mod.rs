//! The Galaxea A1X driver over its CAN-FD frames.
//!
//! One named thread (`pact-a1x-stream`) owns the transport. Every 1/`stream_hz` it drains the
//! received frames (feedback, status, version), runs the watchdog, and sends one joint
//! setpoint frame: the current position while holding, the interpolation towards the latest
//! target while following. Function frames the API asks for go out from the same thread, in
//! order, between setpoints.
//!
//! Invariants:
//! - **never enable without streaming the current position**: `enable` first streams
//!   `enable_hold_frames` setpoints equal to the measured q, then sends 1 -> 5 -> 6;
//! - **a fault holds**: feedback older than `feedback_timeout_ms`, a joint reading outside its
//!   limits or a transport error turns the driver `Faulted`; it streams the last measured
//!   position and refuses targets until `reset` (which needs fresh feedback);
//! - **offsets both ways**: q = reading - offset going up, p_des = q + offset going down;
//! - **a frozen arm is a fault**: feedback whose payload has not changed for
//!   `frozen_feedback_ms` while the setpoint is more than `FROZEN_GAP_RAD` away from it (a
//!   released arm keeps sending its last reading) faults like a silent one. The time counts
//!   from the later of the last change and the start of the current move: a still arm's
//!   reading does not change, so time spent holding (or silent, before a `reset`) is no
//!   evidence against it.

pub mod codec;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use codec::{Function, MotorCommand};

use serde::{Deserialize, Serialize};

use super::{ArmDriver, DriverError, DriverState, Fault, Health, JointState, Motion, Transport};
use crate::robot::arm::{ARM_DOF, JOINTS as JOINT_SPECS};

/// Setpoint-to-reading gap (rad) beyond which an unchanging reading means a frozen arm.
const FROZEN_GAP_RAD: f64 = 0.02;
/// Readings this far outside the URDF limits are a fault (not noise).
const OUT_OF_RANGE_MARGIN_RAD: f64 = 0.2;

/// One decoded feedback frame and when it arrived.
#[derive(Debug, Clone, Copy)]
struct Reading {
    arrival: Instant,
    q_rad: [f64; ARM_DOF],
    dq_rad_per_s: [f64; ARM_DOF],
    effort: [f64; ARM_DOF],
}

#[derive(Debug)]
struct Shared {
    state: DriverState,
    fault: Option<Fault>,
    /// The latest joint feedback, offset-corrected.
    feedback: Option<Reading>,
    /// What is streamed: None sends nothing (before enable), Some(hold) or a motion.
    hold: Option<[f64; ARM_DOF]>,
    motion: Option<Motion>,
    /// When the driver last went from holding to following targets (None while holding).
    moving_since: Option<Instant>,
    /// The last setpoint sent (offset-corrected).
    last_setpoint: Option<[f64; ARM_DOF]>,
    functions: VecDeque<Function>,
    gripper: Option<MotorCommand>,
    setpoints_sent: u64,
    bad_frames: u64,
}

impl Shared {
    /// Stops following targets (the caller says what to stream instead); the frozen-feedback
    /// clock of the next move starts afresh.
    fn stop_motion(&mut self) {
        self.motion = None;
        self.moving_since = None;
    }
}

pub struct A1xDriver {
    config: A1xConfig,
    transport: Option<Box<dyn Transport>>,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl A1xDriver {
    pub fn new(config: A1xConfig, transport: Box<dyn Transport>) -> Self {
        let shared = Shared {
            state: DriverState::Disconnected,
            fault: None,
            feedback: None,
            hold: None,
            motion: None,
            moving_since: None,
            last_setpoint: None,
            functions: VecDeque::new(),
            gripper: None,
            setpoints_sent: 0,
            bad_frames: 0,
        };
        Self {
            config,
            transport: Some(transport),
            shared: Arc::new(Mutex::new(shared)),
            stop: Arc::new(AtomicBool::new(false)),
            thread: None,
        }
    }

    fn shared(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().expect("driver state")
    }

    fn wait_until(&self, timeout: Duration, done: impl Fn(&Shared) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if done(&self.shared()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        done(&self.shared())
    }

    fn measured(&self) -> Result<[f64; ARM_DOF], DriverError> {
        Ok(self.joint_state()?.q_rad)
    }

    fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.config.stream_hz)
    }
}

/// The streaming thread's body.
fn stream(
    config: A1xConfig,
    mut transport: Box<dyn Transport>,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
) {
    let period = Duration::from_secs_f64(1.0 / config.stream_hz);
    let offsets = config.joint_offsets_rad;
    let mut next = Instant::now();
    let (mut last_payload, mut payload_changed) = (Vec::new(), Instant::now());
    let fail = |shared: &Arc<Mutex<Shared>>, fault: Fault| {
        let mut s = shared.lock().expect("driver state");
        if s.fault.is_none() {
            tracing::error!("A1X driver fault: {fault}; holding the last measured position");
            s.fault = Some(fault);
        }
        s.state = DriverState::Faulted;
        s.stop_motion();
        s.hold = s.feedback.map(|f| f.q_rad).or(s.hold);
    };
    while !stop.load(Ordering::SeqCst) {
        // Receive everything pending.
        loop {
            match transport.recv(Duration::ZERO) {
                Ok(Some(frame)) if frame.id == codec::FEEDBACK_ID => {
                    match codec::decode_feedback(&frame) {
                        Ok(feedback) => {
                            if frame.data != last_payload {
                                last_payload = frame.data.clone();
                                payload_changed = Instant::now();
                            }
                            let q: [f64; ARM_DOF] = std::array::from_fn(|j| {
                                feedback.joints[j].position_rad - offsets[j]
                            });
                            let out = (0..ARM_DOF).find(|&j| {
                                q[j] < JOINT_SPECS[j].lower_rad - OUT_OF_RANGE_MARGIN_RAD
                                    || q[j] > JOINT_SPECS[j].upper_rad + OUT_OF_RANGE_MARGIN_RAD
                            });
                            if let Some(joint) = out {
                                fail(&shared, Fault::OutOfRange { joint, value_rad: q[joint] });
                                continue;
                            }
                            let mut s = shared.lock().expect("driver state");
                            s.feedback = Some(Reading {
                                arrival: Instant::now(),
                                q_rad: q,
                                dq_rad_per_s: std::array::from_fn(|j| {
                                    feedback.joints[j].velocity_rad_per_s
                                }),
                                effort: std::array::from_fn(|j| feedback.joints[j].effort),
                            });
                            if s.state == DriverState::Disconnected {
                                s.state = DriverState::Connected;
                            }
                        }
                        Err(e) => {
                            tracing::warn!("A1X: {e}");
                            shared.lock().expect("driver state").bad_frames += 1;
                        }
                    }
                }
                Ok(Some(frame)) => {
                    let known = match frame.id {
                        codec::STATUS_ID => codec::decode_status(&frame).is_ok(),
                        codec::VERSION_ID => codec::decode_version(&frame).is_ok(),
                        _ => false,
                    };
                    if !known {
                        shared.lock().expect("driver state").bad_frames += 1;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    fail(&shared, Fault::Transport(e.to_string()));
                    break;
                }
            }
        }
        // The watchdog.
        let now = Instant::now();
        {
            let s = shared.lock().expect("driver state");
            let streaming = s.hold.is_some() || s.motion.is_some();
            let age_ms = s.feedback.map(|f| (now - f.arrival).as_secs_f64() * 1e3);
            drop(s);
            if streaming && age_ms.is_none_or(|a| a > config.feedback_timeout_ms) {
                fail(
                    &shared,
                    Fault::FeedbackTimeout {
                        age_ms: age_ms.unwrap_or(f64::INFINITY),
                        limit_ms: config.feedback_timeout_ms,
                    },
                );
            }
            let s = shared.lock().expect("driver state");
            let gap = match (s.motion.is_some(), s.last_setpoint, s.feedback) {
                (true, Some(p), Some(f)) => {
                    (0..ARM_DOF).map(|j| (p[j] - f.q_rad[j]).abs()).fold(0.0, f64::max)
                }
                _ => 0.0,
            };
            let since = s.moving_since.map_or(payload_changed, |m| m.max(payload_changed));
            drop(s);
            let unchanged_ms = (now - since).as_secs_f64() * 1e3;
            if gap > FROZEN_GAP_RAD && unchanged_ms > config.frozen_feedback_ms {
                fail(&shared, Fault::FrozenFeedback { unchanged_ms });
            }
        }
        // One setpoint, then any function frame and gripper command.
        let (setpoint, function, gripper) = {
            let mut s = shared.lock().expect("driver state");
            let setpoint = match (s.motion, s.hold) {
                (Some(m), _) if s.fault.is_none() => Some(m.at(now)),
                (_, Some(hold)) => Some(hold),
                _ => None,
            };
            if let Some(p) = setpoint {
                s.last_setpoint = Some(p);
            }
            // Functions only go out after the position has been streamed for a while.
            let function = if s.setpoints_sent >= config.enable_hold_frames as u64 {
                s.functions.pop_front()
            } else {
                None
            };
            (setpoint, function, s.gripper.take())
        };
        let mut sent = Ok(());
        if let Some(p) = setpoint {
            let commands: [MotorCommand; ARM_DOF] = std::array::from_fn(|j| {
                MotorCommand::position(p[j] + offsets[j], config.kp, config.kd)
            });
            match codec::encode_joint_command(&commands) {
                Ok((frame, _)) => sent = transport.send(&frame),
                Err(e) => tracing::error!("A1X: {e}"),
            }
            if sent.is_ok() {
                shared.lock().expect("driver state").setpoints_sent += 1;
            }
        }
        if let (Ok(()), Some(f)) = (&sent, function) {
            sent = transport.send(&f.encode());
        }
        if let (Ok(()), Some(g)) = (&sent, gripper)
            && let Ok((frame, _)) = codec::encode_gripper_command(&g)
        {
            sent = transport.send(&frame);
        }
        if let Err(e) = sent
            && e != super::TransportError::Full
        {
            fail(&shared, Fault::Transport(e.to_string()));
        }
        next += period;
        let now = Instant::now();
        if next > now { std::thread::sleep(next - now) } else { next = now }
    }
}

impl ArmDriver for A1xDriver {
    fn connect(&mut self) -> Result<(), DriverError> {
        if let Some(transport) = self.transport.take() {
            let (config, shared, stop) =
                (self.config.clone(), self.shared.clone(), self.stop.clone());
            self.thread = Some(
                std::thread::Builder::new()
                    .name("pact-a1x-stream".into())
                    .spawn(move || stream(config, transport, shared, stop))
                    .expect("spawn the A1X streaming thread"),
            );
        }
        let waited = self.config.connect_timeout_ms;
        if self.wait_until(Duration::from_millis(waited), |s| s.feedback.is_some()) {
            Ok(())
        } else {
            Err(DriverError::NoFeedback { waited_ms: waited })
        }
    }

    fn enable(&mut self) -> Result<(), DriverError> {
        let state = self.shared().state;
        if let Some(fault) = self.shared().fault.clone() {
            return Err(DriverError::Faulted(fault));
        }
        if !matches!(state, DriverState::Connected | DriverState::Released | DriverState::Enabled) {
            return Err(DriverError::WrongState {
                operation: "enable",
                needed: "connected",
                state,
            });
        }
        let q = self.measured()?;
        {
            let mut s = self.shared();
            s.stop_motion();
            s.hold = Some(q);
            s.setpoints_sent = 0;
            s.functions.extend(Function::ENABLE_SEQUENCE);
        }
        let frames = self.config.enable_hold_frames + 8;
        if !self.wait_until(self.period() * frames * 4, |s| s.functions.is_empty()) {
            return Err(DriverError::Transport(super::TransportError::Full));
        }
        // The arm does not acknowledge enabling; give it two periods of setpoints to act.
        std::thread::sleep(self.period() * 2);
        if let Some(fault) = self.shared().fault.clone() {
            return Err(DriverError::Faulted(fault));
        }
        self.shared().state = DriverState::Enabled;
        Ok(())
    }

    fn stream_joint_targets(
        &mut self,
        q_target_rad: [f64; ARM_DOF],
        over: Duration,
    ) -> Result<(), DriverError> {
        if let Some(joint) = q_target_rad.iter().position(|q| !q.is_finite()) {
            return Err(DriverError::NonFinite { joint });
        }
        let mut s = self.shared();
        if let Some(fault) = s.fault.clone() {
            return Err(DriverError::Faulted(fault));
        }
        if s.state != DriverState::Enabled {
            return Err(DriverError::WrongState {
                operation: "stream_joint_targets",
                needed: "enabled",
                state: s.state,
            });
        }
        let from = s
            .motion
            .map(|m| m.at(Instant::now()))
            .or(s.last_setpoint)
            .or(s.hold)
            .expect("enabled drivers stream");
        let now = Instant::now();
        s.motion = Some(Motion { from, to: q_target_rad, start: now, over });
        s.moving_since.get_or_insert(now);
        s.hold = None;
        Ok(())
    }

    fn joint_state(&self) -> Result<JointState, DriverError> {
        let s = self.shared();
        let f = s.feedback.ok_or(DriverError::WrongState {
            operation: "joint_state",
            needed: "connected",
            state: s.state,
        })?;
        Ok(JointState {
            q_rad: f.q_rad,
            dq_rad_per_s: f.dq_rad_per_s,
            effort: f.effort,
            age: f.arrival.elapsed(),
        })
    }

    fn gripper(&mut self, command: f64) -> Result<(), DriverError> {
        if !command.is_finite() {
            return Err(DriverError::NonFinite { joint: ARM_DOF });
        }
        // Finger travel 0..0.05 m mapped from [-1 closed, 1 open] (gripper feedback is unresolved
        // on the real arm, so this is open loop).
        let opening_m = (command.clamp(-1.0, 1.0) + 1.0) / 2.0 * crate::robot::arm::FINGER_TRAVEL_M;
        self.shared().gripper =
            Some(MotorCommand::position(opening_m, self.config.kp, self.config.kd));
        Ok(())
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        let q = self.measured()?;
        let mut s = self.shared();
        s.stop_motion();
        s.hold = Some(q);
        Ok(())
    }

    fn release(&mut self) -> Result<(), DriverError> {
        let mut s = self.shared();
        s.stop_motion();
        s.hold = None;
        s.functions.push_back(Function::Release);
        s.setpoints_sent = s.setpoints_sent.max(self.config.enable_hold_frames as u64);
        s.state = DriverState::Released;
        Ok(())
    }

    fn health(&self) -> Health {
        let s = self.shared();
        Health {
            state: s.state,
            fault: s.fault.clone(),
            feedback_age_ms: s.feedback.map(|f| f.arrival.elapsed().as_secs_f64() * 1e3),
            bad_frames: s.bad_frames,
            commands_sent: s.setpoints_sent,
        }
    }

    fn reset(&mut self) -> Result<(), DriverError> {
        let fresh = self
            .joint_state()
            .is_ok_and(|j| j.age.as_secs_f64() * 1e3 <= self.config.feedback_timeout_ms);
        if !fresh {
            let fault = self.shared().fault.clone().unwrap_or(Fault::FeedbackTimeout {
                age_ms: f64::INFINITY,
                limit_ms: self.config.feedback_timeout_ms,
            });
            return Err(DriverError::Faulted(fault));
        }
        let q = self.measured()?;
        let mut s = self.shared();
        s.fault = None;
        s.stop_motion();
        s.hold = Some(q);
        s.state = DriverState::Enabled;
        Ok(())
    }
}

impl Drop for A1xDriver {
    /// Holds for a few frames, then stops streaming (the arm keeps its last setpoint).
    fn drop(&mut self) {
        if let Ok(q) = self.measured() {
            let mut s = self.shared();
            s.stop_motion();
            s.hold = Some(q);
        }
        std::thread::sleep(self.period() * 3);
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The real Galaxea A1X over CAN-FD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct A1xConfig {
    /// SocketCAN interface (the vendor's stack expects can0).
    pub interface: String,
    /// CAN-FD nominal and data bitrates, bit/s (set on the interface with `ip link`).
    pub nominal_bitrate: u32,
    pub data_bitrate: u32,
    /// Setpoint streaming rate of the driver's thread.
    pub stream_hz: f64,
    /// Feedback older than this is a fault (the arm sends it at 200 Hz).
    pub feedback_timeout_ms: f64,
    /// How long `connect` waits for the first feedback.
    pub connect_timeout_ms: u64,
    /// Feedback that does not change for this long while the arm is told to move is a fault
    /// (a released arm keeps sending its last reading).
    pub frozen_feedback_ms: f64,
    /// Position gains sent with every setpoint (only p_des is known to act; these are the
    /// values reported to work).
    pub kp: f64,
    pub kd: f64,
    /// Per-joint zero offsets: reading = true angle + offset (J3 reads about +0.026 at rest).
    pub joint_offsets_rad: [f64; 6],
    /// Setpoint frames streamed at the current position before the enable sequence.
    pub enable_hold_frames: u32,
    /// How long a reset's move to the start pose takes (one leg of it: a longer move goes in
    /// several legs, each within the safety layer's joint-step and TCP-speed limits).
    pub reset_duration_s: f64,
    /// Attempts at reaching the start pose (recovering a driver fault in between) before the
    /// reset is handed to the operator (real arm: hold, and wait for Enter) or fails
    /// (emulated arm: nobody to hand it to).
    pub reset_attempts: u32,
    /// Before each reset after the first, the tool rises this far straight up (clipped to the
    /// workspace), a learned gripper opening first to let go of what it holds, so the move to
    /// the start pose does not drag through the task's objects; 0: straight to the start, m.
    pub reset_lift_m: f64,
}

impl Default for A1xConfig {
    /// `[a1x]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "a1x")
    }
}

impl A1xConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        if !(self.stream_hz >= 10.0 && self.stream_hz <= 1000.0) {
            return Err((
                "a1x.stream_hz",
                format!("must be in [10, 1000], got {}", self.stream_hz),
            ));
        }
        if !(self.feedback_timeout_ms > 0.0) {
            return Err(("a1x.feedback_timeout_ms", "must be positive".into()));
        }
        crate::util::validate::in_open_closed("a1x.reset_duration_s", self.reset_duration_s, 60.0)?;
        if !(1..=100).contains(&self.reset_attempts) {
            return Err((
                "a1x.reset_attempts",
                format!("must be in [1, 100], got {}", self.reset_attempts),
            ));
        }
        if !(0.0..=0.3).contains(&self.reset_lift_m) {
            return Err((
                "a1x.reset_lift_m",
                format!("must be in [0, 0.3] m, got {}", self.reset_lift_m),
            ));
        }
        if self.joint_offsets_rad.iter().any(|o| !o.is_finite() || o.abs() > 0.5) {
            return Err((
                "a1x.joint_offsets_rad",
                "each offset must be finite and within 0.5 rad".into(),
            ));
        }
        Ok(())
    }
}
