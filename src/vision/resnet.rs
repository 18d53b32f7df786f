//! ResNet backbones in torchvision's layout, for frozen image features.
//!
//! One network type covers both encoders the paper uses: ResNet-18 (two basic blocks per
//! stage, torchvision's `resnet18`) for the progress model and ResNet-10 (one basic block per
//! stage, HIL-SERL's `resnetv1-10` shape, with BatchNorm where HIL-SERL's has GroupNorm) for
//! the policy. Field names follow torchvision's state dict
//! (`conv1`, `bn1`, `layer1.0.conv1`, ..., with `downsample.conv` / `downsample.bn` where
//! torchvision writes `downsample.0` / `downsample.1`), so its files load with one key remap
//! (see [`super::weights`]).
//!
//! The backbone returns the feature map before global pooling, `[batch, widths[3], H/32, W/32]`
//! for an `[batch, 3, H, W]` input normalised with [`IMAGENET_MEAN`] / [`IMAGENET_STD`].
//!
//! Frozen use: [`ResNet::fold_batch_norm`] turns every convolution and its eval-mode BatchNorm
//! into one convolution with a bias (w' = w * gamma / sqrt(var + eps), b' = beta - mean * gamma /
//! sqrt(var + eps)), the same function with one memory pass less per layer.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution as _, Normal};

/// ImageNet channel means and standard deviations (RGB, for pixel values in [0, 1]): what
/// torchvision's and HIL-SERL's pretrained weights expect.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The stem and every stage but the first halve the resolution: 2 (conv1) x 2 (max pool) x 2^3.
pub const DOWNSAMPLING: usize = 32;

/// A ResNet of basic blocks: how many per stage, and each stage's width (channels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResNetConfig {
    pub blocks_per_stage: [usize; 4],
    pub widths: [usize; 4],
}

impl ResNetConfig {
    /// torchvision's `resnet18`.
    pub const RESNET18: Self = Self { blocks_per_stage: [2, 2, 2, 2], widths: [64, 128, 256, 512] };
    /// HIL-SERL's `resnetv1-10`: one basic block per stage.
    pub const RESNET10: Self = Self { blocks_per_stage: [1, 1, 1, 1], widths: [64, 128, 256, 512] };

    /// Channels of the feature map.
    pub fn output_channels(&self) -> usize {
        self.stage_channels(4)
    }

    /// Channels of the map after the first `stages` stages (1-4).
    pub fn stage_channels(&self, stages: usize) -> usize {
        assert!((1..=4).contains(&stages), "a ResNet has stages 1-4, not {stages}");
        self.widths[stages - 1]
    }

    /// Height and width of the feature map for an input of `image_size_px` (square), as the
    /// strided convolutions and the max pool round it (ceil at each halving).
    pub fn output_size(&self, image_size_px: usize) -> usize {
        self.stage_output_size(image_size_px, 4)
    }

    /// [`Self::output_size`] of the network cut after its first `stages` stages (1-4).
    pub fn stage_output_size(&self, image_size_px: usize, stages: usize) -> usize {
        assert!((1..=4).contains(&stages), "a ResNet has stages 1-4, not {stages}");
        // conv1 (k7 s2 p3), max pool (k3 s2 p1) and the first 3x3 conv (p1) of stages 2-4,
        // stride 2, each map n to ceil(n / 2).
        (0..stages + 1).fold(image_size_px, |n, _| n.div_ceil(2))
    }

    /// torchvision's ResNet init, reproducible from `seed`: convolutions Kaiming-normal over
    /// their fan-out (std sqrt(2 / (c_out k^2))), BatchNorm at identity. A frozen random
    /// encoder (no weights given) must be the same network every time it is built.
    pub fn init_seeded(&self, seed: u64, device: &Device) -> ResNet {
        let mut net = self.init(device);
        let mut rng = StdRng::seed_from_u64(seed);
        let mut draw = |conv: &mut Conv2d| {
            let [out_channels, in_channels, k, k_w] = conv.weight.dims();
            let normal = Normal::new(0.0, (2.0 / (out_channels * k * k_w) as f64).sqrt()).expect("positive std");
            let values: Vec<f32> = (0..out_channels * in_channels * k * k_w).map(|_| normal.sample(&mut rng) as f32).collect();
            conv.weight = Param::from_tensor(Tensor::from_data(TensorData::new(values, [out_channels, in_channels, k, k_w]), device));
        };
        draw(&mut net.conv1);
        for stage in [&mut net.layer1, &mut net.layer2, &mut net.layer3, &mut net.layer4] {
            for block in stage.iter_mut() {
                draw(&mut block.conv1);
                draw(&mut block.conv2);
                if let Some(d) = &mut block.downsample {
                    draw(&mut d.conv);
                }
            }
        }
        net
    }

