//! The progress model f_psi (paper Eq. 2-3, appendix "Progress Model Training"): a scalar
//! p_t in [0, 1] per step of an episode, trained self-supervised on the demonstrations before
//! online RL.
//!
//! Input (Eq. 2), every part a residual against the episode's first step:
//! `o_t = [h(g_res(I_w,t - I_w,0)), h(g_res(I_s,t - I_s,0)), g_prop(q_t - q_0), g_task(x_t - x_0)]`
//! - the image slot: frozen-encoder features of the two cameras, projected by a learnable h;
//!   a pixel model's features come from its frozen ResNet-18, a state model has none;
//! - g_prop: linear, proprio q (7) to `proprio_embedding_dim` (64);
//! - g_task: linear, the simulation's task features x (for insertion: the peg's offset and
//!   yaw error to the hole) to `task_embedding_dim` (64); in place of images in simulation.
//!
//! Raw residuals are standardised (statistics of the training demos) before the encoders.
//! Head: Linear -> LayerNorm -> ReLU for each of `hidden_dims` (128, 64), Linear to 1, sigmoid.
//!
//! Loss (Eq. 3), averaged over trajectories:
//! `L = lambda_prog mean_t (f(o_t) - t/T)^2 + lambda_mc mean_{t in T_end} (f(o_t) - G_t)^2`,
//! with `G_t = sum_k gamma^k r_{t+k}` and T_end the last `ceil(terminal_fraction T)` steps.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::env::{PROPRIO_DIM, ROBOT_STATE_DIM, TaskName};
use crate::nn::Normalizer;
use crate::nn::linear;
use crate::nn::scalar;
use crate::pact::config::ProgressConfig;
use crate::recording::StepRecord;
use crate::vision::observation::BackboneSource;

/// Camera slots in the image part of o_t (wrist and side).
pub const CAMERAS: usize = 2;

/// Fit steps between checks for an interruption.
pub const STOP_CHECK_INTERVAL: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum ProgressError {
    #[error("no demonstration episodes to train the progress model on")]
    NoEpisodes,
    #[error("episode {episode}: {detail}")]
    Input { episode: u64, detail: String },
    #[error("progress model {path}: {detail}")]
    File { path: PathBuf, detail: String },
    #[error("the pixel progress model's encoder: {0}")]
    Encoder(String),
    #[error("interrupted at fit step {step} of the progress model; nothing was saved")]
    Interrupted { step: usize },
    #[error("progress model {path}: {detail}")]
    Mismatch { path: PathBuf, detail: String },
    #[error(
        "the progress model diverged at fit step {step}: its loss is {loss} (last finite: {last_finite}); nothing was saved. Lower pact.progress.learning_rate or check the demonstrations for absurd values"
    )]
    Diverged { step: usize, loss: f32, last_finite: f32 },
}

/// The raw (unstandardised) inputs of one episode, one row per step.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressInputs {
    pub steps: usize,
    /// Row-major [steps, input_dim]: image features, then q_t - q_0, then x_t - x_0.
    pub rows: Vec<f32>,
}

/// Sizes of the three input parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputDims {
    /// Per camera.
    pub image: usize,
    pub proprio: usize,
    pub task: usize,
}

impl InputDims {
    pub fn total(&self) -> usize {
        CAMERAS * self.image + self.proprio + self.task
    }
}

