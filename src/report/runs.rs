//! What the report reads from one finished training run's directory: `report.json` (the final
//! evaluation), `config.toml` (the control rate), `metrics.jsonl` (episodes, the learning curve,
//! learner updates) and, for the motion-quality table, the TCP paths in `episodes.mcap` and
//! `demos.mcap`. Nothing else: a report can be rebuilt from copied run directories.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::survival::TimeToEvent;
use crate::config::Config;
use crate::pact::Algo;
use crate::recording;
use crate::training::TrainReport;

#[derive(Debug, thiserror::Error)]
pub enum RunReadError {
    #[error("{path}: cannot read: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{path}: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
}

/// One training episode as its metrics line gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    /// The episode's number (as its recording names it).
    pub episode: u64,
    /// Env steps when it ended (cumulative).
    pub env_steps: u64,
    pub steps: u32,
    pub intervention_steps: u32,
    pub takeovers: u32,
    pub success: bool,
    /// Detected segments as (t_a, t_r, t_h).
    pub segments: Vec<(usize, usize, usize)>,
    pub critic_bias_on_segments: Option<f64>,
    pub critic_bias_elsewhere: Option<f64>,
    /// Q(s_t, a_t) and G_t per step (logged on successful episodes with a takeover).
    pub q_profile: Option<(Vec<f64>, Vec<f64>)>,
}

/// A periodic evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub env_steps: u64,
    pub success_rate: f64,
    pub wall_s: f64,
}

/// A logged learner update's critic targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPoint {
    pub env_steps: u64,
    /// Mean Bellman target over the batch.
    pub target_q_mean: f64,
    /// Mean uncorrected target over the batch's rows in detected segments, when any.
    pub segment_target_q: Option<f64>,
    /// PACT's counterfactual correction at this update, where the batch had segment rows.
    pub correction: Option<CorrectionPoint>,
}

/// The critic correction's diagnostics at one logged update (`rl::sac::CorrectionMetrics`);
/// the segment rows' uncorrected target is the update's `segment_target_q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionPoint {
    /// Batch rows inside a detected segment.
    pub segment_rows: f64,
    /// Mean A_cf over the preference pairs behind them, and the share with A_cf > 0.
    pub a_cf_mean: f64,
    pub a_cf_nonzero_ratio: f64,
    /// Mean omega(t) A_cf over the segment rows: how far their targets were lowered (or would
    /// be, where the correction is only measured).
    pub correction_mean: f64,
}

/// A run's critic correction over its logged updates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionSummary {
    /// Over updates with segment rows: mean A_cf and the share of pairs with A_cf > 0.
    pub a_cf_mean: f64,
    pub a_cf_nonzero_share: f64,
    /// Segment rows per batch, over every logged update (0 where a batch had none).
    pub segment_rows_per_batch: f64,
    /// The mean lowering omega A_cf over the size of the mean uncorrected target on segment
    /// rows.
    pub relative_correction: f64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Run {
    pub dir: PathBuf,
    pub algo: Algo,
    pub seed: u64,
    /// The run's whole config (`config.toml`): its control rate, observations, segment
    /// localisation settings and options beyond the paper, and what its checkpoint was built for.
    pub config: Config,
    /// The source revision of the build that finished it; `None` where its report predates
    /// the record.
    pub source_revision: Option<String>,
    pub env_steps: u64,
    pub wall_s: f64,
    /// Final evaluation on the held-out seeds.
    pub success_rate: f64,
    pub eval_episodes: usize,
    /// Env steps at the first periodic evaluation at >= 90% success.
    pub steps_to_90: Option<u64>,
    pub episodes: Vec<EpisodeRow>,
    pub curve: Vec<CurvePoint>,
    pub targets: Vec<TargetPoint>,
}

