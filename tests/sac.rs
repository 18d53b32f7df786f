//! The SAC agent's invariants and checkpoints, on small synthetic data.

use burn::module::Module;
use pact::config::Config;
use pact::nn::device;
use pact::rl::replay::Transition;
use pact::rl::sac::TensorBatch;
use pact::training::checkpoint::{self, CheckpointState};
use pact::training::learner::Learner;

#[path = "common/params.rs"]
mod params;
#[path = "common/synthetic.rs"]
mod synthetic;

use params::flatten as params;

const STATE_DIM: usize = 5;
const ACTION_DIM: usize = 3;

fn small_config() -> Config {
    let mut config = Config::default();
    config.sac.hidden_dims = vec![16, 16];
    config.sac.batch_size = 8;
    config
}

fn transitions(n: usize, seed: u64) -> Vec<Transition> {
    let shape = synthetic::Shape {
        state_dim: STATE_DIM,
        action_dim: ACTION_DIM,
        episode_steps: 10,
        intervention_every: Some(3),
    };
    synthetic::transitions(&shape, n, seed)
}

fn learner(config: &Config) -> Learner {
    let mut learner =
        Learner::new(config, STATE_DIM, ACTION_DIM, &transitions(40, 1), &device::cpu()).unwrap();
    for t in transitions(40, 2) {
        learner.add(&t).unwrap();
    }
    learner
}

fn batch(learner: &Learner) -> TensorBatch {
    TensorBatch::new(&learner.sample(0).unwrap(), STATE_DIM, ACTION_DIM, learner.sac.inner_device())
}

/// The counters a checkpoint of `learner` would carry at 80 env steps.
fn checkpoint_state(config: &Config, learner: &Learner) -> CheckpointState {
    CheckpointState {
        pact_version: "test".into(),
        config_toml: config.to_toml(),
        env_steps: 80,
        episodes: 8,
        learner_steps: learner.steps,
        normalizer: learner.normalizer.clone(),
        receipts: Default::default(),
        wall_s: 0.0,
        reached_90: None,
        resumes_exactly: false,
    }
}

