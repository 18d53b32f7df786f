//! The learner's end: a tonic server on its own tokio runtime (threads `pact-grpc`) that
//! admits actors presenting the run's token, stores each actor's episodes in order exactly
//! once onto the learner loop's bounded channel, and streams policy versions.
//!
//! Invariants:
//! - **Whole or absent**: an episode is decoded and checked (`upload`: against the run's
//!   shapes, horizon and frames, its summary against its steps) before anything of it is queued,
//!   and its messages (every transition, then the episode) are queued together under one lock,
//!   by a task the client's going away cannot cancel. A killed actor's episode in progress was
//!   never sent.
//! - **Once per (actor, episode)**: an actor's episode n is stored only when the learner holds
//!   exactly n of that actor's; a repeat or an episode past a gap is answered with the index
//!   expected next and not stored. At most one store per actor runs at a time, so a retry
//!   that overlaps a slow store waits for it and is then answered as a repeat.
//! - **Bounded**: a store waits on the channel (the learner's backpressure) while holding one
//!   episode; a waiting retry holds nothing the client's deadline does not free.

use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex as StdMutex};

use tokio::sync::{Mutex, mpsc, oneshot, watch};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status};

use crate::config::Config;
use crate::pact::config::PactConfig;
use crate::pact::{self, progress::ProgressModel};
use crate::rl::transitions;
use crate::robot::Robot;
use crate::rollout::{actor_episode_index, split_episode_index};
use crate::training::learner::PolicySnapshot;
use crate::vision::observation::PixelEncoder;

use super::admission::{Admission, Limits};
use super::error::ServeError;
use super::proto::learner_server::{Learner as LearnerService, LearnerServer};
use super::proto::{
    EpisodeAck, EpisodeUpload, HandshakeReply, HandshakeRequest, PolicyRequest, PolicyUpdate,
};
use super::upload::UploadSpec;
use super::{
    AUTHORIZATION, MAX_MESSAGE_BYTES, ServeSettings, Timing, TlsIdentity, decode_episode,
    encode_policy, token_matches,
};
use crate::training::TrainError;
use crate::training::link::{FinishedEpisode, Pacing, Upward};

/// Who has sent what.
#[derive(Debug, Default)]
struct Registry {
    /// Episodes stored per actor: the next index each may store.
    stored: BTreeMap<u32, u64>,
    /// The run's env steps, every actor's (the resumed checkpoint's included).
    env_steps: u64,
    /// The run has its env steps; the queue is closed.
    done: bool,
    /// The id given to each actor session that asked for a new one: a handshake retried after
    /// its reply was lost (a slow link, a timeout) gets the same id, not a second one.
    given: BTreeMap<u64, u32>,
}

struct Shared {
    config: Config,
    config_toml: String,
    state_dim: u32,
    /// A pixel run's encoder spec, as the handshake hands it to actors (empty: a state run).
    pixel_encoder_json: Vec<u8>,
    upload: UploadSpec,
    run_id: String,
    token: String,
    /// The learner's progress model and PACT settings, for annotating uploads off the async
    /// workers without copying them per episode.
    annotator: Arc<(ProgressModel, PactConfig)>,
    registry: StdMutex<Registry>,
    /// The learner loop's channel; `None` once the run has its env steps or is stopping.
    queue: Mutex<Option<mpsc::Sender<Upward>>>,
    /// One store at a time per actor.
    storing: StdMutex<BTreeMap<u32, Arc<Mutex<()>>>>,
    /// Episodes per actor in the learner's last checkpoint.
    committed: watch::Receiver<BTreeMap<u32, u64>>,
    policies: watch::Receiver<Arc<PolicySnapshot>>,
    /// The latest policy, encoded once for every follower.
    encoded: StdMutex<Option<Arc<PolicyUpdate>>>,
    pacing: Pacing,
    /// The run's env steps when this process began.
    start_env_steps: u64,
    /// Actors that drive the simulation (paced; a real arm's control rate paces itself).
    simulated: StdMutex<BTreeSet<u32>>,
    /// The live actors: ids with an open policy stream, and the session that opened it.
    followers: StdMutex<BTreeMap<u32, Follower>>,
    /// Every actor that joined this server or that the resumed checkpoint holds episodes of
    /// (it may be waiting to hear of them), and whether its last handshake here told it that
    /// the run is done and its every episode in a checkpoint (it may then forget its spool).
    joined: StdMutex<BTreeMap<u32, bool>>,
}

