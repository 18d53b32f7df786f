//! A frozen reduction of the backbone's channels: principal components of the feature-map
//! channels, fitted once on demonstration frames.
//!
//! Why: HIL-SERL's pooling head reads the whole ResNet-10 map (512 channels x 16 positions at
//! 128 x 128) into a 4,096 x 256 bottleneck, per camera and per network. On this project's
//! 2-core CPU that head alone measured about 31 ms forward and backward at batch 256 per camera
//! and network (64 channels: 4.4 ms), which would hold the learner near 2 updates/s, and the
//! replay would keep 32 KB per camera and step. Projecting each position's 512 channels onto
//! their leading principal components (a fixed linear map, the same for every position, so
//! "where" survives for the spatial pooling) keeps most of the variance at a fraction of both
//! costs. It is fitted on the demonstrations' feature maps before training and frozen with the
//! backbone; `explained_variance_ratio` says what it kept.

use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProjectionError {
    #[error("a channel projection needs at least 2 samples, got {0}")]
    TooFewSamples(usize),
    #[error("{components} components of {channels} channels: need 1 <= components <= channels")]
    Components { components: usize, channels: usize },
    #[error("{values} values are not whole samples of {channels} channels")]
    Shape { values: usize, channels: usize },
    #[error("non-finite feature value at sample {sample}, channel {channel}")]
    NonFinite { sample: usize, channel: usize },
}

/// `y = B^T (x - mean)` per position: `channels` in, `components` out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelProjection {
    pub channels: usize,
    pub components: usize,
    /// Per-channel mean of the fitting samples.
    pub mean: Vec<f32>,
    /// B, `[channels, components]` row-major: column k is the k-th principal axis (unit
    /// length, its largest-magnitude entry positive, so a refit gives the same signs).
    pub basis: Vec<f32>,
    /// Share of the samples' total variance the components keep.
    pub explained_variance_ratio: f64,
}

impl ChannelProjection {
    /// Fits on `samples`, row-major `[n, channels]` (one row per position of every map).
    pub fn fit(
        samples: &[f32],
        channels: usize,
        components: usize,
    ) -> Result<Self, ProjectionError> {
        if components == 0 || components > channels {
            return Err(ProjectionError::Components { components, channels });
        }
        if channels == 0 || !samples.len().is_multiple_of(channels) {
            return Err(ProjectionError::Shape { values: samples.len(), channels });
        }
        let n = samples.len() / channels;
        if n < 2 {
            return Err(ProjectionError::TooFewSamples(n));
        }
        if let Some(i) = samples.iter().position(|v| !v.is_finite()) {
            return Err(ProjectionError::NonFinite { sample: i / channels, channel: i % channels });
        }
        let mut mean = vec![0.0f64; channels];
        for row in samples.chunks_exact(channels) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += f64::from(*v);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        // Population covariance (1/n): the variance the projection keeps, not an estimate.
        let centred =
            DMatrix::from_fn(n, channels, |r, c| f64::from(samples[r * channels + c]) - mean[c]);
        let covariance = (centred.transpose() * &centred) / n as f64;
        let eigen = SymmetricEigen::new(covariance);
        let mut order: Vec<usize> = (0..channels).collect();
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let total: f64 = eigen.eigenvalues.iter().map(|v| v.max(0.0)).sum();
        let kept: f64 = order[..components].iter().map(|&i| eigen.eigenvalues[i].max(0.0)).sum();
        let mut basis = vec![0.0f32; channels * components];
        for (k, &i) in order[..components].iter().enumerate() {
            let axis = eigen.eigenvectors.column(i);
            let largest =
                axis.iter().copied().fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
            let sign = if largest < 0.0 { -1.0 } else { 1.0 };
            for c in 0..channels {
                basis[c * components + k] = (sign * axis[c]) as f32;
            }
        }
        Ok(Self {
            channels,
            components,
            mean: mean.iter().map(|&m| m as f32).collect(),
            basis,
            explained_variance_ratio: if total > 0.0 { kept / total } else { 1.0 },
        })
    }

