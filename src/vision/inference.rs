//! The frozen backbone's CPU inference path: the same function as [`FrozenResNet::forward`],
//! computed channels-last (NHWC) from end to end.
//!
//! Camera frames arrive as rows of RGB pixels, which is already channels-last, so the frames
//! are normalised straight into the layout the convolutions want, and no layer converts
//! between layouts: each convolution is one im2col into a scratch buffer and one `gemm` call
//! (the crate burn's CPU backend multiplies with) per run of consecutive images of a batch
//! with at least [`MIN_GEMM_ROWS`] output pixels (one image early on, many in the 4 x 4 late
//! layers, whose large weight matrices would otherwise be streamed once per image), whose
//! output buffer starts as the bias (plus the block's shortcut, for a block's second
//! convolution), with the ReLU applied in the same pass that reads it back. A 1x1 stride-1 convolution multiplies the map itself. Burn's own
//! convolution converts NCHW to NHWC and back around every layer and measured about half of
//! PyTorch's speed on one thread (`cargo bench --bench vision`); this path is what the actor
//! runs on every frame.
//!
//! A GroupNorm layer (HIL-SERL's layout) normalises each image's gemm output in place before
//! the shortcut and the ReLU; "SAME" padding is computed per input size, as burn's.
//!
//! The output is the feature map in burn's NCHW order (`[C, H, W]` per image), so the pooling
//! heads read it exactly as they read the burn network's.

use burn::nn::{GroupNorm, PaddingConfig2d};

use super::resnet::{FrozenConv, FrozenResNet, IMAGENET_MEAN, IMAGENET_STD};

/// A batch of images' activations, channels-last, image after image:
/// `data[((i * height + y) * width + x) * channels + c]`.
#[derive(Debug, Clone, PartialEq)]
struct Map {
    images: usize,
    height: usize,
    width: usize,
    channels: usize,
    data: Vec<f32>,
}

impl Map {
    fn pixels(&self) -> usize {
        self.height * self.width
    }

    /// Image `i`'s values.
    fn image(&self, i: usize) -> &[f32] {
        let len = self.pixels() * self.channels;
        &self.data[i * len..(i + 1) * len]
    }
}

/// The fewest im2col rows one gemm call multiplies: a convolution batches that many output
/// pixels of consecutive images into one call, so a late layer's weight matrix (up to
/// 4,608 x 512 in ResNet-18) is read once per ~1,000 rows rather than once per image's 16.
const MIN_GEMM_ROWS: usize = 1024;