/// A learner after five steps, saved as `checkpoint` in a fresh temporary directory.
fn saved_after_five_steps(
    config: &Config,
) -> (Learner, tempfile::TempDir, std::path::PathBuf, CheckpointState) {
    let mut original = learner(config);
    for _ in 0..5 {
        original.step().unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("checkpoint");
    let state = checkpoint_state(config, &original);
    checkpoint::save(&path, &original, &state).unwrap();
    (original, dir, path, state)
}

/// A learner for a task with a learned gripper: it carries a grasp critic.
fn grasp_config() -> Config {
    let mut config = small_config();
    config.task = pact::task::TaskName::Pick;
    config
}

/// A batch with the grasp critic's inputs, as the learner builds them.
fn grasp_batch(learner: &Learner) -> TensorBatch {
    grasp_batch_with(learner, 1.0)
}

/// The same, with the gripper-preference margin loss at weight `preference_weight`.
fn grasp_batch_with(learner: &Learner, preference_weight: f64) -> TensorBatch {
    let sampled = learner.sample(0).unwrap();
    let mut batch = TensorBatch::new(&sampled, STATE_DIM, ACTION_DIM, learner.sac.inner_device());
    batch.grasp = Some(pact::rl::sac::grasp::GraspInputs {
        actions: sampled.grasp_actions.clone(),
        toggled: sampled.gripper_toggles.clone(),
        rewards: sampled.rewards.clone(),
        terminals: sampled.terminals.clone(),
        dispreferred: sampled.dispreferred_grasp_actions.clone(),
        preference_weight,
        preference_margin: 0.05,
    });
    batch
}

#[test]
fn the_target_critics_equal_the_critics_at_init() {
    let learner = learner(&small_config());
    assert_eq!(params(&learner.sac.target_critics), params(&learner.sac.critics.valid()));
    let b = batch(&learner);
    let online = learner.sac.critics.valid().min(b.states.clone(), b.actions.clone());
    let target = learner.sac.target_critics.min(b.states, b.actions);
    assert_eq!(online.into_data(), target.into_data());
}

#[test]
fn an_actor_step_leaves_the_critics_unchanged() {
    let mut learner = learner(&small_config());
    let critics = params(&learner.sac.critics);
    let targets = params(&learner.sac.target_critics);
    let actor = params(&learner.sac.actor);
    let b = batch(&learner);
    learner.sac.update_actor(&b);
    assert_eq!(params(&learner.sac.critics), critics, "critic parameters moved");
    assert_eq!(params(&learner.sac.target_critics), targets);
    assert_ne!(params(&learner.sac.actor), actor, "the actor did not move");
}

#[test]
fn a_critic_step_moves_the_target_by_exactly_tau() {
    let config = small_config();
    let tau = config.sac.tau as f32;
    let mut learner = learner(&config);
    let old_target = params(&learner.sac.target_critics);
    let b = batch(&learner);
    learner.sac.update_critic(&b);
    let online = params(&learner.sac.critics);
    let new_target = params(&learner.sac.target_critics);
    assert_ne!(new_target, old_target);
    for ((new, old), on) in new_target.iter().zip(&old_target).zip(&online) {
        let expected = tau * on + (1.0 - tau) * old;
        assert!((new - expected).abs() <= 1e-6 * (1.0 + expected.abs()), "{new} vs {expected}");
    }
}

#[test]
fn the_temperature_falls_while_entropy_is_above_target() {
    let mut learner = learner(&small_config());
    let b = batch(&learner);
    let (actor, log_prob) = learner.sac.update_actor(&b);
    // A fresh policy on [-1, 1]^3 has entropy well above -|A|/2 = -1.5.
    assert!(actor.entropy as f64 > learner.sac.target_entropy());
    let before = learner.sac.config.initial_temperature as f32;
    let metrics = learner.sac.update_temperature(log_prob);
    assert!(metrics.alpha < before, "{} !< {before}", metrics.alpha);
}

#[test]
fn learner_steps_reduce_the_critic_loss_on_fixed_data() {
    let mut learner = learner(&small_config());
    let first = learner.step().unwrap().critic.critic_loss;
    let mut last = first;
    for _ in 0..200 {
        last = learner.step().unwrap().critic.critic_loss;
    }
    assert!(last < first, "critic loss {first} -> {last}");
}

#[test]
fn a_non_finite_step_is_a_divergence_error_naming_network_and_step() {
    let mut learner = learner(&small_config());
    learner.step().unwrap();
    learner.step().unwrap();
    // A poisoned input (what a NaN observation or a diverged statistic would do).
    learner.normalizer.mean[0] = f32::NAN;
    let err = learner.step().unwrap_err();
    assert!(
        matches!(
            err,
            pact::training::learner::StepError::Diverged { step: 3, network: "critic", .. }
        ),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains("learner step 3") && text.contains("last finite step: critic loss"),
        "{text}"
    );
}

#[test]
fn a_checkpoint_round_trips_bit_identically() {
    let config = small_config();
    let (mut original, dir, path, state) = saved_after_five_steps(&config);
    // Saving again replaces it atomically and leaves nothing beside it.
    checkpoint::save(&path, &original, &state).unwrap();
    let mut names: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names, vec![std::ffi::OsString::from("checkpoint")]);

    let mut restored = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    let loaded = checkpoint::load(&path, &mut restored).unwrap();
    assert_eq!(loaded, state);
    assert_eq!(params(&restored.sac.actor), params(&original.sac.actor));
    assert_eq!(params(&restored.sac.critics), params(&original.sac.critics));
    assert_eq!(params(&restored.sac.target_critics), params(&original.sac.target_critics));
    assert_eq!(params(&restored.sac.temperature), params(&original.sac.temperature));
    assert_eq!(restored.online, original.online);
    assert_eq!(restored.demo, original.demo);
    assert_eq!(restored.normalizer, original.normalizer);
    assert_eq!(restored.steps, original.steps);
    // Optimiser state came back too: the next steps are identical.
    for _ in 0..3 {
        assert_eq!(restored.step().unwrap(), original.step().unwrap());
    }
    assert_eq!(params(&restored.sac.critics), params(&original.sac.critics));
}

