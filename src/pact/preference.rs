//! Preference pairs and the mean-space preference loss (paper Eq. 9-10, appendix "Preference
//! Pair Construction and Calibration").
//!
//! At the first step of each takeover the actor records (s_th, a_human, a_pi): the state, the
//! operator's corrective action and the action the policy proposed at the handover. Pairs are
//! keyed by the takeover's id, which the replay transitions of its segment carry too, so the
//! critic correction finds its A_cf and the actor loss samples pairs directly.
//!
//! `L_pref = mean_i [ ||tanh(mu(s_i)) - a_h,i||^2 + 1 / (||tanh(mu(s_i)) - a_pi,i||^2 + eps) ]`:
//! the gradient flows only through the squashed mean; both actions are constants.

use std::collections::{HashMap, VecDeque};

use burn::tensor::Tensor;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// One takeover's preference: at `state`, `human` should be valued above `policy`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreferencePair {
    /// The takeover (and segment) id: see [`takeover_id`].
    pub id: u64,
    /// s_th (raw, unnormalised).
    pub state: Vec<f32>,
    /// a_human (agent action space).
    pub human: Vec<f32>,
    /// a_pi at the handover (agent action space).
    pub policy: Vec<f32>,
}

/// A takeover's id: its episode and its index among the episode's takeovers. Unique within a
/// run, stable across resumes.
pub fn takeover_id(episode: u64, takeover_index: u32) -> u64 {
    (episode << 16) | takeover_index as u64
}

/// The preference buffer D_pref: a bounded FIFO with lookup by id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "StoredPreferences")]
pub struct PreferenceBuffer {
    capacity: usize,
    pairs: VecDeque<PreferencePair>,
    /// Pairs ever dropped from the front: `index(id) = position - dropped`.
    dropped: u64,
    /// id -> position; derived from `pairs`, so not stored (rebuilt when a buffer is loaded).
    #[serde(skip_serializing)]
    positions: HashMap<u64, u64>,
}

/// What a checkpoint stores of a [`PreferenceBuffer`].
#[derive(Deserialize)]
struct StoredPreferences {
    capacity: usize,
    pairs: VecDeque<PreferencePair>,
    dropped: u64,
}

impl From<StoredPreferences> for PreferenceBuffer {
    fn from(stored: StoredPreferences) -> Self {
        let positions = stored
            .pairs
            .iter()
            .enumerate()
            .map(|(i, p)| (p.id, stored.dropped + i as u64))
            .collect();
        Self {
            capacity: stored.capacity.max(1),
            pairs: stored.pairs,
            dropped: stored.dropped,
            positions,
        }
    }
}

impl PreferenceBuffer {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            pairs: VecDeque::new(),
            dropped: 0,
            positions: HashMap::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    pub fn push(&mut self, pair: PreferencePair) {
        if self.pairs.len() == self.capacity {
            let old = self.pairs.pop_front().expect("full");
            self.positions.remove(&old.id);
            self.dropped += 1;
        }
        self.positions.insert(pair.id, self.dropped + self.pairs.len() as u64);
        self.pairs.push_back(pair);
    }

    /// The pair of takeover `id`, if still held.
    pub fn get(&self, id: u64) -> Option<&PreferencePair> {
        let position = *self.positions.get(&id)?;
        self.pairs.get((position - self.dropped) as usize)
    }

    /// `count` pairs drawn uniformly with replacement.
    pub fn sample(&self, count: usize, rng: &mut impl Rng) -> Vec<&PreferencePair> {
        if self.pairs.is_empty() {
            return Vec::new();
        }
        (0..count).map(|_| &self.pairs[rng.random_range(0..self.pairs.len())]).collect()
    }
}

/// Eq. 9 over a batch: `mean_action` = tanh(mu(s)) [n, A] (the only tracked input), `human`
/// and `policy` [n, A] constants. Returns the scalar loss [1].
pub fn preference_loss(
    mean_action: Tensor<2>,
    human: Tensor<2>,
    policy: Tensor<2>,
    epsilon: f64,
) -> Tensor<1> {
    let attraction = (mean_action.clone() - human).powf_scalar(2.0).sum_dim(1);
    let repulsion = ((mean_action - policy).powf_scalar(2.0).sum_dim(1) + epsilon).recip();
    (attraction + repulsion).mean()
}

/// Eq. 9's attraction term alone: `mean_i ||tanh(mu(s_i)) - a_h,i||^2`, behaviour cloning of
/// the operator's action at the takeover states (`pact.preference_repulsion = false`).
pub fn imitation_loss(mean_action: Tensor<2>, human: Tensor<2>) -> Tensor<1> {
    (mean_action - human).powf_scalar(2.0).sum_dim(1).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};
    use rand::SeedableRng;

    fn pair(id: u64) -> PreferencePair {
        PreferencePair { id, state: vec![id as f32], human: vec![1.0], policy: vec![-1.0] }
    }

    #[test]
    fn loss_matches_hand_computation() {
        // mean = (0.5, 0), a_h = (1, 0), a_pi = (0, 0), eps = 1:
        // ||mean - a_h||^2 = 0.25; ||mean - a_pi||^2 = 0.25 -> 1 / 1.25 = 0.8; total 1.05.
        // Second row: mean = a_h = (0, 1), a_pi = (0, -1): 0 + 1 / (4 + 1) = 0.2. Mean 0.625.
        let d = Device::flex();
        let t = |v: [f32; 4]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [2, 2]), &d);
        let loss = preference_loss(
            t([0.5, 0.0, 0.0, 1.0]),
            t([1.0, 0.0, 0.0, 1.0]),
            t([0.0, 0.0, 0.0, -1.0]),
            1.0,
        );
        let value = loss.into_data().try_to_vec::<f32>().unwrap()[0];
        assert!((value - 0.625).abs() < 1e-6, "{value}");
        // Behaviour cloning keeps the attraction terms only: (0.25 + 0) / 2.
        let bc = imitation_loss(t([0.5, 0.0, 0.0, 1.0]), t([1.0, 0.0, 0.0, 1.0]))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()[0];
        assert!((bc - 0.125).abs() < 1e-6, "{bc}");
    }

    #[test]
    fn buffer_finds_pairs_by_id_and_drops_the_oldest() {
        let mut buffer = PreferenceBuffer::new(2);
        buffer.push(pair(takeover_id(1, 0)));
        buffer.push(pair(takeover_id(1, 1)));
        buffer.push(pair(takeover_id(2, 0)));
        assert_eq!(buffer.len(), 2);
        assert!(buffer.get(takeover_id(1, 0)).is_none());
        assert_eq!(buffer.get(takeover_id(2, 0)).unwrap().id, (2 << 16));
        // A round trip through serde rebuilds the index (and compares equal).
        let loaded: PreferenceBuffer =
            serde_json::from_str(&serde_json::to_string(&buffer).unwrap()).unwrap();
        assert_eq!(loaded, buffer);
        assert_eq!(loaded.get(takeover_id(1, 1)).unwrap().id, (1 << 16) | 1);
        let sampled = loaded.sample(5, &mut rand::rngs::StdRng::seed_from_u64(0));
        assert_eq!(sampled.len(), 5);
    }
}