/// The model's inputs for an episode's steps (states s_0 .. s_{T-1}).
///
/// Image features are per step and camera, already residual (g_res(I_t - I_0)), as a pixel
/// model's encoder computes them. Without them `dims.image` must be 0.
pub fn episode_inputs(
    steps: &[StepRecord],
    image_features: Option<&[Vec<f32>]>,
    dims: InputDims,
) -> Result<ProgressInputs, ProgressError> {
    let Some(first) = steps.first() else {
        return Ok(ProgressInputs { steps: 0, rows: Vec::new() });
    };
    let episode = first.episode;
    let input_error = |detail: String| ProgressError::Input { episode, detail };
    if first.proprio.len() != dims.proprio {
        return Err(input_error(format!(
            "proprio has {} entries, the model expects {}",
            first.proprio.len(),
            dims.proprio
        )));
    }
    // A pixel model (dims.task 0) reads no task features, whatever the state holds.
    if dims.task > 0 && first.state.len() != ROBOT_STATE_DIM + dims.task {
        return Err(input_error(format!(
            "state has {} task features, the model expects {}",
            first.state.len().saturating_sub(ROBOT_STATE_DIM),
            dims.task
        )));
    }
    match (image_features, dims.image) {
        (None, 0) => {}
        (None, n) => {
            return Err(input_error(format!(
                "the model expects {n} image features per camera and none were given"
            )));
        }
        (Some(f), n) if f.len() != steps.len() || f.iter().any(|row| row.len() != CAMERAS * n) => {
            return Err(input_error(format!(
                "image features must be {} per step for each of {} steps",
                CAMERAS * n,
                steps.len()
            )));
        }
        (Some(_), _) => {}
    }
    let mut rows = Vec::with_capacity(steps.len() * dims.total());
    for (t, step) in steps.iter().enumerate() {
        if let Some(features) = image_features {
            rows.extend(&features[t]);
        }
        rows.extend(step.proprio.iter().zip(&first.proprio).map(|(q, q0)| q - q0));
        if dims.task > 0 {
            let task = &step.state[ROBOT_STATE_DIM..];
            rows.extend(task.iter().zip(&first.state[ROBOT_STATE_DIM..]).map(|(x, x0)| x - x0));
        }
    }
    if rows.iter().any(|v| !v.is_finite()) {
        return Err(input_error("non-finite progress input".into()));
    }
    Ok(ProgressInputs { steps: steps.len(), rows })
}

/// Both cameras' `g_res(I_t - I_0)` for every step of an episode (wrist then side, the
/// encoder's `output_channels` each): the pixel model's image slot. The steps must carry the
/// frames of both cameras (an env with cameras attached).
pub fn residual_features(
    steps: &[StepRecord],
    encoder: &crate::vision::inference::CpuResNet,
) -> Result<Vec<Vec<f32>>, ProgressError> {
    use crate::camera::CameraName;
    let Some(first) = steps.first() else { return Ok(Vec::new()) };
    fn frame_of(
        step: &StepRecord,
        camera: CameraName,
    ) -> Result<&crate::camera::Frame, ProgressError> {
        step.frames.iter().find(|(c, _)| *c == camera).map(|(_, f)| f).ok_or_else(|| {
            ProgressError::Input {
                episode: step.episode,
                detail: format!(
                    "step {} has no {} camera frame (record with cameras attached)",
                    step.step,
                    camera.as_str()
                ),
            }
        })
    }
    let cameras = [CameraName::Wrist, CameraName::Side];
    debug_assert_eq!(cameras.len(), CAMERAS);
    let mut rows: Vec<Vec<f32>> =
        steps.iter().map(|_| Vec::with_capacity(CAMERAS * encoder.output_channels())).collect();
    for camera in cameras {
        let frame_0 = frame_of(first, camera)?;
        let mut frames = Vec::with_capacity(steps.len());
        for step in steps {
            let frame = frame_of(step, camera)?;
            if frame.width != frame.height
                || (frame.width, frame.height) != (frame_0.width, frame_0.height)
            {
                return Err(ProgressError::Input {
                    episode: step.episode,
                    detail: format!("{} frames must be square and of one size", camera.as_str()),
                });
            }
            frames.push(frame.rgb.as_slice());
        }
        // One batched pass per camera over the whole episode.
        for (row, feature) in rows.iter_mut().zip(encoder.residual_features(
            &frames,
            &frame_0.rgb,
            frame_0.width as usize,
        )) {
            row.extend(feature);
        }
    }
    Ok(rows)
}

/// An episode's steps and, for a pixel model, their image features.
type EpisodeWithImages<'a> = (&'a [StepRecord], Option<&'a [Vec<f32>]>);

/// f_psi's network.
#[derive(Module, Debug)]
pub struct ProgressNet {
    /// h: the learnable projection of the frozen image features (absent while `image` = 0).
    image: Option<Linear>,
    /// g_prop
    proprio: Linear,
    /// g_task (absent when `task_embedding_dim` = 0)
    task: Option<Linear>,
    hidden: Vec<Linear>,
    norms: Vec<LayerNorm>,
    output: Linear,
    image_dim: usize,
    proprio_dim: usize,
    task_dim: usize,
}