/// An actor id's open policy streams.
#[derive(Debug, Clone, Copy)]
struct Follower {
    session: u64,
    streams: usize,
}

/// Held by a policy stream; its drop (the stream ends or its connection dies) releases the id.
struct FollowerGuard {
    shared: Arc<Shared>,
    actor: u32,
}

impl Drop for FollowerGuard {
    fn drop(&mut self) {
        let mut followers = self.shared.followers.lock().expect("followers lock");
        if let Some(follower) = followers.get_mut(&self.actor) {
            follower.streams -= 1;
            if follower.streams == 0 {
                followers.remove(&self.actor);
            }
        }
    }
}

/// What the learner thread needs from the running server.
pub(in crate::training) struct Running {
    /// Closes the queue (Ctrl-C): the learner loop then drains and returns.
    shared: Arc<Shared>,
    /// Where the learner loop reports its checkpoints; the final one is reported here.
    committed: Arc<watch::Sender<BTreeMap<u32, u64>>>,
    shutdown: Option<oneshot::Sender<()>>,
    runtime: Option<tokio::runtime::Runtime>,
    /// The address it listens on (the port chosen by the system when asked for port 0).
    local_addr: std::net::SocketAddr,
}

/// Where the server starts: the run's counts and its learner's channels.
pub(in crate::training) struct Start {
    pub config: Config,
    pub state_dim: usize,
    /// A pixel run's frozen encoder, for the actors to act through.
    pub pixel_encoder: Option<Arc<PixelEncoder>>,
    pub progress: ProgressModel,
    pub env_steps: u64,
    pub receipts: BTreeMap<u32, u64>,
    pub queue: mpsc::Sender<Upward>,
    pub committed: watch::Receiver<BTreeMap<u32, u64>>,
    pub policies: watch::Receiver<Arc<PolicySnapshot>>,
    /// Simulated actors wait for the learner as in-process ones do.
    pub pacing: Pacing,
    /// What an uploaded episode must be.
    pub upload: UploadSpec,
    /// The run's identity, which actors' spools record.
    pub run_id: String,
}

impl Running {
    pub(in crate::training) fn local_addr(&self) -> std::net::SocketAddr {
        self.local_addr
    }

    /// Reports a checkpoint's per-actor episode counts to the actors.
    pub(in crate::training) fn report_committed(&self, receipts: BTreeMap<u32, u64>) {
        self.committed.send_replace(receipts);
    }

