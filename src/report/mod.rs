//! `pact report`'s analysis: the paper's experiment tables and figures computed from finished
//! training runs, with intervals over seeds, and a verdict on each of the paper's claims.
//!
//! - [`stats`]: bootstrap intervals, paired differences, permutation and sign tests;
//! - [`kinematics`]: path efficiency and direction deviation of TCP segments (section 4.3);
//! - [`runs`]: what one run directory holds, read back;
//! - [`tables`]: Tables 1-4 and the verdicts;
//! - [`figures`]: learning curves and Bellman targets over training.
//!
//! [`write`] turns the runs of every task into `report.md`, `results.json` and the PNGs; the
//! grid of runs itself is `crate::commands::report`'s.

pub mod curves;
pub mod figures;
pub mod kinematics;
pub mod localisation;
pub mod matched;
pub mod runs;
pub mod stats;
pub mod survival;
pub mod tables;

use std::fmt::Write as _;
use std::path::Path;

use rand::SeedableRng as _;
use serde::Serialize;

use crate::pact::Algo;
use crate::pact::progress::{ProgressError, ProgressModel};
use crate::task::TaskName;
use localisation::{LabelledCurve, Scores, SensitivityRow};
use runs::{Paths, Recorded, Run, RunReadError};
use stats::{Estimate, PairedComparison};
use tables::{ArmComparison, ArmRow, CriticBiasRow, MotionQualityRow, OptionRow, Verdict};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Run(#[from] RunReadError),
    #[error(transparent)]
    Figure(#[from] figures::FigureError),
    #[error("{run}: the progress model: {cause}")]
    Progress { run: String, cause: ProgressError },
    #[error("Table 3 on matched states: {0}")]
    Matched(#[from] matched::MatchedError),
    #[error("{path}: cannot write: {cause}")]
    Write { path: String, cause: std::io::Error },
}

/// One task's finished runs and the env steps each was given.
pub struct TaskRuns {
    pub task: TaskName,
    pub budget: u64,
    pub runs: Vec<Run>,
}

/// Everything computed for one task (`results.json`).
#[derive(Debug, Clone, Serialize)]
pub struct TaskResults {
    pub task: String,
    pub budget_env_steps: u64,
    pub arms: Vec<ArmRow>,
    pub comparisons: Vec<ArmComparison>,
    pub motion_quality: Vec<MotionQualityRow>,
    pub critic_bias: Vec<CriticBiasRow>,
    /// Paired over seeds: PACT's end-of-training critic bias minus HIL-SERL's.
    pub critic_bias_difference: Option<PairedComparison>,
    /// Every arm's final critic on one shared set of takeover episodes (state runs).
    pub matched: Option<matched::MatchedTable>,
    /// The logged segments against the operator's true deviation onsets, per algorithm, and
    /// the trivial baselines' windows on the same takeovers.
    pub localisation: Vec<LocalisationRow>,
    /// Per algorithm and baseline: the progress model's IoU minus the baseline's, paired by seed.
    pub localisation_against_baselines: Vec<(String, String, PairedComparison)>,
    /// PACT's progress curves re-localised under other W_reg, delta_reg, K, W_fb (state runs;
    /// a pixel model needs the frames).
    pub sensitivity: Vec<SensitivityRow>,
    /// The options beyond the paper each arm ran with.
    pub options: Vec<OptionRow>,
    /// PACT's counterfactual advantage per arm (applied for PACT and C2, measured elsewhere).
    pub correction: Vec<tables::CorrectionRow>,
}

/// Localisation against ground truth for one algorithm on one task.
#[derive(Debug, Clone, Serialize)]
pub struct LocalisationRow {
    pub algo: String,
    /// What placed the windows: "the progress model", or a trivial baseline's description.
    pub method: String,
    /// Per-seed means, intervals over seeds.
    pub precision: Estimate,
    pub recall: Estimate,
    pub iou: Estimate,
    /// Takeovers scored over all seeds.
    pub takeovers: usize,
}

/// A claim of the paper and what the runs say of it.
#[derive(Debug, Clone, Serialize)]
pub struct Claim {
    pub table: &'static str,
    pub task: String,
    pub claim: String,
    pub verdict: Verdict,
    /// The estimate the verdict reads, as printed.
    pub evidence: String,
    /// Its two-sided permutation p-value.
    pub p_value: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub command: String,
    /// The runs' final evaluation sizes, as printed (one number when all agree).
    pub eval_episodes: String,
    /// The source revisions the runs were trained by, each with how many runs; `None` for runs
    /// whose reports predate the record.
    pub sources: Vec<(Option<String>, usize)>,
    pub tasks: Vec<TaskResults>,
    pub claims: Vec<Claim>,
}

/// Computes every table, draws every figure and writes `report.md` and `results.json` into
/// `out`. `command`: how to regenerate it; `notes`: the grid's description (budgets, seeds,
/// operator), printed at the top.
pub fn write(
    out: &Path,
    tasks: &[TaskRuns],
    algos: &[Algo],
    command: &str,
    notes: &str,
) -> Result<Results, ReportError> {
    let mut results = Vec::new();
    let mut figures = Vec::new();
    for t in tasks {
        let name = t.task.as_str();
        let curves = format!("curves-{name}.png");
        figures::learning_curves(&out.join(&curves), name, &t.runs, algos, t.budget)?;
        let targets = format!("target-q-{name}.png");
        figures::target_q(&out.join(&targets), name, &t.runs, algos, t.budget)?;
        let (mut task_result, cases) = task_results(t, algos)?;
        task_result.matched = matched::table(out, name, &t.runs, algos)?;
        let case = format!("case-{name}.png");
        let case = if cases.is_empty() {
            None
        } else {
            figures::case_study(&out.join(&case), name, &cases)?;
            Some(case)
        };
        figures.push((name.to_string(), curves, targets, case));
        results.push(task_result);
    }
    let claims = claims(&results);
    let mut sizes: Vec<usize> =
        tasks.iter().flat_map(|t| t.runs.iter().map(|r| r.eval_episodes)).collect();
    sizes.sort_unstable();
    sizes.dedup();
    let eval_episodes = sizes.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or ");
    let sources = sources(tasks.iter().flat_map(|t| &t.runs));
    let results =
        Results { command: command.to_string(), eval_episodes, sources, tasks: results, claims };
    let json = out.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(&results).expect("results serialise"))
        .map_err(|source| ReportError::Write { path: json.display().to_string(), cause: source })?;
    let md = out.join("report.md");
    std::fs::write(&md, markdown(&results, &figures, notes))
        .map_err(|source| ReportError::Write { path: md.display().to_string(), cause: source })?;
    Ok(results)
}

/// Each source revision the runs were trained by and how many runs it trained, the most used
/// first (ties in revision order), the unrecorded last.
fn sources<'a>(runs: impl IntoIterator<Item = &'a Run>) -> Vec<(Option<String>, usize)> {
    let mut counts = std::collections::BTreeMap::<Option<&str>, usize>::new();
    for run in runs {
        *counts.entry(run.source_revision.as_deref()).or_default() += 1;
    }
    let mut sources: Vec<(Option<String>, usize)> =
        counts.into_iter().map(|(s, n)| (s.map(str::to_string), n)).collect();
    sources.sort_by(|(a, m), (b, n)| (a.is_none(), n).cmp(&(b.is_none(), m)).then(a.cmp(b)));
    sources
}

