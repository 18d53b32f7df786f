//! ResNet backbones of basic blocks, for frozen image features.
//!
//! One network type covers both encoders the paper uses: ResNet-18 (two basic blocks per
//! stage, torchvision's `resnet18`) for the progress model and ResNet-10 (one basic block per
//! stage, HIL-SERL's `resnetv1-10`) for the policy, in either of two layouts
//! ([`ResNetLayout`]): torchvision's (BatchNorm, symmetric padding) or HIL-SERL's Flax one
//! (GroupNorm with 4 groups, "SAME" padding on the strided convolutions and the max pool).
//! Field names follow torchvision's state dict (`conv1`, `bn1`, `layer1.0.conv1`, ..., with
//! `downsample.conv` / `downsample.bn` where torchvision writes `downsample.0` /
//! `downsample.1`; the normalisation layers keep the `bn` names in both layouts), so files load
//! with one key remap (see [`super::weights`]).
//!
//! The backbone returns the feature map before global pooling, `[batch, widths[3], H/32, W/32]`
//! for an `[batch, 3, H, W]` input normalised with [`IMAGENET_MEAN`] / [`IMAGENET_STD`].
//!
//! Frozen use: [`ResNet::to_frozen`] turns every convolution and its eval-mode BatchNorm into one
//! convolution with a bias (w' = w * gamma / sqrt(var + eps), b' = beta - mean * gamma /
//! sqrt(var + eps)), the same function with one memory pass less per layer. GroupNorm cannot be
//! folded (it normalises each image by that image's own statistics) and stays a layer.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution as _, Normal};
use serde::{Deserialize, Serialize};

/// ImageNet channel means and standard deviations (RGB, for pixel values in [0, 1]): what
/// torchvision's and HIL-SERL's pretrained weights expect.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The stem and every stage but the first halve the resolution: 2 (conv1) x 2 (max pool) x 2^3.
pub const DOWNSAMPLING: usize = 32;

/// GroupNorm's groups in HIL-SERL's ResNets (`MyGroupNorm(num_groups=4)`).
pub const HIL_SERL_GROUPS: usize = 4;
/// GroupNorm's epsilon in HIL-SERL's ResNets.
pub const HIL_SERL_GROUP_NORM_EPSILON: f64 = 1e-5;

/// Which published family a ResNet's weights come from: it fixes the normalisation layers and
/// how the strided layers pad.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResNetLayout {
    /// torchvision's: BatchNorm after every convolution, symmetric padding (1 for the 3x3
    /// convolutions and the max pool, 3 for the 7x7 stem).
    #[default]
    Torchvision,
    /// HIL-SERL's Flax `resnetv1` (rail-berkeley/serl, `ResNetEncoder`): GroupNorm with
    /// [`HIL_SERL_GROUPS`] groups after every convolution, the stem padded by 3 as torchvision,
    /// and Flax's "SAME" padding elsewhere: a strided layer over an even-sized map pads only
    /// its bottom and right edges (0 before, 1 after), where torchvision pads 1 on each side.
    HilSerl,
}

impl ResNetLayout {
    pub fn as_str(&self) -> &'static str {
        match self {
            ResNetLayout::Torchvision => "torchvision",
            ResNetLayout::HilSerl => "hil_serl",
        }
    }

    /// The padding of a `kernel`-sized convolution or pool of `stride` after the stem.
    fn padding(&self, kernel: usize, stride: usize) -> PaddingConfig2d {
        match self {
            ResNetLayout::HilSerl if stride > 1 => PaddingConfig2d::Same,
            _ => {
                let p = kernel / 2;
                PaddingConfig2d::Explicit(p, p, p, p)
            }
        }
    }

    fn norm(&self, channels: usize, device: &Device) -> Norm {
        match self {
            ResNetLayout::Torchvision => Norm::Batch(BatchNormConfig::new(channels).init(device)),
            ResNetLayout::HilSerl => Norm::Group(
                GroupNormConfig::new(HIL_SERL_GROUPS, channels)
                    .with_epsilon(HIL_SERL_GROUP_NORM_EPSILON)
                    .init(device),
            ),
        }
    }
}

/// A ResNet of basic blocks: how many per stage, each stage's width (channels), and the
/// layout its weights follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResNetConfig {
    pub blocks_per_stage: [usize; 4],
    pub widths: [usize; 4],
    pub layout: ResNetLayout,
}

