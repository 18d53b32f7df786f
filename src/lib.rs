//! pact: human-in-the-loop RL for robot-arm manipulation (HIL-SERL + PACT).
//!
//! See ARCHITECTURE.md for the bird's-eye view, the code map and the layers these modules
//! form (lowest first: util, nn, plot, camera; robot; env; task; teleop, person; recording; rollout;
//! vision, pact, rl; config; world; training; report, export; commands; cli).

pub mod camera;
pub mod classifier;
pub mod cli;
pub mod commands;
pub mod config;
pub mod env;
pub mod export;
pub mod nn;
pub mod pact;
pub mod person;
pub mod plot;
pub mod recording;
pub mod report;
pub mod rl;
pub mod robot;
pub mod rollout;
pub mod task;
pub mod teleop;
pub mod training;
pub mod util;
pub mod vision;
pub mod world;
