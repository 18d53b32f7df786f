//! The learner: the SAC agent, its two replay buffers, the preference buffer and the
//! observation normaliser. It consumes transitions and episode annotations from the actor and
//! turns them into parameter updates; it never touches the env.
//!
//! PACT enters here as data: [`Learner::annotate`] labels an episode's replay transitions with
//! their segments and stores its preference pairs; [`Learner::step`] hands the segment rows
//! and a preference batch to the SAC update (see `sac` for how they are used).

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::Serialize;

use crate::config::Config;
use crate::nn::Normalizer;
use crate::nn::matrix;
use crate::pact::EpisodeAnnotation;
use crate::pact::config::PactConfig;
use crate::pact::preference::{PreferenceBuffer, PreferencePair};
use crate::recording::StepRecord;
use crate::rl::replay::{self, Batch, ReplayBuffer, ReplayError, Transition};
use crate::rl::sac::grasp::{GraspInputs, GraspQNetwork};
use crate::rl::sac::networks::Actor;
use crate::rl::sac::{CorrectionInputs, PreferenceInputs, Sac, TensorBatch, UpdateMetrics};
use crate::rollout::derive_seed;
use crate::vision::observation::PixelEncoder;

/// What the actor needs to act: the actor network (inner device) and the normaliser.
#[derive(Clone)]
pub struct PolicySnapshot {
    pub actor: Actor,
    pub normalizer: Normalizer,
    /// The grasp critic's online network (inner device), for tasks with a learned gripper.
    pub grasp_critic: Option<GraspQNetwork>,
    /// Learner steps when this was taken.
    pub learner_steps: u64,
    /// The (inner) device the actor network lives on.
    pub device: Device,
    /// In pixel mode, the frozen encoder the state vectors' image part comes from: whoever
    /// runs this policy wraps its env in a [`crate::vision::observation::PixelEnv`] with it.
    pub pixel_encoder: Option<Arc<PixelEncoder>>,
}

#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error(
        "the learner diverged at learner step {step}: the {network}'s {metric} is {value}; last finite step: {last_finite}. Nothing after the last checkpoint was saved; lower the learning rates or check the rewards and observations for absurd values"
    )]
    Diverged {
        step: u64,
        network: &'static str,
        metric: &'static str,
        value: f32,
        last_finite: String,
    },
}

/// The first non-finite number a learner step measured: (network, metric, value).
pub fn first_non_finite(m: &UpdateMetrics) -> Option<(&'static str, &'static str, f32)> {
    let mut values = vec![
        ("critic", "loss", m.critic.critic_loss),
        ("critic", "mean Q", m.critic.q_mean),
        ("critic", "mean target Q", m.critic.target_q_mean),
        ("actor", "loss", m.actor.actor_loss),
        ("actor", "entropy", m.actor.entropy),
        ("actor", "preference loss", m.actor.preference_loss),
        ("temperature", "loss", m.temperature.temperature_loss),
        ("temperature", "alpha", m.temperature.alpha),
    ];
    if let Some(g) = &m.grasp {
        values.extend([
            ("grasp critic", "loss", g.grasp_loss),
            ("grasp critic", "mean Q", g.grasp_q_mean),
            ("grasp critic", "preference loss", g.grasp_preference_loss),
        ]);
    }
    values.into_iter().find(|(_, _, v)| !v.is_finite())
}

pub struct Learner {
    pub sac: Sac,
    pub online: ReplayBuffer,
    pub demo: ReplayBuffer,
    /// D_pref: one pair per takeover.
    pub preferences: PreferenceBuffer,
    pub normalizer: Normalizer,
    pub steps: u64,
    /// The last step's metrics while they were all finite (for a divergence's message).
    last_finite: Option<UpdateMetrics>,
    pact: PactConfig,
    seed: u64,
    batch_size: usize,
    takeover_penalty: f32,
    /// The grasp critic's margin loss on the operator's gripper commands (weight, margin;
    /// `extensions.gripper_preference_*`), applied with PACT's preference loss.
    gripper_preference: (f64, f64),
    /// In pixel mode, the frozen encoder of the states in the buffers (saved with every
    /// checkpoint).
    pub pixel_encoder: Option<Arc<PixelEncoder>>,
}

/// Q(s_t, a_t) and the Monte Carlo return G_t at every step of one episode.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct QProfile {
    pub q: Vec<f32>,
    pub returns: Vec<f32>,
}

/// Q(s, a) - G_t over one episode (the paper's critic bias), split by where the step lies.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CriticBias {
    /// Mean over steps inside detected segments (None without segments).
    #[serde(rename = "critic_bias_on_segments")]
    pub on_segments: Option<f32>,
    /// Mean over the other policy-executed steps.
    #[serde(rename = "critic_bias_elsewhere")]
    pub elsewhere: Option<f32>,
}

