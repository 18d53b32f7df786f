//! The `pact` binary end to end: the commands a user types, and the errors they see.

use std::path::Path;
use std::process::Command;

#[path = "common/binary.rs"]
mod binary;
use binary::{pact, text};

#[test]
fn demo_then_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(
        &["demo", "--task", "insertion", "--episodes", "3", "--seed", "0", "--out", "demos.mcap"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("operator success rate: 3/3"), "{}", text(&out));

    let out = pact(&["inspect", "demos.mcap"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let report = text(&out);
    assert!(report.contains("3 episodes") && report.contains("3 successes (100.0%)"), "{report}");
    assert!(report.contains("task insertion"), "{report}");

    // The same --out again is refused rather than overwritten.
    let out = pact(&["demo", "--episodes", "1", "--out", "demos.mcap"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("already exists"), "{}", text(&out));

    // Exported for LeRobot beside the recording; again only with --force.
    let out = pact(&["export", "demos.mcap"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("3 episodes") && text(&out).contains("LeRobotDataset v3.0"),
        "{}",
        text(&out)
    );
    assert!(dir.path().join("demos/meta/info.json").is_file());
    let out = pact(&["export", "demos.mcap"], dir.path());
    assert!(!out.status.success() && text(&out).contains("--force"), "{}", text(&out));
    assert!(pact(&["export", "demos.mcap", "--force"], dir.path()).status.success());
}

#[test]
fn without_out_a_fresh_file_is_chosen_each_time() {
    let dir = tempfile::tempdir().unwrap();
    for _ in 0..2 {
        let out = pact(&["demo", "--episodes", "1"], dir.path());
        assert!(out.status.success(), "{}", text(&out));
    }
    assert!(dir.path().join("runs/insertion-demos.mcap").exists());
    assert!(dir.path().join("runs/insertion-demos-1.mcap").exists());
}

#[test]
fn a_biased_rollout_shows_the_handover() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        pact(&["rollout", "--policy", "biased", "--episodes", "1", "--out", "r.mcap"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("takeover at step"), "{}", text(&out));
    let out = pact(&["inspect", "r.mcap", "--episode", "0"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let shown = text(&out);
    // That episode only, each takeover with its reason, the TCP per step.
    assert!(shown.contains("episode 0, step by step") && !shown.contains("successes ("), "{shown}");
    let take = shown
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some("TAKE"))
        .unwrap_or_else(|| panic!("{shown}"));
    assert!(["away", "stall", "force", "grasp"].iter().any(|r| take.contains(r)), "{take}");
    let out = pact(&["inspect", "r.mcap", "--episode", "7"], dir.path());
    assert!(
        !out.status.success() && text(&out).contains("has no episode 7 (1 episode)"),
        "{}",
        text(&out)
    );
}

#[test]
fn config_show_prints_a_config_that_reads_back_and_completions_print() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(&["config", "show", "--task", "press", "--seed", "4"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let shown = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(shown.contains("seed = 4  # set by the command line; shared default 0"), "{shown}");
    std::fs::write(dir.path().join("shown.toml"), &shown).unwrap();
    let again = pact(&["config", "show", "--config", "shown.toml"], dir.path());
    assert!(again.status.success(), "{}", text(&again));
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("seed = 4  # set by shown.toml"),
        "{}",
        text(&again)
    );
    let out = pact(&["completions", "bash"], dir.path());
    assert!(
        out.status.success() && String::from_utf8_lossy(&out.stdout).contains("_pact()"),
        "{}",
        text(&out)
    );
    // The version names the sources the binary was built from, as every run records them.
    let out = pact(&["--version"], dir.path());
    let revision = pact::util::SOURCE_REVISION;
    assert!(!revision.is_empty());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("pact {} ({revision})", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn an_unknown_config_key_is_an_error_naming_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.toml"), "[operator]\nreaction_delay = 3\n").unwrap();
    let out = pact(&["demo", "--config", "bad.toml", "--episodes", "1"], dir.path());
    assert!(!out.status.success());
    let message = text(&out);
    assert!(message.contains("reaction_delay") && message.contains("bad.toml"), "{message}");
}

#[test]
fn unknown_tasks_and_state_runs_of_unmeasured_tasks_on_the_arm_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(&["demo", "--task", "juggling"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("'juggling'") && text(&out).contains("pick-place"),
        "{}",
        text(&out)
    );
    let out =
        pact(&["train", "--task", "pick", "--robot", "a1x-emulated", "--steps", "10"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("task `pick` on the arm is seen by its cameras only")
            && text(&out).contains("--obs pixels"),
        "{}",
        text(&out)
    );
}

#[test]
fn every_task_records_demonstrations_from_its_embedded_config() {
    let dir = tempfile::tempdir().unwrap();
    for task in ["press", "pick", "pick-place", "assembly"] {
        let file = format!("{task}.mcap");
        let out = pact(&["demo", "--task", task, "--episodes", "2", "--out", &file], dir.path());
        assert!(out.status.success(), "{task}: {}", text(&out));
        let out = pact(&["inspect", &file], dir.path());
        assert!(text(&out).contains(&format!("task {task}")), "{}", text(&out));
    }
}

#[test]
fn a_corrupt_recording_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("junk.mcap"), b"\x89MCAP0\r\n garbage").unwrap();
    let out = pact(&["inspect", "junk.mcap"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("junk.mcap"), "{}", text(&out));
    let out = pact(&["export", "junk.mcap", "--out", "set"], dir.path());
    assert!(!out.status.success() && text(&out).contains("junk.mcap"), "{}", text(&out));
    assert!(
        !dir.path().join("set").exists() && !dir.path().join(".set.partial").exists(),
        "no dataset from a corrupt file"
    );
}

#[test]
fn ctrl_c_during_a_demo_saves_a_complete_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["demo", "--episodes", "100000", "--out", "interrupted.mcap"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until a few episodes are on disk (each attempt's line comes after its episode is
    // written), then interrupt as a person would.
    let stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut lines = std::io::BufRead::lines(stdout).map_while(Result::ok);
    let attempts =
        lines.by_ref().filter(|line| line.trim_start().starts_with("attempt")).take(3).count();
    assert_eq!(attempts, 3, "the demo recorded nothing");
    let status = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    // Read on to the end: a closed pipe would end the demo by itself.
    lines.for_each(drop);
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(130), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stderr).contains("complete demonstrations saved"));
    assert!(!String::from_utf8_lossy(&output.stderr).contains(" 0 complete"));
    // The file was finished properly: it reads without recovery.
    let out = pact(&["inspect", "interrupted.mcap"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
}

#[test]
fn teleop_names_the_missing_device_and_a1x_names_the_missing_feature() {
    let dir = tempfile::tempdir().unwrap();
    let devices =
        pact::teleop::spacemouse::discover(Path::new("/sys/class/hidraw")).unwrap_or_default();
    let out = pact(
        &["teleop", "--device", "spacemouse", "--robot", "sim", "--seconds", "0.5"],
        dir.path(),
    );
    if devices.is_empty() {
        assert!(!out.status.success());
        assert!(text(&out).contains("/sys/class/hidraw"), "{}", text(&out));
    } else {
        assert!(out.status.success(), "a SpaceMouse is plugged in: {}", text(&out));
    }
    if !cfg!(feature = "socketcan") {
        let out =
            pact(&["train", "--robot", "a1x", "--steps", "10", "--run-dir", "run"], dir.path());
        assert!(!out.status.success());
        assert!(text(&out).contains("--features socketcan"), "{}", text(&out));
    }
}

#[cfg(feature = "render")]
#[test]
fn render_writes_both_cameras_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(
        &["render", "--task", "pick", "--every", "40", "--size", "64", "--out", "frames"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    for camera in ["wrist", "side"] {
        let frame = image::open(dir.path().join(format!("frames/{camera}-0000.png"))).unwrap();
        assert_eq!((frame.width(), frame.height()), (64, 64));
    }
    assert!(text(&out).contains("frames/s per camera"), "{}", text(&out));
    // The state the episode ended in is written too, whatever --every skipped.
    let said = text(&out);
    let ended: usize = said
        .split("episode ended at step ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{said}"));
    for camera in ["wrist", "side"] {
        assert!(dir.path().join(format!("frames/{camera}-{ended:04}.png")).is_file(), "{said}");
    }
    let out = pact(&["render", "--every", "0"], dir.path());
    assert!(!out.status.success() && text(&out).contains("--every"), "{}", text(&out));
}

/// `train --obs pixels` end to end on a tiny budget: the keypoint encoder pretrained once by
/// `encoder pretrain` into the cache and found there by `train`, kept in the run and its
/// checkpoint; the episode log reads back (and `progress inspect` runs the pixel progress model
/// on its frames), and `eval` runs the checkpoint through the same encoder. The principal
/// components are fitted on the demos' frames instead when asked. --demos and --resume with
/// --obs are refused.
#[cfg(feature = "render")]
#[test]
fn train_and_eval_on_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let config = "[training]\ndemo_episodes = 2\ntraining_starts = 20\neval_interval_env_steps = 0\nfinal_eval_episodes = 1\n\
                  [vision]\nimage_size_px = 32\npolicy_components = 4\nencoder_cache_dir = \"cache\"\n\
                  [vision.pretrain]\ntasks = [\"press\", \"pick\"]\ndemos_per_task = 1\nrollouts_per_task = 1\n\
                  [vision.keypoints]\nkeypoints = 4\nhidden_dim = 8\ntarget_size_px = 8\ntrain_steps = 20\nbatch_size = 8\n\
                  [pact.progress]\ntrain_steps = 20\n";
    std::fs::write(dir.path().join("tiny.toml"), config).unwrap();
    let out = pact(&["encoder", "pretrain", "--config", "tiny.toml"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let report = text(&out);
    assert!(
        report.contains("filmed press")
            && report.contains("filmed pick")
            && report.contains("reconstruction error"),
        "{report}"
    );
    let entries: Vec<_> = std::fs::read_dir(dir.path().join("cache/encoders"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(entries.len(), 1, "{entries:?}");
    for file in ["keypoints.safetensors", "pretrain.json", "keypoints-insertion.png"] {
        assert!(entries[0].join(file).is_file(), "{file}");
    }
    let again = pact(&["encoder", "pretrain", "--config", "tiny.toml"], dir.path());
    assert!(
        again.status.success() && text(&again).contains("already pretrained"),
        "{}",
        text(&again)
    );
    let out = pact(
        &["train", "--config", "tiny.toml", "--obs", "pixels", "--steps", "40", "--run-dir", "run"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let report = text(&out);
    // 32 px: a 4 x 4 block-2 map; 2 cameras x 4 keypoints x (x, y).
    assert!(report.contains("(cached)") && report.contains("16 features per state"), "{report}");
    for file in ["run/pixel_encoder.json", "run/checkpoint/pixel_encoder.json"] {
        assert!(dir.path().join(file).is_file(), "{file}");
    }
    let out = pact(&["inspect", "run/episodes.mcap"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    // The pixel progress model reads an episode's frames back from the log's camera channels.
    let out = pact(
        &["progress", "inspect", "run/episodes.mcap", "--model", "run", "--out", "curve.png"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(dir.path().join("curve.png").is_file());
    let out = pact(&["eval", "--checkpoint", "run", "--episodes", "1"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("success rate"), "{}", text(&out));
    // Principal components instead: 32 px gives a 1 x 1 last map, so 2 cameras x 4 components.
    // And a pixel budget of its own (training.pixel_max_env_steps) in place of max_env_steps.
    let components = config
        .replace("policy_components = 4", "policy_components = 4\npolicy_features = \"components\"")
        .replace("[training]\n", "[training]\npixel_max_env_steps = 25\n");
    std::fs::write(dir.path().join("components.toml"), components).unwrap();
    let out = pact(
        &["train", "--config", "components.toml", "--obs", "pixels", "--run-dir", "pc"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("8 principal-component features per state"), "{}", text(&out));
    let resolved = std::fs::read_to_string(dir.path().join("pc/config.toml")).unwrap();
    assert!(resolved.contains("\nmax_env_steps = 25\n"), "{resolved}");
    // Both runs' curves in one figure; their configs differ, so each is its own line.
    let out = pact(&["plot", "run", "pc", "--out", "curves.png"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("insertion pact (config 1), 1 run")
            && text(&out).contains("insertion pact (config 2), 1 run"),
        "{}",
        text(&out)
    );
    assert!(std::fs::read(dir.path().join("curves.png")).unwrap().starts_with(b"\x89PNG"));
    let out = pact(&["plot", "run", "pc", "--out", "curves.png"], dir.path());
    assert!(!out.status.success() && text(&out).contains("--force"), "{}", text(&out));
    // The metrics went to TensorBoard too.
    assert!(std::fs::read_dir(dir.path().join("run/tensorboard")).unwrap().count() >= 1);
    let out = pact(
        &["train", "--obs", "pixels", "--demos", "run/demos.mcap", "--run-dir", "again"],
        dir.path(),
    );
    assert!(!out.status.success() && text(&out).contains("--demos"), "{}", text(&out));
    let out = pact(&["train", "--obs", "state", "--resume", "run"], dir.path());
    assert!(!out.status.success() && text(&out).contains("--obs"), "{}", text(&out));
}

/// `pact progress train --obs pixels`: demonstrations recorded with the cameras, the model
/// fitted on their residual image features and proprioception, its fit reported on held-out
/// demos; a --demos file (no frames it can read) is refused.
#[cfg(feature = "render")]
#[test]
fn progress_train_on_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let config =
        "[demo]\nepisodes = 3\n[vision]\nimage_size_px = 32\n[pact.progress]\ntrain_steps = 50\n";
    std::fs::write(dir.path().join("tiny.toml"), config).unwrap();
    let out = pact(
        &[
            "progress",
            "train",
            "--task",
            "press",
            "--config",
            "tiny.toml",
            "--obs",
            "pixels",
            "--holdout",
            "1",
            "--out",
            "model",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let report = text(&out);
    assert!(
        report.contains("encoded") && report.contains("pixel progress model: 2 demonstrations"),
        "{report}"
    );
    assert!(report.contains("held-out demos: Spearman"), "{report}");
    assert!(dir.path().join("model/progress_model.bpk").exists());
    let out = pact(
        &["progress", "train", "--obs", "pixels", "--demos", "model/demos.mcap", "--out", "again"],
        dir.path(),
    );
    assert!(!out.status.success() && text(&out).contains("--demos"), "{}", text(&out));
}

#[cfg(not(feature = "viewer"))]
#[test]
fn view_without_the_viewer_feature_says_how_to_get_it() {
    let dir = tempfile::tempdir().unwrap();
    for args in [&["view", "--task", "press"][..], &["teleop", "--view", "--seconds", "1"][..]] {
        let out = pact(args, dir.path());
        assert!(!out.status.success(), "{args:?}");
        assert!(text(&out).contains("--features viewer"), "{args:?}: {}", text(&out));
    }
}

#[test]
fn view_refuses_a_non_positive_speed_and_a_replay_of_a_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(&["view", "--speed", "0"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("--speed must be a positive number"), "{}", text(&out));
    let out = pact(&["view", "--episode", "1"], dir.path());
    assert!(!out.status.success(), "--episode needs --replay");
}

/// What no retry mends ends `pact actor` and `pact learner` at once, before any work, with what
/// is wrong: the learner URL, the token, files that never end, a port in use, a bad
/// certificate. None of these needs a learner to be up.
#[test]
fn permanent_link_errors_end_at_once_naming_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let token = "a-token-of-the-run";
    let long_token = "x".repeat(20_000);
    let fails = |args: &[&str], says: &str| {
        let started = std::time::Instant::now();
        let out = pact(args, dir.path());
        assert!(!out.status.success(), "{args:?}: {}", text(&out));
        assert!(text(&out).contains(says), "{args:?}: {}", text(&out));
        assert!(!text(&out).contains("panicked"), "{}", text(&out));
        // Refused up front: no backoff, no demonstrations.
        assert!(started.elapsed() < std::time::Duration::from_secs(30), "{args:?}");
    };
    for (url, says) in [
        ("localhost:50051", "no scheme: write http://localhost:50051"),
        ("ftp://127.0.0.1:21", "the scheme is `ftp`"),
        ("http://127.0.0.1:99999", "port 99999 is not in 1..=65535"),
    ] {
        fails(&["actor", "--learner", url, "--token", token], says);
    }
    let url = "http://127.0.0.1:9";
    fails(&["actor", "--learner", url, "--token", &long_token], "at most 1024 fit");
    if Path::new("/dev/zero").exists() {
        let limit = "longer than the 64 KiB this file may be";
        fails(&["actor", "--learner", url, "--token-file", "/dev/zero"], limit);
        fails(&["train", "--config", "/dev/zero"], "longer than the 1 MiB this file may be");
    }
    // Each cause once.
    let out = pact(&["train", "--config", "missing.toml"], dir.path());
    assert_eq!(text(&out).matches("(os error 2)").count(), 1, "{}", text(&out));

    // The learner binds (and reads its certificate) before anything else: a failure leaves no
    // run directory behind.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let listen = taken.local_addr().unwrap().to_string();
    let learner = |extra: &[&str], says: &str| {
        let mut args = vec!["learner", "--listen", &listen, "--token", token, "--run-dir", "run"];
        args.extend_from_slice(extra);
        fails(&args, says);
        assert!(!dir.path().join("run").exists(), "{args:?} left a run directory");
    };
    learner(&[], &format!("cannot listen on {listen}"));
    std::fs::write(dir.path().join("bad.pem"), "not a certificate").unwrap();
    drop(taken);
    let bad = ["--tls-cert", "bad.pem", "--tls-key", "bad.pem"];
    learner(&bad, "--tls-cert bad.pem: no PEM certificate");
}

/// A first start that fails before its first checkpoint leaves a directory that a rerun, or
/// a resume, takes without `--force`, keeping what the failed start wrote.
#[test]
fn a_start_that_failed_before_its_first_checkpoint_can_be_run_again() {
    let dir = tempfile::tempdir().unwrap();
    let failing = ["train", "--task", "pick", "--robot", "a1x-emulated", "--run-dir", "run"];
    let out = pact(&failing, dir.path());
    assert!(text(&out).contains("seen by its cameras only"), "{}", text(&out));
    // What the failed start left, plus a record a longer failed start would have written.
    std::fs::write(dir.path().join("run/metrics.jsonl"), "{}\n").unwrap();
    for args in [&failing[..], &["train", "--resume", "run"]] {
        let out = pact(args, dir.path());
        let said = text(&out);
        assert!(!said.contains("already holds a run") && !said.contains("state.json"), "{said}");
        assert!(said.contains("seen by its cameras only"), "{said}");
    }
    let out = pact(&failing, dir.path());
    assert!(!text(&out).contains("already holds a run"), "{}", text(&out));
    // The record was moved aside once, never deleted.
    assert!(dir.path().join("run-unstarted/metrics.jsonl").is_file());
}

#[test]
fn a_missing_or_altered_plan_is_a_clear_error_and_collect_takes_no_grid_options() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(&["report", "--collect", "nowhere"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("make a plan with `pact report --plan nowhere`"), "{}", text(&out));
    let out = pact(&["report", "--collect", "plan", "--tasks", "press"], dir.path());
    assert!(!out.status.success() && text(&out).contains("cannot be used with"), "{}", text(&out));
    let out = pact(&["report", "--plan", "plan", "--out", "elsewhere"], dir.path());
    assert!(!out.status.success() && text(&out).contains("cannot be used with"), "{}", text(&out));
    // A grid with no runs is refused rather than planned as an empty array.
    let out = pact(
        &["report", "--tasks", "press", "--algos", "pact-no-correction", "--plan", "plan"],
        dir.path(),
    );
    assert!(!out.status.success() && text(&out).contains("no runs"), "{}", text(&out));

    let plan = ["report", "--quick", "--tasks", "press", "--algos", "pact", "--plan", "plan"];
    let out = pact(&plan, dir.path());
    assert!(out.status.success() && text(&out).contains("2 runs planned"), "{}", text(&out));
    let path = dir.path().join("plan/plan.json");
    let original = std::fs::read_to_string(&path).unwrap();
    for (altered, named) in [
        (original.replacen('{', "{\"shell\": \"rm -rf /\",", 1), "unknown field `shell`"),
        (original.replace("\"seeds\": 2", "\"seeds\": 0"), "positive"),
        (original.replace("\"runs\": 2", "\"runs\": 3"), "the plan holds 3 runs"),
        (original[..original.len() / 2].to_string(), "is not a plan"),
    ] {
        std::fs::write(&path, &altered).unwrap();
        let out = pact(&["report", "--collect", "plan"], dir.path());
        assert!(!out.status.success(), "{altered}");
        assert!(text(&out).contains("plan.json") && text(&out).contains(named), "{}", text(&out));
    }
    // A commands.txt that lost a line no longer matches its plan.
    std::fs::write(&path, &original).unwrap();
    let commands = dir.path().join("plan/commands.txt");
    let text_of = std::fs::read_to_string(&commands).unwrap();
    std::fs::write(&commands, text_of.lines().next().unwrap()).unwrap();
    let out = pact(&["report", "--collect", "plan"], dir.path());
    assert!(
        !out.status.success() && text(&out).contains("holds 1 line but the plan 2 runs"),
        "{}",
        text(&out)
    );
}

#[test]
fn plot_refuses_one_run_named_twice() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("run")).unwrap();
    let out = pact(&["plot", "run", "./run"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("is named twice"), "{}", text(&out));
}

#[test]
fn progress_inspect_keeps_an_existing_picture_without_force() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("mine.png"), "not to be lost").unwrap();
    let args = ["progress", "inspect", "r.mcap", "--model", "m", "--out", "mine.png"];
    let out = pact(&args, dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("mine.png already exists; pass --force"), "{}", text(&out));
    assert_eq!(std::fs::read_to_string(dir.path().join("mine.png")).unwrap(), "not to be lost");
}

/// `pact inspect RUN_DIR` reads a resumed run's episode logs as one: each episode once, the
/// later log's record of an episode logged twice.
#[test]
fn inspect_reads_a_runs_episode_logs_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let first = pact(&["rollout", "--episodes", "2", "--out", "run/episodes.mcap"], dir.path());
    assert!(first.status.success(), "{}", text(&first));
    let args = ["rollout", "--episodes", "3", "--seed", "5", "--out", "run/episodes-1.mcap"];
    assert!(pact(&args, dir.path()).status.success());
    let out = pact(&["inspect", "run"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("\n3 episodes, "), "{}", text(&out));
    let later = pact(&["inspect", "run/episodes-1.mcap"], dir.path());
    let seeds = |t: &str| -> Vec<String> {
        t.lines()
            .filter_map(|l| l.split_whitespace().nth(1).map(str::to_string))
            .filter(|s| s.len() > 5 && s.chars().all(|c| c.is_ascii_digit()))
            .collect()
    };
    assert_eq!(seeds(&text(&out)), seeds(&text(&later)), "the later log's records");
    let empty = pact(&["inspect", "."], dir.path());
    assert!(text(&empty).contains("holds no episode log"), "{}", text(&empty));
}
