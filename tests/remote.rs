//! `pact learner` and `pact actor` as real processes on loopback, and the faults the link
//! must survive: an actor killed mid-episode, the learner killed (mid-run, as the run ends,
//! under a real arm's actor acting on) and restarted from its checkpoint, a stalled learner,
//! a wrong token, a TLS actor of a plaintext learner, a spool of another run, silent
//! connections past the learner's limit, a second actor with a live actor's id.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const TOKEN: &str = "loopback-test-token";

/// Small networks and budgets; a checkpoint every 60 env steps so a restarted learner has one.
const TINY: &str = r#"
[sac]
hidden_dims = [16, 16]
batch_size = 16

[training]
max_env_steps = 480
training_starts = 30
demo_episodes = 2
final_eval_episodes = 2
param_sync_interval = 10
checkpoint_interval_env_steps = 60
eval_interval_env_steps = 100000
eval_episodes = 2

[pact.progress]
train_steps = 100
"#;

/// `TINY`'s `training.max_env_steps`.
const TINY_MAX_ENV_STEPS: u64 = 480;

struct Fixture {
    dir: tempfile::TempDir,
    port: u16,
}

impl Fixture {
    fn new(config: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("tiny.toml"), config).unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        Self { dir, port }
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn run_dir(&self) -> PathBuf {
        self.path().join("run")
    }

    /// Spawns `pact <args>`, its stdout and stderr into `<log>.out` and `<log>.err`.
    fn spawn(&self, log: &str, args: &[&str]) -> Child {
        let out = std::fs::File::create(self.path().join(format!("{log}.out"))).unwrap();
        let err = std::fs::File::create(self.path().join(format!("{log}.err"))).unwrap();
        Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(args)
            .current_dir(self.path())
            .env("RUST_LOG", "info")
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err))
            .spawn()
            .unwrap()
    }

    fn learner(&self, log: &str, extra: &[&str]) -> Child {
        let listen = format!("127.0.0.1:{}", self.port);
        let mut args = vec!["learner", "--listen", &listen, "--token", TOKEN];
        args.extend_from_slice(extra);
        self.spawn(log, &args)
    }

    fn fresh_learner(&self) -> Child {
        self.learner(
            "learner",
            &["--task", "insertion", "--config", "tiny.toml", "--run-dir", "run"],
        )
    }

    fn actor(&self, log: &str, token: &str, extra: &[&str]) -> Child {
        let url = format!("http://127.0.0.1:{}", self.port);
        let mut args = vec!["actor", "--learner", &url, "--token", token, "--spool", "spool"];
        args.extend_from_slice(extra);
        self.spawn(log, &args)
    }

    /// The logs of every process spawned here but `except`'s.
    fn other_logs(&self, except: &str) -> String {
        let mut names: Vec<String> = std::fs::read_dir(self.path())
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix(".out").map(str::to_string))
            .filter(|name| name != except)
            .collect();
        names.sort();
        names.iter().map(|name| self.log(name)).collect::<Vec<_>>().join("\n")
    }

    fn log(&self, log: &str) -> String {
        let read = |ext: &str| {
            std::fs::read_to_string(self.path().join(format!("{log}.{ext}"))).unwrap_or_default()
        };
        format!("--- {log} stdout ---\n{}\n--- {log} stderr ---\n{}", read("out"), read("err"))
    }

    /// (actor, its episode index) of every episode row in the learner's metrics, in order.
    fn episode_rows(&self) -> Vec<(u32, u64)> {
        let text =
            std::fs::read_to_string(self.run_dir().join("metrics.jsonl")).unwrap_or_default();
        text.lines()
            .filter(|l| l.contains("\"kind\":\"episode\""))
            .map(|l| {
                let row: serde_json::Value = serde_json::from_str(l).unwrap();
                pact::rollout::split_episode_index(row["episode"].as_u64().unwrap())
            })
            .collect()
    }
}

