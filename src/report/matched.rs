//! Table 3 on matched states (beyond the paper's protocol). The paper measures each method's
//! critic bias Q(s, a) - G_t on that method's own episodes, which mixes the critic with the
//! policy that met those states: a better policy meets easier states. Here every arm's final
//! critic is scored on one shared set of takeover episodes per task instead.
//!
//! The set is rolled out once per task and stored beside the report
//! (`matched/<task>.mcap`, reused while the grid's arms are the same): the lowest seed's final policy of each arm
//! in turn (so that no arm's states dominate) acts as in training (sampled actions) under the
//! grid's operator, on seeds of their own stream, the same seeds for every arm's policy. An
//! episode is kept when it succeeded with at least one takeover of known onset, as the paper
//! scores successful intervention episodes; [`EPISODES_PER_ARM`] are kept per arm.
//!
//! On a kept episode the suboptimal stretch is the operator's true window `[onset, t_h - 1]`
//! before each takeover at t_h, the same steps for every critic (no progress model's guess);
//! "elsewhere" is the other policy-executed steps. A run's value is the mean over episodes of
//! each episode's mean Q - G_t there.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::localisation::takeover_onsets;
use super::runs::Run;
use super::stats::{Estimate, PairedComparison, bootstrap_mean, paired, permutation_p_value};
use crate::pact::Algo;
use crate::recording::{self, Episode, RecordingWriter, RunHeader};
use crate::rl::replay::Transition;
use crate::rl::transitions;
use crate::robot::Robot;
use crate::rollout::{matched_seed, run_episode};
use crate::teleop::scripted::Mode;
use crate::training::actor::{ActionMode, SacPolicy};
use crate::training::checkpoint::{self, LoadLearnerError};
use crate::training::learner::Learner;
use crate::vision::ObservationMode;

/// Kept episodes per arm in the shared set.
pub const EPISODES_PER_ARM: usize = 8;
/// Episodes an arm's policy is given to yield them before the set makes do with fewer.
pub const ATTEMPTS_PER_ARM: usize = 40;

#[derive(Debug, thiserror::Error)]
pub enum MatchedError {
    #[error("{run}: {cause}")]
    Load { run: PathBuf, cause: LoadLearnerError },
    #[error("the shared episodes for {task}: {cause}")]
    Rollout { task: String, cause: crate::rollout::RolloutError },
    #[error("the shared episodes for {task}: {cause}")]
    Env { task: String, cause: crate::env::EnvError },
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    #[error("{path}: {detail} (delete it to roll the shared set out again)")]
    Mismatch { path: PathBuf, detail: String },
}

/// The shared set a task's critics were scored on.
#[derive(Debug, Clone, Serialize)]
pub struct SharedSet {
    /// Where it is stored, relative to the report.
    pub path: String,
    pub episodes: usize,
    /// Steps inside true windows, and the other policy steps, over all its episodes.
    pub window_steps: usize,
    pub elsewhere_steps: usize,
    /// Each contributing policy ("pact seed 0") and the episodes it gave.
    pub sources: Vec<(String, usize)>,
}

/// The shared set's episodes and the policies they came from ("pact seed 0", episodes kept).
pub struct SharedEpisodes {
    pub episodes: Vec<Episode>,
    pub sources: Vec<(String, usize)>,
}

/// One run's final critic on the shared set: its mean Q - G_t on the true windows and
/// elsewhere (`None` where the set has no such step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunBias {
    pub on_windows: Option<f64>,
    pub elsewhere: Option<f64>,
}

/// One arm's critics on the shared set: per-run means, intervals over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct MatchedBiasRow {
    pub algo: String,
    pub on_windows: Estimate,
    /// The sign-flip permutation p-value of the per-run values on windows against 0.
    pub on_windows_p: f64,
    pub elsewhere: Estimate,
}

/// A paired contrast on the shared set's windows (first arm minus second, by seed).
#[derive(Debug, Clone, Serialize)]
pub struct MatchedContrast {
    pub arm: String,
    pub other: String,
    pub comparison: PairedComparison,
}

