//! The actor's end: `pact actor`. It joins the learner (handshake: token, version, config,
//! its id and where its episodes continue), follows the policy stream, and runs the one actor
//! loop with a link end that spools each finished episode and delivers it until acknowledged.
//!
//! When the learner cannot be reached, a simulated actor pauses (it waits in `send`, retrying
//! with backoff) and a real arm's actor keeps acting on its last parameters, the operator
//! watching, spooling episodes up to `spool_max_episodes` before it too waits. A learner that
//! is down is noticed at once (refused connections); one that stalls or a link that drops
//! silently, within a call's deadline; after that, the arm's actor asks for the learner for at
//! most `PROBE_TIMEOUT` at each episode's end (measured on the emulated A1X with the learner
//! SIGSTOPped: three episodes spooled in 31 s, the first call's deadline most of it). Whichever, it
//! rejoins (the handshake again, under its id and session) before it sends again: a learner
//! restarted from its checkpoint says there where this actor's episodes continue.
//!
//! The run done, the actor stays until the learner's final checkpoint holds every episode it
//! sent; a learner that dies before that and is restarted from an earlier checkpoint is not
//! done, and the actor goes back to acting for it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use burn::tensor::Device;
use tokio::sync::watch;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};
use tonic::{Request, Status};

use crate::config::Config;
use crate::env::action::AGENT_ACTION_DIM;
use crate::robot::Robot;
use crate::rollout::split_episode_index;
use crate::training::TrainError;
use crate::training::actor_loop::{self, ActorStart};
use crate::training::learner::{Learner, PolicySnapshot};
use crate::training::link::{ActorEnd, Upward};
use crate::vision::ObservationMode;
use crate::vision::observation::{PixelEncoder, PixelEncoderSpec};

use super::error::{LinkError, check_learner_url, check_token, transient};
use super::proto::learner_client::LearnerClient;
use super::proto::{EpisodeUpload, HandshakeReply, HandshakeRequest, PolicyRequest};
use super::spool::{Spool, SpoolRun};
use super::{AUTHORIZATION, MAX_MESSAGE_BYTES, Timing, decode_policy, encode_episode};

/// How `pact actor` reaches its learner and what it drives.
#[derive(Debug, Clone)]
pub struct ActorSettings {
    /// `http://host:port`, or `https://` with TLS.
    pub learner: String,
    pub token: String,
    /// TLS: the CA certificate (PEM) the learner's certificate is checked against, and the
    /// name it must carry (default: the URL's host).
    pub tls_ca_pem: Option<PathBuf>,
    pub tls_domain: Option<String>,
    /// The id to rejoin as (a restarted actor with its spool); default: a new one.
    pub actor_id: Option<u32>,
    /// What this actor drives (default: the learner's config's robot).
    pub robot: Option<Robot>,
    /// Where the run's success classifier is on this machine (default: the learner's path).
    pub reward_classifier: Option<std::path::PathBuf>,
    /// Who operates here (default: the learner's config's operator).
    pub operator: crate::world::person::OperatorChoice,
    /// A config to check against the learner's (refused if it differs); default: none.
    pub config: Option<Config>,
    /// Where episodes wait until checkpointed: `<spool_dir>/actor-<id>/`.
    pub spool_dir: PathBuf,
    /// A real arm's actor acts on while the learner is away until this many are spooled.
    pub spool_max_episodes: usize,
    pub timing: Timing,
    pub device: Device,
}

/// How an actor's session ended.
#[derive(Debug, Clone)]
pub struct ActorReport {
    pub actor_id: u32,
    /// Episodes the learner stored from this actor in this session.
    pub episodes_stored: u64,
    /// The run's env steps as last heard.
    pub env_steps: u64,
    pub stopped_early: bool,
    /// Episodes still waiting in the spool (not yet in a learner checkpoint).
    pub spooled: usize,
    pub spool_dir: PathBuf,
}

