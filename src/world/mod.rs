//! The worlds an episode runs in, built from a config: the MuJoCo simulation (`SimEnv`, with
//! the viewer and the MuJoCo arm behind the driver trait), the A1X over its driver
//! (`RealArmEnv`, against the emulated arm or the real one), and the operator who may take
//! over. Everything that runs episodes (demos, training, evaluation) asks here, so
//! `robot = "a1x-emulated"` (or `--robot`) moves a whole run onto the real-arm path.

pub mod real;
pub mod sim;
pub mod sim_arm;
#[cfg(feature = "viewer")]
pub mod viewer;

use crate::config::Config;
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};
use crate::robot::Robot;
use crate::robot::driver::ArmDriver;
use crate::robot::driver::a1x::A1xDriver;
use crate::robot::driver::emulator::{Emulator, EmulatorConfig};
use crate::robot::driver::transport::channel_pair;
use crate::task::{
    TaskExpert, TaskName, TaskWithExpert, assembly, grasp, insertion, pick, pick_place, press,
};
use crate::teleop::gamepad::GamepadOperator;
use crate::teleop::keyboard::KeyboardOperator;
use crate::teleop::scripted::{Mode, ScriptedOperator};
use crate::teleop::spacemouse::SpaceMouseOperator;
use crate::teleop::{InterventionDevice, InterventionSource};
use crate::world::real::{RealArmEnv, SuccessSource};
use crate::world::sim::SimEnv;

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
    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        self.env.safety_counts()
    }
    fn attach_cameras(
        &mut self,
        cameras: &[crate::camera::CameraName],
        size_px: u32,
    ) -> Result<(), EnvError> {
        self.env.attach_cameras(cameras, size_px)
    }
    fn body_shapes(&self) -> Option<std::sync::Arc<crate::env::bodies::BodyShapes>> {
        self.env.body_shapes()
    }
    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.env.body_poses_in_world()
    }
}

/// Builds the simulated task and its expert from the config.
pub fn build_task(config: &Config) -> Result<TaskWithExpert, EnvError> {
    let (operator, control) = (&config.operator, &config.control);
    let grasp_expert = |strategy| Box::new(grasp::GraspExpert::new(strategy, operator, control));
    Ok(match config.task {
        TaskName::Press => (
            Box::new(press::Press::new(config.press.clone())),
            Box::new(press::PressExpert::new(&config.press, operator, control)),
        ),
        TaskName::Insertion => (
            Box::new(insertion::Insertion::new(config.insertion.clone())),
            Box::new(insertion::InsertionExpert::new(&config.insertion, operator, control)),
        ),
        TaskName::Pick => {
            (Box::new(pick::Pick::new(config.pick.clone())), grasp_expert(pick::Pick::strategy()))
        }
        TaskName::PickPlace => (
            Box::new(pick_place::PickPlace::new(config.pick_place.clone())),
            grasp_expert(pick_place::PickPlace::strategy()),
        ),
        TaskName::Assembly => (
            Box::new(assembly::Assembly::new(config.assembly.clone())),
            grasp_expert(assembly::Assembly::strategy(&config.assembly)),
        ),
    })
}

/// An env and its task's expert, built together from one config.
pub type EnvWithExpert = (Box<dyn Env>, Box<dyn TaskExpert>);

/// The env `config.robot` names, and the task's expert (for the scripted operator).
pub fn make_env(config: &Config) -> Result<EnvWithExpert, EnvError> {
    let (sim, expert) = SimEnv::with_expert(config)?;
    if config.robot != Robot::Sim && config.task != TaskName::Insertion {
        return Err(EnvError::NoRealArmTask(config.task));
    }
    match config.robot {
        Robot::Sim => Ok((Box::new(sim), expert)),
        Robot::A1xEmulated => {
            // The observation layout is the simulation's by construction.
            let spec = sim.spec().clone();
            let (host, arm) = channel_pair(4096);
            let emulator = Emulator::spawn(
                EmulatorConfig {
                    reading_offset_rad: config.a1x.joint_offsets_rad,
                    ..EmulatorConfig::default()
                },
                arm,
            );
            let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(host));
            driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
            let env = RealArmEnv::new(Box::new(driver), config, spec, SuccessSource::Geometry)
                .map_err(|e| EnvError::Driver(e.to_string()))?;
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
    let transport =
        crate::robot::driver::socketcan::SocketCanTransport::open(&config.a1x.interface)
            .map_err(|e| EnvError::Driver(e.to_string()))?;
    let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(transport));
    driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
    let success = crate::world::real::operator_success();
    let env =
        RealArmEnv::new(Box::new(driver), config, spec, SuccessSource::Operator(success.clone()))
            .map_err(|e| EnvError::Driver(e.to_string()))?
            .with_stop(crate::util::interrupt::flag());
    crate::world::real::spawn_operator_keys(success, env.estop());
    Ok(Box::new(env))
}

#[cfg(not(feature = "socketcan"))]
fn real_a1x(_config: &Config, _spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Driver("this build has no SocketCAN support; rebuild with `cargo build --release --features socketcan`".into()))
}

/// Who may take the arm: the scripted operator in simulation and on the emulated arm, a person
/// with the configured device on the real one. `mode` says whether it demonstrates (always in
/// control) or supervises a policy.
pub fn make_operator(
    config: &Config,
    expert: Box<dyn TaskExpert>,
    mode: Mode,
) -> Result<Box<dyn InterventionSource>, EnvError> {
    match config.robot {
        Robot::Sim | Robot::A1xEmulated => {
            Ok(Box::new(ScriptedOperator::new(config.operator.clone(), mode, expert)))
        }
        Robot::A1x => person(config, mode == Mode::Demonstrate),
    }
}

/// An error opening the operator's `device`, named as such.
fn device_error<E: std::fmt::Display>(device: &'static str) -> impl Fn(E) -> EnvError {
    move |e| EnvError::InterventionDevice { device, detail: e.to_string() }
}

/// The person's device (`intervention_device`); `demonstrating`: always in control, an
/// untouched device holding the arm. A gamepad's success button marks success as Enter does.
pub fn person(
    config: &Config,
    demonstrating: bool,
) -> Result<Box<dyn InterventionSource>, EnvError> {
    match config.intervention_device {
        InterventionDevice::Spacemouse => {
            let operator = SpaceMouseOperator::open(config.spacemouse.clone())
                .map_err(device_error("spacemouse"))?;
            Ok(Box::new(operator.demonstrating(demonstrating)))
        }
        InterventionDevice::Gamepad => {
            let operator =
                GamepadOperator::open(config.gamepad.clone()).map_err(device_error("gamepad"))?;
            Ok(Box::new(
                operator
                    .demonstrating(demonstrating)
                    .marking_success(crate::world::real::operator_success()),
            ))
        }
        InterventionDevice::Keyboard => {
            let operator = KeyboardOperator::open(config.keyboard.clone()).map_err(|e| {
                EnvError::InterventionDevice {
                    device: "keyboard",
                    detail: format!(
                        "the terminal on standard input cannot be read key by key: {e}"
                    ),
                }
            })?;
            Ok(Box::new(operator.demonstrating(demonstrating)))
        }
    }
}
