//! `pact demo`: record successful demonstrations with the simulated operator.

use std::sync::atomic::Ordering;

use anyhow::bail;

use super::{DemoSettings, Interrupted, interrupt_flag, percent, run_header};
use crate::env::sim::SimEnv;
use crate::recording::{Episode, RecordingWriter};
use crate::rollout::{RolloutError, derive_seed, run_episode};
use crate::teleop::scripted::{Mode, ScriptedOperator};

pub fn run(settings: &DemoSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    let (mut env, expert) = SimEnv::with_expert(config)?;
    let mut operator = ScriptedOperator::new(config.operator.clone(), Mode::Demonstrate, expert);
    let header = run_header("demo", config, crate::env::Env::spec(&env));
    let mut writer = RecordingWriter::create(&settings.output.path, &header, settings.output.overwrite)?;
    let stop = interrupt_flag();
    let wanted = config.demo.episodes;
    println!(
        "recording {wanted} {} demonstrations (seed {}) -> {}",
        config.task,
        config.seed,
        settings.output.path.display()
    );

    let mut recorded: Vec<Episode> = Vec::new();
    let mut attempts = 0;
    while recorded.len() < wanted && attempts < config.demo.max_attempts {
        let seed = derive_seed(config.seed, attempts as u64);
        let episode_id = recorded.len() as u64;
        match run_episode(&mut env, None, Some(&mut operator), episode_id, seed, &|| stop.load(Ordering::SeqCst)) {
            Ok(episode) => {
                attempts += 1;
                let s = &episode.summary;
                println!(
                    "  attempt {attempts:>3}  seed {seed:>20}  {}  {:>3} steps  board {}",
                    if s.success { "success" } else { "failure" },
                    s.steps,
                    board_pose(&s.reset),
                );
                if s.success {
                    writer.write_episode(&episode.steps, &episode.summary)?;
                    recorded.push(episode);
                }
            }
            Err(RolloutError::Interrupted) => {
                let path = writer.path().display().to_string();
                writer.finish()?;
                return Err(Interrupted { saved: format!("{} complete demonstrations saved to {path}", recorded.len()) }.into());
            }
            Err(error) => {
                writer.finish()?;
                return Err(error.into());
            }
        }
    }
    writer.finish()?;

    let steps: usize = recorded.iter().map(|e| e.steps.len()).sum();
    println!(
        "operator success rate: {}/{attempts} attempts ({:.1}%)",
        recorded.len(),
        percent(recorded.len(), attempts)
    );
    if !recorded.is_empty() {
        println!(
            "recorded {} demonstrations, {steps} steps (mean {:.1} steps per episode) -> {}",
            recorded.len(),
            steps as f64 / recorded.len() as f64,
            settings.output.path.display()
        );
    }
    if recorded.len() < wanted {
        bail!(
            "the operator succeeded only {} times in {attempts} attempts (demo.max_attempts); \
             {} demonstrations were saved to {}",
            recorded.len(),
            recorded.len(),
            settings.output.path.display()
        );
    }
    Ok(())
}

/// "x=0.312 y=-0.021 yaw=+0.12" from a reset summary that has a board pose.
pub(super) fn board_pose(reset: &serde_json::Value) -> String {
    let xy = reset["board_xy_in_base_m"].as_array();
    match (xy, reset["board_yaw_rad"].as_f64()) {
        (Some(xy), Some(yaw)) if xy.len() == 2 => format!(
            "x={:.3} y={:+.3} yaw={yaw:+.2}",
            xy[0].as_f64().unwrap_or(f64::NAN),
            xy[1].as_f64().unwrap_or(f64::NAN)
        ),
        _ => "-".to_string(),
    }
}
