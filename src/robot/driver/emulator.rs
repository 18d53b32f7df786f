//! An emulated A1X: an in-process arm that speaks the real frames over a [`Transport`], so the
//! whole real-arm path (codec, driver, watchdog, safety) runs in tests and CI.
//!
//! Behaviour, as documented for the real arm: feedback 0x052 at 200 Hz, version 0x055 at 1 Hz
//! (byte 7 turns 0x01 -> 0x02 once a host command arrives), joints follow p_des with
//! first-order dynamics only while enabled (enable = the function sequence 1 -> 5 -> 6),
//! release (2) makes the motors limp and freezes the telemetry, and joint 3 reads a constant
//! zero offset. Faults can be injected: dropped feedback, a frozen payload, out-of-range
//! values, wrong frame lengths.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::a1x::codec::{self, Feedback, Function, MotorFeedback};
use super::transport::{CanFrame, Transport};
use crate::robot::arm::{ARM_DOF, HOME_POSE_RAD};

/// What the emulator can be made to do wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectedFault {
    /// Send no feedback at all (a cable pulled, a frozen bus).
    DropFeedback,
    /// Keep sending the same feedback payload (as a released arm does).
    FrozenPayload,
    /// Report joint 1 far outside its range.
    OutOfRange,
    /// Send feedback frames 12 bytes long.
    WrongLength,
}

#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub initial_q_rad: [f64; ARM_DOF],
    /// Constant reading offset per joint (the real J3 reads about +0.026 rad at rest).
    pub reading_offset_rad: [f64; ARM_DOF],
    /// First-order time constant of the joint servos.
    pub time_constant_s: f64,
    pub feedback_hz: f64,
    /// A fault in force from the first frame (`inject` sets one later, which races with the
    /// frames the arm sends at start).
    pub initial_fault: Option<InjectedFault>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        let mut offset = [0.0; ARM_DOF];
        offset[2] = 0.026;
        Self {
            initial_q_rad: HOME_POSE_RAD,
            reading_offset_rad: offset,
            time_constant_s: 0.03,
            feedback_hz: 200.0,
            initial_fault: None,
        }
    }
}

/// What the emulated arm knows and has seen.
#[derive(Debug, Clone)]
pub struct EmulatorState {
    /// True joint angles.
    pub q_rad: [f64; ARM_DOF],
    pub target_rad: Option<[f64; ARM_DOF]>,
    pub enabled: bool,
    pub released: bool,
    /// Function codes received, in order.
    pub functions: Vec<u8>,
    /// The first frames received (ids), in order, up to 64.
    pub first_frames: Vec<u32>,
    /// p_des of the first joint command received (raw, as on the wire).
    pub first_p_des_rad: Option<[f64; ARM_DOF]>,
    pub joint_commands: u64,
    pub gripper_commands: u64,
    /// The finger opening the last gripper frame (0x051) asked for, m (none yet: the fingers
    /// are where they started). The arm's feedback does not report the gripper, so the host
    /// never reads this back: it is what the emulated world's fingers follow.
    pub gripper_opening_m: Option<f64>,
    pub bad_frames: u64,
    pub fault: Option<InjectedFault>,
}

