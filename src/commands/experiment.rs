//! `pact experiment`: PACT against HIL-SERL and the ablations, several seeds each, one budget,
//! and the table of what came out.
//!
//! Each (task, algorithm, seed) triple is one `pact train --runtime sync` child process
//! (reproducible from its seed; one core each, `--jobs` at a time) writing
//! `OUT/<task>/<algo>-seed<S>/`. A run whose directory already holds a finished `report.json`
//! is not run again, so an interrupted experiment continues where it stopped. The tables
//! (`OUT/results.md`, one per task) are computed from the runs' `report.json` and
//! `metrics.jsonl` only.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, bail};
use serde::Serialize;
use serde_json::Value;

use super::{ExperimentSettings, Interrupted};
use crate::pact::Algo;
use crate::task::TaskName;
use crate::training::TrainReport;

/// What one finished run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    pub algo: String,
    pub seed: u64,
    pub env_steps: u64,
    pub wall_s: f64,
    /// Final evaluation on held-out seeds.
    pub success_rate: f64,
    /// Operator-executed steps / all steps, over the whole run.
    pub intervention_rate: f64,
    /// Over the last quarter of the run's episodes.
    pub final_intervention_rate: f64,
    /// First periodic evaluation at >= 90%.
    pub steps_to_90: Option<u64>,
    pub minutes_to_90: Option<f64>,
    /// Mean per-episode critic bias Q - G_t on detected segments, and on the other policy steps.
    pub critic_bias_segments: Option<f64>,
    pub critic_bias_elsewhere: Option<f64>,
    /// Detected segments per takeover with a policy step before it, and the fraction that fell
    /// back to the W_fb window (no anomaly found).
    pub segments: u64,
    pub fallback_fraction: Option<f64>,
}

/// Reads a run directory's report.json and metrics.jsonl.
pub fn summarise(dir: &Path, algo: Algo, seed: u64) -> anyhow::Result<RunSummary> {
    let report_path = dir.join("report.json");
    let report: TrainReport = serde_json::from_str(&std::fs::read_to_string(&report_path).with_context(|| format!("cannot read {}", report_path.display()))?)
        .with_context(|| format!("{} is not a training report", report_path.display()))?;
    let metrics_path = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&metrics_path).with_context(|| format!("cannot read {}", metrics_path.display()))?;
    let mut episodes = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let value: Value = serde_json::from_str(line).with_context(|| format!("{}:{}: not JSON", metrics_path.display(), number + 1))?;
        if value["kind"] == "episode" {
            episodes.push(value);
        }
    }
    let f = |v: &Value, key: &str| v[key].as_f64();
    let sum = |key: &str, from: &[Value]| from.iter().filter_map(|e| f(e, key)).sum::<f64>();
    let last_quarter = &episodes[episodes.len() - episodes.len() / 4..];
    let rate = |from: &[Value]| {
        let steps = sum("steps", from);
        if steps > 0.0 { sum("intervention_steps", from) / steps } else { 0.0 }
    };
    let mean_of = |key: &str| {
        let values: Vec<f64> = episodes.iter().filter_map(|e| f(e, key)).collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    let segments = sum("segments", &episodes) as u64;
    let fallback = sum("fallback_segments", &episodes);
    Ok(RunSummary {
        algo: algo.name().to_string(),
        seed,
        env_steps: report.env_steps,
        wall_s: report.wall_s,
        success_rate: report.final_eval.as_ref().map_or(0.0, |e| e.success_rate),
        intervention_rate: rate(&episodes),
        final_intervention_rate: rate(last_quarter),
        steps_to_90: report.reached_90.map(|m| m.env_steps),
        minutes_to_90: report.reached_90.map(|m| m.wall_s / 60.0),
        critic_bias_segments: mean_of("critic_bias_on_segments"),
        critic_bias_elsewhere: mean_of("critic_bias_elsewhere"),
        segments,
        fallback_fraction: (segments > 0).then(|| fallback / segments as f64),
    })
}

/// Mean and sample standard deviation.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 { values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Some((mean, var.sqrt()))
}

fn cell(values: &[f64], scale: f64, digits: usize) -> String {
    match mean_std(values) {
        Some((m, s)) => format!("{:.*} ± {:.*}", digits, m * scale, digits, s * scale),
        None => "–".into(),
    }
}