    /// A channels-first map `[channels, positions]` -> `[components, positions]`.
    pub fn apply_chw(&self, map: &[f32], positions: usize) -> Vec<f32> {
        assert_eq!(map.len(), self.channels * positions, "a [{}, {positions}] map", self.channels);
        let mut out = vec![0.0f32; self.components * positions];
        for c in 0..self.channels {
            let row = &map[c * positions..(c + 1) * positions];
            for k in 0..self.components {
                let weight = self.basis[c * self.components + k];
                let dst = &mut out[k * positions..(k + 1) * positions];
                for (d, x) in dst.iter_mut().zip(row) {
                    *d += weight * (x - self.mean[c]);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x = a u + b e3 with u = (1, 1, 0) / sqrt 2, a in {-2, 2} (variance 4), b in {-1, 1}
    /// (variance 1), each combination once, shifted by (1, 2, 3): covariance 4 u u^T + e3 e3^T,
    /// so the axes are u (eigenvalue 4), e3 (1) and (1, -1, 0) / sqrt 2 (0).
    fn samples() -> Vec<f32> {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let mut out = Vec::new();
        for a in [-2.0f32, 2.0] {
            for b in [-1.0f32, 1.0] {
                out.extend([1.0 + a * s, 2.0 + a * s, 3.0 + b]);
            }
        }
        out
    }

    #[test]
    fn the_leading_axis_and_its_variance_share_are_the_hand_computed_ones() {
        let p = ChannelProjection::fit(&samples(), 3, 1).unwrap();
        assert_eq!(p.mean, vec![1.0, 2.0, 3.0]);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        for (got, want) in p.basis.iter().zip([s, s, 0.0]) {
            assert!((got - want).abs() < 1e-6, "{:?}", p.basis);
        }
        assert!(
            (p.explained_variance_ratio - 0.8).abs() < 1e-6,
            "4 of 5, got {}",
            p.explained_variance_ratio
        );
        let two = ChannelProjection::fit(&samples(), 3, 2).unwrap();
        assert!((two.explained_variance_ratio - 1.0).abs() < 1e-6);
        // Second axis e3, sign made positive.
        assert!((two.basis[2 * 2 + 1] - 1.0).abs() < 1e-6, "{:?}", two.basis);
    }

    #[test]
    fn a_map_is_projected_position_by_position() {
        let p = ChannelProjection::fit(&samples(), 3, 2).unwrap();
        let s = std::f32::consts::FRAC_1_SQRT_2;
        // Two positions, channels first: position 0 is the sample (a = 2, b = -1), position 1
        // the mean itself.
        let map = [1.0 + 2.0 * s, 1.0, 2.0 + 2.0 * s, 2.0, 2.0, 3.0];
        let y = p.apply_chw(&map, 2);
        let want = [2.0, 0.0, -1.0, 0.0];
        for (got, want) in y.iter().zip(want) {
            assert!((got - want).abs() < 1e-5, "{y:?}");
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        assert_eq!(
            ChannelProjection::fit(&samples(), 3, 4).unwrap_err(),
            ProjectionError::Components { components: 4, channels: 3 }
        );
        assert_eq!(
            ChannelProjection::fit(&samples(), 3, 0).unwrap_err(),
            ProjectionError::Components { components: 0, channels: 3 }
        );
        assert_eq!(
            ChannelProjection::fit(&[1.0, 2.0, 3.0], 3, 1).unwrap_err(),
            ProjectionError::TooFewSamples(1)
        );
        assert_eq!(
            ChannelProjection::fit(&[1.0; 7], 3, 1).unwrap_err(),
            ProjectionError::Shape { values: 7, channels: 3 }
        );
        let mut bad = samples();
        bad[4] = f32::NAN;
        assert_eq!(
            ChannelProjection::fit(&bad, 3, 1).unwrap_err(),
            ProjectionError::NonFinite { sample: 1, channel: 1 }
        );
    }
}
