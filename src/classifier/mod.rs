//! A success classifier, as HIL-SERL trains one for a real arm's reward: whether the task is
//! done, from both cameras' frames. The frames go through a frozen encoder (by default
//! ResNet-10's map projected on principal components fitted on the training frames, as a pixel
//! policy's `components` features; or the pixel policy's pretrained keypoints); a linear head
//! on the standardised features gives the logit. It is trained with a class-balanced logistic
//! loss and an L2 penalty, the successes augmented with shifted copies (a camera that moved a
//! little), and its decision threshold is chosen on held-out episodes for precision
//! ([`threshold`]).
//!
//! Labels come from the episodes: the frames after a step that ended in success show a
//! success, all others do not. In simulation that is the task's rule, each episode held for
//! `hold_steps_after_success` steps past its first success ([`hold`]) so the finished state is
//! seen from many frames; in a recording made on the arm, the person's mark.

pub mod agreement;
pub mod env;
pub mod first_call;
pub mod hold;
pub mod threshold;

use std::path::{Path, PathBuf};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraName, convert};
use crate::env::{Frames, TaskName};
use crate::recording::Episode;
use crate::vision::PolicyFeatures;
use crate::vision::observation::{BackboneSource, PixelEncoder, PixelError};
use threshold::{Chosen, Counts};

/// A classifier against the task's rule on labelled episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Each frame's score at the threshold against the rule's label.
    pub frames: Counts,
    /// Each frame as the reward decides it (`consecutive_calls` in a row,
    /// [`first_call::as_called`]) against the rule's label.
    pub as_called: Counts,
    /// Where each episode's first call fell against the rule's first success.
    pub first_calls: first_call::FirstCalls,
}

/// `[classifier]`: how `pact classifier train` fits a success classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierConfig {
    /// What the head reads of each camera's frame: the pixel policy's pretrained keypoints
    /// (`vision.keypoints`, from the encoder cache), or `components` principal components of
    /// the ResNet-10 map fitted on the training frames.
    pub features: PolicyFeatures,
    /// Principal components of each camera's ResNet-10 map (`features = "components"`).
    pub components: usize,
    /// Shifted copies of each success's frames the head also trains on.
    pub positive_copies: usize,
    /// The largest shift of a copy, px (each direction, drawn uniformly).
    pub shift_px: u32,
    /// The share of episodes held out to choose the threshold on (the last ones).
    pub holdout_fraction: f64,
    /// The precision the threshold must reach on the held-out episodes.
    pub min_precision: f64,
    /// Full-batch gradient steps of the head.
    pub train_steps: usize,
    pub learning_rate: f64,
    /// L2 penalty on the head's weights.
    pub l2: f64,
    /// Demonstrations `pact classifier train` records in simulation when given no recordings.
    pub episodes: usize,
    /// Rollouts of a random policy alone (no operator) `pact classifier train` records in
    /// simulation beside the demonstrations: the states a learning policy visits.
    pub rollouts: usize,
    /// In simulation, the steps each recorded episode goes on for after its first success, the
    /// expert still acting and every step labelled by the task's rule (0: each ends there).
    pub hold_steps_after_success: usize,
    /// Consecutive frames at or above the threshold that make a success when the classifier
    /// is the reward (a classifier file without it decided on single frames).
    #[serde(default = "single_call")]
    pub consecutive_calls: usize,
    /// A classifier's directory (`--reward-classifier`): its judgement of the frames after
    /// each step is the reward and the episode's success in every env a run makes (demos,
    /// training, evaluation), the env's own judge logged beside it; unset, the env judges.
    #[serde(default)]
    pub reward_model: Option<PathBuf>,
}

fn single_call() -> usize {
    1
}

impl Default for ClassifierConfig {
    /// `[classifier]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "classifier")
    }
}