/// The sources line of the report: one build, or a warning that the runs mix builds, whose
/// differences may then be the code's rather than chance's.
fn sources_line(sources: &[(Option<String>, usize)]) -> String {
    let name = |s: &Option<String>| {
        s.as_ref()
            .map_or("not recorded (trained before pact recorded it)".into(), |r| format!("`{r}`"))
    };
    match sources {
        [] => "Source revision: no runs.".into(),
        [(source, n)] => format!(
            "Source revision: {} for every run ({}).",
            name(source),
            crate::util::plural::count(*n as u64, "run")
        ),
        _ => {
            let each: Vec<String> = sources
                .iter()
                .map(|(s, n)| {
                    format!("{} ({})", name(s), crate::util::plural::count(*n as u64, "run"))
                })
                .collect();
            format!(
                "Source revision: **the runs come from {} builds**, so their differences may be the code's as well as chance's: {}.",
                sources.len(),
                each.join(", ")
            )
        }
    }
}

/// The options beyond the paper as one sentence: each with its value where every arm ran it
/// alike, else per arm and flagged, so that a reader sees which comparisons are fair.
fn options_line(options: &[OptionRow]) -> String {
    let items: Vec<String> = options
        .iter()
        .map(|o| match &o.every_arm {
            Some(value) => format!("`{} = {value}`", o.option),
            None => {
                let arms: Vec<String> =
                    o.per_arm.iter().map(|(a, v)| format!("{a} {}", v.join(" / "))).collect();
                format!("`{}`: **differs between arms** ({})", o.option, arms.join(", "))
            }
        })
        .collect();
    let alike = options.iter().all(|o| o.every_arm.is_some());
    format!(
        "Options beyond the paper{}: {}.",
        if alike { ", the same for every arm" } else { "" },
        items.join(", ")
    )
}

