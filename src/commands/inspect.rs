//! `pact inspect FILE.mcap`: what a recording holds.

use anyhow::bail;

use super::demo::board_pose;
use super::rollout::format_action;
use super::{InspectSettings, percent};
use crate::recording;

pub fn run(settings: &InspectSettings) -> anyhow::Result<()> {
    let recording = recording::read(&settings.file, settings.recover)?;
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
            "warning: the file is truncated ({} bytes, no footer); {} steps of an unfinished episode were dropped",
            truncation.file_bytes, truncation.dropped_steps
        );
    }
    println!(
        "{:>7}  {:>20}  {:<13}  {:>5}  {:>7}  {:>6}  {:>9}  {:>10}  board",
        "episode", "seed", "mode", "steps", "success", "return", "takeovers", "interv.st"
    );
    let (mut steps, mut successes, mut takeovers, mut intervention_steps) = (0, 0, 0, 0);
    for episode in &recording.episodes {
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
        steps += s.steps as usize;
        successes += s.success as usize;
        takeovers += s.takeovers as usize;
        intervention_steps += s.intervention_steps as usize;
    }
    let episodes = recording.episodes.len();
    println!(
        "{episodes} episodes, {steps} steps, {successes} successes ({:.1}%), {takeovers} takeovers, \
         {intervention_steps} intervention steps ({:.1}% of steps)",
        percent(successes, episodes),
        percent(intervention_steps, steps)
    );

    if let Some(wanted) = settings.episode {
        let Some(episode) = recording.episodes.iter().find(|e| e.summary.episode == wanted) else {
            bail!("{} has no episode {wanted}", settings.file.display());
        };
        println!("\nepisode {wanted}:");
        println!("{:>4}  {:<6}  {:<44}  {:<44}  {:>7}  {:>6}", "step", "source", "policy action", "executed action", "force_n", "reward");
        for step in &episode.steps {
            let source = match (step.intervention, step.takeover_start) {
                (true, true) => "TAKE",
                (true, false) => "oper",
                (false, _) if step.policy_action.is_none() => "demo",
                (false, _) => "policy",
            };
            println!(
                "{:>4}  {:<6}  {:<44}  {:<44}  {:>7.2}  {:>6.1}",
                step.step,
                source,
                step.policy_action.as_deref().map(format_action).unwrap_or_else(|| "-".into()),
                format_action(&step.executed_action),
                step.contact_force_n,
                step.reward
            );
        }
    }
    Ok(())
}