    /// A network with BatchNorm at identity (gamma 1, beta 0, running mean 0, var 1) and
    /// convolutions drawn as burn's default init does, from burn's process-wide generator:
    /// the starting point for loading weights, which replace every tensor.
    pub fn init(&self, device: &Device) -> ResNet {
        let mut in_channels = self.widths[0];
        let mut stages = Vec::with_capacity(4);
        for (stage, (&blocks, &width)) in self.blocks_per_stage.iter().zip(&self.widths).enumerate() {
            let mut layer = Vec::with_capacity(blocks);
            for block in 0..blocks {
                let stride = if stage > 0 && block == 0 { 2 } else { 1 };
                layer.push(BasicBlock::new(in_channels, width, stride, device));
                in_channels = width;
            }
            stages.push(layer);
        }
        let [layer1, layer2, layer3, layer4]: [Vec<BasicBlock>; 4] =
            stages.try_into().expect("four stages are built");
        ResNet {
            conv1: conv(3, self.widths[0], 7, 2, 3, device),
            bn1: BatchNormConfig::new(self.widths[0]).init(device),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }
}

fn conv(in_channels: usize, out_channels: usize, kernel: usize, stride: usize, padding: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([in_channels, out_channels], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(padding, padding, padding, padding))
        .with_bias(false)
        .init(device)
}

fn max_pool() -> MaxPool2d {
    MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init()
}

/// torchvision's `downsample`: a strided 1x1 convolution and its BatchNorm on the shortcut.
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub bn: BatchNorm,
}

/// conv3x3 -> BN -> relu -> conv3x3 -> BN, plus the shortcut, -> relu.
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: BatchNorm,
    pub conv2: Conv2d,
    pub bn2: BatchNorm,
    pub downsample: Option<Downsample>,
}

impl BasicBlock {
    fn new(in_channels: usize, out_channels: usize, stride: usize, device: &Device) -> Self {
        let downsample = (stride != 1 || in_channels != out_channels).then(|| Downsample {
            conv: conv(in_channels, out_channels, 1, stride, 0, device),
            bn: BatchNormConfig::new(out_channels).init(device),
        });
        Self {
            conv1: conv(in_channels, out_channels, 3, stride, 1, device),
            bn1: BatchNormConfig::new(out_channels).init(device),
            conv2: conv(out_channels, out_channels, 3, 1, 1, device),
            bn2: BatchNormConfig::new(out_channels).init(device),
            downsample,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let out = relu(self.bn1.forward(self.conv1.forward(x.clone())));
        let out = self.bn2.forward(self.conv2.forward(out));
        let shortcut = match &self.downsample {
            Some(d) => d.bn.forward(d.conv.forward(x)),
            None => x,
        };
        relu(out + shortcut)
    }

    fn fold(&self) -> FoldedBlock {
        FoldedBlock {
            conv1: fold(&self.conv1, &self.bn1),
            conv2: fold(&self.conv2, &self.bn2),
            downsample: self.downsample.as_ref().map(|d| fold(&d.conv, &d.bn)),
        }
    }
}

/// The backbone with its BatchNorm layers (loadable, trainable).
#[derive(Module, Debug)]
pub struct ResNet {
    pub conv1: Conv2d,
    pub bn1: BatchNorm,
    pub layer1: Vec<BasicBlock>,
    pub layer2: Vec<BasicBlock>,
    pub layer3: Vec<BasicBlock>,
    pub layer4: Vec<BasicBlock>,
}

impl ResNet {
    fn stages(&self) -> [&Vec<BasicBlock>; 4] {
        [&self.layer1, &self.layer2, &self.layer3, &self.layer4]
    }

