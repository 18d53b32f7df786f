//! Soft actor-critic as RLPD/HIL-SERL run it: a clipped-min critic ensemble with target
//! networks, a tanh-Gaussian actor, a learned temperature, several critic steps per actor step.
//!
//! Read top to bottom: [`Sac::update`] is one learner step, made of `critic_actor_ratio` calls
//! of [`Sac::update_critic`] (each on a fresh batch, each followed by a Polyak step of the
//! target critics) and, for tasks with a learned gripper, [`Sac::update_grasp_critic`] on the
//! same batch; then [`Sac::update_actor`] and [`Sac::update_temperature`]. Each returns a
//! typed metrics struct.
//!
//! PACT plugs in through the batch, never through a mode flag here: a batch may carry
//! [`CorrectionInputs`] (segment weights and the preference pairs of its segment rows: the
//! critic target becomes y - omega A_cf when `apply` is set, and the A_cf statistics are
//! measured either way) and [`PreferenceInputs`] (the actor loss gains lambda_pref L_pref).
//! A batch with neither is plain RLPD-SAC.
//!
//! Devices: the online networks live on an autodiff device; batches, target critics and every
//! frozen copy (`.valid()`) on its inner device, where they act as constants in the graph.

pub mod average;
pub mod config;
pub mod grasp;
pub mod maths;
pub mod networks;

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use crate::nn::{matrix, scalar};
use crate::pact::{correction, preference};
use crate::rl::replay::Batch;
use crate::rl::sac::config::SacConfig;
use average::PolicyAverage;
use grasp::{GraspCritic, GraspCriticMetrics, GraspInputs};
use networks::{Actor, CriticEnsemble, Temperature};

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CriticMetrics {
    pub critic_loss: f32,
    /// Mean Q(s, a) over the batch and the ensemble.
    pub q_mean: f32,
    /// Mean Bellman target y (as trained on: corrected where the correction applies).
    pub target_q_mean: f32,
    #[serde(flatten)]
    pub correction: CorrectionMetrics,
}

/// PACT's critic-side diagnostics for one critic step (all zero without segment rows).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CorrectionMetrics {
    /// Batch rows inside a segment.
    pub segment_rows: u32,
    /// Mean A_cf over the distinct preference pairs behind those rows.
    pub a_cf_mean: f32,
    /// Fraction of those pairs with A_cf > 0 (the critic prefers the policy's action).
    pub a_cf_nonzero_ratio: f32,
    /// Mean omega(t) A_cf over segment rows: how far the targets were (or would be) lowered.
    pub correction_mean: f32,
    /// Mean uncorrected target y on segment rows.
    pub segment_target_q: f32,
    /// Mean corrected target y - omega A_cf on segment rows.
    pub segment_corrected_target_q: f32,
    /// Whether the correction was applied to the targets (PACT) or only measured.
    pub applied: bool,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ActorMetrics {
    pub actor_loss: f32,
    /// -mean log pi(a|s): the policy's entropy estimate.
    pub entropy: f32,
    /// Mean ensemble Q of the actor's actions.
    pub actor_q_mean: f32,
    /// L_pref on the preference batch (0 when the step had none), before lambda_pref.
    pub preference_loss: f32,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TemperatureMetrics {
    pub temperature_loss: f32,
    pub alpha: f32,
}

/// Everything one learner step measured. Serialised flat (`critic_loss`, `actor_loss`,
/// `alpha`, `grasp_loss`, ...): the parts' field names never collide.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UpdateMetrics {
    #[serde(flatten)]
    pub critic: CriticMetrics,
    #[serde(flatten)]
    pub actor: ActorMetrics,
    #[serde(flatten)]
    pub temperature: TemperatureMetrics,
    /// The grasp critic's last step (tasks with a learned gripper).
    #[serde(flatten)]
    pub grasp: Option<GraspCriticMetrics>,
}

/// A batch on the inner (non-autodiff) device.
pub struct TensorBatch {
    pub states: Tensor<2>,
    pub actions: Tensor<2>,
    pub rewards: Tensor<2>,
    pub next_states: Tensor<2>,
    pub terminals: Tensor<2>,
    /// PACT critic side, when the batch has segment rows.
    pub correction: Option<CorrectionInputs>,
    /// PACT actor side.
    pub preference: Option<PreferenceInputs>,
    /// The grasp critic's commands, toggles, rewards and terminations (learned gripper).
    pub grasp: Option<GraspInputs>,
}

