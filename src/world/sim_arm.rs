//! The MuJoCo arm as an [`ArmDriver`]: the same lifecycle as the A1X, with the physics stepped
//! in real time on a named thread (`pact-sim-arm`) that follows the streamed setpoints through
//! the model's joint position servos. It lets `RealArmEnv`, `pact teleop` and driver-level
//! tests run against a dynamic arm without any CAN frames.
//!
//! Differences from the real arm, by design: no faults occur (the physics does not drop
//! frames), and `release` keeps the servos holding (a limp arm is not modelled).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mujoco_rs::prelude::*;

use crate::robot::arm::{ARM_DOF, FINGER_TRAVEL_M, HOME_POSE_RAD};
use crate::robot::driver::{ArmDriver, DriverError, DriverState, Health, JointState, Motion};
use crate::task::{SceneFragments, scene};
use crate::world::sim::ArmIds;

/// Physics steps per streaming tick.
const STEPS_PER_TICK: usize = 5;

struct Shared {
    state: DriverState,
    q_rad: [f64; ARM_DOF],
    dq_rad_per_s: [f64; ARM_DOF],
    effort: [f64; ARM_DOF],
    stamp: Option<Instant>,
    setpoint: [f64; ARM_DOF],
    motion: Option<Motion>,
    gripper_m: f64,
    ticks: u64,
}

pub struct SimArmDriver {
    physics_timestep_s: f64,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SimArmDriver {
    /// The arm alone (no task objects), starting at the home pose.
    pub fn new(physics_timestep_s: f64) -> Self {
        let shared = Shared {
            state: DriverState::Disconnected,
            q_rad: HOME_POSE_RAD,
            dq_rad_per_s: [0.0; ARM_DOF],
            effort: [0.0; ARM_DOF],
            stamp: None,
            setpoint: HOME_POSE_RAD,
            motion: None,
            gripper_m: 0.0,
            ticks: 0,
        };
        Self {
            physics_timestep_s,
            shared: Arc::new(Mutex::new(shared)),
            stop: Arc::new(AtomicBool::new(false)),
            thread: None,
        }
    }

    fn shared(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().expect("sim arm state")
    }
}

fn physics(
    timestep_s: f64,
    model: Arc<MjModel>,
    ids: ArmIds,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
) {
    let mut data = MjData::new(model);
    for (adr, q) in ids.qpos.iter().zip(HOME_POSE_RAD) {
        data.qpos_mut()[*adr] = q;
    }
    data.forward();
    let period = Duration::from_secs_f64(timestep_s * STEPS_PER_TICK as f64);
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let (setpoint, gripper) = {
            let mut s = shared.lock().expect("sim arm state");
            if let Some(m) = s.motion {
                s.setpoint = m.at(Instant::now());
            }
            (s.setpoint, s.gripper_m)
        };
        for (actuator, q) in ids.actuators.iter().zip(setpoint) {
            data.ctrl_mut()[*actuator] = q;
        }
        data.ctrl_mut()[ids.gripper_actuator] = gripper;
        for _ in 0..STEPS_PER_TICK {
            data.step();
        }
        {
            let mut s = shared.lock().expect("sim arm state");
            s.q_rad = ids.qpos.map(|adr| data.qpos()[adr]);
            s.dq_rad_per_s = ids.dof.map(|adr| data.qvel()[adr]);
            s.effort = ids.actuators.map(|a| data.actuator_force()[a]);
            s.stamp = Some(Instant::now());
            s.ticks += 1;
            if s.state == DriverState::Disconnected {
                s.state = DriverState::Connected;
            }
        }
        next += period;
        let now = Instant::now();
        if next > now { std::thread::sleep(next - now) } else { next = now }
    }
}

impl ArmDriver for SimArmDriver {
    fn connect(&mut self) -> Result<(), DriverError> {
        if self.thread.is_none() {
            let xml = scene::compose(
                scene::ARM_MJCF,
                &SceneFragments::default(),
                self.physics_timestep_s,
            )
            .map_err(|e| DriverError::Sim(e.to_string()))?;
            let model = Arc::new(
                MjModel::from_xml_string(&xml).map_err(|e| DriverError::Sim(e.to_string()))?,
            );
            let ids = ArmIds::find(&model).map_err(|e| DriverError::Sim(e.to_string()))?;
            let (shared, stop, dt) =
                (self.shared.clone(), self.stop.clone(), self.physics_timestep_s);
            self.thread = Some(
                std::thread::Builder::new()
                    .name("pact-sim-arm".into())
                    .spawn(move || physics(dt, model, ids, shared, stop))
                    .expect("spawn the simulated arm"),
            );
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        while self.shared().stamp.is_none() {
            if Instant::now() > deadline {
                return Err(DriverError::NoFeedback { waited_ms: 2000 });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    fn enable(&mut self) -> Result<(), DriverError> {
        let mut s = self.shared();
        if s.state == DriverState::Disconnected {
            return Err(DriverError::WrongState {
                operation: "enable",
                needed: "connected",
                state: s.state,
            });
        }
        s.setpoint = s.q_rad;
        s.motion = None;
        s.state = DriverState::Enabled;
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
        if s.state != DriverState::Enabled {
            return Err(DriverError::WrongState {
                operation: "stream_joint_targets",
                needed: "enabled",
                state: s.state,
            });
        }
        let from = s.motion.map(|m| m.at(Instant::now())).unwrap_or(s.setpoint);
        s.motion = Some(Motion { from, to: q_target_rad, start: Instant::now(), over });
        Ok(())
    }

    fn joint_state(&self) -> Result<JointState, DriverError> {
        let s = self.shared();
        let stamp = s.stamp.ok_or(DriverError::WrongState {
            operation: "joint_state",
            needed: "connected",
            state: s.state,
        })?;
        Ok(JointState {
            q_rad: s.q_rad,
            dq_rad_per_s: s.dq_rad_per_s,
            effort: s.effort,
            age: stamp.elapsed(),
        })
    }

    fn gripper(&mut self, command: f64) -> Result<(), DriverError> {
        if !command.is_finite() {
            return Err(DriverError::NonFinite { joint: ARM_DOF });
        }
        self.shared().gripper_m = 0.5 * (command.clamp(-1.0, 1.0) + 1.0) * FINGER_TRAVEL_M;
        Ok(())
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        let mut s = self.shared();
        s.motion = None;
        s.setpoint = s.q_rad;
        Ok(())
    }

    fn release(&mut self) -> Result<(), DriverError> {
        let mut s = self.shared();
        s.motion = None;
        s.setpoint = s.q_rad;
        s.state = DriverState::Released;
        Ok(())
    }

    fn health(&self) -> Health {
        let s = self.shared();
        Health {
            state: s.state,
            fault: None,
            feedback_age_ms: s.stamp.map(|t| t.elapsed().as_secs_f64() * 1e3),
            bad_frames: 0,
            commands_sent: s.ticks,
        }
    }

    fn reset(&mut self) -> Result<(), DriverError> {
        Ok(())
    }
}

impl Drop for SimArmDriver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
