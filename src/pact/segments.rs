//! Suboptimal segment localisation (paper Eq. 4-5 and the appendix) as a pure function over one
//! episode's predicted progress curve and its intervention flags.
//!
//! Definitions, for an intervention point t_h (the first step of a continuous takeover):
//! - the **search window** is the run of policy-controlled steps that ends at t_h - 1 (from the
//!   end of the previous takeover, or step 0): a segment only ever holds the policy's own steps;
//! - step t is **anomalous** when progress drops by more than delta_reg within the next
//!   W_reg steps, never looking past t_h: `exists w in 1..=min(W_reg, t_h - t)` with
//!   `p[t + w] < p[t] - delta_reg`;
//! - an **anomaly start** is an anomalous step whose predecessor in the window is not
//!   anomalous; the anchor t_a is the nearest (latest) anomaly start before t_h. The paper
//!   reads two ways here: Eq. 4 takes the *earliest* anomalous step of the window (the min
//!   over it), the appendix the anomaly start nearest before the intervention. This uses the
//!   appendix's reading: in a long window with an early, recovered dip, the earliest one would
//!   stretch the segment over policy steps that were fine by the progress model's own account;
//! - the **recovery point** t_r is the first t > t_a followed by K consecutive increases that
//!   are all observed before the operator acts (`t + K <= t_h`); without one, t_r = t_h - 1;
//! - with **no anomaly** in the window, the segment falls back to the W_fb steps before t_h
//!   (clipped to the window);
//! - t_h = 0 has no policy step before it and gives no segment.
//!
//! The segment is the inclusive range [t_a, t_r]. Its weights are
//! omega(t) = exp(-beta (t_r - t) / (t_r - t_a)): exp(-beta) at t_a, 1 at t_r; a single-step
//! segment (t_a = t_r) has the limit value 1.

use serde::{Deserialize, Serialize};

use crate::pact::config::SegmentConfig;

/// How a segment's anchor was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentKind {
    /// A regression anchor followed by a recovery (K increases) before t_h.
    Recovered,
    /// A regression anchor with no recovery before t_h: t_r = t_h - 1.
    Unrecovered,
    /// No anomaly before t_h: the W_fb steps before it.
    Fallback,
}

impl SegmentKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SegmentKind::Recovered => "recovered",
            SegmentKind::Unrecovered => "unrecovered",
            SegmentKind::Fallback => "fallback",
        }
    }
}

/// A candidate suboptimal segment [start, end] (t_a, t_r, inclusive) before the intervention
/// point `intervention_step` (t_h).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segment {
    /// t_a
    pub start: usize,
    /// t_r (inclusive)
    pub end: usize,
    /// t_h
    pub intervention_step: usize,
    pub kind: SegmentKind,
}

impl Segment {
    /// Its number of steps (at least 1: a segment holds its start and its end).
    pub fn steps(&self) -> usize {
        self.end - self.start + 1
    }

    pub fn contains(&self, t: usize) -> bool {
        (self.start..=self.end).contains(&t)
    }
}

/// The intervention points t_h: the first step of every continuous takeover.
pub fn intervention_points(intervening: &[bool]) -> Vec<usize> {
    (0..intervening.len()).filter(|&t| intervening[t] && (t == 0 || !intervening[t - 1])).collect()
}

/// One segment per intervention point with a policy step before it, in order of t_h.
///
/// `progress[t]` is p_t = f_psi(o_t) at the state of step t; `intervening[t]` says the
/// operator executed step t. Both have the episode's length.
pub fn localise(progress: &[f32], intervening: &[bool], config: &SegmentConfig) -> Vec<Segment> {
    assert_eq!(progress.len(), intervening.len(), "one progress value per step");
    intervention_points(intervening)
        .into_iter()
        .filter_map(|t_h| localise_one(progress, intervening, t_h, config))
        .collect()
}

fn localise_one(
    p: &[f32],
    intervening: &[bool],
    t_h: usize,
    config: &SegmentConfig,
) -> Option<Segment> {
    // The policy-controlled run [window_start, t_h).
    let mut window_start = t_h;
    while window_start > 0 && !intervening[window_start - 1] {
        window_start -= 1;
    }
    if window_start == t_h {
        return None;
    }
    let delta = config.regression_threshold as f32;
    let anomalous = |t: usize| {
        let reach = config.regression_window_steps.min(t_h - t);
        (1..=reach).any(|w| p[t + w] < p[t] - delta)
    };
    let anchor = (window_start..t_h)
        .rev()
        .find(|&t| anomalous(t) && (t == window_start || !anomalous(t - 1)));
    let Some(t_a) = anchor else {
        let start = t_h.saturating_sub(config.fallback_window_steps).max(window_start);
        return Some(Segment {
            start,
            end: t_h - 1,
            intervention_step: t_h,
            kind: SegmentKind::Fallback,
        });
    };
    let k = config.recovery_steps;
    let recovered =
        (t_a + 1..t_h).find(|&t| t + k <= t_h && (1..=k).all(|i| p[t + i] - p[t + i - 1] > 0.0));
    Some(match recovered {
        Some(t_r) => {
            Segment { start: t_a, end: t_r, intervention_step: t_h, kind: SegmentKind::Recovered }
        }
        None => Segment {
            start: t_a,
            end: t_h - 1,
            intervention_step: t_h,
            kind: SegmentKind::Unrecovered,
        },
    })
}