/// The segment rows of a batch and the preference pairs their A_cf comes from.
pub struct CorrectionInputs {
    /// omega(t) per batch row, 0 outside segments.
    pub omega: Vec<f32>,
    /// Per batch row, the index of its pair in `pair_*` (None outside segments).
    pub row_pair: Vec<Option<usize>>,
    /// s_th per distinct pair [p, state] (normalised), a_h and a_pi [p, action].
    pub pair_states: Tensor<2>,
    pub pair_human: Tensor<2>,
    pub pair_policy: Tensor<2>,
    /// Lower the targets (PACT) or only measure A_cf (HIL-SERL, ablation C1).
    pub apply: bool,
}

/// A preference batch for the actor: states (normalised), a_h and a_pi, with lambda_pref and
/// epsilon.
pub struct PreferenceInputs {
    pub states: Tensor<2>,
    pub human: Tensor<2>,
    pub policy: Tensor<2>,
    pub weight: f64,
    pub epsilon: f64,
    /// L_pref's repulsion term; without it, behaviour cloning ([`preference::imitation_loss`]).
    pub repulsion: bool,
}

impl TensorBatch {
    pub fn new(batch: &Batch, state_dim: usize, action_dim: usize, device: &Device) -> Self {
        Self {
            states: matrix(batch.states.clone(), state_dim, device),
            actions: matrix(batch.actions.clone(), action_dim, device),
            rewards: matrix(batch.rewards.clone(), 1, device),
            next_states: matrix(batch.next_states.clone(), state_dim, device),
            terminals: matrix(batch.terminals.clone(), 1, device),
            correction: None,
            preference: None,
            grasp: None,
        }
    }
}

pub struct Sac {
    pub config: SacConfig,
    state_dim: usize,
    action_dim: usize,
    /// The autodiff device the online networks train on.
    device: Device,
    /// Its inner device: batches, targets, frozen copies.
    inner: Device,
    pub actor: Actor,
    pub critics: CriticEnsemble,
    pub target_critics: CriticEnsemble,
    pub temperature: Temperature,
    /// HIL-SERL's grasp critic, for tasks whose gripper the policy learns.
    pub grasp: Option<GraspCritic>,
    /// The moving average of the policy's networks that evaluations run, where the run keeps
    /// one (an extension beyond the paper: `average`).
    pub policy_average: Option<PolicyAverage>,
    actor_optimizer: ModuleOptimizer,
    critic_optimizer: ModuleOptimizer,
    temperature_optimizer: ModuleOptimizer,
    noise_rng: StdRng,
}

impl Sac {
    /// New networks on `device` (a plain backend device; autodiff is added here).
    pub fn new(
        config: SacConfig,
        state_dim: usize,
        action_dim: usize,
        device: &Device,
        seed: u64,
    ) -> Self {
        let inner = device.clone().without_autodiff();
        let ad = inner.clone().autodiff();
        let hidden = config.hidden_dims.clone();
        let mut init_rng = StdRng::seed_from_u64(seed);
        let actor =
            Actor::new(state_dim, action_dim, &hidden, config.log_std_range, &mut init_rng, &ad);
        let critics = CriticEnsemble::new(
            config.critic_ensemble_size,
            state_dim,
            action_dim,
            &hidden,
            &mut init_rng,
            &ad,
        );
        let target_critics = critics.valid();
        let temperature = Temperature::new(config.initial_temperature, &ad);
        let adam = |lr_eps: f64| AdamConfig::new().with_epsilon(lr_eps as f32).init();
        Self {
            state_dim,
            action_dim,
            device: ad,
            inner,
            actor,
            critics,
            target_critics,
            temperature,
            grasp: None,
            policy_average: None,
            actor_optimizer: adam(config.adam_epsilon),
            critic_optimizer: adam(config.adam_epsilon),
            temperature_optimizer: adam(config.adam_epsilon),
            noise_rng: StdRng::seed_from_u64(seed ^ 0x5AC),
            config,
        }
    }

