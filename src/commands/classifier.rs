//! `pact classifier train` and `pact classifier eval`: a success classifier from labelled
//! episodes with both cameras' frames, and its precision and recall on others.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, bail};

use super::{Interrupted, count};
use crate::classifier::hold::HeldPastSuccess;
use crate::classifier::threshold::Counts;
use crate::classifier::{self, SuccessClassifier};
use crate::config::Config;
use crate::recording::{self, Episode};
use crate::teleop::scripted::Mode;
use crate::training::demos;
use crate::vision::observation::PixelEncoder;
use crate::vision::{ObservationMode, PolicyFeatures, pretrain};

#[derive(Debug, Clone)]
pub struct ClassifierTrainSettings {
    pub config: Config,
    /// Labelled recordings with frames; none: demonstrations and random-policy rollouts
    /// recorded in simulation into `out/training-*.mcap`.
    pub recordings: Vec<PathBuf>,
    pub out: PathBuf,
    pub overwrite: bool,
}

#[derive(Debug, Clone)]
pub struct ClassifierEvalSettings {
    pub config: Config,
    /// The classifier's directory.
    pub model: PathBuf,
    /// Labelled recordings; none: `episodes` fresh demonstrations and `rollouts` random-policy
    /// rollouts recorded in simulation (into `model/eval-*.mcap`, replaced each time), on
    /// seeds training never drew.
    pub recordings: Vec<PathBuf>,
    pub episodes: usize,
    /// Random-policy rollouts recorded beside them.
    pub rollouts: usize,
}

/// The config a classifier was trained with, in its directory.
pub const CONFIG_FILE: &str = "config.toml";

/// The seed stream of the episodes `pact classifier eval` records: never the training's.
const EVAL_STREAM: u64 = 0xC1A5_51F1;

pub fn train(settings: &ClassifierTrainSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    let done = settings.out.join(classifier::CLASSIFIER_FILE);
    if done.exists() && !settings.overwrite {
        bail!("{} holds a classifier already; --force replaces it", settings.out.display());
    }
    std::fs::create_dir_all(&settings.out)
        .with_context(|| format!("cannot create {}", settings.out.display()))?;
    let encoder = encoder_choice(config)?;
    let episodes = if settings.recordings.is_empty() {
        let c = &config.classifier;
        simulated(config, &settings.out, "training", c.episodes, c.rollouts)?
    } else {
        read_all(&settings.recordings)?
    };
    let samples = classifier::samples(&episodes)?;
    let successes = samples.iter().filter(|s| s.success).count();
    println!(
        "{} from {}: {} showing success",
        count(samples.len() as u64, "labelled frame pair"),
        count(episodes.len() as u64, "episode"),
        successes
    );
    let model = SuccessClassifier::train(
        &samples,
        config.task,
        settings.recordings.clone(),
        &config.classifier,
        encoder,
        config.seed,
    )?;
    let p = &model.provenance;
    println!(
        "trained on {} ({} success, {} other frames, shifted copies included)",
        count(p.training_episodes as u64, "episode"),
        p.training_positives,
        p.training_negatives
    );
    println!(
        "threshold {:.3}, chosen on {} for precision >= {}: {}",
        model.threshold(),
        count(p.held_out_episodes as u64, "held-out episode"),
        config.classifier.min_precision,
        describe(&p.held_out.counts)
    );
    model.save(&settings.out)?;
    // The run's config beside it: what produced it, and what `eval` records with by default.
    let config_path = settings.out.join(CONFIG_FILE);
    std::fs::write(&config_path, config.to_toml())
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    println!("-> {}", settings.out.display());
    Ok(())
}

pub fn eval(settings: &ClassifierEvalSettings) -> anyhow::Result<()> {
    let model = SuccessClassifier::load(&settings.model)?;
    let episodes = if settings.recordings.is_empty() {
        let mut config = settings.config.clone();
        if config.task != model.provenance.task {
            bail!(
                "{} judges {}; the config given is {}'s",
                settings.model.display(),
                model.provenance.task,
                config.task
            );
        }
        config.seed = crate::rollout::derive_seed(config.seed, EVAL_STREAM);
        simulated(&config, &settings.model, "eval", settings.episodes, settings.rollouts)?
    } else {
        read_all(&settings.recordings)?
    };
    let samples = classifier::samples(&episodes)?;
    let consecutive_calls = settings.config.classifier.consecutive_calls;
    let evaluation = model.evaluate(&samples, consecutive_calls)?;
    println!(
        "{} on {} ({}), threshold {:.3}: {}",
        model.provenance.task,
        count(episodes.len() as u64, "episode"),
        count(samples.len() as u64, "labelled frame pair"),
        model.threshold(),
        describe(&evaluation.frames)
    );
    println!(
        "each frame as the reward calls it ({} in a row): {}",
        count(consecutive_calls, "frame"),
        describe(&evaluation.as_called)
    );
    println!("{}", evaluation.first_calls.describe());
    Ok(())
}

