//! Statistics over seeds: the mean with a percentile-bootstrap interval, and for two arms run
//! on the same seeds the paired difference with its interval, a sign-flip permutation test and
//! a sign test.
//!
//! Every resampling is drawn from a seeded generator, so a report regenerated from the same
//! runs prints the same intervals.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// Bootstrap resamples per interval.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// The generator seed of every resampling.
pub const RESAMPLING_SEED: u64 = 20_261_216;
/// Up to this many pairs the permutation test enumerates every sign pattern (2^n); beyond,
/// [`MONTE_CARLO_PERMUTATIONS`] random ones.
pub const EXACT_PERMUTATION_MAX_PAIRS: usize = 20;
pub const MONTE_CARLO_PERMUTATIONS: usize = 100_000;

/// A mean and its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
    /// Values it is computed from (seeds).
    pub n: usize,
}

impl Estimate {
    /// `mean [low, high]` with `digits` decimals, values multiplied by `scale`.
    pub fn format(&self, scale: f64, digits: usize) -> String {
        format!(
            "{:.*} [{:.*}, {:.*}]",
            digits,
            self.mean * scale,
            digits,
            self.low * scale,
            digits,
            self.high * scale
        )
    }
}

pub fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The mean of `values` with the 2.5th and 97.5th percentiles of the means of
/// [`BOOTSTRAP_RESAMPLES`] resamples drawn with replacement (the percentile bootstrap). One
/// value gives a zero-width interval; none gives `None`.
pub fn bootstrap_mean(values: &[f64]) -> Option<Estimate> {
    let m = mean(values)?;
    let n = values.len();
    let mut rng = StdRng::seed_from_u64(RESAMPLING_SEED);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    Some(Estimate { mean: m, low: percentile(&means, 0.025), high: percentile(&means, 0.975), n })
}

/// Linear interpolation between order statistics of sorted `values` (NumPy's default).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    assert!(!sorted.is_empty(), "a percentile of nothing");
    let position = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (below, above) = (position.floor() as usize, position.ceil() as usize);
    sorted[below] + (sorted[above] - sorted[below]) * (position - below as f64)
}

/// Two-sided p-value of the sign-flip permutation test of mean(diffs) = 0: the share of sign
/// patterns whose mean is at least as far from 0 as the observed one. Exact (every one of the
/// 2^n patterns) up to [`EXACT_PERMUTATION_MAX_PAIRS`] pairs.
pub fn permutation_p_value(diffs: &[f64]) -> Option<f64> {
    if diffs.is_empty() {
        return None;
    }
    let observed = diffs.iter().sum::<f64>().abs();
    // Sums equal up to float rounding count as "as extreme".
    let tolerance = 1e-9 * (1.0 + diffs.iter().map(|d| d.abs()).sum::<f64>());
    let extreme = |signs: &mut dyn Iterator<Item = bool>| {
        diffs.iter().zip(signs).map(|(d, flip)| if flip { -d } else { *d }).sum::<f64>().abs()
            >= observed - tolerance
    };
    let n = diffs.len();
    if n <= EXACT_PERMUTATION_MAX_PAIRS {
        let patterns = 1u64 << n;
        let hits =
            (0..patterns).filter(|mask| extreme(&mut (0..n).map(|i| mask >> i & 1 == 1))).count();
        return Some(hits as f64 / patterns as f64);
    }
    let mut rng = StdRng::seed_from_u64(RESAMPLING_SEED);
    let hits = (0..MONTE_CARLO_PERMUTATIONS)
        .filter(|_| extreme(&mut (0..n).map(|_| rng.random_bool(0.5))))
        .count();
    // The observed pattern counts once: a Monte Carlo p-value is never 0.
    Some((hits + 1) as f64 / (MONTE_CARLO_PERMUTATIONS + 1) as f64)
}

/// Two-sided exact sign test: the binomial(n, 1/2) probability of a split at least as uneven as
/// the observed positives against negatives (zeros dropped); 1 with no nonzero difference.
pub fn sign_test_p_value(diffs: &[f64]) -> f64 {
    let positive = diffs.iter().filter(|d| **d > 0.0).count();
    let negative = diffs.iter().filter(|d| **d < 0.0).count();
    let n = positive + negative;
    if n == 0 {
        return 1.0;
    }
    let k = positive.min(negative);
    // P(X <= k) for X ~ Binomial(n, 1/2), doubled, capped at 1.
    let mut coefficient = 1.0f64;
    let mut tail = 0.0;
    for i in 0..=k {
        if i > 0 {
            coefficient *= (n - i + 1) as f64 / i as f64;
        }
        tail += coefficient;
    }
    (2.0 * tail / 2f64.powi(n as i32)).min(1.0)
}

/// One arm against another over the seeds both ran.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedComparison {
    /// mean(a - b) with its bootstrap interval.
    pub difference: Estimate,
    pub permutation_p: f64,
    pub sign_p: f64,
}

