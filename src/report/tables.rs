//! The report's tables, computed from finished runs: each cell a mean over seeds with its 95%
//! bootstrap interval, and for PACT against every other arm the paired difference over seeds
//! with its interval and tests ([`super::stats`]).

use serde::Serialize;

use super::kinematics::{direction_deviation_deg, normal_windows, path_efficiency};
use super::localisation::{Baseline, baseline_window};
use super::runs::{Paths, Run};
use super::stats::{Estimate, PairedComparison, bootstrap_mean, paired};
use super::survival::{kaplan_meier, log_rank_p_value, median};
use crate::pact::Algo;
use crate::pact::segments::intervention_points;

/// Fractions of the budget at which success is reported along the way.
pub const BUDGET_FRACTIONS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];
/// Successful intervention episodes averaged at the end of training for Table 3 (the paper's
/// protocol: about 20).
pub const END_OF_TRAINING_EPISODES: usize = 20;

/// Table 1's cells for one algorithm on one task.
#[derive(Debug, Clone, Serialize)]
pub struct ArmRow {
    pub algo: String,
    pub seeds: Vec<u64>,
    /// Final success rate on the held-out seeds.
    pub success_rate: Estimate,
    /// Operator-executed steps over all training steps.
    pub intervention_rate: Estimate,
    pub final_intervention_rate: Estimate,
    /// Env steps at the control rate, minutes.
    pub robot_minutes: Estimate,
    /// Robot minutes to the first evaluation at >= 90%, restricted to the budget (a run that
    /// did not reach it by then counts the budget: the restricted mean time), how many runs
    /// reached it, and the Kaplan-Meier median (`None` while fewer than half did).
    pub robot_minutes_to_90: Estimate,
    pub reached_90: usize,
    pub median_minutes_to_90: Option<f64>,
    pub wall_minutes: Estimate,
    /// Normalised area under the learning curve over the budget.
    pub success_area: Estimate,
    /// (env steps, success rate of the last evaluation by then).
    pub success_at: Vec<(u64, Estimate)>,
}

/// A metric of one arm against another, paired by seed (the arm minus the other): PACT
/// against every other arm, and the pairs of [`OTHER_PAIRS`].
#[derive(Debug, Clone, Serialize)]
pub struct ArmComparison {
    pub arm: String,
    pub metric: &'static str,
    pub other: String,
    pub comparison: PairedComparison,
    /// For the time to 90%: the log-rank test of the two arms' censored times (unpaired).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_rank_p: Option<f64>,
}

fn estimate(values: impl IntoIterator<Item = f64>) -> Estimate {
    bootstrap_mean(&values.into_iter().collect::<Vec<_>>()).expect("an arm has at least one run")
}

/// Table 1 rows, one per algorithm with runs, in `algos` order. `budget`: the env steps each run
/// was given.
pub fn arm_rows(runs: &[Run], algos: &[Algo], budget: u64) -> Vec<ArmRow> {
    algos
        .iter()
        .filter_map(|&algo| {
            let rs: Vec<&Run> = runs.iter().filter(|r| r.algo == algo).collect();
            (!rs.is_empty()).then(|| ArmRow {
                algo: algo.name().to_string(),
                seeds: rs.iter().map(|r| r.seed).collect(),
                success_rate: estimate(rs.iter().map(|r| r.success_rate)),
                intervention_rate: estimate(rs.iter().map(|r| r.intervention_rate())),
                final_intervention_rate: estimate(rs.iter().map(|r| r.final_intervention_rate())),
                robot_minutes: estimate(rs.iter().map(|r| r.robot_minutes())),
                robot_minutes_to_90: estimate(rs.iter().map(|r| r.robot_minutes_to_90(budget))),
                reached_90: rs.iter().filter(|r| r.time_to_90(budget).reached).count(),
                median_minutes_to_90: median(&kaplan_meier(
                    &rs.iter().map(|r| r.time_to_90(budget)).collect::<Vec<_>>(),
                ))
                .map(|steps| steps as f64 / rs[0].config.control.control_hz / 60.0),
                wall_minutes: estimate(rs.iter().map(|r| r.wall_s / 60.0)),
                success_area: estimate(rs.iter().map(|r| r.success_area(budget))),
                success_at: BUDGET_FRACTIONS
                    .iter()
                    .map(|f| {
                        let steps = (budget as f64 * f).round() as u64;
                        (steps, estimate(rs.iter().map(|r| r.success_at(steps))))
                    })
                    .collect(),
            })
        })
        .collect()
}

