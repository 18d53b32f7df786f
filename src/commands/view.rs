//! `pact view`: the simulation in MuJoCo's viewer ([`crate::world::viewer`]): a checkpoint's policy
//! acting, a recording replayed, or a scripted policy, with or without the scripted operator.
//! Built with `--features viewer`; without it the command says so.

use std::path::PathBuf;

use crate::config::Config;
use crate::rollout::policy::ScriptedPolicy;

/// What `pact view` shows.
#[derive(Debug, Clone)]
pub enum ViewSource {
    /// A checkpoint's policy, its mean action.
    Checkpoint { dir: PathBuf, device: burn::tensor::Device },
    /// A recording's episodes (all, or one), re-simulated from their seeds and actions.
    Replay { path: PathBuf, episode: Option<u64> },
    /// A scripted policy.
    Scripted(ScriptedPolicy),
}

#[derive(Debug, Clone)]
pub struct ViewSettings {
    pub config: Config,
    pub source: ViewSource,
    /// The scripted operator supervises (not for replays).
    pub supervised: bool,
    pub episodes: Option<usize>,
    pub speed: f64,
}

/// What a command that needs the viewer says in a build without it.
#[cfg(not(feature = "viewer"))]
pub(super) fn no_viewer() -> anyhow::Error {
    anyhow::anyhow!(
        "this pact was built without the viewer; rebuild with `cargo build --release --features viewer`"
    )
}

#[cfg(not(feature = "viewer"))]
pub fn run(_settings: &ViewSettings) -> anyhow::Result<()> {
    Err(no_viewer())
}

#[cfg(feature = "viewer")]
pub use shown::run;

#[cfg(feature = "viewer")]
mod shown {
    use std::path::Path;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    use super::super::count;
    use super::ViewSettings;
    use super::ViewSource;
    use crate::config::Config;
    use crate::env::Env;
    use crate::recording::Episode;
    use crate::rollout::policy::{Policy, ReplayPolicy};
    use crate::rollout::{RolloutError, eval_seed, run_episode, train_seed};
    use crate::teleop::scripted::Mode;
    use crate::training::actor::{ActionMode, SacPolicy};
    use crate::vision::observation::PixelEnv;
    use crate::world::sim::SimEnv;
    use crate::world::viewer::ViewedEnv;

    fn title(config: &Config, what: &str) -> String {
        format!("pact: {} ({what})", config.task)
    }

    /// The episode, or `None` when Ctrl-C or the closed window stopped it.
    fn finished(result: Result<Episode, RolloutError>) -> anyhow::Result<Option<Episode>> {
        match result {
            Ok(episode) => Ok(Some(episode)),
            Err(RolloutError::Interrupted) => Ok(None),
            Err(e) => Err(e.into()),
        }
    }

    pub fn run(settings: &ViewSettings) -> anyhow::Result<()> {
        let stop = crate::util::interrupt::flag();
        let config = &settings.config;
        if config.robot != crate::robot::Robot::Sim {
            anyhow::bail!(
                "pact view shows the simulation; the config's robot is {}",
                config.robot.name()
            );
        }
        let (what, mut policy, snapshot): (String, Box<dyn Policy>, _) = match &settings.source {
            ViewSource::Replay { path, episode } => return replay(settings, path, *episode, &stop),
            ViewSource::Checkpoint { dir, device } => {
                let (learner, state, _) =
                    crate::training::checkpoint::load_learner(config, dir, device)?;
                let snapshot = learner.deployed_snapshot();
                let policy = SacPolicy::new(
                    Arc::new(snapshot.clone()),
                    snapshot.device.clone(),
                    ActionMode::Mean,
                );
                (
                    format!("{} at {} env steps", dir.display(), state.env_steps),
                    Box::new(policy),
                    Some(snapshot),
                )
            }
            ViewSource::Scripted(scripted) => {
                (format!("{scripted} policy"), scripted.build(), None)
            }
        };
        let (sim, expert) = SimEnv::with_expert(config)?;
        let viewed: Box<dyn Env> =
            Box::new(ViewedEnv::open(sim, &title(config, &what), settings.speed)?);
        let mut env =
            PixelEnv::wrap(viewed, snapshot.as_ref().and_then(|s| s.pixel_encoder.as_ref()))?;
        let mut operator = settings
            .supervised
            .then(|| crate::world::make_operator(config, expert, Mode::Supervise));
        println!(
            "{what} on {}{}; close the window or Ctrl-C to stop",
            config.task,
            if settings.supervised { ", the scripted operator supervising" } else { "" }
        );
        for index in 0..settings.episodes.unwrap_or(3) as u64 {
            // Held-out seeds for a checkpoint, as `pact eval` draws them; training's otherwise.
            let seed = if snapshot.is_some() {
                eval_seed(config.seed, index)
            } else {
                train_seed(config.seed, index)
            };
            let operator: Option<&mut dyn crate::teleop::InterventionSource> =
                operator.as_deref_mut().map(|o| o as _);
            let Some(episode) = finished(run_episode(
                env.as_mut(),
                Some(policy.as_mut()),
                operator,
                index,
                seed,
                &|| stop.load(Ordering::SeqCst),
            ))?
            else {
                return Ok(());
            };
            let s = &episode.summary;
            println!(
                "episode {index}: {} in {}, {}",
                if s.success { "success" } else { "failure" },
                count(s.steps, "step"),
                count(s.takeovers, "takeover")
            );
        }
        Ok(())
    }

    /// Each recorded episode (or only `episode`) reset to its seed and driven by its executed
    /// actions under the config it was recorded with.
    fn replay(
        settings: &ViewSettings,
        path: &Path,
        episode: Option<u64>,
        stop: &AtomicBool,
    ) -> anyhow::Result<()> {
        let recording = crate::recording::read(path, true)?;
        let config = Config::from_toml_str(
            &recording.header.config_toml,
            &format!("{} (its run header)", path.display()),
        )?;
        let (env, _) = SimEnv::with_expert(&config)?;
        let mut env = ViewedEnv::open(
            env,
            &title(&config, &format!("replay of {}", path.display())),
            settings.speed,
        )?;
        let episodes: Vec<_> = recording
            .episodes
            .iter()
            .filter(|e| episode.is_none_or(|n| e.summary.episode == n))
            .take(settings.episodes.unwrap_or(usize::MAX))
            .collect();
        if episodes.is_empty() {
            anyhow::bail!(
                "{} has no episode {}",
                path.display(),
                episode.map_or_else(|| "at all".to_string(), |n| n.to_string())
            );
        }
        for recorded in episodes {
            let mut replay = ReplayPolicy::new(
                recorded.steps.iter().map(|s| s.executed_action.clone()).collect(),
            );
            let Some(replayed) = finished(run_episode(
                &mut env,
                Some(&mut replay),
                None,
                recorded.summary.episode,
                recorded.summary.seed,
                &|| stop.load(Ordering::SeqCst),
            ))?
            else {
                return Ok(());
            };
            let (was, now) = (recorded.summary.success, replayed.summary.success);
            println!(
                "episode {}: recorded {} in {}, replayed {} in {}{}",
                recorded.summary.episode,
                if was { "success" } else { "failure" },
                count(recorded.steps.len(), "step"),
                if now { "success" } else { "failure" },
                count(replayed.steps.len(), "step"),
                if was != now || recorded.steps.len() != replayed.steps.len() {
                    " (diverged: another build or config?)"
                } else {
                    ""
                }
            );
        }
        Ok(())
    }
}
