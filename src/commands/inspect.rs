//! `pact inspect FILE.mcap|RUN_DIR`: what a recording holds, or a training run's episode logs
//! read as one.

use std::path::PathBuf;

use anyhow::bail;

use super::demo::board_pose;
use super::rollout::format_action;
use super::{count, percent};
use crate::recording;

#[derive(Debug, Clone)]
pub struct InspectSettings {
    pub file: PathBuf,
    pub recover: bool,
    pub episode: Option<u64>,
}

pub fn run(settings: &InspectSettings) -> anyhow::Result<()> {
    let logs = crate::training::run_dir::recordings_at(&settings.file);
    if logs.is_empty() {
        bail!("{} holds no episode log (episodes.mcap)", settings.file.display());
    }
    let recording = recording::read_all(&logs, settings.recover)?;
    let header = &recording.header;
    println!(
        "{}: `pact {}` (pact {}), task {}, {} Hz, {}-D state, {}-D action",
        settings.file.display(),
        header.command,
        header.pact_version,
        header.task,
        header.control_hz,
        header.state_names.len(),
        header.action_dim
    );
    if let Some(truncation) = recording.truncation {
        println!(
            "warning: the file is truncated ({} bytes, no footer); {} of an unfinished episode were dropped",
            truncation.file_bytes,
            count(truncation.dropped_steps as u64, "step")
        );
    }
    let episodes: Vec<&recording::Episode> = match settings.episode {
        Some(wanted) => match recording.episodes.iter().find(|e| e.summary.episode == wanted) {
            Some(episode) => vec![episode],
            None => bail!(
                "{} has no episode {wanted} ({})",
                settings.file.display(),
                count(recording.episodes.len() as u64, "episode")
            ),
        },
        None => recording.episodes.iter().collect(),
    };
    println!(
        "{:>7}  {:>20}  {:<13}  {:>5}  {:>7}  {:>6}  {:>9}  {:>10}  board",
        "episode", "seed", "mode", "steps", "success", "return", "takeovers", "interv.st"
    );
    let (mut steps, mut successes, mut takeovers, mut intervention_steps) =
        (0u64, 0u64, 0u64, 0u64);
    for episode in &episodes {
        let s = &episode.summary;
        println!(
            "{:>7}  {:>20}  {:<13}  {:>5}  {:>7}  {:>6.1}  {:>9}  {:>10}  {}",
            s.episode,
            s.seed,
            s.mode.to_string(),
            s.steps,
            if s.success { "yes" } else { "no" },
            s.episode_return,
            s.takeovers,
            s.intervention_steps,
            board_pose(&s.reset)
        );
        steps += u64::from(s.steps);
        successes += u64::from(s.success);
        takeovers += u64::from(s.takeovers);
        intervention_steps += u64::from(s.intervention_steps);
    }
    if settings.episode.is_none() {
        let n = episodes.len();
        println!(
            "{}, {}, {} ({:.1}%), {}, {} ({:.1}% of steps)",
            count(n as u64, "episode"),
            count(steps, "step"),
            count(successes, "success"),
            percent(successes as usize, n),
            count(takeovers, "takeover"),
            count(intervention_steps, "intervention step"),
            percent(intervention_steps as usize, steps as usize)
        );
    }

    if let [episode] = episodes.as_slice()
        && settings.episode.is_some()
    {
        println!(
            "\nepisode {}, step by step (TCP in the base frame, m; TAKE: a takeover begins, with its reason):",
            episode.summary.episode
        );
        println!(
            "{:>4}  {:<6}  {:<12}  {:<23}  {:<44}  {:<44}  {:>7}  {:>6}",
            "step",
            "source",
            "reason",
            "tcp x, y, z (m)",
            "policy action",
            "executed action",
            "force_n",
            "reward"
        );
        for step in &episode.steps {
            let source = match (step.intervention, step.takeover_start) {
                (true, true) => "TAKE",
                (true, false) => "oper",
                (false, _) if step.policy_action.is_none() => "demo",
                (false, _) => "policy",
            };
            let reason = if step.takeover_start {
                step.takeover_reason.map_or("unknown", |r| r.as_str())
            } else {
                ""
            };
            let [x, y, z] = step.tcp_in_base.position_m;
            println!(
                "{:>4}  {:<6}  {:<12}  {:<23}  {:<44}  {:<44}  {:>7.2}  {:>6.1}",
                step.step,
                source,
                reason,
                format!("{x:.3}, {y:.3}, {z:.3}"),
                step.policy_action.as_deref().map(format_action).unwrap_or_else(|| "-".into()),
                format_action(&step.executed_action),
                step.contact_force_n,
                step.reward
            );
        }
    }
    Ok(())
}
