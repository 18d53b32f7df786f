//! The statistics LeRobot normalises features with (`meta/stats.json`): per component the
//! minimum, maximum, mean, population standard deviation, the 1st/10th/50th/90th/99th
//! percentiles, and the sample count. Exact here (LeRobot itself approximates percentiles with
//! histograms): vectors by sorting each component, camera pixels from their exact 256-bin
//! histograms, in [0, 1] per colour channel with LeRobot's (3, 1, 1) shape.

use serde_json::{Value, json};

/// LeRobot's percentile keys and fractions.
pub const QUANTILES: [(&str, f64); 5] =
    [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];

/// The q-quantile of an ascending sequence of n values given by `value_at(i)`, by linear
/// interpolation between the order statistics at floor and ceil of q (n - 1) (numpy's default
/// `linear` method). `n` must be at least 1.
pub fn quantile(n: u64, q: f64, value_at: impl Fn(u64) -> f64) -> f64 {
    let position = q.clamp(0.0, 1.0) * (n - 1) as f64;
    let (low, high) = (position.floor() as u64, position.ceil() as u64);
    let fraction = position - low as f64;
    let (a, b) = (value_at(low), value_at(high));
    a + fraction * (b - a)
}

/// One component's statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentStats {
    pub min: f64,
    pub max: f64,
    pub mean: f64,
    /// Population standard deviation (numpy's `std`, ddof = 0).
    pub std: f64,
    /// In [`QUANTILES`] order.
    pub quantiles: [f64; 5],
}

impl ComponentStats {
    /// Of `values` (at least one).
    pub fn of(values: &mut [f64]) -> Self {
        values.sort_by(f64::total_cmp);
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let quantiles =
            QUANTILES.map(|(_, q)| quantile(values.len() as u64, q, |i| values[i as usize]));
        Self {
            min: values[0],
            max: values[values.len() - 1],
            mean,
            std: variance.sqrt(),
            quantiles,
        }
    }

    /// Of values 0..=255 counted in `histogram`, each divided by 255.
    pub fn of_histogram(histogram: &[u64; 256]) -> Self {
        let n: u64 = histogram.iter().sum();
        let scaled = |v: usize| v as f64 / 255.0;
        let mean = histogram.iter().enumerate().map(|(v, &c)| scaled(v) * c as f64).sum::<f64>()
            / n as f64;
        let variance = histogram
            .iter()
            .enumerate()
            .map(|(v, &c)| (scaled(v) - mean).powi(2) * c as f64)
            .sum::<f64>()
            / n as f64;
        // The i-th smallest value (from 0): the first bin whose running count passes i.
        let value_at = |i: u64| {
            let mut seen = 0;
            for (v, &c) in histogram.iter().enumerate() {
                seen += c;
                if seen > i {
                    return scaled(v);
                }
            }
            1.0
        };
        let present = |v: &(usize, &u64)| *v.1 > 0;
        let min = histogram.iter().enumerate().find(present).map_or(0.0, |(v, _)| scaled(v));
        let max = histogram.iter().enumerate().rev().find(present).map_or(0.0, |(v, _)| scaled(v));
        Self {
            min,
            max,
            mean,
            std: variance.sqrt(),
            quantiles: QUANTILES.map(|(_, q)| quantile(n, q, value_at)),
        }
    }
}

/// A vector feature's statistics as LeRobot's JSON: each statistic a list over components.
pub fn vector_json(components: &[ComponentStats], count: u64) -> Value {
    stats_json(components, count, Value::from)
}

/// A camera feature's statistics as LeRobot's JSON: each statistic (3, 1, 1), one per colour
/// channel; `count` is the number of frames.
pub fn image_json(channels: &[ComponentStats; 3], frames: u64) -> Value {
    stats_json(channels, frames, |v| json!([[v]]))
}

/// Each statistic as a list over `components`, every value passed through `wrap`.
fn stats_json(components: &[ComponentStats], count: u64, wrap: impl Fn(f64) -> Value) -> Value {
    let list = |f: &dyn Fn(&ComponentStats) -> f64| {
        Value::from(components.iter().map(|c| wrap(f(c))).collect::<Vec<_>>())
    };
    let mut stats = json!({
        "min": list(&|c| c.min),
        "max": list(&|c| c.max),
        "mean": list(&|c| c.mean),
        "std": list(&|c| c.std),
        "count": [count],
    });
    for (k, (key, _)) in QUANTILES.iter().enumerate() {
        stats[*key] = list(&|c| c.quantiles[k]);
    }
    stats
}

