//! The learner on each GPU backend compiled in (`--features wgpu`, `--features cuda`), held to
//! burn-flex on the same data: the networks are initialised, the batches drawn and the policy
//! noise sampled from the host's seeded generators, so both devices run the same update and
//! may differ only by float rounding (the GPU takes burn's composed layer, burn-flex the fused
//! one; a unit test holds those two to each other). CI runs this file on `wgpu` over Mesa's
//! software Vulkan driver (lavapipe): the GPU code path without a GPU.
//!
//! A backend compiled in but without a usable device fails here, with the reason: a test that
//! skipped itself would pass on a machine that cannot run what it tests.
#![cfg(any(feature = "wgpu", feature = "cuda"))]

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use pact::checkpoint::{self, CheckpointState};
use pact::config::Config;
use pact::device::{self, Backend};
use pact::learner::Learner;
use pact::replay::Transition;
use pact::task::TaskName;

#[path = "common/synthetic.rs"]
mod synthetic;

const STATE_DIM: usize = 7;
const ACTION_DIM: usize = 3;
const STEPS: usize = 3;

fn gpu_backends() -> Vec<(Backend, Device)> {
    Backend::ALL
        .into_iter()
        .filter(|b| b.is_compiled() && !b.is_cpu())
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
    let shape = synthetic::Shape { state_dim: STATE_DIM, action_dim: ACTION_DIM, episode_steps: 20, intervention_every: Some(4) };
    synthetic::transitions(&shape, n, seed)
}

fn learner(config: &Config, device: &Device) -> Learner {
    let mut learner = Learner::new(config, STATE_DIM, ACTION_DIM, &transitions(60, 1), device).unwrap();
    synthetic::add_annotated(&mut learner, &transitions(60, 2));
    learner
}

#[derive(Default)]
struct Flatten(Vec<f32>);

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.extend(param.val().into_data().convert::<f32>().try_to_vec::<f32>().unwrap());
    }
}

fn params<M: Module>(module: &M) -> Vec<f32> {
    let mut flat = Flatten::default();
    module.visit(&mut flat);
    flat.0
}

/// The largest difference relative to the values' scale (1 for values below 1).
fn worst_relative(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / x.abs().max(1.0)).fold(0.0, f32::max)
}

#[test]
fn learner_steps_on_the_gpu_match_burn_flex() {
    let config = config();
    for (backend, device) in gpu_backends() {
        let mut cpu = learner(&config, &device::cpu());
        let mut gpu = learner(&config, &device);
        assert_eq!(Backend::of(gpu.sac.inner_device()), Some(backend));
        // The log line names the adapter (lavapipe in CI: "llvmpipe (LLVM ...)").
        let described = device::describe(&device);
        assert!(described.starts_with(&format!("{backend} on ")) && described.len() > backend.as_str().len() + 4, "{described}");
        assert_eq!(params(&cpu.sac.actor), params(&gpu.sac.actor), "{backend}: same initial actor");
        for step in 0..STEPS {
            let on_cpu = serde_json::to_value(cpu.step().unwrap()).unwrap();
            let on_gpu = serde_json::to_value(gpu.step().unwrap()).unwrap();
            let (on_cpu, on_gpu) = (on_cpu.as_object().unwrap(), on_gpu.as_object().unwrap());
            assert!(on_cpu.contains_key("grasp_loss") && on_cpu["preference_loss"].as_f64().unwrap() > 0.0, "every PACT term is live: {on_cpu:?}");
            for (name, value) in on_cpu {
                match (value.as_f64(), on_gpu[name].as_f64()) {
                    (Some(a), Some(b)) => {
                        let (a, b) = (a as f32, b as f32);
                        assert!(worst_relative(&[a], &[b]) < 2e-3, "{backend}, step {step}: {name} is {b} on the GPU, {a} on burn-flex");
                    }
                    // Flags (whether the correction applied): equal.
                    _ => assert_eq!(value, &on_gpu[name], "{backend}, step {step}: {name}"),
                }
            }
        }
        for (what, a, b) in [
            ("actor", params(&cpu.sac.actor), params(&gpu.sac.actor)),
            ("critics", params(&cpu.sac.critics), params(&gpu.sac.critics)),
            ("target critics", params(&cpu.sac.target_critics), params(&gpu.sac.target_critics)),
        ] {
            let worst = worst_relative(&a, &b);
            assert!(worst < 1e-3, "{backend}: {what} after {STEPS} steps differ by up to {worst}");
        }
    }
}

/// `pact eval` and the actor run a GPU-trained policy on the CPU: the checkpoint carries the
/// values, not the device.
#[test]
fn a_checkpoint_written_on_the_gpu_loads_on_the_cpu() {
    let config = config();
    for (backend, device) in gpu_backends() {
        let mut gpu = learner(&config, &device);
        gpu.step().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint");
        let state = CheckpointState {
            pact_version: "test".into(),
            config_toml: config.to_toml(),
            env_steps: 60,
            episodes: 3,
            learner_steps: gpu.steps,
            normalizer: gpu.normalizer.clone(),
            receipts: Default::default(),
        };
        checkpoint::save(&path, &gpu, &state).unwrap();
        let mut cpu = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
        assert_eq!(checkpoint::load(&path, &mut cpu).unwrap().learner_steps, 1);
        assert_eq!(params(&cpu.sac.actor), params(&gpu.sac.actor), "{backend}: actor");
        assert_eq!(params(&cpu.sac.critics), params(&gpu.sac.critics), "{backend}: critics");
    }
}
