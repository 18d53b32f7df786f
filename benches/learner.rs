//! Learner update throughput: burn (each backend compiled in: the CPU ones always, wgpu and cuda
//! with their features) against PyTorch eager CPU on the identical update, in the same run.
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

use std::time::Instant;

use pact::config::Config;
use pact::nn::device::Backend;
use pact::rl::replay::Transition;
use pact::training::learner::Learner;

#[path = "../tests/common/synthetic.rs"]
mod synthetic;

#[path = "common/sac_torch.rs"]
mod sac_torch;
use sac_torch::{TORCH, TorchFormulation, strongest, torch_updates_per_s};

const STATE_DIM: usize = 24;
const ACTION_DIM: usize = 6;
/// The same allocator as the binary, so the figures are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Rounds alternate burn and PyTorch so that machine noise hits both; medians are reported.
const ROUNDS: usize = 5;
const UPDATES_PER_ROUND: usize = 60;

fn transitions(n: usize, seed: u64) -> Vec<Transition> {
    let shape = synthetic::Shape {
        state_dim: STATE_DIM,
        action_dim: ACTION_DIM,
        episode_steps: 20,
        intervention_every: None,
    };
    synthetic::transitions(&shape, n, seed)
}

fn burn_updates_per_s(learner: &mut Learner) -> f64 {
    let start = Instant::now();
    for _ in 0..UPDATES_PER_ROUND {
        learner.step().unwrap();
    }
    UPDATES_PER_ROUND as f64 / start.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let config = Config::default();
    let threads = config.training.compute_threads;
    if threads > 0 {
        pact::nn::device::set_compute_threads(threads);
    }
    let demos = transitions(2_000, 1);
    let online = transitions(2_000, 2);
    // Every backend compiled in (the GPU ones with `--features wgpu` / `cuda`); one whose device
    // does not open is reported as such, not measured.
    let mut unavailable = Vec::new();
    let mut learners: Vec<(Backend, Learner)> = Backend::ALL
        .into_iter()
        .filter(|backend| backend.is_compiled())
        .filter_map(|backend| {
            backend.open().map_err(|e| unavailable.push(e)).ok().map(|device| (backend, device))
        })
        .map(|(backend, device)| {
            let mut learner =
                Learner::new(&config, STATE_DIM, ACTION_DIM, &demos, &device).unwrap();
            for t in &online {
                learner.add(t).unwrap();
            }
            learner.step().unwrap(); // warm-up: first-use allocations
            (backend, learner)
        })
        .collect();

    let mut pact_learner =
        Learner::new(&config, STATE_DIM, ACTION_DIM, &demos, &pact::nn::device::cpu()).unwrap();
    synthetic::add_annotated(&mut pact_learner, &online);
    pact_learner.step().unwrap();

    let mut burn: Vec<Vec<f64>> = vec![Vec::new(); learners.len()];
    let mut pact_rounds = Vec::new();
    // The GPU baselines only beside a GPU backend; a formulation that fails once (no torch, no
    // CUDA GPU) is not tried again.
    let measure_gpu = learners.iter().any(|(backend, _)| !backend.is_cpu());
    let formulations: Vec<&TorchFormulation> =
        TORCH.iter().filter(|f| !f.gpu || measure_gpu).collect();
    let mut torch: Vec<Result<Vec<f64>, String>> =
        formulations.iter().map(|_| Ok(Vec::new())).collect();
    for _ in 0..ROUNDS {
        for (i, (_, learner)) in learners.iter_mut().enumerate() {
            burn[i].push(burn_updates_per_s(learner));
        }
        pact_rounds.push(burn_updates_per_s(&mut pact_learner));
        for (formulation, rounds) in formulations.iter().zip(torch.iter_mut()) {
            if let Ok(values) = rounds {
                match torch_updates_per_s(formulation, STATE_DIM, UPDATES_PER_ROUND) {
                    Ok(v) => values.push(v),
                    Err(e) => *rounds = Err(e),
                }
            }
        }
    }
    println!(
        "learner update benchmark: batch 256, state {STATE_DIM}, action {ACTION_DIM}, {ROUNDS} interleaved rounds of {UPDATES_PER_ROUND} updates, medians"
    );
    println!(
        "  burn compute threads: {} (training.compute_threads); ratios against the strongest PyTorch formulation on the same kind of device, with its default threads (one per core)",
        if threads > 0 { threads.to_string() } else { "rayon default".into() }
    );
    let torch_medians: Vec<Option<f64>> =
        torch.iter().map(|r| r.as_ref().ok().map(|v| median(v.clone()))).collect();
    for (i, (backend, _)) in learners.iter().enumerate() {
        let v = median(burn[i].clone());
        match strongest(&formulations, &torch_medians, !backend.is_cpu()) {
            Some((name, t)) => println!(
                "  burn-{:<10} {v:>8.1} updates/s   {:.2}x {name}",
                backend.as_str(),
                v / t
            ),
            None => println!("  burn-{:<10} {v:>8.1} updates/s", backend.as_str()),
        }
    }
    for e in &unavailable {
        println!("  not measured: {e}");
    }
    let plain = median(burn[0].clone());
    let with_pact = median(pact_rounds);
    println!(
        "  burn-flex PACT   {with_pact:>8.1} updates/s   {:.2}x the plain burn-flex update (25% of online rows in segments, 16 preference pairs)",
        with_pact / plain
    );
    for (formulation, rounds) in formulations.iter().zip(&torch) {
        match rounds {
            Ok(values) => {
                let t = median(values.clone());
                match formulation.gpu {
                    true => println!(
                        "  {:<16} {t:>8.1} updates/s   ({})",
                        formulation.name, formulation.what
                    ),
                    false => println!(
                        "  {:<16} {t:>8.1} updates/s   ({}; burn-flex is {:.2}x of it)",
                        formulation.name,
                        formulation.what,
                        plain / t
                    ),
                }
            }
            Err(e) => println!(
                "  {:<16} not measured: {e}{}",
                formulation.name,
                if formulation.gpu { "" } else { " (pip install torch)" }
            ),
        }
    }
}
