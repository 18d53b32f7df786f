//! Neural-network building blocks shared by the learned models (SAC's actor and critics, the
//! grasp critic, the progress model, the pixel encoder's heads), and the burn backend they run
//! on (`device`).

pub mod device;
pub mod fused;
mod normalizer;

use burn::module::{Module, Param};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand::rngs::StdRng;

pub use normalizer::Normalizer;

/// A linear layer initialised from `rng` (not burn's process-wide generator, which concurrent
/// runs in one process would share): weight and bias ~ U(-1/sqrt(d_in), 1/sqrt(d_in)), the
/// PyTorch/burn default.
pub fn linear(d_input: usize, d_output: usize, rng: &mut StdRng, device: &Device) -> Linear {
    let bound = 1.0 / (d_input as f32).sqrt();
    let mut uniform = |shape: Vec<usize>| {
        let count = shape.iter().product();
        let values: Vec<f32> = (0..count).map(|_| rng.random_range(-bound..=bound)).collect();
        TensorData::new(values, shape)
    };
    let mut layer =
        LinearConfig::new(d_input, d_output).with_initializer(Initializer::Zeros).init(device);
    layer.weight = Param::from_tensor(Tensor::from_data(uniform(vec![d_input, d_output]), device));
    layer.bias = Some(Param::from_tensor(Tensor::from_data(uniform(vec![d_output]), device)));
    layer
}

/// tanh as 1 - 2 / (exp(2x) + 1): the same function, built from ops that are vectorised on
/// the CPU backends (their native tanh is scalar libm, the learner's biggest cost when
/// profiled). Exact limits: exp overflow gives 1, underflow gives -1.
pub fn tanh(x: Tensor<2>) -> Tensor<2> {
    let e = (x * 2.0).exp();
    (e + 1.0).recip() * (-2.0) + 1.0
}

/// Linear -> LayerNorm -> tanh, repeated (each layer one fused op where the backend has it).
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    norms: Vec<LayerNorm>,
}

impl Mlp {
    pub fn new(input_dim: usize, hidden_dims: &[usize], rng: &mut StdRng, device: &Device) -> Self {
        let mut layers = Vec::new();
        let mut norms = Vec::new();
        let mut width = input_dim;
        for &hidden in hidden_dims {
            layers.push(linear(width, hidden, rng, device));
            norms.push(
                LayerNormConfig::new(hidden).with_epsilon(fused::LAYER_NORM_EPSILON).init(device),
            );
            width = hidden;
        }
        Self { layers, norms }
    }

    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for (layer, norm) in self.layers.iter().zip(&self.norms) {
            x = fused::layer(x, layer, norm);
        }
        x
    }
}

/// The one value of a single-element tensor.
pub fn scalar<const D: usize>(t: Tensor<D>) -> f32 {
    t.into_data().try_to_vec::<f32>().expect("float tensor")[0]
}

/// Rows (each `cols` wide) as a [rows, cols] tensor.
pub fn matrix(data: Vec<f32>, cols: usize, device: &Device) -> Tensor<2> {
    let rows = data.len() / cols.max(1);
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The fused path takes LayerNorm's epsilon from `fused::LAYER_NORM_EPSILON`; an Mlp built
    /// with any other epsilon would drift from burn's composed ops by about 1e-5 here.
    #[test]
    fn the_mlp_forward_equals_the_composed_layers() {
        let device = Device::flex();
        let mut rng = StdRng::seed_from_u64(1);
        let mlp = Mlp::new(10, &[64, 64], &mut rng, &device);
        let values: Vec<f32> = (0..32 * 10).map(|_| rng.random_range(-2.0..2.0)).collect();
        let x = Tensor::<2>::from_data(TensorData::new(values, [32, 10]), &device);
        let composed = mlp
            .layers
            .iter()
            .zip(&mlp.norms)
            .fold(x.clone(), |x, (l, n)| fused::layer_unfused(x, l, n));
        let fused = mlp.forward(x);
        let difference = (fused - composed).abs().max().into_data().try_to_vec::<f32>().unwrap()[0];
        assert!(difference < 2e-6, "max difference {difference}");
    }
}
