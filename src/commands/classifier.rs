//! `pact classifier train` and `pact classifier eval`: a success classifier from labelled
//! episodes with both cameras' frames, and its precision and recall on others.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, bail};

use super::{Interrupted, count};
use crate::classifier::threshold::Counts;
use crate::classifier::{self, SuccessClassifier};
use crate::config::Config;
use crate::recording::{self, Episode};
use crate::training::demos;
use crate::vision::ObservationMode;

#[derive(Debug, Clone)]
pub struct ClassifierTrainSettings {
    pub config: Config,
    /// Labelled recordings with frames; none: demonstrations recorded in simulation into
    /// `out/episodes.mcap`.
    pub recordings: Vec<PathBuf>,
    pub out: PathBuf,
    pub overwrite: bool,
}

#[derive(Debug, Clone)]
pub struct ClassifierEvalSettings {
    pub config: Config,
    /// The classifier's directory.
    pub model: PathBuf,
    /// Labelled recordings; none: `episodes` fresh demonstrations recorded in simulation (into
    /// `model/eval-episodes.mcap`, replaced each time), on seeds training never drew.
    pub recordings: Vec<PathBuf>,
    pub episodes: usize,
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
    let episodes = if settings.recordings.is_empty() {
        let path = settings.out.join("episodes.mcap");
        simulated(config, &path, config.classifier.episodes)?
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
        classifier::EncoderChoice {
            backbone: config.vision.policy_backbone(),
            cameras: config.vision.cameras.clone(),
            image_size_px: config.vision.image_size_px,
        },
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
        simulated(&config, &settings.model.join("eval-episodes.mcap"), settings.episodes)?
    } else {
        read_all(&settings.recordings)?
    };
    let samples = classifier::samples(&episodes)?;
    let counts = model.evaluate(&samples)?;
    println!(
        "{} on {} ({}), threshold {:.3}: {}",
        model.provenance.task,
        count(episodes.len() as u64, "episode"),
        count(samples.len() as u64, "labelled frame pair"),
        model.threshold(),
        describe(&counts)
    );
    Ok(())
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

/// `episodes` expert demonstrations of the config's task in simulation with both cameras,
/// labelled by the task's rule (kept in `path`).
fn simulated(config: &Config, path: &Path, episodes: usize) -> anyhow::Result<Vec<Episode>> {
    let mut config = config.clone();
    config.vision.observations = ObservationMode::Pixels;
    let stop = crate::util::interrupt::flag();
    println!(
        "recording {} of {} with the cameras",
        count(episodes as u64, "demonstration"),
        config.task
    );
    let recorded = demos::record(
        &config,
        path,
        true,
        episodes,
        config.demo.max_attempts.max(episodes),
        &mut |_, _, _| {},
        &|| stop.load(Ordering::SeqCst),
    )?;
    if recorded.interrupted {
        return Err(Interrupted {
            saved: format!(
                "{} saved to {}",
                count(recorded.episodes.len() as u64, "episode"),
                path.display()
            ),
        }
        .into());
    }
    Ok(recorded.episodes)
}

/// Every episode of `paths`, with their frames.
fn read_all(paths: &[PathBuf]) -> anyhow::Result<Vec<Episode>> {
    let mut episodes = Vec::new();
    for path in paths {
        episodes.extend(recording::read_with_every_frame(path, false)?.episodes);
    }
    Ok(episodes)
}