impl ResNetConfig {
    /// torchvision's `resnet18`.
    pub const RESNET18: Self = Self::new([2, 2, 2, 2], [64, 128, 256, 512]);
    /// HIL-SERL's `resnetv1-10`: one basic block per stage (torchvision's layout unless
    /// [`Self::with_layout`] says otherwise).
    pub const RESNET10: Self = Self::new([1, 1, 1, 1], [64, 128, 256, 512]);

    /// A torchvision-layout network of these stages.
    pub const fn new(blocks_per_stage: [usize; 4], widths: [usize; 4]) -> Self {
        Self { blocks_per_stage, widths, layout: ResNetLayout::Torchvision }
    }

    pub const fn with_layout(self, layout: ResNetLayout) -> Self {
        Self { layout, ..self }
    }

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
        // stride 2, each map n to ceil(n / 2); so does "SAME" padding, by definition.
        (0..stages + 1).fold(image_size_px, |n, _| n.div_ceil(2))
    }

    /// torchvision's ResNet init, reproducible from `seed`: convolutions Kaiming-normal over
    /// their fan-out (std sqrt(2 / (c_out k^2))), normalisation at identity. A frozen random
    /// encoder (no weights given) must be the same network every time it is built.
    pub fn init_seeded(&self, seed: u64, device: &Device) -> ResNet {
        let mut net = self.init(device);
        let mut rng = StdRng::seed_from_u64(seed);
        let mut draw = |conv: &mut Conv2d| {
            let [out_channels, in_channels, k, k_w] = conv.weight.dims();
            let normal = Normal::new(0.0, (2.0 / (out_channels * k * k_w) as f64).sqrt())
                .expect("positive std");
            let values: Vec<f32> = (0..out_channels * in_channels * k * k_w)
                .map(|_| normal.sample(&mut rng) as f32)
                .collect();
            conv.weight = Param::from_tensor(Tensor::from_data(
                TensorData::new(values, [out_channels, in_channels, k, k_w]),
                device,
            ));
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

    /// A network with its normalisation at identity (gamma 1, beta 0, BatchNorm's running mean
    /// 0 and var 1) and convolutions drawn as burn's default init does, from burn's
    /// process-wide generator: the starting point for loading weights, which replace every
    /// tensor.
    pub fn init(&self, device: &Device) -> ResNet {
        let mut in_channels = self.widths[0];
        let mut stages = Vec::with_capacity(4);
        for (stage, (&blocks, &width)) in self.blocks_per_stage.iter().zip(&self.widths).enumerate()
        {
            let mut layer = Vec::with_capacity(blocks);
            for block in 0..blocks {
                let stride = if stage > 0 && block == 0 { 2 } else { 1 };
                layer.push(BasicBlock::new(in_channels, width, stride, self.layout, device));
                in_channels = width;
            }
            stages.push(layer);
        }
        let [layer1, layer2, layer3, layer4]: [Vec<BasicBlock>; 4] =
            stages.try_into().expect("four stages are built");
        ResNet {
            conv1: conv(3, self.widths[0], 7, 2, PaddingConfig2d::Explicit(3, 3, 3, 3), device),
            bn1: self.layout.norm(self.widths[0], device),
            max_pool: max_pool(self.layout),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }
}

fn conv(
    in_channels: usize,
    out_channels: usize,
    kernel: usize,
    stride: usize,
    padding: PaddingConfig2d,
    device: &Device,
) -> Conv2d {
    Conv2dConfig::new([in_channels, out_channels], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(padding)
        .with_bias(false)
        .init(device)
}

/// 3x3, stride 2 (padding that never wins: burn pads a max pool with -inf).
fn max_pool(layout: ResNetLayout) -> MaxPool2d {
    MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(layout.padding(3, 2)).init()
}

/// A convolution's normalisation: BatchNorm (torchvision) or GroupNorm (HIL-SERL). The store
/// skips the variant's name, so both read a file's `bn1.weight`.
#[derive(Module, Debug)]
pub enum Norm {
    Batch(BatchNorm),
    Group(GroupNorm),
}

impl Norm {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Norm::Batch(bn) => bn.forward(x),
            Norm::Group(gn) => gn.forward(x),
        }
    }
}

/// torchvision's `downsample`: a strided 1x1 convolution and its normalisation on the shortcut.
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub bn: Norm,
}

