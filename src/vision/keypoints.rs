//! Spatial-softmax keypoints over the frozen backbone, learned from camera frames alone: the
//! default image features of the policy, the critics and the grasp critic in pixel mode.
//!
//! The head (per camera) reads the frozen ResNet-10 cut after its second block
//! ([`KEYPOINT_MAP_BLOCKS`]: a 16 x 16 x 128 map at 128 px), scores every position with a small
//! per-position network (`C -> hidden_dim`, ReLU, `-> K` logits), turns each of the K score
//! maps into a distribution over positions with a softmax, and reports its expected position:
//! `x_k = sum_p softmax_p(s_k)[p] * x_p` and the same for y, with x_p, y_p the position's centre
//! in [-1, 1] ([`grid_coordinate`]). 2K numbers per camera, each a place in the image.
//!
//! It is trained as a deep spatial autoencoder (Finn et al., 2016, "Deep Spatial Autoencoders
//! for Visuomotor Learning"): a linear decoder must rebuild the frame, box-downsampled to
//! `target_size_px` and less the data's mean image, from the 2K coordinates alone, so the
//! keypoints have to follow what moves between frames (the gripper, the objects): the only
//! things the mean image cannot explain. No label, pose or task feature takes part. The
//! decoder is dropped after training; the head is frozen with the backbone during RL.
//!
//! Why this and not the channels' principal components of the last map (`vision.policy_features
//! = "components"`): a reaching policy needs where the object is, which the 4 x 4 last map of a
//! random network keeps only in how 512 channels mix; keypoints state it as two numbers, on a map
//! four times finer, and cut the image part of the state from 512 values to 2 x 2K (128 at the
//! default K = 32), so every network's first layer costs a quarter as much.

use burn::module::Module;
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::nn::linear;
use crate::nn::scalar;
use crate::vision::inference::gemm_accumulate;

/// Residual blocks of the frozen ResNet-10 before the keypoint head (its second stage).
pub const KEYPOINT_MAP_BLOCKS: usize = 2;

/// Fit steps between checks for an interruption, and between loss-curve points.
const LOG_INTERVAL: usize = 50;

/// The keypoint head's sizes and how it is trained (`[vision.pretrain]`, with the data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeypointConfig {
    /// K, keypoints per camera: the image part of the state is 2K values per camera.
    pub keypoints: usize,
    /// Width of the per-position hidden layer before the K logits.
    pub hidden_dim: usize,
    /// Side of the decoder's target, pixels: the frame box-downsampled (must divide the frame).
    pub target_size_px: usize,
    /// Adam steps per camera.
    pub train_steps: usize,
    /// Frames per step.
    pub batch_size: usize,
    pub learning_rate: f64,
}

impl Default for KeypointConfig {
    /// `[vision.keypoints]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "vision.keypoints")
    }
}

#[derive(Debug, thiserror::Error)]
pub enum KeypointError {
    #[error("no frames to train the keypoints on")]
    NoFrames,
    #[error("interrupted at fit step {step} of the keypoints; nothing was saved")]
    Interrupted { step: usize },
    #[error(
        "the keypoint autoencoder diverged at fit step {step} (loss {loss}); nothing was saved. Lower vision.pretrain.learning_rate"
    )]
    Diverged { step: usize, loss: f32 },
    #[error("keypoint head: {0}")]
    Shape(String),
}

/// The centre of cell `index` of `size` along an axis, in [-1, 1].
pub fn grid_coordinate(index: usize, size: usize) -> f32 {
    (2 * index + 1) as f32 / size as f32 - 1.0
}

/// A trained head as plain buffers, what the actor runs on every frame (and what a run's
/// encoder file keeps). Weights are row-major `[inputs, outputs]`, as burn's `Linear`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointHead {
    /// Channels of the backbone map it reads.
    pub channels: usize,
    /// The map is `map_size` x `map_size` positions.
    pub map_size: usize,
    pub hidden_dim: usize,
    pub keypoints: usize,
    pub hidden_weight: Vec<f32>,
    pub hidden_bias: Vec<f32>,
    pub logit_weight: Vec<f32>,
    pub logit_bias: Vec<f32>,
}

