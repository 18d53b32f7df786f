//! The training loop end to end on a tiny budget: reproducibility, resume, the CLI, Ctrl-C.

use std::path::Path;
use std::process::Command;

use pact::config::Config;
use pact::env::Env;
use pact::env::action::AGENT_ACTION_DIM;
use pact::nn::device;
use pact::training::checkpoint;
use pact::training::learner::Learner;
use pact::training::{Quiet, RuntimeMode, TrainSettings, train};
use pact::world::sim::SimEnv;

#[path = "common/params.rs"]
mod params;

#[path = "common/binary.rs"]
mod binary;
use binary::{pact, text};

/// Small networks and budgets: seconds, not minutes.
const TINY: &str = r#"
[sac]
hidden_dims = [16, 16]
batch_size = 16

[training]
max_env_steps = 120
training_starts = 30
demo_episodes = 2
final_eval_episodes = 2
param_sync_interval = 10
checkpoint_interval_env_steps = 100000
eval_interval_env_steps = 60
eval_episodes = 2

[pact.progress]
train_steps = 100
"#;

fn tiny() -> Config {
    Config::from_toml_str(TINY, "tiny").unwrap()
}

fn settings(run_dir: &Path, config: Config, mode: RuntimeMode) -> TrainSettings {
    TrainSettings {
        config,
        run_dir: run_dir.to_path_buf(),
        demos: None,
        resume: None,
        replace_existing: false,
        progress_model: None,
        mode,
        device: device::cpu(),
    }
}

fn checkpoint_actor(dir: &Path, config: &Config) -> (Vec<f32>, checkpoint::CheckpointState) {
    let (env, _) = SimEnv::with_expert(config).unwrap();
    let mut learner =
        Learner::new(config, env.spec().state_dim(), AGENT_ACTION_DIM, &[], &device::cpu())
            .unwrap();
    let state = checkpoint::load(&dir.join("checkpoint"), &mut learner).unwrap();
    (params::flatten(&learner.sac.actor), state)
}

/// The learner's update rows, without their wall-clock time (the one field a rerun changes).
fn update_lines(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"kind\":\"update\""))
        .map(|l| {
            let mut row: serde_json::Value = serde_json::from_str(l).unwrap();
            assert!(
                row.as_object_mut().unwrap().remove("wall_time_s").is_some(),
                "every row has its wall time: {l}"
            );
            row.to_string()
        })
        .collect()
}