impl Run {
    pub fn read(dir: &Path, algo: Algo, seed: u64) -> Result<Self, RunReadError> {
        let report_path = dir.join("report.json");
        let report: TrainReport = serde_json::from_str(&read(&report_path)?)
            .map_err(|e| format(&report_path, format!("not a training report: {e}")))?;
        let config_path = dir.join("config.toml");
        let config =
            Config::from_toml_str(&read(&config_path)?, &config_path.display().to_string())
                .map_err(|e| format(&config_path, e.to_string()))?;
        let metrics_path = dir.join("metrics.jsonl");
        let (mut episodes, mut curve, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        for (number, line) in read(&metrics_path)?.lines().enumerate() {
            let at =
                |detail: String| format(&metrics_path, format!("line {}: {detail}", number + 1));
            let v: Value = serde_json::from_str(line).map_err(|e| at(format!("not JSON: {e}")))?;
            match v["kind"].as_str() {
                Some("episode") => episodes.push(
                    episode_row(&v)
                        .ok_or_else(|| at("an episode line without its counts".into()))?,
                ),
                Some("eval_curve") => curve.push(CurvePoint {
                    env_steps: v["env_steps"]
                        .as_u64()
                        .ok_or_else(|| at("eval_curve without env_steps".into()))?,
                    success_rate: v["success_rate"]
                        .as_f64()
                        .ok_or_else(|| at("eval_curve without success_rate".into()))?,
                    wall_s: v["wall_s"].as_f64().unwrap_or(0.0),
                }),
                Some("update") => {
                    // Flat since the metrics rows were flattened; nested under "critic" before.
                    let field = |key: &str| v[key].as_f64().or_else(|| v["critic"][key].as_f64());
                    let env_steps = v["env_steps"].as_u64().ok_or_else(|| {
                        at(format!("an update row whose env_steps is {}", v["env_steps"]))
                    })?;
                    if let Some(target) = field("target_q_mean") {
                        // Rows logged since the count was: a batch without segment rows logs its
                        // segment means as 0, which are no targets.
                        let segment_rows = field("segment_rows");
                        let has_segments = segment_rows.is_none_or(|n| n > 0.0);
                        let segment_target_q = field("segment_target_q").filter(|_| has_segments);
                        let correction = match (
                            segment_rows.filter(|n| *n > 0.0),
                            field("a_cf_mean"),
                            field("a_cf_nonzero_ratio"),
                            field("correction_mean"),
                            segment_target_q,
                        ) {
                            (Some(rows), Some(a), Some(nonzero), Some(c), Some(_)) => {
                                Some(CorrectionPoint {
                                    segment_rows: rows,
                                    a_cf_mean: a,
                                    a_cf_nonzero_ratio: nonzero,
                                    correction_mean: c,
                                })
                            }
                            _ => None,
                        };
                        targets.push(TargetPoint {
                            env_steps,
                            target_q_mean: target,
                            segment_target_q,
                            correction,
                        });
                    }
                }
                _ => {}
            }
        }
        let final_eval = report.final_eval.ok_or_else(|| {
            format(&report_path, "no final evaluation (the run did not finish)".into())
        })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            algo,
            seed,
            config,
            source_revision: report.source_revision,
            env_steps: report.env_steps,
            wall_s: report.wall_s,
            success_rate: final_eval.success_rate,
            eval_episodes: final_eval.episodes,
            steps_to_90: report.reached_90.map(|m| m.env_steps),
            episodes,
            curve,
            targets,
        })
    }

    /// The critic correction over the run's logged updates; `None` when none had segment rows.
    pub fn correction_summary(&self) -> Option<CorrectionSummary> {
        // A correction is read only beside its segment rows' target.
        let with: Vec<(&CorrectionPoint, f64)> = self
            .targets
            .iter()
            .filter_map(|t| Some((t.correction.as_ref()?, t.segment_target_q?)))
            .collect();
        if with.is_empty() {
            return None;
        }
        let n = with.len() as f64;
        let mean = |f: fn(&CorrectionPoint) -> f64| with.iter().map(|(c, _)| f(c)).sum::<f64>() / n;
        // Targets may be negative early in training: the lowering is measured against their size.
        let target = (with.iter().map(|(_, y)| y).sum::<f64>() / n).abs();
        Some(CorrectionSummary {
            a_cf_mean: mean(|c| c.a_cf_mean),
            a_cf_nonzero_share: mean(|c| c.a_cf_nonzero_ratio),
            segment_rows_per_batch: with.iter().map(|(c, _)| c.segment_rows).sum::<f64>()
                / self.targets.len() as f64,
            relative_correction: if target > 1e-9 {
                mean(|c| c.correction_mean) / target
            } else {
                0.0
            },
        })
    }

    /// Operator-executed steps over all training steps.
    pub fn intervention_rate(&self) -> f64 {
        operator_share(&self.episodes).unwrap_or(0.0)
    }

    /// [`Self::intervention_rate`] over the last quarter of the episodes.
    pub fn final_intervention_rate(&self) -> f64 {
        operator_share(&self.episodes[self.episodes.len() - self.episodes.len() / 4..])
            .unwrap_or(0.0)
    }

    /// Robot time as the paper counts training time: every env step at the control rate
    /// (the operator's steps included), minutes. Resets are instant in simulation and not
    /// counted.
    pub fn robot_minutes(&self) -> f64 {
        self.env_steps as f64 / self.config.control.control_hz / 60.0
    }

    /// Env steps to the first periodic evaluation at >= 90% success, censored at exactly
    /// `budget` (a first crossing after it counts as not reached).
    pub fn time_to_90(&self, budget: u64) -> TimeToEvent {
        TimeToEvent::censored_at(self.steps_to_90, budget)
    }

    /// [`Self::time_to_90`] in robot minutes, restricted to the budget: a run that did not get
    /// there by the budget counts the budget (its true time is longer). Every run of a grid is
    /// censored at the same budget, so the mean over runs is the restricted mean time (the area
    /// under the Kaplan-Meier curve up to the budget), and two runs that both missed differ by 0.
    pub fn robot_minutes_to_90(&self, budget: u64) -> f64 {
        self.time_to_90(budget).env_steps as f64 / self.config.control.control_hz / 60.0
    }

    /// The success rate at `env_steps`: the last periodic evaluation at or before it (0 before
    /// the first).
    pub fn success_at(&self, env_steps: u64) -> f64 {
        self.curve
            .iter()
            .take_while(|p| p.env_steps <= env_steps)
            .last()
            .map_or(0.0, |p| p.success_rate)
    }

    /// The normalised area under the learning curve over [0, `budget`] env steps: the curve as
    /// a step function (each evaluation holds until the next, 0 before the first), integrated
    /// and divided by the budget. 1 is success from the first step on.
    pub fn success_area(&self, budget: u64) -> f64 {
        area_under_steps(
            &self.curve.iter().map(|p| (p.env_steps, p.success_rate)).collect::<Vec<_>>(),
            budget,
        )
    }

    /// The mean critic bias on detected segments over the last `count` successful episodes
    /// with a takeover (the paper's end-of-training protocol), and over all such episodes.
    pub fn critic_bias(&self, count: usize) -> (Option<f64>, Option<f64>) {
        let eligible: Vec<f64> = self
            .episodes
            .iter()
            .filter(|e| e.success && e.takeovers > 0)
            .filter_map(|e| e.critic_bias_on_segments)
            .collect();
        let last = &eligible[eligible.len().saturating_sub(count)..];
        (super::stats::mean(last), super::stats::mean(&eligible))
    }
}

