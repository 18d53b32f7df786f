//! A person in the loop, without a person: recorded device input (keyboard bytes, gamepad
//! events) replayed through the same session, device readers and episode loop as a person's
//! live input, so the recordings must show exactly what the input did; and the keyboard typed
//! at a real pseudo-terminal during a training.

use std::path::Path;
use std::process::{Command, Output};

use pact::recording::Episode;
use pact::teleop::TakeoverReason;
use pact::teleop::gamepad::InputEvent;

#[path = "common/binary.rs"]
mod binary;
use binary::{pact, text};

fn header(device: &str) -> String {
    format!("{{\"format\":\"pact-device-events\",\"version\":1,\"device\":\"{device}\"}}\n")
}

/// A keyboard event file: (time s, keys typed then).
fn keys(lines: &[(f64, &str)]) -> String {
    let mut file = header("keyboard");
    for (t_s, typed) in lines {
        let typed = serde_json::to_string(typed).unwrap();
        file += &format!("{{\"t_s\":{t_s},\"text\":{typed}}}\n");
    }
    file
}

fn episodes(path: &Path) -> Vec<Episode> {
    pact::recording::read(path, false)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .episodes
}

/// The steps of `episode` where `f` holds.
fn steps_where(episode: &Episode, f: impl Fn(&pact::recording::StepRecord) -> bool) -> Vec<u32> {
    episode.steps.iter().filter(|s| f(s)).map(|s| s.step).collect()
}

/// `pact ARGS --operator person --device DEVICE --device-events EVENTS` in `dir`: the person's
/// input replayed from the event file EVENTS.
fn replayed(dir: &Path, device: &str, events: &str, args: &[&str]) -> Output {
    let mut all = args.to_vec();
    all.extend(["--operator", "person", "--device", device, "--device-events", events]);
    pact(&all, dir)
}

/// `pact ARGS` in `dir` with the keys `events` (seconds, bytes) replayed as the person's
/// keyboard (written to `keys.jsonl`).
fn replayed_keys(dir: &Path, events: &[(f64, &str)], args: &[&str]) -> Output {
    std::fs::write(dir.join("keys.jsonl"), keys(events)).unwrap();
    replayed(dir, "keyboard", "keys.jsonl", args)
}

/// What a short press training needs in `dir`: two scripted demonstrations (`demos.mcap`) and
/// a config of small networks and budgets (`tiny.toml`).
fn training_inputs(dir: &Path) {
    let out = pact(&["demo", "--task", "press", "--episodes", "2", "--out", "demos.mcap"], dir);
    assert!(out.status.success(), "{}", text(&out));
    std::fs::write(
        dir.join("tiny.toml"),
        "task = \"press\"\n[sac]\nhidden_dims = [16, 16]\nbatch_size = 16\n[training]\n\
         training_starts = 30\nfinal_eval_episodes = 1\neval_interval_env_steps = 100000\n\
         checkpoint_interval_env_steps = 100000\n[pact.progress]\ntrain_steps = 50\n",
    )
    .unwrap();
}

/// At 10 Hz the step that reads the device at session time t is t * 10; a key press lives
/// `keyboard.hold_ms` = 150 ms; a mark arriving by the tick that ends step k ends the episode
/// at step k.
#[test]
fn a_replayed_keyboard_demonstration_records_what_the_keys_did() {
    let dir = tempfile::tempdir().unwrap();
    let out = replayed_keys(
        dir.path(),
        &[
            // Attempt 1 (session steps 0-4): x marks it a failure at the tick reaching 0.5 s.
            (0.5, "x"),
            // Attempt 2 starts at session step 5: r (up) pressed at 1.0, 1.1 and 1.2 s is live
            // at session steps 10-13, its local steps 5-8.
            (1.0, "r"),
            (1.1, "r"),
            (1.2, "r"),
            // Space toggles the gripper from closed to open from session step 15 (local 10) on.
            (1.5, " "),
            // Enter: a success, ending at session step 19 (local 14).
            (2.0, "\r"),
        ],
        &["demo", "--task", "press", "--seed", "3", "--episodes", "1", "--out", "demo.mcap"],
    );
    let said = text(&out);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("you demonstrate"), "{said}");
    assert!(said.contains("failure    5 steps") && said.contains("kept 0/1"), "{said}");
    assert!(said.contains("kept 1/1"), "{said}");
    let recorded = episodes(&dir.path().join("demo.mcap"));
    assert_eq!(recorded.len(), 1, "only the successful attempt is kept");
    let episode = &recorded[0];
    assert!(episode.summary.success);
    assert_eq!(episode.steps.len(), 15);
    assert!(
        episode.steps.last().unwrap().terminated && episode.steps.last().unwrap().reward == 1.0
    );
    assert_eq!(steps_where(episode, |s| s.executed_action[2] == 0.5), vec![5, 6, 7, 8], "up");
    assert_eq!(
        steps_where(episode, |s| s.executed_action[2] != 0.0).len(),
        4,
        "no motion but the key's"
    );
    assert_eq!(steps_where(episode, |s| s.executed_action[6] == 1.0), (10..15).collect::<Vec<_>>());
    assert!(episode.steps.iter().all(|s| s.policy_action.is_none()), "a demonstration");
}