/// The task's results, and its case-study episodes (one per algorithm of HIL-SERL and PACT:
/// the lowest seed's last successful episode with a takeover and a detected segment).
fn task_results(
    t: &TaskRuns,
    algos: &[Algo],
) -> Result<(TaskResults, Vec<figures::CaseEpisode>), ReportError> {
    let mut motion_quality = Vec::new();
    let mut cases = Vec::new();
    let mut localisation = Vec::new();
    let mut against_baselines = Vec::new();
    let mut sensitivity_curves = Vec::new();
    let mut segment_config = None;
    for &algo in algos.iter().filter(|a| matches!(a, Algo::Pact | Algo::HilSerl)) {
        let runs: Vec<&Run> = t.runs.iter().filter(|r| r.algo == algo).collect();
        let window = tables::median_segment_steps(&runs);
        let (mut measured, mut scored) = (Vec::new(), Vec::new());
        // Per run: its seed, W_fb and recorded paths, for the trivial baselines below.
        let mut run_paths = Vec::new();
        for run in &runs {
            let recorded = Recorded::read(&run.dir)?;
            let paths = recorded.paths();
            if let Some(m) = tables::run_motion(run, &paths, window) {
                measured.push((run.seed, m));
            }
            if let Some(s) = logged_scores(run, &paths) {
                scored.push((run.seed, s));
            }
            // A state run's progress model, loaded once for what needs it: PACT's sensitivity
            // curves, and the progress panel of a case study not yet found. (A pixel model
            // needs the frames, which the report does not decode.)
            let state = run.config.vision.observations == crate::vision::ObservationMode::State;
            let wants_case = !cases.iter().any(|c: &figures::CaseEpisode| c.algo == algo);
            let model = if state && (algo == Algo::Pact || wants_case) {
                Some(progress_model(run)?)
            } else {
                None
            };
            if let (Algo::Pact, Some(model)) = (algo, &model) {
                sensitivity_curves.extend(curves(run, model, &recorded, &paths)?);
                segment_config.get_or_insert_with(|| run.config.pact.segments.clone());
            }
            if wants_case {
                cases.extend(case_episode(run, model.as_ref(), &recorded, &paths)?);
            }
            run_paths.push((run.seed, run.config.pact.segments.fallback_window_steps, paths));
        }
        motion_quality.extend(tables::motion_row(algo, PROGRESS_MODEL, &measured, window));
        localisation.extend(localisation_row(algo, PROGRESS_MODEL, &scored));
        // The trivial rules on the same takeovers: the last W_fb steps, the last median-true-
        // window steps (this arm's takeovers pooled), and random windows of those lengths.
        let median_window = localisation::median_true_window(
            run_paths
                .iter()
                .flat_map(|(_, _, p)| p.episodes.iter().flat_map(|e| e.onsets.iter().copied())),
        );
        let fallback = run_paths.first().map(|(_, w, _)| *w);
        let mut baselines: Vec<(localisation::Baseline, &str)> = Vec::new();
        for (steps, role) in [(fallback, "W_fb"), (median_window, "the median true window")] {
            let Some(steps) = steps else { continue };
            for baseline in
                [localisation::Baseline::Last { steps }, localisation::Baseline::Random { steps }]
            {
                if !baselines.iter().any(|(b, _)| *b == baseline) {
                    baselines.push((baseline, role));
                }
            }
        }
        for (baseline, role) in baselines {
            // Table 2 shows k in its window column; the localisation table in the method.
            let method = baseline.describe(role);
            let with_k = baseline.describe(&format!("{role} = {}", baseline.steps()));
            let scores: Vec<(u64, Scores)> = run_paths
                .iter()
                .filter_map(|(seed, _, paths)| {
                    let mut draw = window_draw(*seed);
                    let overlaps = localisation::baseline_scores(
                        baseline,
                        paths
                            .episodes
                            .iter()
                            .map(|e| (e.intervening.as_slice(), e.onsets.as_slice())),
                        &mut draw,
                    );
                    localisation::mean_scores(&overlaps).map(|s| (*seed, s))
                })
                .collect();
            localisation.extend(localisation_row(algo, &with_k, &scores));
            let motion: Vec<(u64, tables::RunMotion)> = run_paths
                .iter()
                .filter_map(|(seed, _, paths)| {
                    tables::baseline_motion(paths, baseline, &mut window_draw(*seed))
                        .map(|m| (*seed, m))
                })
                .collect();
            motion_quality.extend(tables::motion_row(
                algo,
                &method,
                &motion,
                baseline.steps().max(tables::MIN_WINDOW_STEPS),
            ));
            let iou = |of: &[(u64, Scores)]| {
                of.iter().map(|(seed, s)| (*seed, s.iou)).collect::<Vec<_>>()
            };
            if let Some(c) = stats::paired(&iou(&scored), &iou(&scores)) {
                against_baselines.push((algo.name().to_string(), method.clone(), c));
            }
        }
    }
    let sensitivity = segment_config
        .map(|base| localisation::sensitivity(&sensitivity_curves, &base))
        .unwrap_or_default();
    let bias_of = |algo: Algo| {
        t.runs
            .iter()
            .filter(|r| r.algo == algo)
            .filter_map(|r| r.critic_bias(tables::END_OF_TRAINING_EPISODES).0.map(|b| (r.seed, b)))
            .collect::<Vec<_>>()
    };
    let results = TaskResults {
        task: t.task.as_str().to_string(),
        budget_env_steps: t.budget,
        arms: tables::arm_rows(&t.runs, algos, t.budget),
        comparisons: tables::comparisons(&t.runs, algos, t.budget),
        motion_quality,
        critic_bias: tables::critic_bias_rows(&t.runs, algos),
        critic_bias_difference: stats::paired(&bias_of(Algo::Pact), &bias_of(Algo::HilSerl)),
        matched: None,
        localisation,
        localisation_against_baselines: against_baselines,
        sensitivity,
        options: tables::option_rows(&t.runs, algos),
        correction: tables::correction_rows(&t.runs, algos),
    };
    cases.sort_by_key(|c| c.algo != Algo::HilSerl);
    Ok((results, cases))
}

/// The run's last successful episode with a takeover, a logged Q profile and a detected
/// segment, with what the case-study figure draws of it (its progress when `model` is given).
fn case_episode(
    run: &Run,
    model: Option<&ProgressModel>,
    recorded: &Recorded,
    paths: &Paths,
) -> Result<Option<figures::CaseEpisode>, ReportError> {
    let Some(row) = run
        .episodes
        .iter()
        .rev()
        .find(|e| e.success && e.q_profile.is_some() && !e.segments.is_empty())
    else {
        return Ok(None);
    };
    let (Some(path), Some(episode)) = (
        paths.episode(row.episode),
        recorded.episodes.iter().find(|e| e.summary.episode == row.episode),
    ) else {
        return Ok(None);
    };
    let (q, returns) = row.q_profile.clone().expect("found with a profile");
    let progress = model
        .map(|m| m.predict(&episode.steps))
        .transpose()
        .map_err(|source| progress_error(run, source))?;
    Ok(Some(figures::CaseEpisode {
        algo: run.algo,
        seed: run.seed,
        episode: row.episode,
        q,
        returns,
        intervening: path.intervening.clone(),
        segments: row.segments.iter().map(|&(a, r, _)| (a, r)).collect(),
        positions: path.positions.clone(),
        progress,
    }))
}

fn progress_error(run: &Run, source: ProgressError) -> ReportError {
    ReportError::Progress { run: run.dir.display().to_string(), cause: source }
}