/// Operator-executed steps over all steps of `episodes`; `None` without a step.
pub fn operator_share<'a>(episodes: impl IntoIterator<Item = &'a EpisodeRow>) -> Option<f64> {
    let (steps, operator) = episodes.into_iter().fold((0u64, 0u64), |(s, o), e| {
        (s + u64::from(e.steps), o + u64::from(e.intervention_steps))
    });
    (steps > 0).then(|| operator as f64 / steps as f64)
}

/// (x, y) points of a step function (y holds from each x to the next; 0 before the first),
/// integrated over [0, budget] and divided by budget.
pub fn area_under_steps(points: &[(u64, f64)], budget: u64) -> f64 {
    if budget == 0 {
        return 0.0;
    }
    let mut area = 0.0;
    for (i, &(x, y)) in points.iter().enumerate() {
        if x >= budget {
            break;
        }
        let next = points.get(i + 1).map_or(budget, |p| p.0.min(budget));
        area += y * (next - x) as f64;
    }
    area / budget as f64
}

fn episode_row(v: &Value) -> Option<EpisodeRow> {
    let u32_of = |key: &str| v[key].as_u64().map(|x| x as u32);
    let segments = v["segment_windows"]
        .as_array()
        .map(|w| {
            w.iter()
                .filter_map(|s| {
                    Some((
                        s[0].as_u64()? as usize,
                        s[1].as_u64()? as usize,
                        s[2].as_u64()? as usize,
                    ))
                })
                .collect()
        })
        .unwrap_or_default();
    Some(EpisodeRow {
        episode: v["episode"].as_u64()?,
        env_steps: v["env_steps"].as_u64()?,
        steps: u32_of("steps")?,
        intervention_steps: u32_of("intervention_steps")?,
        takeovers: u32_of("takeovers").unwrap_or(0),
        success: v["success"].as_bool()?,
        segments,
        critic_bias_on_segments: v["critic_bias_on_segments"].as_f64(),
        critic_bias_elsewhere: v["critic_bias_elsewhere"].as_f64(),
        q_profile: {
            let values = |key: &str| {
                v["q_profile"][key]
                    .as_array()
                    .map(|a| a.iter().filter_map(Value::as_f64).collect::<Vec<_>>())
            };
            values("q").zip(values("returns"))
        },
    })
}