#[test]
fn a_replayed_gamepad_takes_over_and_its_start_button_marks_success() {
    let dir = tempfile::tempdir().unwrap();
    let record = |kind: u16, code: u16, value: i32| -> String {
        InputEvent { kind, code, value }.to_bytes().iter().map(|b| format!("{b:02x}")).collect()
    };
    let mut events = header("gamepad");
    for (t_s, hex) in [
        // Left stick fully forward (-y) at 1.0 s, back to rest at 1.5 s: dx = +1 on steps 10-14.
        (1.0, record(3, 0x01, -32768)),
        (1.5, record(3, 0x01, 0)),
        // Start down and up at 2.0 s: success, once.
        (2.0, record(1, 0x13b, 1) + &record(1, 0x13b, 0)),
    ] {
        events += &format!("{{\"t_s\":{t_s},\"hex\":\"{hex}\"}}\n");
    }
    std::fs::write(dir.path().join("pad.jsonl"), events).unwrap();
    let out = replayed(
        dir.path(),
        "gamepad",
        "pad.jsonl",
        &["demo", "--task", "press", "--episodes", "1", "--out", "demo.mcap"],
    );
    assert!(out.status.success(), "{}", text(&out));
    let episode = &episodes(&dir.path().join("demo.mcap"))[0];
    assert_eq!(episode.steps.len(), 20);
    assert!(episode.summary.success);
    assert_eq!(
        steps_where(episode, |s| (s.executed_action[0] - 1.0).abs() < 1e-9),
        (10..15).collect::<Vec<_>>()
    );
}