impl ClassifierConfig {
    /// The section's rules; the error names the field.
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        use crate::util::validate::{at_least_one, in_open_closed};
        at_least_one("classifier.components", self.components)?;
        at_least_one("classifier.train_steps", self.train_steps)?;
        at_least_one("classifier.episodes", self.episodes)?;
        if self.rollouts > 100_000 {
            return Err(("classifier.rollouts", "must be at most 100000".into()));
        }
        if self.hold_steps_after_success > 1000 {
            return Err(("classifier.hold_steps_after_success", "must be at most 1000".into()));
        }
        if !(1..=100).contains(&self.consecutive_calls) {
            return Err(("classifier.consecutive_calls", "must be in 1..=100".into()));
        }
        if self.positive_copies > 64 {
            return Err(("classifier.positive_copies", "must be at most 64".into()));
        }
        if self.shift_px > 16 {
            return Err(("classifier.shift_px", "must be at most 16".into()));
        }
        if !(self.holdout_fraction > 0.0 && self.holdout_fraction < 1.0) {
            return Err(("classifier.holdout_fraction", "must be in (0, 1)".into()));
        }
        in_open_closed("classifier.min_precision", self.min_precision, 1.0)?;
        in_open_closed("classifier.learning_rate", self.learning_rate, 100.0)?;
        if !(self.l2 >= 0.0 && self.l2 <= 10.0) {
            return Err(("classifier.l2", "must be in [0, 10]".into()));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ClassifierError {
    #[error(
        "episode {episode} has no camera frames: a success classifier learns from recordings made with the cameras (--obs pixels)"
    )]
    NoFrames { episode: u64 },
    #[error(
        "{what} hold no success to learn from ({episodes} episodes): record successful episodes (a demonstration, or a success marked on the arm)"
    )]
    NoSuccess { what: &'static str, episodes: usize },
    #[error(
        "a success classifier needs at least 2 episodes (one to train on, one to hold out), got {0}"
    )]
    TooFewEpisodes(usize),
    #[error(
        "no threshold reaches precision {min_precision} on the {episodes} held-out episodes (their {positives} successes, {negatives} other frames); record more episodes or lower classifier.min_precision"
    )]
    NoThreshold { min_precision: f64, episodes: usize, positives: usize, negatives: usize },
    #[error("the classifier's frames: {0}")]
    Encoder(PixelError),
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
}

/// One labelled moment: both cameras' frames and whether they show the task done.
#[derive(Debug, Clone)]
pub struct Sample {
    pub frames: Frames,
    pub success: bool,
    /// The episode it came from (the split into training and held-out goes by episode).
    pub episode: usize,
}

/// The labelled frames of `episodes`, their episodes numbered in order: each step's frames,
/// labelled by whether the step before them ended in success (the first step's: not), and an
/// episode's final frames labelled by its last step. A step ends in success where its reward
/// is positive: the task's rule in simulation (every step of a hold past the first success,
/// [`hold`]), the person's mark on the arm. Final frames that were not kept (an episode that
/// crossed the actor link) give no sample.
pub fn samples(episodes: &[Episode]) -> Result<Vec<Sample>, ClassifierError> {
    let mut out = Vec::new();
    for (index, episode) in episodes.iter().enumerate() {
        let mut shows_success = false;
        for step in &episode.steps {
            if step.frames.is_empty() {
                return Err(ClassifierError::NoFrames { episode: episode.summary.episode });
            }
            out.push(Sample {
                frames: step.frames.clone(),
                success: shows_success,
                episode: index,
            });
            shows_success = step.reward > 0.0;
        }
        if let Some(last) = episode.steps.last() {
            let after_kept = !std::sync::Arc::ptr_eq(&last.next_frames, &last.frames)
                && !last.next_frames.is_empty();
            if after_kept {
                out.push(Sample {
                    frames: last.next_frames.clone(),
                    success: shows_success,
                    episode: index,
                });
            }
        }
    }
    Ok(out)
}

/// The linear head over standardised features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Head {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub weights: Vec<f64>,
    pub bias: f64,
}