fn wait_for(what: &str, timeout: Duration, ready: impl Fn() -> bool) {
    let deadline = Instant::now() + timeout;
    while !ready() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn wait_exit(
    child: &mut Child,
    what: &str,
    fixture: &Fixture,
    log: &str,
) -> std::process::ExitStatus {
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            // A process that hangs waits on another: every process's log, not only its own.
            panic!("{what} did not finish\n{}\n{}", fixture.log(log), fixture.other_logs(log));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The episodes in an actor's spool (its `run.json` says whose they are, and is not one).
fn spooled_episodes(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|name| name.ends_with(".json") && name != "run.json")
                .count()
        })
        .unwrap_or(0)
}

fn signal(signal: &str, child: &Child) {
    assert!(
        Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap().success()
    );
}

/// Every actor's episodes in `rows` are 0, 1, 2, ... each exactly once; returns the counts.
fn each_once(rows: &[(u32, u64)]) -> BTreeMap<u32, u64> {
    let mut by_actor = BTreeMap::<u32, Vec<u64>>::new();
    for &(actor, local) in rows {
        by_actor.entry(actor).or_default().push(local);
    }
    by_actor
        .into_iter()
        .map(|(actor, mut locals)| {
            locals.sort_unstable();
            assert_eq!(
                locals,
                (0..locals.len() as u64).collect::<Vec<_>>(),
                "actor {actor}'s episodes: lost or doubled"
            );
            (actor, locals.len() as u64)
        })
        .collect()
}

#[test]
fn two_actors_train_one_learner_and_an_actor_killed_mid_episode_leaves_no_trace_of_it() {
    let fixture = Fixture::new(TINY);
    let mut learner = fixture.fresh_learner();
    let mut steady = fixture.actor("steady", TOKEN, &[]);
    let mut doomed = fixture.actor("doomed", TOKEN, &[]);
    // Once each has delivered an episode, kill one at an arbitrary point of its next.
    wait_for("both actors' first episodes", Duration::from_secs(180), || {
        let rows = fixture.episode_rows();
        rows.iter().any(|r| r.0 == 0) && rows.iter().any(|r| r.0 == 1)
    });
    std::thread::sleep(Duration::from_millis(300));
    signal("-KILL", &doomed);
    doomed.wait().unwrap();
    let status = wait_exit(&mut learner, "the learner", &fixture, "learner");
    assert!(status.success(), "{}", fixture.log("learner"));
    let status = wait_exit(&mut steady, "the steady actor", &fixture, "steady");
    assert!(status.success(), "{}", fixture.log("steady"));

    let counts = each_once(&fixture.episode_rows());
    assert_eq!(counts.len(), 2, "{counts:?}");
    // The learner's recording holds only whole episodes (the reader checks each against its
    // summary), the same ones as its metrics.
    let recording_path = fixture.run_dir().join("episodes.mcap");
    let recording = pact::recording::read(&recording_path, false).unwrap();
    assert_eq!(recording.episodes.len() as u64, counts.values().sum::<u64>());
    // Every step the actors took carries every body's pose into the recording's 3D scene, as
    // an in-process run's does.
    let bytes = std::fs::read(&recording_path).unwrap();
    let transforms = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter(|m| {
            m.as_ref().unwrap().channel.topic == pact::recording::foxglove::TRANSFORMS_TOPIC
        })
        .count();
    assert_eq!(transforms, recording.episodes.iter().map(|e| e.steps.len()).sum::<usize>());
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture.run_dir().join("report.json")).unwrap(),
    )
    .unwrap();
    assert!(report["env_steps"].as_u64().unwrap() >= 480, "{report}");
    assert!(report["final_eval"].is_object(), "{report}");
    let state =
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint")).unwrap();
    assert_eq!(state.receipts, counts);
    assert!(fixture.log("learner").contains("actor 1"), "{}", fixture.log("learner"));
}

