//! Learner update throughput: burn (each compiled CPU backend) against PyTorch eager CPU on the
//! identical update, in the same run.
//!
//! One update = 2 critic steps + 1 actor step + 1 temperature step, batch 256 (128 online + 128
//! demo), state 24 (insertion), action 6, MLP 256x2 LayerNorm + tanh, 2 critics, Adam.
//! `cargo bench --bench learner` prints updates/s per side and the burn/PyTorch ratio, and the
//! cost of PACT's terms: the same update with a quarter of the online rows inside detected
//! segments (A_cf from the target critics, corrected targets) and a preference batch of 16.
//! PyTorch runs `benches/sac_update_torch.py` with `python3` (or `$PACT_TORCH_PYTHON`) in each
//! formulation of [`TORCH`]: the separate-critic one, the batched ensemble with fused and with
//! multi-tensor Adam (the strongest eager CPU formulations we could write), and one thread;
//! burn's ratio is to the fastest multi-threaded one. If torch is not importable the baselines
//! are reported as missing, never invented.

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

/// One way of writing the update in PyTorch (`benches/sac_update_torch.py`'s options).
struct TorchFormulation {
    /// The bench line's name.
    name: &'static str,
    what: &'static str,
    args: &'static [&'static str],
    /// Intra-op threads (0: PyTorch's default, one per core).
    threads: usize,
}

/// The baselines: the straightforward one (separate critics, Adam's default loop), the fastest
/// eager formulation (a batched ensemble, fused or multi-tensor Adam), and the straightforward
/// one on one thread.
const TORCH: [TorchFormulation; 4] = [
    TorchFormulation { name: "pytorch-cpu", what: "separate critics, default Adam", args: &["--formulation", "separate"], threads: 0 },
    TorchFormulation { name: "pytorch-batched", what: "baddbmm ensemble, fused Adam", args: &["--formulation", "batched", "--adam", "fused"], threads: 0 },
    TorchFormulation { name: "pytorch-foreach", what: "baddbmm ensemble, foreach Adam", args: &["--formulation", "batched", "--adam", "foreach"], threads: 0 },
    TorchFormulation { name: "pytorch-cpu-1t", what: "separate critics, 1 thread", args: &["--formulation", "separate"], threads: 1 },
];

/// PyTorch's updates/s for one formulation.
fn torch_updates_per_s(formulation: &TorchFormulation) -> Result<f64, String> {
    let python = std::env::var("PACT_TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/sac_update_torch.py");
    let output = Command::new(&python)
        .args([script, "--updates", &UPDATES_PER_ROUND.to_string(), "--threads", &formulation.threads.to_string()])
        .args(formulation.args)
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
    let mut torch: Vec<Vec<f64>> = vec![Vec::new(); TORCH.len()];
    let mut torch_error = None;
    for _ in 0..ROUNDS {
        for (i, (_, learner)) in learners.iter_mut().enumerate() {
            burn[i].push(burn_updates_per_s(learner));
        }
        pact_rounds.push(burn_updates_per_s(&mut pact_learner));
        if torch_error.is_none() {
            match TORCH.iter().map(torch_updates_per_s).collect::<Result<Vec<f64>, String>>() {
                Ok(round) => round.into_iter().enumerate().for_each(|(i, v)| torch[i].push(v)),
                Err(e) => torch_error = Some(e),
            }
        }
    }
    println!("learner update benchmark: batch 256, state {STATE_DIM}, action {ACTION_DIM}, {ROUNDS} interleaved rounds of {UPDATES_PER_ROUND} updates, medians");
    println!(
        "  burn compute threads: {} (training.compute_threads); ratios against the strongest PyTorch formulation with its default threads (one per core)",
        if threads > 0 { threads.to_string() } else { "rayon default".into() }
    );
    let torch_medians: Option<Vec<f64>> = torch_error.is_none().then(|| torch.iter().map(|v| median(v.clone())).collect());
    // The strongest multi-threaded formulation (the 1-thread line is a reference, not a rival).
    let strongest = torch_medians.as_ref().map(|m| {
        let (i, v) = m.iter().enumerate().filter(|(i, _)| TORCH[*i].threads == 0).fold((0, 0.0), |best, (i, &v)| if v > best.1 { (i, v) } else { best });
        (TORCH[i].name, v)
    });
    for (i, (backend, _)) in learners.iter().enumerate() {
        let v = median(burn[i].clone());
        match strongest {
            Some((name, t)) => println!("  burn-{:<10} {v:>8.1} updates/s   {:.2}x {name}", backend.as_str(), v / t),
            None => println!("  burn-{:<10} {v:>8.1} updates/s", backend.as_str()),
        }
    }
    let plain = median(burn[0].clone());
    let with_pact = median(pact_rounds);
    println!("  burn-flex PACT   {with_pact:>8.1} updates/s   {:.2}x the plain burn-flex update (25% of online rows in segments, 16 preference pairs)", with_pact / plain);
    match (torch_medians, torch_error) {
        (Some(medians), _) => {
            for (formulation, t) in TORCH.iter().zip(medians) {
                println!("  {:<16} {t:>8.1} updates/s   ({}; burn-flex is {:.2}x of it)", formulation.name, formulation.what, plain / t);
            }
        }
        (None, Some(e)) => println!("  pytorch          not measured: {e} (pip install torch)"),
        (None, None) => {}
    }
}
