//! `pact report --plan DIR` and `pact report --collect DIR`: a report's grid as data for an
//! existing scheduler, and the report built from whatever runs have finished.
//!
//! `--plan` writes under DIR, the grid's shared output (made absolute, so that every node of a
//! cluster reads the same paths):
//! - `plan.json`: the grid's settings, which `--collect` reads back;
//! - `plan.jsonl`: one line per run (task, algorithm, seed, sweep value, budget, run directory,
//!   log) with its exact `pact train` command, as arguments and as one shell line;
//! - `commands.txt`: those shell lines, for GNU parallel (`parallel -j N < commands.txt`) or any
//!   runner that takes one command per line;
//! - `slurm.sh`: a Slurm job array over `commands.txt`, one run per array task.
//!
//! Runs are independent; each writes only its own run directory and the log beside it. Every
//! command may start twice (a scheduler's requeue, a second submission): it keeps a finished
//! run, is refused by the run directory's lock while the run lives, resumes a run killed or
//! stopped half-way from its last periodic checkpoint, and starts one that had none over, its
//! remains moved aside ([`super::report::train_args`]).
//!
//! A local `pact report` writes the same files into its output before its first run
//! ([`write_beside_local_grid`]), so that `--collect` reads a grid running here as it reads one
//! on a cluster.
//!
//! `--collect` writes the report from the finished runs as a local `pact report` of the same
//! grid does (the same report, but for the wall-clock minutes each run took), names the runs
//! that are not finished (not started, running, failed), and writes `remaining.txt` (their
//! commands) and the `sbatch --array` line that resubmits only those.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use super::count;
use super::report::{Job, ReportSettings, collect as write_report, finished, planned};
use super::sweep::Sweep;
use crate::pact::Algo;
use crate::task::TaskName;
use crate::task::operator::OperatorProfile;
use crate::util::validate::repeated;
use crate::vision::ObservationMode;

pub const PLAN_FILE: &str = "plan.json";
pub const RUNS_FILE: &str = "plan.jsonl";
pub const COMMANDS_FILE: &str = "commands.txt";
pub const SLURM_FILE: &str = "slurm.sh";
pub const REMAINING_FILE: &str = "remaining.txt";
/// Where Slurm writes each array task's own output (the run's log is beside its directory).
const SLURM_LOG_DIR: &str = "slurm";

/// Larger than any plan's settings.
const MAX_PLAN_BYTES: u64 = 1 << 20;

/// The env steps per second a Slurm time limit plans for: a third of the slowest rate measured
/// on the 2-core development machine (a state grasping run, about 12 env steps/s; a default
/// pixel insertion run made about 33).
const PLANNED_ENV_STEPS_PER_S: f64 = 4.0;
/// Added to every run's time limit for what comes before its first env step: recording the
/// demonstrations, fitting the progress model and, with pixels, pretraining the encoder (about
/// 2 minutes of a default pixel insertion run).
const PLANNED_SETUP_MIN: u64 = 10;
/// Memory a Slurm array task asks for, by what the runs observe, well above the peak resident
/// size measured of a run on the development machine: state 68 MB (pick, 3,000 env steps; the
/// replay buffer's transitions are a few hundred bytes each), pixels 1.5 GB (insertion, 1,500
/// env steps, the encoder pretrained in the same process).
const PLANNED_MEM_STATE: &str = "1G";
const PLANNED_MEM_PIXELS: &str = "4G";

/// `plan.json`: the settings of the grid as given, which are all `--collect` needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Plan {
    /// The pact version that wrote the plan.
    pact_version: String,
    tasks: Vec<TaskName>,
    config: Option<PathBuf>,
    algos: Vec<Algo>,
    ablation_tasks: Vec<TaskName>,
    seeds: u64,
    steps: Option<u64>,
    quick: bool,
    observations: ObservationMode,
    operator: Option<OperatorProfile>,
    /// `KEY=V1,V2,...`, as `--sweep` takes it.
    sweep: Option<String>,
    /// How many runs the plan holds (`--collect` checks it against the grid it rebuilds).
    runs: usize,
}