impl Head {
    /// The probability of success for `features`.
    pub fn probability(&self, features: &[f32]) -> f64 {
        let logit = self.bias
            + features
                .iter()
                .zip(&self.mean)
                .zip(&self.std)
                .zip(&self.weights)
                .map(|(((x, m), s), w)| w * (*x as f64 - m) / s)
                .sum::<f64>();
        sigmoid(logit)
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Logistic regression by full-batch gradient descent on standardised features, each class
/// weighted to half the loss (successes are rare), with an L2 penalty on the weights.
pub fn fit_head(
    features: &[Vec<f32>],
    labels: &[bool],
    steps: usize,
    learning_rate: f64,
    l2: f64,
) -> Head {
    let n = features.len();
    let dim = features.first().map_or(0, Vec::len);
    let mut mean = vec![0.0; dim];
    for x in features {
        for (m, v) in mean.iter_mut().zip(x) {
            *m += *v as f64 / n as f64;
        }
    }
    let mut std = vec![0.0; dim];
    for x in features {
        for ((s, v), m) in std.iter_mut().zip(x).zip(&mean) {
            *s += (*v as f64 - m).powi(2) / n as f64;
        }
    }
    // A constant feature carries nothing; 1 keeps it at zero rather than dividing by zero.
    let std: Vec<f64> = std.into_iter().map(|v| if v > 1e-12 { v.sqrt() } else { 1.0 }).collect();
    let standardised: Vec<Vec<f64>> = features
        .iter()
        .map(|x| x.iter().zip(&mean).zip(&std).map(|((v, m), s)| (*v as f64 - m) / s).collect())
        .collect();
    let positives = labels.iter().filter(|l| **l).count().max(1);
    let negatives = (n - labels.iter().filter(|l| **l).count()).max(1);
    let weight = |label: bool| if label { 0.5 / positives as f64 } else { 0.5 / negatives as f64 };
    let (mut weights, mut bias) = (vec![0.0; dim], 0.0);
    let mut gradient = vec![0.0; dim];
    for _ in 0..steps {
        gradient.iter_mut().for_each(|g| *g = 0.0);
        let mut gradient_bias = 0.0;
        for (x, &label) in standardised.iter().zip(labels) {
            let logit = bias + x.iter().zip(&weights).map(|(v, w)| v * w).sum::<f64>();
            let error = weight(label) * (sigmoid(logit) - f64::from(u8::from(label)));
            gradient_bias += error;
            for (g, v) in gradient.iter_mut().zip(x) {
                *g += error * v;
            }
        }
        for (w, g) in weights.iter_mut().zip(&gradient) {
            *w -= learning_rate * (g + l2 * *w);
        }
        bias -= learning_rate * gradient_bias;
    }
    Head { mean, std, weights, bias }
}

/// The frozen encoder a classifier reads frames through.
#[derive(Debug, Clone)]
pub enum EncoderChoice {
    /// Principal components of the backbone's map, fitted on the training frames.
    Components { backbone: BackboneSource, cameras: Vec<CameraName>, image_size_px: u32 },
    /// An encoder made beforehand (the pretrained keypoints), used as it is.
    Made(Box<PixelEncoder>),
}

/// What a classifier was made from and how it scored where its threshold was chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub pact_version: String,
    pub task: TaskName,
    /// The recordings it learned from (none: episodes recorded in simulation).
    pub recordings: Vec<PathBuf>,
    pub config: ClassifierConfig,
    pub training_episodes: usize,
    pub held_out_episodes: usize,
    /// Training frames, the shifted copies of successes included.
    pub training_positives: usize,
    pub training_negatives: usize,
    /// The threshold and its counts on the held-out episodes.
    pub held_out: Chosen,
}

/// The file a classifier's head, threshold and provenance are saved in, in its directory
/// (beside the encoder's [`crate::vision::observation::ENCODER_FILE`]).
pub const CLASSIFIER_FILE: &str = "classifier.json";

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Saved {
    head: Head,
    provenance: Provenance,
}

/// A trained success classifier: encoder, head and threshold.
pub struct SuccessClassifier {
    encoder: PixelEncoder,
    head: Head,
    pub provenance: Provenance,
}

/// The training set's frames: each sample, and for a success its shifted copies.
fn augmented(samples: &[&Sample], config: &ClassifierConfig, seed: u64) -> Vec<(Frames, bool)> {
    let mut rng = StdRng::seed_from_u64(seed);
    let shift = config.shift_px as i32;
    let mut out = Vec::new();
    for sample in samples {
        out.push((sample.frames.clone(), sample.success));
        if !sample.success {
            continue;
        }
        for _ in 0..config.positive_copies {
            let (dx, dy) = (rng.random_range(-shift..=shift), rng.random_range(-shift..=shift));
            let copy: Frames =
                sample.frames.iter().map(|(c, f)| (*c, convert::shift(f, dx, dy))).collect();
            out.push((copy, true));
        }
    }
    out
}

impl SuccessClassifier {
    /// Fits the encoder's projections and the head on all episodes but the last
    /// `holdout_fraction` of them, and chooses the threshold on those.
    pub fn train(
        samples: &[Sample],
        task: TaskName,
        recordings: Vec<PathBuf>,
        config: &ClassifierConfig,
        encoder: EncoderChoice,
        seed: u64,
    ) -> Result<Self, ClassifierError> {
        let episodes = samples.iter().map(|s| s.episode + 1).max().unwrap_or(0);
        if episodes < 2 {
            return Err(ClassifierError::TooFewEpisodes(episodes));
        }
        let held_out =
            ((episodes as f64 * config.holdout_fraction).round() as usize).clamp(1, episodes - 1);
        let first_held_out = episodes - held_out;
        let (train, test): (Vec<&Sample>, Vec<&Sample>) =
            samples.iter().partition(|s| s.episode < first_held_out);
        for (what, part, count) in [
            ("the training episodes", &train, first_held_out),
            ("the held-out episodes", &test, held_out),
        ] {
            if !part.iter().any(|s| s.success) {
                return Err(ClassifierError::NoSuccess { what, episodes: count });
            }
        }
        let training = augmented(&train, config, seed);
        let encoder = match encoder {
            EncoderChoice::Components { backbone, cameras, image_size_px } => {
                let unaugmented: Vec<&Frames> = train.iter().map(|s| &s.frames).collect();
                PixelEncoder::fit_frames(
                    backbone,
                    &cameras,
                    image_size_px,
                    config.components,
                    &unaugmented,
                )
                .map_err(ClassifierError::Encoder)?
            }
            EncoderChoice::Made(encoder) => *encoder,
        };
        let frames: Vec<&Frames> = training.iter().map(|(f, _)| f).collect();
        let features = encoder.encode_many(&frames).map_err(ClassifierError::Encoder)?;
        let labels: Vec<bool> = training.iter().map(|(_, l)| *l).collect();
        let head =
            fit_head(&features, &labels, config.train_steps, config.learning_rate, config.l2);
        let mut classifier = Self {
            encoder,
            head,
            provenance: Provenance {
                pact_version: env!("CARGO_PKG_VERSION").into(),
                task,
                recordings,
                config: config.clone(),
                training_episodes: first_held_out,
                held_out_episodes: held_out,
                training_positives: labels.iter().filter(|l| **l).count(),
                training_negatives: labels.iter().filter(|l| !**l).count(),
                held_out: Chosen { threshold: 0.5, counts: Counts::default() },
            },
        };
        let scores = classifier.scores(&test)?;
        let chosen = threshold::choose(&scores, config.min_precision).ok_or_else(|| {
            ClassifierError::NoThreshold {
                min_precision: config.min_precision,
                episodes: held_out,
                positives: scores.iter().filter(|(_, p)| *p).count(),
                negatives: scores.iter().filter(|(_, p)| !*p).count(),
            }
        })?;
        classifier.provenance.held_out = chosen;
        Ok(classifier)
    }