impl ProgressNet {
    pub fn new(
        dims: InputDims,
        config: &ProgressConfig,
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        let image = (dims.image > 0)
            .then(|| linear(CAMERAS * dims.image, config.proprio_embedding_dim, rng, device));
        let proprio = linear(dims.proprio, config.proprio_embedding_dim, rng, device);
        let task = (dims.task > 0 && config.task_embedding_dim > 0)
            .then(|| linear(dims.task, config.task_embedding_dim, rng, device));
        let mut width = config.proprio_embedding_dim
            + if image.is_some() { config.proprio_embedding_dim } else { 0 }
            + if task.is_some() { config.task_embedding_dim } else { 0 };
        let (mut hidden, mut norms) = (Vec::new(), Vec::new());
        for &h in &config.hidden_dims {
            hidden.push(linear(width, h, rng, device));
            norms.push(LayerNormConfig::new(h).init(device));
            width = h;
        }
        let output = linear(width, 1, rng, device);
        Self {
            image,
            proprio,
            task,
            hidden,
            norms,
            output,
            image_dim: CAMERAS * dims.image,
            proprio_dim: dims.proprio,
            task_dim: dims.task,
        }
    }

    /// p = f_psi(o) for standardised input rows [n, input_dim]; returns [n, 1].
    pub fn forward(&self, input: Tensor<2>) -> Tensor<2> {
        let (image_dim, proprio_dim, task_dim) = (self.image_dim, self.proprio_dim, self.task_dim);
        let n = input.dims()[0];
        let mut parts = Vec::new();
        if let Some(h) = &self.image {
            parts.push(h.forward(input.clone().slice([0..n, 0..image_dim])));
        }
        parts.push(
            self.proprio.forward(input.clone().slice([0..n, image_dim..image_dim + proprio_dim])),
        );
        if let Some(g) = &self.task {
            let start = image_dim + proprio_dim;
            parts.push(g.forward(input.slice([0..n, start..start + task_dim])));
        }
        let mut x = Tensor::cat(parts, 1);
        for (layer, norm) in self.hidden.iter().zip(&self.norms) {
            x = relu(norm.forward(layer.forward(x)));
        }
        sigmoid(self.output.forward(x))
    }
}

/// What is saved beside the network (progress_model.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressMeta {
    pub pact_version: String,
    pub dims: InputDims,
    pub config: ProgressConfig,
    /// Standardisation of the raw input rows.
    pub input_normalizer: Normalizer,
    pub report: ProgressTrainReport,
    /// A pixel model's ResNet-18 (absent in state models, and in pixel models saved before it
    /// was recorded, whose encoder is the seeded one).
    #[serde(default)]
    pub image_backbone: Option<BackboneSource>,
    /// The task its demonstrations were of (absent in models saved before it was recorded).
    #[serde(default)]
    pub task: Option<TaskName>,
}

/// The trained model: network (inner device) plus what its inputs need.
#[derive(Debug, Clone)]
pub struct ProgressModel {
    pub net: ProgressNet,
    pub meta: ProgressMeta,
    pub device: Device,
    /// A pixel model's frozen ResNet-18 ([`image_encoder`]), which [`ProgressModel::predict`]
    /// runs over an episode's frames; None for a state model.
    pub image_encoder: Option<std::sync::Arc<crate::vision::inference::CpuResNet>>,
}

/// The pixel progress model's frozen ResNet-18 from `source`, channels-last.
fn image_encoder(
    source: &BackboneSource,
) -> Result<crate::vision::inference::CpuResNet, ProgressError> {
    source
        .build(crate::vision::resnet::ResNetConfig::RESNET18)
        .map_err(|e| ProgressError::Encoder(e.to_string()))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressTrainReport {
    pub episodes: usize,
    pub transitions: usize,
    pub steps: usize,
    pub initial_loss: f32,
    pub final_loss: f32,
    /// (step, loss) every `LOSS_LOG_INTERVAL` steps.
    pub loss_curve: Vec<(usize, f32)>,
}

const LOSS_LOG_INTERVAL: usize = 100;

/// Per-step regression targets of one trajectory of T steps with rewards r_t.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressTargets {
    /// p*_t = t / T
    pub labels: Vec<f32>,
    /// G_t = sum_k gamma^k r_{t+k}
    pub returns: Vec<f32>,
    /// Length of T_end (the last steps), ceil(terminal_fraction T), at least 1.
    pub terminal_steps: usize,
}