/// The encoder `[classifier].features` names: the pixel policy's pretrained keypoints (from
/// the cache, pretrained into it the first time), or components fitted while training.
fn encoder_choice(config: &Config) -> anyhow::Result<classifier::EncoderChoice> {
    let vision = &config.vision;
    Ok(match config.classifier.features {
        PolicyFeatures::Components => classifier::EncoderChoice::Components {
            backbone: vision.policy_backbone(),
            cameras: vision.cameras.clone(),
            image_size_px: vision.image_size_px,
        },
        PolicyFeatures::Keypoints => {
            let stop = crate::util::interrupt::flag();
            let should_stop = || stop.load(Ordering::SeqCst);
            let pretrained = pretrain::cached_or_pretrain(
                vision,
                &burn::tensor::Device::flex(),
                &mut |task, vision, seed| demos::film(task, vision, seed, &should_stop),
                &mut |line| println!("{line}"),
                &should_stop,
            )?;
            classifier::EncoderChoice::Made(Box::new(PixelEncoder::from_pretrained(&pretrained)?))
        }
    })
}

/// Precision and recall with the counts behind them.
fn describe(counts: &Counts) -> String {
    let share = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
    format!(
        "precision {} recall {} ({} true and {} false successes, {} missed, {} true non-successes)",
        share(counts.precision()),
        share(counts.recall()),
        counts.true_positives,
        counts.false_positives,
        counts.false_negatives,
        counts.true_negatives
    )
}

/// In simulation with both cameras, labelled by the task's rule: `demos` expert demonstrations
/// (`<dir>/<name>-episodes.mcap`) and `rollouts` rollouts of a random policy alone
/// (`<dir>/<name>-rollouts.mcap`), each held `classifier.hold_steps_after_success`
/// steps past its first success; interleaved in proportion, so the held-out last episodes
/// hold both kinds.
fn simulated(
    config: &Config,
    dir: &Path,
    name: &str,
    demos: usize,
    rollouts: usize,
) -> anyhow::Result<Vec<Episode>> {
    let mut config = config.clone();
    config.vision.observations = ObservationMode::Pixels;
    let stop = crate::util::interrupt::flag();
    let should_stop = || stop.load(Ordering::SeqCst);
    println!(
        "recording {} and {} of {} with the cameras",
        count(demos as u64, "demonstration"),
        count(rollouts as u64, "random-policy rollout"),
        config.task
    );
    let hold = config.classifier.hold_steps_after_success;
    let interrupted = |recorded: &demos::Demonstrations, path: &Path| Interrupted {
        saved: format!(
            "{} saved to {}",
            count(recorded.episodes.len() as u64, "episode"),
            path.display()
        ),
    };
    let path = dir.join(format!("{name}-episodes.mcap"));
    let (env, operator) = crate::world::make_supervised(&config, Mode::Demonstrate)?;
    let demonstrations = demos::record_in(
        &config,
        Box::new(HeldPastSuccess::new(env, hold)),
        operator,
        &path,
        true,
        demos,
        config.demo.max_attempts.max(demos),
        &mut |_, _, _| {},
        &should_stop,
    )?;
    if demonstrations.interrupted {
        return Err(interrupted(&demonstrations, &path).into());
    }
    let path = dir.join(format!("{name}-rollouts.mcap"));
    let (env, _) = crate::world::make_env(&config)?;
    let random = demos::record_rollouts(
        &config,
        Box::new(HeldPastSuccess::new(env, hold)),
        &path,
        true,
        rollouts,
        &should_stop,
    )?;
    if random.interrupted {
        return Err(interrupted(&random, &path).into());
    }
    Ok(interleaved(demonstrations.episodes, random.episodes))
}

/// `a` and `b` merged in proportion, each in its order: the i-th of n at (i + 1/2) / n.
fn interleaved<T>(a: Vec<T>, b: Vec<T>) -> Vec<T> {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let mut keyed: Vec<(f64, T)> = a
        .into_iter()
        .enumerate()
        .map(|(i, x)| ((i as f64 + 0.5) / na, x))
        .chain(b.into_iter().enumerate().map(|(i, x)| ((i as f64 + 0.5) / nb, x)))
        .collect();
    // Stable: at equal keys `a`'s comes first.
    keyed.sort_by(|x, y| x.0.total_cmp(&y.0));
    keyed.into_iter().map(|(_, x)| x).collect()
}

/// Every episode of `paths`, with their frames.
fn read_all(paths: &[PathBuf]) -> anyhow::Result<Vec<Episode>> {
    let mut episodes = Vec::new();
    for path in paths {
        episodes.extend(recording::read_with_every_frame(path, false)?.episodes);
    }
    Ok(episodes)
}

#[cfg(test)]
mod tests {
    use super::interleaved;

    #[test]
    fn two_kinds_are_merged_in_proportion_each_in_order() {
        assert_eq!(
            interleaved(vec!["d0", "d1", "d2", "d3"], vec!["r0", "r1"]),
            ["d0", "r0", "d1", "d2", "r1", "d3"]
        );
        assert_eq!(interleaved(vec![1, 2], Vec::new()), [1, 2]);
        assert_eq!(interleaved(Vec::new(), vec![1]), [1]);
    }
}
