//! `pact report`: the grid of training runs behind the paper's experiments, run (or reused)
//! and turned into `report.md`, `results.json` and figures ([`crate::report`]).
//!
//! Each (task, algorithm, seed) triple is one `pact train --runtime sync` process
//! (reproducible from its seed; one core each) writing `OUT/<task>/<algo>-seed<S>/`: here
//! `--jobs` child processes at a time, or through a scheduler from the plan `--plan` writes
//! ([`super::plan`]). A run whose directory already holds the `report.json` of a run that ended
//! by itself (with its final evaluation) is not run again, and one killed or stopped half-way
//! goes on from its last periodic checkpoint, so an interrupted report continues where it
//! stopped, and a grid can be run in parts. The ablations (C1, C2) and the imitation control
//! (hil-serl-bc) run on the ablation tasks only (Table 4: insertion).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, bail};

use super::sweep::{Sweep, side_by_side};
use super::{Interrupted, count};
use crate::pact::Algo;
use crate::report::TaskRuns;
use crate::report::runs::Run;
use crate::task::TaskName;
use crate::task::operator::OperatorProfile;
use crate::vision::ObservationMode;

#[derive(Debug, Clone)]
pub struct ReportSettings {
    pub tasks: Vec<crate::task::TaskName>,
    /// Config file every run starts from (passed on to `pact train`).
    pub config: Option<PathBuf>,
    pub algos: Vec<crate::pact::Algo>,
    /// Where the ablations (C1, C2) run; the other algorithms run on every task.
    pub ablation_tasks: Vec<crate::task::TaskName>,
    /// Seeds 0..seeds per (task, algorithm).
    pub seeds: u64,
    /// Env steps per run for every task; `None`: the report's budget per task.
    pub steps: Option<u64>,
    /// The small grid.
    pub quick: bool,
    pub observations: crate::vision::ObservationMode,
    /// Overrides every run's operator profile.
    pub operator: Option<crate::task::operator::OperatorProfile>,
    /// One grid per value of a config key (`--sweep`).
    pub sweep: Option<Sweep>,
    pub jobs: usize,
    pub out: PathBuf,
}

/// Env steps per run of the full report, per task. The default grid (PACT and HIL-SERL on five
/// tasks, C1, C2 and hil-serl-bc on insertion, 10 seeds: 130 runs) takes about 11 hours of a
/// 2-core machine at two sync runs at a time, one core each (measured in the committed grid: a
/// press or insertion run about 2 minutes, a grasping run about 20, about 12 env steps/s; the
/// learner's update is most of it). That is about twice the six hours the report was asked
/// to fit: the grasping tasks get most of it, as their learning takes longest, and at half
/// their budget neither arm learned enough on them to compare. HIL-SERL does not converge on
/// them even at 20,000 (0% on pick in the tasks measurements), so their learning curves and
/// areas carry the comparison more than their final figures. The grid runs resumably in parts
/// (`--tasks`, `--algos`, `--seeds`).
pub const FULL_BUDGETS: [(TaskName, u64); 5] = [
    (TaskName::Press, 4_000),
    (TaskName::Insertion, 6_000),
    (TaskName::Pick, 15_000),
    (TaskName::PickPlace, 15_000),
    (TaskName::Assembly, 15_000),
];
/// `--quick`: a grid that shows every table and figure in minutes, too short to learn much:
/// 2 seeds (the fewest a paired interval takes) at 300 env steps, with [`QUICK_CONFIG`]'s
/// shorter evaluations and inputs, so that a fresh clone's release build (10.5 minutes on the
/// 2-core machine) and the quick report fit in 15 minutes together. Measured there at 500
/// steps with 10 final and 3 periodic evaluation episodes: 5.7 minutes, the grasping tasks'
/// runs 30-45 s each, most of it their learner updates.
pub const QUICK_BUDGET: u64 = 300;
pub const QUICK_SEEDS: u64 = 2;
/// What `--quick` layers over each task's config (without `--config`): shorter evaluations,
/// half the demonstrations and a shorter progress-model fit.
const QUICK_CONFIG: &str = "# pact report --quick: shorter evaluations and inputs than a real run's.\n\
[training]\nfinal_eval_episodes = 5\neval_episodes = 2\neval_interval_env_steps = 150\ndemo_episodes = 10\n\
[pact.progress]\ntrain_steps = 500\n";