/// The targets of Eq. 3 for one trajectory.
pub fn progress_targets(rewards: &[f64], gamma: f64, terminal_fraction: f64) -> ProgressTargets {
    let t_len = rewards.len();
    let labels = (0..t_len).map(|t| t as f32 / t_len as f32).collect();
    let mut returns = vec![0.0f32; t_len];
    let mut g = 0.0f64;
    for t in (0..t_len).rev() {
        g = rewards[t] + gamma * g;
        returns[t] = g as f32;
    }
    let terminal_steps =
        ((terminal_fraction * t_len as f64).ceil() as usize).clamp(1.min(t_len), t_len);
    ProgressTargets { labels, returns, terminal_steps }
}

/// Per-row weights that make one weighted sum equal Eq. 3 averaged over `lengths.len()`
/// trajectories: (progress weight, MC weight) per row.
fn loss_weights(
    targets: &[ProgressTargets],
    progress_weight: f64,
    mc_weight: f64,
) -> (Vec<f32>, Vec<f32>) {
    let episodes = targets.len() as f64;
    let (mut w_prog, mut w_mc) = (Vec::new(), Vec::new());
    for tg in targets {
        let t_len = tg.labels.len();
        for t in 0..t_len {
            w_prog.push((progress_weight / (t_len as f64 * episodes)) as f32);
            let terminal = t >= t_len - tg.terminal_steps;
            w_mc.push(if terminal {
                (mc_weight / (tg.terminal_steps as f64 * episodes)) as f32
            } else {
                0.0
            });
        }
    }
    (w_prog, w_mc)
}

impl ProgressModel {
    /// Trains f_psi on successful demonstration episodes (full batch, Adam).
    pub fn train(
        episodes: &[&[StepRecord]],
        config: &ProgressConfig,
        gamma: f64,
        seed: u64,
        device: &Device,
    ) -> Result<Self, ProgressError> {
        Self::train_until(episodes, config, gamma, seed, device, &|| false)
    }

