//! `pact teleop`: drive the arm (simulated, emulated or real) by hand with the SpaceMouse or a
//! gamepad (`intervention_device`, `--device`), at the control rate, through the same env, IK
//! and safety layer as training. For checking a setup: axis directions, dead-band, gripper
//! buttons, workspace limits.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::config::Config;
use crate::env::Action;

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
    let mut device = crate::world::person(config, true)?;
    let mut env = match viewed {
        Some(env) => env,
        None => crate::world::make_env(config)?.0,
    };
    let stop = crate::util::interrupt::flag();
    let period = Duration::from_secs_f64(1.0 / config.control.control_hz);
    let started = Instant::now();
    let out_of_time = || settings.seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s);
    println!(
        "teleop on {} at {} Hz; Ctrl-C stops (the arm holds)",
        config.robot.name(),
        config.control.control_hz
    );
    let mut episode = 0u64;
    while !stop.load(Ordering::SeqCst) && !out_of_time() {
        let mut observation = env.reset(episode)?;
        device.reset(episode);
        let mut next = Instant::now();
        loop {
            if stop.load(Ordering::SeqCst) || out_of_time() {
                return Ok(());
            }
            let action = device.intervene(&observation, &Action::ZERO).unwrap_or(Action::ZERO);
            let outcome = env.step(&action)?;
            let (done, success, clipped) =
                (outcome.done(), outcome.success, outcome.workspace_clipped);
            observation = outcome.observation;
            let p = observation.tcp_in_base.translation.vector;
            if clipped {
                println!("workspace limit reached at TCP ({:.3}, {:.3}, {:.3}) m", p.x, p.y, p.z);
            }
            if done {
                println!(
                    "episode {episode} ended ({})",
                    if success { "success" } else { "horizon" }
                );
                break;
            }
            // The simulation runs faster than real time; a person needs the control rate.
            next += period;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
        episode += 1;
    }
    Ok(())
}