/// A run's value of a metric, given the budget.
pub type RunMetric = fn(&Run, u64) -> f64;

/// The metrics Table 1 and Table 4 compare, and how a run gives each.
pub const COMPARED_METRICS: [(&str, RunMetric); 4] = [
    ("success_rate", |r, _| r.success_rate),
    ("intervention_rate", |r, _| r.intervention_rate()),
    ("success_area", |r, budget| r.success_area(budget)),
    ("robot_minutes_to_90", |r, budget| r.robot_minutes_to_90(budget)),
];

/// PACT against each other algorithm with runs, per compared metric.
/// Compared besides PACT against each arm: the preference loss against behaviour cloning of
/// the operator, both without the critic correction (C1's arm against HIL-SERL + BC).
pub const OTHER_PAIRS: [(Algo, Algo); 1] = [(Algo::PactNoCorrection, Algo::HilSerlBc)];

pub fn comparisons(runs: &[Run], algos: &[Algo], budget: u64) -> Vec<ArmComparison> {
    let of = |algo: Algo, metric: RunMetric| {
        runs.iter()
            .filter(|r| r.algo == algo)
            .map(|r| (r.seed, metric(r, budget)))
            .collect::<Vec<_>>()
    };
    let against_pact = algos.iter().filter(|a| **a != Algo::Pact).map(|&other| (Algo::Pact, other));
    let others = OTHER_PAIRS.into_iter().filter(|(a, b)| algos.contains(a) && algos.contains(b));
    let mut out = Vec::new();
    for (arm, other) in against_pact.chain(others) {
        for (name, metric) in COMPARED_METRICS {
            if let Some(comparison) = paired(&of(arm, metric), &of(other, metric)) {
                let log_rank_p = (name == "robot_minutes_to_90")
                    .then(|| {
                        let times = |algo: Algo| {
                            runs.iter()
                                .filter(|r| r.algo == algo)
                                .map(|r| r.time_to_90(budget))
                                .collect::<Vec<_>>()
                        };
                        log_rank_p_value(&times(arm), &times(other))
                    })
                    .flatten();
                out.push(ArmComparison {
                    arm: arm.name().to_string(),
                    metric: name,
                    other: other.name().to_string(),
                    comparison,
                    log_rank_p,
                });
            }
        }
    }
    out
}

/// One option beyond the paper (`[extensions]`) across a task's runs: its value where every arm
/// ran the same, else each arm's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OptionRow {
    pub option: String,
    /// `None` where the arms differ.
    pub every_arm: Option<String>,
    /// (algorithm, the values its runs used), in `algos` order; one value per arm unless its
    /// own seeds differ.
    pub per_arm: Vec<(String, Vec<String>)>,
}