/// The env steps each run of `task` gets.
pub fn budget(settings: &ReportSettings, task: TaskName) -> u64 {
    settings.steps.unwrap_or_else(|| {
        if settings.quick {
            QUICK_BUDGET
        } else {
            FULL_BUDGETS.iter().find(|(t, _)| *t == task).map_or(FULL_BUDGETS[1].1, |(_, b)| *b)
        }
    })
}

/// One run of a grid.
pub(super) struct Job {
    pub task: TaskName,
    pub algo: Algo,
    pub seed: u64,
    pub steps: u64,
    pub dir: PathBuf,
    /// The config file the run starts from.
    pub config: Option<PathBuf>,
}

/// A run that ended by itself: its `report.json` holds a final evaluation. One stopped early
/// (Ctrl-C or SIGTERM write the report too, without one) or killed is not finished: it is run
/// again ([`train_args`]).
pub(super) fn finished(dir: &Path) -> bool {
    crate::training::TrainReport::read_finished(dir).is_some()
}

/// The grid: every algorithm on every task, except the ablations, which run on the ablation
/// tasks only.
fn jobs(settings: &ReportSettings) -> Vec<Job> {
    let mut jobs = Vec::new();
    for &task in &settings.tasks {
        for &algo in &settings.algos {
            let ablation =
                matches!(algo, Algo::PactNoCorrection | Algo::PactNoPreference | Algo::HilSerlBc);
            if ablation && !settings.ablation_tasks.contains(&task) {
                continue;
            }
            for seed in 0..settings.seeds {
                let dir =
                    settings.out.join(task.as_str()).join(format!("{}-seed{seed}", algo.name()));
                jobs.push(Job {
                    task,
                    algo,
                    seed,
                    steps: budget(settings, task),
                    dir,
                    config: settings.config.clone(),
                });
            }
        }
    }
    jobs
}

/// The grids of a report and each grid's runs, its config overlays written under `OUT`.
pub(super) fn planned(settings: &ReportSettings) -> anyhow::Result<(Vec<Grid>, Vec<Vec<Job>>)> {
    std::fs::create_dir_all(&settings.out)
        .with_context(|| format!("cannot create {}", settings.out.display()))?;
    let grids = grids(settings)?;
    let grid_jobs = grids.iter().map(|g| jobs(&g.settings)).collect();
    Ok((grids, grid_jobs))
}

/// The pact executable the runs are started with: this one.
pub(super) fn executable() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("cannot find the pact executable to run the trainings")
}

pub fn run(settings: &ReportSettings) -> anyhow::Result<()> {
    let exe = executable()?;
    let (grids, grid_jobs) = planned(settings)?;
    let jobs: Vec<&Job> = grid_jobs.iter().flatten().collect();
    let stop = crate::util::interrupt::flag();
    let mut pending: Vec<&Job> = jobs.iter().copied().filter(|j| !finished(&j.dir)).collect();
    pending.reverse();
    println!(
        "{} ({} already finished), {} at a time -> {}",
        count(jobs.len() as u64, "run"),
        jobs.len() - pending.len(),
        settings.jobs,
        settings.out.display()
    );
    let started = std::time::Instant::now();
    let mut running: Vec<(&Job, Child)> = Vec::new();
    let mut failed = Vec::new();
    while !pending.is_empty() || !running.is_empty() {
        while running.len() < settings.jobs && !stop.load(Ordering::SeqCst) {
            let Some(job) = pending.pop() else { break };
            running.push((job, spawn(&exe, settings, job)?));
            println!(
                "started {} {} seed {} ({} env steps)",
                job.task, job.algo, job.seed, job.steps
            );
        }
        std::thread::sleep(Duration::from_millis(500));
        let mut still = Vec::new();
        for (job, mut child) in running {
            match child.try_wait()? {
                Some(status) if status.success() && finished(&job.dir) => {
                    println!(
                        "finished {} {} seed {} ({:.1} min into the report)",
                        job.task,
                        job.algo,
                        job.seed,
                        started.elapsed().as_secs_f64() / 60.0
                    )
                }
                Some(status) => {
                    if !stop.load(Ordering::SeqCst) {
                        eprintln!(
                            "{} {} seed {} failed ({status}); see {}",
                            job.task,
                            job.algo,
                            job.seed,
                            log_path(job).display()
                        );
                    }
                    failed.push(format!("{}/{}-seed{}", job.task, job.algo, job.seed));
                }
                None => still.push((job, child)),
            }
        }
        running = still;
        if stop.load(Ordering::SeqCst) && running.is_empty() {
            return Err(Interrupted {
                saved: "finished runs are kept; run the same command to continue".into(),
            }
            .into());
        }
    }
    collect(settings, &grids, &grid_jobs)?;
    if !failed.is_empty() {
        bail!("{} failed: {}", count(failed.len() as u64, "run"), failed.join(", "));
    }
    Ok(())
}