    /// [`ProgressModel::train`], checking `should_stop` every [`STOP_CHECK_INTERVAL`] fit
    /// steps (well under a second), so Ctrl-C ends a long fit promptly.
    pub fn train_until(
        episodes: &[&[StepRecord]],
        config: &ProgressConfig,
        gamma: f64,
        seed: u64,
        device: &Device,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<Self, ProgressError> {
        Self::fit(episodes, None, config, gamma, seed, device, should_stop)
    }

    /// The pixel model from the episodes' own frames (both cameras at every step): trained on
    /// their residual features through the ResNet-18 from `backbone` (`g_res(I_t - I_0)`,
    /// [`residual_features`]) and proprioception, no task features; the model keeps the
    /// encoder for [`ProgressModel::predict`], and its source in its description.
    pub fn train_on_frames(
        episodes: &[&[StepRecord]],
        backbone: &BackboneSource,
        config: &ProgressConfig,
        gamma: f64,
        seed: u64,
        device: &Device,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<Self, ProgressError> {
        let encoder = std::sync::Arc::new(image_encoder(backbone)?);
        let images: Vec<Vec<Vec<f32>>> =
            episodes.iter().map(|e| residual_features(e, &encoder)).collect::<Result<_, _>>()?;
        let mut model =
            Self::fit(episodes, Some(&images), config, gamma, seed, device, should_stop)?;
        model.image_encoder = Some(encoder);
        model.meta.image_backbone = Some(backbone.clone());
        Ok(model)
    }

    fn fit(
        episodes: &[&[StepRecord]],
        images: Option<&[Vec<Vec<f32>>]>,
        config: &ProgressConfig,
        gamma: f64,
        seed: u64,
        device: &Device,
        should_stop: &dyn Fn() -> bool,
    ) -> Result<Self, ProgressError> {
        if let Some(images) = images
            && images.len() != episodes.len()
        {
            return Err(ProgressError::Input {
                episode: 0,
                detail: format!(
                    "{} episodes but image features for {}",
                    episodes.len(),
                    images.len()
                ),
            });
        }
        let pairs: Vec<EpisodeWithImages> = episodes
            .iter()
            .enumerate()
            .filter(|(_, e)| !e.is_empty())
            .map(|(i, e)| (*e, images.map(|im| im[i].as_slice())))
            .collect();
        let episodes: Vec<&[StepRecord]> = pairs.iter().map(|(e, _)| *e).collect();
        let first = episodes.first().ok_or(ProgressError::NoEpisodes)?;
        let dims = match images {
            Some(_) => {
                let image = pairs[0].1.and_then(|f| f.first()).map_or(0, |row| row.len() / CAMERAS);
                InputDims { image, proprio: first[0].proprio.len(), task: 0 }
            }
            None => InputDims {
                image: 0,
                proprio: first[0].proprio.len(),
                task: first[0].state.len().saturating_sub(ROBOT_STATE_DIM),
            },
        };
        if dims.proprio != PROPRIO_DIM {
            return Err(ProgressError::Input {
                episode: first[0].episode,
                detail: format!("proprio must have {PROPRIO_DIM} entries"),
            });
        }
        let mut rows = Vec::new();
        let mut targets = Vec::new();
        for (steps, features) in &pairs {
            rows.extend(episode_inputs(steps, *features, dims)?.rows);
            let rewards: Vec<f64> = steps.iter().map(|s| s.reward).collect();
            targets.push(progress_targets(&rewards, gamma, config.terminal_fraction));
        }
        let n = rows.len() / dims.total();
        let input_normalizer = Normalizer::fit(rows.chunks(dims.total()), dims.total());
        for row in rows.chunks_mut(dims.total()) {
            input_normalizer.apply(row);
        }
        let (w_prog, w_mc) = loss_weights(&targets, config.progress_weight, config.mc_weight);
        let labels: Vec<f32> = targets.iter().flat_map(|t| t.labels.iter().copied()).collect();
        let returns: Vec<f32> = targets.iter().flat_map(|t| t.returns.iter().copied()).collect();

        let inner = device.clone().without_autodiff();
        let ad = inner.clone().autodiff();
        let column = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [n, 1]), &ad);
        let input = Tensor::<2>::from_data(TensorData::new(rows, [n, dims.total()]), &ad);
        let (labels, returns, w_prog, w_mc) =
            (column(labels), column(returns), column(w_prog), column(w_mc));
        let mut net = ProgressNet::new(dims, config, &mut StdRng::seed_from_u64(seed), &ad);
        let mut optimizer = AdamConfig::new().with_epsilon(1e-8).init();
        let (mut loss_curve, mut initial_loss, mut final_loss) = (Vec::new(), f32::NAN, f32::NAN);
        for step in 0..config.train_steps {
            if step % STOP_CHECK_INTERVAL == 0 && should_stop() {
                return Err(ProgressError::Interrupted { step });
            }
            let p = net.forward(input.clone());
            let loss = ((p.clone() - labels.clone()).powf_scalar(2.0) * w_prog.clone()).sum()
                + ((p - returns.clone()).powf_scalar(2.0) * w_mc.clone()).sum();
            let value = scalar(loss.clone().inner());
            if !value.is_finite() {
                return Err(ProgressError::Diverged { step, loss: value, last_finite: final_loss });
            }
            final_loss = value;
            if step == 0 {
                initial_loss = final_loss;
            }
            if step % LOSS_LOG_INTERVAL == 0 {
                loss_curve.push((step, final_loss));
            }
            let mut grads = loss.backward();
            let grads = GradientsParams::from_module(&mut grads, &net);
            net = optimizer.step(config.learning_rate, net, grads);
        }
        let report = ProgressTrainReport {
            episodes: episodes.len(),
            transitions: n,
            steps: config.train_steps,
            initial_loss,
            final_loss,
            loss_curve,
        };
        let meta = ProgressMeta {
            pact_version: env!("CARGO_PKG_VERSION").into(),
            dims,
            config: config.clone(),
            input_normalizer,
            report,
            image_backbone: None,
            task: None,
        };
        Ok(Self { net: net.valid(), meta, device: inner, image_encoder: None })
    }

    /// The Eq. 3 loss of this model on `episodes` (for held-out checks).
    pub fn loss(&self, episodes: &[&[StepRecord]], gamma: f64) -> Result<f32, ProgressError> {
        let c = &self.meta.config;
        let targets: Vec<ProgressTargets> = episodes
            .iter()
            .map(|steps| {
                progress_targets(
                    &steps.iter().map(|s| s.reward).collect::<Vec<_>>(),
                    gamma,
                    c.terminal_fraction,
                )
            })
            .collect();
        let (w_prog, w_mc) = loss_weights(&targets, c.progress_weight, c.mc_weight);
        let mut loss = 0.0f64;
        let mut row = 0;
        for (steps, tg) in episodes.iter().zip(&targets) {
            for (t, p) in self.predict(steps)?.into_iter().enumerate() {
                loss += w_prog[row] as f64 * (p - tg.labels[t]).powi(2) as f64
                    + w_mc[row] as f64 * (p - tg.returns[t]).powi(2) as f64;
                row += 1;
            }
        }
        Ok(loss as f32)
    }

