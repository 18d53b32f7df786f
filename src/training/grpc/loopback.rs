//! The link measured on loopback, for `cargo bench --bench link`: what the remote path can
//! carry, apart from the simulation and the learning at its two ends.
//!
//! Over gRPC it runs the real server (token check, de-duplication, PACT's annotation on the
//! learner's progress model, the bounded queue, the encoded-policy cache) and an actor's real
//! upload path (the episode encoded, written to its spool and synced, sent, acknowledged), one
//! episode at a time as an actor sends them, while the learner's queue is drained as it fills.
//! In process it sends the same messages through the async runtime's bounded channel. Both
//! also time a policy version from its publication on the learner's watch channel to the
//! actor holding it (over gRPC: streamed, and decoded into the actor's networks).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::pact::progress::ProgressModel;
use crate::recording::Episode;
use crate::rl::transitions;
use crate::rollout::actor_episode_index;
use crate::training::TrainError;

use super::error::LinkError;
use crate::training::learner::PolicySnapshot;
use crate::training::link::{FinishedEpisode, Pacing, Upward};

use super::client::{self, ActorSettings};
use super::proto::{EpisodeUpload, HandshakeRequest, PolicyRequest};
use super::spool::Spool;
use super::upload::{FrameSpec, UploadSpec};
use super::{ServeSettings, Timing, decode_policy, encode_episode, server};

/// What a link carried.
#[derive(Debug, Clone)]
pub struct LinkMeasurement {
    /// Env steps per second of episodes delivered back to back (each acknowledged before the
    /// next is sent, as an actor sends them).
    pub transitions_per_s: f64,
    pub episodes: u64,
    /// Per policy version, seconds from its publication on the learner to the actor holding it.
    pub policy_latency_s: Vec<f64>,
    /// Of the delivery time, per episode, seconds: the actor encoding it, writing and syncing
    /// it to its spool, and the call (sending, the learner's decoding, annotating and
    /// queueing, the acknowledgement). Zero in process.
    pub encode_s: f64,
    pub spool_s: f64,
    pub call_s: f64,
}

/// Each copy of `episode` as the `n`th of actor `actor`: its summary and steps renumbered.
fn as_episode(episode: &Episode, actor: u32, n: u64) -> Episode {
    let index = actor_episode_index(actor, n);
    let mut copy = episode.clone();
    copy.summary.episode = index;
    copy.steps.iter_mut().for_each(|s| s.episode = index);
    copy
}

/// A learner that only counts: drains `receiver` until every sender is gone, returning the
/// transitions it took.
fn counting_learner(mut receiver: mpsc::Receiver<Upward>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut transitions = 0u64;
        while let Some(message) = receiver.blocking_recv() {
            transitions += matches!(message, Upward::Transition(_)) as u64;
        }
        transitions
    })
}

/// `episode` sent `episodes` times through the in-process runtime's bounded channel (of
/// `config.training.channel_capacity`), drained by a learner thread that only counts; then
/// `versions` policy versions through its watch channel to an actor thread.
pub fn in_process(
    config: &Config,
    episode: &Episode,
    snapshot: &PolicySnapshot,
    episodes: u64,
    versions: usize,
) -> LinkMeasurement {
    let (sender, receiver) = mpsc::channel::<Upward>(config.training.channel_capacity);
    let learner = counting_learner(receiver);
    let start = Instant::now();
    for n in 0..episodes {
        let episode = as_episode(episode, 0, n);
        for step in &episode.steps {
            sender
                .blocking_send(Upward::Transition(transitions::transition(step)))
                .expect("the counting learner runs");
        }
        sender
            .blocking_send(Upward::Episode(Box::new(FinishedEpisode {
                episode,
                annotation: None,
                safety: None,
            })))
            .expect("the counting learner runs");
    }
    drop(sender);
    let transitions = learner.join().expect("the counting learner");
    let elapsed = start.elapsed().as_secs_f64();

    let (publish, mut policies) = watch::channel(Arc::new(snapshot.clone()));
    let (seen, arrivals) = std::sync::mpsc::channel::<(u64, Instant)>();
    let actor = std::thread::spawn(move || {
        for _ in 0..versions {
            while !policies.has_changed().unwrap_or(false) {
                std::hint::spin_loop();
            }
            let held = policies.borrow_and_update().learner_steps;
            let _ = seen.send((held, Instant::now()));
        }
    });
    let latency = publish_versions(&publish, snapshot, versions, &arrivals);
    actor.join().expect("the watching actor");
    LinkMeasurement {
        transitions_per_s: transitions as f64 / elapsed,
        episodes,
        policy_latency_s: latency,
        encode_s: 0.0,
        spool_s: 0.0,
        call_s: 0.0,
    }
}

