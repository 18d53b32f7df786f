//! Segment localisation against ground truth (beyond the paper): the simulated operator logs,
//! with every takeover, the step at which the deviation it reacted to began
//! (`StepRecord::deviation_onset_step`), so the true suboptimal window before an intervention
//! point t_h is [onset, t_h - 1]. A detected segment [t_a, t_r] is scored against it by
//!
//! - precision |detected ∩ true| / |detected|,
//! - recall |detected ∩ true| / |true|,
//! - IoU |detected ∩ true| / |detected ∪ true|,
//!
//! over steps. A takeover whose true window is empty (the operator reacted at the deviation's
//! first step) counts for precision and IoU only; one without a known onset is not scored.
//!
//! Time scale: steps of the 10 Hz control loop. The paper gives W_reg = 4, delta_reg = 0.045,
//! K = 3, W_fb = 5 with episodes of about 400 steps; ours last 10-100 steps at 10 Hz (the
//! operator reacts after 3 steps, 0.3 s), and the defaults keep the paper's numbers in steps:
//! [`sensitivity`] measures what other values would have detected on the same curves.

use serde::Serialize;

use crate::pact::config::SegmentConfig;
use crate::pact::segments::localise;

/// One takeover's scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Overlap {
    pub precision: f64,
    /// `None` when the true window is empty.
    pub recall: Option<f64>,
    pub iou: f64,
}

/// Scores the detected inclusive `[t_a, t_r]` against the true window `[onset, t_h - 1]`.
pub fn overlap(detected: (usize, usize), onset: usize, t_h: usize) -> Overlap {
    let (a, r) = detected;
    let detected_len = r + 1 - a;
    let true_len = t_h.saturating_sub(onset);
    let intersection =
        if true_len == 0 { 0 } else { (r.min(t_h - 1) + 1).saturating_sub(a.max(onset)) };
    let union = detected_len + true_len - intersection;
    Overlap {
        precision: intersection as f64 / detected_len as f64,
        recall: (true_len > 0).then(|| intersection as f64 / true_len as f64),
        iou: intersection as f64 / union as f64,
    }
}

/// A trivial rule for where the suboptimal stretch before a takeover lies, to hold the progress
/// model's segments against: the last `steps` policy steps before t_h, or a window of that many
/// policy steps placed uniformly at random among those before t_h.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Baseline {
    Last { steps: usize },
    Random { steps: usize },
}

impl Baseline {
    /// The rule with its length given as `k`, and what `k` is (`role`): "the last k steps
    /// before t_h (k = W_fb)". The same text whatever k came to, so that reports of different
    /// runs line up.
    pub fn describe(self, role: &str) -> String {
        match self {
            Baseline::Last { .. } => format!("the last k steps before t_h (k = {role})"),
            Baseline::Random { .. } => format!("a random k-step window before t_h (k = {role})"),
        }
    }

    pub fn steps(self) -> usize {
        match self {
            Baseline::Last { steps } | Baseline::Random { steps } => steps,
        }
    }
}

/// The first step of the policy's stretch that ends at t_h: the step after the last operator
/// step before t_h, or 0.
pub fn policy_stretch_start(intervening: &[bool], t_h: usize) -> usize {
    intervening[..t_h.min(intervening.len())].iter().rposition(|&i| i).map_or(0, |i| i + 1)
}

/// The window `baseline` names before the takeover at t_h, inclusive, within the policy's
/// stretch (shorter where the stretch is); `None` when the policy had no step before t_h.
/// `draw(n)` picks uniformly in 0..n (a seeded generator's).
pub fn baseline_window(
    baseline: Baseline,
    intervening: &[bool],
    t_h: usize,
    draw: &mut impl FnMut(usize) -> usize,
) -> Option<(usize, usize)> {
    let start = policy_stretch_start(intervening, t_h);
    let available = t_h.checked_sub(start).filter(|n| *n > 0)?;
    match baseline {
        Baseline::Last { steps } => Some((t_h - steps.clamp(1, available), t_h - 1)),
        Baseline::Random { steps } => {
            let len = steps.clamp(1, available);
            let first = start + draw(available - len + 1);
            Some((first, first + len - 1))
        }
    }
}

/// Scores `baseline`'s window for every takeover with a known onset in `episodes`
/// ((operator flags, (t_h, onset) per takeover) each).
pub fn baseline_scores<'a>(
    baseline: Baseline,
    episodes: impl IntoIterator<Item = (&'a [bool], &'a [(usize, usize)])>,
    draw: &mut impl FnMut(usize) -> usize,
) -> Vec<Overlap> {
    let mut out = Vec::new();
    for (intervening, onsets) in episodes {
        for &(t_h, onset) in onsets {
            if let Some(window) = baseline_window(baseline, intervening, t_h, draw) {
                out.push(overlap(window, onset, t_h));
            }
        }
    }
    out
}