/// `report.md`, `results.json` and the figures of every grid from its finished runs (with a
/// sweep, each value's and the side-by-side report).
pub(super) fn collect(
    settings: &ReportSettings,
    grids: &[Grid],
    grid_jobs: &[Vec<Job>],
) -> anyhow::Result<()> {
    // The command that regenerates the report is the one given, not its quick overlay.
    let regenerate = command(settings);
    let mut swept = Vec::new();
    for (Grid { settings: grid, value }, jobs) in grids.iter().zip(grid_jobs) {
        let mut tasks = Vec::new();
        for &task in &grid.tasks {
            let runs = jobs
                .iter()
                .filter(|j| j.task == task && finished(&j.dir))
                .map(|j| Run::read(&j.dir, j.algo, j.seed))
                .collect::<Result<Vec<_>, _>>()?;
            tasks.push(TaskRuns { task, budget: budget(grid, task), runs });
        }
        let command = match (value, &settings.sweep) {
            (Some(v), Some(sweep)) => format!("{regenerate}` (its grid at {} = {v})`", sweep.key),
            _ => regenerate.clone(),
        };
        let results = crate::report::write(&grid.out, &tasks, &grid.algos, &command, &notes(grid))?;
        match value {
            Some(v) => swept.push((v.clone(), results)),
            None => print_claims(&results, &grid.out),
        }
    }
    if let Some(sweep) = &settings.sweep {
        let md = side_by_side(sweep, &swept, &regenerate);
        let path = settings.out.join("report.md");
        std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))?;
        for (v, results) in &swept {
            println!("\n{} = {v}:", sweep.key);
            print_claims(results, &sweep.dir(&settings.out, v));
        }
        println!("side by side -> {}", path.display());
    }
    Ok(())
}

/// The claims as a table on the terminal, and where the report went.
fn print_claims(results: &crate::report::Results, out: &Path) {
    println!("\n| table | task | claim | verdict | estimate |\n|---|---|---|---|---|");
    for c in &results.claims {
        println!(
            "| {} | {} | {} | {} | {} |",
            c.table,
            c.task,
            c.claim,
            c.verdict.as_str(),
            c.evidence
        );
    }
    println!("-> {}", out.join("report.md").display());
}

/// One grid of a report: its settings, and in a sweep the value it runs at.
pub(super) struct Grid {
    pub settings: ReportSettings,
    pub value: Option<String>,
}