/// `dst += lhs * rhs` for row-major `lhs` (`rows` x `depth`), `rhs` (`depth` x `cols`) and
/// `dst` (`rows` x `cols`), on the calling thread.
pub(crate) fn gemm_accumulate(
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    rows: usize,
    depth: usize,
    cols: usize,
) {
    assert!(
        dst.len() >= rows * cols && lhs.len() >= rows * depth && rhs.len() >= depth * cols,
        "matrices smaller than their sizes"
    );
    // SAFETY: the assert above: every pointer covers its matrix with the strides given (dst
    // row stride `cols`, lhs `depth`, rhs `cols`, unit column strides).
    unsafe {
        gemm::gemm(
            rows,
            cols,
            depth,
            dst.as_mut_ptr(),
            1,
            cols as isize,
            true,
            lhs.as_ptr(),
            1,
            depth as isize,
            rhs.as_ptr(),
            1,
            cols as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// How a layer pads each edge of its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Padding {
    /// The same number of pixels on every side (torchvision).
    Symmetric(usize),
    /// Flax's / TensorFlow's "SAME": just enough for `ceil(n / stride)` outputs, the odd pixel
    /// after (bottom, right) rather than before.
    Same,
}

impl Padding {
    fn of(padding: &PaddingConfig2d) -> Self {
        match *padding {
            PaddingConfig2d::Explicit(top, left, bottom, right)
                if top == left && top == bottom && top == right =>
            {
                Padding::Symmetric(top)
            }
            PaddingConfig2d::Valid => Padding::Symmetric(0),
            PaddingConfig2d::Same => Padding::Same,
            ref other => panic!("symmetric or SAME padding only, got {other:?}"),
        }
    }

    /// (before, after) for an input of `size` under a `kernel`-wide window moving by `stride`.
    fn pairs(&self, size: usize, kernel: usize, stride: usize) -> (usize, usize) {
        match *self {
            Padding::Symmetric(p) => (p, p),
            Padding::Same => {
                let total = ((size.div_ceil(stride) - 1) * stride + kernel).saturating_sub(size);
                (total / 2, total - total / 2)
            }
        }
    }

    /// Outputs of a `kernel`-wide window moving by `stride` over `size` inputs, and the
    /// padding before the first.
    fn output(&self, size: usize, kernel: usize, stride: usize) -> (usize, usize) {
        let (before, after) = self.pairs(size, kernel, stride);
        ((size + before + after - kernel) / stride + 1, before)
    }
}

/// GroupNorm's parameters: each image's channels in `groups` consecutive groups, each group
/// normalised by its own mean and variance over positions and channels, then scaled per channel.
#[derive(Debug, Clone)]
struct GroupNormLayer {
    groups: usize,
    epsilon: f64,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl GroupNormLayer {
    fn from_burn(gn: &GroupNorm) -> Self {
        let values = |p: &Option<burn::module::Param<burn::tensor::Tensor<1>>>, fill: f32| match p {
            Some(p) => p
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("float parameters"),
            None => vec![fill; gn.num_channels],
        };
        Self {
            groups: gn.num_groups,
            epsilon: gn.epsilon,
            gamma: values(&gn.gamma, 1.0),
            beta: values(&gn.beta, 0.0),
        }
    }

    /// Normalises one image's channels-last values in place.
    fn apply(&self, image: &mut [f32]) {
        let channels = self.gamma.len();
        let per_group = channels / self.groups;
        let count = (image.len() / channels * per_group) as f64;
        for g in 0..self.groups {
            let span = g * per_group..(g + 1) * per_group;
            let (mut sum, mut squares) = (0.0f64, 0.0f64);
            for px in image.chunks_exact(channels) {
                for &v in &px[span.clone()] {
                    sum += f64::from(v);
                    squares += f64::from(v) * f64::from(v);
                }
            }
            let mean = sum / count;
            let inv_std = 1.0 / ((squares / count - mean * mean).max(0.0) + self.epsilon).sqrt();
            let scale: Vec<f32> =
                span.clone().map(|c| (f64::from(self.gamma[c]) * inv_std) as f32).collect();
            let shift: Vec<f32> = span
                .clone()
                .map(|c| {
                    (f64::from(self.beta[c]) - mean * f64::from(self.gamma[c]) * inv_std) as f32
                })
                .collect();
            for px in image.chunks_exact_mut(channels) {
                for ((v, a), b) in px[span.clone()].iter_mut().zip(&scale).zip(&shift) {
                    *v = *v * a + b;
                }
            }
        }
    }
}

/// A frozen convolution (BatchNorm folded in, or followed by its GroupNorm), weights as the
/// `[kernel * kernel * c_in, c_out]` matrix that multiplies an im2col row (row index
/// `(ky * kernel + kx) * c_in + c`).
#[derive(Debug, Clone)]
struct ConvLayer {
    kernel: usize,
    stride: usize,
    padding: Padding,
    in_channels: usize,
    out_channels: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
    group_norm: Option<GroupNormLayer>,
}

impl ConvLayer {
    /// The convolution's own geometry: its stride and (symmetric or SAME) padding.
    fn from_frozen(frozen: &FrozenConv) -> Self {
        let conv = &frozen.conv;
        let [out_channels, in_channels, kernel, kernel_w] = conv.weight.dims();
        assert_eq!(kernel, kernel_w, "square kernels only");
        let [stride, stride_w] = conv.stride;
        assert_eq!(stride, stride_w, "equal strides only");
        let padding = Padding::of(&conv.padding);
        let oihw = conv
            .weight
            .val()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("float weights");
        let mut weight = vec![0.0f32; kernel * kernel * in_channels * out_channels];
        for o in 0..out_channels {
            for i in 0..in_channels {
                for ky in 0..kernel {
                    for kx in 0..kernel {
                        let row = (ky * kernel + kx) * in_channels + i;
                        weight[row * out_channels + o] =
                            oihw[((o * in_channels + i) * kernel + ky) * kernel + kx];
                    }
                }
            }
        }
        let bias = match &conv.bias {
            Some(bias) => {
                bias.val().into_data().convert::<f32>().try_into_vec::<f32>().expect("float bias")
            }
            None => vec![0.0; out_channels],
        };
        let group_norm = frozen.group_norm.as_ref().map(GroupNormLayer::from_burn);
        Self { kernel, stride, padding, in_channels, out_channels, weight, bias, group_norm }
    }

    /// Outputs along an axis of `size` inputs, and the padding before the first.
    fn output(&self, size: usize) -> (usize, usize) {
        self.padding.output(size, self.kernel, self.stride)
    }

    /// `relu(norm(conv(x) + bias) + shortcut)` (ReLU when `relu`, the norm when GroupNorm
    /// follows) for every image of the batch: one gemm per run of consecutive images with at
    /// least [`MIN_GEMM_ROWS`] output pixels.
    fn forward(&self, x: &Map, shortcut: Option<&Map>, relu: bool, scratch: &mut Vec<f32>) -> Map {
        debug_assert_eq!(x.channels, self.in_channels);
        let (height, width) = (self.output(x.height).0, self.output(x.width).0);
        let pixels = height * width;
        let mut out = Vec::with_capacity(x.images * pixels * self.out_channels);
        // Without a norm the shortcut starts in the output buffer; a norm must see the
        // convolution alone, so the shortcut is added after it.
        let (initial_shortcut, late_shortcut) =
            if self.group_norm.is_some() { (None, shortcut) } else { (shortcut, None) };
        match initial_shortcut {
            Some(s) => {
                debug_assert_eq!(
                    (s.images, s.height, s.width, s.channels),
                    (x.images, height, width, self.out_channels)
                );
                out.extend(
                    s.data
                        .chunks_exact(self.out_channels)
                        .flat_map(|px| px.iter().zip(&self.bias).map(|(a, b)| a + b)),
                );
            }
            None => (0..x.images * pixels).for_each(|_| out.extend_from_slice(&self.bias)),
        }
        let depth = self.kernel * self.kernel * self.in_channels;
        let pointwise = self.kernel == 1
            && self.stride == 1
            && self.output(x.height).1 == 0
            && self.output(x.width).1 == 0;
        let per_gemm =
            if pointwise { x.images } else { MIN_GEMM_ROWS.div_ceil(pixels).min(x.images) };
        for first in (0..x.images).step_by(per_gemm.max(1)) {
            let images = per_gemm.min(x.images - first);
            let rows = images * pixels;
            let lhs: &[f32] = if pointwise {
                &x.data[first * pixels * depth..(first + images) * pixels * depth]
            } else {
                self.im2col(x, first..first + images, height, width, scratch);
                scratch
            };
            let dst = &mut out
                [first * pixels * self.out_channels..(first + images) * pixels * self.out_channels];
            gemm_accumulate(dst, lhs, &self.weight, rows, depth, self.out_channels);
        }
        if let Some(norm) = &self.group_norm {
            out.chunks_exact_mut(pixels * self.out_channels).for_each(|image| norm.apply(image));
        }
        if let Some(s) = late_shortcut {
            debug_assert_eq!(
                (s.images, s.height, s.width, s.channels),
                (x.images, height, width, self.out_channels)
            );
            out.iter_mut().zip(&s.data).for_each(|(v, s)| *v += s);
        }
        if relu {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        Map { images: x.images, height, width, channels: self.out_channels, data: out }
    }

    /// Rows of `kernel * kernel * c_in` input values under each output pixel of the images in
    /// `images`, image after image, zero outside.
    fn im2col(
        &self,
        x: &Map,
        images: std::ops::Range<usize>,
        height: usize,
        width: usize,
        scratch: &mut Vec<f32>,
    ) {
        let (c, k) = (x.channels, self.kernel);
        let (pad_y, pad_x) = (self.output(x.height).1 as isize, self.output(x.width).1 as isize);
        scratch.clear();
        scratch.resize(images.len() * height * width * k * k * c, 0.0);
        let mut row = 0;
        for image in images {
            let input = x.image(image);
            for oy in 0..height {
                for ox in 0..width {
                    for ky in 0..k {
                        let iy = (oy * self.stride + ky) as isize - pad_y;
                        for kx in 0..k {
                            let ix = (ox * self.stride + kx) as isize - pad_x;
                            let dst = row + (ky * k + kx) * c;
                            if iy >= 0
                                && ix >= 0
                                && (iy as usize) < x.height
                                && (ix as usize) < x.width
                            {
                                let src = (iy as usize * x.width + ix as usize) * c;
                                scratch[dst..dst + c].copy_from_slice(&input[src..src + c]);
                            }
                        }
                    }
                    row += k * k * c;
                }
            }
        }
    }
}

/// 3x3 max pool, stride 2, padded as `padding` says (padding never wins), image by image.
fn max_pool(x: &Map, padding: Padding) -> Map {
    let ((height, pad_y), (width, pad_x)) =
        (padding.output(x.height, 3, 2), padding.output(x.width, 3, 2));
    let (pad_y, pad_x, c) = (pad_y as isize, pad_x as isize, x.channels);
    let mut data = vec![f32::NEG_INFINITY; x.images * height * width * c];
    for (image, out) in data.chunks_exact_mut(height * width * c).enumerate() {
        let input = x.image(image);
        for oy in 0..height {
            for ox in 0..width {
                let dst = (oy * width + ox) * c;
                for ky in 0..3 {
                    let iy = (oy * 2 + ky) as isize - pad_y;
                    for kx in 0..3 {
                        let ix = (ox * 2 + kx) as isize - pad_x;
                        if iy >= 0 && ix >= 0 && (iy as usize) < x.height && (ix as usize) < x.width
                        {
                            let src = (iy as usize * x.width + ix as usize) * c;
                            for (d, s) in out[dst..dst + c].iter_mut().zip(&input[src..src + c]) {
                                *d = d.max(*s);
                            }
                        }
                    }
                }
            }
        }
    }
    Map { images: x.images, height, width, channels: c, data }
}

#[derive(Debug, Clone)]
struct Block {
    conv1: ConvLayer,
    conv2: ConvLayer,
    downsample: Option<ConvLayer>,
}

/// A [`FrozenResNet`] as plain buffers, run channels-last on the calling thread.
#[derive(Debug, Clone)]
pub struct CpuResNet {
    stem: ConvLayer,
    pool_padding: Padding,
    blocks: Vec<Block>,
}

impl CpuResNet {
    pub fn new(net: &FrozenResNet) -> Self {
        let (stem, pool, blocks) = net.layers();
        let [kernel, kernel_w] = pool.kernel_size;
        assert!(
            kernel == 3 && kernel_w == 3 && pool.stride == [2, 2],
            "a ResNet's 3x3 stride-2 max pool"
        );
        let blocks = blocks
            .iter()
            .map(|(conv1, conv2, downsample)| Block {
                conv1: ConvLayer::from_frozen(conv1),
                conv2: ConvLayer::from_frozen(conv2),
                downsample: downsample.map(ConvLayer::from_frozen),
            })
            .collect();
        Self {
            stem: ConvLayer::from_frozen(stem),
            pool_padding: Padding::of(&pool.padding),
            blocks,
        }
    }

    /// The same network cut after its first `blocks` residual blocks (stage 2 of ResNet-10
    /// is `truncated(2)`): a finer, earlier feature map.
    pub fn truncated(&self, blocks: usize) -> Self {
        assert!(
            blocks <= self.blocks.len(),
            "the network has {} blocks, cannot keep {blocks}",
            self.blocks.len()
        );
        Self {
            stem: self.stem.clone(),
            pool_padding: self.pool_padding,
            blocks: self.blocks[..blocks].to_vec(),
        }
    }

    /// Residual blocks in the network.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Channels of the feature map.
    pub fn output_channels(&self) -> usize {
        self.blocks.last().map_or(self.stem.out_channels, |b| b.conv2.out_channels)
    }

    fn forward_map(&self, images: Map) -> Map {
        let mut scratch = Vec::new();
        let mut x =
            max_pool(&self.stem.forward(&images, None, true, &mut scratch), self.pool_padding);
        for block in &self.blocks {
            let out = block.conv1.forward(&x, None, true, &mut scratch);
            let shortcut = match &block.downsample {
                Some(conv) => conv.forward(&x, None, false, &mut scratch),
                None => x,
            };
            x = block.conv2.forward(&out, Some(&shortcut), true, &mut scratch);
        }
        x
    }

    /// The network over `inputs`, [`FRAMES_PER_PASS`] images per pass: `image` appends one
    /// input's channels-last values to the pass's buffer. The maps, one batch per pass.
    fn forward_batches<T>(
        &self,
        inputs: &[T],
        size_px: usize,
        mut image: impl FnMut(&T, &mut Vec<f32>),
    ) -> Vec<Map> {
        inputs
            .chunks(FRAMES_PER_PASS)
            .map(|group| {
                let mut data = Vec::with_capacity(group.len() * 3 * size_px * size_px);
                for input in group {
                    image(input, &mut data);
                }
                self.forward_map(Map {
                    images: group.len(),
                    height: size_px,
                    width: size_px,
                    channels: 3,
                    data,
                })
            })
            .collect()
    }

    /// One normalised image given channels-first (`[3, H, W]`, as burn's input), its feature
    /// map channels-first (`[C, H', W']`). For checks against the burn network.
    pub fn forward_chw(
        &self,
        image: &[f32],
        height: usize,
        width: usize,
    ) -> (Vec<f32>, [usize; 3]) {
        let pixels = height * width;
        assert_eq!(image.len(), 3 * pixels, "a [3, {height}, {width}] image");
        let data = (0..pixels).flat_map(|p| (0..3).map(move |c| image[c * pixels + p])).collect();
        let map = self.forward_map(Map { images: 1, height, width, channels: 3, data });
        (to_chw(&map, 0), map_shape(&map))
    }

    /// One RGB frame (rows of RGB bytes, `size_px` square), ImageNet-normalised on the way in:
    /// its feature map channels-first (`[C, H', W']` flattened), with that shape.
    pub fn forward_frame(&self, rgb: &[u8], size_px: usize) -> (Vec<f32>, [usize; 3]) {
        let (mut maps, shape) = self.forward_frames(&[rgb], size_px);
        (maps.pop().expect("one frame, one map"), shape)
    }

    /// Many RGB frames of one size, batched ([`FRAMES_PER_PASS`] per pass, so the late layers'
    /// gemms see many images' rows at once): each frame's feature map as [`Self::forward_frame`]
    /// gives it, and their shape.
    pub fn forward_frames(&self, frames: &[&[u8]], size_px: usize) -> (Vec<Vec<f32>>, [usize; 3]) {
        let maps = self.frame_maps(frames, size_px);
        let shape = maps.first().map_or([self.output_channels(), 0, 0], map_shape);
        (maps.iter().flat_map(|m| (0..m.images).map(move |i| to_chw(m, i))).collect(), shape)
    }

    /// [`Self::forward_frames`] with each map channels-last (`[H', W', C]` flattened: one row
    /// of C values per position), as computed, and its shape `[C, H', W']`.
    pub fn forward_frames_channels_last(
        &self,
        frames: &[&[u8]],
        size_px: usize,
    ) -> (Vec<Vec<f32>>, [usize; 3]) {
        let maps = self.frame_maps(frames, size_px);
        let shape = maps.first().map_or([self.output_channels(), 0, 0], map_shape);
        (maps.iter().flat_map(|m| (0..m.images).map(move |i| m.image(i).to_vec())).collect(), shape)
    }

    /// RGB frames ImageNet-normalised on the way in, through the network, in passes.
    fn frame_maps(&self, frames: &[&[u8]], size_px: usize) -> Vec<Map> {
        let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let offset: [f32; 3] = std::array::from_fn(|c| IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        self.forward_batches(frames, size_px, |rgb, data| {
            assert_eq!(rgb.len(), 3 * size_px * size_px, "a {size_px} x {size_px} RGB frame");
            data.extend(
                rgb.chunks_exact(3)
                    .flat_map(|px| (0..3).map(move |c| f32::from(px[c]) * scale[c] - offset[c])),
            );
        })
    }
}

/// Images per batched pass of [`CpuResNet::forward_frames`] and
/// [`CpuResNet::residual_features`]: enough that a 4 x 4 late layer's gemm gets
/// [`MIN_GEMM_ROWS`] rows, few enough that a 128 px pass's largest buffer (the stem's
/// output) stays near 70 MB.
pub const FRAMES_PER_PASS: usize = 64;

impl CpuResNet {
    /// The progress model's image feature (paper Eq. 2, g_res(I_t - I_0)): the residual of two
    /// frames of one camera, scaled as the normalised frames' difference (the ImageNet means
    /// cancel: (I_t - I_0) / (255 std) per channel), through the network, averaged over the
    /// feature map's positions (torchvision's global pooling): `output_channels` values.
    pub fn residual_feature(&self, frame_t: &[u8], frame_0: &[u8], size_px: usize) -> Vec<f32> {
        self.residual_features(&[frame_t], frame_0, size_px).pop().expect("one frame, one feature")
    }

    /// [`Self::residual_feature`] of every frame against `frame_0`, batched.
    pub fn residual_features(
        &self,
        frames_t: &[&[u8]],
        frame_0: &[u8],
        size_px: usize,
    ) -> Vec<Vec<f32>> {
        assert_eq!(frame_0.len(), 3 * size_px * size_px, "a {size_px} x {size_px} RGB frame");
        let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let maps = self.forward_batches(frames_t, size_px, |frame_t, data| {
            assert_eq!(frame_t.len(), frame_0.len(), "two frames of one camera");
            data.extend(frame_t.chunks_exact(3).zip(frame_0.chunks_exact(3)).flat_map(|(a, b)| {
                (0..3).map(move |c| (f32::from(a[c]) - f32::from(b[c])) * scale[c])
            }));
        });
        maps.iter().flat_map(|m| (0..m.images).map(move |i| global_average(m, i))).collect()
    }
}

/// Per-channel mean over image `i`'s positions.
fn global_average(map: &Map, i: usize) -> Vec<f32> {
    let mut sums = vec![0.0f32; map.channels];
    for px in map.image(i).chunks_exact(map.channels) {
        for (s, v) in sums.iter_mut().zip(px) {
            *s += v;
        }
    }
    let positions = map.pixels() as f32;
    sums.iter().map(|s| s / positions).collect()
}

fn map_shape(map: &Map) -> [usize; 3] {
    [map.channels, map.height, map.width]
}

/// Image `i`'s map channels-first (`[C, H, W]` flattened).
fn to_chw(map: &Map, i: usize) -> Vec<f32> {
    let pixels = map.pixels();
    let image = map.image(i);
    let mut out = vec![0.0; image.len()];
    for (p, px) in image.chunks_exact(map.channels).enumerate() {
        for (c, v) in px.iter().enumerate() {
            out[c * pixels + p] = *v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::resnet::{ResNetConfig, ResNetLayout, normalise_frames};
    use burn::tensor::{Device, Distribution, Tensor, TensorData, Tolerance};

    fn compare(config: ResNetConfig, size: usize) {
        let device = Device::flex();
        let frozen = config.init(&device).to_frozen();
        let fast = CpuResNet::new(&frozen);
        let image =
            Tensor::<4>::random([1, 3, size, size], Distribution::Normal(0.0, 1.0), &device);
        let expected = frozen.forward(image.clone()).into_data();
        let input = image.into_data().try_into_vec::<f32>().unwrap();
        let (values, shape) = fast.forward_chw(&input, size, size);
        assert_eq!(expected.shape().to_vec(), [1, shape[0], shape[1], shape[2]]);
        TensorData::new(values, expected.shape().to_vec())
            .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
    }

    #[test]
    fn matches_burn_on_a_narrow_resnet18_layout() {
        compare(ResNetConfig::new([2, 2, 2, 2], [4, 8, 16, 32]), 48);
    }

    #[test]
    fn matches_burn_on_odd_sizes_and_unequal_widths() {
        // 37 px: every stride-2 layer sees an odd size; widths change at every stage.
        compare(ResNetConfig::new([1, 1, 2, 1], [8, 12, 20, 24]), 37);
    }

    #[test]
    fn matches_burn_with_group_norm_and_same_padding() {
        // HIL-SERL's layout: even sizes pad strided layers after only, odd ones on both sides.
        for size in [48, 37] {
            compare(
                ResNetConfig::new([1, 1, 1, 1], [8, 12, 16, 24]).with_layout(ResNetLayout::HilSerl),
                size,
            );
        }
    }

    #[test]
    fn residual_features_pool_the_residual_image_through_the_network() {
        let device = Device::flex();
        let frozen =
            ResNetConfig::new([1, 1, 1, 1], [4, 8, 8, 16]).init_seeded(3, &device).to_frozen();
        let fast = CpuResNet::new(&frozen);
        let frame_0: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let frame_t: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 11 % 256) as u8).collect();
        // The same by hand: the residual image, channels first, through the network, then the
        // mean of each channel over the map's positions.
        let pixels = 32 * 32;
        let mut image = vec![0.0f32; 3 * pixels];
        for p in 0..pixels {
            for c in 0..3 {
                image[c * pixels + p] = (f32::from(frame_t[3 * p + c])
                    - f32::from(frame_0[3 * p + c]))
                    / (255.0 * IMAGENET_STD[c]);
            }
        }
        let (map, [channels, h, w]) = fast.forward_chw(&image, 32, 32);
        let expected: Vec<f32> = (0..channels)
            .map(|c| map[c * h * w..(c + 1) * h * w].iter().sum::<f32>() / (h * w) as f32)
            .collect();
        let got = fast.residual_feature(&frame_t, &frame_0, 32);
        assert_eq!(got.len(), 16);
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).abs() < 1e-5, "{got:?} vs {expected:?}");
        }
        // No change since the first frame: the residual image is zero, whatever the frame.
        assert_eq!(
            fast.residual_feature(&frame_t, &frame_t, 32),
            fast.residual_feature(&frame_0, &frame_0, 32)
        );
    }

    /// A batched pass gives every frame the map (and residual feature) of its own pass (within
    /// float rounding), across a pass boundary and on sizes where the late layers' rows per image differ.
    #[test]
    fn batched_frames_match_frames_one_at_a_time() {
        let device = Device::flex();
        let config = ResNetConfig::new([1, 1, 2, 1], [8, 12, 20, 24]);
        for layout in [ResNetLayout::Torchvision, ResNetLayout::HilSerl] {
            let fast =
                CpuResNet::new(&config.with_layout(layout).init_seeded(5, &device).to_frozen());
            check_batched_against_single(&fast);
        }
    }

    /// GroupNorm normalises each image by its own statistics: batching must not mix them.
    fn check_batched_against_single(fast: &CpuResNet) {
        let size = 37;
        let frames: Vec<Vec<u8>> = (0..FRAMES_PER_PASS + 3)
            .map(|f| (0..3 * size * size).map(|i| ((i * 31 + f * 17) % 256) as u8).collect())
            .collect();
        let refs: Vec<&[u8]> = frames.iter().map(Vec::as_slice).collect();
        let (batched, shape) = fast.forward_frames(&refs, size);
        assert_eq!(batched.len(), frames.len());
        for (frame, map) in frames.iter().zip(&batched) {
            let (single, single_shape) = fast.forward_frame(frame, size);
            assert_eq!(single_shape, shape);
            let worst = single.iter().zip(map).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "batched and single maps differ by {worst}");
        }
        let residuals = fast.residual_features(&refs, &frames[0], size);
        for (frame, feature) in frames.iter().zip(&residuals) {
            let single = fast.residual_feature(frame, &frames[0], size);
            let worst =
                single.iter().zip(feature).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "batched and single residual features differ by {worst}");
        }
        assert!(fast.forward_frames(&[], size).0.is_empty());
    }

    #[test]
    fn frames_are_normalised_as_the_burn_path_does() {
        let device = Device::flex();
        let frozen = ResNetConfig::new([1, 1, 1, 1], [4, 8, 8, 16]).init(&device).to_frozen();
        let fast = CpuResNet::new(&frozen);
        let frame: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let expected = frozen.forward(normalise_frames(&[&frame], 32, &device)).into_data();
        let (values, _) = fast.forward_frame(&frame, 32);
        TensorData::new(values, expected.shape().to_vec())
            .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
        assert_eq!(fast.output_channels(), 16);
    }
}