#[test]
fn a_damaged_checkpoint_is_a_clear_error() {
    let config = small_config();
    let original = learner(&config);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck");
    let state = CheckpointState {
        pact_version: "test".into(),
        config_toml: config.to_toml(),
        env_steps: 0,
        episodes: 0,
        learner_steps: 0,
        normalizer: original.normalizer.clone(),
        receipts: Default::default(),
        wall_s: 0.0,
        reached_90: None,
        resumes_exactly: false,
    };
    checkpoint::save(&path, &original, &state).unwrap();
    let critics = std::fs::read(path.join("critics.bpk")).unwrap();
    std::fs::write(path.join("critics.bpk"), b"not a network").unwrap();
    let mut restored = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    let err = checkpoint::load(&path, &mut restored).err().unwrap().to_string();
    assert!(err.contains("critics.bpk"), "{err}");
    std::fs::write(path.join("critics.bpk"), critics).unwrap();
    std::fs::write(path.join("state.json"), b"{").unwrap();
    let err = checkpoint::load(&path, &mut restored).err().unwrap().to_string();
    assert!(err.contains("state.json"), "{err}");
    let err = checkpoint::read_state(&dir.path().join("missing")).err().unwrap().to_string();
    assert!(err.contains("missing"), "{err}");
}

#[test]
fn a_flipped_byte_in_any_checkpoint_file_is_caught_and_named() {
    let config = small_config();
    let (_, dir, path, _) = saved_after_five_steps(&config);
    let mut names: Vec<String> = std::fs::read_dir(&path)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.retain(|n| n != "manifest.json");
    names.sort();
    assert!(names.len() >= 10, "{names:?}");
    for name in &names {
        let file = path.join(name);
        let original = std::fs::read(&file).unwrap();
        let mut flipped = original.clone();
        let middle = flipped.len() / 2;
        flipped[middle] ^= 0x10;
        std::fs::write(&file, &flipped).unwrap();
        let mut restored =
            Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
        let err = checkpoint::load(&path, &mut restored)
            .err()
            .unwrap_or_else(|| panic!("{name} flipped was accepted"))
            .to_string();
        assert!(err.contains(name.as_str()) && err.contains("corrupt"), "{name}: {err}");
        std::fs::write(&file, &original).unwrap();
    }
    // A save interrupted between its two renames leaves only the previous checkpoint, as
    // `<dir>.old`: loading uses it.
    std::fs::rename(&path, path.with_extension("old")).unwrap();
    let mut restored = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    assert_eq!(checkpoint::load(&path, &mut restored).unwrap().learner_steps, 5);
    drop(dir);
}

#[test]
fn only_learned_gripper_tasks_get_a_grasp_critic() {
    assert!(learner(&small_config()).sac.grasp.is_none());
    let learner = learner(&grasp_config());
    let grasp = learner.sac.grasp.as_ref().expect("pick learns its gripper");
    assert_eq!(params(&grasp.target), params(&grasp.network.valid()));
    // The continuous networks start the same with or without it (own init stream).
    assert_eq!(params(&learner.sac.actor), params(&self::learner(&small_config()).sac.actor));
}

#[test]
fn a_grasp_critic_step_leaves_the_actor_and_critics_alone_and_the_reverse() {
    let mut learner = learner(&grasp_config());
    let batch = grasp_batch(&learner);
    let (actor, critics, targets) = (
        params(&learner.sac.actor),
        params(&learner.sac.critics),
        params(&learner.sac.target_critics),
    );
    let grasp_before = params(&learner.sac.grasp.as_ref().unwrap().network);
    let metrics = learner.sac.update_grasp_critic(&batch).expect("a grasp critic and its inputs");
    assert!(metrics.grasp_loss.is_finite() && metrics.grasp_loss > 0.0);
    assert_ne!(
        params(&learner.sac.grasp.as_ref().unwrap().network),
        grasp_before,
        "the grasp critic learned nothing"
    );
    assert_eq!(params(&learner.sac.actor), actor);
    assert_eq!(params(&learner.sac.critics), critics);
    assert_eq!(params(&learner.sac.target_critics), targets);

    let grasp = (
        params(&learner.sac.grasp.as_ref().unwrap().network),
        params(&learner.sac.grasp.as_ref().unwrap().target),
    );
    learner.sac.update_critic(&batch);
    learner.sac.update_actor(&batch);
    assert_ne!(params(&learner.sac.critics), critics);
    assert_eq!(
        (
            params(&learner.sac.grasp.as_ref().unwrap().network),
            params(&learner.sac.grasp.as_ref().unwrap().target)
        ),
        grasp
    );
}