impl Plan {
    fn of(settings: &ReportSettings, runs: usize) -> Self {
        Self {
            pact_version: env!("CARGO_PKG_VERSION").to_string(),
            tasks: settings.tasks.clone(),
            config: settings.config.clone(),
            algos: settings.algos.clone(),
            ablation_tasks: settings.ablation_tasks.clone(),
            seeds: settings.seeds,
            steps: settings.steps,
            quick: settings.quick,
            observations: settings.observations,
            operator: settings.operator,
            sweep: settings.sweep.as_ref().map(|s| format!("{}={}", s.key, s.values.join(","))),
            runs,
        }
    }

    /// The grid's settings with `out` as its output, checked as the command line checks them.
    fn settings(&self, out: &Path) -> anyhow::Result<ReportSettings> {
        if self.tasks.is_empty() || self.algos.is_empty() {
            bail!("names no task or no algorithm");
        }
        if let Some(task) = repeated(&self.tasks) {
            bail!("names the task {task} twice");
        }
        if let Some(algo) = repeated(&self.algos) {
            bail!("names the algorithm {} twice", algo.name());
        }
        if self.seeds == 0 || self.steps == Some(0) {
            bail!("its seeds and steps must be positive");
        }
        if self.operator == Some(OperatorProfile::Person) {
            bail!("names a person as the operator of an unattended grid");
        }
        Ok(ReportSettings {
            tasks: self.tasks.clone(),
            config: self.config.clone(),
            algos: self.algos.clone(),
            ablation_tasks: self.ablation_tasks.clone(),
            seeds: self.seeds,
            steps: self.steps,
            quick: self.quick,
            observations: self.observations,
            operator: self.operator,
            sweep: self.sweep.as_deref().map(Sweep::parse).transpose()?,
            jobs: 1,
            out: out.to_path_buf(),
        })
    }
}

/// One line of `plan.jsonl`.
#[derive(Debug, Serialize)]
struct PlannedRun<'a> {
    /// The run's line in `commands.txt` counted from 0: its Slurm array index.
    index: usize,
    task: TaskName,
    algo: Algo,
    seed: u64,
    /// In a sweep, the value of the swept key this run's grid has.
    sweep_value: Option<&'a str>,
    env_steps: u64,
    run_dir: &'a Path,
    log: PathBuf,
    argv: Vec<String>,
    /// `argv` as one POSIX shell line, its output sent to `log`.
    command: String,
}

/// `pact report --plan`: writes the plan of `settings`' grid under `settings.out`, and says how
/// to run it.
pub fn write(settings: &ReportSettings) -> anyhow::Result<()> {
    let (dir, runs) = write_files(settings)?;
    let shown = dir.display();
    println!("{} planned -> {shown}/{RUNS_FILE}", count(runs as u64, "run"));
    println!("  Slurm:        sbatch {shown}/{SLURM_FILE}");
    println!("  GNU parallel: parallel -j N < {shown}/{COMMANDS_FILE}");
    println!("then, as runs finish: pact report --collect {shown}");
    Ok(())
}

/// Before a local `pact report` runs its grid: the grid's plan beside its runs, so that
/// `--collect OUT` reports on the runs finished so far while the grid goes on (or moves the rest
/// to a scheduler). A plan that cannot be written (a path that is not UTF-8, a grid with no
/// runs) is a warning: the plan is for reading the grid, not for running it.
pub fn write_beside_local_grid(settings: &ReportSettings) {
    match write_files(settings) {
        Ok((dir, _)) => {
            println!("the report so far, while this runs: pact report --collect {}", dir.display())
        }
        Err(e) => eprintln!("warning: {e:#}: pact report --collect cannot read this grid"),
    }
}