impl KeypointHead {
    /// Features per frame: (x, y) per keypoint.
    pub fn feature_dim(&self) -> usize {
        2 * self.keypoints
    }

    /// Whether its buffers have the sizes it states.
    pub fn check(&self) -> Result<(), KeypointError> {
        let sizes = [
            (self.hidden_weight.len(), self.channels * self.hidden_dim, "hidden_weight"),
            (self.hidden_bias.len(), self.hidden_dim, "hidden_bias"),
            (self.logit_weight.len(), self.hidden_dim * self.keypoints, "logit_weight"),
            (self.logit_bias.len(), self.keypoints, "logit_bias"),
        ];
        match sizes.iter().find(|(found, expected, _)| found != expected) {
            Some((found, expected, name)) => Err(KeypointError::Shape(format!(
                "{name} has {found} values, its sizes need {expected}"
            ))),
            None if self.map_size == 0 || self.keypoints == 0 => {
                Err(KeypointError::Shape("an empty map or no keypoints".into()))
            }
            None => Ok(()),
        }
    }

    /// The keypoints of one channels-last map (`[map_size, map_size, channels]` flattened):
    /// `[x_0, y_0, x_1, y_1, ...]`, each in [-1, 1].
    pub fn keypoints(&self, map_hwc: &[f32]) -> Vec<f32> {
        let positions = self.map_size * self.map_size;
        assert_eq!(
            map_hwc.len(),
            positions * self.channels,
            "a {0} x {0} x {1} map",
            self.map_size,
            self.channels
        );
        let mut hidden: Vec<f32> =
            (0..positions).flat_map(|_| self.hidden_bias.iter().copied()).collect();
        gemm_accumulate(
            &mut hidden,
            map_hwc,
            &self.hidden_weight,
            positions,
            self.channels,
            self.hidden_dim,
        );
        hidden.iter_mut().for_each(|v| *v = v.max(0.0));
        let mut logits: Vec<f32> =
            (0..positions).flat_map(|_| self.logit_bias.iter().copied()).collect();
        gemm_accumulate(
            &mut logits,
            &hidden,
            &self.logit_weight,
            positions,
            self.hidden_dim,
            self.keypoints,
        );
        let mut out = Vec::with_capacity(self.feature_dim());
        for k in 0..self.keypoints {
            let score = |p: usize| logits[p * self.keypoints + k];
            let max = (0..positions).map(score).fold(f32::NEG_INFINITY, f32::max);
            let (mut total, mut x, mut y) = (0.0f32, 0.0f32, 0.0f32);
            for p in 0..positions {
                let w = (score(p) - max).exp();
                total += w;
                x += w * grid_coordinate(p % self.map_size, self.map_size);
                y += w * grid_coordinate(p / self.map_size, self.map_size);
            }
            out.extend([x / total, y / total]);
        }
        out
    }
}

/// The head and its decoder while training (burn, autodiff).
#[derive(Module, Debug)]
pub struct KeypointNet {
    hidden: Linear,
    logits: Linear,
    /// 2K coordinates -> the target image, `3 * target^2` values (RGB, row after row).
    decoder: Linear,
}

impl KeypointNet {
    pub fn new(
        channels: usize,
        target_size_px: usize,
        config: &KeypointConfig,
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        Self {
            hidden: linear(channels, config.hidden_dim, rng, device),
            logits: linear(config.hidden_dim, config.keypoints, rng, device),
            decoder: linear(2 * config.keypoints, 3 * target_size_px * target_size_px, rng, device),
        }
    }

