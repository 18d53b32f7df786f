//! The upload path under hostile input: arbitrary and mutated episodes sent to a live
//! in-process server never panic it, each is stored whole or refused as INVALID_ARGUMENT, the
//! server takes a good episode after every bad one, and the learner's side receives exactly the
//! steps of the stored episodes, every one fit for replay.
//!
//! The seeds are the upload faults found by hand (each once crashed or fooled the learner),
//! replayed before the random cases; failing random cases proptest finds are kept in
//! `upload_property.proptest-regressions` beside this file and replayed first.

use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, FileFailurePersistence, TestRunner};
use serde_json::Value;

use crate::env::action::AGENT_ACTION_DIM;
use crate::recording::Episode;
use crate::rl::replay::{ReplayBuffer, Transition};
use crate::rollout::policy::ScriptedPolicy;
use crate::training::link::Upward;

use super::fixture::{Supervised, supervised};
use super::loopback::{Joined, serve_and_join};

use super::client::Client;
use super::proto::EpisodeUpload;
use super::upload::UploadSpec;
use super::{encode_episode, server};

/// A live server on a loopback port, a client joined as actor 0, and the learner's side: a
/// thread that puts every transition it receives into a replay buffer.
struct Live {
    runtime: tokio::runtime::Runtime,
    client: Client,
    running: Option<server::Running>,
    learner: Option<std::thread::JoinHandle<(ReplayBuffer, Vec<String>)>>,
    good: Episode,
    /// The next episode index actor 0 may store, and the steps stored so far.
    next: u64,
    stored_steps: usize,
}

impl Live {
    fn start() -> Self {
        let Supervised { mut config, spec, episode: good, snapshot, progress } =
            supervised(ScriptedPolicy::Biased, 7);
        config.training.max_env_steps = u64::MAX;
        let state_dim = spec.state_dim();
        let upload = UploadSpec::new(&spec, state_dim, None);
        let joined =
            serve_and_join(&config, progress, &snapshot, upload, 64, std::env::temp_dir()).unwrap();
        let Joined { running, runtime, client, actor, mut receiver, .. } = joined;
        assert_eq!(actor, 0);
        let learner = std::thread::spawn(move || {
            let mut replay = ReplayBuffer::new(1 << 20, state_dim, AGENT_ACTION_DIM);
            let mut unfit = Vec::new();
            while let Some(message) = receiver.blocking_recv() {
                if let Upward::Transition(transition) = message {
                    if let Err(why) = fit_for_replay(&transition, state_dim) {
                        unfit.push(why);
                    } else if let Err(e) = replay.push(&transition) {
                        unfit.push(e.to_string());
                    }
                }
            }
            (replay, unfit)
        });
        Self {
            runtime,
            client,
            running: Some(running),
            learner: Some(learner),
            good,
            next: 0,
            stored_steps: 0,
        }
    }

    /// The good episode as actor 0's next one, as JSON.
    fn next_json(&self) -> Value {
        let mut episode = self.good.clone();
        let index = crate::rollout::actor_episode_index(0, self.next);
        episode.summary.episode = index;
        episode.steps.iter_mut().for_each(|s| s.episode = index);
        serde_json::from_slice(&encode_episode(&episode, None, 90)).unwrap()
    }

    /// Sends `bytes` as actor 0's next episode: Ok(true) stored, Ok(false) refused as invalid.
    fn send(&mut self, bytes: Vec<u8>) -> Result<bool, String> {
        let steps = serde_json::from_slice::<Value>(&bytes)
            .ok()
            .and_then(|v| v["steps"].as_array().map(Vec::len));
        let upload = EpisodeUpload { actor_id: 0, episode: self.next, episode_json: bytes };
        match self.runtime.block_on(self.client.clone().send_episode(upload)) {
            Ok(ack) if ack.get_ref().stored => {
                self.next += 1;
                self.stored_steps += steps.expect("a stored episode was JSON with its steps");
                Ok(true)
            }
            Ok(ack) => Err(format!("answered as a repeat: {:?}", ack.into_inner())),
            Err(status) if status.code() == tonic::Code::InvalidArgument => Ok(false),
            Err(status) => Err(format!("not refused as invalid: {status:?}")),
        }
    }

    /// The case's bytes, then a good episode: the server must still store it.
    fn check(&mut self, bytes: Vec<u8>) -> Result<(), TestCaseError> {
        self.send(bytes).map_err(TestCaseError::fail)?;
        let good = serde_json::to_vec(&self.next_json()).unwrap();
        prop_assert_eq!(self.send(good), Ok(true), "the server took no good episode after");
        Ok(())
    }

    /// Closes the server; the learner's side then returns what it received.
    fn finish(mut self) -> (ReplayBuffer, Vec<String>, usize) {
        let running = self.running.take().unwrap();
        running.close_queue();
        drop(running);
        let (replay, unfit) = self.learner.take().unwrap().join().unwrap();
        (replay, unfit, self.stored_steps)
    }
}

/// What replay and the learner's update take for granted of a transition.
fn fit_for_replay(t: &Transition, state_dim: usize) -> Result<(), String> {
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    if t.state.len() != state_dim || t.next_state.len() != state_dim {
        return Err(format!("episode {} step {}: state lengths", t.episode, t.step));
    }
    if !finite(&t.state) || !finite(&t.next_state) || !t.reward.is_finite() {
        return Err(format!("episode {} step {}: a non-finite number", t.episode, t.step));
    }
    if !finite(&t.action) || t.policy_action.as_ref().is_some_and(|a| !finite(a)) {
        return Err(format!("episode {} step {}: a non-finite action", t.episode, t.step));
    }
    Ok(())
}