impl Learner {
    /// A fresh learner whose demo buffer holds `demos` and whose normaliser is fitted on them.
    pub fn new(
        config: &Config,
        state_dim: usize,
        action_dim: usize,
        demos: &[Transition],
        device: &Device,
    ) -> Result<Self, ReplayError> {
        let seed = derive_seed(config.seed, 0x1EA2);
        let mut sac = Sac::new(config.sac.clone(), state_dim, action_dim, device, seed);
        if config.task.learned_gripper() {
            sac = sac.with_grasp_critic(seed);
        }
        sac = sac.with_policy_average(config.extensions.policy_average_rate);
        let online = ReplayBuffer::new(config.training.replay_capacity, state_dim, action_dim);
        let mut demo = ReplayBuffer::new(config.training.replay_capacity, state_dim, action_dim);
        for t in demos {
            demo.push(t)?;
        }
        let normalizer = Normalizer::fit(demos.iter().map(|t| t.state.as_slice()), state_dim);
        Ok(Self {
            sac,
            online,
            demo,
            preferences: PreferenceBuffer::new(config.pact.preference_capacity),
            normalizer,
            steps: 0,
            last_finite: None,
            pact: config.pact.clone(),
            seed,
            batch_size: config.sac.batch_size,
            takeover_penalty: config.extensions.takeover_penalty as f32,
            gripper_preference: (
                config.extensions.gripper_preference_weight,
                config.extensions.gripper_preference_margin,
            ),
            pixel_encoder: None,
        })
    }

    /// Writes an episode's segments into its online transitions (segment id, omega(t)) and
    /// its preference pairs into D_pref. Returns the number of transitions labelled.
    pub fn annotate(&mut self, annotation: &EpisodeAnnotation) -> usize {
        for pair in &annotation.pairs {
            self.preferences.push(pair.clone());
        }
        let beta = self.pact.correction_decay_rate;
        self.online
            .annotate_episode(annotation.episode, |step| annotation.weight(step as usize, beta))
    }

    /// Takes `extensions.takeover_penalty` off the reward of the policy's last step before each
    /// takeover of a finished episode (in the online buffer, where the policy's steps are).
    /// Returns the number of transitions penalised.
    pub fn penalise_takeovers(&mut self, steps: &[StepRecord]) -> usize {
        if self.takeover_penalty == 0.0 {
            return 0;
        }
        let flags: Vec<(bool, bool, bool)> = steps
            .iter()
            .map(|s| (s.intervention, s.takeover_start, s.policy_action.is_some()))
            .collect();
        let penalty = self.takeover_penalty;
        steps_before_takeovers(&flags)
            .into_iter()
            .filter(|&t| self.online.add_reward(steps[t].episode, steps[t].step, -penalty))
            .count()
    }

    /// Mean ensemble Q(s_t, a_t) of the executed actions over one finished episode, beside the
    /// discounted return G_t actually observed from each t.
    pub fn q_profile(&self, transitions: &[Transition]) -> QProfile {
        if transitions.is_empty() {
            return QProfile::default();
        }
        let gamma = self.sac.config.gamma;
        let mut returns = vec![0.0f32; transitions.len()];
        let mut g = 0.0f64;
        for (t, tr) in transitions.iter().enumerate().rev() {
            g = tr.reward as f64 + gamma * g;
            returns[t] = g as f32;
        }
        let mut states: Vec<f32> =
            transitions.iter().flat_map(|t| t.state.iter().copied()).collect();
        self.normalizer.apply_rows(&mut states);
        let actions: Vec<f32> = transitions.iter().flat_map(|t| t.action.iter().copied()).collect();
        let device = self.sac.inner_device();
        let q = self.sac.critics.valid().mean(
            matrix(states, self.sac.state_dim(), device),
            matrix(actions, self.sac.action_dim(), device),
        );
        QProfile { q: q.into_data().try_to_vec::<f32>().expect("float q"), returns }
    }

    /// The critic bias of one finished episode from its [`Self::q_profile`]: Q(s_t, a_t) minus
    /// G_t, averaged on the steps `in_segment` (given the episode's step number) and on the
    /// other policy steps.
    pub fn critic_bias(
        profile: &QProfile,
        transitions: &[Transition],
        in_segment: impl Fn(usize) -> bool,
    ) -> CriticBias {
        let (q, returns) = (&profile.q, &profile.returns);
        let (mut on, mut off) = (Vec::new(), Vec::new());
        for (t, tr) in transitions.iter().enumerate().take(q.len()) {
            let bias = q[t] - returns[t];
            if in_segment(tr.step as usize) {
                on.push(bias);
            } else if !tr.intervention {
                off.push(bias);
            }
        }
        let mean = |v: &[f32]| (!v.is_empty()).then(|| v.iter().sum::<f32>() / v.len() as f32);
        CriticBias { on_segments: mean(&on), elsewhere: mean(&off) }
    }