    /// Whether the model reads camera features (a pixel model encodes every frame it is given).
    pub fn reads_images(&self) -> bool {
        self.image_encoder.is_some()
    }

    /// p_t for every step of an episode.
    pub fn predict(&self, steps: &[StepRecord]) -> Result<Vec<f32>, ProgressError> {
        if let Some(encoder) = &self.image_encoder {
            let images = residual_features(steps, encoder)?;
            return self.predict_with_images(steps, &images);
        }
        let inputs = episode_inputs(steps, None, self.meta.dims)?;
        self.predict_inputs(inputs)
    }

    /// p_t for every step of an episode, for a pixel model (`images[t]` as in training).
    pub fn predict_with_images(
        &self,
        steps: &[StepRecord],
        images: &[Vec<f32>],
    ) -> Result<Vec<f32>, ProgressError> {
        let inputs = episode_inputs(steps, Some(images), self.meta.dims)?;
        self.predict_inputs(inputs)
    }

    pub fn predict_inputs(&self, mut inputs: ProgressInputs) -> Result<Vec<f32>, ProgressError> {
        if inputs.steps == 0 {
            return Ok(Vec::new());
        }
        let dim = self.meta.dims.total();
        for row in inputs.rows.chunks_mut(dim) {
            self.meta.input_normalizer.apply(row);
        }
        let x =
            Tensor::<2>::from_data(TensorData::new(inputs.rows, [inputs.steps, dim]), &self.device);
        Ok(self.net.forward(x).into_data().try_to_vec::<f32>().expect("float progress"))
    }

    /// Writes `dir/progress_model.bpk` and `dir/progress_model.json`.
    /// Whether this model (loaded from `path`) can score `task`'s episodes as a run observing
    /// pixels (`pixels`) or task state sees them: a model of another task, or of the other
    /// observations, would localise segments on features that mean something else.
    pub fn check_fits(
        &self,
        path: &Path,
        task: TaskName,
        pixels: bool,
    ) -> Result<(), ProgressError> {
        let mismatch =
            |detail: String| ProgressError::Mismatch { path: path.to_path_buf(), detail };
        if let Some(trained) = self.meta.task
            && trained != task
        {
            return Err(mismatch(format!(
                "it was trained on `{trained}` demonstrations, this is `{task}`"
            )));
        }
        let pixel_model = self.meta.dims.image > 0;
        if pixel_model != pixels {
            let kind = |p: bool| if p { "camera frames" } else { "task state" };
            return Err(mismatch(format!(
                "it reads {}, this run observes {}",
                kind(pixel_model),
                kind(pixels)
            )));
        }
        Ok(())
    }

    pub fn save(&self, dir: &Path) -> Result<(), ProgressError> {
        let file_error = |path: &Path| {
            let path = path.to_path_buf();
            move |e: String| ProgressError::File { path, detail: e }
        };
        std::fs::create_dir_all(dir).map_err(|e| file_error(dir)(e.to_string()))?;
        let net_path = dir.join("progress_model.bpk");
        self.net.clone().save_file(&net_path).map_err(|e| file_error(&net_path)(e.to_string()))?;
        let meta_path = dir.join("progress_model.json");
        let text = serde_json::to_string_pretty(&self.meta).expect("meta serialises");
        std::fs::write(&meta_path, text).map_err(|e| file_error(&meta_path)(e.to_string()))
    }

    /// Whether `dir` holds a saved model.
    pub fn exists(dir: &Path) -> bool {
        dir.join("progress_model.json").is_file() && dir.join("progress_model.bpk").is_file()
    }

