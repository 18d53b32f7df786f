//! `pact teleop`: drive the arm (simulated, emulated or real) by hand with the SpaceMouse, a
//! gamepad or the keyboard (`intervention_device`, `--device`), in the person's session (real
//! time at the control rate, the status line showing the TCP and any workspace or safety
//! notice), through the same env, IK and safety layer as training. For checking a setup: axis
//! directions, dead-band, gripper buttons, workspace limits.

use std::sync::atomic::Ordering;
use std::time::Instant;

use crate::config::Config;
use crate::env::{Action, Env};
use crate::person::{PersonEnv, PersonOperator};
use crate::teleop::InterventionSource;

#[derive(Debug, Clone)]
pub struct TeleopSettings {
    /// With `robot` set to what to drive.
    pub config: Config,
    pub seconds: Option<f64>,
    /// Show the simulation in MuJoCo's viewer (feature `viewer`; simulation only).
    pub view: bool,
}

/// The simulation in MuJoCo's viewer.
#[cfg(feature = "viewer")]
fn viewed_sim(config: &crate::config::Config) -> anyhow::Result<Box<dyn crate::env::Env>> {
    let sim = crate::world::sim::SimEnv::new(config)?;
    Ok(Box::new(crate::world::viewer::ViewedEnv::open(
        sim,
        &format!("pact teleop: {}", config.task),
        1.0,
    )?))
}

#[cfg(not(feature = "viewer"))]
fn viewed_sim(_config: &crate::config::Config) -> anyhow::Result<Box<dyn crate::env::Env>> {
    Err(super::view::no_viewer())
}

pub fn run(settings: &TeleopSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    // The device is opened before the arm is enabled: no device, no moving arm.
    let viewed = if settings.view { Some(viewed_sim(config)?) } else { None };
    let session = crate::world::person::session(config)?;
    let mut device = PersonOperator::new(session.clone(), true, config.control.control_hz);
    let inner = match viewed {
        Some(env) => env,
        None => crate::world::make_env(config)?.0,
    };
    // The person's session paces the loop at the control rate and shows the TCP.
    let mut env = PersonEnv::new(inner, session);
    let stop = crate::util::interrupt::flag();
    let started = Instant::now();
    let out_of_time = || settings.seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s);
    println!(
        "teleop on {} at {} Hz; Ctrl-C stops (the arm holds)",
        config.robot.name(),
        config.control.control_hz
    );
    let mut episode = 0u64;
    while !stop.load(Ordering::SeqCst) && !out_of_time() {
        let mut observation = match env.reset(episode) {
            Err(crate::env::EnvError::Interrupted) => return Ok(()),
            reset => reset?,
        };
        device.reset(episode);
        loop {
            if stop.load(Ordering::SeqCst) || out_of_time() {
                return Ok(());
            }
            let action = device.intervene(&observation, &Action::ZERO).unwrap_or(Action::ZERO);
            let outcome = match env.step(&action) {
                Err(crate::env::EnvError::Interrupted) => return Ok(()),
                step => step?,
            };
            let (done, success) = (outcome.done(), outcome.success);
            observation = outcome.observation;
            if done {
                println!(
                    "episode {episode} ended ({})",
                    if success { "success" } else { "horizon or reset" }
                );
                break;
            }
        }
        episode += 1;
    }
    Ok(())
}