    /// After the final checkpoint is reported: serves on until every actor that joined has
    /// heard that its episodes are all in it (finished actors ask every 200 ms), for at most
    /// `limit`. Without this a learner that exits at once (no final evaluation) could leave
    /// its actors waiting, retrying, for a learner that is not coming back. Returns the actors
    /// that did not hear it (they keep their unconfirmed episodes spooled).
    pub(in crate::training) fn release_actors(&self, limit: std::time::Duration) -> Vec<u32> {
        let until = std::time::Instant::now() + limit;
        loop {
            let waiting: Vec<u32> = self
                .shared
                .joined
                .lock()
                .expect("joined lock")
                .iter()
                .filter(|(_, released)| !**released)
                .map(|(actor, _)| *actor)
                .collect();
            if waiting.is_empty() || std::time::Instant::now() >= until {
                return waiting;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    /// Stops taking episodes: the learner loop's channel closes once the store in progress
    /// (if any) is queued.
    pub(in crate::training) fn close_queue(&self) {
        if let Some(runtime) = &self.runtime {
            runtime.block_on(async { self.shared.queue.lock().await.take() });
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(shutdown) = self.shutdown.take() {
            let _ = shutdown.send(());
        }
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_timeout(std::time::Duration::from_secs(2));
        }
    }
}

/// The learner's port, bound, and its TLS identity read and checked into the server that will
/// serve on it: made before any of the run's work, so that a port in use or a bad certificate
/// is said at once.
pub(in crate::training) struct Bound {
    listener: std::net::TcpListener,
    local_addr: SocketAddr,
    server: tonic::transport::Server,
    tls: bool,
    token: String,
    limits: Limits,
}

impl Bound {
    /// The address it listens on (the port the system chose when asked for port 0).
    pub(in crate::training) fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Whether it serves TLS.
    pub(in crate::training) fn tls(&self) -> bool {
        self.tls
    }
}

/// Binds `settings.listen` and reads its TLS identity.
pub(in crate::training) fn bind(settings: &ServeSettings) -> Result<Bound, ServeError> {
    let mut server = tonic::transport::Server::builder();
    if let Some(identity) = &settings.tls {
        // Building the acceptor here learns now whether the key fits the certificate.
        server = server.tls_config(tls_config(identity)?).map_err(|e| ServeError::Tls {
            cert: identity.cert_pem.clone(),
            key: identity.key_pem.clone(),
            detail: super::chain(&e),
        })?;
    }
    let bind_error = |source| ServeError::Bind { addr: settings.listen, cause: source };
    let listener = std::net::TcpListener::bind(settings.listen).map_err(bind_error)?;
    listener.set_nonblocking(true).map_err(bind_error)?;
    let local_addr = listener.local_addr().map_err(bind_error)?;
    Ok(Bound {
        listener,
        local_addr,
        server,
        tls: settings.tls.is_some(),
        token: settings.token.clone(),
        limits: settings.limits,
    })
}

/// The server's TLS settings from its PEM files, each checked on its own so that an error
/// names the file (rustls's would not).
fn tls_config(tls: &TlsIdentity) -> Result<tonic::transport::ServerTlsConfig, ServeError> {
    use rustls::pki_types::PrivateKeyDer;
    use rustls::pki_types::pem::PemObject;
    let read = |flag: &'static str, path: &std::path::Path| {
        crate::util::bounded::read(path, super::MAX_PEM_BYTES)
            .map_err(|source| ServeError::TlsFile { flag, path: path.to_path_buf(), cause: source })
    };
    let content = |flag: &'static str, path: &std::path::Path, problem: String| {
        ServeError::TlsContent { flag, path: path.to_path_buf(), problem }
    };
    let cert = read("cert", &tls.cert_pem)?;
    if let Some(problem) = super::certificate_problem(&cert) {
        return Err(content("cert", &tls.cert_pem, problem));
    }
    let key = read("key", &tls.key_pem)?;
    PrivateKeyDer::from_pem_slice(&key)
        .map_err(|e| content("key", &tls.key_pem, format!("no PEM private key in it ({e})")))?;
    Ok(tonic::transport::ServerTlsConfig::new()
        .identity(tonic::transport::Identity::from_pem(cert, key)))
}

/// Serves on `bound` until the returned handle is dropped.
pub(in crate::training) fn start(
    bound: Bound,
    timing: Timing,
    start: Start,
    committed: Arc<watch::Sender<BTreeMap<u32, u64>>>,
) -> Result<Running, TrainError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("pact-grpc")
        .enable_all()
        .build()
        .map_err(ServeError::Runtime)?;
    let max_env_steps = start.config.training.max_env_steps;
    let done = start.env_steps >= max_env_steps;
    let joined = start.receipts.keys().map(|&actor| (actor, false)).collect();
    let shared = Arc::new(Shared {
        config_toml: start.config.to_toml(),
        annotator: Arc::new((start.progress, start.config.pact.clone())),
        config: start.config,
        state_dim: start.state_dim as u32,
        pixel_encoder_json: start
            .pixel_encoder
            .map(|e| serde_json::to_vec(&e.spec).expect("an encoder spec serialises"))
            .unwrap_or_default(),
        token: bound.token,
        upload: start.upload,
        run_id: start.run_id,
        registry: StdMutex::new(Registry {
            stored: start.receipts,
            env_steps: start.env_steps,
            done,
            given: BTreeMap::new(),
        }),
        queue: Mutex::new((!done).then_some(start.queue)),
        storing: StdMutex::new(BTreeMap::new()),
        committed: start.committed,
        policies: start.policies,
        encoded: StdMutex::new(None),
        pacing: start.pacing,
        start_env_steps: start.env_steps,
        simulated: StdMutex::new(BTreeSet::new()),
        followers: StdMutex::new(BTreeMap::new()),
        joined: StdMutex::new(joined),
    });
    let mut builder = bound
        .server
        .timeout(timing.call_timeout)
        .http2_keepalive_interval(Some(timing.keepalive_interval))
        .http2_keepalive_timeout(Some(timing.keepalive_timeout));
    let local_addr = bound.local_addr;
    let listener = {
        let _entered = runtime.enter();
        tokio::net::TcpListener::from_std(bound.listener)
            .map_err(|source| ServeError::Bind { addr: local_addr, cause: source })?
    };
    let service = LearnerServer::new(Service { shared: shared.clone() })
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (shutdown, stop) = oneshot::channel::<()>();
    let incoming = Admission::new(listener, bound.limits);
    let router = builder.add_service(service);
    runtime.spawn(async move {
        if let Err(e) = router
            .serve_with_incoming_shutdown(incoming, async {
                stop.await.ok();
            })
            .await
        {
            tracing::error!("the gRPC server stopped: {e}");
        }
    });
    Ok(Running { shared, committed, shutdown: Some(shutdown), runtime: Some(runtime), local_addr })
}

