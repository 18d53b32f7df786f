//! When a classifier, as the reward, would end each episode, against the task's rule: the
//! reward ends an episode at the classifier's *first call* (the frame that makes
//! `consecutive_calls` frames in a row at or above the threshold), so what matters to a
//! training is not how many frames it gets right but whether that first call comes before the rule's first success (a false success: the policy is paid
//! for a state short of the task), on the same frame, after it (the episode goes on, and the
//! state paid for lies past the rule's), or never (a missed success).
//!
//! Frame counts ([`super::threshold::Counts`]) hide this: a few false frames right before each
//! success cost little precision, yet end every episode one step early.

use serde::{Deserialize, Serialize};

use crate::util::plural::count;

/// Episodes by where the classifier's first call fell against the rule's first success.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FirstCalls {
    /// Frames in a row at or above the threshold that make a call.
    pub consecutive_calls: usize,
    pub episodes: usize,
    /// First call before the rule's first success, or in an episode the rule never saw done.
    pub early: usize,
    /// Frames from the first call to the rule's first success, for each early episode the rule
    /// saw done.
    pub early_by_frames: Vec<usize>,
    /// First call on the rule's first success frame.
    pub on_time: usize,
    /// Frames from the rule's first success to the first call, for each episode called late.
    pub late_by_frames: Vec<usize>,
    /// The rule saw success; the classifier never called one.
    pub missed: usize,
    /// Neither saw success.
    pub neither: usize,
}

impl FirstCalls {
    /// Sorts `episodes`, each a sequence of (score, the rule's label) in frame order: a call
    /// is the frame that makes `consecutive_calls` (at least 1) frames in a row scoring at or
    /// above `threshold`.
    pub fn of<'a>(
        episodes: impl IntoIterator<Item = &'a [(f64, bool)]>,
        threshold: f64,
        consecutive_calls: usize,
    ) -> Self {
        let mut out = FirstCalls { consecutive_calls, ..FirstCalls::default() };
        for frames in episodes {
            out.episodes += 1;
            let rule = frames.iter().position(|&(_, label)| label);
            let call =
                first_call(frames.iter().map(|&(score, _)| score), threshold, consecutive_calls);
            match (call, rule) {
                (None, None) => out.neither += 1,
                (None, Some(_)) => out.missed += 1,
                (Some(_), None) => out.early += 1,
                (Some(c), Some(r)) if c < r => {
                    out.early += 1;
                    out.early_by_frames.push(r - c);
                }
                (Some(c), Some(r)) if c == r => out.on_time += 1,
                (Some(c), Some(r)) => out.late_by_frames.push(c - r),
            }
        }
        out
    }

    /// Splits `scored` (score, label, episode) into episodes by consecutive episode number.
    pub fn of_samples(
        scored: &[(f64, bool, usize)],
        threshold: f64,
        consecutive_calls: usize,
    ) -> Self {
        let episodes: Vec<Vec<(f64, bool)>> = scored
            .chunk_by(|a, b| a.2 == b.2)
            .map(|episode| episode.iter().map(|&(score, label, _)| (score, label)).collect())
            .collect();
        Self::of(episodes.iter().map(Vec::as_slice), threshold, consecutive_calls)
    }

    /// In a sentence, for `pact classifier eval`.
    pub fn describe(&self) -> String {
        let by = |frames: &[usize]| {
            if frames.is_empty() {
                return String::new();
            }
            let mean = frames.iter().sum::<usize>() as f64 / frames.len() as f64;
            let max = frames.iter().max().copied().unwrap_or(0);
            format!(" (by {mean:.1} frames on average, at most {max})")
        };
        format!(
            "as the reward ({} in a row), of {} episodes its first call came before the rule's success in {}{} \
             (false successes), on it in {}, after it in {}{}, never in {} the rule saw done; \
             {} done by neither",
            count(self.consecutive_calls, "frame"),
            self.episodes,
            self.early,
            by(&self.early_by_frames),
            self.on_time,
            self.late_by_frames.len(),
            by(&self.late_by_frames),
            self.missed,
            self.neither
        )
    }
}

