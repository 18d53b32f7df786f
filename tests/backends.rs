//! The learner on each backend compiled in beside burn-flex (`--features ndarray`, `wgpu`,
//! `cuda`), held to burn-flex on the same data: the networks are initialised, the batches drawn
//! and the policy noise sampled from the host's seeded generators, so both devices run the same
//! update and may differ only by float rounding (the others take burn's composed layer,
//! burn-flex the fused one; a unit test holds those two to each other). CI runs this file with
//! `ndarray` and `wgpu`, the latter over Mesa's software Vulkan driver (lavapipe): the GPU code
//! path without a GPU.
//!
//! A backend compiled in but without a usable device fails here, with the reason: a test that
//! skipped itself would pass on a machine that cannot run what it tests.
#![cfg(any(feature = "ndarray", feature = "wgpu", feature = "cuda"))]

use burn::tensor::Device;
use pact::config::Config;
use pact::nn::device::{self, Backend};
use pact::rl::replay::Transition;
use pact::task::TaskName;
use pact::training::checkpoint::{self, CheckpointState};
use pact::training::learner::Learner;

#[path = "common/params.rs"]
mod params;
#[path = "common/synthetic.rs"]
mod synthetic;

use params::flatten as params;

const STATE_DIM: usize = 7;
const ACTION_DIM: usize = 3;
const STEPS: usize = 3;

/// Every backend compiled in but burn-flex, the reference.
fn other_backends() -> Vec<(Backend, Device)> {
    Backend::ALL
        .into_iter()
        .filter(|b| b.is_compiled() && *b != Backend::Flex)
        .map(|b| (b, b.open().unwrap_or_else(|e| panic!("{e}"))))
        .collect()
}

/// PACT with every term live: a learned gripper (the grasp critic and its preference term),
/// segments (the counterfactual correction) and preference pairs (the actor's preference loss).
fn config() -> Config {
    let mut config = Config { task: TaskName::Pick, ..Config::default() };
    config.sac.hidden_dims = vec![32, 32];
    config.sac.batch_size = 16;
    config
}

fn transitions(n: usize, seed: u64) -> Vec<Transition> {
    let shape = synthetic::Shape {
        state_dim: STATE_DIM,
        action_dim: ACTION_DIM,
        episode_steps: 20,
        intervention_every: Some(4),
    };
    synthetic::transitions(&shape, n, seed)
}

fn learner(config: &Config, device: &Device) -> Learner {
    let mut learner =
        Learner::new(config, STATE_DIM, ACTION_DIM, &transitions(60, 1), device).unwrap();
    synthetic::add_annotated(&mut learner, &transitions(60, 2));
    learner
}

/// The largest difference relative to the values' scale (1 for values below 1).
fn worst_relative(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / x.abs().max(1.0)).fold(0.0, f32::max)
}

#[test]
fn learner_steps_on_every_backend_match_burn_flex() {
    let config = config();
    for (backend, device) in other_backends() {
        let mut flex = learner(&config, &device::cpu());
        let mut other = learner(&config, &device);
        assert_eq!(Backend::of(other.sac.inner_device()), Some(backend));
        assert!(!pact::nn::fused::is_fused(&device), "{backend} takes burn's composed layer");
        // A GPU's log line names the adapter (lavapipe in CI: "llvmpipe (LLVM ...)").
        let described = device::describe(&device);
        if backend.is_cpu() {
            assert_eq!(described, backend.as_str());
        } else {
            assert!(
                described.starts_with(&format!("{backend} on "))
                    && described.len() > backend.as_str().len() + 4,
                "{described}"
            );
        }
        assert_eq!(
            params(&flex.sac.actor),
            params(&other.sac.actor),
            "{backend}: same initial actor"
        );
        for step in 0..STEPS {
            let on_flex = serde_json::to_value(flex.step().unwrap()).unwrap();
            let on_other = serde_json::to_value(other.step().unwrap()).unwrap();
            let (on_flex, on_other) = (on_flex.as_object().unwrap(), on_other.as_object().unwrap());
            assert!(
                on_flex.contains_key("grasp_loss")
                    && on_flex["preference_loss"].as_f64().unwrap() > 0.0,
                "every PACT term is live: {on_flex:?}"
            );
            for (name, value) in on_flex {
                match (value.as_f64(), on_other[name].as_f64()) {
                    (Some(a), Some(b)) => {
                        let (a, b) = (a as f32, b as f32);
                        assert!(
                            worst_relative(&[a], &[b]) < 2e-3,
                            "step {step}: {name} is {b} on {backend}, {a} on burn-flex"
                        );
                    }
                    // Flags (whether the correction applied): equal.
                    _ => assert_eq!(value, &on_other[name], "{backend}, step {step}: {name}"),
                }
            }
        }
        for (what, a, b) in [
            ("actor", params(&flex.sac.actor), params(&other.sac.actor)),
            ("critics", params(&flex.sac.critics), params(&other.sac.critics)),
            ("target critics", params(&flex.sac.target_critics), params(&other.sac.target_critics)),
        ] {
            let worst = worst_relative(&a, &b);
            assert!(worst < 1e-3, "{backend}: {what} after {STEPS} steps differ by up to {worst}");
        }
    }
}

/// `pact eval` and the actor run a GPU-trained policy on burn-flex: the checkpoint carries the
/// values, not the device.
#[test]
fn a_checkpoint_written_on_any_backend_loads_on_burn_flex() {
    let config = config();
    for (backend, device) in other_backends() {
        let mut other = learner(&config, &device);
        other.step().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint");
        let state = CheckpointState {
            pact_version: "test".into(),
            config_toml: config.to_toml(),
            env_steps: 60,
            episodes: 3,
            learner_steps: other.steps,
            normalizer: other.normalizer.clone(),
            receipts: Default::default(),
            wall_s: 0.0,
            reached_90: None,
            resumes_exactly: false,
        };
        checkpoint::save(&path, &other, &state).unwrap();
        let mut flex = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
        assert_eq!(checkpoint::load(&path, &mut flex).unwrap().learner_steps, 1);
        assert_eq!(params(&flex.sac.actor), params(&other.sac.actor), "{backend}: actor");
        assert_eq!(params(&flex.sac.critics), params(&other.sac.critics), "{backend}: critics");
    }
}
