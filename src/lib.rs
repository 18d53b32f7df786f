//! pact: human-in-the-loop RL for robot-arm manipulation (HIL-SERL + PACT).
//!
//! See ARCHITECTURE.md for the bird's-eye view and the code map.

pub mod actor;
pub mod arm;
pub mod camera;
pub mod checkpoint;
pub mod cli;
pub mod commands;
pub mod config;
pub mod curves;
pub mod demos;
pub mod device;
pub mod driver;
pub mod env;
pub mod evaluation;
pub mod export;
pub mod figure;
pub mod learner;
pub mod memory;
pub mod metrics;
pub mod pact;
pub mod plural;
pub mod ik;
pub mod interrupt;
pub mod policy;
pub mod recording;
pub mod replay;
pub mod report;
pub mod robot;
pub mod rollout;
pub mod run_dir;
pub mod safety;
pub mod sac;
pub mod task;
pub mod teleop;
pub mod training;
#[cfg(feature = "viewer")]
pub mod viewer;
pub mod vision;
pub mod workspace;
