//! pact: human-in-the-loop RL for robot-arm manipulation (HIL-SERL + PACT).
//!
//! See ARCHITECTURE.md for the bird's-eye view and the code map.

pub mod arm;
pub mod cli;
pub mod commands;
pub mod config;
pub mod env;
pub mod ik;
pub mod policy;
pub mod recording;
pub mod rollout;
pub mod task;
pub mod teleop;
pub mod workspace;