/// Writes the plan files of `settings`' grid under `settings.out`: the plan's directory,
/// absolute, and how many runs it holds.
fn write_files(settings: &ReportSettings) -> anyhow::Result<(PathBuf, usize)> {
    let absolute = |path: &Path| {
        std::path::absolute(path).with_context(|| format!("cannot resolve {}", path.display()))
    };
    let settings = ReportSettings {
        out: absolute(&settings.out)?,
        config: settings.config.as_deref().map(absolute).transpose()?,
        ..settings.clone()
    };
    let dir = &settings.out;
    let exe = utf8(&super::report::executable()?)?;
    let (grids, grid_jobs) = planned(&settings)?;
    if grid_jobs.iter().all(Vec::is_empty) {
        bail!("the grid has no runs: the ablations and hil-serl-bc run on --ablation-tasks only");
    }
    let mut jsonl = String::new();
    let mut commands = String::new();
    let runs = grids.iter().zip(&grid_jobs).flat_map(|(g, jobs)| jobs.iter().map(move |j| (g, j)));
    for (index, (grid, job)) in runs.enumerate() {
        let parent = job.dir.parent().unwrap_or(dir);
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
        let mut argv = vec![exe.clone()];
        for arg in super::report::train_args(&grid.settings, job) {
            argv.push(utf8(Path::new(&arg))?);
        }
        let log = super::report::log_path(job);
        let command = format!("{} > {} 2>&1", shell_line(&argv), shell_quote(&utf8(&log)?));
        let run = PlannedRun {
            index,
            task: job.task,
            algo: job.algo,
            seed: job.seed,
            sweep_value: grid.value.as_deref(),
            env_steps: job.steps,
            run_dir: &job.dir,
            log,
            argv,
            command,
        };
        jsonl += &serde_json::to_string(&run).expect("a planned run serialises");
        jsonl.push('\n');
        commands += &run.command;
        commands.push('\n');
    }
    let runs = grid_jobs.iter().map(Vec::len).sum();
    let plan = Plan::of(&settings, runs);
    let longest = grid_jobs.iter().flatten().map(|j| j.steps).max().unwrap_or(0);
    std::fs::create_dir_all(dir.join(SLURM_LOG_DIR))
        .with_context(|| format!("cannot create {}", dir.join(SLURM_LOG_DIR).display()))?;
    let files = [
        (PLAN_FILE, serde_json::to_string_pretty(&plan).expect("a plan serialises") + "\n"),
        (RUNS_FILE, jsonl),
        (COMMANDS_FILE, commands),
        (SLURM_FILE, slurm_script(dir, runs, longest, settings.observations)?),
    ];
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    make_executable(&dir.join(SLURM_FILE))?;
    Ok((settings.out, runs))
}