/// The progress model a run trained (`<run>/progress`).
fn progress_model(run: &Run) -> Result<ProgressModel, ReportError> {
    ProgressModel::load(&run.dir.join("progress"), &crate::nn::device::cpu())
        .map_err(|source| progress_error(run, source))
}

/// The rows' `method` where the progress model placed the windows (the paper's segments).
const PROGRESS_MODEL: &str = "the progress model";

/// A uniform draw in 0..n for a random baseline window, seeded by the run's seed so that a
/// regenerated report draws the same windows.
fn window_draw(seed: u64) -> impl FnMut(usize) -> usize {
    let mut rng = rand::rngs::StdRng::seed_from_u64(stats::RESAMPLING_SEED ^ seed);
    move |n| rand::Rng::random_range(&mut rng, 0..n)
}

/// A localisation row from per-seed scores; `None` without any.
fn localisation_row(algo: Algo, method: &str, scored: &[(u64, Scores)]) -> Option<LocalisationRow> {
    let of = |f: fn(&Scores) -> f64| {
        stats::bootstrap_mean(&scored.iter().map(|(_, s)| f(s)).collect::<Vec<_>>())
    };
    Some(LocalisationRow {
        algo: algo.name().to_string(),
        method: method.to_string(),
        precision: of(|s| s.precision)?,
        recall: of(|s| s.recall)?,
        iou: of(|s| s.iou)?,
        takeovers: scored.iter().map(|(_, s)| s.takeovers).sum(),
    })
}