/// One edit of an episode's JSON: at a step (a fraction of the steps), a field, a value.
fn edit(json: &mut Value, at: f64, field: usize, value: usize) {
    const FIELDS: [&str; 12] = [
        "state",
        "next_state",
        "proprio",
        "executed_action",
        "policy_action",
        "reward",
        "terminated",
        "truncated",
        "intervention",
        "takeover_start",
        "deviation_onset_step",
        "contact_force_n",
    ];
    let replacement = |value: usize, old: &Value| -> Value {
        match value % 12 {
            0 => Value::Null,
            1 => serde_json::json!(1e300),
            2 => serde_json::json!(-1),
            3 => serde_json::json!(u64::MAX),
            4 => serde_json::json!("NaN"),
            5 => serde_json::json!(true),
            6 => serde_json::json!([]),
            7 => serde_json::json!([0.5]),
            8 => serde_json::json!(vec![0.25; 10]),
            9 => match old.as_array() {
                Some(values) => Value::Array(values.iter().chain(values).cloned().collect()),
                None => serde_json::json!(0),
            },
            10 => serde_json::json!(f32::MAX as f64 * 4.0),
            _ => serde_json::json!(0.0),
        }
    };
    let steps = json["steps"].as_array().map_or(0, Vec::len);
    match field {
        f if f < FIELDS.len() && steps > 0 => {
            let t = ((at * steps as f64) as usize).min(steps - 1);
            let old = json["steps"][t][FIELDS[f]].clone();
            json["steps"][t][FIELDS[f]] = replacement(value, &old);
        }
        _ => {
            let summary = ["steps", "success", "return", "takeovers", "intervention_steps"];
            let key = summary[value % summary.len()];
            let old = json["summary"][key].clone();
            json["summary"][key] = replacement(value / summary.len(), &old);
        }
    }
}

/// The upload faults found by hand, each once stored or fatal to the learner.
fn seeds(good: &Value) -> Vec<(&'static str, Value)> {
    let last = good["steps"].as_array().unwrap().len() - 1;
    let with = |change: &dyn Fn(&mut Value)| {
        let mut json = good.clone();
        change(&mut json);
        json
    };
    vec![
        (
            "a one-element executed_action on the last step",
            with(&|j| {
                j["steps"][last]["executed_action"] = serde_json::json!([0.0]);
            }),
        ),
        (
            "a reward finite as f64, infinite as f32",
            with(&|j| {
                j["steps"][1]["reward"] = serde_json::json!(1e300);
            }),
        ),
        (
            "a next_state of the wrong length",
            with(&|j| {
                j["steps"][0]["next_state"] = serde_json::json!([0.0, 1.0]);
            }),
        ),
        (
            "a success claimed without a rewarded step",
            with(&|j| {
                j["summary"]["success"] = serde_json::json!(true);
                j["steps"][last]["terminated"] = serde_json::json!(false);
                j["steps"][last]["truncated"] = serde_json::json!(true);
            }),
        ),
        (
            "a zero-step episode",
            with(&|j| {
                j["steps"] = serde_json::json!([]);
                j["summary"]["steps"] = serde_json::json!(0);
            }),
        ),
        (
            "a 10-element policy_action",
            with(&|j| {
                j["steps"][2]["policy_action"] = serde_json::json!(vec![0.0; 10]);
            }),
        ),
        (
            "steps past the horizon",
            with(&|j| {
                let steps = j["steps"].as_array().unwrap().clone();
                let mut long = Vec::new();
                while long.len() <= 600 {
                    long.extend(steps.iter().cloned());
                }
                for (t, step) in long.iter_mut().enumerate() {
                    step["step"] = serde_json::json!(t);
                }
                j["summary"]["steps"] = serde_json::json!(long.len());
                j["steps"] = Value::Array(long);
            }),
        ),
    ]
}

#[test]
fn hostile_uploads_never_reach_replay_and_never_stop_the_server() {
    let mut live = Live::start();
    for (what, json) in seeds(&live.next_json()) {
        let stored = live.send(serde_json::to_vec(&json).unwrap()).unwrap();
        assert!(!stored, "{what} was stored");
        assert_eq!(live.send(serde_json::to_vec(&live.next_json()).unwrap()), Ok(true), "{what}");
    }
    let mut runner = TestRunner::new(ProptestConfig {
        cases: 48,
        failure_persistence: Some(Box::new(FileFailurePersistence::SourceParallel(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    });
    let live = std::cell::RefCell::new(live);
    let edits = prop::collection::vec((0.0..1.0f64, 0..14usize, 0..120usize), 1..4);
    let bytes = prop::collection::vec((0.0..1.0f64, any::<u8>()), 0..4);
    runner
        .run(&(edits, bytes, 0.5..=1.0f64), |(edits, byte_edits, keep)| {
            let mut live = live.borrow_mut();
            let mut json = live.next_json();
            for (at, field, value) in edits {
                edit(&mut json, at, field, value);
            }
            let mut upload = serde_json::to_vec(&json).unwrap();
            for (at, byte) in byte_edits {
                let i = ((at * upload.len() as f64) as usize).min(upload.len() - 1);
                upload[i] = byte;
            }
            upload.truncate(((keep * upload.len() as f64) as usize).max(1));
            live.check(upload)
        })
        .unwrap();
    let (replay, unfit, stored_steps) = live.into_inner().finish();
    assert!(unfit.is_empty(), "unfit transitions reached the learner: {unfit:?}");
    assert_eq!(replay.len(), stored_steps, "replay holds exactly the stored episodes' steps");
}