#[test]
fn a_learner_killed_and_restarted_from_its_checkpoint_loses_and_doubles_no_episode() {
    // Killed once it has checkpointed and stored more episodes after that. A checkpoint about
    // every other episode, not after each: episodes stored past the last checkpoint then stay
    // so for an episode's length, which a 50 ms poll catches on an idle machine too (with one
    // after each episode the window was a checkpoint write, and was missed there).
    let config =
        TINY.replace("checkpoint_interval_env_steps = 60", "checkpoint_interval_env_steps = 150");
    let kill_when = |fixture: &Fixture, checkpointed: Option<u64>| {
        checkpointed.is_some_and(|held| held >= 1 && fixture.episode_rows().len() as u64 > held)
    };
    let what = "a checkpoint with episodes in it and more after it";
    assert!(
        (0..ATTEMPTS).any(|_| kill_and_restart_the_learner(&config, what, &kill_when)),
        "every attempt's kill came after the run's end"
    );
}

#[test]
fn a_learner_killed_as_its_run_ends_and_restarted_gets_its_actor_back() {
    // Killed as soon as its actor has heard that the run is done: mostly before the episodes
    // that completed the run are in a checkpoint, so the restarted learner is not done and the
    // finished actor must come back for it (an actor that left had stranded it, waiting).
    let kill_when = |fixture: &Fixture, checkpointed: Option<u64>| {
        checkpointed.is_some() && fixture.log("actor").contains("the run is done")
    };
    let what = "the actor to hear that the run is done";
    assert!(
        (0..ATTEMPTS).any(|_| kill_and_restart_the_learner(TINY, what, &kill_when)),
        "every attempt's kill came after the run's end"
    );
}

/// Starts a learner and an actor, SIGKILLs the learner once `kill_when` (given the episodes in
/// its checkpoint), restarts it from its checkpoint on the same port, and checks that the two
/// finish with every episode stored exactly once and counted in the final checkpoint.
fn kill_and_restart_the_learner(
    config: &str,
    what: &str,
    kill_when: &dyn Fn(&Fixture, Option<u64>) -> bool,
) -> bool {
    let fixture = Fixture::new(config);
    let mut learner = fixture.fresh_learner();
    let mut actor = fixture.actor("actor", TOKEN, &[]);
    let checkpointed = || {
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint"))
            .ok()
            .map(|s| s.episodes)
    };
    wait_for(what, Duration::from_secs(180), || kill_when(&fixture, checkpointed()));
    signal("-KILL", &learner);
    learner.wait().unwrap();
    let (rows, held) = (fixture.episode_rows().len() as u64, checkpointed().unwrap());
    assert!(rows >= held);
    eprintln!("the learner killed with {held} of its {rows} episodes in its checkpoint");
    let state =
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint")).unwrap();
    if state.env_steps >= TINY_MAX_ENV_STEPS {
        // The kill came after the learner had checkpointed the finished run, which a restart
        // rightly refuses to resume: nothing of the restart to test in this attempt.
        eprintln!("the learner had checkpointed the finished run before the kill");
        let _ = actor.kill();
        let _ = actor.wait();
        return false;
    }
    // The actor waits (paused, retrying); the learner comes back on the same port.
    std::thread::sleep(Duration::from_secs(1));
    if actor.try_wait().unwrap().is_some_and(|status| status.success()) {
        // The kill came after the run had ended for the actor too: nothing of the restart to
        // test in this attempt.
        eprintln!("the actor had finished before the kill");
        return false;
    }
    let state = restart_the_learner_and_finish(&fixture, &mut actor);
    assert!(state.env_steps >= TINY_MAX_ENV_STEPS);
    let actor_log = fixture.log("actor");
    assert!(actor_log.contains("unreachable"), "the actor noticed the learner go: {actor_log}");
    assert!(
        actor_log.contains("the learner is back") || actor_log.contains("acting again"),
        "the actor rejoined: {actor_log}"
    );
    if actor_log.contains("acting again") {
        eprintln!("the actor had finished and acted again for the restarted learner");
    }
    true
}

/// The kill's moment is a race with the run's end: up to this many fresh attempts, one of
/// which must restart a learner its actor was still waiting for.
const ATTEMPTS: usize = 3;