struct Service {
    shared: Arc<Shared>,
}

/// A new actor's id: one past the highest taken, or (once that is `u32::MAX`) the lowest free
/// one. Never one that is taken: ids do not wrap around onto live actors.
impl Registry {
    /// The id a handshake gets: the one it asks for, else the one its session was given
    /// before, else a free one (None: every id is taken).
    fn id_for(&mut self, asked: Option<u32>, session: u64) -> Option<u32> {
        if let Some(id) = asked.or_else(|| self.given.get(&session).copied()) {
            return Some(id);
        }
        let id = free_actor_id(&self.stored)?;
        self.given.insert(session, id);
        Some(id)
    }
}

fn free_actor_id(taken: &BTreeMap<u32, u64>) -> Option<u32> {
    match taken.keys().next_back() {
        None => Some(0),
        Some(&last) => {
            last.checked_add(1).or_else(|| (0..=u32::MAX).find(|id| !taken.contains_key(id)))
        }
    }
}

type PolicyStream = Pin<Box<dyn Stream<Item = Result<PolicyUpdate, Status>> + Send>>;

impl Shared {
    fn admit<T>(&self, request: &Request<T>, call: &str) -> Result<(), Status> {
        let presented = request.metadata().get(AUTHORIZATION).and_then(|v| v.to_str().ok());
        if token_matches(presented, &self.token) {
            return Ok(());
        }
        let peer =
            request.remote_addr().map_or_else(|| "an unknown peer".to_string(), |a| a.to_string());
        let what = if presented.is_some() { "a wrong token" } else { "no token" };
        tracing::warn!("refused {call} from {peer}: {what}");
        Err(Status::unauthenticated(what))
    }

    fn ack(&self, actor: u32, stored: bool) -> EpisodeAck {
        let registry = self.registry.lock().expect("registry lock");
        EpisodeAck {
            stored,
            expected_next: registry.stored.get(&actor).copied().unwrap_or(0),
            committed: self.committed.borrow().get(&actor).copied().unwrap_or(0),
            env_steps: registry.env_steps,
            done: registry.done,
        }
    }

