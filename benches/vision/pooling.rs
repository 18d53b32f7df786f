//! HIL-SERL's image head over a frozen feature map: learned spatial-embedding pooling, then a
//! dense bottleneck; and the proprioception projection beside it.
//!
//! Spatial-embedding pooling (HIL-SERL's `SpatialLearnedEmbeddings`): a learned kernel
//! K[c, p, f] over the feature map's positions p = h * W + w gives, per channel c and feature f,
//! `y[b, c, f] = sum_p x[b, c, p] * K[c, p, f]`, flattened to `c * F + f`. Unlike global
//! average pooling it keeps where in the image a feature fired, which a reaching policy needs.
//! Each of the actor, the critics and the grasp critic has its own heads over the one frozen
//! backbone, as HIL-SERL.

use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use pact::nn::{linear, tanh};

/// The pooling kernel over one camera's feature map.
#[derive(Module, Debug)]
pub struct SpatialEmbeddings {
    /// K[c, p, f]: channels x positions (h * W + w) x features.
    pub kernel: Param<Tensor<3>>,
}

impl SpatialEmbeddings {
    /// LeCun-normal init, as HIL-SERL's: std = 1 / sqrt(fan_in), fan_in = H * W * C.
    pub fn new(
        channels: usize,
        positions: usize,
        features: usize,
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        let std = (1.0 / (channels * positions) as f64).sqrt();
        let normal = Normal::new(0.0, std).expect("std is positive and finite");
        let values: Vec<f32> =
            (0..channels * positions * features).map(|_| normal.sample(rng) as f32).collect();
        let kernel =
            Tensor::from_data(TensorData::new(values, [channels, positions, features]), device);
        Self { kernel: Param::from_tensor(kernel) }
    }

    /// `[batch, C, H, W]` -> `[batch, C * F]`.
    pub fn forward(&self, feature_map: Tensor<4>) -> Tensor<2> {
        let [batch, channels, height, width] = feature_map.dims();
        let [_, _, features] = self.kernel.dims();
        // [B, C, P] -> [C, B, P] @ [C, P, F] = [C, B, F] -> [B, C, F].
        let x = feature_map.reshape([batch, channels, height * width]).swap_dims(0, 1);
        x.matmul(self.kernel.val()).swap_dims(0, 1).reshape([batch, channels * features])
    }
}

/// One camera's head: pooling -> dropout -> dense bottleneck -> LayerNorm -> tanh.
#[derive(Module, Debug)]
pub struct CameraHead {
    pooling: SpatialEmbeddings,
    dropout: Dropout,
    bottleneck: Linear,
    norm: LayerNorm,
}

/// The sizes of a [`CameraHead`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraHeadConfig {
    /// Backbone feature-map channels and spatial size (square).
    pub channels: usize,
    pub feature_map_size: usize,
    /// Spatial-embedding features per channel (HIL-SERL: 8).
    pub spatial_features: usize,
    /// Bottleneck width (HIL-SERL: 256).
    pub bottleneck_dim: usize,
    /// Dropout after pooling, in training (HIL-SERL: 0.1).
    pub dropout: f64,
}

impl CameraHeadConfig {
    pub fn init(&self, rng: &mut StdRng, device: &Device) -> CameraHead {
        let positions = self.feature_map_size * self.feature_map_size;
        CameraHead {
            pooling: SpatialEmbeddings::new(
                self.channels,
                positions,
                self.spatial_features,
                rng,
                device,
            ),
            dropout: DropoutConfig::new(self.dropout).init(),
            bottleneck: linear(
                self.channels * self.spatial_features,
                self.bottleneck_dim,
                rng,
                device,
            ),
            norm: LayerNormConfig::new(self.bottleneck_dim).init(device),
        }
    }
}