#[test]
fn a_sync_run_is_reproducible_from_its_seed() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let ra = train(&settings(a.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let rb = train(&settings(b.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    assert_eq!(
        (ra.env_steps, ra.episodes, ra.learner_steps),
        (rb.env_steps, rb.episodes, rb.learner_steps)
    );
    assert!(ra.learner_steps > 0);
    let lines = update_lines(a.path());
    assert!(!lines.is_empty());
    assert_eq!(lines, update_lines(b.path()));
    assert_eq!(checkpoint_actor(a.path(), &tiny()).0, checkpoint_actor(b.path(), &tiny()).0);
    // The run's episodes are in its MCAP log, with both actions and the intervention flags.
    let log = pact::recording::read(&a.path().join("episodes.mcap"), false).unwrap();
    assert_eq!(log.episodes.len() as u64, ra.episodes);
    assert!(log.episodes.iter().flat_map(|e| &e.steps).all(|s| s.policy_action.is_some()));
    assert!(ra.final_eval.is_some());
}

#[test]
fn resume_continues_the_counters() {
    let dir = tempfile::tempdir().unwrap();
    let first =
        train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let (_, state) = checkpoint_actor(dir.path(), &tiny());
    assert_eq!(
        (state.env_steps, state.episodes, state.learner_steps),
        (first.env_steps, first.episodes, first.learner_steps)
    );

    let mut config = tiny();
    config.training.max_env_steps = 240;
    let mut resumed = settings(dir.path(), config.clone(), RuntimeMode::Sync);
    resumed.resume = Some(dir.path().join("checkpoint"));
    let second = train(&resumed, &mut Quiet, &|| false).unwrap();
    assert!(second.env_steps >= 240 && second.env_steps > first.env_steps);
    assert!(second.episodes > first.episodes);
    assert!(second.learner_steps > first.learner_steps);
    let (_, state) = checkpoint_actor(dir.path(), &config);
    assert_eq!(state.env_steps, second.env_steps);
    // The resumed run logs to a new file and keeps the first one.
    assert!(
        dir.path().join("episodes.mcap").exists() && dir.path().join("episodes-1.mcap").exists()
    );

    // Resumed again at the same budget, the finished run says so and changes nothing.
    let report = std::fs::read(dir.path().join("report.json")).unwrap();
    let listing = || {
        let mut names: Vec<_> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        names.sort();
        names
    };
    let before = listing();
    let err = train(&resumed, &mut Quiet, &|| false).unwrap_err().to_string();
    assert!(err.contains("is finished") && err.contains("nothing was changed"), "{err}");
    assert_eq!(std::fs::read(dir.path().join("report.json")).unwrap(), report);
    assert_eq!(listing(), before);
}

/// A sync run resumed from a checkpoint goes on exactly as the run that was never stopped:
/// the same episodes and transitions to the bit, and the same learning curve. Without the
/// actor taking the checkpoint's policy in both, the resumed actor acted on a newer policy than
/// the uninterrupted one from its first step.
#[test]
fn a_resumed_sync_run_goes_on_as_the_uninterrupted_one() {
    let mut config = tiny();
    config.training.checkpoint_interval_env_steps = 100;
    config.training.max_env_steps = 300;
    // Publishing every 7 learner steps, the policy the actor holds is seldom the learner's.
    config.training.param_sync_interval = 7;
    let whole = tempfile::tempdir().unwrap();
    train(&settings(whole.path(), config.clone(), RuntimeMode::Sync), &mut Quiet, &|| false)
        .unwrap();

    // The same run stopped at its first checkpoint (a budget of 100 ends it at the episode
    // end where the uninterrupted run checkpoints), then resumed to the same budget.
    let parts = tempfile::tempdir().unwrap();
    let mut first = config.clone();
    first.training.max_env_steps = 100;
    train(&settings(parts.path(), first, RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let mut resumed = settings(parts.path(), config, RuntimeMode::Sync);
    resumed.resume = Some(parts.path().join("checkpoint"));
    train(&resumed, &mut Quiet, &|| false).unwrap();
    assert_same_training(whole.path(), parts.path());
}

/// Two run directories hold the same training: counters and final success (`report.json`),
/// replay buffers and preference pairs to the byte, and the learning curve.
fn assert_same_training(a: &Path, b: &Path) {
    let report = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
    };
    let (report_a, report_b) = (report(a), report(b));
    for key in ["env_steps", "episodes", "learner_steps"] {
        assert_eq!(report_a[key], report_b[key], "{key}");
    }
    assert_eq!(report_a["final_eval"]["success_rate"], report_b["final_eval"]["success_rate"]);
    for file in ["replay_online.json", "replay_demo.json", "preferences.json"] {
        let read = |dir: &Path| std::fs::read(dir.join("checkpoint").join(file)).unwrap();
        assert!(read(a) == read(b), "{file} differs");
    }
    let curve = |dir: &Path| -> Vec<(u64, f64)> {
        std::fs::read_to_string(dir.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["kind"] == "eval_curve")
            .map(|v| (v["env_steps"].as_u64().unwrap(), v["success_rate"].as_f64().unwrap()))
            .collect()
    };
    assert_eq!(curve(a), curve(b));
}

/// Rewrites a checkpoint's `state.json` through `change`, with its manifest entry, as the
/// run would have written it.
fn rewrite_state(dir: &Path, change: impl FnOnce(&mut checkpoint::CheckpointState)) {
    let path = dir.join("state.json");
    let mut state: checkpoint::CheckpointState =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    change(&mut state);
    std::fs::write(&path, serde_json::to_string(&state).unwrap()).unwrap();
    let manifest_path = dir.join("manifest.json");
    let mut manifest: checkpoint::Manifest =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    manifest.files.insert("state.json".into(), checkpoint::digest_file(&path).unwrap());
    std::fs::write(&manifest_path, serde_json::to_string(&manifest).unwrap()).unwrap();
}

/// Which checkpoints a run goes on from exactly (`train --resume-if-exact`), and what a
/// resumed run carries over from the processes before it: their wall time and its first 90%.
#[test]
fn a_resumed_run_keeps_its_earlier_wall_time_and_first_90_and_says_what_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny();
    config.training.max_env_steps = 100;
    let first =
        train(&settings(dir.path(), config.clone(), RuntimeMode::Sync), &mut Quiet, &|| false)
            .unwrap();
    let checkpoint_dir = dir.path().join("checkpoint");
    let state = checkpoint::read_state(&checkpoint_dir).unwrap();
    assert!(state.resumes_exactly, "the sync runtime's last checkpoint, between episodes");
    assert!(
        state.wall_s > 0.0 && state.wall_s <= first.wall_s,
        "{} {}",
        state.wall_s,
        first.wall_s
    );
    let toml = config.to_toml();
    let exact =
        |toml: &str, budget: u64| checkpoint::exact_resume_point(&checkpoint_dir, toml, budget);
    assert_eq!(exact(&toml, 100).unwrap_err(), checkpoint::NotExact::AtBudget(state.env_steps));
    let mut other = config.clone();
    other.seed += 1;
    assert_eq!(exact(&other.to_toml(), 10_000).unwrap_err(), checkpoint::NotExact::OtherConfig);
    assert!(matches!(
        checkpoint::exact_resume_point(&dir.path().join("nowhere"), &toml, 10_000),
        Err(checkpoint::NotExact::NoCheckpoint(_))
    ));
    // Damaged, it is no point to go on from.
    let state_json = checkpoint_dir.join("state.json");
    let intact = std::fs::read(&state_json).unwrap();
    std::fs::write(&state_json, b"{}").unwrap();
    assert!(matches!(exact(&toml, 10_000), Err(checkpoint::NotExact::NoCheckpoint(_))));
    std::fs::write(&state_json, intact).unwrap();
    assert_eq!(exact(&toml, 10_000).unwrap().env_steps, state.env_steps);

    // As if the processes before had trained for 1,000 s and reached 90% at 60 env steps.
    let earlier = pact::training::Milestone { env_steps: 60, wall_s: 2.5 };
    rewrite_state(&checkpoint_dir, |s| {
        s.wall_s = 1000.0;
        s.reached_90 = Some(earlier);
    });
    config.training.max_env_steps = 200;
    let mut resumed = settings(dir.path(), config, RuntimeMode::Sync);
    resumed.resume = Some(checkpoint_dir.clone());
    let started = std::time::Instant::now();
    let second = train(&resumed, &mut Quiet, &|| false).unwrap();
    assert_eq!(second.reached_90, Some(earlier));
    assert!(
        second.wall_s >= 1000.0 && second.wall_s <= 1000.0 + started.elapsed().as_secs_f64(),
        "{}",
        second.wall_s
    );
    let later = checkpoint::read_state(&checkpoint_dir).unwrap();
    assert_eq!(later.reached_90, Some(earlier));
    assert!(later.wall_s >= 1000.0);
    // The resumed part's learning-curve points are on the run's clock.
    let walls: Vec<f64> = std::fs::read_to_string(dir.path().join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "eval_curve" && v["env_steps"].as_u64().unwrap() > 100)
        .map(|v| v["wall_s"].as_f64().unwrap())
        .collect();
    assert!(!walls.is_empty() && walls.iter().all(|w| *w >= 1000.0), "{walls:?}");
}

/// A grid's run command started again (`pact report` and a scheduler's requeue give the same
/// one): a run killed after a periodic checkpoint goes on from it as the run that was never
/// killed, and so does one stopped by SIGTERM, whose own checkpoint is inside an episode, from
/// the periodic one it kept beside.
#[test]
fn a_killed_or_stopped_run_started_again_goes_on_as_the_uninterrupted_one() {
    let config = TINY
        .replace("checkpoint_interval_env_steps = 100000", "checkpoint_interval_env_steps = 100");
    let args = [
        "--runtime",
        "sync",
        "--steps",
        "400",
        "--force",
        "--skip-if-finished",
        "--resume-if-exact",
    ];
    let run_to_end = |dir: &Path| {
        let out = spawn_train(dir, &config, &args).wait_with_output().unwrap();
        assert!(out.status.success(), "{}", text(&out));
        text(&out)
    };
    let whole = tempfile::tempdir().unwrap();
    let out = pact(&["train", "--run-dir", "run", "--resume-if-exact"], whole.path());
    assert!(!out.status.success() && text(&out).contains("add --runtime sync"), "{}", text(&out));
    // A fresh directory: nothing to resume, and nothing said about it.
    let said = run_to_end(whole.path());
    assert!(!said.contains("resum"), "{said}");
    let same_as_whole =
        |dir: &Path| assert_same_training(&whole.path().join("run"), &dir.join("run"));
    let interrupted = |signal: &str| {
        let dir = tempfile::tempdir().unwrap();
        let child = spawn_train(dir.path(), &config, &args);
        let run = dir.path().join("run");
        wait_for("no first checkpoint", || run.join("checkpoint/manifest.json").exists());
        send(signal, &child);
        child.wait_with_output().unwrap();
        let state = checkpoint::read_state(&run.join("checkpoint")).unwrap();
        assert!(state.env_steps < 400, "{signal} came after the run's end: {state:?}");
        (dir, state)
    };

    let (killed, state) = interrupted("-KILL");
    assert!(state.resumes_exactly, "{state:?}");
    let said = run_to_end(killed.path());
    assert!(
        said.contains(&format!("resuming from checkpoint/ at {} env steps", state.env_steps)),
        "{said}"
    );
    assert!(!killed.path().join("run-replaced").exists());
    same_as_whole(killed.path());

    let (stopped, state) = interrupted("-TERM");
    assert!(!state.resumes_exactly, "{state:?}");
    let exact = stopped.path().join("run/checkpoint-exact");
    let kept = checkpoint::read_state(&exact).unwrap();
    assert!(kept.resumes_exactly && kept.env_steps <= state.env_steps, "{kept:?}");
    checkpoint::verify(&exact).unwrap();
    let said = run_to_end(stopped.path());
    assert!(
        said.contains(&format!("resuming from checkpoint-exact/ at {} env steps", kept.env_steps)),
        "{said}"
    );
    assert!(!stopped.path().join("run-replaced").exists());
    same_as_whole(stopped.path());
    // Stale once the resumed run checkpointed again.
    assert!(!exact.exists());
}

#[test]
fn several_actors_feed_one_learner_and_a_resume_continues_each() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny();
    config.training.actors = 3;
    config.training.max_env_steps = 240;
    let first =
        train(&settings(dir.path(), config.clone(), RuntimeMode::Async), &mut Quiet, &|| false)
            .unwrap();
    assert!(first.env_steps >= 240);
    let state = checkpoint::read_state(&dir.path().join("checkpoint")).unwrap();
    assert_eq!(state.receipts.len(), 3, "every actor sent episodes: {:?}", state.receipts);
    assert_eq!(state.receipts.values().sum::<u64>(), first.episodes);
    // Every actor's episodes are numbered apart, consecutively from 0, with their own seeds.
    let episodes = recorded_episodes(dir.path());
    let mut by_actor = std::collections::BTreeMap::<u32, Vec<u64>>::new();
    for e in &episodes {
        let (actor, local) = pact::rollout::split_episode_index(e.summary.episode);
        by_actor.entry(actor).or_default().push(local);
    }
    for (actor, locals) in &by_actor {
        assert_eq!(locals, &(0..locals.len() as u64).collect::<Vec<_>>(), "actor {actor}");
    }
    let seeds: std::collections::HashSet<u64> = episodes.iter().map(|e| e.summary.seed).collect();
    assert_eq!(seeds.len(), episodes.len(), "no reset seed is used twice");
    // The metrics carry each actor's own rates.
    let metrics = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    let row = metrics.lines().find(|l| l.contains("\"kind\":\"episode\"")).unwrap();
    assert!(
        row.contains("\"actor_success_rate_last20\"")
            && row.contains("\"actor_intervention_rate_last20\""),
        "{row}"
    );

    // Resumed, each actor goes on from its own count; totals add up.
    config.training.max_env_steps = 400;
    let mut resumed = settings(dir.path(), config, RuntimeMode::Async);
    resumed.resume = Some(dir.path().join("checkpoint"));
    let second = train(&resumed, &mut Quiet, &|| false).unwrap();
    assert!(second.env_steps >= 400);
    let later = checkpoint::read_state(&dir.path().join("checkpoint")).unwrap();
    assert_eq!(later.receipts.values().sum::<u64>(), second.episodes);
    for (actor, count) in &state.receipts {
        assert!(
            later.receipts[actor] >= *count,
            "actor {actor}: {count} -> {}",
            later.receipts[actor]
        );
    }
    let resumed_log = pact::recording::read(&dir.path().join("episodes-1.mcap"), false).unwrap();
    for e in &resumed_log.episodes {
        let (actor, local) = pact::rollout::split_episode_index(e.summary.episode);
        assert!(
            local >= state.receipts.get(&actor).copied().unwrap_or(0),
            "actor {actor} repeated episode {local}"
        );
    }
}

#[test]
fn the_sync_runtime_refuses_several_actors_before_recording_anything() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny();
    config.training.actors = 2;
    let error = train(&settings(dir.path(), config, RuntimeMode::Sync), &mut Quiet, &|| false)
        .unwrap_err()
        .to_string();
    assert!(error.contains("training.actors") && error.contains("--runtime async"), "{error}");
    assert!(!dir.path().join("demos.mcap").exists());
}

/// Env steps of the episode rows of a run's metrics.jsonl, in file order.
fn episode_env_steps(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|row| row["kind"] == "episode")
        .map(|row| row["env_steps"].as_u64().unwrap())
        .collect()
}