/// Table 3 on matched states for one task.
#[derive(Debug, Clone, Serialize)]
pub struct MatchedTable {
    pub set: SharedSet,
    pub rows: Vec<MatchedBiasRow>,
    pub contrasts: Vec<MatchedContrast>,
}

/// The contrasts that isolate the critic correction C1: PACT against HIL-SERL (both parts),
/// C2 (PACT without the preference loss, so the correction alone) against HIL-SERL, and PACT
/// against C1 (PACT without the correction). The claim of each: the first arm's bias is lower.
pub const CONTRASTS: [(Algo, Algo); 3] = [
    (Algo::Pact, Algo::HilSerl),
    (Algo::PactNoPreference, Algo::HilSerl),
    (Algo::Pact, Algo::PactNoCorrection),
];

/// An arm as the contrasts name it.
pub fn arm_label(algo: Algo) -> &'static str {
    match algo {
        Algo::Pact => "PACT",
        Algo::HilSerl => "HIL-SERL",
        Algo::PactNoCorrection => "PACT without the correction (C1)",
        Algo::PactNoPreference => "PACT without the preference loss (C2)",
        Algo::HilSerlBc => "HIL-SERL + BC",
    }
}

/// The operator's true window before each takeover of an episode, as a mask over its steps:
/// step t is in one when `onset <= t < t_h` for a takeover at t_h whose deviation began at
/// `onset`. `takeovers`: (t_h, onset) pairs.
pub fn true_window_mask(steps: usize, takeovers: &[(usize, usize)]) -> Vec<bool> {
    let mut mask = vec![false; steps];
    for &(t_h, onset) in takeovers {
        for slot in mask.iter_mut().take(t_h.min(steps)).skip(onset) {
            *slot = true;
        }
    }
    mask
}

/// Whether an episode belongs in the shared set: it succeeded after at least one takeover
/// whose deviation onset is known.
pub fn keeps(episode: &Episode) -> bool {
    episode.summary.success && !takeover_onsets(&episode.steps).is_empty()
}

/// The mean of per-episode means, skipping episodes without a value; `None` without any.
pub fn mean_of_episodes(values: impl IntoIterator<Item = Option<f32>>) -> Option<f64> {
    let kept: Vec<f64> = values.into_iter().flatten().map(f64::from).collect();
    super::stats::mean(&kept)
}