/// The grids to run: the one of `settings` (its quick overlay resolved), or with a sweep one per
/// value, each in its own directory with its own config overlay, checked against every task's
/// config before anything runs.
fn grids(settings: &ReportSettings) -> anyhow::Result<Vec<Grid>> {
    let Some(sweep) = &settings.sweep else {
        return Ok(vec![Grid { settings: quick_config(settings)?, value: None }]);
    };
    let base = match &settings.config {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?,
        None if settings.quick => QUICK_CONFIG.to_string(),
        None => String::new(),
    };
    let mut grids = Vec::new();
    for value in &sweep.values {
        let out = sweep.dir(&settings.out, value);
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join("sweep.toml");
        std::fs::write(&path, sweep.overlay(&base, value)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        for &task in &settings.tasks {
            crate::config::Config::from_file(&path, Some(task))
                .with_context(|| format!("--sweep {} = {value} for {task}", sweep.key))?;
        }
        grids.push(Grid {
            settings: ReportSettings { config: Some(path), out, sweep: None, ..settings.clone() },
            value: Some(value.clone()),
        });
    }
    Ok(grids)
}

/// With `--quick` and no `--config`: the settings with `OUT/quick.toml` as every run's config.
fn quick_config(settings: &ReportSettings) -> anyhow::Result<ReportSettings> {
    if !settings.quick || settings.config.is_some() {
        return Ok(settings.clone());
    }
    let path = settings.out.join("quick.toml");
    std::fs::write(&path, QUICK_CONFIG)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(ReportSettings { config: Some(path), ..settings.clone() })
}

/// The command line that regenerates this report.
fn command(settings: &ReportSettings) -> String {
    let names = |tasks: &[TaskName]| tasks.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(",");
    let mut command = format!(
        "pact report --tasks {} --algos {} --ablation-tasks {} --seeds {}",
        names(&settings.tasks),
        settings.algos.iter().map(|a| a.name()).collect::<Vec<_>>().join(","),
        names(&settings.ablation_tasks),
        settings.seeds
    );
    if settings.quick {
        command += " --quick";
    }
    if let Some(steps) = settings.steps {
        command += &format!(" --steps {steps}");
    }
    if settings.observations == ObservationMode::Pixels {
        command += " --obs pixels";
    }
    if let Some(profile) = settings.operator {
        command += &format!(" --operator {}", operator_name(profile));
    }
    if let Some(config) = &settings.config {
        command += &format!(" --config {}", config.display());
    }
    if let Some(sweep) = &settings.sweep {
        command += &format!(" --sweep {}={}", sweep.key, sweep.values.join(","));
    }
    command + &format!(" --out {}", settings.out.display())
}

fn notes(settings: &ReportSettings) -> String {
    let budgets: Vec<String> =
        settings.tasks.iter().map(|&t| format!("{t} {}", budget(settings, t))).collect();
    let quick = if settings.quick { quick_note() } else { String::new() };
    format!(
        "Grid: {} ({}) per arm; env steps per run: {}; observations: {}; operator: {}; every run `pact train --runtime sync`, one process on one core. The ablations (C1: pact-no-correction, C2: pact-no-preference) and the imitation control (hil-serl-bc: HIL-SERL plus behaviour cloning of the operator at takeover states) run on {} only.{}",
        count(settings.seeds, "seed"),
        if settings.seeds == 1 { "0".to_string() } else { format!("0-{}", settings.seeds - 1) },
        budgets.join(", "),
        match settings.observations {
            ObservationMode::State => "privileged state",
            ObservationMode::Pixels => "camera frames and proprioception",
        },
        match settings.operator {
            None | Some(OperatorProfile::Expert) =>
                "the simulated expert (the task expert's corrections, every deviation caught after the reaction delay)",
            Some(OperatorProfile::HumanLike) =>
                "the simulated human-like operator (variable and missed reactions, needless takeovers, noisy partly misdirected corrections, early handbacks)",
            Some(OperatorProfile::Watcher) =>
                "the simulated watcher (deviations noticed only from the executed motion, after a notice delay and a reaction time; the human-like operator's corrections)",
            // The command line refuses a person for a grid; a config could still name one.
            Some(OperatorProfile::Person) => "a person",
        },
        settings.ablation_tasks.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(", "),
        quick
    )
}

/// What the quick grid's overlay shortens, read from [`QUICK_CONFIG`] itself.
fn quick_note() -> String {
    let quick = crate::config::Config::from_toml_str(QUICK_CONFIG, "report --quick's overlay")
        .expect("the quick overlay is a valid config");
    let t = &quick.training;
    format!(
        " A quick grid: too short for anything to learn, and its evaluations and inputs shorter (final {} held-out episodes, periodic {} every {} env steps, {}, a {}-step progress-model fit) unless --config set them; it shows the report's form, not results.",
        t.final_eval_episodes,
        t.eval_episodes,
        t.eval_interval_env_steps,
        count(t.demo_episodes as u64, "demonstration"),
        quick.pact.progress.train_steps
    )
}

fn operator_name(profile: OperatorProfile) -> &'static str {
    match profile {
        OperatorProfile::Expert => "expert",
        OperatorProfile::HumanLike => "human-like",
        OperatorProfile::Watcher => "watcher",
        OperatorProfile::Person => "person",
    }
}

/// A run's log, beside its directory (inside, it would count as a run already there).
pub(super) fn log_path(job: &Job) -> PathBuf {
    job.dir.with_extension("log")
}