    /// Adds a grasp critic (its own initialisation stream, so the continuous networks are
    /// the same with or without it).
    pub fn with_grasp_critic(mut self, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x6_4A5B);
        let critic = GraspCritic::new(self.state_dim, &self.config, &mut rng, &self.device);
        self.grasp = Some(critic);
        self
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    pub fn inner_device(&self) -> &Device {
        &self.inner
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// -|A| * target_entropy_per_dim ... the paper's -|A|/2.
    pub fn target_entropy(&self) -> f64 {
        self.config.target_entropy_per_action_dim * self.action_dim as f64
    }

    /// Restarts the exploration-noise stream (the learner does this every step, so a resumed
    /// run draws what the uninterrupted one would have).
    pub fn reseed_noise(&mut self, seed: u64) {
        self.noise_rng = StdRng::seed_from_u64(seed);
    }

    fn noise(&mut self, rows: usize) -> Tensor<2> {
        let values: Vec<f32> = (0..rows * self.action_dim)
            .map(|_| StandardNormal.sample(&mut self.noise_rng))
            .collect();
        Tensor::from_data(TensorData::new(values, [rows, self.action_dim]), &self.inner)
    }

    fn alpha_value(&self) -> f32 {
        scalar(self.temperature.alpha())
    }

    /// One learner step: `critic_actor_ratio` critic steps on fresh batches, then one actor and
    /// one temperature step on the last batch.
    pub fn update(&mut self, mut next_batch: impl FnMut() -> TensorBatch) -> UpdateMetrics {
        let mut critic = CriticMetrics::default();
        let mut batch = None;
        let mut grasp = None;
        for _ in 0..self.config.critic_actor_ratio {
            let b = next_batch();
            critic = self.update_critic(&b);
            grasp = self.update_grasp_critic(&b).or(grasp);
            batch = Some(b);
        }
        let batch = batch.expect("critic_actor_ratio >= 1");
        let (actor, log_prob) = self.update_actor(&batch);
        let temperature = self.update_temperature(log_prob);
        self.update_policy_average();
        UpdateMetrics { critic, actor, temperature, grasp }
    }

    /// One grasp-critic step on the batch (double DQN, MSE, then Polyak on its target), when
    /// the agent has a grasp critic and the batch carries its inputs.
    pub fn update_grasp_critic(&mut self, batch: &TensorBatch) -> Option<GraspCriticMetrics> {
        let (critic, inputs) = (self.grasp.as_mut()?, batch.grasp.as_ref()?);
        Some(critic.update(batch.states.clone(), batch.next_states.clone(), inputs))
    }

    /// The Bellman target y for a batch (inner device, a constant for the critic loss).
    pub fn critic_target(&mut self, batch: &TensorBatch) -> Tensor<2> {
        let actor = self.actor.valid();
        let (mean, log_std) = actor.forward(batch.next_states.clone());
        let noise = self.noise(batch.next_states.dims()[0]);
        let (next_action, next_log_prob) = maths::squashed_gaussian_sample(mean, log_std, noise);
        let next_min_q = self.target_critics.min(batch.next_states.clone(), next_action);
        maths::bellman_target(
            batch.rewards.clone(),
            batch.terminals.clone(),
            next_min_q,
            next_log_prob,
            self.temperature.alpha().inner(),
            self.config.gamma,
            self.config.backup_entropy,
        )
    }

    /// PACT's corrected target (Eq. 7): y - omega(t) A_cf on segment rows, with A_cf from the
    /// clipped-min target critic at each row's intervention point (Eq. 6). Returns the target
    /// to train on (corrected only when `apply`) and the diagnostics.
    pub fn correct_target(
        &self,
        target: Tensor<2>,
        inputs: &CorrectionInputs,
    ) -> (Tensor<2>, CorrectionMetrics) {
        let q_policy =
            self.target_critics.min(inputs.pair_states.clone(), inputs.pair_policy.clone());
        let q_human =
            self.target_critics.min(inputs.pair_states.clone(), inputs.pair_human.clone());
        let advantage = correction::counterfactual_advantage(q_policy, q_human);
        let per_pair = advantage.into_data().try_to_vec::<f32>().expect("float advantages");
        let per_row: Vec<f32> =
            inputs.row_pair.iter().map(|p| p.map_or(0.0, |i| per_pair[i])).collect();
        let rows = per_row.len();
        let y = target.clone().into_data().try_to_vec::<f32>().expect("float targets");
        let segment_rows: Vec<usize> =
            (0..rows).filter(|&r| inputs.row_pair[r].is_some()).collect();
        let mean_over = |f: &dyn Fn(usize) -> f32| {
            if segment_rows.is_empty() {
                0.0
            } else {
                segment_rows.iter().map(|&r| f(r)).sum::<f32>() / segment_rows.len() as f32
            }
        };
        let omega = &inputs.omega;
        let pairs = per_pair.len().max(1) as f32;
        let metrics = CorrectionMetrics {
            segment_rows: segment_rows.len() as u32,
            a_cf_mean: per_pair.iter().sum::<f32>() / pairs,
            a_cf_nonzero_ratio: per_pair.iter().filter(|a| **a > 0.0).count() as f32 / pairs,
            correction_mean: mean_over(&|r| omega[r] * per_row[r]),
            segment_target_q: mean_over(&|r| y[r]),
            segment_corrected_target_q: mean_over(&|r| y[r] - omega[r] * per_row[r]),
            applied: inputs.apply,
        };
        if !inputs.apply {
            return (target, metrics);
        }
        let column = |values: Vec<f32>| {
            Tensor::<2>::from_data(TensorData::new(values, [rows, 1]), &self.inner)
        };
        (correction::corrected_target(target, column(omega.clone()), column(per_row)), metrics)
    }

    /// One gradient step of every critic on MSE to the shared target, then Polyak.
    pub fn update_critic(&mut self, batch: &TensorBatch) -> CriticMetrics {
        let target = self.critic_target(batch);
        let (target, correction) = match &batch.correction {
            Some(inputs) => self.correct_target(target, inputs),
            None => (target, CorrectionMetrics::default()),
        };
        let predictions = self.critics.forward(batch.states.clone(), batch.actions.clone());
        let members = predictions.len() as f64;
        let q_mean = predictions.iter().map(|q| scalar(q.clone().inner().mean())).sum::<f32>()
            / members as f32;
        let loss = predictions
            .into_iter()
            .map(|q| (q - target.clone()).powf_scalar(2.0).mean())
            .reduce(|a, b| a + b)
            .expect("non-empty ensemble")
            / members;
        let critic_loss = scalar(loss.clone().inner());
        let mut grads = loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &self.critics);
        self.critics =
            self.critic_optimizer.step(self.config.critic_lr, self.critics.clone(), grads);
        self.polyak_update();
        CriticMetrics { critic_loss, q_mean, target_q_mean: scalar(target.mean()), correction }
    }