/// `pact report --collect DIR`: the report of the plan in `dir` from its finished runs, and
/// what is left to run.
pub fn collect(dir: &Path) -> anyhow::Result<()> {
    let path = dir.join(PLAN_FILE);
    let text = crate::util::bounded::read_to_string(&path, MAX_PLAN_BYTES).with_context(|| {
        format!(
            "cannot read {}: make a plan with `pact report --plan {}`",
            path.display(),
            dir.display()
        )
    })?;
    let plan: Plan = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a plan pact report --plan wrote", path.display()))?;
    let settings = plan.settings(dir).with_context(|| format!("{}", path.display()))?;
    if plan.pact_version != env!("CARGO_PKG_VERSION") {
        eprintln!(
            "warning: {} was planned by pact {}, this is {}",
            path.display(),
            plan.pact_version,
            env!("CARGO_PKG_VERSION")
        );
    }
    let (grids, grid_jobs) = planned(&settings)?;
    let jobs: Vec<&Job> = grid_jobs.iter().flatten().collect();
    if jobs.len() != plan.runs {
        bail!(
            "{}: the plan holds {} but its settings make {}",
            path.display(),
            count(plan.runs as u64, "run"),
            jobs.len()
        );
    }
    let states: Vec<RunState> = jobs.iter().map(|j| RunState::of(&j.dir)).collect();
    let commands = read_commands(dir, jobs.len())?;
    let of = |state: RunState| -> Vec<usize> {
        states.iter().enumerate().filter(|(_, s)| **s == state).map(|(i, _)| i).collect()
    };
    let (done, running, failed, waiting) = (
        of(RunState::Finished),
        of(RunState::Running),
        of(RunState::Failed),
        of(RunState::NotStarted),
    );
    println!(
        "{}: {} finished, {} running, {} failed or stopped, {} not started",
        count(jobs.len() as u64, "run"),
        done.len(),
        running.len(),
        failed.len(),
        waiting.len()
    );
    let name =
        |i: usize| jobs[i].dir.strip_prefix(dir).unwrap_or(&jobs[i].dir).display().to_string();
    for &i in &failed {
        println!(
            "  failed or stopped: {} (line {} of {COMMANDS_FILE}); its log: {}",
            name(i),
            i + 1,
            super::report::log_path(jobs[i]).display()
        );
    }
    let mut remaining: Vec<usize> = failed.iter().chain(&waiting).copied().collect();
    remaining.sort_unstable();
    let remaining_path = dir.join(REMAINING_FILE);
    if remaining.is_empty() {
        match std::fs::remove_file(&remaining_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e)
                    .with_context(|| format!("cannot remove {}", remaining_path.display()));
            }
            _ => {}
        }
    } else {
        let text: String = remaining.iter().map(|&i| format!("{}\n", commands[i])).collect();
        std::fs::write(&remaining_path, text)
            .with_context(|| format!("cannot write {}", remaining_path.display()))?;
        println!(
            "resubmit only the {}: sbatch --array={} {}, or parallel -j N < {}",
            count(remaining.len() as u64, "run"),
            array_ranges(&remaining),
            dir.join(SLURM_FILE).display(),
            remaining_path.display()
        );
    }
    if done.is_empty() {
        bail!("no run of the plan in {} has finished yet: nothing to report", dir.display());
    }
    write_report(&settings, &grids, &grid_jobs)
}

/// Where a planned run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RunState {
    /// It ended by itself, with its final evaluation.
    Finished,
    /// A live process holds its directory.
    Running,
    /// It started and ended without finishing: it failed, was stopped, or is a start that a
    /// crash left behind.
    Failed,
    NotStarted,
}

impl RunState {
    fn of(dir: &Path) -> Self {
        if finished(dir) {
            Self::Finished
        } else if crate::training::run_dir::in_use(dir) {
            Self::Running
        } else if dir.exists() {
            Self::Failed
        } else {
            Self::NotStarted
        }
    }
}

/// The plan's command lines, one per run.
fn read_commands(dir: &Path, runs: usize) -> anyhow::Result<Vec<String>> {
    let path = dir.join(COMMANDS_FILE);
    let text = crate::util::bounded::read_to_string(&path, MAX_PLAN_BYTES.saturating_mul(64))
        .with_context(|| format!("cannot read {}", path.display()))?;
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.len() != runs {
        bail!(
            "{} holds {} but the plan {}: plan the grid again",
            path.display(),
            count(lines.len() as u64, "line"),
            count(runs as u64, "run")
        );
    }
    Ok(lines)
}