    /// The feature map of normalised images `[batch, 3, H, W]` (BatchNorm in eval mode off an
    /// autodiff device, in training mode on one).
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = max_pool().forward(relu(self.bn1.forward(self.conv1.forward(images))));
        for stage in self.stages() {
            for block in stage {
                x = block.forward(x);
            }
        }
        x
    }

    /// The frozen network: every BatchNorm folded into the convolution before it.
    pub fn fold_batch_norm(&self) -> FrozenResNet {
        FrozenResNet {
            conv1: fold(&self.conv1, &self.bn1),
            blocks: self.stages().into_iter().flatten().map(BasicBlock::fold).collect(),
        }
    }
}

/// conv followed by eval-mode BN, as one convolution with a bias.
fn fold(conv: &Conv2d, bn: &BatchNorm) -> Conv2d {
    let scale = bn.gamma.val() / (bn.running_var.value() + bn.epsilon).sqrt();
    let [out_channels] = scale.dims();
    let weight = conv.weight.val() * scale.clone().reshape([out_channels, 1, 1, 1]);
    let conv_bias = match &conv.bias {
        Some(bias) => bias.val(),
        None => Tensor::zeros([out_channels], &scale.device()),
    };
    let bias = bn.beta.val() + (conv_bias - bn.running_mean.value()) * scale;
    let mut folded = conv.clone();
    folded.weight = Param::from_tensor(weight);
    folded.bias = Some(Param::from_tensor(bias));
    folded
}

#[derive(Module, Debug)]
pub struct FoldedBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    downsample: Option<Conv2d>,
}

/// The backbone for inference only: BatchNorm folded away, no gradients needed.
#[derive(Module, Debug)]
pub struct FrozenResNet {
    conv1: Conv2d,
    blocks: Vec<FoldedBlock>,
}

/// A block's convolutions: first, second, and the shortcut's (if any).
pub type BlockConvs<'a> = (&'a Conv2d, &'a Conv2d, Option<&'a Conv2d>);

impl FrozenResNet {
    /// The stem convolution and each block's convolutions, in order (BatchNorm folded in).
    pub fn layers(&self) -> (&Conv2d, Vec<BlockConvs<'_>>) {
        (&self.conv1, self.blocks.iter().map(|b| (&b.conv1, &b.conv2, b.downsample.as_ref())).collect())
    }

    /// The feature map of normalised images `[batch, 3, H, W]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = max_pool().forward(relu(self.conv1.forward(images)));
        for block in &self.blocks {
            let out = block.conv2.forward(relu(block.conv1.forward(x.clone())));
            let shortcut = match &block.downsample {
                Some(conv) => conv.forward(x),
                None => x,
            };
            x = relu(out + shortcut);
        }
        x
    }
}