/// conv3x3 -> norm -> relu -> conv3x3 -> norm, plus the shortcut, -> relu.
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: Norm,
    pub conv2: Conv2d,
    pub bn2: Norm,
    pub downsample: Option<Downsample>,
}

impl BasicBlock {
    fn new(
        in_channels: usize,
        out_channels: usize,
        stride: usize,
        layout: ResNetLayout,
        device: &Device,
    ) -> Self {
        let downsample = (stride != 1 || in_channels != out_channels).then(|| Downsample {
            conv: conv(in_channels, out_channels, 1, stride, layout.padding(1, stride), device),
            bn: layout.norm(out_channels, device),
        });
        Self {
            conv1: conv(in_channels, out_channels, 3, stride, layout.padding(3, stride), device),
            bn1: layout.norm(out_channels, device),
            conv2: conv(out_channels, out_channels, 3, 1, layout.padding(3, 1), device),
            bn2: layout.norm(out_channels, device),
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

    fn to_frozen(&self) -> FrozenBlock {
        FrozenBlock {
            conv1: freeze(&self.conv1, &self.bn1),
            conv2: freeze(&self.conv2, &self.bn2),
            downsample: self.downsample.as_ref().map(|d| freeze(&d.conv, &d.bn)),
        }
    }
}

/// The backbone with its normalisation layers (loadable, trainable).
#[derive(Module, Debug)]
pub struct ResNet {
    pub conv1: Conv2d,
    pub bn1: Norm,
    pub max_pool: MaxPool2d,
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
        let mut x = self.max_pool.forward(relu(self.bn1.forward(self.conv1.forward(images))));
        for stage in self.stages() {
            for block in stage {
                x = block.forward(x);
            }
        }
        x
    }

    /// The frozen network: every BatchNorm folded into the convolution before it, GroupNorm
    /// kept beside its convolution.
    pub fn to_frozen(&self) -> FrozenResNet {
        FrozenResNet {
            conv1: freeze(&self.conv1, &self.bn1),
            max_pool: self.max_pool.clone(),
            blocks: self.stages().into_iter().flatten().map(BasicBlock::to_frozen).collect(),
        }
    }
}

/// conv followed by its normalisation, frozen: eval-mode BatchNorm folded into the
/// convolution, GroupNorm kept.
fn freeze(conv: &Conv2d, norm: &Norm) -> FrozenConv {
    match norm {
        Norm::Batch(bn) => FrozenConv { conv: fold(conv, bn), group_norm: None },
        Norm::Group(gn) => FrozenConv { conv: conv.clone(), group_norm: Some(gn.clone()) },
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

/// A frozen convolution: BatchNorm folded into it, or the GroupNorm that follows it.
#[derive(Module, Debug)]
pub struct FrozenConv {
    pub conv: Conv2d,
    pub group_norm: Option<GroupNorm>,
}

impl FrozenConv {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv.forward(x);
        match &self.group_norm {
            Some(gn) => gn.forward(y),
            None => y,
        }
    }
}

#[derive(Module, Debug)]
pub struct FrozenBlock {
    conv1: FrozenConv,
    conv2: FrozenConv,
    downsample: Option<FrozenConv>,
}

/// The backbone for inference only: BatchNorm folded away, no gradients needed.
#[derive(Module, Debug)]
pub struct FrozenResNet {
    conv1: FrozenConv,
    max_pool: MaxPool2d,
    blocks: Vec<FrozenBlock>,
}

/// A block's convolutions: first, second, and the shortcut's (if any).
pub type BlockConvs<'a> = (&'a FrozenConv, &'a FrozenConv, Option<&'a FrozenConv>);

impl FrozenResNet {
    /// The stem convolution, the max pool and each block's convolutions, in order.
    pub fn layers(&self) -> (&FrozenConv, &MaxPool2d, Vec<BlockConvs<'_>>) {
        (
            &self.conv1,
            &self.max_pool,
            self.blocks.iter().map(|b| (&b.conv1, &b.conv2, b.downsample.as_ref())).collect(),
        )
    }

    /// The feature map of normalised images `[batch, 3, H, W]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = self.max_pool.forward(relu(self.conv1.forward(images)));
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
        assert_eq!(
            frame.len(),
            3 * pixels,
            "a {size_px} x {size_px} RGB frame has {} bytes",
            3 * pixels
        );
        for (p, rgb) in frame.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[c * pixels + p] =
                    (f32::from(rgb[c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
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

    /// Adds uniform noise in [-0.2, 0.2] to every parameter (normalisation away from identity).
    struct Perturb<'a>(&'a Device);

    impl burn::module::ModuleMapper for Perturb<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.map(|t| {
                let noise = Tensor::random(t.shape(), Distribution::Uniform(-0.2, 0.2), self.0);
                t + noise
            })
        }
    }