    /// Adds an actor transition: to the online buffer, and to the demo buffer as well when the
    /// operator executed it (HIL-SERL).
    pub fn add(&mut self, transition: &Transition) -> Result<(), ReplayError> {
        self.online.push(transition)?;
        if transition.intervention {
            self.demo.push(transition)?;
        }
        Ok(())
    }

    /// A symmetric batch, normalised. Sampling is seeded per learner step and draw, so a
    /// resumed run samples what the uninterrupted one would have.
    pub fn sample(&self, draw: u64) -> Result<Batch, ReplayError> {
        let mut rng =
            StdRng::seed_from_u64(derive_seed(self.seed ^ self.steps.rotate_left(17), draw));
        let mut batch =
            replay::sample_symmetric(&self.online, &self.demo, self.batch_size, &mut rng)?;
        self.normalizer.apply_rows(&mut batch.states);
        self.normalizer.apply_rows(&mut batch.next_states);
        Ok(batch)
    }

    /// Refits the normaliser on everything in both buffers. Training calls this once, at its
    /// first learner step, so the statistics cover the initial random transitions as well as the
    /// demonstrations (fitted on demos alone, states the demos never visit, such as tilted
    /// tools, sit at the clip and the critic extrapolates wildly there).
    pub fn fit_normalizer(&mut self) {
        let dim = self.sac.state_dim();
        let online = (0..self.online.len()).map(|i| self.online.state(i));
        let demo = (0..self.demo.len()).map(|i| self.demo.state(i));
        self.normalizer = Normalizer::fit(online.chain(demo), dim);
    }

    /// One learner step (see `Sac::update`). The first one fits the normaliser. A step whose
    /// losses or estimates are not finite is an error ([`StepError::Diverged`]): the networks
    /// are then unusable, and the caller must not save them.
    pub fn step(&mut self) -> Result<UpdateMetrics, StepError> {
        if self.steps == 0 {
            self.fit_normalizer();
        }
        let (state_dim, action_dim) = (self.sac.state_dim(), self.sac.action_dim());
        let device = self.sac.inner_device().clone();
        self.sac.reseed_noise(derive_seed(self.seed, self.steps));
        let mut batches = Vec::new();
        let draws = self.sac.config.critic_actor_ratio as u64;
        for draw in 0..draws {
            let batch = self.sample(draw)?;
            let mut tensors = TensorBatch::new(&batch, state_dim, action_dim, &device);
            tensors.correction = self.correction_inputs(&batch);
            if self.sac.grasp.is_some() {
                tensors.grasp = Some(GraspInputs {
                    actions: batch.grasp_actions.clone(),
                    toggled: batch.gripper_toggles.clone(),
                    rewards: batch.rewards.clone(),
                    terminals: batch.terminals.clone(),
                    dispreferred: batch.dispreferred_grasp_actions.clone(),
                    // An option beyond the paper: every algorithm alike, so that no arm wins
                    // by an option the others lack.
                    preference_weight: self.gripper_preference.0,
                    preference_margin: self.gripper_preference.1,
                });
            }
            if draw + 1 == draws {
                tensors.preference = self.preference_inputs();
            }
            batches.push(tensors);
        }
        let mut batches = batches.into_iter();
        let metrics = self.sac.update(|| batches.next().expect("one batch per critic step"));
        self.steps += 1;
        if let Some((network, metric, value)) = first_non_finite(&metrics) {
            return Err(StepError::Diverged {
                step: self.steps,
                network,
                metric,
                value,
                last_finite: self.last_finite.map_or("none (the first step)".into(), |m| {
                    format!(
                        "critic loss {:.4}, Q {:.3}, target Q {:.3}, actor loss {:.4}, alpha {:.4}",
                        m.critic.critic_loss,
                        m.critic.q_mean,
                        m.critic.target_q_mean,
                        m.actor.actor_loss,
                        m.temperature.alpha
                    )
                }),
            });
        }
        self.last_finite = Some(metrics);
        Ok(metrics)
    }