/// The Slurm job array over `commands.txt`: one `pact train` process on one core per array
/// task, the limits those of the plan's longest run.
fn slurm_script(
    dir: &Path,
    runs: usize,
    longest_env_steps: u64,
    observations: ObservationMode,
) -> anyhow::Result<String> {
    let minutes = PLANNED_SETUP_MIN
        + (longest_env_steps as f64 / PLANNED_ENV_STEPS_PER_S / 60.0).ceil() as u64;
    let memory = match observations {
        ObservationMode::State => PLANNED_MEM_STATE,
        ObservationMode::Pixels => PLANNED_MEM_PIXELS,
    };
    let dir_text = utf8(dir)?;
    let commands = shell_quote(&format!("{dir_text}/{COMMANDS_FILE}"));
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# A pact report grid as a Slurm job array: array task I runs line I + 1 of {COMMANDS_FILE}"
    );
    let _ =
        writeln!(s, "# (one `pact train` process on one core; its log beside its run directory).");
    let _ = writeln!(s, "#   every run:       sbatch {dir_text}/{SLURM_FILE}");
    let _ = writeln!(
        s,
        "#   some runs only:  sbatch --array=3,7-9 {dir_text}/{SLURM_FILE}  (pact report --collect says which)"
    );
    let _ = writeln!(s, "#   then:            pact report --collect {dir_text}");
    let _ = writeln!(
        s,
        "# The time limit plans {PLANNED_ENV_STEPS_PER_S} env steps/s for the longest run ({longest_env_steps} env steps) plus {PLANNED_SETUP_MIN} minutes;"
    );
    let _ = writeln!(
        s,
        "# raise it on slower nodes. A task started twice keeps a finished run and is refused while its run lives."
    );
    let _ = writeln!(s, "#SBATCH --job-name=pact-report");
    let _ = writeln!(s, "#SBATCH --array=0-{}", runs.saturating_sub(1));
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "#SBATCH --mem={memory}");
    let _ = writeln!(s, "#SBATCH --time={}:{:02}:00", minutes / 60, minutes % 60);
    let _ = writeln!(s, "#SBATCH --output={dir_text}/{SLURM_LOG_DIR}/%A_%a.out");
    let _ = writeln!(s, "set -euo pipefail");
    let _ = writeln!(s, "line=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {commands})");
    let _ = writeln!(
        s,
        "if [ -z \"$line\" ]; then echo \"{COMMANDS_FILE} has no run $SLURM_ARRAY_TASK_ID\" >&2; exit 2; fi"
    );
    let _ = writeln!(s, "eval \"$line\"");
    Ok(s)
}

fn make_executable(path: &Path) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .with_context(|| format!("cannot make {} executable", path.display()))
}

/// A path as text: a plan's commands are shell lines, so they hold UTF-8 paths only.
fn utf8(path: &Path) -> anyhow::Result<String> {
    path.to_str().map(str::to_string).with_context(|| {
        format!("{} is not UTF-8: a plan's commands need UTF-8 paths", path.display())
    })
}

