//! Which arm an env drives, and building that env. Everything that runs episodes (demos,
//! training, evaluation) asks here, so `robot = "a1x-emulated"` (or `--robot`) moves a whole
//! run onto the real-arm path.

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::driver::ArmDriver;
use crate::driver::a1x::A1xDriver;
use crate::driver::emulator::{Emulator, EmulatorConfig};
use crate::driver::transport::channel_pair;
use crate::env::real::{RealArmEnv, SuccessSource};
use crate::env::sim::SimEnv;
use crate::env::{Env, EnvError, EnvSpec, Observation, StepOutcome, Action};
use crate::task::TaskExpert;
use crate::teleop::gamepad::GamepadOperator;
use crate::teleop::keyboard::KeyboardOperator;
use crate::teleop::scripted::{Mode, ScriptedOperator};
use crate::teleop::spacemouse::SpaceMouseOperator;
use crate::teleop::{InterventionDevice, InterventionSource};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Robot {
    /// The MuJoCo model of the A1X.
    Sim,
    /// The A1X driver over its CAN frames, against the in-process emulated arm.
    A1xEmulated,
    /// The real A1X on `a1x.interface` (SocketCAN; builds with `--features socketcan`), a
    /// person with a SpaceMouse intervening, success marked with the Enter key.
    A1x,
}

impl Robot {
    pub fn name(self) -> &'static str {
        match self {
            Robot::Sim => "sim",
            Robot::A1xEmulated => "a1x-emulated",
            Robot::A1x => "a1x",
        }
    }
}

/// A `RealArmEnv` with the emulated arm it drives (kept alive as long as the env).
pub struct EmulatedArmEnv {
    env: RealArmEnv,
    _emulator: Emulator,
}

impl Env for EmulatedArmEnv {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }
    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.env.reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        self.env.step(action)
    }
    fn reset_summary(&self) -> serde_json::Value {
        self.env.reset_summary()
    }
    fn safety_counts(&self) -> Option<crate::safety::SafetyCounts> {
        self.env.safety_counts()
    }
    fn attach_cameras(&mut self, cameras: &[crate::camera::CameraName], size_px: u32) -> Result<(), EnvError> {
        self.env.attach_cameras(cameras, size_px)
    }
    fn body_shapes(&self) -> Option<std::sync::Arc<crate::env::bodies::BodyShapes>> {
        self.env.body_shapes()
    }
    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.env.body_poses_in_world()
    }
}

/// An env and its task's expert, built together from one config.
pub type EnvWithExpert = (Box<dyn Env>, Box<dyn TaskExpert>);

/// The env `config.robot` names, and the task's expert (for the scripted operator).
pub fn make_env(config: &Config) -> Result<EnvWithExpert, EnvError> {
    let (sim, expert) = SimEnv::with_expert(config)?;
    if config.robot != Robot::Sim && config.task != crate::task::TaskName::Insertion {
        return Err(EnvError::NoRealArmTask(config.task));
    }
    match config.robot {
        Robot::Sim => Ok((Box::new(sim), expert)),
        Robot::A1xEmulated => {
            // The observation layout is the simulation's by construction.
            let spec = sim.spec().clone();
            let (host, arm) = channel_pair(4096);
            let emulator = Emulator::spawn(EmulatorConfig { reading_offset_rad: config.a1x.joint_offsets_rad, ..EmulatorConfig::default() }, arm);
            let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(host));
            driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
            let env = RealArmEnv::new(Box::new(driver), config, spec, SuccessSource::Geometry).map_err(|e| EnvError::Driver(e.to_string()))?;
            Ok((Box::new(EmulatedArmEnv { env, _emulator: emulator }), expert))
        }
        Robot::A1x => {
            let spec = sim.spec().clone();
            real_a1x(config, spec).map(|env| (env, expert))
        }
    }
}

#[cfg(feature = "socketcan")]
fn real_a1x(config: &Config, spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    let transport = crate::driver::socketcan::SocketCanTransport::open(&config.a1x.interface).map_err(|e| EnvError::Driver(e.to_string()))?;
    let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(transport));
    driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
    let success = crate::env::real::operator_success();
    let env = RealArmEnv::new(Box::new(driver), config, spec, SuccessSource::Operator(success.clone()))
        .map_err(|e| EnvError::Driver(e.to_string()))?
        .with_stop(crate::interrupt::flag());
    crate::env::real::spawn_operator_keys(success, env.estop());
    Ok(Box::new(env))
}

#[cfg(not(feature = "socketcan"))]
fn real_a1x(_config: &Config, _spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Driver("this build has no SocketCAN support; rebuild with `cargo build --release --features socketcan`".into()))
}

/// Who may take the arm: the scripted operator in simulation and on the emulated arm, a person
/// with the configured device on the real one. `mode` says whether it demonstrates (always in
/// control) or supervises a policy.
pub fn make_operator(config: &Config, expert: Box<dyn TaskExpert>, mode: Mode) -> Result<Box<dyn InterventionSource>, EnvError> {
    match config.robot {
        Robot::Sim | Robot::A1xEmulated => Ok(Box::new(ScriptedOperator::new(config.operator.clone(), mode, expert))),
        Robot::A1x => person(config, mode == Mode::Demonstrate),
    }
}

/// An error opening the operator's `device`, named as such.
fn device_error<E: std::fmt::Display>(device: &'static str) -> impl Fn(E) -> EnvError {
    move |e| EnvError::InterventionDevice { device, detail: e.to_string() }
}

/// The person's device (`intervention_device`); `demonstrating`: always in control, an
/// untouched device holding the arm. A gamepad's success button marks success as Enter does.
pub fn person(config: &Config, demonstrating: bool) -> Result<Box<dyn InterventionSource>, EnvError> {
    match config.intervention_device {
        InterventionDevice::Spacemouse => {
            let operator = SpaceMouseOperator::open(config.spacemouse.clone()).map_err(device_error("spacemouse"))?;
            Ok(Box::new(operator.demonstrating(demonstrating)))
        }
        InterventionDevice::Gamepad => {
            let operator = GamepadOperator::open(config.gamepad.clone()).map_err(device_error("gamepad"))?;
            Ok(Box::new(operator.demonstrating(demonstrating).marking_success(crate::env::real::operator_success())))
        }
        InterventionDevice::Keyboard => {
            let operator = KeyboardOperator::open(config.keyboard.clone()).map_err(|e| EnvError::InterventionDevice {
                device: "keyboard",
                detail: format!("the terminal on standard input cannot be read key by key: {e}"),
            })?;
            Ok(Box::new(operator.demonstrating(demonstrating)))
        }
    }
}
