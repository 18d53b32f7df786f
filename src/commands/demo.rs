//! `pact demo`: record successful demonstrations, the scripted operator's or a person's.

use std::sync::atomic::Ordering;

use anyhow::bail;

use super::Output;
use super::{Interrupted, count, percent};
use crate::config::Config;
use crate::training::demos;

#[derive(Debug, Clone)]
pub struct DemoSettings {
    pub config: Config,
    pub output: Output,
}

pub fn run(settings: &DemoSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    let stop = crate::util::interrupt::flag();
    let wanted = config.demo.episodes;
    println!(
        "recording {} of {} (seed {}) -> {}",
        count(wanted as u64, "demonstration"),
        config.task,
        config.seed,
        settings.output.path.display()
    );
    if crate::world::is_person(config) {
        println!(
            "you demonstrate: the episodes you mark successful{} are kept",
            match config.person.success {
                crate::person::SuccessJudge::Person => "",
                crate::person::SuccessJudge::Rule => " and the task's rule confirms",
            }
        );
    }
    let mut kept = 0;
    let mut print_attempt = |attempt: usize, seed: u64, episode: &crate::recording::Episode| {
        let s = &episode.summary;
        kept += usize::from(s.success);
        println!(
            "  attempt {attempt:>3}  seed {seed:>20}  {}  {:>3} steps  board {}  kept {kept}/{wanted}",
            if s.success { "success" } else { "failure" },
            s.steps,
            board_pose(&s.reset),
        );
    };
    let demos = demos::record(
        config,
        &settings.output.path,
        settings.output.overwrite,
        wanted,
        config.demo.max_attempts,
        &mut print_attempt,
        &|| stop.load(Ordering::SeqCst),
    )?;
    let recorded = &demos.episodes;
    let path = settings.output.path.display();
    if demos.interrupted {
        return Err(Interrupted {
            saved: format!(
                "{} saved to {path}",
                count(recorded.len() as u64, "complete demonstration")
            ),
        }
        .into());
    }
    let steps: usize = recorded.iter().map(|e| e.steps.len()).sum();
    println!(
        "operator success rate: {}/{} attempts ({:.1}%)",
        recorded.len(),
        demos.attempts,
        percent(recorded.len(), demos.attempts)
    );
    if !recorded.is_empty() {
        println!(
            "recorded {}, {} (mean {:.1} steps per episode) -> {path}",
            count(recorded.len() as u64, "demonstration"),
            count(steps as u64, "step"),
            steps as f64 / recorded.len() as f64,
        );
    }
    if recorded.len() < wanted {
        bail!(
            "the operator succeeded only {} in {} (demo.max_attempts); {} saved to {path}",
            count(recorded.len() as u64, "time"),
            count(demos.attempts as u64, "attempt"),
            count(recorded.len() as u64, "demonstration"),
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