/// An episode's takeovers as (t_h, onset), for those whose deviation onset the operator
/// logged.
pub fn takeover_onsets(steps: &[crate::recording::StepRecord]) -> Vec<(usize, usize)> {
    steps
        .iter()
        .filter(|s| s.takeover_start)
        .filter_map(|s| Some((s.step as usize, s.deviation_onset_step? as usize)))
        .collect()
}

/// The median true window `t_h - onset` over takeovers (the upper median); `None` without any.
pub fn median_true_window(onsets: impl IntoIterator<Item = (usize, usize)>) -> Option<usize> {
    let mut lengths: Vec<usize> = onsets.into_iter().map(|(t_h, onset)| t_h - onset).collect();
    lengths.sort_unstable();
    lengths.get(lengths.len() / 2).copied()
}

/// Means over scored takeovers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    pub precision: f64,
    pub recall: f64,
    pub iou: f64,
    /// Takeovers scored.
    pub takeovers: usize,
}

pub fn mean_scores(overlaps: &[Overlap]) -> Option<Scores> {
    let mean = super::stats::mean;
    let recalls: Vec<f64> = overlaps.iter().filter_map(|o| o.recall).collect();
    Some(Scores {
        precision: mean(&overlaps.iter().map(|o| o.precision).collect::<Vec<_>>())?,
        recall: mean(&recalls).unwrap_or(0.0),
        iou: mean(&overlaps.iter().map(|o| o.iou).collect::<Vec<_>>())?,
        takeovers: overlaps.len(),
    })
}

/// One episode as localisation sees it: predicted progress, the operator's flags, and the
/// true onset of each takeover by its t_h.
pub struct LabelledCurve {
    pub progress: Vec<f32>,
    pub intervening: Vec<bool>,
    pub onsets: Vec<(usize, usize)>,
}