/// omega(t) = exp(-beta (t_r - t) / (t_r - t_a)) for t in [t_a, t_r]; 1 when t_a = t_r.
pub fn correction_weight(segment: &Segment, t: usize, beta: f64) -> f64 {
    assert!(
        segment.contains(t),
        "step {t} is outside the segment [{}, {}]",
        segment.start,
        segment.end
    );
    if segment.end == segment.start {
        return 1.0;
    }
    (-beta * (segment.end - t) as f64 / (segment.end - segment.start) as f64).exp()
}

#[cfg(test)]
#[allow(
    clippy::single_range_in_vec_init,
    reason = "each test lists an episode's intervention ranges; often there is one"
)]
mod tests {
    use super::*;

    fn config() -> SegmentConfig {
        SegmentConfig {
            regression_window_steps: 4,
            regression_threshold: 0.045,
            recovery_steps: 3,
            fallback_window_steps: 5,
        }
    }

    /// Policy everywhere except the takeover steps listed.
    fn flags(len: usize, operator_steps: &[std::ops::Range<usize>]) -> Vec<bool> {
        (0..len).map(|t| operator_steps.iter().any(|r| r.contains(&t))).collect()
    }

    fn seg(start: usize, end: usize, t_h: usize, kind: SegmentKind) -> Segment {
        Segment { start, end, intervention_step: t_h, kind }
    }

    #[test]
    fn a_clean_drop_and_recovery() {
        // t:      0    1    2    3    4    5     6    7    8    9    10    11
        let p = [0.0, 0.1, 0.2, 0.3, 0.2, 0.15, 0.2, 0.25, 0.3, 0.3, 0.32, 0.35];
        // Anomalous: t=2 (p[5] = 0.15 < 0.2 - 0.045), t=3 (p[4] = 0.2 < 0.255), t=4
        // (p[5] = 0.15 < 0.155); t=1 never falls below 0.055 and t >= 5 never drops: one run,
        // starting at 2. Recovery: the first t > 2 with three rises after it, all by t_h = 10:
        // t=3 (0.3 -> 0.2) and t=4 (0.2 -> 0.15) fail, t=5 (0.15, 0.2, 0.25, 0.3) holds.
        let got = localise(&p, &flags(12, &[10..12]), &config());
        assert_eq!(got, vec![seg(2, 5, 10, SegmentKind::Recovered)]);
    }

    #[test]
    fn a_drop_with_no_recovery_before_the_intervention() {
        let p = [0.1, 0.2, 0.3, 0.25, 0.2, 0.22, 0.18, 0.3];
        // t=2: p[4] = 0.2 < 0.255: anomalous; t=1: p[2..5] >= 0.2 > 0.155: not. Anchor 2.
        // Increases after 2: 4->5 only, then a fall: no 3 in a row before t_h = 7.
        let got = localise(&p, &flags(8, &[7..8]), &config());
        assert_eq!(got, vec![seg(2, 6, 7, SegmentKind::Unrecovered)]);
    }

    #[test]
    fn no_anomaly_falls_back_to_the_steps_before_the_intervention() {
        let p: Vec<f32> = (0..12).map(|t| t as f32 * 0.05).collect();
        let got = localise(&p, &flags(12, &[9..12]), &config());
        assert_eq!(got, vec![seg(4, 8, 9, SegmentKind::Fallback)]);
        // Fewer than W_fb policy steps: clipped at the episode start.
        let got = localise(&p, &flags(12, &[3..12]), &config());
        assert_eq!(got, vec![seg(0, 2, 3, SegmentKind::Fallback)]);
    }

    #[test]
    fn a_flat_curve_is_no_anomaly() {
        let p = [0.3f32; 10];
        assert_eq!(
            localise(&p, &flags(10, &[8..10]), &config()),
            vec![seg(3, 7, 8, SegmentKind::Fallback)]
        );
    }