impl CameraHead {
    /// `[batch, C, H, W]` feature map -> `[batch, bottleneck_dim]` in (-1, 1).
    pub fn forward(&self, feature_map: Tensor<4>) -> Tensor<2> {
        let pooled = self.dropout.forward(self.pooling.forward(feature_map));
        tanh(self.norm.forward(self.bottleneck.forward(pooled)))
    }
}

/// Proprioception projected as HIL-SERL's: dense -> LayerNorm -> tanh (64-D there).
#[derive(Module, Debug)]
pub struct ProprioHead {
    dense: Linear,
    norm: LayerNorm,
}

impl ProprioHead {
    pub fn new(proprio_dim: usize, latent_dim: usize, rng: &mut StdRng, device: &Device) -> Self {
        Self {
            dense: linear(proprio_dim, latent_dim, rng, device),
            norm: LayerNormConfig::new(latent_dim).init(device),
        }
    }

    pub fn forward(&self, proprio: Tensor<2>) -> Tensor<2> {
        tanh(self.norm.forward(self.dense.forward(proprio)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Tolerance;
    use rand::SeedableRng;

    #[test]
    fn spatial_embeddings_weigh_each_position_per_channel() {
        let device = Device::flex();
        // 2 channels, a 1 x 2 map, 2 features; x[b=0] = [[1, 2], [3, 4]] (c, p).
        let x = Tensor::<1>::from_floats([1.0, 2.0, 3.0, 4.0], &device).reshape([1, 2, 1, 2]);
        // K[c, p, f]: channel 0: p0 -> (1, 0), p1 -> (0, 1); channel 1: p0 -> (2, 1), p1 -> (-1, 1).
        let kernel = Tensor::<1>::from_floats([1.0, 0.0, 0.0, 1.0, 2.0, 1.0, -1.0, 1.0], &device)
            .reshape([2, 2, 2]);
        let pooling = SpatialEmbeddings { kernel: Param::from_tensor(kernel) };
        // y[0, 0, :] = 1 * (1, 0) + 2 * (0, 1) = (1, 2); y[0, 1, :] = 3 * (2, 1) + 4 * (-1, 1) = (2, 7).
        let y = pooling.forward(x).into_data();
        y.assert_approx_eq::<f32>(
            &TensorData::new(vec![1.0f32, 2.0, 2.0, 7.0], [1, 4]),
            Tolerance::absolute(1e-6),
        );
    }

    #[test]
    fn spatial_embeddings_keep_samples_apart() {
        let device = Device::flex();
        let mut rng = StdRng::seed_from_u64(1);
        let pooling = SpatialEmbeddings::new(3, 4, 2, &mut rng, &device);
        let a = Tensor::<1>::from_floats([0.5f32; 12].as_slice(), &device).reshape([1, 3, 2, 2]);
        let b = Tensor::<1>::from_floats(
            (0..12).map(|i| i as f32).collect::<Vec<_>>().as_slice(),
            &device,
        )
        .reshape([1, 3, 2, 2]);
        let both = pooling.forward(Tensor::cat(vec![a.clone(), b.clone()], 0)).into_data();
        let one_by_one = Tensor::cat(vec![pooling.forward(a), pooling.forward(b)], 0).into_data();
        both.assert_approx_eq::<f32>(&one_by_one, Tolerance::absolute(1e-5));
    }

    #[test]
    fn camera_head_output_is_bounded_and_sized() {
        let device = Device::flex();
        let mut rng = StdRng::seed_from_u64(2);
        let config = CameraHeadConfig {
            channels: 8,
            feature_map_size: 2,
            spatial_features: 4,
            bottleneck_dim: 16,
            dropout: 0.1,
        };
        let head = config.init(&mut rng, &device);
        let x = Tensor::<4>::random(
            [3, 8, 2, 2],
            burn::tensor::Distribution::Normal(0.0, 3.0),
            &device,
        );
        let y = head.forward(x);
        assert_eq!(y.dims(), [3, 16]);
        assert!(y.into_data().try_to_vec::<f32>().unwrap().iter().all(|v| v.abs() < 1.0));
    }
}