/// The `[extensions]` options of `runs`, one row per option: so that a report says per option
/// whether every arm had it, and a comparison is never won by an option one arm lacked.
pub fn option_rows(runs: &[Run], algos: &[Algo]) -> Vec<OptionRow> {
    // Each run's options as (name, value) once, in the section's field order.
    let fields: Vec<(Algo, serde_json::Map<String, serde_json::Value>)> = runs
        .iter()
        .map(|r| match serde_json::to_value(&r.config.extensions) {
            Ok(serde_json::Value::Object(map)) => (r.algo, map),
            _ => (r.algo, serde_json::Map::new()),
        })
        .collect();
    let Some((_, first)) = fields.first() else { return Vec::new() };
    first
        .keys()
        .map(|option| {
            let per_arm: Vec<(String, Vec<String>)> = algos
                .iter()
                .filter_map(|&algo| {
                    let mut values: Vec<String> = fields
                        .iter()
                        .filter(|(a, _)| *a == algo)
                        .map(|(_, f)| f.get(option).map_or("–".into(), |v| v.to_string()))
                        .collect();
                    values.sort();
                    values.dedup();
                    (!values.is_empty()).then(|| (algo.name().to_string(), values))
                })
                .collect();
            let mut all: Vec<&String> = per_arm.iter().flat_map(|(_, v)| v).collect();
            all.sort();
            all.dedup();
            OptionRow {
                option: format!("extensions.{option}"),
                every_arm: (all.len() == 1).then(|| all[0].clone()),
                per_arm,
            }
        })
        .collect()
}

/// Table 2 for one algorithm on one task: motion quality on detected segments against normal
/// policy segments, each run's segments pooled into one value per seed.
#[derive(Debug, Clone, Serialize)]
pub struct MotionQualityRow {
    pub algo: String,
    /// What placed the windows: "the progress model", or a trivial baseline's description.
    pub method: String,
    pub eta_segments: Estimate,
    pub eta_normal: Estimate,
    pub deviation_deg_segments: Estimate,
    pub deviation_deg_normal: Estimate,
    /// Paired over seeds: segments minus normal.
    pub eta_difference: PairedComparison,
    pub deviation_difference: PairedComparison,
    /// Segments and normal windows measured, over all seeds.
    pub segments_measured: usize,
    pub normal_measured: usize,
    /// The normal windows' length, steps (the median detected segment's, at least
    /// [`MIN_WINDOW_STEPS`]).
    pub window_steps: usize,
}

/// One run's mean eta and Delta-theta over its detected segments and over its normal windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunMotion {
    pub eta_segments: f64,
    pub eta_normal: f64,
    pub deviation_segments: f64,
    pub deviation_normal: f64,
    pub segments: usize,
    pub normal: usize,
}

/// Measures every detected segment of at least two steps in `run` and the normal windows of
/// the same episodes; `None` without any.
pub fn run_motion(run: &Run, paths: &Paths, window_steps: usize) -> Option<RunMotion> {
    let spans: Vec<(u64, Vec<(usize, usize)>)> = run
        .episodes
        .iter()
        .filter(|e| !e.segments.is_empty())
        .map(|row| (row.episode, row.segments.iter().map(|&(a, r, _)| (a, r)).collect()))
        .collect();
    span_motion(paths, &spans, window_steps)
}

/// [`run_motion`] for a trivial baseline's windows before every takeover of the recorded
/// episodes, against normal windows of the baseline's length. `draw(n)` picks uniformly in
/// 0..n for the random baseline.
pub fn baseline_motion(
    paths: &Paths,
    baseline: Baseline,
    draw: &mut impl FnMut(usize) -> usize,
) -> Option<RunMotion> {
    let spans: Vec<(u64, Vec<(usize, usize)>)> = paths
        .episodes
        .iter()
        .map(|p| {
            let windows = intervention_points(&p.intervening)
                .into_iter()
                .filter_map(|t_h| baseline_window(baseline, &p.intervening, t_h, draw))
                .collect::<Vec<_>>();
            (p.episode, windows)
        })
        .filter(|(_, windows)| !windows.is_empty())
        .collect();
    span_motion(paths, &spans, baseline.steps().max(MIN_WINDOW_STEPS))
}