    /// Stores `upload` if it is the next episode of its actor (see the module's invariants).
    async fn store(&self, upload: EpisodeUpload) -> Result<EpisodeAck, Status> {
        let actor = upload.actor_id;
        let expected = {
            let registry = self.registry.lock().expect("registry lock");
            if registry.done {
                return Ok(self.ack(actor, false));
            }
            registry.stored.get(&actor).copied().unwrap_or(0)
        };
        if upload.episode != expected {
            return Ok(self.ack(actor, false));
        }
        let (episode, safety) =
            decode_episode(&upload.episode_json, &self.upload).map_err(|problem| {
                // Nothing of it was stored; the learner goes on with the other actors.
                tracing::warn!("refused actor {actor}'s episode {}: {problem}", upload.episode);
                Status::invalid_argument(format!(
                    "actor {actor} episode {}: {problem}",
                    upload.episode
                ))
            })?;
        let index = actor_episode_index(actor, upload.episode);
        if episode.summary.episode != index {
            let (claimed_actor, claimed) = split_episode_index(episode.summary.episode);
            return Err(Status::invalid_argument(format!(
                "actor {actor} uploaded its episode {} as actor {claimed_actor}'s episode {claimed}",
                upload.episode
            )));
        }
        // PACT's segments, on the learner's progress model (off the async workers).
        let (episode, annotation) = {
            let annotator = self.annotator.clone();
            tokio::task::spawn_blocking(move || {
                let annotation = pact::annotate(&episode.steps, &annotator.0, &annotator.1);
                (episode, annotation)
            })
            .await
            .map_err(|e| Status::internal(format!("annotating: {e}")))?
        };
        let annotation = annotation.map_err(|e| {
            Status::internal(format!("actor {actor} episode {}: {e}", upload.episode))
        })?;
        let steps = episode.steps.len() as u64;
        let mut queue = self.queue.lock().await;
        let Some(sender) = queue.as_ref() else { return Ok(self.ack(actor, false)) };
        let gone = || Status::unavailable("the learner is stopping");
        for step in &episode.steps {
            sender
                .send(Upward::Transition(transitions::transition(step)))
                .await
                .map_err(|_| gone())?;
        }
        sender
            .send(Upward::Episode(Box::new(FinishedEpisode { episode, annotation, safety })))
            .await
            .map_err(|_| gone())?;
        let done = {
            let mut registry = self.registry.lock().expect("registry lock");
            registry.stored.insert(actor, expected + 1);
            registry.env_steps += steps;
            registry.done = registry.env_steps >= self.config.training.max_env_steps;
            registry.done
        };
        if done {
            // The learner loop drains what is queued and returns.
            queue.take();
        }
        drop(queue);
        // A simulated actor runs no further ahead of the learner than an in-process one.
        if !done && self.simulated.lock().expect("simulated lock").contains(&actor) {
            loop {
                let collected =
                    self.registry.lock().expect("registry lock").env_steps - self.start_env_steps;
                if self.pacing.allows(collected) || self.queue.lock().await.is_none() {
                    break;
                }
                tokio::time::sleep(std::time::Duration::from_millis(2)).await;
            }
        }
        Ok(self.ack(actor, true))
    }

    fn policy(&self, snapshot: &PolicySnapshot) -> Result<Arc<PolicyUpdate>, Status> {
        let mut cache = self.encoded.lock().expect("policy cache lock");
        if let Some(update) = cache.as_ref().filter(|u| u.learner_steps == snapshot.learner_steps) {
            return Ok(update.clone());
        }
        let update = Arc::new(encode_policy(snapshot).map_err(Status::internal)?);
        *cache = Some(update.clone());
        Ok(update)
    }
}