/// Restarts the killed learner from its checkpoint on the same port and waits for it and
/// `actor` to finish. The resumed metrics drop what the checkpoint did not hold; the actor
/// sent it again, so every episode is there exactly once, and the final checkpoint counts
/// them all. Returns that checkpoint's state.
fn restart_the_learner_and_finish(
    fixture: &Fixture,
    actor: &mut Child,
) -> pact::training::checkpoint::CheckpointState {
    let mut learner = fixture.learner("learner-2", &["--resume", "run/checkpoint"]);
    let status = wait_exit(&mut learner, "the restarted learner", fixture, "learner-2");
    assert!(status.success(), "{}", fixture.log("learner-2"));
    let status = wait_exit(actor, "the actor", fixture, "actor");
    assert!(status.success(), "{}\n{}", fixture.log("actor"), fixture.log("learner-2"));
    let counts = each_once(&fixture.episode_rows());
    let state =
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint")).unwrap();
    assert_eq!(state.receipts, counts);
    assert_eq!(state.episodes, counts.values().sum::<u64>());
    state
}

#[test]
fn a_real_arms_actor_acts_on_while_its_learner_is_down_and_delivers_everything_once_it_is_back() {
    // The emulated A1X runs in real time at 10 Hz: short episodes, quick resets.
    let config = TINY.replace("max_env_steps = 480", "max_env_steps = 300");
    let config = format!(
        "{config}\n[insertion]\nhorizon_steps = 25\n\n[a1x]\nreset_duration_s = 0.3\nfeedback_timeout_ms = 250.0\n"
    );
    let fixture = Fixture::new(&config);
    let mut learner = fixture.fresh_learner();
    let mut actor = fixture.actor("actor", TOKEN, &["--robot", "a1x-emulated"]);
    let checkpointed = || {
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint"))
            .ok()
            .map(|s| s.episodes)
    };
    wait_for("a checkpoint with an episode in it", Duration::from_secs(180), || {
        checkpointed().is_some_and(|held| held >= 1)
    });
    signal("-KILL", &learner);
    learner.wait().unwrap();
    // Where a simulated actor pauses, the arm goes on with its last policy, spooling.
    let spooled = || spooled_episodes(&fixture.path().join("spool/actor-0"));
    let before = spooled();
    wait_for(
        "the arm's actor to act on and spool three more episodes",
        Duration::from_secs(60),
        || spooled() >= before + 3,
    );
    let state = restart_the_learner_and_finish(&fixture, &mut actor);
    assert!(state.env_steps >= 300);
    let actor_log = fixture.log("actor");
    assert!(
        actor_log.contains("acting on with the last policy")
            && actor_log.contains("the learner is back"),
        "{actor_log}"
    );
}