/// RGB frames (row-major, 3 bytes per pixel, all `size_px` x `size_px`) as one normalised
/// `[batch, 3, size, size]` tensor.
pub fn normalise_frames(frames: &[&[u8]], size_px: usize, device: &Device) -> Tensor<4> {
    let pixels = size_px * size_px;
    let mut values = vec![0.0f32; frames.len() * 3 * pixels];
    for (frame, out) in frames.iter().zip(values.chunks_exact_mut(3 * pixels)) {
        assert_eq!(frame.len(), 3 * pixels, "a {size_px} x {size_px} RGB frame has {} bytes", 3 * pixels);
        for (p, rgb) in frame.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[c * pixels + p] = (f32::from(rgb[c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
    }
    Tensor::<1>::from_floats(values.as_slice(), device).reshape([frames.len(), 3, size_px, size_px])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, TensorData};

    fn device() -> Device {
        Device::flex()
    }

    /// Random BatchNorm statistics, so folding has something to fold.
    fn randomise_batch_norms(net: ResNet, device: &Device) -> ResNet {
        use burn::module::{ModuleMapper, RunningState};
        struct Randomise<'a>(&'a Device);
        impl ModuleMapper for Randomise<'_> {
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
                param.map(|t| {
                    let noise = Tensor::random(t.shape(), Distribution::Uniform(-0.2, 0.2), self.0);
                    t + noise
                })
            }
        }
        let mut net = net.map(&mut Randomise(device));
        let randomise_stats = |bn: &mut BatchNorm| {
            let [n] = bn.gamma.dims();
            bn.running_mean = RunningState::new(Tensor::random([n], Distribution::Uniform(-0.5, 0.5), device));
            bn.running_var = RunningState::new(Tensor::random([n], Distribution::Uniform(0.5, 2.0), device));
        };
        randomise_stats(&mut net.bn1);
        for stage in [&mut net.layer1, &mut net.layer2, &mut net.layer3, &mut net.layer4] {
            for block in stage.iter_mut() {
                randomise_stats(&mut block.bn1);
                randomise_stats(&mut block.bn2);
                if let Some(d) = &mut block.downsample {
                    randomise_stats(&mut d.bn);
                }
            }
        }
        net
    }

    #[test]
    fn feature_map_shapes_follow_the_strides() {
        let device = device();
        let config = ResNetConfig { blocks_per_stage: [1, 2, 1, 1], widths: [4, 8, 8, 16] };
        let net = config.init(&device);
        for size in [32, 40, 64] {
            let out = net.forward(Tensor::zeros([2, 3, size, size], &device));
            let n = config.output_size(size);
            assert_eq!(out.dims(), [2, 16, n, n], "input {size}");
        }
        assert_eq!(config.output_size(128), 4);
        assert_eq!(config.output_size(256), 8);
        assert_eq!(config.output_size(40), 2);
        // torchvision's block layout: a downsample where the stride or width changes only.
        assert!(net.layer1[0].downsample.is_none(), "stage 1 keeps the stem's width and resolution");
        assert!(net.layer2[0].downsample.is_some(), "a stage's first block halves and widens");
        assert!(net.layer2[1].downsample.is_none());
    }

    #[test]
    fn seeded_init_is_reproducible_and_scaled_by_fan_out() {
        let device = device();
        let config = ResNetConfig { blocks_per_stage: [1, 1, 1, 1], widths: [8, 16, 16, 32] };
        let flat = |net: &ResNet| net.layer2[0].conv2.weight.val().into_data().try_to_vec::<f32>().unwrap();
        let (a, b, c) = (config.init_seeded(7, &device), config.init_seeded(7, &device), config.init_seeded(8, &device));
        assert_eq!(flat(&a), flat(&b));
        assert_ne!(flat(&a), flat(&c));
        // layer2's second conv: 16 -> 16 channels, 3x3: std sqrt(2 / 144) = 0.118.
        let w = flat(&a);
        let std = (w.iter().map(|v| (v * v) as f64).sum::<f64>() / w.len() as f64).sqrt();
        assert!((std - (2.0f64 / 144.0).sqrt()).abs() < 0.015, "std {std}");
    }

    #[test]
    fn folding_batch_norm_keeps_the_function() {
        let device = device();
        let config = ResNetConfig { blocks_per_stage: [2, 1, 1, 1], widths: [4, 8, 8, 16] };
        let net = randomise_batch_norms(config.init(&device), &device);
        let images = Tensor::random([2, 3, 48, 48], Distribution::Normal(0.0, 1.0), &device);
        let reference = net.forward(images.clone()).into_data();
        let folded = net.fold_batch_norm().forward(images).into_data();
        folded.assert_approx_eq::<f32>(&reference, burn::tensor::Tolerance::absolute(1e-4));
    }

    #[test]
    fn frames_are_normalised_per_channel_in_chw_order() {
        let device = device();
        // One 2x2 frame: pixel 0 white, pixel 3 red, the rest black.
        let frame: [u8; 12] = [255, 255, 255, 0, 0, 0, 0, 0, 0, 255, 0, 0];
        let t = normalise_frames(&[&frame], 2, &device);
        assert_eq!(t.dims(), [1, 3, 2, 2]);
        let v = t.into_data().try_to_vec::<f32>().unwrap();
        let white_r = (1.0 - 0.485) / 0.229;
        let black_r = -0.485 / 0.229;
        let black_g = -0.456 / 0.224;
        let white_b = (1.0 - 0.406) / 0.225;
        let expected = [
            white_r, black_r, black_r, white_r, // R plane: pixels 0 and 3 are 255
            (1.0 - 0.456) / 0.224, black_g, black_g, black_g, // G plane: pixel 0 only
            white_b, -0.406 / 0.225, -0.406 / 0.225, -0.406 / 0.225, // B plane
        ];
        TensorData::from(v.as_slice()).assert_approx_eq::<f32>(&TensorData::from(expected.as_slice()), burn::tensor::Tolerance::absolute(1e-6));
    }
}
