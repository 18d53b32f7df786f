//! Learning curves of training runs (`pact plot`), read from their `metrics.jsonl`: finished,
//! running or crashed runs alike. Runs whose configs differ only in the seed are one
//! configuration, drawn as the mean over its seeds with a 95% bootstrap band; every
//! configuration gets its own colour, so several are overlaid in each panel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::RGBColor;
use serde_json::Value;

use crate::config::Config;
use crate::plot::{BandPoint, FigureError, Series, clearest_corner, draw, panel, y_range};
use crate::report::figures::binned_band;

/// Bins along env steps.
pub const BINS: usize = 40;

#[derive(Debug, thiserror::Error)]
pub enum CurvesError {
    #[error("{path}: cannot read: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{path}: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error(transparent)]
    Figure(#[from] FigureError),
}

/// What a panel plots, per run: values at env steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Periodic evaluation on held-out seeds; holds until the next one.
    SuccessRate,
    /// Operator steps over all steps of the episodes that ended in a bin.
    InterventionRate,
    /// A number in the learner's update rows, by its field (`q_mean`).
    Update(&'static str),
}

/// The panels of `pact plot`: (title, y axis, metric).
pub const PANELS: [(&str, &str, Metric); 8] = [
    ("success rate (periodic evaluation, held-out seeds)", "success rate", Metric::SuccessRate),
    ("intervention rate (operator steps / steps)", "intervention rate", Metric::InterventionRate),
    ("critic Q(s, a), batch mean", "Q", Metric::Update("q_mean")),
    ("Bellman target y, batch mean", "target Q", Metric::Update("target_q_mean")),
    ("critic loss", "loss", Metric::Update("critic_loss")),
    ("actor loss", "loss", Metric::Update("actor_loss")),
    ("temperature alpha", "alpha", Metric::Update("alpha")),
    ("policy entropy (- mean log pi)", "entropy", Metric::Update("entropy")),
];

/// One run's rows, as the curves need them.
#[derive(Debug, Clone, Default)]
pub struct RunCurves {
    pub dir: PathBuf,
    /// (env steps, success rate) of the periodic evaluations.
    pub evals: Vec<(u64, f64)>,
    /// (env steps at its end, steps, operator steps) per episode.
    pub episodes: Vec<(u64, u32, u32)>,
    /// (env steps, row) of the learner's update rows.
    pub updates: Vec<(u64, Value)>,
}

impl RunCurves {
    /// Reads `dir/metrics.jsonl`. A torn last line (a crash mid-write) is skipped; any other
    /// line that is not JSON is an error naming it.
    pub fn read(dir: &Path) -> Result<Self, CurvesError> {
        let path = dir.join("metrics.jsonl");
        let text = std::fs::read_to_string(&path)
            .map_err(|source| CurvesError::Io { path: path.clone(), cause: source })?;
        let lines: Vec<&str> = text.lines().collect();
        let mut run = Self { dir: dir.to_path_buf(), ..Self::default() };
        for (i, line) in lines.iter().enumerate() {
            let row: Value = match serde_json::from_str(line) {
                Ok(row) => row,
                Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => break,
                Err(e) => {
                    return Err(CurvesError::Format {
                        path,
                        detail: format!("line {}: not JSON: {e}", i + 1),
                    });
                }
            };
            let kind = match row["kind"].as_str() {
                Some(kind @ ("eval_curve" | "episode" | "update")) => kind,
                // Rows of other kinds (and of later versions) are not the curves'.
                _ => continue,
            };
            let at = |detail: String| CurvesError::Format {
                path: path.clone(),
                detail: format!("line {}: {detail}", i + 1),
            };
            let count = |key: &str| {
                row[key].as_u64().ok_or_else(|| {
                    at(format!("a `{kind}` row whose `{key}` is {}, not a count", row[key]))
                })
            };
            let env_steps = count("env_steps")?;
            match kind {
                "eval_curve" => {
                    let rate = row["success_rate"].as_f64().filter(|r| (0.0..=1.0).contains(r));
                    let rate = rate.ok_or_else(|| {
                        at(format!(
                            "an `eval_curve` row whose `success_rate` is {}, not a rate",
                            row["success_rate"]
                        ))
                    })?;
                    run.evals.push((env_steps, rate));
                }
                "episode" => {
                    let (steps, operator) = (count("steps")?, count("intervention_steps")?);
                    run.episodes.push((env_steps, steps as u32, operator as u32));
                }
                _ => run.updates.push((env_steps, row)),
            }
        }
        Ok(run)
    }

    /// The largest env-step count in the run's rows.
    pub fn env_steps(&self) -> u64 {
        let last = |xs: &mut dyn Iterator<Item = u64>| xs.max().unwrap_or(0);
        last(&mut self.evals.iter().map(|e| e.0))
            .max(last(&mut self.episodes.iter().map(|e| e.0)))
            .max(last(&mut self.updates.iter().map(|u| u.0)))
    }