/// The shared set at `path`, or, where none is stored yet, rolled out from `runs` (the
/// lowest seed of each of `algos`) and stored there. `None` when the runs are pixel runs,
/// whose critics read their own encoder's features of frames the set does not keep, or were
/// not simulated under the scripted operator (the set is rolled out unattended, in simulation).
pub fn shared_set(
    path: &Path,
    task: &str,
    runs: &[Run],
    algos: &[Algo],
) -> Result<Option<SharedEpisodes>, MatchedError> {
    let unattended_state_run = |r: &Run| {
        r.config.vision.observations == ObservationMode::State
            && r.config.robot == Robot::Sim
            && !crate::world::is_person(&r.config)
    };
    if !runs.iter().all(unattended_state_run) {
        return Ok(None);
    }
    // Each arm's lowest seed: the policies the set comes from.
    let policies: Vec<(Algo, &Run)> = algos
        .iter()
        .filter_map(|&algo| {
            Some((algo, runs.iter().filter(|r| r.algo == algo).min_by_key(|r| r.seed)?))
        })
        .collect();
    let source = |algo: Algo, run: &Run| format!("{} seed {}", algo.name(), run.seed);
    if path.is_file() {
        let recording = recording::read(path, false)?;
        if recording.header.task != task {
            let detail = format!("holds {} episodes, not {task}'s", recording.header.task);
            return Err(MatchedError::Mismatch { path: path.to_path_buf(), detail });
        }
        let sources = sources_of(&recording.header.command);
        // A set from the same policies is this grid's; one from a grid with other arms (run in
        // parts, say) is rolled out again below.
        let stored: Vec<&str> = sources.iter().map(|(s, _)| s.as_str()).collect();
        let wanted: Vec<String> = policies.iter().map(|(a, r)| source(*a, r)).collect();
        if stored == wanted {
            return Ok(Some(SharedEpisodes { episodes: recording.episodes, sources }));
        }
    }
    let device = crate::nn::device::cpu();
    let mut episodes = Vec::new();
    let mut sources = Vec::new();
    let mut header = None;
    for (algo, run) in policies {
        let load = |cause| MatchedError::Load { run: run.dir.clone(), cause };
        let (learner, _, spec) =
            checkpoint::load_learner(&run.config, &run.dir.join("checkpoint"), &device)
                .map_err(load)?;
        let (mut env, mut operator) =
            crate::world::make_supervised(&run.config, Mode::Supervise)
                .map_err(|cause| MatchedError::Env { task: task.to_string(), cause })?;
        let mut policy = SacPolicy::new(
            std::sync::Arc::new(learner.snapshot()),
            device.clone(),
            ActionMode::Sample,
        );
        let mut kept = 0;
        for attempt in 0..ATTEMPTS_PER_ARM as u64 {
            if kept == EPISODES_PER_ARM {
                break;
            }
            let episode = run_episode(
                env.as_mut(),
                Some(&mut policy),
                Some(operator.as_mut()),
                episodes.len() as u64,
                matched_seed(attempt),
                &|| false,
            )
            .map_err(|cause| MatchedError::Rollout { task: task.to_string(), cause })?;
            if keeps(&episode) {
                episodes.push(episode);
                kept += 1;
            }
        }
        sources.push((source(algo, run), kept));
        header.get_or_insert_with(|| (run.config.to_toml(), spec));
    }
    let Some((config_toml, spec)) = header else {
        return Ok(Some(SharedEpisodes { episodes, sources }));
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|cause| recording::RecordingError::Io {
            path: parent.to_path_buf(),
            source: cause,
        })?;
    }
    // Written aside and renamed into place, so that an interrupted report leaves no partial set
    // to be read as the shared one.
    let header = RunHeader::new(&sources_command(&sources), config_toml, &spec);
    let partial = path.with_extension("mcap.partial");
    let mut writer = RecordingWriter::create(&partial, &header, true)?;
    for episode in &episodes {
        writer.write_episode(&episode.steps, &episode.summary)?;
    }
    writer.finish()?;
    std::fs::rename(&partial, path)
        .map_err(|source| recording::RecordingError::Io { path: path.to_path_buf(), source })?;
    Ok(Some(SharedEpisodes { episodes, sources }))
}

/// The recording header's command names the set's sources, so that a stored set says where
/// its episodes came from: `report matched: pact seed 0 x8, hil-serl seed 0 x8`.
fn sources_command(sources: &[(String, usize)]) -> String {
    let parts: Vec<String> = sources.iter().map(|(s, n)| format!("{s} x{n}")).collect();
    format!("report matched: {}", parts.join(", "))
}

fn sources_of(command: &str) -> Vec<(String, usize)> {
    command
        .strip_prefix("report matched: ")
        .unwrap_or("")
        .split(", ")
        .filter_map(|part| {
            let (source, n) = part.rsplit_once(" x")?;
            Some((source.to_string(), n.parse().ok()?))
        })
        .collect()
}

/// A shared episode as every critic reads it: its transitions and its true-window mask,
/// built once for all the runs scored on it.
pub struct ScoredEpisode {
    pub transitions: Vec<Transition>,
    pub in_window: Vec<bool>,
}

/// The shared episodes (stored at `set`, read from disk, so checked first: every executed
/// action must be the env's size before it is cut to the agent's) as the critics read them.
pub fn scored_episodes(
    episodes: &[Episode],
    set: &Path,
) -> Result<Vec<ScoredEpisode>, MatchedError> {
    let action_dim = crate::env::ACTION_DIM;
    if let Some(step) =
        episodes.iter().flat_map(|e| &e.steps).find(|s| s.executed_action.len() != action_dim)
    {
        let detail = format!(
            "episode {} step {}: {} action values where the env takes {action_dim}",
            step.episode,
            step.step,
            step.executed_action.len()
        );
        return Err(MatchedError::Mismatch { path: set.to_path_buf(), detail });
    }
    Ok(episodes
        .iter()
        .map(|episode| ScoredEpisode {
            transitions: episode.steps.iter().map(transitions::transition).collect(),
            in_window: true_window_mask(episode.steps.len(), &takeover_onsets(&episode.steps)),
        })
        .collect())
}