    /// The segment rows of `batch` with their pairs (None without segment rows whose pair is
    /// still held). Built for every algorithm, so A_cf is measured for HIL-SERL too; applied only
    /// with `pact.critic_correction`.
    fn correction_inputs(&self, batch: &Batch) -> Option<CorrectionInputs> {
        let mut pair_ids: Vec<u64> = Vec::new();
        let mut row_pair = Vec::with_capacity(batch.size);
        let mut omega = Vec::with_capacity(batch.size);
        for (id, w) in batch.segment_ids.iter().zip(&batch.omegas) {
            let index =
                id.filter(|id| self.preferences.get(*id).is_some()).map(|id| {
                    match pair_ids.iter().position(|p| *p == id) {
                        Some(i) => i,
                        None => {
                            pair_ids.push(id);
                            pair_ids.len() - 1
                        }
                    }
                });
            omega.push(if index.is_some() { *w } else { 0.0 });
            row_pair.push(index);
        }
        if pair_ids.is_empty() {
            return None;
        }
        let pairs: Vec<PreferencePair> = pair_ids
            .iter()
            .map(|id| self.preferences.get(*id).expect("checked above").clone())
            .collect();
        let (pair_states, pair_human, pair_policy) = self.pair_tensors(pairs.iter());
        Some(CorrectionInputs {
            omega,
            row_pair,
            pair_states,
            pair_human,
            pair_policy,
            apply: self.pact.algo.critic_correction(),
        })
    }

    /// Pairs as tensors: s_th (normalised) [n, state], a_h and a_pi [n, action].
    fn pair_tensors<'a>(
        &self,
        pairs: impl Iterator<Item = &'a PreferencePair>,
    ) -> (Tensor<2>, Tensor<2>, Tensor<2>) {
        let (mut states, mut human, mut policy) = (Vec::new(), Vec::new(), Vec::new());
        for pair in pairs {
            let mut state = pair.state.clone();
            self.normalizer.apply(&mut state);
            states.extend(state);
            human.extend(&pair.human);
            policy.extend(&pair.policy);
        }
        let device = self.sac.inner_device();
        let (s, a) = (self.sac.state_dim(), self.sac.action_dim());
        (matrix(states, s, device), matrix(human, a, device), matrix(policy, a, device))
    }

    /// A preference batch of `preference_batch_size` pairs, when the loss is on and D_pref
    /// holds any.
    fn preference_inputs(&self) -> Option<PreferenceInputs> {
        if !self.pact.algo.preference_loss() || self.preferences.is_empty() {
            return None;
        }
        let mut rng = StdRng::seed_from_u64(derive_seed(self.seed ^ 0x9EF, self.steps));
        let (states, human, policy) = self.pair_tensors(
            self.preferences.sample(self.pact.preference_batch_size, &mut rng).into_iter(),
        );
        Some(PreferenceInputs {
            states,
            human,
            policy,
            weight: self.pact.preference_weight,
            epsilon: self.pact.preference_epsilon,
            repulsion: self.pact.algo.preference_repulsion(),
        })
    }

    /// The online policy, which training acts with.
    pub fn snapshot(&self) -> PolicySnapshot {
        self.snapshot_of(self.sac.actor.valid(), self.sac.grasp.as_ref().map(|g| g.network.valid()))
    }

    /// The policy evaluations and `pact eval` run: the policy average when
    /// `extensions.policy_average_rate` keeps one, else the online policy.
    pub fn deployed_snapshot(&self) -> PolicySnapshot {
        let (actor, grasp_critic) = self.sac.deployed_policy();
        self.snapshot_of(actor, grasp_critic)
    }

    fn snapshot_of(&self, actor: Actor, grasp_critic: Option<GraspQNetwork>) -> PolicySnapshot {
        PolicySnapshot {
            actor,
            grasp_critic,
            normalizer: self.normalizer.clone(),
            learner_steps: self.steps,
            device: self.sac.inner_device().clone(),
            pixel_encoder: self.pixel_encoder.clone(),
        }
    }
}

/// The indices of the policy's last steps before takeovers, from per-step flags
/// (intervention, takeover start, a policy ran): step t where t + 1 starts a takeover and t was
/// the policy's own. A takeover at step 0 has no such step.
pub fn steps_before_takeovers(flags: &[(bool, bool, bool)]) -> Vec<usize> {
    (0..flags.len().saturating_sub(1))
        .filter(|&t| flags[t + 1].1 && !flags[t].0 && flags[t].2)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_step_before_each_takeover_is_found() {
        // (intervention, takeover start, policy ran)
        let p = (false, false, true);
        let start = (true, true, true);
        let held = (true, false, true);
        // Takeovers at 0 (no step before), 3 and 6.
        let flags = [start, held, p, start, held, p, start, p];
        assert_eq!(steps_before_takeovers(&flags), vec![2, 5]);
        // A demonstration (no policy) has none.
        assert!(steps_before_takeovers(&[(true, true, false), (true, false, false)]).is_empty());
        assert!(steps_before_takeovers(&[]).is_empty());
    }
}