#[test]
fn replayed_keys_take_over_a_training_exactly_where_they_were_pressed() {
    let dir = tempfile::tempdir().unwrap();
    training_inputs(dir.path());
    // w (+x) pressed every 0.1 s from 2.0 to 2.4 s: live at session steps 20-25; released,
    // the person keeps the arm for person.handback_hold_s = 0.5 s (steps 26-30, holding
    // still); the policy has it back from step 31.
    let out = replayed_keys(
        dir.path(),
        &[(2.0, "w"), (2.1, "w"), (2.2, "w"), (2.3, "w"), (2.4, "w")],
        &[
            "train",
            "--config",
            "tiny.toml",
            "--demos",
            "demos.mcap",
            "--runtime",
            "sync",
            "--steps",
            "60",
            "--out",
            "run",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let recorded = episodes(&dir.path().join("run/episodes.mcap"));
    let first = &recorded[0];
    assert!(first.steps.len() > 31, "{} steps", first.steps.len());
    assert_eq!(steps_where(first, |s| s.intervention), (20..31).collect::<Vec<_>>());
    assert_eq!(steps_where(first, |s| s.takeover_start), vec![20]);
    assert_eq!(first.steps[20].takeover_reason, Some(TakeoverReason::Person));
    assert_eq!(
        steps_where(first, |s| s.intervention && s.executed_action[0] == 0.5),
        (20..26).collect::<Vec<_>>()
    );
    assert!(
        first.steps[26..31].iter().all(|s| s.executed_action[..6] == [0.0; 6]),
        "holding still until the hold time has passed"
    );
    assert_eq!(first.summary.takeovers, 1);
    assert!(recorded[1..].iter().all(|e| e.summary.takeovers == 0), "no input, no takeover");

    // The trained policy evaluated under the person: Enter ends the first episode a success
    // at step 9; in the second (from session step 10) w takes over at its step 5, and n
    // resets it at its step 19. A success after a takeover would not be the policy's.
    let events = keys(&[(1.0, "\r"), (1.5, "w"), (3.0, "n")]);
    std::fs::write(dir.path().join("judge.jsonl"), events).unwrap();
    let out = replayed(
        dir.path(),
        "keyboard",
        "judge.jsonl",
        &["eval", "--checkpoint", "run", "--episodes", "2", "--record", "eval.mcap"],
    );
    let said = text(&out);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("success rate 50.0% (1/2)"), "{said}");
    assert!(said.contains("the person took over in 1 episode"), "{said}");
    let judged = episodes(&dir.path().join("eval.mcap"));
    assert_eq!((judged[0].steps.len(), judged[0].summary.success), (10, true));
    assert_eq!(steps_where(&judged[1], |s| s.takeover_start), vec![5]);
    assert_eq!(judged[1].steps.len(), 20);
    assert!(judged[1].steps.last().unwrap().truncated && !judged[1].summary.success);
}

#[test]
fn device_options_need_a_person_and_bad_event_files_are_refused_with_their_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact(&["demo", "--device-events", "keys.jsonl"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("--device-events is the person's: it needs --operator person"),
        "{}",
        text(&out)
    );
    std::fs::write(
        dir.path().join("bad.jsonl"),
        header("keyboard") + "{\"t_s\":-2,\"text\":\"w\"}\n",
    )
    .unwrap();
    let out = replayed(dir.path(), "keyboard", "bad.jsonl", &["demo", "--out", "d.mcap"]);
    assert!(!out.status.success());
    assert!(text(&out).contains("bad.jsonl:2: t_s must be seconds"), "{}", text(&out));
    let out = pact(
        &["train", "--operator", "person", "--actors", "2", "--device", "keyboard"],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(text(&out).contains("a person supervises one actor"), "{}", text(&out));
    let out = pact(&["report", "--quick", "--operator", "person"], dir.path());
    assert!(!out.status.success() && text(&out).contains("runs unattended"), "{}", text(&out));
    let out =
        pact(&["train", "--operator", "person", "--device", "keyboard", "--view"], dir.path());
    assert!(!out.status.success() && text(&out).contains("add --runtime sync"), "{}", text(&out));
    std::fs::write(dir.path().join("none.jsonl"), header("keyboard")).unwrap();
    let out = replayed(
        dir.path(),
        "keyboard",
        "none.jsonl",
        &["demo", "--view", "--robot", "a1x-emulated", "--out", "v.mcap"],
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains("--view needs the viewer")
            || text(&out).contains("it needs --robot sim"),
        "{}",
        text(&out)
    );
}

/// The keyboard at a real terminal: `pact train --operator person --device keyboard` with a
/// pseudo-terminal on its standard input, keys typed in bursts while it trains in real time.
/// Where the bytes land depends on the wall clock, so this checks what must hold wherever
/// they land: the steps a person took over are interventions by the person, moving +x while
/// a key was live and holding still after it, and the policy acted elsewhere.
#[cfg(target_os = "linux")]
#[test]
fn keys_typed_at_a_pseudo_terminal_take_over_a_training() {
    use std::io::Write;
    use std::os::fd::FromRawFd;
    let dir = tempfile::tempdir().unwrap();
    training_inputs(dir.path());
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two new descriptors into the integers given; the name, termios
    // and window size pointers may be null.
    let opened = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(opened, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors are fresh from openpty and owned here from now on.
    let (mut terminal, stdin) =
        unsafe { (std::fs::File::from_raw_fd(master), std::fs::File::from_raw_fd(slave)) };
    let mut child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args([
            "train",
            "--config",
            "tiny.toml",
            "--operator",
            "person",
            "--device",
            "keyboard",
            "--demos",
            "demos.mcap",
            "--runtime",
            "sync",
            "--steps",
            "120",
            "--out",
            "run",
        ])
        .current_dir(dir.path())
        .stdin(stdin)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A 1 s burst of w (the terminal's key repeat, 30 a second) every 3 s until it exits.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    let mut tick = 0u64;
    while child.try_wait().unwrap().is_none() {
        assert!(std::time::Instant::now() < deadline, "the training did not finish");
        if tick % 90 < 30 {
            let _ = terminal.write_all(b"w");
        }
        tick += 1;
        std::thread::sleep(std::time::Duration::from_millis(33));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let recorded = episodes(&dir.path().join("run/episodes.mcap"));
    let steps: Vec<_> = recorded.iter().flat_map(|e| &e.steps).collect();
    let taken: Vec<_> = steps.iter().filter(|s| s.intervention).collect();
    assert!(!taken.is_empty(), "no key took over");
    assert!(taken.iter().any(|s| s.executed_action[0] == 0.5), "moving +x while a key was live");
    assert!(
        taken.iter().all(|s| s.executed_action[0] == 0.5 || s.executed_action[..6] == [0.0; 6]),
        "the person's steps move as the key says or hold still"
    );
    assert!(
        steps
            .iter()
            .filter(|s| s.takeover_start)
            .all(|s| s.takeover_reason == Some(TakeoverReason::Person))
    );
    assert!(steps.iter().any(|s| !s.intervention), "the policy acted between the bursts");
}

#[test]
fn a_replay_that_ends_paused_stops_the_run_instead_of_waiting_forever() {
    let dir = tempfile::tempdir().unwrap();
    // p at 0.5 s pauses (from session step 5 on); p at 1.0 s resumes; p at 2.0 s pauses for
    // good: the recorded session ended there.
    let out = replayed_keys(
        dir.path(),
        &[(0.5, "p"), (1.0, "p"), (2.0, "p")],
        &["demo", "--task", "press", "--episodes", "1", "--out", "demo.mcap"],
    );
    assert_eq!(out.status.code(), Some(130), "{}", text(&out));
    assert!(text(&out).contains("interrupted"), "{}", text(&out));
    assert!(text(&out).contains("ended while paused"), "{}", text(&out));
    assert!(
        episodes(&dir.path().join("demo.mcap")).is_empty(),
        "the unfinished episode is dropped"
    );
}

/// The real-arm path (A1X driver, CAN frames, safety layer) against the emulated arm: the same
/// session around it. The reset holds the arm at its start pose until the person's first Enter
/// says the objects are arranged; then their keys move the arm and the next Enter ends the
/// demonstration. Had the first Enter not been taken by the arrangement, it would have ended
/// the episode at step 9 before any key moved the arm.
#[test]
fn a_person_demonstrates_on_the_emulated_arm_through_the_same_session() {
    let dir = tempfile::tempdir().unwrap();
    let out = replayed_keys(
        dir.path(),
        &[(1.0, "\r"), (1.3, "r"), (1.4, "r"), (2.0, "\r")],
        &["demo", "--robot", "a1x-emulated", "--episodes", "1", "--out", "demo.mcap"],
    );
    assert!(out.status.success(), "{}", text(&out));
    let episode = &episodes(&dir.path().join("demo.mcap"))[0];
    assert_eq!(episode.steps.len(), 10, "Enter at 1.0 s ends it at step 9");
    assert!(episode.summary.success);
    assert_eq!(steps_where(episode, |s| s.executed_action[2] == 0.5), vec![3, 4, 5]);
    let rise =
        episode.steps[6].tcp_in_base.position_m[2] - episode.steps[3].tcp_in_base.position_m[2];
    assert!(rise > 0.005, "the emulated arm moved up {rise} m");
}

/// A start that waits for the objects to be arranged holds until the person says so: a replay
/// that ends before that stops the run (as Ctrl-C would have), with nothing recorded and the
/// reason said.
#[test]
fn a_reset_waits_for_the_person_to_arrange_the_objects() {
    let dir = tempfile::tempdir().unwrap();
    // Motion, failure and reset keys do not start the episode; only success does.
    let out = replayed_keys(
        dir.path(),
        &[(0.2, "r"), (0.4, "x"), (0.6, "n")],
        &["demo", "--robot", "a1x-emulated", "--episodes", "1", "--out", "demo.mcap"],
    );
    assert_eq!(out.status.code(), Some(130), "{}", text(&out));
    let said = text(&out);
    assert!(said.contains("the arm holds at its start pose: arrange the board"), "{said}");
    assert!(said.contains("ended before the objects were arranged"), "{said}");
    assert!(episodes(&dir.path().join("demo.mcap")).is_empty());
}