/// Path efficiency and direction deviation over the given spans of each episode, and over the
/// normal windows (`window_steps` long) of the same episodes outside them.
fn span_motion(
    paths: &Paths,
    spans: &[(u64, Vec<(usize, usize)>)],
    window_steps: usize,
) -> Option<RunMotion> {
    let mut seg = (Vec::new(), Vec::new());
    let mut normal = (Vec::new(), Vec::new());
    for (episode, episode_spans) in spans {
        let Some(path) = paths.episode(*episode) else { continue };
        let (positions, intervening) = (&path.positions, &path.intervening);
        let spans: Vec<(usize, usize)> =
            episode_spans.iter().copied().filter(|&(_, r)| r < positions.len()).collect();
        let measure = |span: (usize, usize), into: &mut (Vec<f64>, Vec<f64>)| {
            let path = &positions[span.0..=span.1];
            if let Some(eta) = path_efficiency(path).filter(|_| path.len() >= MIN_WINDOW_STEPS) {
                into.0.push(eta);
            }
            if let Some(d) = direction_deviation_deg(path, &paths.demos) {
                into.1.push(d);
            }
        };
        for &span in spans.iter().filter(|(a, r)| r > a) {
            measure(span, &mut seg);
        }
        for span in normal_windows(intervening, &spans, window_steps) {
            measure(span, &mut normal);
        }
    }
    let mean = super::stats::mean;
    Some(RunMotion {
        eta_segments: mean(&seg.0)?,
        eta_normal: mean(&normal.0)?,
        deviation_segments: mean(&seg.1)?,
        deviation_normal: mean(&normal.1)?,
        segments: seg.0.len(),
        normal: normal.0.len(),
    })
}

/// Windows compared by path efficiency hold at least this many positions: over two, eta is 1
/// whatever the motion.
pub const MIN_WINDOW_STEPS: usize = 3;

/// The median length of the detected segments of `runs` (at least [`MIN_WINDOW_STEPS`]).
pub fn median_segment_steps(runs: &[&Run]) -> usize {
    let mut lengths: Vec<usize> = runs
        .iter()
        .flat_map(|r| r.episodes.iter().flat_map(|e| e.segments.iter().map(|&(a, r, _)| r - a + 1)))
        .collect();
    lengths.sort_unstable();
    lengths.get(lengths.len() / 2).copied().unwrap_or(MIN_WINDOW_STEPS).max(MIN_WINDOW_STEPS)
}

/// Table 2's row from the runs' per-seed measurements.
pub fn motion_row(
    algo: Algo,
    method: &str,
    measured: &[(u64, RunMotion)],
    window_steps: usize,
) -> Option<MotionQualityRow> {
    let by_seed =
        |f: fn(&RunMotion) -> f64| measured.iter().map(|(s, m)| (*s, f(m))).collect::<Vec<_>>();
    let values = |f: fn(&RunMotion) -> f64| {
        bootstrap_mean(&measured.iter().map(|(_, m)| f(m)).collect::<Vec<_>>())
    };
    Some(MotionQualityRow {
        algo: algo.name().to_string(),
        method: method.to_string(),
        eta_segments: values(|m| m.eta_segments)?,
        eta_normal: values(|m| m.eta_normal)?,
        deviation_deg_segments: values(|m| m.deviation_segments)?,
        deviation_deg_normal: values(|m| m.deviation_normal)?,
        eta_difference: paired(&by_seed(|m| m.eta_segments), &by_seed(|m| m.eta_normal))?,
        deviation_difference: paired(
            &by_seed(|m| m.deviation_segments),
            &by_seed(|m| m.deviation_normal),
        )?,
        segments_measured: measured.iter().map(|(_, m)| m.segments).sum(),
        normal_measured: measured.iter().map(|(_, m)| m.normal).sum(),
        window_steps,
    })
}

/// Table 3 for one algorithm on one task.
#[derive(Debug, Clone, Serialize)]
pub struct CriticBiasRow {
    pub algo: String,
    /// Q - G_t on detected segments, over the last [`END_OF_TRAINING_EPISODES`] successful
    /// intervention episodes of each run.
    pub end_of_training: Estimate,
    /// The same over all of each run's successful intervention episodes.
    pub whole_run: Estimate,
    /// The sign-flip permutation p-value of the end-of-training values against 0.
    pub end_of_training_p: f64,
}