    /// Each sample's probability of success, with its label.
    pub fn scores(&self, samples: &[&Sample]) -> Result<Vec<(f64, bool)>, ClassifierError> {
        let frames: Vec<&Frames> = samples.iter().map(|s| &s.frames).collect();
        let features = self.encoder.encode_many(&frames).map_err(ClassifierError::Encoder)?;
        Ok(features
            .iter()
            .zip(samples)
            .map(|(x, s)| (self.head.probability(x), s.success))
            .collect())
    }

    /// The probability that `frames` show the task done.
    pub fn probability(&self, frames: &Frames) -> Result<f64, ClassifierError> {
        let features = self.encoder.encode(frames).map_err(ClassifierError::Encoder)?;
        Ok(self.head.probability(&features))
    }

    /// Whether `frames` show the task done: the probability at or above the threshold.
    pub fn is_success(&self, frames: &Frames) -> Result<bool, ClassifierError> {
        Ok(self.probability(frames)? >= self.threshold())
    }

    pub fn threshold(&self) -> f64 {
        self.provenance.held_out.threshold
    }

    /// On `samples` at the chosen threshold: the frame counts, and where its first call (of
    /// `consecutive_calls` frames in a row) would end each of their episodes against their
    /// labels.
    pub fn evaluate(
        &self,
        samples: &[Sample],
        consecutive_calls: usize,
    ) -> Result<Evaluation, ClassifierError> {
        let refs: Vec<&Sample> = samples.iter().collect();
        let scores = self.scores(&refs)?;
        let scored: Vec<(f64, bool, usize)> = scores
            .iter()
            .zip(samples)
            .map(|(&(score, label), sample)| (score, label, sample.episode))
            .collect();
        let threshold = self.threshold();
        Ok(Evaluation {
            frames: Counts::at(&scores, threshold),
            as_called: Counts::of_calls(&first_call::as_called(
                &scored,
                threshold,
                consecutive_calls,
            )),
            first_calls: first_call::FirstCalls::of_samples(&scored, threshold, consecutive_calls),
        })
    }

