//! Learner update throughput: burn (each compiled CPU backend) against PyTorch eager CPU on the
//! identical update, in the same run.
//!
//! One update = 2 critic steps + 1 actor step + 1 temperature step, batch 256 (128 online + 128
//! demo), state 24 (insertion), action 6, MLP 256x2 LayerNorm + tanh, 2 critics, Adam.
//! `cargo bench --bench learner` prints updates/s per side and the burn/PyTorch ratio, and the
//! cost of PACT's terms: the same update with a quarter of the online rows inside detected
//! segments (A_cf from the target critics, corrected targets) and a preference batch of 16.
//! PyTorch runs `benches/sac_update_torch.py` with `python3` (or `$PACT_TORCH_PYTHON`); if torch
//! is not importable the baseline is reported as missing, never invented.

use std::process::Command;
use std::time::Instant;

use pact::config::Config;
use pact::device::Backend;
use pact::learner::Learner;
use pact::pact::preference::{PreferencePair, takeover_id};
use pact::pact::segments::{Segment, SegmentKind};
use pact::pact::{EpisodeAnnotation, LabelledSegment};
use pact::replay::Transition;

#[path = "../tests/common/synthetic.rs"]
mod synthetic;

const STATE_DIM: usize = 24;
const ACTION_DIM: usize = 6;
/// The same allocator as the binary, so the figures are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Rounds alternate burn and PyTorch so that machine noise hits both; medians are reported.
const ROUNDS: usize = 5;
const UPDATES_PER_ROUND: usize = 60;

fn transitions(n: usize, seed: u64) -> Vec<Transition> {
    let shape = synthetic::Shape { state_dim: STATE_DIM, action_dim: ACTION_DIM, episode_steps: 20, intervention_every: None };
    synthetic::transitions(&shape, n, seed)
}

/// Online episodes of 20 steps, each with one takeover at step 10 and its segment [5, 9], added
/// and annotated as the actor would.
fn add_annotated(learner: &mut Learner, online: &[Transition]) {
    for episode in online.chunks(20) {
        for t in episode {
            learner.add(t).unwrap();
        }
        let id = episode[0].episode;
        let at = &episode[10.min(episode.len() - 1)];
        learner.annotate(&EpisodeAnnotation {
            episode: id,
            progress: Vec::new(),
            segments: vec![LabelledSegment {
                id: takeover_id(id, 0),
                segment: Segment { start: 5, end: 9, intervention_step: 10, kind: SegmentKind::Unrecovered },
            }],
            pairs: vec![PreferencePair {
                id: takeover_id(id, 0),
                state: at.state.clone(),
                human: at.action.clone(),
                policy: at.action.iter().map(|a| -a).collect(),
            }],
        });
    }
}

fn burn_updates_per_s(learner: &mut Learner) -> f64 {
    let start = Instant::now();
    for _ in 0..UPDATES_PER_ROUND {
        learner.step().unwrap();
    }
    UPDATES_PER_ROUND as f64 / start.elapsed().as_secs_f64()
}

/// PyTorch's updates/s with `threads` intra-op threads (0: its default, one per core).
fn torch_updates_per_s(threads: usize) -> Result<f64, String> {
    let python = std::env::var("PACT_TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/sac_update_torch.py");
    let output = Command::new(&python)
        .args([script, "--updates", &UPDATES_PER_ROUND.to_string(), "--threads", &threads.to_string()])
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr.lines().last().unwrap_or("").to_string();
        return Err(format!("{python} {script} failed: {last}"));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    stdout
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| format!("unexpected output: {stdout}"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let config = Config::default();
    let threads = config.training.compute_threads;
    if threads > 0 {
        pact::device::set_compute_threads(threads);
    }
    let demos = transitions(2_000, 1);
    let online = transitions(2_000, 2);
    let mut learners: Vec<(Backend, Learner)> = [Backend::Flex, Backend::NdArray]
        .into_iter()
        .map(|backend| {
            let mut learner = Learner::new(&config, STATE_DIM, ACTION_DIM, &demos, &backend.device()).unwrap();
            for t in &online {
                learner.add(t).unwrap();
            }
            learner.step().unwrap(); // warm-up: first-use allocations
            (backend, learner)
        })
        .collect();

    let mut pact_learner = Learner::new(&config, STATE_DIM, ACTION_DIM, &demos, &Backend::Flex.device()).unwrap();
    add_annotated(&mut pact_learner, &online);
    pact_learner.step().unwrap();

    let mut burn: Vec<Vec<f64>> = vec![Vec::new(); learners.len()];
    let mut pact_rounds = Vec::new();
    let mut torch = Vec::new();
    let mut torch_one_thread = Vec::new();
    let mut torch_error = None;
    for _ in 0..ROUNDS {
        for (i, (_, learner)) in learners.iter_mut().enumerate() {
            burn[i].push(burn_updates_per_s(learner));
        }
        pact_rounds.push(burn_updates_per_s(&mut pact_learner));
        if torch_error.is_none() {
            match torch_updates_per_s(0).and_then(|default| torch_updates_per_s(1).map(|one| (default, one))) {
                Ok((default, one)) => {
                    torch.push(default);
                    torch_one_thread.push(one);
                }
                Err(e) => torch_error = Some(e),
            }
        }
    }
    println!("learner update benchmark: batch 256, state {STATE_DIM}, action {ACTION_DIM}, {ROUNDS} interleaved rounds of {UPDATES_PER_ROUND} updates, medians");
    println!("  burn compute threads: {} (training.compute_threads); ratios against PyTorch with its default threads (one per core)", if threads > 0 { threads.to_string() } else { "rayon default".into() });
    let torch_median = (!torch.is_empty()).then(|| median(torch.clone()));
    for (i, (backend, _)) in learners.iter().enumerate() {
        let v = median(burn[i].clone());
        match torch_median {
            Some(t) => println!("  burn-{:<8} {v:>8.1} updates/s   {:.2}x PyTorch", backend.as_str(), v / t),
            None => println!("  burn-{:<8} {v:>8.1} updates/s", backend.as_str()),
        }
    }
    let plain = median(burn[0].clone());
    let with_pact = median(pact_rounds);
    println!("  burn-flex PACT {with_pact:>8.1} updates/s   {:.2}x the plain burn-flex update (25% of online rows in segments, 16 preference pairs)", with_pact / plain);
    match (torch_median, torch_error) {
        (Some(t), _) => {
            println!("  pytorch-cpu    {t:>8.1} updates/s   (eager, benches/sac_update_torch.py, default threads)");
            let one = median(torch_one_thread);
            println!("  pytorch-cpu-1t {one:>8.1} updates/s   (1 thread; burn-flex is {:.2}x of it)", plain / one);
        }
        (None, Some(e)) => println!("  pytorch-cpu    not measured: {e} (pip install torch)"),
        (None, None) => {}
    }
}