    /// Random BatchNorm statistics, so folding has something to fold.
    fn randomise_batch_norms(net: ResNet, device: &Device) -> ResNet {
        use burn::module::RunningState;
        let mut net = net.map(&mut Perturb(device));
        let randomise_stats = |norm: &mut Norm| {
            let Norm::Batch(bn) = norm else { return };
            let [n] = bn.gamma.dims();
            bn.running_mean =
                RunningState::new(Tensor::random([n], Distribution::Uniform(-0.5, 0.5), device));
            bn.running_var =
                RunningState::new(Tensor::random([n], Distribution::Uniform(0.5, 2.0), device));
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
        let config = ResNetConfig::new([1, 2, 1, 1], [4, 8, 8, 16]);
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
        assert!(
            net.layer1[0].downsample.is_none(),
            "stage 1 keeps the stem's width and resolution"
        );
        assert!(net.layer2[0].downsample.is_some(), "a stage's first block halves and widens");
        assert!(net.layer2[1].downsample.is_none());
    }

    #[test]
    fn seeded_init_is_reproducible_and_scaled_by_fan_out() {
        let device = device();
        let config = ResNetConfig::new([1, 1, 1, 1], [8, 16, 16, 32]);
        let flat = |net: &ResNet| {
            net.layer2[0].conv2.weight.val().into_data().try_to_vec::<f32>().unwrap()
        };
        let (a, b, c) = (
            config.init_seeded(7, &device),
            config.init_seeded(7, &device),
            config.init_seeded(8, &device),
        );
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
        let config = ResNetConfig::new([2, 1, 1, 1], [4, 8, 8, 16]);
        let net = randomise_batch_norms(config.init(&device), &device);
        let images = Tensor::random([2, 3, 48, 48], Distribution::Normal(0.0, 1.0), &device);
        let reference = net.forward(images.clone()).into_data();
        let folded = net.to_frozen().forward(images).into_data();
        folded.assert_approx_eq::<f32>(&reference, burn::tensor::Tolerance::absolute(1e-4));
    }

    #[test]
    fn hil_serl_layout_pads_strided_layers_same_and_keeps_group_norm_when_frozen() {
        let device = device();
        let config =
            ResNetConfig::new([1, 1, 1, 1], [4, 8, 8, 16]).with_layout(ResNetLayout::HilSerl);
        let net = config.init(&device);
        assert!(matches!(net.bn1, Norm::Group(ref gn) if gn.num_groups == HIL_SERL_GROUPS));
        assert_eq!(net.layer2[0].conv1.padding, PaddingConfig2d::Same);
        assert_eq!(
            net.layer1[0].conv1.padding,
            PaddingConfig2d::Explicit(1, 1, 1, 1),
            "stride 1: 1 each side either way"
        );
        assert_eq!(
            net.conv1.padding,
            PaddingConfig2d::Explicit(3, 3, 3, 3),
            "HIL-SERL pads its stem by 3, as torchvision"
        );
        let net = net.map(&mut Perturb(&device));
        for size in [32, 37, 48] {
            let images =
                Tensor::random([2, 3, size, size], Distribution::Normal(0.0, 1.0), &device);
            let out = net.forward(images.clone());
            let n = config.output_size(size);
            assert_eq!(out.dims(), [2, 16, n, n], "input {size}");
            net.to_frozen()
                .forward(images)
                .into_data()
                .assert_approx_eq::<f32>(&out.into_data(), burn::tensor::Tolerance::absolute(1e-5));
        }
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
            white_r,
            black_r,
            black_r,
            white_r, // R plane: pixels 0 and 3 are 255
            (1.0 - 0.456) / 0.224,
            black_g,
            black_g,
            black_g, // G plane: pixel 0 only
            white_b,
            -0.406 / 0.225,
            -0.406 / 0.225,
            -0.406 / 0.225, // B plane
        ];
        TensorData::from(v.as_slice()).assert_approx_eq::<f32>(
            &TensorData::from(expected.as_slice()),
            burn::tensor::Tolerance::absolute(1e-6),
        );
    }
}