#[derive(Clone)]
pub(super) struct Token(MetadataValue<Ascii>);

impl Interceptor for Token {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        request.metadata_mut().insert(AUTHORIZATION, self.0.clone());
        Ok(request)
    }
}

pub(super) type Client = LearnerClient<InterceptedService<Channel, Token>>;

/// How long a finished actor waits for the learner's final checkpoint (and, should the learner
/// go meanwhile, for it to come back).
const FINAL_CHECKPOINT_WAIT: Duration = Duration::from_secs(120);

struct Backoff {
    next: Duration,
    timing: Timing,
}

impl Backoff {
    fn new(timing: Timing) -> Self {
        Self { next: timing.backoff_min, timing }
    }

    /// The pause to take now; the next one is twice as long, up to `backoff_max`.
    fn step(&mut self) -> Duration {
        let pause = self.next;
        self.next = (self.next * 2).min(self.timing.backoff_max);
        pause
    }

    /// Sleeps [`Self::step`] on this thread, waking early when `should_stop`.
    fn wait(&mut self, should_stop: &dyn Fn() -> bool) {
        let until = Instant::now() + self.step();
        while Instant::now() < until && !should_stop() {
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn reset(&mut self) {
        self.next = self.timing.backoff_min;
    }
}

fn unary<T>(message: T, timing: Timing) -> Request<T> {
    let mut request = Request::new(message);
    request.set_timeout(timing.call_timeout);
    request
}

/// How long a real arm's actor, acting on without its learner, waits for the learner to answer
/// at an episode's end before it goes on with the next episode: a learner that stalls (or a
/// link that drops without a reset) answers nothing, and the arm should not wait a full call
/// deadline between episodes for it.
const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// How much longer than `call_timeout` the actor waits for an answer before it gives a call up
/// itself: the learner ends a call at its deadline, so this only fires when no answer can come.
const CLIENT_DEADLINE_GRACE: Duration = Duration::from_secs(5);

/// Runs one call to the learner under the deadline on this side too. tonic sends
/// `call_timeout` as the `grpc-timeout` header, which only the server enforces: a call whose
/// answer never comes (a learner gone without the connection noticing) would otherwise wait
/// for ever, and with it the actor's retry loop. Given up, it is a transient failure.
async fn within_deadline<T>(
    timing: Timing,
    call: impl Future<Output = Result<T, Status>>,
) -> Result<T, Status> {
    within(timing.call_timeout + CLIENT_DEADLINE_GRACE, call).await
}

async fn within<T>(
    deadline: Duration,
    call: impl Future<Output = Result<T, Status>>,
) -> Result<T, Status> {
    tokio::time::timeout(deadline, call).await.unwrap_or_else(|_| {
        Err(Status::deadline_exceeded(format!(
            "no answer from the learner within {:.0} s",
            deadline.as_secs_f64()
        )))
    })
}

/// The client of `settings.learner`, its connection made lazily (inside the runtime). The URL
/// and token are checked first: nothing about them gets better by retrying.
pub(super) fn connect(settings: &ActorSettings) -> Result<Client, LinkError> {
    check_learner_url(&settings.learner)?;
    check_token(&settings.token)?;
    let token = MetadataValue::try_from(format!("Bearer {}", settings.token))
        .map_err(|_| LinkError::TokenNotAscii)?;
    let timing = settings.timing;
    let mut endpoint = Endpoint::from_shared(settings.learner.clone())
        .map_err(|e| LinkError::Url { url: settings.learner.clone(), problem: e.to_string() })?
        .connect_timeout(timing.call_timeout)
        .http2_keep_alive_interval(timing.keepalive_interval)
        .keep_alive_timeout(timing.keepalive_timeout)
        .keep_alive_while_idle(true);
    if uses_tls(settings) {
        let mut tls = tonic::transport::ClientTlsConfig::new();
        if let Some(path) = &settings.tls_ca_pem {
            let pem = crate::util::bounded::read(path, super::MAX_PEM_BYTES)
                .map_err(|source| LinkError::TlsCa { path: path.clone(), cause: source })?;
            if let Some(problem) = super::certificate_problem(&pem) {
                return Err(LinkError::TlsCaContent { path: path.clone(), problem });
            }
            tls = tls.ca_certificate(tonic::transport::Certificate::from_pem(pem));
        }
        if let Some(domain) = &settings.tls_domain {
            tls = tls.domain_name(domain.clone());
        }
        endpoint = endpoint.tls_config(tls).map_err(|e| LinkError::Tls(super::chain(&e)))?;
    }
    let client = LearnerClient::with_interceptor(endpoint.connect_lazy(), Token(token))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    Ok(client)
}

fn uses_tls(settings: &ActorSettings) -> bool {
    settings.learner.starts_with("https://") || settings.tls_ca_pem.is_some()
}

/// After a transient failure to join: whether the learner's port speaks the other protocol
/// (TLS to a plaintext actor, plaintext to a TLS one), which no retry mends.
fn scheme_mismatch(settings: &ActorSettings, timeout: Duration) -> Option<LinkError> {
    let authority = check_learner_url(&settings.learner).ok()?;
    let url = settings.learner.clone();
    if uses_tls(settings) {
        super::probe::speaks_plaintext_http2(&authority, timeout)
            .then_some(LinkError::LearnerSpeaksPlaintext { url })
    } else {
        super::probe::speaks_tls(&authority, timeout).then_some(LinkError::LearnerSpeaksTls { url })
    }
}

/// Runs one actor until the run has its env steps or `should_stop`.
pub fn run(
    settings: &ActorSettings,
    say: &mut dyn FnMut(&str),
    should_stop: &(dyn Fn() -> bool + Sync),
) -> Result<ActorReport, TrainError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("pact-grpc")
        .enable_all()
        .build()
        .map_err(LinkError::Runtime)?;
    // The endpoint's connection is made (and remade) inside the runtime.
    let client = {
        let _entered = runtime.enter();
        connect(settings)?
    };
    let timing = settings.timing;

    say(&format!("joining the learner at {}", settings.learner));
    let request = HandshakeRequest {
        pact_version: env!("CARGO_PKG_VERSION").into(),
        actor_id: settings.actor_id,
        config_toml: settings.config.as_ref().map(Config::to_toml),
        robot: settings.robot.map_or("", Robot::name).into(),
        // This process's: it may rejoin under its id while its old policy stream lingers.
        session: rand::random::<u64>() | 1,
    };
    let mut backoff = Backoff::new(timing);
    let reply: HandshakeReply = loop {
        if should_stop() {
            return Ok(ActorReport {
                actor_id: settings.actor_id.unwrap_or(0),
                episodes_stored: 0,
                env_steps: 0,
                stopped_early: true,
                spooled: 0,
                spool_dir: settings.spool_dir.clone(),
            });
        }
        match runtime.block_on(within_deadline(
            timing,
            client.clone().handshake(unary(request.clone(), timing)),
        )) {
            Ok(reply) => break reply.into_inner(),
            Err(status) if transient(&status) => {
                if let Some(mismatch) = scheme_mismatch(settings, timing.call_timeout) {
                    return Err(mismatch.into());
                }
                tracing::warn!(
                    "the learner at {} is not answering ({}); retrying",
                    settings.learner,
                    status.message()
                );
                backoff.wait(should_stop);
            }
            Err(status) => return Err(LinkError::refused("this actor", &status).into()),
        }
    };
    let actor = reply.actor_id;
    let mut config = Config::from_toml_str(&reply.config_toml, "the learner's config")
        .map_err(|e| LinkError::LearnerConfig(e.to_string()))?;
    if let Some(robot) = settings.robot {
        config.robot = robot;
    }
    if let Some(dir) = &settings.reward_classifier {
        config.classifier.reward_model = Some(dir.clone());
    }
    settings.operator.apply(&mut config);
    // A pixel run's policy reads the cameras through the learner's frozen encoder.
    let pixel_encoder = match config.vision.observations {
        ObservationMode::Pixels => Some(Arc::new(pixel_encoder(&reply.pixel_encoder_json)?)),
        ObservationMode::State => None,
    };
    let spool_dir = settings.spool_dir.join(format!("actor-{actor}"));
    let mut spool = Spool::open(&spool_dir).map_err(LinkError::from)?;
    if !reply.run_id.is_empty() {
        let run = SpoolRun {
            run_id: reply.run_id.clone(),
            task: config.task.to_string(),
            learner: settings.learner.clone(),
        };
        spool.bind_to_run(&run).map_err(LinkError::from)?;
    }
    spool.forget_before(reply.committed).map_err(LinkError::from)?;
    say(&format!(
        "actor {actor}: {} {} on {}; the learner holds {} of its episodes, the run {} of {} env steps; spool {} ({} waiting)",
        config.task,
        config.pact.algo,
        config.robot.name(),
        reply.episodes_received,
        reply.env_steps,
        config.training.max_env_steps,
        spool_dir.display(),
        spool.len()
    ));

    let template =
        Learner::new(&config, reply.state_dim as usize, AGENT_ACTION_DIM, &[], &settings.device)
            .map_err(|e| LinkError::LearnerConfig(e.to_string()))?
            .snapshot();
    let (publish, policies) = watch::channel(Arc::new(template.clone()));
    let done = Arc::new(AtomicBool::new(reply.done));
    let follow = || {
        runtime.spawn(follow_policy(
            client.clone(),
            actor,
            request.session,
            template.clone(),
            publish.clone(),
            done.clone(),
            timing,
        ))
    };
    let mut follower = follow();

    let mut end = RemoteEnd {
        runtime: &runtime,
        client: client.clone(),
        rejoin: HandshakeRequest { actor_id: Some(actor), ..request.clone() },
        actor,
        next_to_send: reply.episodes_received,
        env_steps: reply.env_steps,
        done: done.clone(),
        learner_lost: false,
        policies,
        real_arm: config.robot != Robot::Sim,
        jpeg_quality: config.vision.jpeg_quality,
        spool_max: settings.spool_max_episodes,
        spool,
        timing,
        should_stop,
        stored: 0,
        deferred_since: None,
    };
    let stopped = loop {
        // What an earlier session left unsent (or a restarted learner lost) goes first.
        end.deliver(false)?;
        if !end.done.load(Ordering::SeqCst) {
            end.wait_for_first_policy();
            let start = ActorStart {
                device: settings.device.clone(),
                warmup: config.training.training_starts.saturating_sub(end.env_steps as usize),
                actor,
                episodes: end.spool.last().map_or(0, |last| last + 1).max(end.next_to_send),
                pixel_encoder: pixel_encoder.clone(),
            };
            if actor_loop::act(&config, None, &mut end, start, should_stop)? {
                break true;
            }
            // A real arm's actor delivers what it deferred before it says it is done.
            end.deliver(false)?;
        }
        // The run done, the actor waits for the learner's final checkpoint to empty its spool.
        // A learner killed before that and restarted from an earlier checkpoint is not done:
        // it expects this actor's episodes from that checkpoint on, and more.
        if !end.await_final_checkpoint()? {
            break false;
        }
        tracing::info!(
            "the restarted learner is at {} env steps and expects episode {} of this actor: acting again",
            end.env_steps,
            end.next_to_send
        );
        follower.abort();
        follower = follow();
    };
    done.store(true, Ordering::SeqCst);
    follower.abort();
    Ok(ActorReport {
        actor_id: actor,
        episodes_stored: end.stored,
        env_steps: end.env_steps,
        stopped_early: stopped || should_stop(),
        spooled: end.spool.len(),
        spool_dir: end.spool.dir().to_path_buf(),
    })
}

/// The pixel encoder a learner's handshake carries (its spec, as JSON), its backbone built.
fn pixel_encoder(spec_json: &[u8]) -> Result<PixelEncoder, LinkError> {
    if spec_json.is_empty() {
        return Err(LinkError::PixelEncoder("the learner trains from pixels but sent none".into()));
    }
    let spec: PixelEncoderSpec = serde_json::from_slice(spec_json)
        .map_err(|e| LinkError::PixelEncoder(format!("not an encoder spec: {e}")))?;
    PixelEncoder::from_spec(spec).map_err(|e| LinkError::PixelEncoder(e.to_string()))
}

/// Follows the learner's policy versions into `publish`, reconnecting until `done`; the open
/// stream is what makes `actor` live to the learner (under `session`).
async fn follow_policy(
    client: Client,
    actor: u32,
    session: u64,
    template: PolicySnapshot,
    publish: watch::Sender<Arc<PolicySnapshot>>,
    done: Arc<AtomicBool>,
    timing: Timing,
) {
    let mut have = 0;
    let mut backoff = Backoff::new(timing);
    while !done.load(Ordering::SeqCst) {
        if let Ok(response) = within_deadline(
            timing,
            client.clone().follow_policy(PolicyRequest {
                actor_id: actor,
                have_learner_steps: have,
                session,
            }),
        )
        .await
        {
            let mut stream = response.into_inner();
            while let Ok(Some(update)) = stream.message().await {
                backoff.reset();
                let template = template.clone();
                let decoded =
                    tokio::task::spawn_blocking(move || decode_policy(&update, &template)).await;
                match decoded {
                    Ok(Ok(snapshot)) => {
                        have = snapshot.learner_steps;
                        publish.send_replace(Arc::new(snapshot));
                    }
                    Ok(Err(e)) => tracing::error!(
                        "a policy update from the learner does not fit this actor: {e}"
                    ),
                    Err(e) => tracing::error!("decoding a policy update: {e}"),
                }
            }
        }
        tokio::time::sleep(backoff.step()).await;
    }
}

/// The actor's link end over gRPC.
struct RemoteEnd<'r> {
    runtime: &'r tokio::runtime::Runtime,
    client: Client,
    /// The handshake under this actor's id and session, to rejoin a learner that went away.
    rejoin: HandshakeRequest,
    actor: u32,
    /// The index the learner stores next for this actor, as last heard.
    next_to_send: u64,
    /// The run's env steps as last heard, plus this actor's since.
    env_steps: u64,
    done: Arc<AtomicBool>,
    /// A call failed as if the learner were gone: rejoin before the next send.
    learner_lost: bool,
    policies: watch::Receiver<Arc<PolicySnapshot>>,
    real_arm: bool,
    /// Of the camera frames an episode carries up (a pixel run).
    jpeg_quality: u8,
    spool_max: usize,
    spool: Spool,
    timing: Timing,
    should_stop: &'r (dyn Fn() -> bool + Sync),
    stored: u64,
    /// When a real arm's actor began acting on without the learner.
    deferred_since: Option<Instant>,
}