    /// The cameras and frame size it reads.
    pub fn cameras(&self) -> &[CameraName] {
        &self.encoder.spec.cameras
    }

    pub fn image_size_px(&self) -> u32 {
        self.encoder.spec.image_size_px
    }

    /// Writes the encoder and `classifier.json` into `dir` (created), each whole or not at all.
    pub fn save(&self, dir: &Path) -> Result<(), ClassifierError> {
        let file_error = |path: &Path, e: std::io::Error| ClassifierError::File {
            path: path.to_path_buf(),
            detail: format!("cannot write: {e}"),
        };
        std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
        self.encoder
            .save(&dir.join(crate::vision::observation::ENCODER_FILE))
            .map_err(ClassifierError::Encoder)?;
        let path = dir.join(CLASSIFIER_FILE);
        let saved = Saved { head: self.head.clone(), provenance: self.provenance.clone() };
        let text = serde_json::to_string_pretty(&saved).expect("a classifier serialises");
        let partial = path.with_extension("json.partial");
        std::fs::write(&partial, text).map_err(|e| file_error(&path, e))?;
        std::fs::rename(&partial, &path).map_err(|e| file_error(&path, e))
    }

    /// Reads a classifier `save` wrote, checking that its head fits its encoder and that its
    /// numbers are finite.
    pub fn load(dir: &Path) -> Result<Self, ClassifierError> {
        let path = dir.join(CLASSIFIER_FILE);
        let bad = |detail: String| ClassifierError::File { path: path.clone(), detail };
        let bytes = crate::util::bounded::read(&path, MAX_CLASSIFIER_BYTES)
            .map_err(|e| bad(format!("cannot read: {e}")))?;
        let saved: Saved =
            serde_json::from_slice(&bytes).map_err(|e| bad(format!("not a classifier: {e}")))?;
        let encoder = PixelEncoder::load(&dir.join(crate::vision::observation::ENCODER_FILE))
            .map_err(ClassifierError::Encoder)?;
        let head = &saved.head;
        let dim = encoder.feature_dim();
        if [head.mean.len(), head.std.len(), head.weights.len()] != [dim; 3] {
            return Err(bad(format!(
                "its head reads {} features, its encoder gives {dim}",
                head.weights.len()
            )));
        }
        let numbers = head.mean.iter().chain(&head.std).chain(&head.weights).chain([&head.bias]);
        if numbers.into_iter().any(|v| !v.is_finite()) || head.std.iter().any(|s| *s <= 0.0) {
            return Err(bad("its head holds a non-finite number or a non-positive scale".into()));
        }
        let threshold = saved.provenance.held_out.threshold;
        if !(0.0..=1.0).contains(&threshold) {
            return Err(bad(format!("its threshold {threshold} is not a probability")));
        }
        Ok(Self { encoder, head: saved.head, provenance: saved.provenance })
    }
}

/// The largest `classifier.json` read (a head over the largest encoder is well under it).
const MAX_CLASSIFIER_BYTES: u64 = 64 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    /// Two features, successes where the first is high: the head separates them and ranks
    /// every success above every failure; a constant feature gets no weight.
    #[test]
    fn the_head_learns_a_separable_rule_and_ignores_a_constant() {
        let mut features = Vec::new();
        let mut labels = Vec::new();
        for i in 0..40 {
            let x = i as f32 / 40.0;
            features.push(vec![x, 0.3, (i % 7) as f32]);
            labels.push(x > 0.8);
        }
        let head = fit_head(&features, &labels, 300, 0.5, 0.0);
        assert_eq!(head.std[1], 1.0, "a constant feature keeps a unit scale");
        assert_eq!(head.weights[1], 0.0);
        assert!(head.weights[0] > 0.0);
        let scores: Vec<(f64, bool)> =
            features.iter().zip(&labels).map(|(x, l)| (head.probability(x), *l)).collect();
        let lowest_success = scores.iter().filter(|(_, l)| *l).map(|(s, _)| *s).fold(1.0, f64::min);
        let highest_failure =
            scores.iter().filter(|(_, l)| !*l).map(|(s, _)| *s).fold(0.0, f64::max);
        assert!(lowest_success > highest_failure, "{lowest_success} vs {highest_failure}");
        let chosen = threshold::choose(&scores, 0.97).unwrap();
        assert_eq!(chosen.counts.recall(), Some(1.0));
    }