/// Publishes versions 1, 2, ... of `snapshot` on `publish` one at a time, each once the last
/// has arrived (as `arrivals` reports), and returns their latencies.
fn publish_versions(
    publish: &watch::Sender<Arc<PolicySnapshot>>,
    snapshot: &PolicySnapshot,
    versions: usize,
    arrivals: &std::sync::mpsc::Receiver<(u64, Instant)>,
) -> Vec<f64> {
    let mut latency = Vec::with_capacity(versions);
    for version in 1..=versions as u64 {
        let sent = Instant::now();
        publish
            .send_replace(Arc::new(PolicySnapshot { learner_steps: version, ..snapshot.clone() }));
        loop {
            let (held, at) = arrivals
                .recv_timeout(Duration::from_secs(30))
                .expect("a policy version arrives within 30 s");
            if held == version {
                latency.push(at.duration_since(sent).as_secs_f64());
                break;
            }
        }
    }
    latency
}

/// A learner's server on a free loopback port (its queue, of `capacity`, returned for the
/// caller to drain) and a client joined to it as a new actor: what the link's measurement and
/// its property test stand on.
pub(super) struct Joined {
    pub running: server::Running,
    pub runtime: tokio::runtime::Runtime,
    pub client: client::Client,
    pub actor: u32,
    pub receiver: mpsc::Receiver<Upward>,
    /// Publishes policy versions to the server's followers.
    pub publish: watch::Sender<Arc<PolicySnapshot>>,
}

pub(super) fn serve_and_join(
    config: &Config,
    progress: ProgressModel,
    snapshot: &PolicySnapshot,
    upload: UploadSpec,
    capacity: usize,
    spool_dir: std::path::PathBuf,
) -> Result<Joined, TrainError> {
    let token = "loopback-measurement".to_string();
    let serve = ServeSettings {
        listen: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        token: token.clone(),
        tls: None,
        limits: Default::default(),
    };
    let (queue, receiver) = mpsc::channel::<Upward>(capacity);
    let (publish, policies) = watch::channel(Arc::new(snapshot.clone()));
    let (committed, commits) = watch::channel(BTreeMap::new());
    let start = server::Start {
        config: config.clone(),
        state_dim: upload.state_dim,
        pixel_encoder: None,
        progress,
        env_steps: 0,
        receipts: BTreeMap::new(),
        queue,
        committed: commits,
        policies,
        pacing: Pacing::unpaced(),
        upload,
        run_id: "loopback".into(),
    };
    let timing = Timing::default();
    let running = server::start(server::bind(&serve)?, timing, start, Arc::new(committed))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("pact-grpc")
        .enable_all()
        .build()
        .map_err(LinkError::Runtime)?;
    let settings = ActorSettings {
        learner: format!("http://{}", running.local_addr()),
        token,
        tls_ca_pem: None,
        tls_domain: None,
        actor_id: None,
        robot: None,
        reward_classifier: None,
        operator: Default::default(),
        config: None,
        spool_dir,
        spool_max_episodes: 1,
        timing,
        device: crate::nn::device::cpu(),
    };
    let client = {
        let _entered = runtime.enter();
        client::connect(&settings)?
    };
    let handshake = HandshakeRequest {
        pact_version: env!("CARGO_PKG_VERSION").into(),
        actor_id: None,
        config_toml: None,
        robot: String::new(),
        session: 1,
    };
    let reply = runtime
        .block_on(client.clone().handshake(handshake))
        .map_err(|status| LinkError::refused("the handshake", &status))?
        .into_inner();
    Ok(Joined { running, runtime, client, actor: reply.actor_id, receiver, publish })
}

/// What the measurement's server takes: episodes shaped as `episode`, frames and all.
fn upload_spec(episode: &Episode) -> UploadSpec {
    let first = episode.steps.first();
    let frames = first.filter(|s| !s.frames.is_empty()).map(|s| FrameSpec {
        cameras: s.frames.iter().map(|(camera, _)| *camera).collect(),
        size_px: s.frames.iter().next().map_or(0, |(_, frame)| frame.width),
    });
    UploadSpec {
        state_dim: first.map_or(0, |s| s.state.len()),
        horizon_steps: episode.steps.len(),
        frames,
    }
}