/// Localises every curve under `config` and scores each segment whose takeover has an onset.
pub fn score(curves: &[LabelledCurve], config: &SegmentConfig) -> Vec<Overlap> {
    curves
        .iter()
        .flat_map(|c| {
            localise(&c.progress, &c.intervening, config)
                .into_iter()
                .filter_map(|s| {
                    c.onsets
                        .iter()
                        .find(|(t_h, _)| *t_h == s.intervention_step)
                        .map(|&(t_h, onset)| overlap((s.start, s.end), onset, t_h))
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// One varied setting and what it scored.
#[derive(Debug, Clone, Serialize)]
pub struct SensitivityRow {
    /// The parameter varied (the paper's symbol) and its value; "default" for the base row.
    pub parameter: &'static str,
    pub value: f64,
    pub config: SegmentConfig,
    pub scores: Option<Scores>,
}

/// The values each parameter is tried at, one at a time around `base`.
pub fn variations(base: &SegmentConfig) -> Vec<(&'static str, f64, SegmentConfig)> {
    let mut out = vec![("default", 0.0, base.clone())];
    for w in [2, 8] {
        out.push(("W_reg", w as f64, SegmentConfig { regression_window_steps: w, ..base.clone() }));
    }
    for d in [0.02, 0.09] {
        out.push(("delta_reg", d, SegmentConfig { regression_threshold: d, ..base.clone() }));
    }
    for k in [1, 5] {
        out.push(("K", k as f64, SegmentConfig { recovery_steps: k, ..base.clone() }));
    }
    for w in [3, 10] {
        out.push(("W_fb", w as f64, SegmentConfig { fallback_window_steps: w, ..base.clone() }));
    }
    out
}

/// Scores under every variation of `base`.
pub fn sensitivity(curves: &[LabelledCurve], base: &SegmentConfig) -> Vec<SensitivityRow> {
    variations(base)
        .into_iter()
        .map(|(parameter, value, config)| SensitivityRow {
            parameter,
            value,
            scores: mean_scores(&score(curves, &config)),
            config,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baselines_place_their_windows_in_the_policys_stretch() {
        // Operator at steps 0-2, the policy from 3; takeover at t_h = 10.
        let intervening = [true, true, true, false, false, false, false, false, false, false, true];
        assert_eq!(policy_stretch_start(&intervening, 10), 3);
        assert_eq!(policy_stretch_start(&intervening, 2), 2, "inside the operator's run");
        let mut never = |_: usize| -> usize { unreachable!("last-k draws nothing") };
        let last = |steps| Baseline::Last { steps };
        assert_eq!(baseline_window(last(3), &intervening, 10, &mut never), Some((7, 9)));
        // Longer than the stretch: clipped to it.
        assert_eq!(baseline_window(last(20), &intervening, 10, &mut never), Some((3, 9)));
        // Right after a handback: no policy step before t_h.
        assert_eq!(baseline_window(last(3), &intervening, 3, &mut never), None);
        // Random: 7 policy steps, a 3-step window has 5 places; the draw picks the third.
        let mut third = |n: usize| {
            assert_eq!(n, 5);
            2
        };
        assert_eq!(
            baseline_window(Baseline::Random { steps: 3 }, &intervening, 10, &mut third),
            Some((5, 7))
        );
    }

    #[test]
    fn the_last_k_steps_score_by_hand() {
        // True window [7, 9] (onset 7, t_h 10): the last 3 steps are exactly it; the last 5
        // steps [5, 9] have precision 3/5, recall 1, IoU 3/5.
        let intervening = [false; 11];
        let onsets = [(10, 7)];
        let mut never = |_: usize| -> usize { unreachable!() };
        let three = baseline_scores(
            Baseline::Last { steps: 3 },
            [(&intervening[..], &onsets[..])],
            &mut never,
        );
        assert_eq!(three, vec![Overlap { precision: 1.0, recall: Some(1.0), iou: 1.0 }]);
        let five = baseline_scores(
            Baseline::Last { steps: 5 },
            [(&intervening[..], &onsets[..])],
            &mut never,
        );
        assert_eq!(five, vec![Overlap { precision: 0.6, recall: Some(1.0), iou: 0.6 }]);
        assert_eq!(median_true_window([(10, 7), (20, 10), (5, 4)]), Some(3));
        assert_eq!(median_true_window([]), None);
        assert_eq!(
            Baseline::Last { steps: 5 }.describe("W_fb"),
            "the last k steps before t_h (k = W_fb)"
        );
        assert_eq!(Baseline::Random { steps: 7 }.steps(), 7);
    }

    #[test]
    fn overlaps_count_steps() {
        // Detected [3, 6], true [5, 8] (onset 5, t_h 9): 2 shared steps (5, 6) of 4 detected and
        // 4 true, union 6.
        let o = overlap((3, 6), 5, 9);
        assert_eq!((o.precision, o.recall, o.iou), (0.5, Some(0.5), 2.0 / 6.0));
        // Exact match.
        assert_eq!(overlap((5, 8), 5, 9), Overlap { precision: 1.0, recall: Some(1.0), iou: 1.0 });
        // Disjoint: detected before the deviation began.
        let o = overlap((0, 2), 5, 9);
        assert_eq!((o.precision, o.recall, o.iou), (0.0, Some(0.0), 0.0));
        // The operator reacted at once (onset = t_h): nothing true to find.
        let o = overlap((6, 8), 9, 9);
        assert_eq!((o.precision, o.recall, o.iou), (0.0, None, 0.0));
        let s = mean_scores(&[overlap((3, 6), 5, 9), overlap((5, 8), 5, 9), overlap((6, 8), 9, 9)])
            .unwrap();
        assert!(
            (s.precision - 0.5).abs() < 1e-12
                && (s.recall - 0.75).abs() < 1e-12
                && s.takeovers == 3
        );
        assert_eq!(mean_scores(&[]), None);
    }

    #[test]
    fn localisation_is_scored_against_the_onsets_under_each_setting() {
        // Progress rises, drops 0.07 after step 4, climbs again from step 5; the operator takes
        // over at 9 after a deviation that began at 4.
        let progress = vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.33, 0.34, 0.35, 0.36, 0.38, 0.5, 0.6];
        let intervening: Vec<bool> = (0..12).map(|t| t >= 9).collect();
        let curve = LabelledCurve { progress, intervening, onsets: vec![(9, 4)] };
        let base = SegmentConfig {
            regression_window_steps: 4,
            regression_threshold: 0.045,
            recovery_steps: 3,
            fallback_window_steps: 5,
        };
        // Only step 4 is anomalous (p[5] = 0.33 < 0.4 - 0.045): the anchor; the recovery point
        // is 5 (steps 6, 7, 8 each increase): [4, 5] against the true [4, 8].
        let overlaps = score(std::slice::from_ref(&curve), &base);
        assert_eq!(overlaps, vec![overlap((4, 5), 4, 9)]);
        // A threshold above the drop (0.4 - 0.09 = 0.31 < 0.33) finds no anomaly: the fallback
        // window, the 5 steps [4, 8] before t_h, is the true window.
        let rows = sensitivity(std::slice::from_ref(&curve), &base);
        let high = rows.iter().find(|r| r.parameter == "delta_reg" && r.value == 0.09).unwrap();
        assert_eq!(high.scores.unwrap().iou, 1.0, "the fallback [4, 8] is the true window");
        assert_eq!(rows[0].parameter, "default");
        assert_eq!(rows.len(), 9);
    }
}