#[test]
fn a_grasp_critic_step_moves_its_target_by_exactly_tau() {
    let mut learner = learner(&grasp_config());
    let batch = grasp_batch(&learner);
    let target_before = params(&learner.sac.grasp.as_ref().unwrap().target);
    learner.sac.update_grasp_critic(&batch).unwrap();
    let grasp = learner.sac.grasp.as_ref().unwrap();
    let tau = learner.sac.config.tau as f32;
    for ((after, before), online) in
        params(&grasp.target).iter().zip(&target_before).zip(params(&grasp.network.valid()))
    {
        let expected = tau * online + (1.0 - tau) * before;
        assert!((after - expected).abs() < 1e-6, "{after} vs {expected}");
    }
}

/// The margin loss makes the grasp critic rank the operator's command first on the rows that
/// carry a gripper preference; at weight 0 it is only measured and the ranking is left to TD.
#[test]
fn the_gripper_preference_ranks_the_operators_command_first() {
    let mut config = grasp_config();
    config.sac.batch_size = 64;
    let run = |weight: f64| {
        let mut learner = learner(&config);
        let batch = grasp_batch_with(&learner, weight);
        let first = learner.sac.update_grasp_critic(&batch).unwrap();
        let mut last = first;
        for _ in 0..300 {
            last = learner.sac.update_grasp_critic(&batch).unwrap();
        }
        (first, last)
    };
    let (first, applied) = run(1.0);
    assert!(
        first.grasp_preference_ratio > 0.1,
        "the synthetic batch has preference rows: {first:?}"
    );
    assert!(first.grasp_preference_loss > 0.0, "{first:?}");
    assert_eq!(applied.grasp_preference_agreement, 1.0, "{applied:?}");
    assert!(
        applied.grasp_preference_loss < 0.1 * first.grasp_preference_loss,
        "{first:?} -> {applied:?}"
    );
    let (_, measured) = run(0.0);
    assert!(
        measured.grasp_preference_loss > applied.grasp_preference_loss,
        "{measured:?} vs {applied:?}"
    );
}

#[test]
fn learner_steps_train_the_grasp_critic_on_every_critic_step() {
    let mut learner = learner(&grasp_config());
    let first = learner.step().unwrap().grasp.expect("grasp metrics").grasp_loss;
    let mut last = first;
    for _ in 0..60 {
        last = learner.step().unwrap().grasp.expect("grasp metrics").grasp_loss;
    }
    assert!(last < first, "grasp loss {first} -> {last}");
    // The synthetic data toggles the gripper on every third transition: the batches see it
    // about a third of the time (8-row batches, so averaged over many).
    let ratio =
        (0..40).map(|_| learner.step().unwrap().grasp.unwrap().grasp_toggle_ratio).sum::<f32>()
            / 40.0;
    assert!(ratio > 0.2 && ratio < 0.47, "toggle ratio {ratio}");
}

#[test]
fn a_checkpoint_with_a_grasp_critic_round_trips() {
    let config = grasp_config();
    let (mut original, _dir, path, state) = saved_after_five_steps(&config);
    for file in ["grasp_critic.bpk", "grasp_target.bpk", "grasp_critic_optimizer.bpk"] {
        assert!(path.join(file).is_file(), "{file} missing");
    }
    let mut restored = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    assert_eq!(checkpoint::load(&path, &mut restored).unwrap(), state);
    let (a, b) = (restored.sac.grasp.as_ref().unwrap(), original.sac.grasp.as_ref().unwrap());
    assert_eq!(params(&a.network), params(&b.network));
    assert_eq!(params(&a.target), params(&b.target));
    // The optimiser state came back too: the next steps match, grasp metrics included.
    for _ in 0..3 {
        assert_eq!(restored.step().unwrap(), original.step().unwrap());
    }
    // A checkpoint without the grasp critic is refused by a learner that needs one.
    std::fs::remove_file(path.join("grasp_critic.bpk")).unwrap();
    let mut fresh = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    let err = checkpoint::load(&path, &mut fresh).err().unwrap().to_string();
    assert!(err.contains("grasp_critic.bpk"), "{err}");
}

/// A learner for a learned-gripper task that keeps a policy average at `rate`.
fn averaged_config(rate: f64) -> Config {
    let mut config = grasp_config();
    config.extensions.policy_average_rate = rate;
    config
}