/// `scored` (score, the rule's label, episode; frames in order, each episode's together) as a
/// reward decides each frame: done where the frame completes `consecutive_calls` (at least 1)
/// scores in a row at or above `threshold` within its episode, beside the rule's label. A
/// single high frame right before a success, which the reward's run of calls passes over,
/// counts against frame-by-frame precision but never pays a policy.
pub fn as_called(
    scored: &[(f64, bool, usize)],
    threshold: f64,
    consecutive_calls: usize,
) -> Vec<(bool, bool)> {
    scored
        .chunk_by(|a, b| a.2 == b.2)
        .flat_map(|episode| {
            let mut run = CallRun::new(consecutive_calls);
            episode.iter().map(move |&(score, label, _)| (run.next(score >= threshold), label))
        })
        .collect()
}

/// An episode's calls so far: whether the latest frame completes the run of calls that makes
/// a success. The classifier reward ([`super::env::ClassifiedEnv`]) keeps one per episode.
#[derive(Debug, Clone, Copy)]
pub struct CallRun {
    needed: usize,
    in_a_row: usize,
}

impl CallRun {
    /// A success takes `consecutive_calls` (at least 1) calls in a row.
    pub fn new(consecutive_calls: usize) -> Self {
        Self { needed: consecutive_calls.max(1), in_a_row: 0 }
    }

    /// A new episode: no calls yet.
    pub fn restart(&mut self) {
        self.in_a_row = 0;
    }

    /// The next frame, called done or not: whether it makes the success.
    pub fn next(&mut self, called: bool) -> bool {
        self.in_a_row = if called { self.in_a_row + 1 } else { 0 };
        self.in_a_row >= self.needed
    }
}