/// The results table (Markdown): one row per algorithm, mean ± std over its seeds.
pub fn table(runs: &[RunSummary], algos: &[Algo]) -> String {
    let mut out = String::from(
        "| algorithm | seeds | final SR % (held-out) | IR % (run) | IR % (last quarter) | reached 90% | env steps to 90% | minutes to 90% | critic bias on segments | critic bias elsewhere | segments (fallback %) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for algo in algos {
        let rs: Vec<&RunSummary> = runs.iter().filter(|r| r.algo == algo.name()).collect();
        if rs.is_empty() {
            continue;
        }
        let col = |f: &dyn Fn(&RunSummary) -> Option<f64>| rs.iter().filter_map(|r| f(r)).collect::<Vec<f64>>();
        let reached = rs.iter().filter(|r| r.steps_to_90.is_some()).count();
        let segments: u64 = rs.iter().map(|r| r.segments).sum();
        out += &format!(
            "| {} | {} | {} | {} | {} | {}/{} | {} | {} | {} | {} | {} ({}) |\n",
            algo.name(),
            rs.len(),
            cell(&col(&|r| Some(r.success_rate)), 100.0, 1),
            cell(&col(&|r| Some(r.intervention_rate)), 100.0, 1),
            cell(&col(&|r| Some(r.final_intervention_rate)), 100.0, 1),
            reached,
            rs.len(),
            cell(&col(&|r| r.steps_to_90.map(|s| s as f64)), 1.0, 0),
            cell(&col(&|r| r.minutes_to_90), 1.0, 1),
            cell(&col(&|r| r.critic_bias_segments), 1.0, 3),
            cell(&col(&|r| r.critic_bias_elsewhere), 1.0, 3),
            segments,
            cell(&col(&|r| r.fallback_fraction), 100.0, 0),
        );
    }
    out
}

struct Job {
    task: TaskName,
    algo: Algo,
    seed: u64,
    dir: PathBuf,
}

fn finished(dir: &Path) -> bool {
    dir.join("report.json").is_file()
}