    /// `metric` over env steps (from, to]; `None` where the run has nothing there.
    pub fn value_in(&self, metric: Metric, from: u64, to: u64) -> Option<f64> {
        match metric {
            Metric::SuccessRate => self.evals.iter().take_while(|e| e.0 <= to).last().map(|e| e.1),
            Metric::InterventionRate => {
                let (steps, operator) = self
                    .episodes
                    .iter()
                    .filter(|e| e.0 > from && e.0 <= to)
                    .fold((0u64, 0u64), |(s, o), e| (s + u64::from(e.1), o + u64::from(e.2)));
                (steps > 0).then(|| operator as f64 / steps as f64)
            }
            Metric::Update(field) => {
                let values: Vec<f64> = self
                    .updates
                    .iter()
                    .filter(|u| u.0 > from && u.0 <= to)
                    .filter_map(|u| leaf(&u.1, field))
                    .collect();
                crate::report::stats::mean(&values)
            }
        }
    }
}

/// A row's number `field`: top level, or (rows written before the metrics were flattened)
/// in one of the update's parts.
fn leaf(row: &Value, field: &str) -> Option<f64> {
    let nested = ["critic", "actor", "temperature", "grasp"]
        .iter()
        .find_map(|part| row.get(part)?.get(field));
    row.get(field).or(nested).and_then(Value::as_f64).filter(|x| x.is_finite())
}

/// Runs that share everything but their seed.
#[derive(Debug, Clone)]
pub struct Configuration {
    pub label: String,
    pub runs: Vec<RunCurves>,
}

/// Reads every run and groups them by configuration (the run's `config.toml` without its
/// seed), in the order they first appear. Labels are the task and algorithm, with a number
/// where two configurations would share one.
pub fn configurations(dirs: &[PathBuf]) -> Result<Vec<Configuration>, CurvesError> {
    let mut groups: Vec<(String, String, Vec<RunCurves>)> = Vec::new();
    for dir in dirs {
        let path = dir.join("config.toml");
        let text = std::fs::read_to_string(&path)
            .map_err(|source| CurvesError::Io { path: path.clone(), cause: source })?;
        let config = Config::from_toml_str(&text, &path.display().to_string())
            .map_err(|e| CurvesError::Format { path: path.clone(), detail: e.to_string() })?;
        let mut table = toml::Table::try_from(&config).expect("Config always serialises");
        table.remove("seed");
        let key = table.to_string();
        let label = format!("{} {}", config.task, config.pact.algo);
        let run = RunCurves::read(dir)?;
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(group) => group.2.push(run),
            None => groups.push((key, label, vec![run])),
        }
    }
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let counts: BTreeMap<String, usize> = groups.iter().fold(BTreeMap::new(), |mut m, g| {
        *m.entry(g.1.clone()).or_default() += 1;
        m
    });
    Ok(groups
        .into_iter()
        .map(|(_, label, runs)| {
            let n = seen.entry(label.clone()).or_default();
            *n += 1;
            let label = if counts[&label] > 1 { format!("{label} (config {n})") } else { label };
            let seeds = runs.len();
            Configuration {
                label: format!("{label}, {seeds} {}", if seeds == 1 { "run" } else { "seeds" }),
                runs,
            }
        })
        .collect())
}

/// `metric` of a configuration in `BINS` even bins of [0, x_max]: the mean over its runs that
/// got that far, with a 95% bootstrap interval (a single run: the run itself).
pub fn banded(configuration: &Configuration, metric: Metric, x_max: u64) -> Vec<BandPoint> {
    binned_band(&configuration.runs, BINS, x_max, |r, from, to| {
        if r.env_steps() > from { r.value_in(metric, from, to) } else { None }
    })
}

/// Distinct colours, in order of configuration.
const PALETTE: [RGBColor; 8] = [
    RGBColor(200, 60, 40),
    RGBColor(40, 90, 170),
    RGBColor(60, 150, 70),
    RGBColor(230, 150, 30),
    RGBColor(130, 70, 160),
    RGBColor(20, 160, 170),
    RGBColor(120, 120, 120),
    RGBColor(180, 80, 140),
];