    /// Loads what [`ProgressModel::save`] wrote.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ProgressError> {
        let meta_path = dir.join("progress_model.json");
        let file_error =
            |path: &Path, detail: String| ProgressError::File { path: path.to_path_buf(), detail };
        let text = std::fs::read_to_string(&meta_path)
            .map_err(|e| file_error(&meta_path, format!("cannot read: {e}")))?;
        let mut value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            file_error(&meta_path, format!("not a progress model description: {e}"))
        })?;
        // Models saved before `image_feature_dim` went away carry it, at 0 (the only value
        // that worked); their inputs are what they were.
        if let Some(config) = value.get_mut("config").and_then(serde_json::Value::as_object_mut)
            && let Some(dim) = config.remove("image_feature_dim")
            && dim.as_u64() != Some(0)
        {
            return Err(file_error(
                &meta_path,
                format!("image_feature_dim is {dim}; only 0 was ever valid"),
            ));
        }
        let meta: ProgressMeta = serde_json::from_value(value).map_err(|e| {
            file_error(&meta_path, format!("not a progress model description: {e}"))
        })?;
        if meta.input_normalizer.mean.len() != meta.dims.total() {
            return Err(file_error(&meta_path, "normaliser and input sizes disagree".into()));
        }
        let inner = device.clone().without_autodiff();
        let net = ProgressNet::new(meta.dims, &meta.config, &mut StdRng::seed_from_u64(0), &inner);
        let net_path = dir.join("progress_model.bpk");
        let net = net
            .try_load_file(&net_path)
            .map_err(|e| file_error(&net_path, format!("cannot load ({e})")))?;
        let seeded = BackboneSource::Seeded { seed: crate::vision::PIXEL_ENCODER_SEED };
        let image_encoder = match meta.dims.image {
            0 => None,
            _ => Some(std::sync::Arc::new(image_encoder(
                meta.image_backbone.as_ref().unwrap_or(&seeded),
            )?)),
        };
        if let Some(encoder) = &image_encoder
            && encoder.output_channels() != meta.dims.image
        {
            return Err(file_error(
                &meta_path,
                format!(
                    "takes {} image features per camera, its ResNet-18 gives {}",
                    meta.dims.image,
                    encoder.output_channels()
                ),
            ));
        }
        Ok(Self { net, meta, device: inner, image_encoder })
    }
}

/// Spearman's rank correlation (average ranks for ties); 0 when either side is constant.
pub fn spearman(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 { 0.0 } else { cov / (va * vb).sqrt() }
}