    /// Frames of width `w` (1 x 1 px, one camera), to tell samples apart.
    fn frames(w: u32) -> Frames {
        let frame = crate::camera::Frame::new(w, 1, vec![0; 3 * w as usize]).unwrap();
        vec![(CameraName::Wrist, frame)].into()
    }

    /// Rewards 0, 1, 1, 0 (a hold past the first success, dropped at the end): each step's
    /// frames labelled by the step before them, the final frames by the last step.
    #[test]
    fn frames_are_labelled_by_the_step_that_led_to_them() {
        let steps: Vec<crate::recording::StepRecord> = [0.0, 1.0, 1.0, 0.0]
            .iter()
            .enumerate()
            .map(|(t, &reward)| crate::recording::StepRecord {
                reward,
                truncated: t == 3,
                frames: frames(t as u32 + 1),
                next_frames: frames(t as u32 + 2),
                ..crate::recording::StepRecord::still(0, t as u32, vec![0.0])
            })
            .collect();
        let summary = crate::recording::EpisodeSummary {
            episode: 0,
            seed: 0,
            mode: crate::recording::EpisodeMode::Demonstration,
            steps: 4,
            success: false,
            episode_return: 2.0,
            takeovers: 0,
            intervention_steps: 0,
            reset: serde_json::Value::Null,
            rule_success: None,
        };
        let episode = Episode { summary, steps };
        let labelled: Vec<(u32, bool)> = samples(std::slice::from_ref(&episode))
            .unwrap()
            .iter()
            .map(|s| (s.frames[0].1.width, s.success))
            .collect();
        assert_eq!(labelled, [(1, false), (2, false), (3, true), (4, true), (5, false)]);
        // Final frames not kept (the last step's own): no sample for them.
        let mut cut = episode;
        let last = cut.steps.last_mut().unwrap();
        last.next_frames = last.frames.clone();
        assert_eq!(samples(&[cut]).unwrap().len(), 4);
    }

    #[test]
    fn the_defaults_are_valid_and_bad_values_name_their_field() {
        let config = ClassifierConfig::default();
        assert_eq!(config.validate(), Ok(()));
        let bad = ClassifierConfig { holdout_fraction: 1.0, ..config.clone() };
        assert_eq!(bad.validate().unwrap_err().0, "classifier.holdout_fraction");
        let bad = ClassifierConfig { min_precision: f64::NAN, ..config };
        assert_eq!(bad.validate().unwrap_err().0, "classifier.min_precision");
    }
}