/// Draws every panel of [`PANELS`] for `configurations` into `path` (PNG).
pub fn plot(path: &Path, configurations: &[Configuration]) -> Result<(), CurvesError> {
    let x_max = configurations
        .iter()
        .flat_map(|c| c.runs.iter().map(RunCurves::env_steps))
        .max()
        .unwrap_or(0)
        .max(1);
    let band = if configurations.iter().any(|c| c.runs.len() > 1) {
        ", mean and 95% interval over seeds"
    } else {
        ""
    };
    draw(path, (1800, 900), &format!("learning curves over env steps{band}"), |root| {
        let areas = root.split_evenly((2, 4));
        for (area, (title, y_desc, metric)) in areas.iter().zip(PANELS) {
            let series: Vec<Series> = configurations
                .iter()
                .enumerate()
                .map(|(i, c)| Series {
                    label: c.label.clone(),
                    colour: PALETTE[i % PALETTE.len()],
                    points: banded(c, metric, x_max),
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            let y = match metric {
                Metric::SuccessRate | Metric::InterventionRate => (0.0, 1.0),
                Metric::Update(_) => y_range(&series),
            };
            // The legend where the lines and bands are not.
            panel(
                area,
                title,
                y_desc,
                (x_max as f64, y),
                &series,
                clearest_corner(&series, x_max as f64, y),
            )?;
        }
        Ok(())
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_run(dir: &Path, seed: u64, algo_toml: &str, rows: &[Value]) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(
            dir.join("config.toml"),
            format!("task = \"press\"\nseed = {seed}\n{algo_toml}"),
        )
        .unwrap();
        let text: String = rows.iter().map(|r| format!("{r}\n")).collect();
        std::fs::write(dir.join("metrics.jsonl"), text).unwrap();
    }

    fn rows(success: f64, q: f64) -> Vec<Value> {
        vec![
            serde_json::json!({"kind": "update", "env_steps": 50, "q_mean": q}),
            serde_json::json!({"kind": "episode", "env_steps": 100, "steps": 100, "intervention_steps": 25}),
            serde_json::json!({"kind": "eval_curve", "env_steps": 100, "success_rate": success}),
            // A row as written before the metrics were flattened reads the same.
            serde_json::json!({"kind": "update", "env_steps": 150, "critic": {"q_mean": q + 1.0}}),
            serde_json::json!({"kind": "episode", "env_steps": 200, "steps": 100, "intervention_steps": 75}),
        ]
    }

    #[test]
    fn seeds_of_one_config_are_one_curve_and_bins_hold_hand_computed_values() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
        write_run(&a, 0, "", &rows(0.5, 1.0));
        write_run(&b, 1, "", &rows(1.0, 3.0));
        write_run(&c, 0, "[pact]\nalgo = \"hil-serl\"\n", &rows(0.0, 0.0));
        let groups = configurations(&[a, b, c]).unwrap();
        assert_eq!(
            groups.iter().map(|g| (g.label.as_str(), g.runs.len())).collect::<Vec<_>>(),
            [("press pact, 2 seeds", 2), ("press hil-serl, 1 run", 1)]
        );
        let run = &groups[0].runs[0];
        assert_eq!(run.env_steps(), 200);
        // Bins of 5 env steps over [0, 200]: the update at 50 falls in (45, 50].
        assert_eq!(run.value_in(Metric::Update("q_mean"), 45, 50), Some(1.0));
        assert_eq!(run.value_in(Metric::Update("q_mean"), 0, 45), None);
        // 75 operator steps of 100 in the second episode; success holds from its evaluation.
        assert_eq!(run.value_in(Metric::InterventionRate, 100, 200), Some(0.75));
        assert_eq!(run.value_in(Metric::SuccessRate, 150, 200), Some(0.5));
        assert_eq!(run.value_in(Metric::SuccessRate, 0, 50), None);
        let q = banded(&groups[0], Metric::Update("q_mean"), 200);
        // The seeds' Q at env step 50 are 1 and 3: mean 2, its bootstrap band inside [1, 3].
        let at_50 = q.iter().find(|p| p.x == 50.0).unwrap();
        assert_eq!(at_50.mean, 2.0);
        assert!(at_50.low >= 1.0 && at_50.high <= 3.0 && at_50.low < at_50.high);
        let out = dir.path().join("curves.png");
        plot(&out, &groups).unwrap();
        assert!(std::fs::read(&out).unwrap().starts_with(b"\x89PNG"));
    }

    #[test]
    fn a_torn_last_line_is_skipped_and_a_bad_one_named() {
        let dir = tempfile::tempdir().unwrap();
        write_run(dir.path(), 0, "", &rows(0.5, 1.0));
        let path = dir.path().join("metrics.jsonl");
        let whole = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, format!("{whole}{{\"kind\":\"epi")).unwrap();
        assert_eq!(RunCurves::read(dir.path()).unwrap().episodes.len(), 2);
        std::fs::write(&path, format!("not json\n{whole}")).unwrap();
        let err = RunCurves::read(dir.path()).unwrap_err().to_string();
        assert!(err.contains("metrics.jsonl: line 1: not JSON"), "{err}");
        // Rows of the curves' kinds whose numbers are not numbers are named, never dropped.
        for (row, says) in [
            (r#"{"kind":"update","env_steps":-5}"#, "`update` row whose `env_steps` is -5"),
            (r#"{"kind":"episode","env_steps":"NaN","steps":3}"#, "`env_steps` is \"NaN\""),
            (r#"{"kind":"episode","env_steps":9,"steps":3}"#, "`intervention_steps` is null"),
            (r#"{"kind":"eval_curve","env_steps":9,"success_rate":1.5}"#, "`success_rate` is 1.5"),
        ] {
            std::fs::write(&path, format!("{whole}{row}\n")).unwrap();
            let err = RunCurves::read(dir.path()).unwrap_err().to_string();
            let line = whole.lines().count() + 1;
            assert!(err.contains(&format!("line {line}: ")) && err.contains(says), "{err}");
        }
        // Other kinds are not the curves' business.
        std::fs::write(&path, format!("{whole}{{\"kind\":\"later\",\"env_steps\":-1}}\n")).unwrap();
        assert!(RunCurves::read(dir.path()).is_ok());
    }
}