/// The run's logged segments scored against the onsets its recording holds.
fn logged_scores(run: &Run, paths: &Paths) -> Option<Scores> {
    let overlaps: Vec<localisation::Overlap> = run
        .episodes
        .iter()
        .flat_map(|row| {
            let onsets =
                paths.episode(row.episode).map(|p| p.onsets.as_slice()).unwrap_or_default();
            row.segments
                .iter()
                .filter_map(|&(a, r, t_h)| {
                    onsets
                        .iter()
                        .find(|(h, _)| *h == t_h)
                        .map(|&(_, onset)| localisation::overlap((a, r), onset, t_h))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    localisation::mean_scores(&overlaps)
}

/// The run's progress model over every recorded episode with a known onset.
fn curves(
    run: &Run,
    model: &ProgressModel,
    recorded: &Recorded,
    paths: &Paths,
) -> Result<Vec<LabelledCurve>, ReportError> {
    let mut out = Vec::new();
    for (episode, path) in recorded.episodes.iter().zip(&paths.episodes) {
        if path.onsets.is_empty() {
            continue;
        }
        let progress =
            model.predict(&episode.steps).map_err(|source| progress_error(run, source))?;
        out.push(LabelledCurve {
            progress,
            intervening: path.intervening.clone(),
            onsets: path.onsets.clone(),
        });
    }
    Ok(out)
}

fn comparison<'a>(
    r: &'a TaskResults,
    arm: Algo,
    metric: &str,
    other: Algo,
) -> Option<&'a ArmComparison> {
    r.comparisons
        .iter()
        .find(|c| c.arm == arm.name() && c.metric == metric && c.other == other.name())
}

/// The paper's claims, each read off a paired difference or an estimate.
fn claims(results: &[TaskResults]) -> Vec<Claim> {
    let mut out = Vec::new();
    let claim = |table: &'static str,
                 task: &str,
                 text: &str,
                 e: &Estimate,
                 p: f64,
                 positive: bool,
                 scale: f64,
                 digits: usize| Claim {
        table,
        task: task.to_string(),
        claim: text.to_string(),
        verdict: Verdict::of(e, p, positive),
        evidence: e.format(scale, digits),
        p_value: p,
    };
    for r in results {
        let task = r.task.as_str();
        let reached_90 =
            |algo: Algo| r.arms.iter().find(|a| a.algo == algo.name()).map_or(0, |a| a.reached_90);
        let paired = [
            (
                "success_rate",
                Algo::HilSerl,
                "PACT's final success rate is above HIL-SERL's (difference, points)",
                true,
                "Table 1",
            ),
            (
                "intervention_rate",
                Algo::HilSerl,
                "PACT's intervention rate is below HIL-SERL's (difference, points)",
                false,
                "Table 1",
            ),
            (
                "success_area",
                Algo::HilSerl,
                "PACT learns faster: a larger area under the success curve (difference, points)",
                true,
                "Table 1",
            ),
            (
                "robot_minutes_to_90",
                Algo::HilSerl,
                "PACT trains faster: fewer robot minutes to 90% success (restricted mean difference, censored at the budget)",
                false,
                "Table 1",
            ),
            (
                "success_rate",
                Algo::PactNoCorrection,
                "removing C1 (the critic correction) costs success (PACT minus C1, points)",
                true,
                "Table 4",
            ),
            (
                "success_rate",
                Algo::PactNoPreference,
                "removing C2 (the preference loss) costs success (PACT minus C2, points)",
                true,
                "Table 4",
            ),
            (
                "intervention_rate",
                Algo::PactNoPreference,
                "removing C2 raises the intervention rate (PACT minus C2, points)",
                false,
                "Table 4",
            ),
            (
                "success_rate",
                Algo::HilSerlBc,
                "PACT is more than imitation: above HIL-SERL plus behaviour cloning of the operator (PACT minus hil-serl-bc, points)",
                true,
                "Table 4",
            ),
        ];
        for (metric, other, text, positive, table) in paired {
            if let Some(c) = comparison(r, Algo::Pact, metric, other) {
                let scale = if metric == "robot_minutes_to_90" { 1.0 } else { 100.0 };
                let mut read = claim(
                    table,
                    task,
                    text,
                    &c.comparison.difference,
                    c.comparison.permutation_p,
                    positive,
                    scale,
                    1,
                );
                if metric == "robot_minutes_to_90" {
                    let (pact, theirs) = (reached_90(Algo::Pact), reached_90(other));
                    if pact + theirs == 0 {
                        // Every run counts the budget: the difference is 0 by construction.
                        read.verdict = Verdict::NotShown;
                        read.evidence.push_str(" (no run reached 90%)");
                    } else {
                        let log_rank =
                            c.log_rank_p.map_or(String::new(), |p| format!(", log-rank p {p:.3}"));
                        let _ =
                            write!(read.evidence, " (reached: {pact} vs {theirs} runs{log_rank})");
                    }
                }
                out.push(read);
            }
        }
        if let Some(c) = comparison(r, Algo::PactNoCorrection, "success_rate", Algo::HilSerlBc) {
            out.push(claim(
                "Table 4",
                task,
                "the preference loss does more than cloning the operator, both without the correction (C1's arm minus hil-serl-bc, points)",
                &c.comparison.difference,
                c.comparison.permutation_p,
                true,
                100.0,
                1,
            ));
        }
        for (algo, baseline, c) in &r.localisation_against_baselines {
            if algo == Algo::Pact.name() {
                out.push(claim(
                    "Localisation",
                    task,
                    &format!("the progress model's segments overlap the true windows more than {baseline} (IoU, model minus baseline)"),
                    &c.difference,
                    c.permutation_p,
                    true,
                    1.0,
                    2,
                ));
            }
        }
        for m in r.motion_quality.iter().filter(|m| m.algo == Algo::Pact.name()) {
            let (eta, deviation) = (&m.eta_difference, &m.deviation_difference);
            // The paper's claim is of the detected segments; a baseline's row says whether a
            // trivial window shows the same.
            let windows = if m.method == PROGRESS_MODEL {
                "detected segments".to_string()
            } else {
                format!("baseline windows ({})", m.method)
            };
            out.push(claim(
                "Table 2",
                task,
                &format!(
                    "{windows} have a lower path efficiency than normal ones (windows minus normal)"
                ),
                &eta.difference,
                eta.permutation_p,
                false,
                1.0,
                3,
            ));
            out.push(claim("Table 2", task, &format!("{windows} deviate more from the demonstrations' direction (windows minus normal, degrees)"), &deviation.difference, deviation.permutation_p, true, 1.0, 1));
        }
        if let Some(h) = r.critic_bias.iter().find(|b| b.algo == Algo::HilSerl.name()) {
            out.push(claim(
                "Table 3",
                task,
                "HIL-SERL overestimates Q on detected segments at the end of training (Q - G_t)",
                &h.end_of_training,
                h.end_of_training_p,
                true,
                1.0,
                3,
            ));
        }
        if let Some(d) = &r.critic_bias_difference {
            out.push(claim(
                "Table 3",
                task,
                "PACT's critic bias on segments is below HIL-SERL's (PACT minus HIL-SERL)",
                &d.difference,
                d.permutation_p,
                false,
                1.0,
                3,
            ));
        }
        if let Some(m) = &r.matched {
            let row = |algo: Algo| m.rows.iter().find(|b| b.algo == algo.name());
            if let Some(h) = row(Algo::HilSerl) {
                out.push(claim(
                    "Table 3 (matched)",
                    task,
                    "HIL-SERL's final critic overestimates Q on the operator's true windows (Q - G_t)",
                    &h.on_windows,
                    h.on_windows_p,
                    true,
                    1.0,
                    3,
                ));
            }
            if let Some(p) = row(Algo::Pact) {
                out.push(claim(
                    "Table 3 (matched)",
                    task,
                    "PACT's final critic has no positive bias on the operator's true windows (Q - G_t at most 0)",
                    &p.on_windows,
                    p.on_windows_p,
                    false,
                    1.0,
                    3,
                ));
            }
            for c in &m.contrasts {
                out.push(claim(
                    "Table 3 (matched)",
                    task,
                    &format!(
                        "the critic correction lowers Q on the true windows: {} minus {}",
                        c.arm, c.other
                    ),
                    &c.comparison.difference,
                    c.comparison.permutation_p,
                    false,
                    1.0,
                    3,
                ));
            }
        }
    }
    out
}

fn markdown(
    results: &Results,
    figures: &[(String, String, String, Option<String>)],
    notes: &str,
) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# PACT in simulation: the paper's experiments\n\nRegenerate: `{}`\n\n{notes}\n\n{}\n",
        results.command,
        sources_line(&results.sources)
    );
    let _ = writeln!(
        md,
        "Every cell is a mean over seeds with its 95% percentile-bootstrap interval in brackets. A paired difference is over the seeds both arms ran; p_perm is the two-sided sign-flip permutation test, p_sign the two-sided sign test. A claim **holds** when the difference's interval lies wholly on the claimed side of 0 and p_perm < 0.05, is **reversed** when both say the other side, and is **not shown** otherwise (with n seeds p_perm cannot go below 2 / 2^n, so fewer than 6 seeds never show a claim).\n"
    );
    let _ = writeln!(
        md,
        "## The paper's claims\n\n| table | task | claim | verdict | estimate | p_perm |\n|---|---|---|---|---|---|"
    );
    for c in &results.claims {
        let _ = writeln!(
            md,
            "| {} | {} | {} | **{}** | {} | {:.3} |",
            c.table,
            c.task,
            c.claim,
            c.verdict.as_str(),
            c.evidence,
            c.p_value
        );
    }
    let _ = writeln!(
        md,
        "\n## Table 1: success, intervention and training time\n\nFinal success on each run's held-out evaluation episodes ({}); intervention rate: operator steps over all training steps; robot time: env steps at the control rate (the operator's steps included; simulated resets take no time), minutes, in all and to the first periodic evaluation at >= 90% success (censored at exactly the budget: a run that had not reached it by then counts the budget, so the mean is the restricted mean time; reached: how many did; median: the Kaplan-Meier median, – while fewer than half did; the figures plot the Kaplan-Meier share of runs at 90%); wall: this machine's minutes; area: the success curve's normalised area over the budget.\n",
        results.eval_episodes
    );
    for r in &results.tasks {
        let _ = writeln!(md, "### {} ({} env steps per run)\n", r.task, r.budget_env_steps);
        if !r.options.is_empty() {
            let _ = writeln!(md, "{}\n", options_line(&r.options));
        }
        let fractions: Vec<String> = r
            .arms
            .first()
            .map(|a| a.success_at.iter().map(|(s, _)| format!("SR@{s}")).collect())
            .unwrap_or_default();
        let _ = writeln!(
            md,
            "| algorithm | seeds | final SR % | IR % | IR % last quarter | robot min | robot min to 90% (reached, median) | wall min | area % | {} |",
            fractions.join(" | ")
        );
        let _ =
            writeln!(md, "|---|---|---|---|---|---|---|---|---|{}", "---|".repeat(fractions.len()));
        for a in &r.arms {
            let along: Vec<String> = a.success_at.iter().map(|(_, e)| e.format(100.0, 0)).collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} ({}/{}, {}) | {} | {} | {} |",
                a.algo,
                a.seeds.len(),
                a.success_rate.format(100.0, 1),
                a.intervention_rate.format(100.0, 1),
                a.final_intervention_rate.format(100.0, 1),
                a.robot_minutes.format(1.0, 1),
                a.robot_minutes_to_90.format(1.0, 1),
                a.reached_90,
                a.seeds.len(),
                a.median_minutes_to_90.map_or("–".to_string(), |m| format!("{m:.1}")),
                a.wall_minutes.format(1.0, 1),
                a.success_area.format(100.0, 1),
                along.join(" | ")
            );
        }
        if !r.comparisons.is_empty() {
            let _ = writeln!(
                md,
                "\nPACT minus each other arm, and C1's arm minus hil-serl-bc, paired by seed (p_log_rank: the time to 90% as censored data, unpaired):\n\n| arm | other | metric | difference | p_perm | p_sign | p_log_rank |\n|---|---|---|---|---|---|---|"
            );
            for c in &r.comparisons {
                let scale = if c.metric == "robot_minutes_to_90" { 1.0 } else { 100.0 };
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.3} | {:.3} | {} |",
                    c.arm,
                    c.other,
                    c.metric,
                    c.comparison.difference.format(scale, 1),
                    c.comparison.permutation_p,
                    c.comparison.sign_p,
                    c.log_rank_p.map_or("–".to_string(), |p| format!("{p:.3}"))
                );
            }
        }
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "## Table 2: motion quality of detected segments\n\nPath efficiency eta (net TCP displacement over path length) and direction deviation (degrees between the segment's displacement and the nearest demonstration's over as many steps), on the progress model's detected segments [t_a, t_r] against normal policy windows (the same episodes' policy steps outside any segment, cut into windows of the median segment length). One value per run (its segments pooled), intervals over seeds. The same measures also on the trivial baselines' windows before every takeover (the last k steps before t_h, random k-step windows of the policy's steps before it), against normal windows of their length: where a baseline shows the same difference, the segments' result owes nothing to the progress model (the operator's trigger is itself a test of the motion).\n\n| task | algorithm | windows | eta segments | eta normal | deviation segments | deviation normal | segments / windows | window steps |\n|---|---|---|---|---|---|---|---|---|"
    );
    for r in &results.tasks {
        for m in &r.motion_quality {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} / {} | {} |",
                r.task,
                m.algo,
                m.method,
                m.eta_segments.format(1.0, 3),
                m.eta_normal.format(1.0, 3),
                m.deviation_deg_segments.format(1.0, 1),
                m.deviation_deg_normal.format(1.0, 1),
                m.segments_measured,
                m.normal_measured,
                m.window_steps
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Table 3: critic bias on detected segments\n\nQ(s, a) - G_t averaged over the steps of detected segments (returns are in [0, 1], so this is already on the normalised scale), over the last {} successful intervention episodes of each run (the paper's end-of-training protocol) and over all of them.\n\n| task | algorithm | end of training | whole run |\n|---|---|---|---|",
        tables::END_OF_TRAINING_EPISODES
    );
    for r in &results.tasks {
        for b in &r.critic_bias {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                r.task,
                b.algo,
                b.end_of_training.format(1.0, 3),
                b.whole_run.format(1.0, 3)
            );
        }
    }
    let matched: Vec<_> =
        results.tasks.iter().filter_map(|r| Some((r.task.as_str(), r.matched.as_ref()?))).collect();
    matched::markdown(&mut md, &matched);
    let _ = writeln!(
        md,
        "\n## The counterfactual advantage A_cf\n\nPer run over its logged critic updates (one every 50 learner steps), intervals over seeds: the mean A_cf over the preference pairs behind a batch's segment rows and the share of pairs with A_cf > 0 (over updates whose batch had segment rows), the segment rows per batch of `sac.batch_size` rows (over all updates), and the mean lowering omega A_cf relative to the mean uncorrected target on those rows. It is applied to the targets for PACT and C2 only, and measured for the other arms.\n\n| task | algorithm | mean A_cf | share > 0 (%) | segment rows per batch | lowering / target (%) |\n|---|---|---|---|---|---|"
    );
    for r in &results.tasks {
        for c in &r.correction {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} |",
                r.task,
                c.algo,
                c.a_cf_mean.format(1.0, 4),
                c.a_cf_nonzero_share.format(100.0, 0),
                c.segment_rows_per_batch.format(1.0, 1),
                c.relative_correction.format(100.0, 1)
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Segment localisation against ground truth\n\nBeyond the paper: the simulated operator logs when the deviation behind each takeover began, so the true window before an intervention point t_h is [onset, t_h - 1]. Each detected segment [t_a, t_r] is scored by precision, recall and IoU over steps (per-seed means, intervals over seeds). Time scale: steps of the 10 Hz control loop; the defaults keep the paper's W_reg = 4, delta_reg = 0.045, K = 3, W_fb = 5 in steps (its episodes run about 400 steps, ours 10-100), and the sensitivity rows re-localise PACT's recorded progress curves with one parameter changed at a time (all seeds' takeovers pooled). Beside each arm's progress-model segments, the same takeovers under trivial rules: the last W_fb steps before t_h, the last k steps with k the arm's median true window, and random windows of those lengths among the policy's steps before t_h.\n\n| task | algorithm | windows | precision | recall | IoU | takeovers |\n|---|---|---|---|---|---|---|"
    );
    for r in &results.tasks {
        for l in &r.localisation {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.task,
                l.algo,
                l.method,
                l.precision.format(1.0, 2),
                l.recall.format(1.0, 2),
                l.iou.format(1.0, 2),
                l.takeovers
            );
        }
    }
    let _ = writeln!(
        md,
        "\n| task | setting | precision | recall | IoU | takeovers |\n|---|---|---|---|---|---|"
    );
    for r in &results.tasks {
        for row in &r.sensitivity {
            let setting = if row.parameter == "default" {
                "defaults".to_string()
            } else {
                format!("{} = {}", row.parameter, row.value)
            };
            match &row.scores {
                Some(s) => {
                    let _ = writeln!(
                        md,
                        "| {} | {setting} | {:.2} | {:.2} | {:.2} | {} |",
                        r.task, s.precision, s.recall, s.iou, s.takeovers
                    );
                }
                None => {
                    let _ = writeln!(md, "| {} | {setting} | – | – | – | 0 |", r.task);
                }
            }
        }
    }
    let _ = writeln!(
        md,
        "\n## Table 4: ablations\n\nC1 is the critic-side correction (segment localisation with the counterfactual Bellman correction), C2 the actor-side preference loss; `pact-no-correction` is PACT without C1, `pact-no-preference` without C2, and `hil-serl-bc` the control that separates imitation from preference: HIL-SERL plus behaviour cloning of the operator's action at takeover states (C2's attraction term alone, no repulsion from the policy's action, no C1). Success along the way stands in for the paper's SR@30min and IR@30min.\n"
    );
    let ablations =
        [Algo::PactNoCorrection.name(), Algo::PactNoPreference.name(), Algo::HilSerlBc.name()];
    for r in
        results.tasks.iter().filter(|r| r.arms.iter().any(|a| ablations.contains(&a.algo.as_str())))
    {
        let fractions: Vec<String> =
            r.arms[0].success_at.iter().map(|(s, _)| format!("SR@{s}")).collect();
        let _ = writeln!(
            md,
            "### {}\n\n| setting | seeds | final SR % | IR % | {} |\n|---|---|---|---|{}",
            r.task,
            fractions.join(" | "),
            "---|".repeat(fractions.len())
        );
        for a in r.arms.iter().filter(|a| a.algo != Algo::HilSerl.name()) {
            let along: Vec<String> = a.success_at.iter().map(|(_, e)| e.format(100.0, 0)).collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} |",
                a.algo,
                a.seeds.len(),
                a.success_rate.format(100.0, 1),
                a.intervention_rate.format(100.0, 1),
                along.join(" | ")
            );
        }
        md.push('\n');
    }
    let _ = writeln!(md, "## Figures\n");
    for (task, curves, targets, case) in figures {
        let _ = writeln!(
            md,
            "### {task}\n\n![{task}: success and intervention rate over training]({curves})\n\n![{task}: Bellman targets over training]({targets})\n"
        );
        match case {
            Some(case) => {
                let _ = writeln!(
                    md,
                    "![{task}: Q against the Monte Carlo return on one episode per algorithm, and PACT's TCP path and progress]({case})\n"
                );
            }
            // Said, not left out silently: a reader looks for the figure the other tasks have.
            None => {
                let _ = writeln!(
                    md,
                    "No case study for {task}: no run of PACT or HIL-SERL has a successful training episode with a takeover, a logged Q profile and a detected segment (the runs are too short, or none succeeded).\n"
                );
            }
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::{
        ArmComparison, ArmRow, OptionRow, Results, TaskResults, Verdict, claims, markdown,
        options_line, sources, sources_line,
    };
    use crate::report::stats::{Estimate, PairedComparison};

    fn estimate(mean: f64) -> Estimate {
        Estimate { mean, low: mean - 0.01, high: mean + 0.01, n: 10 }
    }

    fn arm(algo: &str, reached_90: usize) -> ArmRow {
        ArmRow {
            algo: algo.into(),
            seeds: (0..10).collect(),
            success_rate: estimate(0.4),
            intervention_rate: estimate(0.6),
            final_intervention_rate: estimate(0.5),
            robot_minutes: estimate(25.0),
            robot_minutes_to_90: estimate(25.0),
            reached_90,
            median_minutes_to_90: None,
            wall_minutes: estimate(20.0),
            success_area: estimate(0.1),
            success_at: Vec::new(),
        }
    }

    /// PACT's robot minutes to 90% above HIL-SERL's by 0.05 (p = 0.002), with `reached` runs
    /// of each arm at 90%.
    fn task(reached: usize) -> TaskResults {
        TaskResults {
            task: "assembly".into(),
            budget_env_steps: 15_000,
            arms: vec![arm("pact", reached), arm("hil-serl", reached)],
            comparisons: vec![ArmComparison {
                arm: "pact".into(),
                metric: "robot_minutes_to_90",
                other: "hil-serl".into(),
                comparison: PairedComparison {
                    difference: Estimate { mean: 0.05, low: 0.02, high: 0.08, n: 10 },
                    permutation_p: 0.002,
                    sign_p: 0.002,
                },
                log_rank_p: Some(0.04),
            }],
            motion_quality: Vec::new(),
            critic_bias: Vec::new(),
            critic_bias_difference: None,
            matched: None,
            localisation: Vec::new(),
            localisation_against_baselines: Vec::new(),
            sensitivity: Vec::new(),
            options: Vec::new(),
            correction: Vec::new(),
        }
    }

    #[test]
    fn time_to_90_is_read_only_where_some_run_reached_90() {
        // Nobody reached 90%: every run counts the budget, nothing to read.
        let unreached = claims(&[task(0)]);
        assert_eq!(unreached.len(), 1);
        assert_eq!(unreached[0].verdict, Verdict::NotShown);
        assert!(
            unreached[0].evidence.ends_with("(no run reached 90%)"),
            "{}",
            unreached[0].evidence
        );
        // Some did: the same difference reads as PACT being slower.
        let reached = claims(&[task(3)]);
        assert_eq!(reached[0].verdict, Verdict::Reversed);
        assert_eq!(reached[0].evidence, "0.1 [0.0, 0.1] (reached: 3 vs 3 runs, log-rank p 0.040)");
    }

    #[test]
    fn options_say_where_the_arms_differ() {
        let row = |option: &str, every: Option<&str>, per_arm: &[(&str, &str)]| OptionRow {
            option: option.into(),
            every_arm: every.map(str::to_string),
            per_arm: per_arm.iter().map(|(a, v)| (a.to_string(), vec![v.to_string()])).collect(),
        };
        let alike = [row("extensions.grasp_epsilon", Some("0.03"), &[("pact", "0.03")])];
        assert_eq!(
            options_line(&alike),
            "Options beyond the paper, the same for every arm: `extensions.grasp_epsilon = 0.03`."
        );
        let differ = [
            alike[0].clone(),
            row(
                "extensions.gripper_preference_weight",
                None,
                &[("pact", "1.0"), ("hil-serl", "0.0")],
            ),
        ];
        assert_eq!(
            options_line(&differ),
            "Options beyond the paper: `extensions.grasp_epsilon = 0.03`, `extensions.gripper_preference_weight`: **differs between arms** (pact 1.0, hil-serl 0.0)."
        );
    }

    /// A task without a case-study episode says so where its figure would be.
    #[test]
    fn a_missing_case_study_is_said_not_left_out() {
        let results = Results {
            command: "pact report".into(),
            eval_episodes: "50".into(),
            sources: vec![(Some("0123456789ab".into()), 20)],
            tasks: vec![task(0)],
            claims: claims(&[task(0)]),
        };
        let figure = |case: Option<&str>| {
            vec![(
                "assembly".to_string(),
                "curves-assembly.png".to_string(),
                "target-q-assembly.png".to_string(),
                case.map(str::to_string),
            )]
        };
        let with = markdown(&results, &figure(Some("case-assembly.png")), "");
        assert!(with.contains("](case-assembly.png)") && !with.contains("No case study"), "{with}");
        let without = markdown(&results, &figure(None), "");
        assert!(
            without.contains("No case study for assembly")
                && !without.contains("case-assembly.png"),
            "{without}"
        );
        assert!(
            without.contains("](curves-assembly.png)")
                && without.contains("](target-q-assembly.png)")
        );
    }

    /// A report names the build its runs came from, and says plainly when they mix builds.
    #[test]
    fn the_sources_line_names_one_build_or_warns_of_several() {
        let run = |source: Option<&str>| {
            let mut run = crate::report::tables::tests::run(crate::pact::Algo::Pact, 0, 0.5, 5);
            run.source_revision = source.map(str::to_string);
            run
        };
        let one = [run(Some("aaaa")), run(Some("aaaa"))];
        assert_eq!(sources(&one), vec![(Some("aaaa".to_string()), 2)]);
        assert_eq!(sources_line(&sources(&one)), "Source revision: `aaaa` for every run (2 runs).");
        // The most used first, ties by revision, the unrecorded last whatever their count.
        let mixed = [
            run(None),
            run(None),
            run(None),
            run(Some("bbbb")),
            run(Some("cccc")),
            run(Some("cccc")),
        ];
        let (b, c) = (Some("bbbb".to_string()), Some("cccc".to_string()));
        assert_eq!(sources(&mixed), vec![(c, 2), (b, 1), (None, 3)]);
        assert_eq!(
            sources_line(&sources(&mixed)),
            "Source revision: **the runs come from 3 builds**, so their differences may be the code's as well as chance's: `cccc` (2 runs), `bbbb` (1 run), not recorded (trained before pact recorded it) (3 runs)."
        );
        assert_eq!(
            sources_line(&sources(&[run(None)])),
            "Source revision: not recorded (trained before pact recorded it) for every run (1 run)."
        );
    }
}