fn read(path: &Path) -> Result<String, RunReadError> {
    std::fs::read_to_string(path)
        .map_err(|source| RunReadError::Io { path: path.to_path_buf(), cause: source })
}

fn format(path: &Path, detail: String) -> RunReadError {
    RunReadError::Format { path: path.to_path_buf(), detail }
}

/// One training episode's TCP path (base frame, metres, per step), who executed each step,
/// and the true deviation onset of each takeover as (t_h, onset).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodePath {
    pub episode: u64,
    pub positions: Vec<[f64; 3]>,
    pub intervening: Vec<bool>,
    pub onsets: Vec<(usize, usize)>,
}

/// The TCP paths of a run's training episodes and of its demonstrations, for path efficiency,
/// direction deviation and localisation against the onsets.
pub struct Paths {
    pub episodes: Vec<EpisodePath>,
    pub demos: Vec<Vec<[f64; 3]>>,
}

impl Paths {
    /// The training episode numbered `episode`, if the recording holds it.
    pub fn episode(&self, episode: u64) -> Option<&EpisodePath> {
        self.episodes.iter().find(|p| p.episode == episode)
    }
}

/// A run's training episodes from all its episode logs, in order, each once: a resumed run
/// logs to `episodes-1.mcap`, ... and may log again there the episodes its earlier process
/// recorded after its last checkpoint; the later record is the one the resumed run trained on.
pub fn training_episodes(run: &Path) -> Result<Vec<recording::Episode>, RunReadError> {
    let logs = crate::training::run_dir::episode_logs(run);
    if logs.is_empty() {
        // Says which file is missing.
        return Ok(recording::read(&run.join("episodes.mcap"), true)?.episodes);
    }
    Ok(recording::read_all(&logs, true)?.episodes)
}

/// A run's recordings: its training episodes (a crashed run's complete ones) and its
/// demonstrations.
pub struct Recorded {
    pub episodes: Vec<recording::Episode>,
    pub demos: Vec<recording::Episode>,
}

impl Recorded {
    pub fn read(run: &Path) -> Result<Self, RunReadError> {
        Ok(Self {
            episodes: training_episodes(run)?,
            demos: recording::read(&run.join("demos.mcap"), false)?.episodes,
        })
    }

    pub fn paths(&self) -> Paths {
        let positions = |e: &recording::Episode| {
            e.steps.iter().map(|s| s.tcp_in_base.position_m).collect::<Vec<_>>()
        };
        let episodes = self
            .episodes
            .iter()
            .map(|e| EpisodePath {
                episode: e.summary.episode,
                positions: positions(e),
                intervening: e.steps.iter().map(|s| s.intervention).collect(),
                onsets: super::localisation::takeover_onsets(&e.steps),
            })
            .collect();
        Paths { episodes, demos: self.demos.iter().map(positions).collect() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_area_under_a_step_curve_is_normalised_by_the_budget() {
        // 0 until 100, 0.5 until 300, 1 until the budget 400: (0.5 * 200 + 1 * 100) / 400.
        let points = [(100, 0.5), (300, 1.0)];
        assert!((area_under_steps(&points, 400) - 0.5).abs() < 1e-12);
        // Points past the budget do not count; nothing is 0.
        assert!((area_under_steps(&points, 200) - 0.25).abs() < 1e-12);
        assert_eq!(area_under_steps(&[], 100), 0.0);
        assert_eq!(area_under_steps(&[(0, 1.0)], 50), 1.0);
    }
}