    #[test]
    fn several_interventions_search_only_their_own_policy_run() {
        //            0    1    2    3    4     5     6    7    8    9   10   11   12   13
        let p = [0.0, 0.2, 0.1, 0.2, 0.3, 0.35, 0.4, 0.45, 0.5, 0.4, 0.3, 0.35, 0.4, 0.5];
        // Takeover A at t_h = 3 (steps 3..5). Window [0, 3): t=1 drops to 0.1 (< 0.155) at
        // w=1: anomalous; t=0 never drops. Anchor 1, no room for 3 increases -> t_r = 2.
        // Takeover B at t_h = 11 (steps 11..14). Window [5, 11): t=8: p[9] = 0.4 < 0.455;
        // t=9: p[10] = 0.3 < 0.355; t=7: p[9] = 0.4 < 0.405; t=6: p[10] = 0.3 < 0.355;
        // t=5: window 1..=4 reaches p[9] = 0.4, never < 0.305: not. Anchor 6.
        // Recovery after 6 needs increases at t+1..t+3 <= 11: t=...: 7->8 up, 8->9 down;
        // 10->11 up but t=9 needs p[10]>p[9]: no. None -> t_r = 10.
        let got = localise(&p, &flags(14, &[3..5, 11..14]), &config());
        assert_eq!(
            got,
            vec![seg(1, 2, 3, SegmentKind::Unrecovered), seg(6, 10, 11, SegmentKind::Unrecovered)]
        );
    }

    #[test]
    fn the_nearest_of_two_anomalies_is_the_anchor() {
        //           0    1    2    3    4    5    6    7    8    9   10   11
        let p = [0.5, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.5, 0.55, 0.6, 0.6];
        // Anomaly starts at 0 (0.3 < 0.455) and at 4..7: t=4: p[5..8] >= 0.5 > 0.405; not.
        // t=5: p[6..=9] >= 0.5, not < 0.455. t=6: p[8] = 0.5 < 0.505 yes -> start 6; t=7 too.
        // Recovery after 6: t=7? 7->8 down. t=8: 8->9, 9->10 up, 10->11 flat: no. None
        // before t_h = 11 -> t_r = 10.
        let got = localise(&p, &flags(12, &[11..12]), &config());
        assert_eq!(got, vec![seg(6, 10, 11, SegmentKind::Unrecovered)]);
    }

    #[test]
    fn anomalies_at_the_first_and_the_last_policy_step() {
        // First step: p drops right after step 0; recovery at t=1 (three rises to t=4 <= 6).
        let p = [0.5, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65];
        assert_eq!(
            localise(&p, &flags(7, &[6..7]), &config()),
            vec![seg(0, 1, 6, SegmentKind::Recovered)]
        );
        // Last step: the only drop is into t_h itself (w = 1 = t_h - t): a single-step segment.
        let p = [0.1, 0.2, 0.3, 0.4, 0.5, 0.4];
        assert_eq!(
            localise(&p, &flags(6, &[5..6]), &config()),
            vec![seg(4, 4, 5, SegmentKind::Unrecovered)]
        );
    }

    #[test]
    fn intervention_at_step_zero_or_one() {
        let p = [0.5, 0.2, 0.3, 0.4];
        // t_h = 0: no policy step before it.
        assert!(localise(&p, &flags(4, &[0..2]), &config()).is_empty());
        // t_h = 1 with a drop 0 -> 1: anchor 0, t_r = 0.
        assert_eq!(
            localise(&p, &flags(4, &[1..4]), &config()),
            vec![seg(0, 0, 1, SegmentKind::Unrecovered)]
        );
        // t_h = 1 without a drop: fallback [0, 0].
        let p = [0.1, 0.2, 0.3, 0.4];
        assert_eq!(
            localise(&p, &flags(4, &[1..4]), &config()),
            vec![seg(0, 0, 1, SegmentKind::Fallback)]
        );
    }

    #[test]
    fn a_demonstration_without_policy_steps_has_no_segments() {
        assert!(localise(&[0.1, 0.5, 0.2], &[true, true, true], &config()).is_empty());
        assert!(localise(&[0.1, 0.5, 0.2], &[false, false, false], &config()).is_empty());
    }

    #[test]
    fn intervention_points_are_takeover_starts() {
        assert_eq!(intervention_points(&flags(10, &[0..2, 4..5, 7..10])), vec![0, 4, 7]);
    }

    #[test]
    fn omega_at_the_segment_ends() {
        let s = seg(2, 6, 7, SegmentKind::Unrecovered);
        // t_a: exp(-3) = 0.049787; t_r: 1; midpoint t = 4: exp(-1.5) = 0.223130.
        assert!((correction_weight(&s, 2, 3.0) - 0.049_787_068).abs() < 1e-9);
        assert_eq!(correction_weight(&s, 6, 3.0), 1.0);
        assert!((correction_weight(&s, 4, 3.0) - 0.223_130_160).abs() < 1e-9);
        // beta = 0: flat weights.
        assert_eq!(correction_weight(&s, 2, 0.0), 1.0);
        // Single-step segment: the t -> t_r limit, 1.
        assert_eq!(correction_weight(&seg(3, 3, 4, SegmentKind::Fallback), 3, 3.0), 1.0);
    }
}