    /// `[batch, positions, channels]` channels-last maps of a `map_size`-square map ->
    /// `[batch, 2K]` keypoints, as [`KeypointHead::keypoints`].
    pub fn keypoints(&self, maps: Tensor<3>, map_size: usize) -> Tensor<2> {
        let [batch, positions, _] = maps.dims();
        let device = maps.device();
        let grid = |coordinate: &dyn Fn(usize) -> f32| {
            let values: Vec<f32> = (0..positions).map(coordinate).collect();
            Tensor::<3>::from_data(TensorData::new(values, [1, positions, 1]), &device)
        };
        let xs = grid(&|p| grid_coordinate(p % map_size, map_size));
        let ys = grid(&|p| grid_coordinate(p / map_size, map_size));
        let attention = softmax(self.logits.forward(relu(self.hidden.forward(maps))), 1);
        let keypoints = self.logits.weight.dims()[1];
        let x = (attention.clone() * xs).sum_dim(1).reshape([batch, keypoints]);
        let y = (attention * ys).sum_dim(1).reshape([batch, keypoints]);
        Tensor::stack::<3>(vec![x, y], 2).reshape([batch, 2 * keypoints])
    }

    /// The decoder's image from keypoints.
    pub fn reconstruct(&self, keypoints: Tensor<2>) -> Tensor<2> {
        self.decoder.forward(keypoints)
    }

    /// The head as plain buffers.
    pub fn head(&self, map_size: usize) -> KeypointHead {
        let values = |t: Tensor<2>| {
            t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float weights")
        };
        let bias = |l: &Linear| {
            l.bias
                .as_ref()
                .expect("layers are made with biases")
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("float bias")
        };
        let [channels, hidden_dim] = self.hidden.weight.dims();
        KeypointHead {
            channels,
            map_size,
            hidden_dim,
            keypoints: self.logits.weight.dims()[1],
            hidden_weight: values(self.hidden.weight.val()),
            hidden_bias: bias(&self.hidden),
            logit_weight: values(self.logits.weight.val()),
            logit_bias: bias(&self.logits),
        }
    }
}

/// One camera's training frames: the backbone's channels-last maps (kept as bfloat16, half the
/// memory of f32 and exact to about 3 significant digits) and the downsampled frames.
#[derive(Debug, Clone)]
pub struct KeypointData {
    pub map_size: usize,
    pub channels: usize,
    pub target_size_px: usize,
    maps: Vec<u16>,
    targets: Vec<u8>,
}

impl KeypointData {
    pub fn new(map_size: usize, channels: usize, target_size_px: usize) -> Self {
        Self { map_size, channels, target_size_px, maps: Vec::new(), targets: Vec::new() }
    }

    pub fn len(&self) -> usize {
        self.targets.len() / self.target_len()
    }

    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    fn map_len(&self) -> usize {
        self.map_size * self.map_size * self.channels
    }

    fn target_len(&self) -> usize {
        3 * self.target_size_px * self.target_size_px
    }

    /// Adds one frame: its map (channels-last) and the frame itself (RGB rows, square).
    pub fn push(&mut self, map_hwc: &[f32], rgb: &[u8], frame_size_px: usize) {
        assert_eq!(
            map_hwc.len(),
            self.map_len(),
            "a {0} x {0} x {1} map",
            self.map_size,
            self.channels
        );
        self.maps.extend(map_hwc.iter().map(|v| (v.to_bits() >> 16) as u16));
        self.targets.extend(box_downsample(rgb, frame_size_px, self.target_size_px));
    }

    fn map(&self, i: usize) -> impl Iterator<Item = f32> + '_ {
        self.maps[i * self.map_len()..(i + 1) * self.map_len()]
            .iter()
            .map(|&b| f32::from_bits(u32::from(b) << 16))
    }

    fn target(&self, i: usize) -> &[u8] {
        &self.targets[i * self.target_len()..(i + 1) * self.target_len()]
    }
}