#[tonic::async_trait]
impl LearnerService for Service {
    async fn handshake(
        &self,
        request: Request<HandshakeRequest>,
    ) -> Result<Response<HandshakeReply>, Status> {
        let shared = &self.shared;
        shared.admit(&request, "a handshake")?;
        let peer = request.remote_addr();
        let request = request.into_inner();
        let version = env!("CARGO_PKG_VERSION");
        if request.pact_version != version {
            return Err(Status::failed_precondition(format!(
                "the learner runs pact {version}, this actor {}",
                request.pact_version
            )));
        }
        if let Some(toml) = &request.config_toml {
            check_same_config(&shared.config, toml).map_err(Status::failed_precondition)?;
        }
        if let Some(id) = request.actor_id {
            let live = shared.followers.lock().expect("followers lock").get(&id).copied();
            if let Some(follower) = live.filter(|f| f.session != request.session) {
                tracing::warn!(
                    "refused a second actor with id {id}: {} policy stream(s) of a live actor {id} are open",
                    follower.streams
                );
                return Err(Status::already_exists(format!(
                    "actor id {id} is held by a live actor (its policy stream is open); start this actor with another --actor-id, or without one to be given a free id"
                )));
            }
        }
        // Checked before an id is given: a refused actor leaves nothing behind.
        let robot = match request.robot.as_str() {
            "" => shared.config.robot,
            name => match Robot::from_name(name) {
                Some(robot) => robot,
                None => {
                    return Err(Status::invalid_argument(format!(
                        "robot `{name}` is not one of {}",
                        Robot::ALL.map(Robot::name).join(", ")
                    )));
                }
            },
        };
        let mut registry = shared.registry.lock().expect("registry lock");
        let actor_id = registry
            .id_for(request.actor_id, request.session)
            .ok_or_else(|| Status::resource_exhausted("every actor id is taken"))?;
        let episodes_received = *registry.stored.entry(actor_id).or_insert(0);
        let simulated = robot == Robot::Sim;
        let mut paced = shared.simulated.lock().expect("simulated lock");
        if simulated {
            paced.insert(actor_id);
        } else {
            paced.remove(&actor_id);
        }
        drop(paced);
        let reply = HandshakeReply {
            actor_id,
            config_toml: shared.config_toml.clone(),
            state_dim: shared.state_dim,
            episodes_received,
            committed: shared.committed.borrow().get(&actor_id).copied().unwrap_or(0),
            env_steps: registry.env_steps,
            done: registry.done,
            pixel_encoder_json: shared.pixel_encoder_json.clone(),
            run_id: shared.run_id.clone(),
        };
        let released = reply.done && reply.committed >= reply.episodes_received;
        shared.joined.lock().expect("joined lock").insert(actor_id, released);
        tracing::info!(
            "actor {actor_id} ({}, {}) joined: {episodes_received} of its episodes held",
            robot.name(),
            peer.map_or_else(|| "unknown address".into(), |a| a.to_string())
        );
        Ok(Response::new(reply))
    }

    async fn send_episode(
        &self,
        request: Request<EpisodeUpload>,
    ) -> Result<Response<EpisodeAck>, Status> {
        self.shared.admit(&request, "an episode")?;
        let upload = request.into_inner();
        let lock = self
            .shared
            .storing
            .lock()
            .expect("storing lock")
            .entry(upload.actor_id)
            .or_default()
            .clone();
        // Waiting here is cancelled with the call; the store below is not.
        let guard = lock.lock_owned().await;
        let shared = self.shared.clone();
        let stored = tokio::spawn(async move {
            let _one_at_a_time = guard;
            shared.store(upload).await
        });
        let ack = stored.await.map_err(|e| Status::internal(format!("storing: {e}")))??;
        Ok(Response::new(ack))
    }

    type FollowPolicyStream = PolicyStream;

