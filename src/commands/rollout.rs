//! `pact rollout`: a scripted policy drives, the operator supervises (the simulated one, or a
//! person with the SpaceMouse on the real arm). This is the training-time intervention path
//! without a learner: it shows when and why the operator takes over, with the policy's action
//! at each handover beside the operator's.

use std::sync::atomic::Ordering;

use super::Output;
use super::{Interrupted, count, percent};
use crate::config::Config;
use crate::recording::{RecordingWriter, RunHeader};
use crate::rollout::policy::ScriptedPolicy;
use crate::rollout::{RolloutError, derive_seed, run_episode};
use crate::teleop::InterventionSource;
use crate::teleop::scripted::Mode;

#[derive(Debug, Clone)]
pub struct RolloutSettings {
    pub config: Config,
    pub output: Output,
    pub policy: ScriptedPolicy,
    pub episodes: usize,
    /// The scripted operator watches and may take over.
    pub supervised: bool,
}

pub fn run(settings: &RolloutSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    let (mut env, mut operator) = if settings.supervised {
        let (env, operator) = crate::world::make_supervised(config, Mode::Supervise)?;
        (env, Some(operator))
    } else {
        (crate::world::make_env(config)?.0, None)
    };
    let mut policy = settings.policy.build();
    let header = RunHeader::new("rollout", config.to_toml(), env.spec());
    let mut writer =
        RecordingWriter::create(&settings.output.path, &header, settings.output.overwrite)?;
    writer.set_scene(env.body_shapes())?;
    let stop = crate::util::interrupt::flag();
    println!(
        "{} of a {} policy on {}{} -> {}",
        count(settings.episodes as u64, "episode"),
        settings.policy,
        config.task,
        if settings.supervised { ", operator supervising" } else { "" },
        settings.output.path.display()
    );

    let (mut successes, mut steps, mut intervention_steps, mut takeovers) = (0, 0, 0, 0);
    for index in 0..settings.episodes {
        let seed = derive_seed(config.seed, index as u64);
        let operator: Option<&mut dyn InterventionSource> = operator.as_deref_mut().map(|o| o as _);
        let episode = match run_episode(
            env.as_mut(),
            Some(policy.as_mut()),
            operator,
            index as u64,
            seed,
            &|| stop.load(Ordering::SeqCst),
        ) {
            Ok(episode) => episode,
            Err(RolloutError::Interrupted) => {
                let path = writer.path().display().to_string();
                writer.finish()?;
                return Err(Interrupted {
                    saved: format!("{index} complete episodes saved to {path}"),
                }
                .into());
            }
            Err(error) => {
                writer.finish()?;
                return Err(error.into());
            }
        };
        writer.write_episode(&episode.steps, &episode.summary)?;
        let s = &episode.summary;
        successes += s.success as usize;
        steps += s.steps as usize;
        intervention_steps += s.intervention_steps as usize;
        takeovers += s.takeovers as usize;
        println!(
            "  episode {index:>3}  {}  {:>3} steps  {}  {}",
            if s.success { "success" } else { "failure" },
            s.steps,
            count(s.takeovers, "takeover"),
            count(s.intervention_steps, "intervention step")
        );
        for step in episode.steps.iter().filter(|step| step.takeover_start) {
            println!(
                "      takeover at step {:>3} ({}): policy {} -> operator {}",
                step.step,
                step.takeover_reason.map_or("no reason recorded", |r| r.as_str()),
                format_action(step.policy_action.as_deref().unwrap_or(&[])),
                format_action(&step.executed_action)
            );
        }
    }
    writer.finish()?;
    println!(
        "success {successes}/{} ({:.1}%), {}, intervention rate {:.1}% of {}",
        settings.episodes,
        percent(successes, settings.episodes),
        count(takeovers as u64, "takeover"),
        percent(intervention_steps, steps),
        count(steps as u64, "step")
    );
    Ok(())
}

pub(super) fn format_action(action: &[f64]) -> String {
    let parts: Vec<String> = action.iter().map(|v| format!("{v:+.2}")).collect();
    format!("[{}]", parts.join(" "))
}
