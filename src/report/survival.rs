//! Time to a success threshold as censored data: each run either reached the threshold at some
//! env step, or had not by the end of its budget (right-censored there). The Kaplan-Meier
//! estimate of the share of runs still short of it, its median, and the log-rank test of two
//! arms.
//!
//! Every run of a grid has the same budget, so every censored time is that budget: a run whose
//! first evaluation at the threshold came after the budget (the last episode may overshoot it)
//! counts as censored, so no arm gains or loses by how far its last episode ran past the end.

use serde::Serialize;

/// One run's time to the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TimeToEvent {
    /// When the threshold was reached, or when observation ended without it.
    pub env_steps: u64,
    pub reached: bool,
}

impl TimeToEvent {
    /// The first evaluation at the threshold (`first`, if any) censored at exactly `budget`.
    pub fn censored_at(first: Option<u64>, budget: u64) -> Self {
        match first {
            Some(steps) if steps <= budget => Self { env_steps: steps, reached: true },
            _ => Self { env_steps: budget, reached: false },
        }
    }
}

/// One step of a Kaplan-Meier curve: from `env_steps` on, the estimated share of runs still
/// short of the threshold, with its 95% interval (Greenwood's variance, clamped to [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurvivalStep {
    pub env_steps: u64,
    pub short: f64,
    pub low: f64,
    pub high: f64,
}

/// The Kaplan-Meier estimate of the share of runs not yet at the threshold: one step per
/// distinct time at which some run reached it, in time order (before the first, the share is
/// 1). A run censored at time t is still at risk at an event at t.
pub fn kaplan_meier(times: &[TimeToEvent]) -> Vec<SurvivalStep> {
    let mut events: Vec<u64> = times.iter().filter(|t| t.reached).map(|t| t.env_steps).collect();
    events.sort_unstable();
    events.dedup();
    let (mut short, mut greenwood) = (1.0f64, 0.0f64);
    events
        .into_iter()
        .map(|at| {
            let at_risk = times.iter().filter(|t| t.env_steps >= at).count() as f64;
            let reached = times.iter().filter(|t| t.reached && t.env_steps == at).count() as f64;
            short *= 1.0 - reached / at_risk;
            // d / (n (n - d)) is unbounded once everyone at risk reached it: the share is then 0
            // and so is its interval.
            if at_risk > reached {
                greenwood += reached / (at_risk * (at_risk - reached));
            }
            let half_width = 1.96 * short * greenwood.sqrt();
            SurvivalStep {
                env_steps: at,
                short,
                low: (short - half_width).max(0.0),
                high: (short + half_width).min(1.0),
            }
        })
        .collect()
}

/// The estimated share still short at `env_steps` (the last step at or before it).
pub fn short_at(curve: &[SurvivalStep], env_steps: u64) -> SurvivalStep {
    curve.iter().take_while(|s| s.env_steps <= env_steps).last().copied().unwrap_or(SurvivalStep {
        env_steps: 0,
        short: 1.0,
        low: 1.0,
        high: 1.0,
    })
}

/// The Kaplan-Meier median: the first time at which at most half the runs are estimated still
/// short; `None` when the curve never gets there (fewer than half reached by the end).
pub fn median(curve: &[SurvivalStep]) -> Option<u64> {
    curve.iter().find(|s| s.short <= 0.5 + 1e-12).map(|s| s.env_steps)
}

/// The two-sided log-rank test of equal times to the threshold in `a` and `b`: at each distinct
/// event time, the events of `a` against those expected from the runs at risk in both, summed
/// into a chi-square statistic with one degree of freedom. `None` when neither arm has an event
/// (nothing to compare).
pub fn log_rank_p_value(a: &[TimeToEvent], b: &[TimeToEvent]) -> Option<f64> {
    let mut events: Vec<u64> =
        a.iter().chain(b).filter(|t| t.reached).map(|t| t.env_steps).collect();
    events.sort_unstable();
    events.dedup();
    if events.is_empty() {
        return None;
    }
    let at_risk = |arm: &[TimeToEvent], at: u64| arm.iter().filter(|t| t.env_steps >= at).count();
    let reached = |arm: &[TimeToEvent], at: u64| {
        arm.iter().filter(|t| t.reached && t.env_steps == at).count()
    };
    let (mut observed_minus_expected, mut variance) = (0.0f64, 0.0f64);
    for at in events {
        let (n_a, n_b) = (at_risk(a, at) as f64, at_risk(b, at) as f64);
        let n = n_a + n_b;
        let d = (reached(a, at) + reached(b, at)) as f64;
        observed_minus_expected += reached(a, at) as f64 - d * n_a / n;
        if n > 1.0 {
            variance += d * (n_a / n) * (n_b / n) * (n - d) / (n - 1.0);
        }
    }
    if variance <= 0.0 {
        // Every event fell where only one arm was at risk: no information on the difference.
        return Some(1.0);
    }
    let chi_square = observed_minus_expected.powi(2) / variance;
    Some(chi_square_1_p_value(chi_square))
}

/// P(X >= x) for X chi-square with one degree of freedom: erfc(sqrt(x / 2)).
pub fn chi_square_1_p_value(x: f64) -> f64 {
    erfc((x.max(0.0) / 2.0).sqrt())
}