#[test]
fn a_stalled_learner_pauses_its_actor_and_a_wrong_token_and_a_live_actors_id_are_refused() {
    let fixture = Fixture::new(TINY);
    let mut learner = fixture.fresh_learner();
    // A wrong token: refused at once, the learner says so.
    let mut intruder = fixture.actor("intruder", "not-the-run-token", &[]);
    let status = wait_exit(&mut intruder, "the refused actor", &fixture, "intruder");
    assert!(!status.success());
    let log = fixture.log("intruder");
    assert!(log.contains("refused") && log.contains("token"), "{log}");
    wait_for("the learner to log the refusal", Duration::from_secs(10), || {
        fixture.log("learner").contains("a wrong token")
    });
    // TLS to a plaintext learner: ended with the fix, not retried.
    let url = format!("https://127.0.0.1:{}", fixture.port);
    let mut tls = fixture.spawn("tls", &["actor", "--learner", &url, "--token", TOKEN]);
    let status = wait_exit(&mut tls, "the TLS actor of a plaintext learner", &fixture, "tls");
    assert!(!status.success());
    assert!(fixture.log("tls").contains("serves plaintext"), "{}", fixture.log("tls"));

    // More silent connections than the learner holds: those past its limit are closed at
    // once, the rest at the handshake deadline, and the actor that speaks gets in.
    let silent: Vec<std::net::TcpStream> = (0..300)
        .map(|_| std::net::TcpStream::connect(("127.0.0.1", fixture.port)).unwrap())
        .collect();
    let mut actor = fixture.actor("actor", TOKEN, &[]);
    wait_for("the actor's first episodes", Duration::from_secs(180), || {
        fixture.episode_rows().len() >= 2
    });
    drop(silent);
    assert!(
        fixture.log("learner").contains("connections are open, the most this learner serves"),
        "{}",
        fixture.log("learner")
    );
    // A second process claiming the live actor's id is refused; the live one goes on.
    let mut twin = fixture.actor("twin", TOKEN, &["--actor-id", "0"]);
    let status = wait_exit(&mut twin, "the actor with a live actor's id", &fixture, "twin");
    assert!(!status.success());
    let log = fixture.log("twin");
    assert!(log.contains("actor id 0 is held by a live actor"), "{log}");
    // A spool holding another run's episodes: refused, naming that run; nothing is sent.
    let foreign = fixture.path().join("foreign/actor-7");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("0000000000.json"), "{}").unwrap();
    let other_run =
        r#"{"run_id":"0123456789abcdef","task":"press","learner":"http://elsewhere:1"}"#;
    std::fs::write(foreign.join("run.json"), other_run).unwrap();
    let url = format!("http://127.0.0.1:{}", fixture.port);
    let args =
        ["actor", "--learner", &url, "--token", TOKEN, "--spool", "foreign", "--actor-id", "7"];
    let mut stranger = fixture.spawn("stranger", &args);
    let status = wait_exit(&mut stranger, "the actor with a foreign spool", &fixture, "stranger");
    assert!(!status.success());
    let log = fixture.log("stranger");
    assert!(log.contains("holds episodes of another run (`press` run 0123456789abcdef"), "{log}");
    assert!(foreign.join("0000000000.json").is_file(), "the foreign episode is kept");

    // Stall the learner: the actor may finish the episode in hand, then waits; nothing piles up.
    signal("-STOP", &learner);
    std::thread::sleep(Duration::from_secs(1));
    let spooled = || spooled_episodes(&fixture.path().join("spool/actor-0"));
    let before = spooled();
    std::thread::sleep(Duration::from_secs(4));
    let after = spooled();
    assert!(
        after <= before + 1,
        "a simulated actor pauses while the learner stalls: spool {before} -> {after}"
    );
    signal("-CONT", &learner);
    let status = wait_exit(&mut learner, "the learner", &fixture, "learner");
    assert!(status.success(), "{}", fixture.log("learner"));
    let status = wait_exit(&mut actor, "the actor", &fixture, "actor");
    assert!(status.success(), "{}", fixture.log("actor"));
    each_once(&fixture.episode_rows());
}

#[test]
fn over_tls_an_actor_trusting_the_learners_certificate_trains_and_a_plaintext_one_is_refused() {
    let mut config = TINY.replace("max_env_steps = 480", "max_env_steps = 200");
    config.push('\n');
    let fixture = Fixture::new(&config);
    let made = Command::new("openssl")
        .args([
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-days",
            "2",
        ])
        .args(["-keyout", "key.pem", "-out", "cert.pem", "-subj", "/CN=localhost"])
        .args([
            "-addext",
            "subjectAltName=DNS:localhost,IP:127.0.0.1",
            "-addext",
            "basicConstraints=critical,CA:FALSE",
        ])
        .current_dir(fixture.path())
        .output()
        .expect("the TLS test makes its certificate with the openssl command");
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let mut learner = fixture.learner(
        "learner",
        &[
            "--task",
            "insertion",
            "--config",
            "tiny.toml",
            "--run-dir",
            "run",
            "--tls-cert",
            "cert.pem",
            "--tls-key",
            "key.pem",
        ],
    );
    // Plaintext to a TLS learner: refused, with what to do. It starts first, so it meets the
    // learner while it serves (the run cannot end before the TLS actor's steps).
    let mut plain = fixture.actor("plain", TOKEN, &[]);
    let status = wait_exit(&mut plain, "the plaintext actor", &fixture, "plain");
    assert!(!status.success());
    assert!(fixture.log("plain").contains("--tls-ca"), "{}", fixture.log("plain"));
    let url = format!("https://localhost:{}", fixture.port);
    let mut actor = fixture.spawn(
        "actor",
        &["actor", "--learner", &url, "--tls-ca", "cert.pem", "--token", TOKEN, "--spool", "spool"],
    );
    wait_for("the TLS actor's first episode", Duration::from_secs(180), || {
        !fixture.episode_rows().is_empty()
    });
    let status = wait_exit(&mut learner, "the TLS learner", &fixture, "learner");
    assert!(status.success(), "{}", fixture.log("learner"));
    let status = wait_exit(&mut actor, "the TLS actor", &fixture, "actor");
    assert!(status.success(), "{}", fixture.log("actor"));
    assert!(fixture.log("learner").contains("(TLS)"), "{}", fixture.log("learner"));
    assert!(!fixture.episode_rows().is_empty());
    // The learner's final checkpoint holds everything, so the actor's spool is empty.
    let spooled = spooled_episodes(&fixture.path().join("spool/actor-0"));
    assert_eq!(spooled, 0, "{}", fixture.log("actor"));
}