pub struct Emulator {
    state: Arc<Mutex<EmulatorState>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Emulator {
    /// Starts the emulated arm on its own named thread, speaking over `bus`.
    pub fn spawn(config: EmulatorConfig, bus: impl Transport + 'static) -> Self {
        let state = Arc::new(Mutex::new(EmulatorState {
            q_rad: config.initial_q_rad,
            target_rad: None,
            enabled: false,
            released: false,
            functions: Vec::new(),
            first_frames: Vec::new(),
            first_p_des_rad: None,
            joint_commands: 0,
            gripper_commands: 0,
            gripper_opening_m: None,
            bad_frames: 0,
            fault: config.initial_fault,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (state.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("pact-a1x-emulator".into())
            .spawn(move || run(config, bus, s, st))
            .expect("spawn the emulator thread");
        Self { state, stop, thread: Some(thread) }
    }

    pub fn state(&self) -> MutexGuard<'_, EmulatorState> {
        self.state.lock().expect("emulator state")
    }

    /// The emulated arm's state, shared: for what follows the arm from another thread (the
    /// emulated world its objects and cameras are in).
    pub fn shared_state(&self) -> Arc<Mutex<EmulatorState>> {
        self.state.clone()
    }

    pub fn inject(&self, fault: Option<InjectedFault>) {
        self.state().fault = fault;
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(
    config: EmulatorConfig,
    mut bus: impl Transport,
    state: Arc<Mutex<EmulatorState>>,
    stop: Arc<AtomicBool>,
) {
    let period = Duration::from_secs_f64(1.0 / config.feedback_hz);
    let dt_s = period.as_secs_f64();
    let mut next = Instant::now();
    let mut last_version = Instant::now() - Duration::from_secs(2);
    let mut host_seen = false;
    let mut sequence: Vec<u8> = Vec::new();
    let mut frozen: Option<CanFrame> = None;
    while !stop.load(Ordering::SeqCst) {
        // Everything that arrived since the last tick.
        loop {
            let frame = match bus.recv(Duration::ZERO) {
                Ok(Some(frame)) => frame,
                Ok(None) => break,
                Err(_) => return,
            };
            host_seen = true;
            let mut s = state.lock().expect("emulator state");
            if s.first_frames.len() < 64 {
                s.first_frames.push(frame.id);
            }
            match frame.id {
                codec::JOINT_COMMAND_ID => match codec::decode_joint_command(&frame) {
                    Ok(commands) => {
                        let p: [f64; ARM_DOF] = std::array::from_fn(|j| commands[j].p_des_rad);
                        s.first_p_des_rad.get_or_insert(p);
                        s.joint_commands += 1;
                        // The arm's own frame: p_des is compared with what it reads.
                        s.target_rad =
                            Some(std::array::from_fn(|j| p[j] - config.reading_offset_rad[j]));
                    }
                    Err(_) => s.bad_frames += 1,
                },
                codec::GRIPPER_COMMAND_ID => match codec::decode_gripper_command(&frame) {
                    Ok(command) => {
                        s.gripper_commands += 1;
                        s.gripper_opening_m = Some(command.p_des_rad);
                    }
                    Err(_) => s.bad_frames += 1,
                },
                codec::FUNCTION_ID => match Function::decode(&frame) {
                    Ok(f) => {
                        s.functions.push(f as u8);
                        match f {
                            Function::Release => {
                                s.enabled = false;
                                s.released = true;
                                sequence.clear();
                            }
                            Function::Enable => sequence = vec![1],
                            Function::ClearDisconnect if sequence == [1] => sequence.push(5),
                            Function::EnableAfterClear if sequence == [1, 5] => {
                                s.enabled = true;
                                s.released = false;
                                sequence.clear();
                            }
                            _ => sequence.clear(),
                        }
                    }
                    Err(_) => s.bad_frames += 1,
                },
                codec::HEARTBEAT_ID => {}
                _ => s.bad_frames += 1,
            }
        }
        let mut s = state.lock().expect("emulator state");
        if s.enabled {
            if let Some(target) = s.target_rad {
                let alpha = 1.0 - (-dt_s / config.time_constant_s).exp();
                for (q, target) in s.q_rad.iter_mut().zip(target) {
                    *q += alpha * (target - *q);
                }
            }
        } else if s.released {
            // Limp: an unpowered arm sags; the telemetry no longer shows it.
            s.q_rad[1] -= 0.05 * dt_s;
        }
        let reading = Feedback {
            joints: std::array::from_fn(|j| MotorFeedback {
                position_rad: s.q_rad[j] + config.reading_offset_rad[j],
                velocity_rad_per_s: 0.0,
                effort: 0.0,
            }),
            group7: MotorFeedback::default(),
        };
        let mut frame = codec::encode_feedback(&reading);
        if s.released || s.fault == Some(InjectedFault::FrozenPayload) {
            frame = frozen.get_or_insert(frame).clone();
        } else {
            frozen = None;
        }
        let outgoing = match s.fault {
            Some(InjectedFault::DropFeedback) => None,
            Some(InjectedFault::OutOfRange) => {
                let mut bad = reading;
                bad.joints[0].position_rad = 6.9;
                Some(codec::encode_feedback(&bad))
            }
            Some(InjectedFault::WrongLength) => {
                Some(CanFrame { id: codec::FEEDBACK_ID, data: frame.data[..12].to_vec() })
            }
            _ => Some(frame),
        };
        drop(s);
        // A full queue drops the frame, as a busy bus would; a closed one ends the arm.
        if let Some(frame) = outgoing
            && bus.send(&frame) == Err(super::TransportError::Closed)
        {
            return;
        }
        if last_version.elapsed() >= Duration::from_secs(1) {
            let _ = bus.send(&codec::encode_version("A1X emulated", host_seen));
            last_version = Instant::now();
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}
