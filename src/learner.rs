//! The learner: the SAC agent, its two replay buffers and the observation normaliser. It
//! consumes transitions from the actor and turns them into parameter updates; it never touches
//! the env.

use burn::module::Module;
use burn::tensor::Device;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::replay::{self, Batch, ReplayBuffer, ReplayError, Transition};
use crate::rollout::derive_seed;
use crate::sac::networks::Actor;
use crate::sac::{Sac, TensorBatch, UpdateMetrics};

/// Largest magnitude of a normalised state entry.
const NORMALISED_CLIP: f32 = 10.0;
/// Smallest std the normaliser divides by (state entries that barely vary in the demos).
const MIN_STD: f32 = 1e-2;

/// Per-entry state standardisation, fitted once on the demonstrations and then frozen (a
/// moving normaliser would shift the critic's inputs under it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn identity(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], std: vec![1.0; dim] }
    }

    pub fn fit<'a>(states: impl Iterator<Item = &'a [f32]>, dim: usize) -> Self {
        let rows: Vec<&[f32]> = states.collect();
        if rows.is_empty() {
            return Self::identity(dim);
        }
        let n = rows.len() as f64;
        let mean: Vec<f64> = (0..dim).map(|i| rows.iter().map(|r| r[i] as f64).sum::<f64>() / n).collect();
        let std = (0..dim)
            .map(|i| {
                let var = rows.iter().map(|r| (r[i] as f64 - mean[i]).powi(2)).sum::<f64>() / n;
                (var.sqrt() as f32).max(MIN_STD)
            })
            .collect();
        Self { mean: mean.into_iter().map(|m| m as f32).collect(), std }
    }

    pub fn apply(&self, state: &mut [f32]) {
        for ((v, m), s) in state.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = ((*v - m) / s).clamp(-NORMALISED_CLIP, NORMALISED_CLIP);
        }
    }

    fn apply_rows(&self, rows: &mut [f32]) {
        for row in rows.chunks_mut(self.mean.len()) {
            self.apply(row);
        }
    }
}

/// What the actor needs to act: the actor network (inner device) and the normaliser.
#[derive(Clone)]
pub struct PolicySnapshot {
    pub actor: Actor,
    pub normalizer: Normalizer,
    /// Learner steps when this was taken.
    pub learner_steps: u64,
    /// The (inner) device the actor network lives on.
    pub device: Device,
}

pub struct Learner {
    pub sac: Sac,
    pub online: ReplayBuffer,
    pub demo: ReplayBuffer,
    pub normalizer: Normalizer,
    pub steps: u64,
    seed: u64,
    batch_size: usize,
}

impl Learner {
    /// A fresh learner whose demo buffer holds `demos` and whose normaliser is fitted on them.
    pub fn new(config: &Config, state_dim: usize, action_dim: usize, demos: &[Transition], device: &Device) -> Result<Self, ReplayError> {
        let seed = derive_seed(config.seed, 0x1EA2);
        let sac = Sac::new(config.sac.clone(), state_dim, action_dim, device, seed);
        let online = ReplayBuffer::new(config.training.replay_capacity, state_dim, action_dim);
        let mut demo = ReplayBuffer::new(config.training.replay_capacity, state_dim, action_dim);
        for t in demos {
            demo.push(t)?;
        }
        let normalizer = Normalizer::fit(demos.iter().map(|t| t.state.as_slice()), state_dim);
        Ok(Self { sac, online, demo, normalizer, steps: 0, seed, batch_size: config.sac.batch_size })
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
        let mut rng = StdRng::seed_from_u64(derive_seed(self.seed ^ self.steps.rotate_left(17), draw));
        let mut batch = replay::sample_symmetric(&self.online, &self.demo, self.batch_size, &mut rng)?;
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

    /// One learner step (see `Sac::update`). The first one fits the normaliser.
    pub fn step(&mut self) -> Result<UpdateMetrics, ReplayError> {
        if self.steps == 0 {
            self.fit_normalizer();
        }
        let (state_dim, action_dim) = (self.sac.state_dim(), self.sac.action_dim());
        let device = self.sac.inner_device().clone();
        self.sac.reseed_noise(derive_seed(self.seed, self.steps));
        let mut batches = Vec::new();
        for draw in 0..self.sac.config.critic_actor_ratio as u64 {
            batches.push(TensorBatch::new(&self.sample(draw)?, state_dim, action_dim, &device));
        }
        let mut batches = batches.into_iter();
        let metrics = self.sac.update(|| batches.next().expect("one batch per critic step"));
        self.steps += 1;
        Ok(metrics)
    }

    pub fn snapshot(&self) -> PolicySnapshot {
        PolicySnapshot {
            actor: self.sac.actor.valid(),
            normalizer: self.normalizer.clone(),
            learner_steps: self.steps,
            device: self.sac.inner_device().clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalizer_standardises_and_floors_the_std() {
        let rows = [vec![1.0f32, 5.0], vec![3.0, 5.0]];
        let n = Normalizer::fit(rows.iter().map(|r| r.as_slice()), 2);
        assert_eq!(n.mean, vec![2.0, 5.0]);
        assert_eq!(n.std, vec![1.0, MIN_STD]);
        let mut s = [3.0f32, 5.5];
        n.apply(&mut s);
        assert_eq!(s, [1.0, NORMALISED_CLIP]);
    }
}