/// `a` and `b` keyed by seed; only seeds in both count.
pub fn paired(a: &[(u64, f64)], b: &[(u64, f64)]) -> Option<PairedComparison> {
    let diffs: Vec<f64> = a
        .iter()
        .filter_map(|(seed, x)| b.iter().find(|(s, _)| s == seed).map(|(_, y)| x - y))
        .collect();
    Some(PairedComparison {
        difference: bootstrap_mean(&diffs)?,
        permutation_p: permutation_p_value(&diffs)?,
        sign_p: sign_test_p_value(&diffs),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 0.5), 3.0);
        // 0.975 * 4 = 3.9: 4 + 0.9 * (5 - 4).
        assert!((percentile(&v, 0.975) - 4.9).abs() < 1e-12);
        assert!((percentile(&v, 0.025) - 1.1).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_of_constants_has_no_width_and_of_coin_flips_the_normal_width() {
        let e = bootstrap_mean(&[0.75; 8]).unwrap();
        assert_eq!((e.mean, e.low, e.high, e.n), (0.75, 0.75, 0.75, 8), "0.75 sums exactly");
        assert_eq!(bootstrap_mean(&[]), None);
        let one = bootstrap_mean(&[0.3]).unwrap();
        assert_eq!((one.low, one.high), (0.3, 0.3));
        // 100 values, half 0 and half 1: the mean's standard error is 0.05, so the 95%
        // interval is about 0.5 -+ 1.96 * 0.05 = [0.402, 0.598].
        let flips: Vec<f64> = (0..100).map(|i| (i % 2) as f64).collect();
        let e = bootstrap_mean(&flips).unwrap();
        assert_eq!(e.mean, 0.5);
        assert!((e.low - 0.402).abs() < 0.015 && (e.high - 0.598).abs() < 0.015, "{e:?}");
        assert_eq!(bootstrap_mean(&flips), Some(e), "seeded: the same interval every time");
    }

    #[test]
    fn permutation_test_counts_sign_patterns() {
        // All four positive: only the all-plus and all-minus patterns reach |sum| = 10 of 16.
        assert_eq!(permutation_p_value(&[1.0, 2.0, 3.0, 4.0]), Some(2.0 / 16.0));
        // [1, -1]: the observed sum 0 is matched by every pattern.
        assert_eq!(permutation_p_value(&[1.0, -1.0]), Some(1.0));
        // [3, 1, 1]: only +++ and --- reach |sum| = 5 (flipping the 3 gives -1, a 1 gives 3).
        assert_eq!(permutation_p_value(&[3.0, 1.0, 1.0]), Some(0.25));
        // [3, 1, -1]: observed 3; keeping the 3's sign, the patterns sum to 3, 5, 1, 3, and
        // their mirror images to minus those: 6 of 8 are at least 3 from 0.
        assert_eq!(permutation_p_value(&[3.0, 1.0, -1.0]), Some(0.75));
        assert_eq!(permutation_p_value(&[]), None);
        // 24 pairs, every one +1: Monte Carlo, p about 2 / 2^24 -> the floor 1 / (N + 1).
        let p = permutation_p_value(&[1.0; 24]).unwrap();
        assert!(p < 1e-4, "{p}");
    }

    #[test]
    fn sign_test_is_the_binomial_tail() {
        // 4 of 4 positive: 2 * (1/2)^4.
        assert_eq!(sign_test_p_value(&[1.0, 2.0, 0.5, 3.0]), 0.125);
        // 10 positive, 0 negative, one zero dropped: 2 / 1024.
        let mut d = vec![1.0; 10];
        d.push(0.0);
        assert!((sign_test_p_value(&d) - 2.0 / 1024.0).abs() < 1e-15);
        // 8 vs 2 of 10: 2 * (1 + 10 + 45) / 1024 = 0.109375.
        let d: Vec<f64> = (0..10).map(|i| if i < 8 { 1.0 } else { -1.0 }).collect();
        assert!((sign_test_p_value(&d) - 0.109375).abs() < 1e-15);
        // Balanced: capped at 1.
        assert_eq!(sign_test_p_value(&[1.0, -1.0]), 1.0);
        assert_eq!(sign_test_p_value(&[0.0, 0.0]), 1.0);
    }

    #[test]
    fn paired_comparisons_match_seeds() {
        let a = [(0, 0.9), (1, 0.8), (2, 1.0), (5, 0.2)];
        let b = [(2, 0.5), (0, 0.4), (1, 0.6)];
        let c = paired(&a, &b).unwrap();
        // Seeds 0, 1, 2: differences 0.5, 0.2, 0.5; seed 5 has no partner.
        assert_eq!(c.difference.n, 3);
        assert!((c.difference.mean - 0.4).abs() < 1e-12);
        assert_eq!(c.permutation_p, 0.25);
        assert_eq!(c.sign_p, 0.25);
        assert_eq!(paired(&a, &[(9, 1.0)]), None);
    }
}