/// One run's final critic on the shared episodes (stored at `set`).
pub fn score_run(
    run: &Run,
    episodes: &[ScoredEpisode],
    set: &Path,
) -> Result<RunBias, MatchedError> {
    let device = crate::nn::device::cpu();
    let (learner, _, _) =
        checkpoint::load_learner(&run.config, &run.dir.join("checkpoint"), &device)
            .map_err(|cause| MatchedError::Load { run: run.dir.clone(), cause })?;
    // The states must fit these critics before they see them.
    let state_dim = learner.sac.state_dim();
    for transition in episodes.iter().flat_map(|e| &e.transitions) {
        if transition.state.len() != state_dim || transition.next_state.len() != state_dim {
            let detail = format!(
                "episode {} step {}: {} state and {} next-state values where {}'s critics take {state_dim}",
                transition.episode,
                transition.step,
                transition.state.len(),
                transition.next_state.len(),
                run.dir.display()
            );
            return Err(MatchedError::Mismatch { path: set.to_path_buf(), detail });
        }
    }
    let biases: Vec<_> = episodes
        .iter()
        .map(|episode| {
            let profile = learner.q_profile(&episode.transitions);
            Learner::critic_bias(&profile, &episode.transitions, |t| {
                episode.in_window.get(t).copied().unwrap_or(false)
            })
        })
        .collect();
    Ok(RunBias {
        on_windows: mean_of_episodes(biases.iter().map(|b| b.on_segments)),
        elsewhere: mean_of_episodes(biases.iter().map(|b| b.elsewhere)),
    })
}

/// Table 3 on matched states for one task (without rows where no episode was kept); `None`
/// where [`shared_set`] gives none.
pub fn table(
    out: &Path,
    task: &str,
    runs: &[Run],
    algos: &[Algo],
) -> Result<Option<MatchedTable>, MatchedError> {
    let stored = format!("matched/{task}.mcap");
    let path = out.join(&stored);
    let Some(SharedEpisodes { episodes, sources }) = shared_set(&path, task, runs, algos)? else {
        return Ok(None);
    };
    let read = scored_episodes(&episodes, &path)?;
    let mut scored: Vec<(&Run, RunBias)> = Vec::new();
    for run in runs.iter().filter(|r| algos.contains(&r.algo)) {
        scored.push((run, score_run(run, &read, &path)?));
    }
    // (seed, value) of one arm's runs that have the value `pick` reads.
    let of = |algo: Algo, pick: fn(&RunBias) -> Option<f64>| {
        scored
            .iter()
            .filter(|(run, _)| run.algo == algo)
            .filter_map(|(run, bias)| pick(bias).map(|v| (run.seed, v)))
            .collect::<Vec<(u64, f64)>>()
    };
    let values = |v: &[(u64, f64)]| v.iter().map(|x| x.1).collect::<Vec<_>>();
    let rows = algos
        .iter()
        .filter_map(|&algo| {
            let on = values(&of(algo, |b| b.on_windows));
            Some(MatchedBiasRow {
                algo: algo.name().to_string(),
                on_windows: bootstrap_mean(&on)?,
                on_windows_p: permutation_p_value(&on)?,
                elsewhere: bootstrap_mean(&values(&of(algo, |b| b.elsewhere)))?,
            })
        })
        .collect();
    let contrasts = CONTRASTS
        .iter()
        .filter_map(|&(arm, other)| {
            Some(MatchedContrast {
                arm: arm_label(arm).to_string(),
                other: arm_label(other).to_string(),
                comparison: paired(&of(arm, |b| b.on_windows), &of(other, |b| b.on_windows))?,
            })
        })
        .collect();
    let (mut window_steps, mut elsewhere_steps) = (0, 0);
    for episode in &read {
        window_steps += episode.in_window.iter().filter(|&&m| m).count();
        elsewhere_steps += (episode.transitions.iter().zip(&episode.in_window))
            .filter(|(t, m)| !**m && !t.intervention)
            .count();
    }
    Ok(Some(MatchedTable {
        set: SharedSet {
            path: stored,
            episodes: episodes.len(),
            window_steps,
            elsewhere_steps,
            sources,
        },
        rows,
        contrasts,
    }))
}