/// `episode` uploaded `episodes` times by one actor to a learner server on a free loopback
/// port whose queue a thread drains, then `versions` policy versions streamed to it.
/// `progress` annotates the uploads as a remote learner's does; `snapshot` is the policy (its
/// shapes are the actor's too).
pub fn over_grpc(
    config: &Config,
    progress: ProgressModel,
    episode: &Episode,
    snapshot: &PolicySnapshot,
    episodes: u64,
    versions: usize,
) -> Result<LinkMeasurement, TrainError> {
    let mut config = config.clone();
    config.training.max_env_steps = u64::MAX;
    let spool_root =
        std::env::temp_dir().join(format!("pact-link-measurement-{}", std::process::id()));
    let joined = serve_and_join(
        &config,
        progress,
        snapshot,
        upload_spec(episode),
        config.training.channel_capacity,
        spool_root.clone(),
    )?;
    let Joined { running, runtime, client, actor, receiver, publish } = joined;
    let learner = counting_learner(receiver);
    let spool_dir = spool_root.join(format!("actor-{actor}"));
    let mut spool = Spool::open(&spool_dir).map_err(LinkError::from)?;

    let (mut encode_s, mut spool_s, mut call_s) = (0.0, 0.0, 0.0);
    let started = Instant::now();
    for n in 0..episodes {
        let at = Instant::now();
        let bytes =
            encode_episode(&as_episode(episode, actor, n), None, config.vision.jpeg_quality);
        let encoded = Instant::now();
        spool.put(n, &bytes).map_err(LinkError::from)?;
        let upload = EpisodeUpload {
            actor_id: actor,
            episode: n,
            episode_json: spool.read(n).map_err(LinkError::from)?,
        };
        let spooled = Instant::now();
        let ack = runtime
            .block_on(client.clone().send_episode(upload))
            .map_err(|status| LinkError::refused("an upload", &status))?
            .into_inner();
        if !ack.stored {
            return Err(LinkError::NotStored { episode: n, expected: ack.expected_next }.into());
        }
        let called = Instant::now();
        spool.forget_before(n + 1).map_err(LinkError::from)?;
        encode_s += encoded.duration_since(at).as_secs_f64();
        spool_s += spooled.duration_since(encoded).as_secs_f64() + called.elapsed().as_secs_f64();
        call_s += called.duration_since(spooled).as_secs_f64();
    }
    let elapsed = started.elapsed().as_secs_f64();
    let per_episode = |total: f64| total / episodes.max(1) as f64;
    let _ = std::fs::remove_dir_all(&spool_root);

    // The actor's policy stream, decoding each version into its networks.
    let (seen, arrivals) = std::sync::mpsc::channel::<(u64, Instant)>();
    let template = snapshot.clone();
    let mut follower = client.clone();
    let stream = runtime.spawn(async move {
        let mut stream = follower
            .follow_policy(PolicyRequest { actor_id: actor, have_learner_steps: 0, session: 1 })
            .await?
            .into_inner();
        while let Some(update) = stream.message().await? {
            let held =
                decode_policy(&update, &template).map_err(tonic::Status::internal)?.learner_steps;
            let _ = seen.send((held, Instant::now()));
        }
        Ok::<(), tonic::Status>(())
    });
    // The stream opens with the current version (0).
    let _ = arrivals.recv_timeout(Duration::from_secs(30));
    let latency = publish_versions(&publish, snapshot, versions, &arrivals);
    stream.abort();
    running.close_queue();
    drop(running);
    let transitions = learner.join().map_err(|_| TrainError::ThreadDied("the counting learner"))?;
    Ok(LinkMeasurement {
        transitions_per_s: transitions as f64 / elapsed,
        episodes,
        policy_latency_s: latency,
        encode_s: per_episode(encode_s),
        spool_s: per_episode(spool_s),
        call_s: per_episode(call_s),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::policy::ScriptedPolicy;
    use crate::training::grpc::fixture::{Supervised, supervised};

    /// Both measurements deliver every episode and every policy version (what the bench
    /// divides by), over a real server and client for gRPC.
    #[test]
    fn both_links_deliver_every_episode_and_policy_version() {
        let Supervised { config, episode, snapshot, progress, .. } =
            supervised(ScriptedPolicy::Random, 5);
        for (link, measured) in [
            ("in process", in_process(&config, &episode, &snapshot, 3, 2)),
            ("gRPC", over_grpc(&config, progress, &episode, &snapshot, 3, 2).unwrap()),
        ] {
            assert_eq!(measured.episodes, 3, "{link}");
            assert!(
                measured.transitions_per_s.is_finite() && measured.transitions_per_s > 0.0,
                "{link}: {measured:?}"
            );
            assert_eq!(measured.policy_latency_s.len(), 2, "{link}");
            assert!(
                measured.policy_latency_s.iter().all(|s| (0.0..30.0).contains(s)),
                "{link}: {measured:?}"
            );
        }
    }
}