#[test]
fn a_resume_after_a_crash_keeps_the_metrics_monotone() {
    let dir = tempfile::tempdir().unwrap();
    let first =
        train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    // What a crash after the checkpoint leaves: rows the checkpoint does not cover, the last
    // one torn.
    let metrics = dir.path().join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&metrics).unwrap();
    text.push_str(&format!(
        "{{\"kind\":\"episode\",\"episode\":999,\"env_steps\":{}}}\n{{\"kind\":\"epi",
        first.env_steps + 500
    ));
    std::fs::write(&metrics, text).unwrap();
    let mut config = tiny();
    config.training.max_env_steps = 240;
    let mut resumed = settings(dir.path(), config, RuntimeMode::Sync);
    resumed.resume = Some(dir.path().join("checkpoint"));
    train(&resumed, &mut Quiet, &|| false).unwrap();
    let steps = episode_env_steps(dir.path());
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "env steps go backwards: {steps:?}");
    assert!(!std::fs::read_to_string(&metrics).unwrap().contains("\"episode\":999"));
}

#[test]
fn a_resume_refuses_demonstrations_other_than_the_runs_own() {
    let dir = tempfile::tempdir().unwrap();
    train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    assert!(dir.path().join("run.json").is_file());
    let mut other_config = tiny();
    other_config.seed = 99;
    let other = dir.path().join("other-demos.mcap");
    pact::training::demos::record(&other_config, &other, false, 2, 10, &mut |_, _, _| {}, &|| {
        false
    })
    .unwrap();
    let mut config = tiny();
    config.training.max_env_steps = 240;
    let mut resumed = settings(dir.path(), config, RuntimeMode::Sync);
    resumed.resume = Some(dir.path().join("checkpoint"));
    resumed.demos = Some(other.clone());
    let err = train(&resumed, &mut Quiet, &|| false).unwrap_err().to_string();
    assert!(
        err.contains("demonstrations file is not the one this run started with")
            && err.contains("other-demos.mcap"),
        "{err}"
    );
    // Without --demos, the resume takes the run's own and goes on.
    resumed.demos = None;
    assert!(train(&resumed, &mut Quiet, &|| false).unwrap().env_steps >= 240);
}

#[test]
fn a_run_directory_in_use_or_already_used_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let _holder = pact::training::run_dir::RunDir::claim(
        dir.path(),
        pact::training::run_dir::Claim::New { config_toml: "" },
    )
    .unwrap();
    let err = train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("in use by another pact process"), "{err}");
    drop(_holder);
    train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let err = train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("already holds a run") && err.contains("--force"), "{err}");
}

#[test]
fn demonstrations_interrupted_mid_recording_are_never_used() {
    let dir = tempfile::tempdir().unwrap();
    let err = train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| true)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("while recording demonstrations") && err.contains("demos.partial.mcap"),
        "{err}"
    );
    assert!(!dir.path().join("demos.mcap").exists());
    assert!(dir.path().join("demos.partial.mcap").exists());
    assert!(!dir.path().join("checkpoint").exists(), "nothing was trained on them");
}