impl RemoteEnd<'_> {
    /// Sends every spooled episode from the one the learner expects on, in order, until each
    /// is acknowledged. A real arm's actor (`may_defer`) returns instead of waiting while the
    /// spool has room; everything else waits, retrying, until delivered or stopped. After a
    /// failed call the actor rejoins first: a learner restarted from its checkpoint learns this
    /// actor's kind again (pacing) and says where its episodes continue.
    fn deliver(&mut self, may_defer: bool) -> Result<(), TrainError> {
        let mut backoff = Backoff::new(self.timing);
        while !self.done.load(Ordering::SeqCst) {
            if self.learner_lost {
                let acting_on = may_defer && self.real_arm && self.spool.len() < self.spool_max;
                match self.rejoin(if acting_on { Some(PROBE_TIMEOUT) } else { None })? {
                    Ok(reply) => {
                        self.adopt(&reply)?;
                        backoff.reset();
                        match self.deferred_since.take() {
                            Some(since) => tracing::info!(
                                "the learner is back after {:.0} s; it holds {} of this actor's episodes",
                                since.elapsed().as_secs_f64(),
                                reply.episodes_received
                            ),
                            None => tracing::info!(
                                "the learner is back; it holds {} of this actor's episodes",
                                reply.episodes_received
                            ),
                        }
                    }
                    Err(status) => {
                        if self.unreachable(&status, may_defer, &mut backoff) {
                            return Ok(());
                        }
                    }
                }
                continue;
            }
            let Some(index) = self.spool.first_from(self.next_to_send) else { return Ok(()) };
            if index != self.next_to_send {
                return Err(LinkError::SpoolGap {
                    expected: self.next_to_send,
                    actor: self.actor,
                    dir: self.spool.dir().to_path_buf(),
                }
                .into());
            }
            let upload = EpisodeUpload {
                actor_id: self.actor,
                episode: index,
                episode_json: self.spool.read(index).map_err(LinkError::from)?,
            };
            match self.runtime.block_on(within_deadline(
                self.timing,
                self.client.clone().send_episode(unary(upload, self.timing)),
            )) {
                Ok(ack) => {
                    let ack = ack.into_inner();
                    backoff.reset();
                    self.stored += u64::from(ack.stored);
                    self.next_to_send = ack.expected_next;
                    self.env_steps = ack.env_steps;
                    self.done.fetch_or(ack.done, Ordering::SeqCst);
                    self.spool.forget_before(ack.committed).map_err(LinkError::from)?;
                }
                Err(status) if transient(&status) => {
                    self.learner_lost = true;
                    if self.unreachable(&status, may_defer, &mut backoff) {
                        return Ok(());
                    }
                }
                Err(status) => {
                    return Err(LinkError::refused(format!("episode {index}"), &status).into());
                }
            }
        }
        Ok(())
    }

    /// What a call that did not reach the learner leads to: true to return from `deliver` now
    /// (a real arm's actor acting on while its spool has room, or a stop); otherwise it has
    /// waited its backoff and `deliver` tries again.
    fn unreachable(&mut self, status: &Status, may_defer: bool, backoff: &mut Backoff) -> bool {
        if may_defer && self.real_arm && self.spool.len() < self.spool_max {
            if self.deferred_since.is_none() {
                tracing::warn!(
                    "the learner is unreachable ({}): acting on with the last policy, spooling episodes",
                    status.message()
                );
                self.deferred_since = Some(Instant::now());
            }
            return true;
        }
        if (self.should_stop)() {
            return true;
        }
        tracing::warn!(
            "the learner is unreachable ({}): paused, {} spooled",
            status.message(),
            crate::util::plural::count(self.spool.len(), "episode")
        );
        backoff.wait(self.should_stop);
        false
    }

    /// One handshake under this actor's id and session (within `probe`, or the call deadline):
    /// the learner's view of this actor now, or the transient failure to try again after. A
    /// refusal is final.
    fn rejoin(
        &mut self,
        probe: Option<Duration>,
    ) -> Result<Result<HandshakeReply, Status>, TrainError> {
        let (header, limit) = probe.map_or(
            (self.timing.call_timeout, self.timing.call_timeout + CLIENT_DEADLINE_GRACE),
            |deadline| (deadline, deadline),
        );
        let mut request = Request::new(self.rejoin.clone());
        request.set_timeout(header);
        let answer = self.runtime.block_on(within(limit, self.client.clone().handshake(request)));
        match answer {
            Ok(reply) => Ok(Ok(reply.into_inner())),
            Err(status) if transient(&status) => Ok(Err(status)),
            Err(status) => Err(LinkError::refused("this actor", &status).into()),
        }
    }

    /// Takes the learner's view from a handshake (so it is reachable again): where this
    /// actor's episodes continue, the run's env steps, whether it is done, and what its
    /// checkpoint holds.
    fn adopt(&mut self, reply: &HandshakeReply) -> Result<(), TrainError> {
        self.learner_lost = false;
        self.next_to_send = reply.episodes_received;
        self.env_steps = reply.env_steps;
        self.done.store(reply.done, Ordering::SeqCst);
        Ok(self.spool.forget_before(reply.committed).map_err(LinkError::from)?)
    }

    /// Once the run is done: asks the learner (for up to `FINAL_CHECKPOINT_WAIT`, retrying
    /// while it does not answer) until its checkpoint holds everything this actor sent,
    /// forgetting the spool as it goes. Returns true when the learner answering is not done
    /// (restarted from an earlier checkpoint; its view adopted: act again). A learner gone for
    /// longer leaves the spool as it is, for a later `pact actor --actor-id`.
    fn await_final_checkpoint(&mut self) -> Result<bool, TrainError> {
        let deadline = Instant::now() + FINAL_CHECKPOINT_WAIT;
        let mut backoff = Backoff::new(self.timing);
        if self.spool.len() > 0 {
            tracing::info!(
                "the run is done at {}; waiting for the learner's final checkpoint ({} spooled)",
                crate::util::plural::count(self.env_steps, "env step"),
                crate::util::plural::count(self.spool.len(), "episode")
            );
        }
        while Instant::now() < deadline && !(self.should_stop)() && self.spool.len() > 0 {
            match self.rejoin(None)? {
                Ok(reply) if !reply.done => {
                    self.adopt(&reply)?;
                    return Ok(true);
                }
                Ok(reply) => {
                    if std::mem::take(&mut self.learner_lost) {
                        tracing::info!(
                            "the learner is back; it holds {} of this actor's episodes",
                            reply.episodes_received
                        );
                    }
                    self.spool.forget_before(reply.committed).map_err(LinkError::from)?;
                    if reply.committed >= reply.episodes_received {
                        return Ok(false);
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
                Err(status) => {
                    self.learner_lost = true;
                    tracing::warn!(
                        "the learner is unreachable ({}) before its final checkpoint: retrying for up to {:.0} s, {} spooled",
                        status.message(),
                        deadline.saturating_duration_since(Instant::now()).as_secs_f64(),
                        crate::util::plural::count(self.spool.len(), "episode")
                    );
                    backoff.wait(self.should_stop);
                }
            }
        }
        Ok(false)
    }

    /// Blocks until the learner's first policy has arrived (or a stop).
    fn wait_for_first_policy(&mut self) {
        let started = Instant::now();
        let mut warned = false;
        while !self.policies.has_changed().unwrap_or(true) && !(self.should_stop)() {
            if !warned && started.elapsed() > Duration::from_secs(10) {
                tracing::warn!("still waiting for the learner's policy stream");
                warned = true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl ActorEnd for RemoteEnd<'_> {
    fn env_steps(&self) -> u64 {
        if self.done.load(Ordering::SeqCst) { u64::MAX } else { self.env_steps }
    }

    fn policies(&self) -> watch::Receiver<Arc<PolicySnapshot>> {
        self.policies.clone()
    }

    fn send(&mut self, message: Upward) -> Result<(), TrainError> {
        match message {
            Upward::Transition(_) => {
                self.env_steps += 1;
                Ok(())
            }
            Upward::Episode(finished) => {
                let (_, index) = split_episode_index(finished.episode.summary.episode);
                self.spool
                    .put(
                        index,
                        &encode_episode(&finished.episode, finished.safety, self.jpeg_quality),
                    )
                    .map_err(LinkError::from)?;
                self.deliver(true)
            }
            Upward::Failed { actor, message } => {
                tracing::error!("actor {actor} stopped: {message}");
                Ok(())
            }
        }
    }
}