#[test]
fn without_a_policy_average_evaluations_run_the_online_policy() {
    let mut learner = learner(&grasp_config());
    learner.step().unwrap();
    assert!(learner.sac.policy_average.is_none());
    let deployed = learner.deployed_snapshot();
    assert_eq!(params(&deployed.actor), params(&learner.sac.actor.valid()));
    assert_eq!(
        params(deployed.grasp_critic.as_ref().unwrap()),
        params(&learner.sac.grasp.as_ref().unwrap().network.valid())
    );
}

/// After one learner step the average is (1 - rate) * initial + rate * online, for the actor
/// and the grasp critic alike; training keeps acting with the online networks.
#[test]
fn a_learner_step_moves_the_policy_average_by_exactly_its_rate() {
    let rate = 0.25;
    let mut learner = learner(&averaged_config(rate));
    let (actor_0, grasp_0) =
        (params(&learner.sac.actor), params(&learner.sac.grasp.as_ref().unwrap().network));
    let deployed = learner.deployed_snapshot();
    assert_eq!(
        (params(&deployed.actor), params(deployed.grasp_critic.as_ref().unwrap())),
        (actor_0.clone(), grasp_0.clone()),
        "the average starts at the online networks"
    );
    learner.step().unwrap();
    let (actor_1, grasp_1) =
        (params(&learner.sac.actor), params(&learner.sac.grasp.as_ref().unwrap().network));
    assert_ne!(actor_1, actor_0);
    assert_ne!(grasp_1, grasp_0);
    let deployed = learner.deployed_snapshot();
    let expect = |average: &[f32], before: &[f32], online: &[f32]| {
        for ((a, b), o) in average.iter().zip(before).zip(online) {
            let expected = rate as f32 * o + (1.0 - rate as f32) * b;
            assert!((a - expected).abs() < 1e-6, "{a} vs {expected}");
        }
    };
    expect(&params(&deployed.actor), &actor_0, &actor_1);
    expect(&params(deployed.grasp_critic.as_ref().unwrap()), &grasp_0, &grasp_1);
    assert_eq!(params(&learner.snapshot().actor), actor_1, "training acts with the online actor");
}

#[test]
fn a_checkpoint_keeps_the_policy_average() {
    let config = averaged_config(0.1);
    let (mut original, _dir, path, state) = saved_after_five_steps(&config);
    for file in ["actor_average.bpk", "grasp_average.bpk"] {
        assert!(path.join(file).is_file(), "{file} missing");
    }
    let mut restored = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    assert_eq!(checkpoint::load(&path, &mut restored).unwrap(), state);
    let (a, b) = (restored.deployed_snapshot(), original.deployed_snapshot());
    assert_eq!(params(&a.actor), params(&b.actor));
    assert_eq!(params(a.grasp_critic.as_ref().unwrap()), params(b.grasp_critic.as_ref().unwrap()));
    assert_ne!(
        params(&a.actor),
        params(&restored.sac.actor),
        "five steps at 0.1 leave the average behind the online actor"
    );
    // Both go on identically after the restore.
    for _ in 0..2 {
        assert_eq!(restored.step().unwrap(), original.step().unwrap());
    }
    assert_eq!(
        params(&restored.deployed_snapshot().actor),
        params(&original.deployed_snapshot().actor)
    );
    // A checkpoint of a run without an average starts one at its online networks.
    std::fs::remove_file(path.join("actor_average.bpk")).unwrap();
    std::fs::remove_file(path.join("grasp_average.bpk")).unwrap();
    let manifest = path.join("manifest.json");
    let mut listed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    for file in ["actor_average.bpk", "grasp_average.bpk"] {
        listed["files"].as_object_mut().unwrap().remove(file);
    }
    std::fs::write(&manifest, listed.to_string()).unwrap();
    let mut fresh = Learner::new(&config, STATE_DIM, ACTION_DIM, &[], &device::cpu()).unwrap();
    checkpoint::load(&path, &mut fresh).unwrap();
    assert_eq!(params(&fresh.deployed_snapshot().actor), params(&fresh.sac.actor));
    assert_eq!(
        params(fresh.deployed_snapshot().grasp_critic.as_ref().unwrap()),
        params(&fresh.sac.grasp.as_ref().unwrap().network)
    );
}