#[test]
fn an_async_run_trains_and_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let report =
        train(&settings(dir.path(), tiny(), RuntimeMode::Async), &mut Quiet, &|| false).unwrap();
    assert!(report.env_steps >= 120);
    assert!(report.learner_steps > 0);
    let (_, state) = checkpoint_actor(dir.path(), &tiny());
    assert_eq!(state.env_steps, report.env_steps);
    // The periodic evaluations (every 60 env steps) kept their best checkpoint, which the
    // final evaluation's seeds then tested.
    let best = report.best_eval.as_ref().expect("a best checkpoint was kept and tested");
    assert!(best.point.env_steps >= 60 && best.point.env_steps <= report.env_steps, "{best:?}");
    assert_eq!(best.test.episodes, 2);
    let (env, _) = SimEnv::with_expert(&tiny()).unwrap();
    let mut learner =
        Learner::new(&tiny(), env.spec().state_dim(), AGENT_ACTION_DIM, &[], &device::cpu())
            .unwrap();
    let kept = checkpoint::load(&dir.path().join("best"), &mut learner).unwrap();
    assert_eq!(kept.env_steps, best.point.env_steps);
    // The best checkpoint is the moment its evaluation saw, though the learner went on
    // updating while that evaluation ran beside it.
    assert_eq!(kept.learner_steps, best.point.learner_steps);
    assert!(!dir.path().join("best-candidate").exists(), "no candidate outlives its evaluation");
    let on_disk: pact::training::BestPoint =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("best/best.json")).unwrap())
            .unwrap();
    assert_eq!(on_disk, best.point);
    // Before the tests, a best from before the end met the final checkpoint on fresh
    // validation seeds, and stayed only where strictly better; else the final one took its
    // place (and its test is the final test).
    let metrics = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    let confirmations: Vec<pact::training::BestConfirmation> = metrics
        .lines()
        .filter(|l| l.contains("\"kind\":\"best_confirmation\""))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(confirmations.len() <= 1, "{confirmations:?}");
    if let Some(c) = confirmations.first() {
        assert_eq!((c.episodes, c.final_env_steps), (2, report.env_steps));
        assert_eq!(c.best_stays, c.best_success_rate > c.final_success_rate, "{c:?}");
        if c.best_stays {
            assert_eq!(best.point.env_steps, c.best_env_steps);
        } else {
            assert_eq!(best.point.env_steps, report.env_steps);
            assert_eq!(best.point.validation_success_rate, c.final_success_rate);
            let final_eval = report.final_eval.as_ref().unwrap();
            assert_eq!(best.test.success_rate, final_eval.success_rate);
        }
    } else {
        assert_eq!(best.point.env_steps, report.env_steps, "only a best at the end is not met");
    }
}

#[test]
fn pact_train_then_eval_on_a_tiny_budget() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY).unwrap();
    let out = pact(
        &[
            "train",
            "--task",
            "insertion",
            "--config",
            "tiny.toml",
            "--steps",
            "100",
            "--run-dir",
            "run",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("evaluation on 2 held-out seeds"), "{}", text(&out));
    let out = pact(
        &["eval", "--checkpoint", "run", "--episodes", "2", "--record", "eval.mcap"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("success rate"), "{}", text(&out));
    assert_eq!(
        pact::recording::read(&dir.path().join("eval.mcap"), false).unwrap().episodes.len(),
        2
    );
    #[cfg(feature = "render")]
    eval_writes_camera_frames_and_a_video(dir.path());
    let out = pact(&["eval", "--checkpoint", "nowhere"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("nowhere"), "{}", text(&out));
    // The same run directory again: refused, then replaced with --force, the old run kept.
    let again = [
        "train",
        "--task",
        "insertion",
        "--config",
        "tiny.toml",
        "--steps",
        "100",
        "--run-dir",
        "run",
    ];
    let out = pact(&again, dir.path());
    assert!(!out.status.success() && text(&out).contains("already holds a run"), "{}", text(&out));
    let out = pact(&[&again[..], &["--force"]].concat(), dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        dir.path().join("run-replaced/checkpoint").is_dir()
            && dir.path().join("run/checkpoint").is_dir()
    );
    let out = pact(&["report", "--algos", "pact,hil-serl,pact", "--steps", "10"], dir.path());
    assert!(
        !out.status.success() && text(&out).contains("--algos names pact twice"),
        "{}",
        text(&out)
    );
    let out = pact(&["report", "--tasks", "insertion,nowhere"], dir.path());
    assert!(!out.status.success() && text(&out).contains("nowhere"), "{}", text(&out));
}

/// `pact eval --video --record` on the run in `dir`: a GIF with every step's side-camera frame
/// and episode gaps, and JPEG frames of both cameras on their own MCAP channels, one per step.
#[cfg(feature = "render")]
fn eval_writes_camera_frames_and_a_video(dir: &Path) {
    use image::AnimationDecoder;
    let out = pact(
        &[
            "eval",
            "--checkpoint",
            "run",
            "--episodes",
            "2",
            "--record",
            "eval.mcap",
            "--video",
            "eval.gif",
            "--force",
        ],
        dir,
    );
    assert!(out.status.success(), "{}", text(&out));
    let recording = pact::recording::read(&dir.join("eval.mcap"), false).unwrap();
    let steps: usize = recording.episodes.iter().map(|e| e.steps.len()).sum();
    let bytes = std::fs::read(dir.join("eval.mcap")).unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic.starts_with("/pact/camera/") {
            assert_eq!(message.channel.schema.as_ref().unwrap().name, "foxglove.CompressedImage");
            let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
            assert_eq!(value["format"], "jpeg");
        }
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
    }
    // A frame per step, and the one after each episode's last step.
    let frames = steps + recording.episodes.len();
    assert_eq!(per_topic.get("/pact/camera/side"), Some(&frames), "{per_topic:?}");
    assert_eq!(per_topic.get("/pact/camera/wrist"), Some(&frames), "{per_topic:?}");
    let gif = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(dir.join("eval.gif")).unwrap(),
    ))
    .unwrap();
    assert_eq!(
        gif.into_frames().count(),
        steps + 2 * 3,
        "every step, and a 3-frame gap after each episode"
    );
    assert!(text(&out).contains("video: eval.gif"), "{}", text(&out));
}

/// `pact train` in `dir` with `config` as tiny.toml and `args`, its output captured.
fn spawn_train(dir: &Path, config: &str, args: &[&str]) -> std::process::Child {
    std::fs::write(dir.join("tiny.toml"), config).unwrap();
    Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["train", "--config", "tiny.toml", "--run-dir", "run"])
        .args(args)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Polls `ready` until it holds, failing with `what` after two minutes.
