//! `pact view`: the simulation in MuJoCo's viewer ([`crate::viewer`]): a checkpoint's policy
//! acting, a recording replayed, or a scripted policy, with or without the scripted operator.
//! Built with `--features viewer`; without it the command says so.

use super::ViewSettings;

#[cfg(not(feature = "viewer"))]
pub fn run(_settings: &ViewSettings) -> anyhow::Result<()> {
    anyhow::bail!("this pact was built without the viewer; rebuild with `cargo build --release --features viewer`")
}

#[cfg(feature = "viewer")]
pub fn run(settings: &ViewSettings) -> anyhow::Result<()> {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;

    use crate::env::Env;
    use crate::env::sim::SimEnv;
    use crate::actor::{ActionMode, SacPolicy};
    use crate::policy::Policy;
    use crate::rollout::{RolloutError, eval_seed, run_episode, train_seed};
    use crate::teleop::scripted::Mode;
    use crate::viewer::ViewedEnv;
    use crate::vision::observation::PixelEnv;
    use super::ViewSource;

    let stop = crate::interrupt::flag();
    let should_stop = || stop.load(Ordering::SeqCst);
    let config = &settings.config;
    if config.robot != crate::robot::Robot::Sim {
        anyhow::bail!("pact view shows the simulation; the config's robot is {}", config.robot.name());
    }
    let title = |what: &str| format!("pact: {} ({what})", config.task);
    let finished = |result: Result<crate::recording::Episode, RolloutError>| -> anyhow::Result<Option<crate::recording::Episode>> {
        match result {
            Ok(episode) => Ok(Some(episode)),
            // Ctrl-C or the window closed.
            Err(RolloutError::Interrupted) => Ok(None),
            Err(e) => Err(e.into()),
        }
    };

    if let ViewSource::Replay { path, episode } = &settings.source {
        let recording = crate::recording::read(path, true)?;
        let config = crate::config::Config::from_toml_str(&recording.header.config_toml, &format!("{} (its run header)", path.display()))?;
        let (env, _) = SimEnv::with_expert(&config)?;
        let mut env = ViewedEnv::open(env, &title(&format!("replay of {}", path.display())), settings.speed)?;
        let episodes: Vec<_> = recording.episodes.iter().filter(|e| episode.is_none_or(|n| e.summary.episode == n)).take(settings.episodes.unwrap_or(usize::MAX)).collect();
        if episodes.is_empty() {
            anyhow::bail!("{} has no episode {}", path.display(), episode.map_or_else(|| "at all".to_string(), |n| n.to_string()));
        }
        for recorded in episodes {
            let mut replay = crate::policy::ReplayPolicy::new(recorded.steps.iter().map(|s| s.executed_action.clone()).collect());
            let Some(replayed) = finished(run_episode(&mut env, Some(&mut replay), None, recorded.summary.episode, recorded.summary.seed, &should_stop))? else {
                return Ok(());
            };
            let (was, now) = (recorded.summary.success, replayed.summary.success);
            println!(
                "episode {}: recorded {} in {} steps, replayed {} in {} steps{}",
                recorded.summary.episode,
                if was { "success" } else { "failure" },
                recorded.steps.len(),
                if now { "success" } else { "failure" },
                replayed.steps.len(),
                if was != now || recorded.steps.len() != replayed.steps.len() { " (diverged: another build or config?)" } else { "" }
            );
        }
        return Ok(());
    }

    let (sim, expert) = SimEnv::with_expert(config)?;
    let (what, mut policy, snapshot): (String, Box<dyn Policy>, _) = match &settings.source {
        ViewSource::Checkpoint { dir, device } => {
            let (learner, state, _) = super::eval::load_learner(config, dir, device)?;
            let snapshot = learner.deployed_snapshot();
            let policy = SacPolicy::new(Arc::new(snapshot.clone()), snapshot.device.clone(), ActionMode::Mean);
            (format!("{} at {} env steps", dir.display(), state.env_steps), Box::new(policy), Some(snapshot))
        }
        ViewSource::Scripted(scripted) => (format!("{scripted} policy"), scripted.build(), None),
        ViewSource::Replay { .. } => unreachable!("handled above"),
    };
    let viewed: Box<dyn Env> = Box::new(ViewedEnv::open(sim, &title(&what), settings.speed)?);
    let mut env = PixelEnv::wrap(viewed, snapshot.as_ref().and_then(|s| s.pixel_encoder.as_ref()))?;
    let mut operator = settings.supervised.then(|| crate::robot::make_operator(config, expert, Mode::Supervise)).transpose()?;
    println!("{what} on {}{}; close the window or Ctrl-C to stop", config.task, if settings.supervised { ", the scripted operator supervising" } else { "" });
    for index in 0..settings.episodes.unwrap_or(3) as u64 {
        // Held-out seeds for a checkpoint, as `pact eval` draws them; training's otherwise.
        let seed = if snapshot.is_some() { eval_seed(config.seed, index) } else { train_seed(config.seed, index) };
        let operator: Option<&mut dyn crate::teleop::InterventionSource> = operator.as_deref_mut().map(|o| o as _);
        let Some(episode) = finished(run_episode(env.as_mut(), Some(policy.as_mut()), operator, index, seed, &should_stop))? else {
            return Ok(());
        };
        let s = &episode.summary;
        println!("episode {index}: {} in {} steps, {} takeovers", if s.success { "success" } else { "failure" }, s.steps, s.takeovers);
    }
    Ok(())
}