fn ranks(values: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let average = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            ranks[order[k]] = average;
        }
        i = j + 1;
    }
    ranks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_match_hand_computation() {
        // T = 5, sparse terminal reward 1, gamma 0.5: G = [0.0625, 0.125, 0.25, 0.5, 1].
        let t = progress_targets(&[0.0, 0.0, 0.0, 0.0, 1.0], 0.5, 0.1);
        assert_eq!(t.labels, vec![0.0, 0.2, 0.4, 0.6, 0.8]);
        assert_eq!(t.returns, vec![0.0625, 0.125, 0.25, 0.5, 1.0]);
        // ceil(0.1 * 5) = 1.
        assert_eq!(t.terminal_steps, 1);
        // ceil(0.1 * 41) = 5; a failed episode has zero returns.
        let t = progress_targets(&[0.0; 41], 0.98, 0.1);
        assert_eq!(t.terminal_steps, 5);
        assert!(t.returns.iter().all(|g| *g == 0.0));
    }

    #[test]
    fn loss_weights_average_per_trajectory() {
        // Two trajectories of 2 and 4 steps, terminal 1 step each (fraction 0.25, ceil):
        // progress weights 1/(2*2), 1/(4*2); MC weights 0.1/(1*2) on each last step.
        let a = progress_targets(&[0.0, 1.0], 0.98, 0.25);
        let b = progress_targets(&[0.0, 0.0, 0.0, 1.0], 0.98, 0.25);
        let (w_prog, w_mc) = loss_weights(&[a, b], 1.0, 0.1);
        assert_eq!(w_prog, vec![0.25, 0.25, 0.125, 0.125, 0.125, 0.125]);
        assert_eq!(w_mc, vec![0.0, 0.05, 0.0, 0.0, 0.0, 0.05]);
    }

    fn step(t: u32, task: [f32; 3], q: f32) -> StepRecord {
        let mut state = vec![0.0; ROBOT_STATE_DIM];
        state.extend(task);
        StepRecord {
            proprio: vec![q; PROPRIO_DIM],
            next_proprio: vec![q; PROPRIO_DIM],
            ..StepRecord::still(4, t, state)
        }
    }

    /// A saved model says the task it was trained on; one of another task, or one reading
    /// the other observations, is refused by name.
    #[test]
    fn a_model_of_another_task_or_observation_is_refused() {
        let episode: Vec<StepRecord> =
            (0..6).map(|t| step(t, [t as f32 * 0.1, 0.0, 0.0], t as f32 * 0.05)).collect();
        let config = ProgressConfig { train_steps: 3, ..ProgressConfig::default() };
        let device = crate::nn::device::cpu();
        let mut model = ProgressModel::train(&[&episode], &config, 0.99, 0, &device).unwrap();
        let path = Path::new("runs/x/progress");
        // Saved before the task was recorded: taken for any task.
        assert!(model.check_fits(path, TaskName::Press, false).is_ok());
        model.meta.task = Some(TaskName::Insertion);
        assert!(model.check_fits(path, TaskName::Insertion, false).is_ok());
        assert_eq!(
            model.check_fits(path, TaskName::Press, false).unwrap_err().to_string(),
            "progress model runs/x/progress: it was trained on `insertion` demonstrations, this is `press`"
        );
        assert_eq!(
            model.check_fits(path, TaskName::Insertion, true).unwrap_err().to_string(),
            "progress model runs/x/progress: it reads task state, this run observes camera frames"
        );
        // The task survives a save and a load.
        let dir = tempfile::tempdir().unwrap();
        model.save(dir.path()).unwrap();
        let loaded = ProgressModel::load(dir.path(), &device).unwrap();
        assert_eq!(loaded.meta.task, Some(TaskName::Insertion));
    }

    /// A pixel model's rows are the image features and q_t - q_0 only: the task features in
    /// the state (the simulation's geometry) never reach it.
    #[test]
    fn pixel_inputs_carry_no_task_features() {
        let steps = [step(0, [100.0, 200.0, 300.0], 1.0), step(1, [101.0, 205.0, 309.0], 1.5)];
        let images = vec![vec![0.1, 0.2, 0.3, 0.4], vec![0.5, 0.6, 0.7, 0.8]];
        let dims = InputDims { image: 2, proprio: PROPRIO_DIM, task: 0 };
        let inputs = episode_inputs(&steps, Some(&images), dims).unwrap();
        assert_eq!(inputs.rows.len(), 2 * dims.total());
        assert_eq!(dims.total(), 4 + PROPRIO_DIM);
        let mut expected = vec![0.1, 0.2, 0.3, 0.4];
        expected.extend([0.0; PROPRIO_DIM]);
        expected.extend([0.5, 0.6, 0.7, 0.8]);
        expected.extend([0.5; PROPRIO_DIM]);
        assert_eq!(inputs.rows, expected);
        // The state model of the same episode reads x_t - x_0 = (1, 5, 9) after q.
        let state =
            episode_inputs(&steps, None, InputDims { image: 0, proprio: PROPRIO_DIM, task: 3 })
                .unwrap();
        assert_eq!(&state.rows[state.rows.len() - 3..], &[1.0, 5.0, 9.0]);
        // Frames are required for the image slot.
        let encoder = crate::vision::inference::CpuResNet::new(
            &crate::vision::resnet::ResNetConfig::new([1, 1, 1, 1], [4, 4, 4, 4])
                .init_seeded(0, &burn::tensor::Device::flex())
                .to_frozen(),
        );
        let err = residual_features(&steps, &encoder).unwrap_err().to_string();
        assert!(err.contains("no wrist camera frame"), "{err}");
    }

    #[test]
    fn a_missing_progress_encoder_weights_file_is_named_before_any_work() {
        let source = BackboneSource::Weights {
            path: "no/such/resnet18.pth".into(),
            layout: Default::default(),
        };
        let steps = [step(0, [0.0; 3], 0.0)];
        let config = ProgressConfig::default();
        let err = ProgressModel::train_on_frames(
            &[&steps],
            &source,
            &config,
            0.99,
            0,
            &Device::flex(),
            &|| false,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("no/such/resnet18.pth") && err.contains("encoder"), "{err}");
    }

    #[test]
    fn spearman_matches_hand_computation() {
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 30.0, 40.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Ranks a = [1, 2, 3], b = [1, 3, 2]: d^2 = 0 + 1 + 1 = 2, rho = 1 - 6*2/(3*8) = 0.5.
        assert!((spearman(&[1.0, 2.0, 3.0], &[5.0, 9.0, 7.0]) - 0.5).abs() < 1e-12);
        // Ties take average ranks: b = [1, 1, 2] -> ranks [1.5, 1.5, 3]; with a = [1, 2, 3]:
        // cov = (-1)(-0.5) + 0 + 1(1) = 1.5, var_a = 2, var_b = 0.25+0.25+1 = 1.5: 1.5/sqrt(3).
        assert!((spearman(&[1.0, 2.0, 3.0], &[1.0, 1.0, 2.0]) - 1.5 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(spearman(&[1.0, 2.0], &[3.0, 3.0]), 0.0);
    }
}