/// Per-channel pixel counts of RGB frames.
#[derive(Debug, Clone)]
pub struct PixelHistogram {
    counts: [[u64; 256]; 3],
    frames: u64,
}

impl Default for PixelHistogram {
    fn default() -> Self {
        Self { counts: [[0; 256]; 3], frames: 0 }
    }
}

impl PixelHistogram {
    /// Counts one frame's interleaved RGB bytes.
    pub fn add(&mut self, rgb: &[u8]) {
        for pixel in rgb.chunks_exact(3) {
            for (channel, &value) in pixel.iter().enumerate() {
                self.counts[channel][value as usize] += 1;
            }
        }
        self.frames += 1;
    }

    pub fn json(&self) -> Value {
        image_json(&self.channels(), self.frames)
    }

    /// Each colour channel's statistics, in [0, 1].
    pub fn channels(&self) -> [ComponentStats; 3] {
        [0, 1, 2].map(|c| ComponentStats::of_histogram(&self.counts[c]))
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Adds `other`'s counts to these.
    pub fn merge(&mut self, other: &PixelHistogram) {
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            for (a, b) in mine.iter_mut().zip(theirs) {
                *a += b;
            }
        }
        self.frames += other.frames;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics_as_numpy_does() {
        // numpy.quantile([1, 2, 3, 4], q): position q * 3.
        let values = [1.0, 2.0, 3.0, 4.0];
        let at = |q| quantile(4, q, |i| values[i as usize]);
        assert!(close(at(0.5), 2.5)); // position 1.5
        assert!(close(at(0.1), 1.3)); // position 0.3
        assert!(close(at(0.99), 3.97)); // position 2.97
        assert!(close(at(0.0), 1.0) && close(at(1.0), 4.0));
        assert!(close(quantile(1, 0.9, |_| 7.0), 7.0), "one value is every quantile");
    }

    #[test]
    fn component_stats_of_a_small_sample_by_hand() {
        let s = ComponentStats::of(&mut [4.0, 1.0, 3.0, 2.0]);
        assert_eq!((s.min, s.max), (1.0, 4.0));
        assert!(close(s.mean, 2.5));
        // Deviations -1.5, -0.5, 0.5, 1.5: variance (2.25 + 0.25) * 2 / 4 = 1.25.
        assert!(close(s.std, 1.25f64.sqrt()));
        assert!(close(s.quantiles[2], 2.5) && close(s.quantiles[1], 1.3));
    }

    #[test]
    fn the_histogram_gives_what_sorting_the_pixels_gives() {
        let frames: [&[u8]; 2] = [&[0, 10, 255, 20, 10, 255], &[255, 30, 0, 40, 10, 255]];
        let mut histogram = PixelHistogram::default();
        for f in frames {
            histogram.add(f);
        }
        let json = histogram.json();
        for channel in 0..3 {
            let mut values: Vec<f64> = frames
                .iter()
                .flat_map(|f| f.chunks_exact(3).map(move |p| p[channel] as f64 / 255.0))
                .collect();
            let expected = ComponentStats::of(&mut values);
            let got = |key: &str| json[key][channel][0][0].as_f64().unwrap();
            assert!(close(got("min"), expected.min) && close(got("max"), expected.max));
            assert!(close(got("mean"), expected.mean) && close(got("std"), expected.std));
            for (k, (key, _)) in QUANTILES.iter().enumerate() {
                assert!(
                    close(got(key), expected.quantiles[k]),
                    "channel {channel} {key}: {} vs {}",
                    got(key),
                    expected.quantiles[k]
                );
            }
        }
        assert_eq!(json["count"], json!([2]));
        // Channel 0 holds 0, 20, 255, 40 -> mean (315 / 255) / 4.
        assert!(close(json["mean"][0][0][0].as_f64().unwrap(), 315.0 / 255.0 / 4.0));
    }

    #[test]
    fn vector_json_lists_each_statistic_over_components() {
        let json = vector_json(
            &[ComponentStats::of(&mut [1.0, 3.0]), ComponentStats::of(&mut [-2.0, -2.0])],
            2,
        );
        assert_eq!(json["mean"], json!([2.0, -2.0]));
        assert_eq!(json["std"], json!([1.0, 0.0]));
        assert_eq!(json["q50"], json!([2.0, -2.0]));
        assert_eq!(json["count"], json!([2]));
    }
}