    async fn follow_policy(
        &self,
        request: Request<PolicyRequest>,
    ) -> Result<Response<PolicyStream>, Status> {
        self.shared.admit(&request, "a policy stream")?;
        let request = request.into_inner();
        let have = request.have_learner_steps;
        let shared = self.shared.clone();
        {
            let mut followers = shared.followers.lock().expect("followers lock");
            let follower = followers
                .entry(request.actor_id)
                .or_insert(Follower { session: request.session, streams: 0 });
            follower.session = request.session;
            follower.streams += 1;
        }
        let guard = FollowerGuard { shared: shared.clone(), actor: request.actor_id };
        let updates = tokio_stream::wrappers::WatchStream::new(shared.policies.clone())
            .filter(move |snapshot| have == 0 || snapshot.learner_steps != have)
            .map(move |snapshot| {
                let _live = &guard;
                shared.policy(&snapshot).map(|update| (*update).clone())
            });
        Ok(Response::new(Box::pin(updates)))
    }
}

/// Refuses an actor whose config differs from the learner's, naming the first difference
/// (`robot` is the actor's own: a real arm's actor feeds a learner that evaluates in
/// simulation).
fn check_same_config(learner: &Config, actor_toml: &str) -> Result<(), String> {
    let mut actor =
        Config::from_toml_str(actor_toml, "the actor's config").map_err(|e| e.to_string())?;
    actor.robot = learner.robot;
    let (ours, theirs) = (learner.to_toml(), actor.to_toml());
    if ours == theirs {
        return Ok(());
    }
    let (line, ours_line, theirs_line) = ours
        .lines()
        .zip(theirs.lines())
        .enumerate()
        .find(|(_, (a, b))| a != b)
        .map(|(i, (a, b))| (i + 1, a.to_string(), b.to_string()))
        .unwrap_or((
            ours.lines().count().min(theirs.lines().count()) + 1,
            "(end)".into(),
            "(end)".into(),
        ));
    Err(format!(
        "the actor's config differs from the learner's (line {line} of the resolved config: learner `{ours_line}`, actor `{theirs_line}`); start the actor without --config to take the learner's"
    ))
}

#[cfg(test)]
mod tests {
    use super::{Registry, check_same_config, free_actor_id};
    use crate::config::Config;
    use std::collections::BTreeMap;

    #[test]
    fn actor_ids_never_wrap_onto_taken_ones() {
        let taken = |ids: &[u32]| ids.iter().map(|&id| (id, 0u64)).collect::<BTreeMap<_, _>>();
        assert_eq!(free_actor_id(&taken(&[])), Some(0));
        assert_eq!(free_actor_id(&taken(&[0, 1, 5])), Some(6));
        assert_eq!(free_actor_id(&taken(&[u32::MAX])), Some(0));
        assert_eq!(free_actor_id(&taken(&[0, 1, u32::MAX])), Some(2));
    }

    /// A handshake whose reply was lost is retried by the same session: it must get the id it
    /// was given, or the actor's episodes land under an id no one follows.
    #[test]
    fn a_retried_handshake_gets_the_id_its_session_was_given() {
        let mut registry = Registry::default();
        let first = registry.id_for(None, 7).unwrap();
        registry.stored.entry(first).or_insert(0);
        assert_eq!(first, 0);
        assert_eq!(registry.id_for(None, 7), Some(0), "the retry");
        let other = registry.id_for(None, 9).unwrap();
        registry.stored.entry(other).or_insert(0);
        assert_eq!(other, 1, "another session, another id");
        assert_eq!(registry.id_for(Some(5), 7), Some(5), "an asked-for id is the one given");
        assert_eq!(registry.id_for(None, 9), Some(1));
    }

    #[test]
    fn an_actor_config_must_match_the_learners_but_for_the_robot() {
        let learner = Config::default();
        assert!(check_same_config(&learner, &learner.to_toml()).is_ok());
        let mut real_arm = learner.clone();
        real_arm.robot = crate::robot::Robot::A1xEmulated;
        assert!(
            check_same_config(&learner, &real_arm.to_toml()).is_ok(),
            "the robot is the actor's own"
        );
        let mut other = learner.clone();
        other.sac.gamma = 0.9;
        let error = check_same_config(&learner, &other.to_toml()).unwrap_err();
        assert!(error.contains("gamma") && error.contains("without --config"), "{error}");
    }
}
