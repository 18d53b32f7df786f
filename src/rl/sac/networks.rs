//! The SAC networks (paper appendix, "Network architecture"): MLPs of 256 x 2 with LayerNorm and
//! tanh, a tanh-squashed Gaussian actor, an ensemble of Q critics on (state, action), and the
//! learned temperature.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use rand::rngs::StdRng;

use crate::nn::{Mlp, linear};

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
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        let last = *hidden.last().expect("at least one hidden layer");
        Self {
            trunk: Mlp::new(state_dim + action_dim, hidden, rng, device),
            head: linear(last, 1, rng, device),
        }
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
    pub fn new(
        size: usize,
        state_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        rng: &mut StdRng,
        device: &Device,
    ) -> Self {
        Self {
            members: (0..size)
                .map(|_| Critic::new(state_dim, action_dim, hidden, rng, device))
                .collect(),
        }
    }

    /// One [batch, 1] tensor per member.
    pub fn forward(&self, state: Tensor<2>, action: Tensor<2>) -> Vec<Tensor<2>> {
        let joint = Tensor::cat(vec![state, action], 1);
        self.members.iter().map(|critic| critic.forward_joint(joint.clone())).collect()
    }

    /// Element-wise minimum over members: [batch, 1].
    pub fn min(&self, state: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        self.forward(state, action)
            .into_iter()
            .reduce(|a, b| a.min_pair(b))
            .expect("non-empty ensemble")
    }

    /// Element-wise mean over members: [batch, 1].
    pub fn mean(&self, state: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        let n = self.members.len() as f64;
        self.forward(state, action).into_iter().reduce(|a, b| a + b).expect("non-empty ensemble")
            / n
    }
}

/// The SAC temperature alpha = exp(log_alpha), learned.
#[derive(Module, Debug)]
pub struct Temperature {
    pub log_alpha: Param<Tensor<1>>,
}

impl Temperature {
    pub fn new(initial_alpha: f64, device: &Device) -> Self {
        Self {
            log_alpha: Param::from_tensor(Tensor::from_floats([initial_alpha.ln() as f32], device)),
        }
    }

    /// alpha as a [1] tensor (with gradient to log_alpha on an autodiff device).
    pub fn alpha(&self) -> Tensor<1> {
        self.log_alpha.val().exp()
    }
}