/// PACT's counterfactual advantage for one algorithm on one task: per run over its logged
/// updates, intervals over seeds. Logged for every arm (measured where not applied).
#[derive(Debug, Clone, Serialize)]
pub struct CorrectionRow {
    pub algo: String,
    pub a_cf_mean: Estimate,
    /// Share of preference pairs with A_cf > 0 (the critic valued the policy's action above
    /// the operator's).
    pub a_cf_nonzero_share: Estimate,
    pub segment_rows_per_batch: Estimate,
    /// The mean lowering omega A_cf over the mean uncorrected target on segment rows.
    pub relative_correction: Estimate,
}

pub fn correction_rows(runs: &[Run], algos: &[Algo]) -> Vec<CorrectionRow> {
    algos
        .iter()
        .filter_map(|&algo| {
            let summaries: Vec<_> = runs
                .iter()
                .filter(|r| r.algo == algo)
                .filter_map(|r| r.correction_summary())
                .collect();
            let of = |f: fn(&super::runs::CorrectionSummary) -> f64| {
                bootstrap_mean(&summaries.iter().map(f).collect::<Vec<_>>())
            };
            Some(CorrectionRow {
                algo: algo.name().to_string(),
                a_cf_mean: of(|s| s.a_cf_mean)?,
                a_cf_nonzero_share: of(|s| s.a_cf_nonzero_share)?,
                segment_rows_per_batch: of(|s| s.segment_rows_per_batch)?,
                relative_correction: of(|s| s.relative_correction)?,
            })
        })
        .collect()
}

pub fn critic_bias_rows(runs: &[Run], algos: &[Algo]) -> Vec<CriticBiasRow> {
    algos
        .iter()
        .filter_map(|&algo| {
            let biases: Vec<(Option<f64>, Option<f64>)> = runs
                .iter()
                .filter(|r| r.algo == algo)
                .map(|r| r.critic_bias(END_OF_TRAINING_EPISODES))
                .collect();
            let end: Vec<f64> = biases.iter().filter_map(|b| b.0).collect();
            Some(CriticBiasRow {
                algo: algo.name().to_string(),
                end_of_training: bootstrap_mean(&end)?,
                whole_run: bootstrap_mean(&biases.iter().filter_map(|b| b.1).collect::<Vec<_>>())?,
                end_of_training_p: super::stats::permutation_p_value(&end)?,
            })
        })
        .collect()
}

/// The significance level of the verdicts.
pub const ALPHA: f64 = 0.05;

/// Whether a claimed direction shows in a paired difference (or an estimate against 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The 95% interval lies wholly on the claimed side of 0 and the permutation test rejects
    /// 0 at [`ALPHA`].
    Holds,
    /// Otherwise.
    NotShown,
    /// The interval lies wholly on the other side, and the test rejects 0.
    Reversed,
}

impl Verdict {
    /// `expect_positive`: the claim is that the difference is above 0; `p`: the two-sided
    /// permutation p-value of the same values. Both must agree: with few seeds a percentile
    /// bootstrap interval is too narrow (2 seeds give an interval between their two values),
    /// while the permutation test cannot go below 2 / 2^n.
    pub fn of(difference: &Estimate, p: f64, expect_positive: bool) -> Self {
        let (low, high) = if expect_positive {
            (difference.low, difference.high)
        } else {
            (-difference.high, -difference.low)
        };
        if p >= ALPHA {
            Verdict::NotShown
        } else if low > 0.0 {
            Verdict::Holds
        } else if high < 0.0 {
            Verdict::Reversed
        } else {
            Verdict::NotShown
        }
    }

    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::NotShown => "not shown",
            Verdict::Reversed => "reversed",
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::report::runs::{CurvePoint, EpisodePath, EpisodeRow};

