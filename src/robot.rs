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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Robot {
    /// The MuJoCo model of the A1X.
    Sim,
    /// The A1X driver over its CAN frames, against the in-process emulated arm.
    A1xEmulated,
}

impl Robot {
    pub fn name(self) -> &'static str {
        match self {
            Robot::Sim => "sim",
            Robot::A1xEmulated => "a1x-emulated",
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
}

/// The env `config.robot` names, and the task's expert (for the scripted operator).
pub fn make_env(config: &Config) -> Result<(Box<dyn Env>, Box<dyn TaskExpert>), EnvError> {
    let (sim, expert) = SimEnv::with_expert(config)?;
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
    }
}