/// The index of the frame that makes `consecutive_calls` (at least 1) scores in a row at or
/// above `threshold`: the step a classifier reward ends an episode on. None: no such frame.
pub fn first_call(
    scores: impl IntoIterator<Item = f64>,
    threshold: f64,
    consecutive_calls: usize,
) -> Option<usize> {
    let mut run = CallRun::new(consecutive_calls);
    scores.into_iter().position(|score| run.next(score >= threshold))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_is_called_where_it_completes_a_run_of_high_scores_in_its_episode() {
        // Two in a row at 0.5. Episode 0: one high frame a step early (passed over), then the
        // success; episode 1 starts a new run (its first frame cannot complete episode 0's).
        let scored = [
            (0.1, false, 0),
            (0.9, false, 0),
            (0.2, false, 0),
            (0.8, true, 0),
            (0.9, true, 0),
            (0.7, false, 1),
            (0.6, true, 1),
        ];
        let called: Vec<bool> = as_called(&scored, 0.5, 2).iter().map(|c| c.0).collect();
        assert_eq!(called, [false, false, false, false, true, false, true]);
        let labels: Vec<bool> = as_called(&scored, 0.5, 2).iter().map(|c| c.1).collect();
        assert_eq!(labels, [false, false, false, true, true, false, true]);
        // One call needed: each frame at or above the threshold is called.
        let called: Vec<bool> = as_called(&scored, 0.5, 1).iter().map(|c| c.0).collect();
        assert_eq!(called, [false, true, false, true, true, true, true]);
    }

    const T: f64 = 0.9;

    fn one(frames: &[(f64, bool)]) -> FirstCalls {
        FirstCalls::of([frames], T, 1)
    }

    #[test]
    fn a_call_needs_its_run_of_frames() {
        // (scores, consecutive calls, the frame that makes the call)
        let cases: [(&[f64], usize, Option<usize>); 7] = [
            (&[0.1, 0.95, 0.99], 1, Some(1)),
            (&[0.1, 0.95, 0.99], 2, Some(2)),
            (&[0.95, 0.1, 0.95, 0.1], 2, None),
            (&[0.95, 0.1, 0.95, 0.9, 0.99], 3, Some(4)),
            (&[0.9], 1, Some(0)),
            (&[0.9], 0, Some(0)),
            (&[], 1, None),
        ];
        for (scores, k, expected) in cases {
            assert_eq!(first_call(scores.iter().copied(), T, k), expected, "{scores:?}, {k}");
        }
    }

    #[test]
    fn a_restarted_run_needs_all_its_calls_again() {
        let mut run = CallRun::new(2);
        assert!(!run.next(true));
        run.restart();
        assert!(!run.next(true), "the call before the restart does not count");
        assert!(run.next(true));
    }

    #[test]
    fn two_calls_in_a_row_turn_a_frame_early_call_into_one_on_time() {
        // The frame before success scores above the threshold, as it does near a rule's edge.
        let frames = [(0.1, false), (0.95, false), (0.99, true), (0.98, true)];
        assert_eq!(FirstCalls::of([&frames[..]], T, 1).early, 1);
        let two = FirstCalls::of([&frames[..]], T, 2);
        assert_eq!((two.early, two.on_time), (0, 1));
    }

    #[test]
    fn each_case_is_sorted_by_its_first_frames() {
        let sorted = |f: fn(&mut FirstCalls)| {
            let mut expected =
                FirstCalls { consecutive_calls: 1, episodes: 1, ..Default::default() };
            f(&mut expected);
            expected
        };
        type Case<'a> = (&'a str, &'a [(f64, bool)], FirstCalls);
        let cases: [Case; 6] = [
            (
                "a call one frame short",
                &[(0.1, false), (0.95, false), (0.99, true)],
                sorted(|e| {
                    e.early = 1;
                    e.early_by_frames = vec![1];
                }),
            ),
            ("a call with no success", &[(0.1, false), (0.92, false)], sorted(|e| e.early = 1)),
            (
                "on the success frame",
                &[(0.1, false), (0.9, true), (0.2, true)],
                sorted(|e| e.on_time = 1),
            ),
            (
                "two frames late",
                &[(0.1, true), (0.5, true), (0.91, true)],
                sorted(|e| e.late_by_frames = vec![2]),
            ),
            ("success never called", &[(0.1, false), (0.89, true)], sorted(|e| e.missed = 1)),
            ("nothing", &[(0.1, false), (0.2, false)], sorted(|e| e.neither = 1)),
        ];
        for (case, frames, expected) in cases {
            assert_eq!(one(frames), expected, "{case}");
        }
    }

    #[test]
    fn a_false_frame_after_the_first_call_changes_nothing() {
        // Only the first call ends the episode: later frames, right or wrong, are never seen.
        let got = one(&[(0.1, false), (0.95, true), (0.99, false), (0.1, true)]);
        assert_eq!(got.on_time, 1);
        assert_eq!(got.early, 0);
    }

    #[test]
    fn samples_split_into_episodes_by_their_number() {
        let scored = [
            (0.95, false, 0), // episode 0: early
            (0.99, true, 0),
            (0.1, false, 1), // episode 1: late by 1
            (0.2, true, 1),
            (0.97, true, 1),
            (0.1, true, 2), // episode 2: missed
        ];
        let got = FirstCalls::of_samples(&scored, T, 1);
        assert_eq!(got.episodes, 3);
        assert_eq!((got.early, got.late_by_frames.clone(), got.missed), (1, vec![1], 1));
        assert!(got.describe().contains("after it in 1 (by 1.0 frames on average, at most 1)"));
    }

    #[test]
    fn no_samples_no_episodes() {
        let none = FirstCalls::of_samples(&[], T, 2);
        assert_eq!((none.episodes, none.consecutive_calls), (0, 2));
    }
}