pub fn run(settings: &ExperimentSettings) -> anyhow::Result<()> {
    std::fs::create_dir_all(&settings.out).with_context(|| format!("cannot create {}", settings.out.display()))?;
    let exe = std::env::current_exe().context("cannot find the pact executable to run the trainings")?;
    let mut jobs = Vec::new();
    for &task in &settings.tasks {
        for &algo in &settings.algos {
            for &seed in &settings.seeds {
                jobs.push(Job { task, algo, seed, dir: settings.out.join(task.as_str()).join(format!("{}-seed{seed}", algo.name())) });
            }
        }
    }
    let stop = crate::interrupt::flag();
    let mut pending: Vec<&Job> = jobs.iter().filter(|j| !finished(&j.dir)).collect();
    pending.reverse();
    let budget = settings.steps.map_or("each task's default budget".to_string(), |s| format!("{s} env steps each"));
    println!("{} runs ({} already finished), {budget}, {} at a time -> {}", jobs.len(), jobs.len() - pending.len(), settings.jobs, settings.out.display());
    let mut running: Vec<(&Job, Child)> = Vec::new();
    let mut failed = Vec::new();
    while !pending.is_empty() || !running.is_empty() {
        while running.len() < settings.jobs && !stop.load(Ordering::SeqCst) {
            let Some(job) = pending.pop() else { break };
            running.push((job, spawn(&exe, settings, job)?));
            println!("started {} {} seed {}", job.task, job.algo, job.seed);
        }
        std::thread::sleep(Duration::from_millis(500));
        let mut still = Vec::new();
        for (job, mut child) in running {
            match child.try_wait()? {
                Some(status) if status.success() && finished(&job.dir) => println!("finished {} {} seed {}", job.task, job.algo, job.seed),
                Some(status) => {
                    if !stop.load(Ordering::SeqCst) {
                        eprintln!("{} {} seed {} failed ({status}); see {}", job.task, job.algo, job.seed, log_path(job).display());
                    }
                    failed.push(format!("{}/{}-seed{}", job.task, job.algo, job.seed));
                }
                None => still.push((job, child)),
            }
        }
        running = still;
        if stop.load(Ordering::SeqCst) && running.is_empty() {
            return Err(Interrupted { saved: "finished runs are kept; run the same command to continue".into() }.into());
        }
    }
    let mut command = format!(
        "pact experiment --tasks {} --algos {} --seeds {}",
        settings.tasks.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(","),
        settings.algos.iter().map(|a| a.name()).collect::<Vec<_>>().join(","),
        settings.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(","),
    );
    if let Some(steps) = settings.steps {
        command += &format!(" --steps {steps}");
    }
    command += &format!(" --out {}", settings.out.display());
    let mut text = format!("# Experiment\n\nRegenerate: `{command}`\n");
    let mut all_runs = Vec::new();
    for &task in &settings.tasks {
        let runs: Vec<RunSummary> = jobs
            .iter()
            .filter(|j| j.task == task && finished(&j.dir))
            .map(|j| summarise(&j.dir, j.algo, j.seed))
            .collect::<anyhow::Result<_>>()?;
        text += &format!("\n## {task}\n\n");
        text += &table(&runs, &settings.algos);
        text += "\n| run | final SR % | IR % | env steps to 90% | critic bias on segments | elsewhere | minutes |\n|---|---|---|---|---|---|---|\n";
        for r in &runs {
            let opt = |v: Option<f64>, d: usize| v.map_or("–".to_string(), |v| format!("{v:.d$}"));
            text += &format!(
                "| {}-seed{} | {:.0} | {:.1} | {} | {} | {} | {:.1} |\n",
                r.algo,
                r.seed,
                100.0 * r.success_rate,
                100.0 * r.intervention_rate,
                r.steps_to_90.map_or("–".into(), |s| s.to_string()),
                opt(r.critic_bias_segments, 3),
                opt(r.critic_bias_elsewhere, 3),
                r.wall_s / 60.0
            );
        }
        all_runs.push(serde_json::json!({ "task": task.as_str(), "runs": runs }));
    }
    let path = settings.out.join("results.md");
    std::fs::write(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::write(settings.out.join("results.json"), serde_json::to_string_pretty(&all_runs)?)?;
    println!("{text}\n-> {}", path.display());
    if !failed.is_empty() {
        bail!("{} runs failed: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}

/// A run's log, beside its directory (inside, it would count as a run already there).
fn log_path(job: &Job) -> PathBuf {
    job.dir.with_extension("log")
}

fn spawn(exe: &Path, settings: &ExperimentSettings, job: &Job) -> anyhow::Result<Child> {
    let parent = job.dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    let log_path = log_path(job);
    let log = std::fs::File::create(&log_path).with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut command = Command::new(exe);
    command.args(["train", "--task", job.task.as_str(), "--algo", job.algo.name(), "--runtime", "sync"]);
    command.arg("--seed").arg(job.seed.to_string()).arg("--run-dir").arg(&job.dir);
    if let Some(steps) = settings.steps {
        command.arg("--steps").arg(steps.to_string());
    }
    if let Some(config) = &settings.config {
        command.arg("--config").arg(config);
    }
    // A half-finished run from an interrupted experiment starts over (its checkpoint's
    // counters would mix two runs' timings); `--force` moves it aside, whole.
    if job.dir.exists() {
        command.arg("--force");
    }
    command.stdout(log.try_clone()?).stderr(log).stdin(Stdio::null());
    command.spawn().with_context(|| format!("cannot start {}", exe.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(algo: Algo, seed: u64, sr: f64, steps_to_90: Option<u64>) -> RunSummary {
        RunSummary {
            algo: algo.name().into(),
            seed,
            env_steps: 1000,
            wall_s: 60.0,
            success_rate: sr,
            intervention_rate: 0.2,
            final_intervention_rate: 0.1,
            steps_to_90,
            minutes_to_90: steps_to_90.map(|s| s as f64 / 1000.0),
            critic_bias_segments: Some(0.1),
            critic_bias_elsewhere: None,
            segments: 4,
            fallback_fraction: Some(0.25),
        }
    }

    #[test]
    fn mean_and_sample_std() {
        // [1, 2, 3]: mean 2, sample variance (1 + 0 + 1) / 2 = 1.
        assert_eq!(mean_std(&[1.0, 2.0, 3.0]), Some((2.0, 1.0)));
        assert_eq!(mean_std(&[5.0]), Some((5.0, 0.0)));
        assert_eq!(mean_std(&[]), None);
    }

    #[test]
    fn table_rows_aggregate_seeds() {
        let runs =
            [summary(Algo::Pact, 0, 1.0, Some(2000)), summary(Algo::Pact, 1, 0.8, None), summary(Algo::HilSerl, 0, 0.5, Some(4000))];
        let t = table(&runs, &[Algo::Pact, Algo::HilSerl, Algo::PactNoCorrection]);
        let rows: Vec<&str> = t.lines().skip(2).collect();
        assert_eq!(rows.len(), 2, "{t}");
        // PACT: SR mean 90, sample std sqrt(((10)^2 + (10)^2) / 1) = 14.1; one of two reached.
        assert!(rows[0].starts_with("| pact | 2 | 90.0 ± 14.1 |"), "{}", rows[0]);
        assert!(rows[0].contains("| 1/2 | 2000 ± 0 |"), "{}", rows[0]);
        assert!(rows[0].contains("| – |"), "critic bias elsewhere is absent: {}", rows[0]);
        assert!(rows[1].starts_with("| hil-serl | 1 | 50.0 ± 0.0 |"), "{}", rows[1]);
    }
}