    pub(crate) fn run(algo: Algo, seed: u64, success_rate: f64, operator_steps: u32) -> Run {
        let episodes = (0..4)
            .map(|i| EpisodeRow {
                episode: i,
                env_steps: 25 * (i + 1),
                steps: 25,
                intervention_steps: operator_steps,
                takeovers: 1,
                success: true,
                segments: vec![(2, 5, 8)],
                critic_bias_on_segments: Some(0.1 * seed as f64),
                critic_bias_elsewhere: None,
                q_profile: None,
            })
            .collect();
        Run {
            dir: "r".into(),
            algo,
            seed,
            config: Default::default(),
            source_revision: Some("0123456789ab".into()),
            env_steps: 100,
            wall_s: 120.0,
            success_rate,
            eval_episodes: 50,
            episodes,
            steps_to_90: None,
            curve: vec![CurvePoint { env_steps: 50, success_rate, wall_s: 60.0 }],
            targets: Vec::new(),
        }
    }

    #[test]
    fn rows_and_paired_comparisons_follow_the_seeds() {
        let runs = vec![
            run(Algo::Pact, 0, 0.9, 5),
            run(Algo::Pact, 1, 0.7, 5),
            run(Algo::HilSerl, 0, 0.5, 10),
            run(Algo::HilSerl, 1, 0.5, 10),
        ];
        let rows = arm_rows(&runs, &[Algo::Pact, Algo::HilSerl, Algo::PactNoCorrection], 100);
        assert_eq!(rows.len(), 2, "no rows for an arm without runs");
        assert!((rows[0].success_rate.mean - 0.8).abs() < 1e-12);
        assert!((rows[0].intervention_rate.mean - 0.2).abs() < 1e-12, "5 of 25 steps");
        assert!((rows[1].intervention_rate.mean - 0.4).abs() < 1e-12);
        // 100 steps at 10 Hz: 10 s of robot time; 120 s of wall time.
        assert!(
            (rows[0].robot_minutes.mean - 1.0 / 6.0).abs() < 1e-12
                && (rows[0].wall_minutes.mean - 2.0).abs() < 1e-12
        );
        // The curve is 0 until step 50, then the success rate: half the budget's area.
        assert!((rows[0].success_area.mean - 0.4).abs() < 1e-12);
        assert_eq!(rows[0].success_at[0].0, 25);
        assert_eq!(rows[0].success_at[0].1.mean, 0.0);
        assert!((rows[0].success_at[3].1.mean - 0.8).abs() < 1e-12);
        let c = comparisons(&runs, &[Algo::Pact, Algo::HilSerl], 100);
        let sr = c.iter().find(|c| c.metric == "success_rate").unwrap();
        // Differences 0.4 and 0.2: mean 0.3; both positive.
        assert!((sr.comparison.difference.mean - 0.3).abs() < 1e-12);
        // Two seeds: the interval excludes 0, but the permutation test cannot reject (p = 0.5).
        assert_eq!(sr.comparison.permutation_p, 0.5);
        assert_eq!(
            Verdict::of(&sr.comparison.difference, sr.comparison.permutation_p, true),
            Verdict::NotShown
        );
        assert_eq!(Verdict::of(&sr.comparison.difference, 0.01, true), Verdict::Holds);
        let ir = c.iter().find(|c| c.metric == "intervention_rate").unwrap();
        assert_eq!(
            Verdict::of(&ir.comparison.difference, 0.01, false),
            Verdict::Holds,
            "PACT's rate is lower"
        );
        assert_eq!(Verdict::of(&ir.comparison.difference, 0.01, true), Verdict::Reversed);
        // Neither run reached 90%: both count the whole budget, 100 steps at 10 Hz.
        assert!(
            (rows[0].robot_minutes_to_90.mean - 1.0 / 6.0).abs() < 1e-12 && rows[0].reached_90 == 0
        );
    }

