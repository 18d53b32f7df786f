//! Per-entry state standardisation, fitted once and then frozen.

use serde::{Deserialize, Serialize};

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
        let mean: Vec<f64> =
            (0..dim).map(|i| rows.iter().map(|r| r[i] as f64).sum::<f64>() / n).collect();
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

    pub fn apply_rows(&self, rows: &mut [f32]) {
        for row in rows.chunks_mut(self.mean.len()) {
            self.apply(row);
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
