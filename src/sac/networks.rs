//! The SAC networks (paper appendix, "Network architecture"): MLPs of 256 x 2 with LayerNorm and
//! tanh, a tanh-squashed Gaussian actor, an ensemble of Q critics on (state, action), and the
//! learned temperature.

use burn::module::{Module, Param};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand::rngs::StdRng;

/// A linear layer initialised from `rng` (not burn's process-wide generator, which concurrent
/// runs in one process would share): weight and bias ~ U(-1/sqrt(d_in), 1/sqrt(d_in)), the
/// PyTorch/burn default.
pub(crate) fn linear(d_input: usize, d_output: usize, rng: &mut StdRng, device: &Device) -> Linear {
    let bound = 1.0 / (d_input as f32).sqrt();
    let mut uniform = |shape: Vec<usize>| {
        let count = shape.iter().product();
        let values: Vec<f32> = (0..count).map(|_| rng.random_range(-bound..=bound)).collect();
        TensorData::new(values, shape)
    };
    let mut layer = LinearConfig::new(d_input, d_output).with_initializer(Initializer::Zeros).init(device);
    layer.weight = Param::from_tensor(Tensor::from_data(uniform(vec![d_input, d_output]), device));
    layer.bias = Some(Param::from_tensor(Tensor::from_data(uniform(vec![d_output]), device)));
    layer
}

/// tanh as 1 - 2 / (exp(2x) + 1): the same function, built from ops that are vectorised on
/// the CPU backends (their native tanh is scalar libm, the notes' biggest cost). Exact limits:
/// exp overflow gives 1, underflow gives -1.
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
            norms.push(LayerNormConfig::new(hidden).with_epsilon(super::fused::LAYER_NORM_EPSILON).init(device));
            width = hidden;
        }
        Self { layers, norms }
    }

    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for (layer, norm) in self.layers.iter().zip(&self.norms) {
            x = super::fused::layer(x, layer, norm);
        }
        x
    }
}

/// pi(a|s): a Gaussian over pre-squash actions u with mean mu(s) and std exp(log_std(s)),
/// squashed by tanh. log_std is clipped to [log_std_min, log_std_max] (as HIL-SERL does), so a
/// fresh network starts near std 1.
#[derive(Module, Debug)]
pub struct Actor {
    trunk: Mlp,
    mean: Linear,
    log_std: Linear,
    log_std_min: f64,
    log_std_max: f64,
}

impl Actor {
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        log_std_range: [f64; 2],
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        let last = *hidden.last().expect("at least one hidden layer");
        Self {
            trunk: Mlp::new(state_dim, hidden, rng, device),
            mean: linear(last, action_dim, rng, device),
            log_std: linear(last, action_dim, rng, device),
            log_std_min: log_std_range[0],
            log_std_max: log_std_range[1],
        }
    }

    /// (mu, log_std), each [batch, action_dim].
    pub fn forward(&self, state: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let h = self.trunk.forward(state);
        let mean = self.mean.forward(h.clone());
        let log_std = self.log_std.forward(h).clamp(self.log_std_min, self.log_std_max);
        (mean, log_std)
    }
}

/// Q(s, a): the MLP on the concatenation of state and action, one output.
#[derive(Module, Debug)]
pub struct Critic {
    trunk: Mlp,
    head: Linear,
}

impl Critic {
    pub fn new(state_dim: usize, action_dim: usize, hidden: &[usize], rng: &mut StdRng, device: &Device) -> Self {
        let last = *hidden.last().expect("at least one hidden layer");
        Self { trunk: Mlp::new(state_dim + action_dim, hidden, rng, device), head: linear(last, 1, rng, device) }
    }

    /// [batch, 1]
    pub fn forward(&self, state: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        self.forward_joint(Tensor::cat(vec![state, action], 1))
    }

    /// Q on the already concatenated [state, action]: [batch, 1].
    pub fn forward_joint(&self, state_action: Tensor<2>) -> Tensor<2> {
        self.head.forward(self.trunk.forward(state_action))
    }
}

/// The critic ensemble (2 in the paper's table).
#[derive(Module, Debug)]
pub struct CriticEnsemble {
    pub members: Vec<Critic>,
}

impl CriticEnsemble {
    pub fn new(size: usize, state_dim: usize, action_dim: usize, hidden: &[usize], rng: &mut StdRng, device: &Device) -> Self {
        Self { members: (0..size).map(|_| Critic::new(state_dim, action_dim, hidden, rng, device)).collect() }
    }

    /// One [batch, 1] tensor per member.
    pub fn forward(&self, state: Tensor<2>, action: Tensor<2>) -> Vec<Tensor<2>> {
        let joint = Tensor::cat(vec![state, action], 1);
        self.members.iter().map(|critic| critic.forward_joint(joint.clone())).collect()
    }

    /// Element-wise minimum over members: [batch, 1].
    pub fn min(&self, state: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        self.forward(state, action).into_iter().reduce(|a, b| a.min_pair(b)).expect("non-empty ensemble")
    }

    /// Element-wise mean over members: [batch, 1].
    pub fn mean(&self, state: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        let n = self.members.len() as f64;
        self.forward(state, action).into_iter().reduce(|a, b| a + b).expect("non-empty ensemble") / n
    }
}

/// The SAC temperature alpha = exp(log_alpha), learned.
#[derive(Module, Debug)]
pub struct Temperature {
    pub log_alpha: Param<Tensor<1>>,
}

impl Temperature {
    pub fn new(initial_alpha: f64, device: &Device) -> Self {
        Self { log_alpha: Param::from_tensor(Tensor::from_floats([initial_alpha.ln() as f32], device)) }
    }

    /// alpha as a [1] tensor (with gradient to log_alpha on an autodiff device).
    pub fn alpha(&self) -> Tensor<1> {
        self.log_alpha.val().exp()
    }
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
        let composed = mlp.layers.iter().zip(&mlp.norms).fold(x.clone(), |x, (l, n)| crate::sac::fused::layer_unfused(x, l, n));
        let fused = mlp.forward(x);
        let difference = (fused - composed).abs().max().into_data().try_to_vec::<f32>().unwrap()[0];
        assert!(difference < 2e-6, "max difference {difference}");
    }
}