/// A square RGB frame averaged over `size_px / target_px` square blocks (which must divide it).
pub fn box_downsample(rgb: &[u8], size_px: usize, target_px: usize) -> Vec<u8> {
    assert_eq!(rgb.len(), 3 * size_px * size_px, "a {size_px} x {size_px} RGB frame");
    assert!(
        target_px > 0 && size_px.is_multiple_of(target_px),
        "{target_px} px does not divide {size_px} px"
    );
    let factor = size_px / target_px;
    let mut out = Vec::with_capacity(3 * target_px * target_px);
    for ty in 0..target_px {
        for tx in 0..target_px {
            for c in 0..3 {
                let sum: u32 = (0..factor)
                    .flat_map(|dy| {
                        (0..factor).map(move |dx| {
                            ((ty * factor + dy) * size_px + tx * factor + dx) * 3 + c
                        })
                    })
                    .map(|i| u32::from(rgb[i]))
                    .sum();
                out.push(((sum as f32 / (factor * factor) as f32).round()) as u8);
            }
        }
    }
    out
}

/// How a head's training went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointTrainReport {
    pub frames: usize,
    pub steps: usize,
    /// Mean squared reconstruction error per target value (in [0, 1] units), first and last
    /// step, and of predicting the mean image (what keypoints that say nothing would reach).
    pub initial_loss: f32,
    pub final_loss: f32,
    pub mean_image_loss: f32,
    pub loss_curve: Vec<(usize, f32)>,
}