/// A pixel run over the link: the actor acts through the learner's frozen pixel encoder
/// (handed over at the handshake) and sends each step's camera frames up with its episodes;
/// the learner localises segments on them with its pixel progress model (an episode with a
/// takeover gives preference pairs only once annotated) and records them as an in-process run
/// does.
#[cfg(feature = "render")]
#[test]
fn a_pixel_run_trains_over_the_link_with_the_frames_crossing() {
    let config = TINY
        .replace("max_env_steps = 480", "max_env_steps = 150")
        .replace("training_starts = 30", "training_starts = 20")
        + "\n[vision]\nobservations = \"pixels\"\nimage_size_px = 32\npolicy_features = \"components\"\npolicy_components = 4\n";
    let config =
        config.replace("[pact.progress]\ntrain_steps = 100", "[pact.progress]\ntrain_steps = 20");
    let fixture = Fixture::new(&config);
    let mut learner = fixture.fresh_learner();
    let mut actor = fixture.actor("actor", TOKEN, &[]);
    let status = wait_exit(&mut learner, "the pixel learner", &fixture, "learner");
    assert!(status.success(), "{}", fixture.log("learner"));
    let status = wait_exit(&mut actor, "the pixel actor", &fixture, "actor");
    assert!(status.success(), "{}", fixture.log("actor"));
    let rows = fixture.episode_rows();
    assert_eq!(each_once(&rows).get(&0).copied(), Some(rows.len() as u64));
    let metrics = std::fs::read_to_string(fixture.run_dir().join("metrics.jsonl")).unwrap();
    let pairs: u64 = metrics
        .lines()
        .filter(|l| l.contains("\"kind\":\"episode\""))
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["preference_pairs"]
                .as_u64()
                .unwrap()
        })
        .sum();
    assert!(
        pairs > 0,
        "the operator took over and the learner annotated those episodes\n{metrics}"
    );
    // The learner's recording holds the actor's frames, both cameras at the run's size.
    let recorded = pact::recording::read(&fixture.run_dir().join("episodes.mcap"), false).unwrap();
    let online: Vec<u64> = recorded.episodes.iter().map(|e| e.summary.episode).collect();
    assert_eq!(online.len(), rows.len());
    let recording =
        pact::recording::read_with_frames(&fixture.run_dir().join("episodes.mcap"), false, &online)
            .unwrap();
    for episode in &recording.episodes {
        for step in &episode.steps {
            let sizes: Vec<_> = step
                .frames
                .iter()
                .map(|(camera, frame)| (camera.as_str(), frame.width, frame.height))
                .collect();
            assert_eq!(
                sizes,
                [("wrist", 32, 32), ("side", 32, 32)],
                "episode {} step {}",
                episode.summary.episode,
                step.step
            );
        }
    }
    let state =
        pact::training::checkpoint::read_state(&fixture.run_dir().join("checkpoint")).unwrap();
    assert_eq!(state.receipts.get(&0).copied(), Some(rows.len() as u64));
}
