//! What the actor <-> learner link carries, over gRPC on loopback against the in-process
//! channel, measured in the same run, and what one simulated actor produces.
//!
//! `cargo bench --bench link` prints, as medians over interleaved rounds:
//! - transitions/s through the in-process runtime's bounded channel (a learner thread that only
//!   counts), and through the gRPC link: the real server (token, de-duplication, PACT's
//!   annotation on a progress model, the bounded queue) and an actor's real upload path (each
//!   episode encoded, spooled and synced to disk, sent, acknowledged before the next);
//! - policy-version latency, publication on the learner to the actor holding it (over gRPC
//!   streamed and decoded into the actor's networks; the default 256 x 2 networks);
//! - one simulated actor's env steps/s (insertion, its SAC policy sampling, the scripted
//!   operator supervising, no learner to wait for): the most one actor can produce;
//! - the gRPC link's transitions/s over that. Target: at least 10x.

use std::time::Instant;

use pact::config::Config;
use pact::env::action::AGENT_ACTION_DIM;
use pact::pact::progress::ProgressModel;
use pact::rollout::{run_episode, train_seed};
use pact::task::TaskName;
use pact::teleop::scripted::Mode;
use pact::training::actor::{ActionMode, SacPolicy};
use pact::training::grpc::loopback;
use pact::training::learner::Learner;

/// The same allocator as the binary, so the figures are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const ROUNDS: usize = 5;
const EPISODES_PER_ROUND: u64 = 40;
const VERSIONS_PER_ROUND: usize = 20;
const ACTOR_EPISODES_PER_ROUND: u64 = 3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let config = Config::for_task(TaskName::Insertion).unwrap();
    let device = pact::nn::device::cpu();
    let (mut env, expert) = pact::world::make_env(&config).unwrap();
    let state_dim = env.spec().state_dim();
    let snapshot = std::sync::Arc::new(
        Learner::new(&config, state_dim, AGENT_ACTION_DIM, &[], &device).unwrap().snapshot(),
    );
    let mut operator = pact::world::make_operator(&config, expert, Mode::Supervise);
    let mut policy = SacPolicy::new(snapshot.clone(), device.clone(), ActionMode::Sample);
    // The episode every link carries: a fresh policy supervised, so it has takeovers (the
    // server annotates it as a remote learner does).
    let episode = run_episode(
        env.as_mut(),
        Some(&mut policy),
        Some(operator.as_mut()),
        0,
        train_seed(config.seed, 0),
        &|| false,
    )
    .unwrap();
    let takeovers =
        episode.steps.windows(2).filter(|w| w[1].intervention && !w[0].intervention).count()
            + episode.steps[0].intervention as usize;
    let mut progress_config = config.pact.progress.clone();
    progress_config.train_steps = 50;
    let progress =
        ProgressModel::train(&[&episode.steps], &progress_config, config.sac.gamma, 0, &device)
            .unwrap();
    println!(
        "link: one insertion episode of {} steps ({} takeovers), {EPISODES_PER_ROUND} uploads and {VERSIONS_PER_ROUND} policy versions a round, {ROUNDS} rounds",
        episode.steps.len(),
        takeovers
    );

    let (mut channel, mut grpc, mut actor) = (Vec::new(), Vec::new(), Vec::new());
    let (mut channel_latency, mut grpc_latency) = (Vec::new(), Vec::new());
    let (mut encode, mut spool, mut call) = (Vec::new(), Vec::new(), Vec::new());
    let mut next_episode = 1;
    for _ in 0..ROUNDS {
        let inproc = loopback::in_process(
            &config,
            &episode,
            &snapshot,
            EPISODES_PER_ROUND,
            VERSIONS_PER_ROUND,
        );
        channel.push(inproc.transitions_per_s);
        channel_latency.extend(inproc.policy_latency_s);
        let remote = loopback::over_grpc(
            &config,
            progress.clone(),
            &episode,
            &snapshot,
            EPISODES_PER_ROUND,
            VERSIONS_PER_ROUND,
        )
        .unwrap();
        grpc.push(remote.transitions_per_s);
        grpc_latency.extend(remote.policy_latency_s);
        encode.push(remote.encode_s);
        spool.push(remote.spool_s);
        call.push(remote.call_s);
        let started = Instant::now();
        let mut steps = 0;
        for _ in 0..ACTOR_EPISODES_PER_ROUND {
            let seed = train_seed(config.seed, next_episode);
            steps += run_episode(
                env.as_mut(),
                Some(&mut policy),
                Some(operator.as_mut()),
                next_episode,
                seed,
                &|| false,
            )
            .unwrap()
            .steps
            .len();
            next_episode += 1;
        }
        actor.push(steps as f64 / started.elapsed().as_secs_f64());
    }
    let (channel, grpc, actor) = (median(channel), median(grpc), median(actor));
    let ms = |v: &[f64], p: f64| percentile(v.to_vec(), p) * 1e3;
    println!(
        "in-process channel: {channel:.0} transitions/s; policy version p50 {:.3} ms, p99 {:.3} ms",
        ms(&channel_latency, 0.5),
        ms(&channel_latency, 0.99)
    );
    println!(
        "gRPC loopback:      {grpc:.0} transitions/s ({:.2}x the channel); policy version p50 {:.1} ms, p99 {:.1} ms",
        grpc / channel,
        ms(&grpc_latency, 0.5),
        ms(&grpc_latency, 0.99)
    );
    println!(
        "  per episode: encode {:.2} ms, spool (write, sync, forget) {:.2} ms, the call {:.2} ms",
        median(encode) * 1e3,
        median(spool) * 1e3,
        median(call) * 1e3
    );
    println!(
        "one simulated actor: {actor:.0} env steps/s (policy sampling, operator supervising, no learner)"
    );
    println!("gRPC link / one actor: {:.1}x (target: at least 10x)", grpc / actor);
}