/// `word` as one POSIX shell word: as it is where it is made of characters no shell treats
/// specially, else in single quotes (a quote inside as `'\''`).
fn shell_quote(word: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c);
    if !word.is_empty() && word.chars().all(plain) {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

fn shell_line(argv: &[String]) -> String {
    argv.iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
}

/// Array indices as `sbatch --array` takes them: sorted, runs of consecutive ones as ranges
/// (`0-3,7,9-10`).
fn array_ranges(sorted: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        while i + 1 < sorted.len() && sorted[i + 1] == sorted[i] + 1 {
            i += 1;
        }
        parts.push(if sorted[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", sorted[i])
        });
        i += 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_words_are_quoted_only_where_a_shell_would_read_them() {
        assert_eq!(shell_quote("/runs/report/press/pact-seed0"), "/runs/report/press/pact-seed0");
        assert_eq!(
            shell_quote("runs/operator.watcher.notice_delay_s=0.3"),
            "runs/operator.watcher.notice_delay_s=0.3"
        );
        assert_eq!(shell_quote("my runs"), "'my runs'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
        assert_eq!(shell_quote(""), "''");
        // What a shell reads back is the word itself.
        let words = ["plain", "with space", "it's", "a;b", "$(x)", "*", ""];
        let line = words.map(shell_quote).join(" ");
        let out = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("for w in {line}; do printf '%s\\n' \"$w\"; done"))
            .output()
            .unwrap();
        assert_eq!(
            String::from_utf8(out.stdout).unwrap(),
            words.map(|w| format!("{w}\n")).concat()
        );
    }

    #[test]
    fn array_indices_are_written_as_ranges() {
        assert_eq!(array_ranges(&[]), "");
        assert_eq!(array_ranges(&[4]), "4");
        assert_eq!(array_ranges(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
        assert_eq!(array_ranges(&[1, 3, 5]), "1,3,5");
    }

    fn plan() -> Plan {
        Plan {
            pact_version: "0".into(),
            tasks: vec![TaskName::Press, TaskName::Insertion],
            config: None,
            algos: vec![Algo::Pact, Algo::HilSerl],
            ablation_tasks: vec![TaskName::Insertion],
            seeds: 2,
            steps: Some(60),
            quick: true,
            observations: ObservationMode::State,
            operator: Some(OperatorProfile::Watcher),
            sweep: Some("operator.watcher.notice_delay_s=0.3,1".into()),
            runs: 16,
        }
    }

    #[test]
    fn a_plan_reads_back_as_the_settings_it_was_made_of() {
        let settings = plan().settings(Path::new("/grid")).unwrap();
        let text = serde_json::to_string(&Plan::of(&settings, 16)).unwrap();
        let back: Plan = serde_json::from_str(&text).unwrap();
        assert_eq!(Plan { pact_version: "0".into(), ..back }, plan());
        assert_eq!(settings.out, Path::new("/grid"));
        assert_eq!(settings.sweep.unwrap().values, ["0.3", "1"]);
    }

    #[test]
    fn a_plan_file_is_checked_as_the_command_line_is() {
        let bad = |p: Plan| p.settings(Path::new("/grid")).unwrap_err().to_string();
        assert!(bad(Plan { seeds: 0, ..plan() }).contains("positive"));
        assert!(bad(Plan { steps: Some(0), ..plan() }).contains("positive"));
        assert!(bad(Plan { tasks: vec![], ..plan() }).contains("no task"));
        assert!(bad(Plan { algos: vec![Algo::Pact, Algo::Pact], ..plan() }).contains("pact twice"));
        assert!(
            bad(Plan { tasks: vec![TaskName::Press, TaskName::Press], ..plan() })
                .contains("press twice")
        );
        assert!(bad(Plan { operator: Some(OperatorProfile::Person), ..plan() }).contains("person"));
        assert!(bad(Plan { sweep: Some("nokey".into()), ..plan() }).contains("KEY=V1"));
        // Unknown fields and names are refused by the reader.
        let text = serde_json::to_string(&plan()).unwrap();
        let extra = text.replacen('{', "{\"shell\":\"rm -rf /\",", 1);
        assert!(serde_json::from_str::<Plan>(&extra).unwrap_err().to_string().contains("shell"));
        let task = text.replace("\"press\"", "\"juggling\"");
        assert!(serde_json::from_str::<Plan>(&task).is_err());
    }

    #[test]
    fn the_slurm_script_runs_one_line_per_array_task_within_the_longest_runs_limits() {
        let script = slurm_script(Path::new("/grid"), 26, 60_000, ObservationMode::Pixels).unwrap();
        assert!(script.starts_with("#!/bin/bash\n"));
        assert!(script.contains("#SBATCH --array=0-25\n"));
        assert!(script.contains("#SBATCH --cpus-per-task=1\n"));
        assert!(script.contains(&format!("#SBATCH --mem={PLANNED_MEM_PIXELS}\n")));
        // 60,000 env steps at 4/s is 250 minutes, plus 10 for the setup.
        assert!(script.contains("#SBATCH --time=4:20:00\n"), "{script}");
        assert!(script.contains("sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" /grid/commands.txt"));
        // Every #SBATCH line comes before the first command, where sbatch still reads them.
        let first_command = script.find("\nset -euo").unwrap();
        assert!(script.rfind("#SBATCH").unwrap() < first_command);
        let quick = slurm_script(Path::new("/g"), 1, 300, ObservationMode::State).unwrap();
        assert!(quick.contains("#SBATCH --array=0-0\n") && quick.contains("--time=0:12:00"));
    }
}