/// The `pact train` arguments of `job`, the same wherever it runs. Started again, it keeps a
/// finished run (`--skip-if-finished`), is refused while the run lives (the run directory's
/// lock), resumes a killed or stopped run from its last periodic checkpoint, from where it goes
/// on as the uninterrupted run (`--resume-if-exact`), and otherwise (a run stopped before its
/// first one, or of another config) starts a half-finished run over: `--force` moves it
/// aside, whole.
pub(super) fn train_args(settings: &ReportSettings, job: &Job) -> Vec<OsString> {
    let mut args: Vec<OsString> = [
        "train",
        "--task",
        job.task.as_str(),
        "--algo",
        job.algo.name(),
        "--runtime",
        "sync",
        "--seed",
        &job.seed.to_string(),
        "--steps",
        &job.steps.to_string(),
    ]
    .into_iter()
    .map(OsString::from)
    .collect();
    args.extend(["--run-dir".into(), job.dir.clone().into_os_string()]);
    if settings.observations == ObservationMode::Pixels {
        args.extend(["--obs".into(), "pixels".into()]);
    }
    if let Some(profile) = settings.operator {
        args.extend(["--operator".into(), operator_name(profile).into()]);
    }
    if let Some(config) = &job.config {
        args.extend(["--config".into(), config.clone().into_os_string()]);
    }
    args.extend(["--force".into(), "--skip-if-finished".into(), "--resume-if-exact".into()]);
    args
}

fn spawn(exe: &Path, settings: &ReportSettings, job: &Job) -> anyhow::Result<Child> {
    let parent = job.dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let log_path = log_path(job);
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut command = Command::new(exe);
    command.args(train_args(settings, job));
    command.stdout(log.try_clone()?).stderr(log).stdin(Stdio::null());
    command.spawn().with_context(|| format!("cannot start {}", exe.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> ReportSettings {
        ReportSettings {
            tasks: vec![TaskName::Press, TaskName::Insertion],
            config: None,
            algos: Algo::ALL.to_vec(),
            ablation_tasks: vec![TaskName::Insertion],
            seeds: 3,
            steps: None,
            quick: false,
            observations: ObservationMode::State,
            operator: None,
            sweep: None,
            jobs: 2,
            out: "out".into(),
        }
    }

    #[test]
    fn ablations_run_on_their_tasks_only_and_budgets_follow_the_mode() {
        let s = settings();
        let grid = jobs(&s);
        // press: pact and hil-serl; insertion: all five; 3 seeds each.
        assert_eq!(grid.len(), (2 + 5) * 3);
        assert!(
            grid.iter()
                .filter(|j| j.task == TaskName::Press)
                .all(|j| matches!(j.algo, Algo::Pact | Algo::HilSerl))
        );
        assert_eq!(grid[0].dir, Path::new("out/press/pact-seed0"));
        assert_eq!(budget(&s, TaskName::Insertion), 6_000);
        assert_eq!(
            budget(&ReportSettings { quick: true, ..settings() }, TaskName::Pick),
            QUICK_BUDGET
        );
        assert_eq!(
            budget(&ReportSettings { quick: true, steps: Some(99), ..settings() }, TaskName::Pick),
            99
        );
        // --quick shortens the evaluations through a config of its own, unless one is given.
        let dir = tempfile::tempdir().unwrap();
        let quick = quick_config(&ReportSettings {
            quick: true,
            out: dir.path().to_path_buf(),
            ..settings()
        })
        .unwrap();
        let overlay =
            crate::config::Config::from_file(quick.config.as_ref().unwrap(), Some(TaskName::Pick))
                .unwrap();
        let t = &overlay.training;
        assert_eq!(
            (t.final_eval_episodes, t.eval_episodes, t.eval_interval_env_steps, t.demo_episodes),
            (5, 2, 150, 10)
        );
        assert_eq!(overlay.pact.progress.train_steps, 500);
        assert!(quick_note().contains("(final 5 held-out episodes, periodic 2 every 150 env steps, 10 demonstrations, a 500-step progress-model fit)"), "{}", quick_note());
        let quick_given =
            ReportSettings { quick: true, out: dir.path().to_path_buf(), ..settings() };
        assert!(!command(&quick_given).contains("--config"), "the overlay is --quick's own");
        // A config of the user's own is passed on and printed, whatever its name.
        let own = ReportSettings { quick: true, config: Some("quick.toml".into()), ..settings() };
        assert!(command(&own).contains("--config quick.toml"));
        let given = ReportSettings { quick: true, config: Some("mine.toml".into()), ..settings() };
        assert_eq!(quick_config(&given).unwrap().config, Some("mine.toml".into()));
        assert!(command(&s).starts_with("pact report --tasks press,insertion --algos pact,hil-serl,pact-no-correction,pact-no-preference,hil-serl-bc --ablation-tasks insertion --seeds 3"));
    }
}