    #[test]
    fn time_to_90_is_censored_at_exactly_the_budget() {
        let mut runs = vec![
            run(Algo::Pact, 0, 0.9, 5),
            run(Algo::Pact, 1, 0.9, 5),
            run(Algo::HilSerl, 0, 0.5, 10),
            run(Algo::HilSerl, 1, 0.5, 10),
        ];
        runs[0].steps_to_90 = Some(50);
        // The evaluation after a last episode that ran past the budget of 100: not reached.
        runs[1].steps_to_90 = Some(104);
        // Never at 90%, and their last episodes overshot the budget by different amounts.
        (runs[2].env_steps, runs[3].env_steps) = (130, 112);
        let rows = arm_rows(&runs, &[Algo::Pact, Algo::HilSerl], 100);
        // PACT: 50 steps and the budget's 100 at 10 Hz, 5 s and 10 s: 7.5 s = 0.125 min. The
        // Kaplan-Meier curve halves at 50 steps (1 of 2 at risk reached): the median, 5 s.
        assert!((rows[0].robot_minutes_to_90.mean - 0.125).abs() < 1e-12);
        assert_eq!(rows[0].reached_90, 1);
        assert!((rows[0].median_minutes_to_90.unwrap() - 5.0 / 60.0).abs() < 1e-12);
        // HIL-SERL: both count exactly the budget, whatever their overshoot; no median.
        assert!((rows[1].robot_minutes_to_90.mean - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!((rows[1].reached_90, rows[1].median_minutes_to_90), (0, None));
        let c = comparisons(&runs, &[Algo::Pact, Algo::HilSerl], 100);
        let time = c.iter().find(|c| c.metric == "robot_minutes_to_90").unwrap();
        // Seed 0: 5 s - 10 s; seed 1: both censored, 0 (the overshoots no longer count).
        assert!((time.comparison.difference.mean - (-5.0 / 60.0) / 2.0).abs() < 1e-12);
        // Log-rank: one event at 50 with 2 + 2 at risk, O - E = 0.5, V = 0.25: chi^2 = 1,
        // p = erfc(sqrt(1/2)) = 0.3173.
        assert!((time.log_rank_p.unwrap() - 0.3173).abs() < 1e-4, "{:?}", time.log_rank_p);
        let sr = c.iter().find(|c| c.metric == "success_rate").unwrap();
        assert_eq!(sr.log_rank_p, None, "only the time to 90% is censored");
    }

    #[test]
    fn options_are_stated_per_arm_where_the_arms_differ() {
        let mut runs = vec![
            run(Algo::Pact, 0, 0.9, 5),
            run(Algo::Pact, 1, 0.9, 5),
            run(Algo::HilSerl, 0, 0.5, 10),
        ];
        for r in &mut runs {
            r.config.extensions.grasp_epsilon = 0.03;
        }
        runs[0].config.extensions.gripper_preference_weight = 1.0;
        runs[1].config.extensions.gripper_preference_weight = 1.0;
        let rows = option_rows(&runs, &[Algo::Pact, Algo::HilSerl]);
        let row = |name: &str| rows.iter().find(|r| r.option == name).unwrap();
        assert_eq!(row("extensions.grasp_epsilon").every_arm.as_deref(), Some("0.03"));
        let margin = row("extensions.gripper_preference_weight");
        assert_eq!(margin.every_arm, None, "PACT had it, HIL-SERL did not");
        assert_eq!(
            margin.per_arm,
            vec![("pact".into(), vec!["1.0".into()]), ("hil-serl".into(), vec!["0.0".into()])]
        );
        assert!(option_rows(&[], &[Algo::Pact]).is_empty());
    }

    #[test]
    fn the_correction_is_summarised_over_updates_with_segment_rows() {
        use crate::report::runs::{CorrectionPoint, TargetPoint};
        let point = |segment_rows: f64, a_cf: f64| TargetPoint {
            env_steps: 0,
            target_q_mean: 0.5,
            segment_target_q: Some(0.4),
            correction: (segment_rows > 0.0).then_some(CorrectionPoint {
                segment_rows,
                a_cf_mean: a_cf,
                a_cf_nonzero_ratio: 0.5,
                correction_mean: 0.02,
            }),
        };
        let mut pact = run(Algo::Pact, 0, 0.9, 5);
        // Three updates: 18 and 6 segment rows, one batch without.
        pact.targets = vec![point(18.0, 0.1), point(6.0, 0.3), point(0.0, 0.0)];
        let s = pact.correction_summary().unwrap();
        assert!((s.a_cf_mean - 0.2).abs() < 1e-12, "over the two updates with segment rows");
        assert!((s.a_cf_nonzero_share - 0.5).abs() < 1e-12);
        assert!((s.segment_rows_per_batch - 8.0).abs() < 1e-12, "24 rows over 3 batches");
        assert!((s.relative_correction - 0.05).abs() < 1e-12, "0.02 of 0.4");
        let none = run(Algo::HilSerl, 0, 0.5, 5);
        assert_eq!(none.correction_summary(), None);
        let rows = correction_rows(&[pact, none], &[Algo::Pact, Algo::HilSerl]);
        assert_eq!(rows.len(), 1, "no row for an arm without segment rows");
        assert!((rows[0].segment_rows_per_batch.mean - 8.0).abs() < 1e-12);
    }

    #[test]
    fn verdicts_read_the_interval() {
        let e = |low, high| Estimate { mean: (low + high) / 2.0, low, high, n: 10 };
        assert_eq!(Verdict::of(&e(0.1, 0.3), 0.01, true), Verdict::Holds);
        assert_eq!(
            Verdict::of(&e(0.1, 0.3), 0.2, true),
            Verdict::NotShown,
            "the test does not reject"
        );
        assert_eq!(Verdict::of(&e(-0.1, 0.3), 0.01, true), Verdict::NotShown);
        assert_eq!(Verdict::of(&e(-0.3, -0.1), 0.01, true), Verdict::Reversed);
        assert_eq!(Verdict::of(&e(-0.3, -0.1), 0.01, false), Verdict::Holds);
    }

    #[test]
    fn motion_is_measured_on_segments_and_normal_windows() {
        // One episode of 10 steps: the policy moves straight along +x except a detected
        // segment [3, 5] that zigzags in y; the operator takes over at 6-7.
        let mut r = run(Algo::Pact, 0, 1.0, 2);
        r.episodes.truncate(1);
        r.episodes[0].segments = vec![(3, 5, 6)];
        let positions: Vec<[f64; 3]> = (0..10)
            .map(|t| {
                [0.01 * t as f64, if (3..=5).contains(&t) && t % 2 == 0 { 0.01 } else { 0.0 }, 0.0]
            })
            .collect();
        let intervening: Vec<bool> = (0..10).map(|t| (6..8).contains(&t)).collect();
        let demo: Vec<[f64; 3]> = (0..10).map(|t| [0.01 * t as f64, 0.0, 0.0]).collect();
        let paths = Paths {
            episodes: vec![EpisodePath {
                episode: 0,
                positions,
                intervening,
                onsets: vec![(6, 3)],
            }],
            demos: vec![demo],
        };
        let m = run_motion(&r, &paths, 3).unwrap();
        // The segment 3-5: y goes 0, 0.01, 0 while x advances 0.02: net 0.02 over
        // 2 * sqrt(0.01^2 + 0.01^2) = 0.02828: eta 0.7071; its net direction is +x: 0 degrees.
        assert!((m.eta_segments - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9, "{m:?}");
        assert!(m.deviation_segments.abs() < 1e-6);
        // Normal windows of 3: (0, 2) and (8, 9) is too short: one straight window.
        assert_eq!((m.segments, m.normal), (1, 1));
        assert!((m.eta_normal - 1.0).abs() < 1e-12);
        // The last 3 steps before the takeover at 6 are the same window [3, 5].
        let mut never = |_: usize| -> usize { unreachable!("last-k draws nothing") };
        let last = baseline_motion(&paths, Baseline::Last { steps: 3 }, &mut never).unwrap();
        assert_eq!(last, m);
        // Two positions say nothing of path efficiency (eta is 1 over any two): no row.
        assert_eq!(baseline_motion(&paths, Baseline::Last { steps: 2 }, &mut never), None);
    }
}