/// Trains a head and its decoder on `data` (minibatch Adam, frames drawn with replacement).
pub fn train(
    data: &KeypointData,
    config: &KeypointConfig,
    seed: u64,
    device: &Device,
    should_stop: &dyn Fn() -> bool,
) -> Result<(KeypointNet, KeypointTrainReport), KeypointError> {
    if data.is_empty() {
        return Err(KeypointError::NoFrames);
    }
    let (n, target_len) = (data.len(), data.target_len());
    let mut mean = vec![0.0f64; target_len];
    for i in 0..n {
        for (m, &v) in mean.iter_mut().zip(data.target(i)) {
            *m += f64::from(v) / 255.0;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mean_image_loss = (0..n)
        .map(|i| {
            data.target(i)
                .iter()
                .zip(&mean)
                .map(|(&v, m)| (f64::from(v) / 255.0 - m).powi(2))
                .sum::<f64>()
        })
        .sum::<f64>()
        / (n * target_len) as f64;
    let ad = device.clone().without_autodiff().autodiff();
    let mut rng = StdRng::seed_from_u64(seed);
    let mut net = KeypointNet::new(data.channels, data.target_size_px, config, &mut rng, &ad);
    let mut optimizer = AdamConfig::new().with_epsilon(1e-8).init();
    let (batch, positions) = (config.batch_size.min(n), data.map_size * data.map_size);
    let (mut loss_curve, mut initial_loss, mut final_loss) = (Vec::new(), f32::NAN, f32::NAN);
    for step in 0..config.train_steps {
        if step % LOG_INTERVAL == 0 && should_stop() {
            return Err(KeypointError::Interrupted { step });
        }
        let picks: Vec<usize> = (0..batch).map(|_| rng.random_range(0..n)).collect();
        let maps: Vec<f32> = picks.iter().flat_map(|&i| data.map(i)).collect();
        let targets: Vec<f32> = picks
            .iter()
            .flat_map(|&i| {
                data.target(i).iter().zip(&mean).map(|(&v, m)| (f64::from(v) / 255.0 - m) as f32)
            })
            .collect();
        let maps =
            Tensor::<3>::from_data(TensorData::new(maps, [batch, positions, data.channels]), &ad);
        let targets = Tensor::<2>::from_data(TensorData::new(targets, [batch, target_len]), &ad);
        let reconstruction = net.reconstruct(net.keypoints(maps, data.map_size));
        let loss = (reconstruction - targets).powf_scalar(2.0).mean();
        let value = scalar(loss.clone().inner());
        if !value.is_finite() {
            return Err(KeypointError::Diverged { step, loss: value });
        }
        if step == 0 {
            initial_loss = value;
        }
        final_loss = value;
        if step % LOG_INTERVAL == 0 || step + 1 == config.train_steps {
            loss_curve.push((step, value));
        }
        let mut grads = loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &net);
        net = optimizer.step(config.learning_rate, net, grads);
    }
    let report = KeypointTrainReport {
        frames: n,
        steps: config.train_steps,
        initial_loss,
        final_loss,
        mean_image_loss: mean_image_loss as f32,
        loss_curve,
    };
    Ok((net.valid(), report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_coordinates_are_cell_centres_in_minus_one_one() {
        assert_eq!(grid_coordinate(0, 2), -0.5);
        assert_eq!(grid_coordinate(1, 2), 0.5);
        assert_eq!(grid_coordinate(0, 4), -0.75);
        assert_eq!(grid_coordinate(3, 4), 0.75);
    }

    /// A 2 x 2 map, one channel, one keypoint, identity-like weights: the logits are the map.
    fn identity_head(map_size: usize) -> KeypointHead {
        KeypointHead {
            channels: 1,
            map_size,
            hidden_dim: 1,
            keypoints: 1,
            hidden_weight: vec![1.0],
            hidden_bias: vec![0.0],
            logit_weight: vec![1.0],
            logit_bias: vec![0.0],
        }
    }

    #[test]
    fn a_keypoint_is_the_softmax_weighted_mean_of_the_cell_centres() {
        let head = identity_head(2);
        // Logits [0, 0, 0, ln 3] at cells (x, y) = (-.5,-.5), (.5,-.5), (-.5,.5), (.5,.5):
        // weights 1, 1, 1, 3 of 6: x = (-.5 + .5 - .5 + 1.5) / 6 = 1/6, y the same.
        let kp = head.keypoints(&[0.0, 0.0, 0.0, 3.0f32.ln()]);
        assert!((kp[0] - 1.0 / 6.0).abs() < 1e-6 && (kp[1] - 1.0 / 6.0).abs() < 1e-6, "{kp:?}");
        // A uniform map is the centre; a ReLU'd negative map is uniform too.
        assert_eq!(head.keypoints(&[2.0; 4]), vec![0.0, 0.0]);
        assert_eq!(head.keypoints(&[-1.0, -5.0, -2.0, -3.0]), vec![0.0, 0.0]);
        // A sharp peak is its cell's centre.
        let kp = head.keypoints(&[0.0, 50.0, 0.0, 0.0]);
        assert!((kp[0] - 0.5).abs() < 1e-6 && (kp[1] + 0.5).abs() < 1e-6, "{kp:?}");
    }

    #[test]
    fn a_head_of_the_wrong_size_is_refused() {
        let mut head = identity_head(2);
        assert!(head.check().is_ok());
        head.logit_weight.push(0.0);
        assert!(head.check().unwrap_err().to_string().contains("logit_weight"));
    }

    #[test]
    fn box_downsampling_averages_blocks() {
        // A 2 x 2 frame to 1 x 1: the mean of each channel (rounded).
        let frame = [0, 10, 255, 100, 20, 255, 50, 30, 0, 51, 40, 0];
        assert_eq!(box_downsample(&frame, 2, 1), vec![50, 25, 128]);
        assert_eq!(box_downsample(&frame, 2, 2), frame.to_vec());
    }

    #[test]
    fn the_plain_head_computes_what_the_burn_net_computes() {
        let device = Device::flex();
        let config = KeypointConfig { keypoints: 3, hidden_dim: 5, ..Default::default() };
        let net = KeypointNet::new(4, 8, &config, &mut StdRng::seed_from_u64(1), &device);
        let (map_size, channels, batch) = (3, 4, 2);
        let mut rng = StdRng::seed_from_u64(2);
        let maps: Vec<f32> = (0..batch * map_size * map_size * channels)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let burn = net.keypoints(
            Tensor::<3>::from_data(
                TensorData::new(maps.clone(), [batch, map_size * map_size, channels]),
                &device,
            ),
            map_size,
        );
        let burn = burn.into_data().try_into_vec::<f32>().unwrap();
        let head = net.head(map_size);
        head.check().unwrap();
        let plain: Vec<f32> =
            maps.chunks(map_size * map_size * channels).flat_map(|m| head.keypoints(m)).collect();
        assert_eq!(plain.len(), batch * 6);
        for (a, b) in plain.iter().zip(&burn) {
            assert!((a - b).abs() < 1e-5, "{plain:?} vs {burn:?}");
        }
    }

    /// Frames of a bright square at a random place on a dark background, and a "backbone"
    /// that is the frame itself at map resolution (one channel per colour): after training, one
    /// of the keypoints must follow the square, which the decoder needs to redraw it.
    #[test]
    fn training_makes_a_keypoint_follow_what_moves() {
        let (frame_px, map_size, target_px) = (16usize, 8usize, 8usize);
        let mut data = KeypointData::new(map_size, 3, target_px);
        let mut rng = StdRng::seed_from_u64(7);
        let mut centres = Vec::new();
        for _ in 0..256 {
            let (cx, cy) = (rng.random_range(0..frame_px - 4), rng.random_range(0..frame_px - 4));
            let mut frame = vec![20u8; 3 * frame_px * frame_px];
            for y in cy..cy + 4 {
                for x in cx..cx + 4 {
                    frame[(y * frame_px + x) * 3..(y * frame_px + x) * 3 + 3]
                        .copy_from_slice(&[250, 200, 30]);
                }
            }
            let small = box_downsample(&frame, frame_px, map_size);
            let map: Vec<f32> = small.iter().map(|&v| f32::from(v) / 255.0).collect();
            data.push(&map, &frame, frame_px);
            // The square's centre in [-1, 1].
            centres.push((
                (cx as f32 + 2.0) / frame_px as f32 * 2.0 - 1.0,
                (cy as f32 + 2.0) / frame_px as f32 * 2.0 - 1.0,
            ));
        }
        let config = KeypointConfig {
            keypoints: 4,
            hidden_dim: 16,
            target_size_px: target_px,
            train_steps: 600,
            batch_size: 32,
            learning_rate: 3e-3,
        };
        let (net, report) = train(&data, &config, 3, &Device::flex(), &|| false).unwrap();
        // A linear decoder cannot redraw a square anywhere (only shift a blur): the error drops
        // well below the mean image's, not to zero.
        assert!(report.final_loss < 0.85 * report.mean_image_loss, "{report:?}");
        let head = net.head(map_size);
        let keypoints: Vec<Vec<f32>> =
            (0..data.len()).map(|i| head.keypoints(&data.map(i).collect::<Vec<_>>())).collect();
        let correlation = |a: &[f32], b: &[f32]| {
            let (ma, mb) =
                (a.iter().sum::<f32>() / a.len() as f32, b.iter().sum::<f32>() / b.len() as f32);
            let cov: f32 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
            let (va, vb): (f32, f32) = (
                a.iter().map(|x| (x - ma).powi(2)).sum(),
                b.iter().map(|y| (y - mb).powi(2)).sum(),
            );
            cov / (va * vb).sqrt().max(1e-12)
        };
        let xs: Vec<f32> = centres.iter().map(|c| c.0).collect();
        let ys: Vec<f32> = centres.iter().map(|c| c.1).collect();
        let best = (0..config.keypoints)
            .map(|k| {
                let kx: Vec<f32> = keypoints.iter().map(|v| v[2 * k]).collect();
                let ky: Vec<f32> = keypoints.iter().map(|v| v[2 * k + 1]).collect();
                correlation(&kx, &xs).min(correlation(&ky, &ys))
            })
            .fold(f32::NEG_INFINITY, f32::max);
        assert!(best > 0.9, "no keypoint follows the square: best correlation {best}, {report:?}");
        // Interrupted, it says where and keeps nothing.
        assert!(matches!(
            train(&data, &config, 3, &Device::flex(), &|| true),
            Err(KeypointError::Interrupted { step: 0 })
        ));
    }
}