/// The section of `report.md` for every task that has a matched table.
pub fn markdown(md: &mut String, matched: &[(&str, &MatchedTable)]) {
    if matched.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "\n## Table 3 on matched states\n\nEvery run's final critic on one shared set of successful takeover episodes per task, rolled out once by the lowest seed's final policy of each arm under this grid's operator (up to {} kept per arm, of at most {} episodes) and stored in `matched/<task>.mcap`: Q(s, a) - G_t averaged over the operator's true windows [onset, t_h - 1] (the same steps for every critic) and over the other policy steps, per run, intervals over seeds. Unlike Table 3, no arm is scored on its own episodes.\n",
        EPISODES_PER_ARM, ATTEMPTS_PER_ARM
    );
    for (task, m) in matched {
        let sources: Vec<String> =
            m.set.sources.iter().map(|(s, n)| format!("{s} ({n})")).collect();
        let _ = writeln!(
            md,
            "- {task}: {} episodes, {} steps in true windows and {} other policy steps; from {}.",
            m.set.episodes,
            m.set.window_steps,
            m.set.elsewhere_steps,
            sources.join(", ")
        );
    }
    let _ = writeln!(
        md,
        "\n| task | algorithm | on true windows | elsewhere | p (windows vs 0) |\n|---|---|---|---|---|"
    );
    for (task, m) in matched {
        for b in &m.rows {
            let _ = writeln!(
                md,
                "| {task} | {} | {} | {} | {:.3} |",
                b.algo,
                b.on_windows.format(1.0, 3),
                b.elsewhere.format(1.0, 3),
                b.on_windows_p
            );
        }
    }
    let _ = writeln!(
        md,
        "\nThe contrasts that isolate the critic correction, paired by seed on the true windows:\n\n| task | contrast | difference | p_perm |\n|---|---|---|---|"
    );
    for (task, m) in matched {
        for c in &m.contrasts {
            let _ = writeln!(
                md,
                "| {task} | {} minus {} | {} | {:.3} |",
                c.arm,
                c.other,
                c.comparison.difference.format(1.0, 3),
                c.comparison.permutation_p
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_true_windows_run_from_each_onset_to_the_step_before_its_takeover() {
        // Takeovers at 4 (onset 2) and 9 (onset 9: reacted at once, an empty window).
        let mask = true_window_mask(10, &[(4, 2), (9, 9)]);
        let steps: Vec<usize> = (0..10).filter(|&t| mask[t]).collect();
        assert_eq!(steps, vec![2, 3]);
        // A window reaching past the end is cut there; overlapping windows merge.
        let mask = true_window_mask(5, &[(7, 3), (4, 1)]);
        assert_eq!(mask, vec![false, true, true, true, true]);
    }

    #[test]
    fn a_runs_value_averages_the_episodes_that_have_one() {
        let mean = mean_of_episodes([Some(0.1), None, Some(0.3)]).unwrap();
        assert!((mean - 0.2).abs() < 1e-6, "{mean}");
        assert_eq!(mean_of_episodes([None, None]), None);
    }

    #[test]
    fn a_stored_sets_sources_read_back_from_its_header() {
        let sources = vec![("pact seed 0".to_string(), 8), ("hil-serl seed 1".to_string(), 3)];
        assert_eq!(sources_of(&sources_command(&sources)), sources);
        assert!(sources_of("train").is_empty());
    }
}