fn wait_for(what: &str, ready: impl Fn() -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !ready() {
        assert!(std::time::Instant::now() < deadline, "{what}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

fn send(signal: &str, child: &std::process::Child) {
    assert!(
        Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap().success()
    );
}

/// Starts a long `pact train`, waits for two episodes, sends `signal`, and checks the run
/// stopped as an interrupted run: exit 130, a checkpoint, a finished episode log.
fn signal_during_training_saves_a_checkpoint(signal: &str) {
    let dir = tempfile::tempdir().unwrap();
    let child = spawn_train(dir.path(), TINY, &["--steps", "1000000"]);
    let metrics = dir.path().join("run/metrics.jsonl");
    wait_for("training produced no episodes", || {
        std::fs::read_to_string(&metrics)
            .map(|t| t.matches("\"kind\":\"episode\"").count())
            .unwrap_or(0)
            >= 2
    });
    send(signal, &child);
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(130), "{signal}: {}", text(&output));
    let (_, state) = checkpoint_actor(&dir.path().join("run"), &tiny());
    assert!(state.episodes >= 2);
    // The episode log was finished, not left truncated.
    assert!(pact::recording::read(&dir.path().join("run/episodes.mcap"), false).is_ok());
}

#[test]
fn ctrl_c_during_a_long_progress_model_fit_stops_it_promptly() {
    let dir = tempfile::tempdir().unwrap();
    let child =
        spawn_train(dir.path(), &TINY.replace("train_steps = 100", "train_steps = 100000000"), &[]);
    // demos.mcap appears (renamed from the partial file) when the recording is done and the
    // fit begins.
    wait_for("no demonstrations recorded", || dir.path().join("run/demos.mcap").exists());
    std::thread::sleep(std::time::Duration::from_millis(500));
    let sent = std::time::Instant::now();
    send("-INT", &child);
    let output = child.wait_with_output().unwrap();
    assert!(
        sent.elapsed() < std::time::Duration::from_secs(10),
        "took {:?} to stop",
        sent.elapsed()
    );
    assert_eq!(output.status.code(), Some(130), "{}", text(&output));
    assert!(text(&output).contains("while fitting the progress model"), "{}", text(&output));
}

#[test]
fn ctrl_c_during_training_saves_a_checkpoint() {
    signal_during_training_saves_a_checkpoint("-INT");
}

/// What a scheduler or `docker stop` sends: handled as Ctrl-C.
#[test]
fn sigterm_during_training_saves_a_checkpoint() {
    signal_during_training_saves_a_checkpoint("-TERM");
}

#[test]
fn hil_serl_measures_but_never_applies_the_pact_parts() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny();
    config.pact.algo = pact::pact::Algo::HilSerl;
    train(&settings(dir.path(), config, RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let lines = update_lines(dir.path());
    assert!(!lines.is_empty());
    for line in &lines {
        assert!(
            line.contains("\"applied\":false") && line.contains("\"preference_loss\":0.0"),
            "{line}"
        );
    }
    // PACT, same seed: the operator took over, so segments were corrected and preferences used.
    let dir = tempfile::tempdir().unwrap();
    train(&settings(dir.path(), tiny(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let lines = update_lines(dir.path());
    assert!(
        lines.iter().any(|l| l.contains("\"applied\":true") && !l.contains("\"segment_rows\":0,")),
        "{lines:?}"
    );
    assert!(lines.iter().any(|l| !l.contains("\"preference_loss\":0.0")), "{lines:?}");
    let metrics = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    assert!(metrics.contains("\"kind\":\"eval_curve\""), "periodic evaluations are logged");
    assert!(metrics.contains("\"segment_lengths\":["), "episodes log their segments");
    assert!(pact::pact::progress::ProgressModel::exists(&dir.path().join("progress")));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    assert!(report["learner_steps"].as_u64().unwrap() > 0, "the learner ran: {report}");
}

/// With a policy average the periodic evaluations run it (and, when asked, the online policy
/// on the same seeds beside it); the run's checkpoint keeps the average.
#[test]
fn a_policy_average_is_what_periodic_evaluations_run() {
    let eval_rows = |dir: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(dir.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["kind"] == "eval_curve")
            .collect()
    };
    let mut config = tiny();
    config.extensions.policy_average_rate = 0.05;
    config.extensions.evaluate_online_policy = true;
    let dir = tempfile::tempdir().unwrap();
    train(&settings(dir.path(), config.clone(), RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    let rows = eval_rows(dir.path());
    assert!(!rows.is_empty());
    assert!(
        rows.iter().all(|r| r["online_success_rate"].is_number() && r["success_rate"].is_number()),
        "{rows:?}"
    );
    assert!(dir.path().join("checkpoint/actor_average.bpk").is_file());
    // Without the comparison asked for, one evaluation per point.
    config.extensions.evaluate_online_policy = false;
    let dir = tempfile::tempdir().unwrap();
    train(&settings(dir.path(), config, RuntimeMode::Sync), &mut Quiet, &|| false).unwrap();
    assert!(eval_rows(dir.path()).iter().all(|r| r.get("online_success_rate").is_none()));
}

#[test]
fn progress_train_then_inspect_draws_the_curve() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("tiny.toml"),
        format!("{TINY}\n[demo]\nepisodes = 4\nmax_attempts = 12\n"),
    )
    .unwrap();
    let out = pact(
        &["progress", "train", "--config", "tiny.toml", "--holdout", "1", "--out", "progress"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("held-out demos: Spearman"), "{}", text(&out));
    // A supervised rollout of the drifting policy: takeovers to mark.
    let out = pact(
        &["rollout", "--policy", "biased", "--episodes", "2", "--out", "biased.mcap"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let out = pact(
        &["progress", "inspect", "biased.mcap", "--model", "progress", "--out", "curve.png"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("segments"), "{}", text(&out));
    let png = std::fs::read(dir.path().join("curve.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 5_000);
    let out = pact(&["progress", "inspect", "biased.mcap", "--model", "nowhere"], dir.path());
    assert!(!out.status.success() && text(&out).contains("nowhere"), "{}", text(&out));
}

/// `pact report` on a tiny grid: every run, then every table and figure; resumable.
#[test]
fn a_report_runs_its_grid_and_writes_every_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY).unwrap();
    let args = [
        "report",
        "--tasks",
        "insertion,press",
        "--config",
        "tiny.toml",
        "--algos",
        "pact,hil-serl,pact-no-correction",
        "--seeds",
        "2",
        "--steps",
        "60",
        "--out",
        "rep",
    ];
    let out = pact(&args, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    // The ablation runs on insertion only: 3 + 2 arms, 2 seeds each.
    assert!(text(&out).contains("10 runs (0 already finished)"), "{}", text(&out));
    assert!(dir.path().join("rep/insertion/pact-no-correction-seed1/report.json").is_file());
    assert!(!dir.path().join("rep/press/pact-no-correction-seed0").exists());
    let report = std::fs::read_to_string(dir.path().join("rep/report.md")).unwrap();
    for section in [
        "## The paper's claims",
        "## Table 1",
        "### insertion (60 env steps per run)",
        "### press",
        "## Table 2",
        "## Table 3",
        "## Table 3 on matched states",
        "## Segment localisation against ground truth",
        "| insertion | W_reg = 8 |",
        "## Table 4",
        "## Figures",
    ] {
        assert!(report.contains(section), "no {section:?} in\n{report}");
    }
    assert!(
        report.contains("| pact | 2 |")
            && report.contains("| hil-serl | 2 |")
            && report.contains("| pact-no-correction | 2 |"),
        "{report}"
    );
    assert!(report.contains("pact report --tasks insertion,press --algos pact,hil-serl,pact-no-correction --ablation-tasks insertion --seeds 2 --steps 60"), "{report}");
    // Every run records the build it was trained by, and the report names it.
    let revision = pact::util::SOURCE_REVISION;
    let trained: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("rep/press/pact-seed0/report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(trained["source_revision"].as_str(), Some(revision));
    let named = format!("Source revision: `{revision}` for every run (10 runs).");
    assert!(report.contains(&named), "no {named:?} in\n{report}");
    for figure in
        ["curves-insertion.png", "target-q-insertion.png", "curves-press.png", "target-q-press.png"]
    {
        let png = std::fs::read(dir.path().join("rep").join(figure)).unwrap();
        assert!(png.starts_with(b"\x89PNG") && png.len() > 5_000, "{figure}");
        assert!(report.contains(figure), "{figure} is not linked");
    }
    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("rep/results.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(results["tasks"].as_array().unwrap().len(), 2);
    assert!(
        results["claims"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["table"] == "Table 1" && c["task"] == "insertion"),
        "{results}"
    );
    // Every critic on one shared set of takeover episodes, stored once and read back after
    // (on press: 60 env steps leave insertion's policies too poor to finish after a takeover).
    let shared = dir.path().join("rep/matched/press.mcap");
    let stored = pact::recording::read(&shared, false).unwrap();
    assert!(!stored.episodes.is_empty());
    assert!(stored.episodes.iter().all(|e| e.summary.success && e.summary.takeovers > 0));
    let written = std::fs::metadata(&shared).unwrap().modified().unwrap();
    let matched_table = |report: &str| {
        report
            .split("## Table 3 on matched states")
            .nth(1)
            .unwrap()
            .split("\n## ")
            .next()
            .unwrap()
            .to_string()
    };
    // Run again: nothing is retrained, and the shared set is the one stored.
    let out = pact(&args, dir.path());
    assert!(out.status.success() && text(&out).contains("(10 already finished)"), "{}", text(&out));
    assert_eq!(std::fs::metadata(&shared).unwrap().modified().unwrap(), written);
    let again = std::fs::read_to_string(dir.path().join("rep/report.md")).unwrap();
    assert_eq!(matched_table(&again), matched_table(&report));
    // A half-finished run (no report.json) is started over, its old content moved aside.
    std::fs::remove_file(dir.path().join("rep/insertion/pact-seed0/report.json")).unwrap();
    let out = pact(&args, dir.path());
    assert!(out.status.success() && text(&out).contains("(9 already finished)"), "{}", text(&out));
    assert!(dir.path().join("rep/insertion/pact-seed0-replaced/checkpoint").is_dir());
    assert!(dir.path().join("rep/insertion/pact-seed0/report.json").is_file());
    assert!(dir.path().join("rep/insertion/pact-seed0.log").is_file());
    // A run stopped early (Ctrl-C or a kill also write report.json, without a final
    // evaluation) is not finished either.
    mark_stopped_early(&dir.path().join("rep/press/hil-serl-seed1/report.json"));
    let out = pact(&args, dir.path());
    assert!(out.status.success() && text(&out).contains("(9 already finished)"), "{}", text(&out));
    // A stored shared set is checked before any critic reads it: another task's is refused.
    std::fs::copy(&shared, dir.path().join("rep/matched/insertion.mcap")).unwrap();
    let out = pact(&args, dir.path());
    assert!(!out.status.success(), "{}", text(&out));
    let refused = "insertion.mcap: holds press episodes, not insertion's";
    assert!(text(&out).contains(refused), "{}", text(&out));
}

/// Rewrites a run's `report.json` as a run stopped early writes it (Ctrl-C or a kill: no final
/// evaluation).
fn mark_stopped_early(report_path: &Path) {
    let mut stopped: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_path).unwrap()).unwrap();
    stopped["stopped_early"] = serde_json::Value::Bool(true);
    stopped["final_eval"] = serde_json::Value::Null;
    std::fs::write(report_path, stopped.to_string()).unwrap();
}

/// `pact report --plan`: the grid's runs through its command list, all at once as a runner
/// such as GNU parallel starts them, then `--collect`: the report a local `pact report` of the
/// same grid writes. A run started again is refused while it lives and keeps what finished. A
/// local grid's output is collected the same way.
#[test]
fn a_planned_grid_run_through_its_command_list_collects_the_local_report() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().canonicalize().unwrap();
    std::fs::write(root.join("tiny.toml"), TINY).unwrap();
    let grid = [
        "--quick",
        "--tasks",
        "press",
        "--config",
        "tiny.toml",
        "--algos",
        "pact,hil-serl",
        "--seeds",
        "2",
        "--steps",
        "60",
    ];
    let with = |extra: &[&'static str]| [&["report"], &grid[..], extra].concat();
    let out = pact(&with(&["--plan", "planned"]), &root);
    assert!(out.status.success() && text(&out).contains("4 runs planned"), "{}", text(&out));
    let planned = root.join("planned");
    let commands: Vec<String> = std::fs::read_to_string(planned.join("commands.txt"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(commands.len(), 4);
    let lines = std::fs::read_to_string(planned.join("plan.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    assert_eq!((first["index"].as_u64(), first["task"].as_str()), (Some(0), Some("press")));
    assert_eq!(first["command"].as_str(), Some(commands[0].as_str()));
    let slurm = std::fs::read_to_string(planned.join("slurm.sh")).unwrap();
    assert!(slurm.contains("#SBATCH --array=0-3"), "{slurm}");
    let collect = || pact(&["report", "--collect", "planned"], &root);
    let sh = |line: &str| {
        let mut command = Command::new("sh");
        command.arg("-c").arg(line).current_dir(&root);
        command
    };

    // Nothing has run: every run is to submit, and there is nothing to report yet.
    let out = collect();
    assert!(
        !out.status.success()
            && text(&out).contains("0 finished, 0 running, 0 failed or stopped, 4 not started"),
        "{}",
        text(&out)
    );
    assert!(text(&out).contains("sbatch --array=0-3"), "{}", text(&out));
    assert_eq!(std::fs::read_to_string(planned.join("remaining.txt")).unwrap().lines().count(), 4);

    // A second start of a live run (a requeue while the first still runs) is refused by the
    // run directory's lock, here held as a live run holds it.
    let run0 = planned.join("press/pact-seed0");
    std::fs::create_dir_all(&run0).unwrap();
    let live = std::fs::File::create(run0.join(".lock")).unwrap();
    live.try_lock().unwrap();
    assert!(!sh(&commands[0]).status().unwrap().success());
    let log = std::fs::read_to_string(planned.join("press/pact-seed0.log")).unwrap();
    assert!(log.contains("in use by another pact process"), "{log}");
    assert!(text(&collect()).contains("1 running"));
    drop(live);

    // Every command at once.
    let children: Vec<_> = commands.iter().map(|c| sh(c).spawn().unwrap()).collect();
    for (mut child, command) in children.into_iter().zip(&commands) {
        assert!(child.wait().unwrap().success(), "{command}");
    }
    // Started again, a finished run is kept as it is.
    let report = std::fs::read(planned.join("press/hil-serl-seed1/report.json")).unwrap();
    assert!(sh(&commands[3]).status().unwrap().success());
    let log = std::fs::read_to_string(planned.join("press/hil-serl-seed1.log")).unwrap();
    assert!(log.contains("nothing to do"), "{log}");
    assert_eq!(std::fs::read(planned.join("press/hil-serl-seed1/report.json")).unwrap(), report);
    assert!(!planned.join("press/hil-serl-seed1-replaced").exists());

    // A run that was stopped (a kill writes its report without a final evaluation) is listed
    // to resubmit, alone, and its command starts it over.
    mark_stopped_early(&planned.join("press/pact-seed1/report.json"));
    let out = collect();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("3 finished, 0 running, 1 failed or stopped"), "{}", text(&out));
    assert!(text(&out).contains("press/pact-seed1 (line 2 of commands.txt)"), "{}", text(&out));
    assert!(text(&out).contains("sbatch --array=1 "), "{}", text(&out));
    let remaining = std::fs::read_to_string(planned.join("remaining.txt")).unwrap();
    assert_eq!(remaining, format!("{}\n", commands[1]));
    assert!(sh(remaining.trim_end()).status().unwrap().success());
    assert!(planned.join("press/pact-seed1-replaced/report.json").is_file());

    let out = collect();
    assert!(out.status.success() && text(&out).contains("4 finished"), "{}", text(&out));
    assert!(!planned.join("remaining.txt").exists());

    // The same grid run here: the same report, but for the paths its command line names and
    // the minutes this machine's clock measured.
    let out = pact(&with(&["--out", "local"]), &root);
    assert!(out.status.success(), "{}", text(&out));
    let read = |path: &Path| {
        std::fs::read_to_string(path)
            .unwrap()
            .replace(&planned.display().to_string(), "local")
            .replace("--out planned", "--out local")
            .replace(&root.join("local").display().to_string(), "local")
            .replace(&root.join("tiny.toml").display().to_string(), "tiny.toml")
    };
    for file in ["report.md", "results.json"] {
        let clockless = |text: String| match file {
            "report.md" => without_wall_minutes(&text),
            _ => {
                let mut results: serde_json::Value = serde_json::from_str(&text).unwrap();
                for arm in results["tasks"]
                    .as_array_mut()
                    .unwrap()
                    .iter_mut()
                    .flat_map(|t| t["arms"].as_array_mut().unwrap().iter_mut())
                {
                    assert!(arm.as_object_mut().unwrap().remove("wall_minutes").is_some());
                }
                serde_json::to_string_pretty(&results).unwrap()
            }
        };
        let collected = clockless(read(&planned.join(file)));
        let local = clockless(read(&root.join("local").join(file)));
        assert!(collected == local, "{file} differs:\n{collected}\n---\n{local}");
    }

    // A local grid leaves its plan beside its runs: `--collect` reads it as a planned one, and
    // writes the report the grid itself wrote.
    assert!(text(&out).contains("while this runs: pact report --collect "), "{}", text(&out));
    let written = read(&root.join("local/report.md"));
    let out = pact(&["report", "--collect", "local"], &root);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("4 runs: 4 finished, 0 running"), "{}", text(&out));
    assert_eq!(read(&root.join("local/report.md")), written);
}

/// A report's markdown with each table's "wall min" column (what this machine's clock measured)
/// blanked.
fn without_wall_minutes(markdown: &str) -> String {
    let mut column = None;
    let mut lines = Vec::new();
    for line in markdown.lines() {
        if !line.starts_with('|') {
            column = None;
        } else if column.is_none() {
            column = line.split('|').position(|cell| cell.trim() == "wall min");
        } else if let Some(c) = column {
            let mut cells: Vec<&str> = line.split('|').collect();
            if c < cells.len() && !line.starts_with("|---") {
                cells[c] = " ";
            }
            lines.push(cells.join("|"));
            continue;
        }
        lines.push(line.to_string());
    }
    lines.join("\n")
}

#[test]
fn pact_train_drives_the_emulated_a1x_through_the_real_arm_path() {
    // Real time at 10 Hz: a short horizon, quick resets, few demos.
    let dir = tempfile::tempdir().unwrap();
    let config = format!(
        "{TINY}\n[insertion]\nhorizon_steps = 25\n\n[a1x]\nreset_duration_s = 0.3\nfeedback_timeout_ms = 250.0\n"
    );
    let config = config
        .replace("final_eval_episodes = 2", "final_eval_episodes = 1")
        .replace("max_env_steps = 120", "max_env_steps = 40");
    std::fs::write(dir.path().join("emulated.toml"), config).unwrap();
    let out = pact(
        &[
            "train",
            "--robot",
            "a1x-emulated",
            "--config",
            "emulated.toml",
            "--steps",
            "40",
            "--runtime",
            "sync",
            "--run-dir",
            "run",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("evaluation on 1 held-out seed:"), "{}", text(&out));
    let run = pact::recording::read(&dir.path().join("run/episodes.mcap"), false).unwrap();
    assert!(run.header.config_toml.contains("robot = \"a1x-emulated\""));
    assert!(run.episodes.iter().map(|e| e.steps.len()).sum::<usize>() >= 40);
    let demos = pact::recording::read(&dir.path().join("run/demos.mcap"), false).unwrap();
    assert_eq!(demos.episodes.len(), 2, "the operator demonstrated on the emulated arm");
}

/// Every recorded episode of a run directory's episode logs, recovering a crash-truncated one.
fn recorded_episodes(run: &Path) -> Vec<pact::recording::Episode> {
    let mut files: Vec<_> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name().unwrap().to_string_lossy().starts_with("episodes")
                && p.extension().is_some_and(|x| x == "mcap")
        })
        .collect();
    files.sort();
    files
        .iter()
        .flat_map(|f| {
            pact::recording::read(f, true)
                .unwrap_or_else(|e| panic!("{}: {e}", f.display()))
                .episodes
        })
        .collect()
}

/// The crash test: a real `pact train` (sync runtime, a checkpoint every 30 env steps) killed
/// with SIGKILL at seeded random moments, one of them inside a checkpoint write, then resumed.
/// Nothing the run had logged as finished is missing from its recording, the checkpoint on
/// disk loads, and the resumed run reaches its budget with monotone metrics whose episode
/// count matches the checkpoint's.
#[test]
fn a_run_killed_at_random_points_resumes_without_losing_episodes() {
    use rand::{Rng, SeedableRng};
    let config = TINY
        .replace("checkpoint_interval_env_steps = 100000", "checkpoint_interval_env_steps = 30");
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for round in 0..3 {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        let child = spawn_train(dir.path(), &config, &["--steps", "1000000", "--runtime", "sync"]);
        let manifest = run.join("checkpoint/manifest.json");
        wait_for("no first checkpoint", || manifest.exists());
        if round == 2 {
            // Inside a checkpoint write: the next `.partial` directory.
            let partial = run.join("checkpoint.partial");
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
            while !partial.exists() && std::time::Instant::now() < deadline {
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
        } else {
            std::thread::sleep(std::time::Duration::from_millis(rng.random_range(0..1500)));
        }
        send("-KILL", &child);
        child.wait_with_output().unwrap();

        // What the crash left: every episode with a metrics row is in the (recovered) log, and
        // the checkpoint (or the `.old` a half-done save left) passes its checksums.
        let logged = episode_env_steps(&run).len();
        assert!(
            recorded_episodes(&run).len() >= logged,
            "round {round}: {logged} episodes logged, fewer recorded"
        );
        let state = checkpoint::read_state(&run.join("checkpoint")).unwrap();
        checkpoint::verify(&checkpoint::resolve(&run.join("checkpoint"))).unwrap();

        let budget = state.env_steps + 60;
        let out = pact(
            &["train", "--resume", "run", "--steps", &budget.to_string(), "--runtime", "sync"],
            dir.path(),
        );
        assert!(out.status.success(), "round {round}: {}", text(&out));
        let resumed = checkpoint::read_state(&run.join("checkpoint")).unwrap();
        assert!(
            resumed.env_steps >= budget && resumed.episodes > state.episodes,
            "round {round}: {state:?} -> {resumed:?}"
        );
        let steps = episode_env_steps(&run);
        assert!(
            steps.windows(2).all(|w| w[0] < w[1]),
            "round {round}: env steps go backwards: {steps:?}"
        );
        assert_eq!(
            steps.len() as u64,
            resumed.episodes,
            "round {round}: metrics rows and checkpoint disagree"
        );
        assert!(recorded_episodes(&run).len() as u64 >= resumed.episodes, "round {round}");
    }
}

/// Ctrl-C during the final evaluation: the training is already complete and saved, so the
/// run exits as interrupted (130) with its checkpoint, and report.json says it was stopped
/// and carries no evaluation.
#[test]
fn ctrl_c_during_the_final_evaluation_keeps_the_finished_training() {
    let dir = tempfile::tempdir().unwrap();
    let config = TINY
        .replace("max_env_steps = 120", "max_env_steps = 60")
        .replace("final_eval_episodes = 2", "final_eval_episodes = 100000")
        .replace("eval_interval_env_steps = 60", "eval_interval_env_steps = 0");
    let child = spawn_train(dir.path(), &config, &["--runtime", "sync"]);
    let run = dir.path().join("run");
    // The final checkpoint (at the budget) and a finished episode log: the evaluation is next.
    wait_for("training did not finish", || {
        checkpoint::read_state(&run.join("checkpoint")).is_ok_and(|s| s.env_steps >= 60)
            && pact::recording::read(&run.join("episodes.mcap"), false).is_ok()
    });
    std::thread::sleep(std::time::Duration::from_millis(500));
    send("-INT", &child);
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(130), "{}", text(&output));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["stopped_early"], true, "{report}");
    assert!(report["final_eval"].is_null(), "{report}");
    assert!(report["env_steps"].as_u64().unwrap() >= 60, "{report}");
}

/// Resident memory of a process, from /proc (Linux), in bytes.
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kb| kb * 1024)
}

/// The soak run (opt-in: `PACT_SOAK_MINUTES=60 cargo test --release --test training soak --
/// --ignored --nocapture`, default 60 minutes): a real async `pact train` on insertion with a
/// replay small enough to fill in the first minutes and a checkpoint every 2,000 env steps,
/// interrupted with Ctrl-C and resumed three times (four segments of a quarter each), its
/// resident memory sampled every 10 s. Each resume continues the counters where the last
/// checkpoint left them; once the buffers are full nothing grows: the peak of every later
/// stretch stays within 10% (and 32 MiB) of the peak of the first segment after its warm-up.
#[test]
#[ignore = "takes an hour; run by hand"]
fn soak_resident_memory_stays_flat() {
    const SEGMENTS: usize = 4;
    let minutes: f64 =
        std::env::var("PACT_SOAK_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(60.0);
    let segment_s = minutes * 60.0 / SEGMENTS as f64;
    let dir = tempfile::tempdir().unwrap();
    let config = "[training]\nreplay_capacity = 5000\nfinal_eval_episodes = 0\ncheckpoint_interval_env_steps = 2000\n";
    std::fs::write(dir.path().join("soak.toml"), config).unwrap();
    let mut peaks: Vec<(u64, u64)> = Vec::new();
    let mut env_steps = 0;
    for segment in 0..SEGMENTS {
        // Output to a file: a pipe nobody reads would fill and stall the run.
        let log = std::fs::File::create(dir.path().join(format!("segment-{segment}.log"))).unwrap();
        let mut command = Command::new(env!("CARGO_BIN_EXE_pact"));
        match segment {
            0 => command.args(["train", "--config", "soak.toml", "--run-dir", "run"]),
            _ => command.args(["train", "--resume", "run"]),
        };
        let child = command
            .args(["--steps", "100000000"])
            .current_dir(dir.path())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        let mut samples: Vec<(f64, u64)> = Vec::new();
        while started.elapsed().as_secs_f64() < segment_s {
            std::thread::sleep(std::time::Duration::from_secs(10));
            let rss = rss_bytes(child.id()).unwrap_or_else(|| {
                panic!("segment {segment}: pact train exited early; see its log")
            });
            let minute = started.elapsed().as_secs_f64() / 60.0;
            eprintln!(
                "soak: segment {segment} {minute:6.1} min  RSS {:7.1} MiB",
                rss as f64 / (1 << 20) as f64
            );
            samples.push((minute, rss));
        }
        send("-INT", &child);
        let status = child.wait_with_output().unwrap().status;
        assert_eq!(status.code(), Some(130), "segment {segment}: an interrupted run exits 130");
        let state = checkpoint::read_state(&dir.path().join("run/checkpoint")).unwrap();
        assert!(
            state.env_steps > env_steps,
            "segment {segment}: env steps {} after {env_steps}",
            state.env_steps
        );
        eprintln!(
            "soak: segment {segment} ends at {} env steps, {} learner steps",
            state.env_steps, state.learner_steps
        );
        env_steps = state.env_steps;
        // Warm-up: a segment's first fifth (start-up, loading or filling the replay).
        let warm: Vec<u64> =
            samples.iter().filter(|(m, _)| *m > segment_s / 60.0 / 5.0).map(|(_, r)| *r).collect();
        let (first, second) = warm.split_at(warm.len() / 2);
        peaks.push((*first.iter().max().unwrap(), *second.iter().max().unwrap()));
    }
    let reference = peaks[0].0;
    let allowed = (reference as f64 * 1.1) as u64 + (32 << 20);
    for (segment, (first, second)) in peaks.iter().enumerate() {
        assert!(
            first.max(second) <= &allowed,
            "RSS grew: segment {segment} peaks {first} B / {second} B against {reference} B in segment 0"
        );
    }
}