    /// One gradient step of the actor on mean(alpha log pi(a~|s) - mean_i Q_i(s, a~)), the
    /// critics frozen, plus lambda_pref L_pref (Eq. 10) when the batch carries preferences.
    /// Returns the metrics and log pi (for the temperature step).
    pub fn update_actor(&mut self, batch: &TensorBatch) -> (ActorMetrics, Tensor<2>) {
        let (mean, log_std) = self.actor.forward(batch.states.clone());
        let noise = self.noise(batch.states.dims()[0]);
        let (action, log_prob) = maths::squashed_gaussian_sample(mean, log_std, noise);
        let q = self.critics.valid().mean(batch.states.clone(), action);
        let alpha = self.temperature.alpha().inner();
        let mut loss = (log_prob.clone() * alpha.unsqueeze() - q.clone()).mean();
        let mut preference_loss = 0.0;
        if let Some(p) = &batch.preference {
            let mean_action = crate::nn::tanh(self.actor.forward(p.states.clone()).0);
            let l_pref = if p.repulsion {
                preference::preference_loss(
                    mean_action,
                    p.human.clone(),
                    p.policy.clone(),
                    p.epsilon,
                )
            } else {
                preference::imitation_loss(mean_action, p.human.clone())
            };
            preference_loss = scalar(l_pref.clone().inner());
            loss = loss + l_pref * p.weight;
        }
        let metrics = ActorMetrics {
            actor_loss: scalar(loss.clone().inner()),
            entropy: -scalar(log_prob.clone().inner().mean()),
            actor_q_mean: scalar(q.inner().mean()),
            preference_loss,
        };
        let mut grads = loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &self.actor);
        self.actor = self.actor_optimizer.step(self.config.actor_lr, self.actor.clone(), grads);
        (metrics, log_prob.inner())
    }

    /// One gradient step of log alpha towards the target entropy.
    pub fn update_temperature(&mut self, log_prob: Tensor<2>) -> TemperatureMetrics {
        let loss =
            maths::temperature_loss(self.temperature.alpha(), log_prob, self.target_entropy());
        let temperature_loss = scalar(loss.clone().inner());
        let mut grads = loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &self.temperature);
        self.temperature = self.temperature_optimizer.step(
            self.config.temperature_lr,
            self.temperature.clone(),
            grads,
        );
        TemperatureMetrics { temperature_loss, alpha: self.alpha_value() }
    }

    /// The optimisers by name, for checkpoints (the grasp critic's where there is one).
    pub fn optimizers(&self) -> Vec<(&'static str, &ModuleOptimizer)> {
        let mut optimizers = vec![
            ("actor", &self.actor_optimizer),
            ("critic", &self.critic_optimizer),
            ("temperature", &self.temperature_optimizer),
        ];
        if let Some(grasp) = &self.grasp {
            optimizers.push(("grasp_critic", grasp.optimizer()));
        }
        optimizers
    }

    /// Replaces each optimiser with what `load` makes of it (checkpoint restore).
    pub fn load_optimizers<E>(
        &mut self,
        mut load: impl FnMut(&str, ModuleOptimizer) -> Result<ModuleOptimizer, E>,
    ) -> Result<(), E> {
        self.actor_optimizer = load("actor", self.actor_optimizer.clone())?;
        self.critic_optimizer = load("critic", self.critic_optimizer.clone())?;
        self.temperature_optimizer = load("temperature", self.temperature_optimizer.clone())?;
        if let Some(grasp) = &mut self.grasp {
            let optimizer = load("grasp_critic", grasp.optimizer().clone())?;
            grasp.set_optimizer(optimizer);
        }
        Ok(())
    }

    /// target <- tau * online + (1 - tau) * target, parameter by parameter (matched by ParamId:
    /// the target is a `.valid()` copy, so the ids are the online ones).
    fn polyak_update(&mut self) {
        self.target_critics =
            polyak_module(self.target_critics.clone(), &self.critics.valid(), self.config.tau);
    }

    /// The deterministic action tanh(mu(s)) for a batch of states (inner device): evaluation.
    pub fn mean_action(actor: &Actor, states: Tensor<2>) -> Tensor<2> {
        crate::nn::tanh(actor.forward(states).0)
    }

    /// A stochastic action for exploration: tanh(mu + sigma eps).
    pub fn sample_action(actor: &Actor, states: Tensor<2>, noise: Tensor<2>) -> Tensor<2> {
        let (mean, log_std) = actor.forward(states);
        maths::squashed_gaussian_sample(mean, log_std, noise).0
    }
}

/// `target <- tau * online + (1 - tau) * target` for every parameter of a module, matched by
/// ParamId (a target made as a `.valid()` copy shares the online ids).
pub fn polyak_module<M: Module>(target: M, online: &M, tau: f64) -> M {
    let mut collector = ParamCollector::default();
    online.visit(&mut collector);
    let mut mapper = PolyakMapper { online: collector.params, tau };
    target.map(&mut mapper)
}

#[derive(Default)]
struct ParamCollector {
    params: HashMap<ParamId, Tensor<1>>,
}

impl ModuleVisitor for ParamCollector {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.params.insert(param.id, param.val().flatten::<1>(0, D - 1));
    }
}

struct PolyakMapper {
    online: HashMap<ParamId, Tensor<1>>,
    tau: f64,
}

impl ModuleMapper for PolyakMapper {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online =
            self.online.remove(&param.id).expect("target and online critics share parameter ids");
        let tau = self.tau;
        param.map(|target| {
            let shape = target.shape();
            maths::polyak(target, online.reshape(shape), tau)
        })
    }
}
