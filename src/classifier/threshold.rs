//! The decision threshold of a success classifier, chosen on held-out episodes for precision:
//! a false success ends an episode early and teaches the policy that failing is success, so
//! the threshold is the lowest score whose precision reaches the target (the most recall the
//! target allows). A frame is classified a success when its score is at or above the
//! threshold.

use serde::{Deserialize, Serialize};

/// The confusion counts of scores against labels at one threshold.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub true_positives: usize,
    pub false_positives: usize,
    pub true_negatives: usize,
    pub false_negatives: usize,
}

impl Counts {
    /// (called, is a success) decisions counted.
    pub fn of_calls(calls: &[(bool, bool)]) -> Self {
        Self::of_decisions(calls.iter().copied())
    }

    /// `scores` as (score, is a success) classified at `threshold`.
    pub fn at(scores: &[(f64, bool)], threshold: f64) -> Self {
        Self::of_decisions(scores.iter().map(|&(score, positive)| (score >= threshold, positive)))
    }

    fn of_decisions(decisions: impl IntoIterator<Item = (bool, bool)>) -> Self {
        let mut counts = Counts::default();
        for (called, positive) in decisions {
            match (called, positive) {
                (true, true) => counts.true_positives += 1,
                (true, false) => counts.false_positives += 1,
                (false, false) => counts.true_negatives += 1,
                (false, true) => counts.false_negatives += 1,
            }
        }
        counts
    }

    /// Of the frames called successes, the share that were (none called: undefined).
    pub fn precision(&self) -> Option<f64> {
        let called = self.true_positives + self.false_positives;
        (called > 0).then(|| self.true_positives as f64 / called as f64)
    }

    /// Of the successes, the share called so (no successes: undefined).
    pub fn recall(&self) -> Option<f64> {
        let positives = self.true_positives + self.false_negatives;
        (positives > 0).then(|| self.true_positives as f64 / positives as f64)
    }
}

/// A threshold and what it scored where it was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chosen {
    pub threshold: f64,
    pub counts: Counts,
}

/// The lowest threshold, among the scores themselves, whose precision on `scores` is at least
/// `min_precision`: the most recall that precision allows. None when no threshold reaches it
/// (or there are no successes). Non-finite scores are never chosen.
pub fn choose(scores: &[(f64, bool)], min_precision: f64) -> Option<Chosen> {
    let mut sorted: Vec<(f64, bool)> =
        scores.iter().copied().filter(|(score, _)| score.is_finite()).collect();
    // Highest first: lowering the threshold past each distinct score calls those frames too.
    sorted.sort_by(|a, b| b.0.total_cmp(&a.0));
    let positives = sorted.iter().filter(|(_, p)| *p).count();
    if positives == 0 {
        return None;
    }
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut best: Option<f64> = None;
    let mut i = 0;
    while i < sorted.len() {
        let threshold = sorted[i].0;
        while i < sorted.len() && sorted[i].0 == threshold {
            if sorted[i].1 {
                tp += 1
            } else {
                fp += 1
            }
            i += 1;
        }
        if tp as f64 >= min_precision * (tp + fp) as f64 && tp > 0 {
            best = Some(threshold);
        }
    }
    best.map(|threshold| Chosen { threshold, counts: Counts::at(scores, threshold) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten frames, four successes; by hand, lowering the threshold through the scores:
    /// 0.95 (s) 1/1, 0.9 (s) 2/2, 0.8 (f) 2/3, 0.7 (s) 3/4, 0.6 (s) 4/5, then only failures.
    const SCORES: [(f64, bool); 10] = [
        (0.95, true),
        (0.9, true),
        (0.8, false),
        (0.7, true),
        (0.6, true),
        (0.5, false),
        (0.4, false),
        (0.3, false),
        (0.2, false),
        (0.1, false),
    ];

    #[test]
    fn counts_precision_and_recall_by_hand() {
        let c = Counts::at(&SCORES, 0.6);
        assert_eq!(
            c,
            Counts { true_positives: 4, false_positives: 1, true_negatives: 5, false_negatives: 0 }
        );
        assert_eq!(c.precision(), Some(0.8));
        assert_eq!(c.recall(), Some(1.0));
        let none_called = Counts::at(&SCORES, 2.0);
        assert_eq!(none_called.precision(), None);
        assert_eq!(none_called.recall(), Some(0.0));
    }

    #[test]
    fn the_threshold_is_the_lowest_score_that_keeps_the_precision() {
        // Precision 1 only down to 0.9: recall 2 of 4.
        let strict = choose(&SCORES, 0.97).unwrap();
        assert_eq!(strict.threshold, 0.9);
        assert_eq!((strict.counts.precision(), strict.counts.recall()), (Some(1.0), Some(0.5)));
        // 0.75 is reached again lower down, at 0.7 (3 of 4) and 0.6 (4 of 5): the lowest wins.
        let loose = choose(&SCORES, 0.75).unwrap();
        assert_eq!(loose.threshold, 0.6);
        assert_eq!(loose.counts.recall(), Some(1.0));
        // Precision 0.8 exactly at 0.6 counts as reaching 0.8.
        assert_eq!(choose(&SCORES, 0.8).unwrap().threshold, 0.6);
    }

    #[test]
    fn ties_are_one_threshold_and_impossible_targets_are_none() {
        // A success and a failure at the same score are called together: 0.5 precision there.
        let tied = [(0.9, true), (0.5, true), (0.5, false), (0.1, false)];
        assert_eq!(choose(&tied, 0.9).unwrap().threshold, 0.9);
        assert_eq!(choose(&tied, 0.6).unwrap().threshold, 0.5);
        // The top score a failure: precision 1 is out of reach.
        let failure_on_top = [(0.9, false), (0.5, true)];
        assert_eq!(choose(&failure_on_top, 1.0), None);
        assert_eq!(choose(&failure_on_top, 0.5).unwrap().threshold, 0.5);
        assert_eq!(choose(&[(0.3, false)], 0.5), None, "no successes");
        assert_eq!(choose(&[(f64::NAN, true), (0.2, true)], 1.0).unwrap().threshold, 0.2);
    }
}