/// The complementary error function, by the Chebyshev fit of Numerical Recipes (`erfcc`,
/// fractional error below 1.2e-7 everywhere).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let value = t * poly.exp();
    if x >= 0.0 { value } else { 2.0 - value }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reached(env_steps: u64) -> TimeToEvent {
        TimeToEvent { env_steps, reached: true }
    }

    fn censored(env_steps: u64) -> TimeToEvent {
        TimeToEvent { env_steps, reached: false }
    }

    #[test]
    fn a_crossing_past_the_budget_is_censored_at_the_budget() {
        assert_eq!(TimeToEvent::censored_at(Some(9_000), 15_000), reached(9_000));
        assert_eq!(TimeToEvent::censored_at(Some(15_000), 15_000), reached(15_000));
        // The final evaluation after an episode that ran 40 steps past the budget.
        assert_eq!(TimeToEvent::censored_at(Some(15_040), 15_000), censored(15_000));
        assert_eq!(TimeToEvent::censored_at(None, 15_000), censored(15_000));
    }

    #[test]
    fn kaplan_meier_by_hand() {
        // Five runs: reached at 2, 4, 4; one censored at 3, one at 5.
        // t = 2: 5 at risk, 1 reached -> 4/5 = 0.8.
        // t = 4: 3 at risk (the one censored at 3 left), 2 reached -> 0.8 * 1/3 = 0.2667.
        let times = [reached(2), censored(3), reached(4), reached(4), censored(5)];
        let curve = kaplan_meier(&times);
        assert_eq!(curve.len(), 2);
        assert_eq!(curve[0].env_steps, 2);
        assert!((curve[0].short - 0.8).abs() < 1e-12);
        assert!((curve[1].short - 0.8 / 3.0).abs() < 1e-12);
        // Greenwood: 1 / (5 * 4) + 2 / (3 * 1) = 0.05 + 0.6667; at t = 2 the standard error is
        // 0.8 * sqrt(0.05) = 0.1789, so the interval is 0.8 -+ 0.3506, capped at 1.
        assert!((curve[0].low - (0.8 - 1.96 * 0.8 * 0.05f64.sqrt())).abs() < 1e-12);
        assert_eq!(curve[0].high, 1.0);
        assert_eq!(median(&curve), Some(4));
        assert_eq!(short_at(&curve, 1).short, 1.0);
        assert_eq!(short_at(&curve, 3).short, curve[0].short);
        assert_eq!(short_at(&curve, 100).short, curve[1].short);
    }

    #[test]
    fn without_half_reached_there_is_no_median() {
        let times = [reached(10), censored(20), censored(20)];
        let curve = kaplan_meier(&times);
        assert!((curve[0].short - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(median(&curve), None);
        // All censored: no step at all, the share stays 1.
        assert!(kaplan_meier(&[censored(20), censored(20)]).is_empty());
        // Everyone reached at once: the share and its interval are 0.
        let all = kaplan_meier(&[reached(5), reached(5)]);
        assert_eq!((all[0].short, all[0].low, all[0].high), (0.0, 0.0, 0.0));
    }

    #[test]
    fn log_rank_by_hand() {
        // a reached at 1 and 2; b at 3, one b run censored at 4.
        // t = 1: n_a 2, n_b 2, d 1 (a): E_a 0.5, V 1 * 1/2 * 1/2 * 3/3 = 0.25.
        // t = 2: n_a 1, n_b 2, d 1 (a): E_a 1/3, V 1 * 1/3 * 2/3 * 2/2 = 2/9.
        // t = 3: n_a 0: E_a 0, V 0.
        // O_a - E_a = 2 - 5/6 = 7/6; V = 17/36; chi^2 = (49/36) / (17/36) = 49/17 = 2.882.
        // p = erfc(sqrt(2.882 / 2)) = 0.08956.
        let p = log_rank_p_value(&[reached(1), reached(2)], &[reached(3), censored(4)]).unwrap();
        assert!((p - 0.089_56).abs() < 1e-4, "{p}");
        // Symmetric in the arms.
        let q = log_rank_p_value(&[reached(3), censored(4)], &[reached(1), reached(2)]).unwrap();
        assert!((p - q).abs() < 1e-12);
        // Identical arms: O = E, p = 1.
        let arm = [reached(1), reached(5), censored(9)];
        assert!((log_rank_p_value(&arm, &arm).unwrap() - 1.0).abs() < 1e-6);
        // No run of either arm reached it: nothing to test.
        assert_eq!(log_rank_p_value(&[censored(9)], &[censored(9)]), None);
    }

    #[test]
    fn erfc_and_the_chi_square_tail_match_tables() {
        assert!((erfc(0.0) - 1.0).abs() < 1e-7);
        assert!((erfc(1.0) - 0.157_299_21).abs() < 1e-7);
        assert!((erfc(-1.0) - 1.842_700_79).abs() < 1e-7);
        // The 5% critical value of chi-square(1) is 3.841 (1.96^2).
        assert!((chi_square_1_p_value(3.841_459) - 0.05).abs() < 1e-6);
        assert!((chi_square_1_p_value(6.634_897) - 0.01).abs() < 1e-6);
        assert!((chi_square_1_p_value(0.0) - 1.0).abs() < 1e-7);
    }
}
