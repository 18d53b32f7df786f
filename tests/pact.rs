//! PACT's parts against the simulation and the learner: the progress model on recorded demos,
//! the annotation of a supervised episode, the corrected critic target as the learner wires
//! it, and Proposition 1 (the bounded mean-space preference gradient).

use burn::tensor::{Device, Tensor, TensorData};
use pact::config::Config;
use pact::env::action::{AGENT_ACTION_DIM, agent_action};
use pact::nn::device;
use pact::nn::matrix;
use pact::nn::tanh;
use pact::pact::annotate;
use pact::pact::config::LocaliseIn;
use pact::pact::preference::preference_loss;
use pact::pact::progress::{ProgressModel, spearman};
use pact::recording::{Episode, StepRecord};
use pact::rl::sac::{CorrectionInputs, Sac};
use pact::rl::transitions;
use pact::rollout::policy::ScriptedPolicy;
use pact::rollout::run_episode;
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::training::learner::Learner;
use pact::world::sim::SimEnv;

fn demos(count: usize, dir: &std::path::Path) -> Vec<Episode> {
    let config = Config::default();
    pact::training::demos::record(
        &config,
        &dir.join("demos.mcap"),
        false,
        count,
        count * 3,
        &mut |_, _, _| {},
        &|| false,
    )
    .unwrap()
    .episodes
}

fn steps(episodes: &[Episode]) -> Vec<&[StepRecord]> {
    episodes.iter().map(|e| e.steps.as_slice()).collect()
}

#[test]
fn the_progress_model_fits_the_demos_and_generalises_to_held_out_ones() {
    let dir = tempfile::tempdir().unwrap();
    let episodes = demos(20, dir.path());
    let (train, held) = episodes.split_at(15);
    let mut config = Config::default().pact.progress;
    config.train_steps = 600;
    let model = ProgressModel::train(&steps(train), &config, 0.98, 7, &device::cpu()).unwrap();
    let r = &model.meta.report;
    assert!(r.final_loss < 0.25 * r.initial_loss, "loss {} -> {}", r.initial_loss, r.final_loss);
    let held_loss = model.loss(&steps(held), 0.98).unwrap();
    assert!(
        held_loss < 0.5 * r.initial_loss,
        "held-out loss {held_loss} vs initial {}",
        r.initial_loss
    );
    let mut rhos = Vec::new();
    for e in held {
        let p = model.predict(&e.steps).unwrap();
        assert!(p.iter().all(|v| (0.0..=1.0).contains(v)));
        let t: Vec<f32> = (0..p.len()).map(|t| t as f32).collect();
        rhos.push(spearman(&p, &t));
    }
    let mean = rhos.iter().sum::<f64>() / rhos.len() as f64;
    assert!(mean > 0.8, "held-out Spearman {rhos:?}");
    // Saved and loaded, it predicts the same curve.
    model.save(dir.path()).unwrap();
    let loaded = ProgressModel::load(dir.path(), &device::cpu()).unwrap();
    assert_eq!(loaded.predict(&held[0].steps).unwrap(), model.predict(&held[0].steps).unwrap());
    // A model saved before `image_feature_dim` went away (it wrote the key, at 0) still loads;
    // another value is refused by name.
    let json = dir.path().join("progress_model.json");
    let mut old: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    old["config"]["image_feature_dim"] = 0.into();
    std::fs::write(&json, old.to_string()).unwrap();
    let loaded = ProgressModel::load(dir.path(), &device::cpu()).unwrap();
    assert_eq!(loaded.predict(&held[0].steps).unwrap(), model.predict(&held[0].steps).unwrap());
    old["config"]["image_feature_dim"] = 8.into();
    std::fs::write(&json, old.to_string()).unwrap();
    let err = ProgressModel::load(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(err.contains("image_feature_dim is 8"), "{err}");
    // A corrupt description is refused by name.
    std::fs::write(dir.path().join("progress_model.json"), "{").unwrap();
    let err = ProgressModel::load(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(err.contains("progress_model.json"), "{err}");
}

/// A supervised episode of a policy that drifts off the operator's line, so it is taken over.
fn supervised_episode(seed: u64) -> Episode {
    let config = Config::default();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Supervise,
        expert,
    );
    let mut policy = ScriptedPolicy::Biased.build();
    run_episode(&mut env, Some(policy.as_mut()), Some(&mut operator), 3, seed, &|| false).unwrap()
}

#[test]
fn an_intervention_episode_is_annotated_and_its_transitions_labelled() {
    let dir = tempfile::tempdir().unwrap();
    let demo_episodes = demos(6, dir.path());
    let mut progress_config = Config::default().pact.progress;
    progress_config.train_steps = 300;
    let model =
        ProgressModel::train(&steps(&demo_episodes), &progress_config, 0.98, 1, &device::cpu())
            .unwrap();
    let config = Config::default();
    let episode = (0..20)
        .map(supervised_episode)
        .find(|e| e.summary.takeovers >= 1)
        .expect("the biased policy gets taken over");
    let annotation =
        annotate(&episode.steps, &model, &config.pact).unwrap().expect("it has a takeover");
    assert_eq!(annotation.progress.len(), episode.steps.len());
    // One pair per takeover, at the takeover's first step, with the operator's and the policy's
    // actions of that step.
    let starts: Vec<&StepRecord> = episode.steps.iter().filter(|s| s.takeover_start).collect();
    assert_eq!(annotation.pairs.len(), starts.len());
    for (pair, step) in annotation.pairs.iter().zip(&starts) {
        assert_eq!(pair.state, step.state);
        assert_eq!(pair.human, agent_action(&step.executed_action));
        assert_eq!(pair.policy, agent_action(step.policy_action.as_ref().unwrap()));
    }
    // Section 3.2's reading localises in successful episodes only; the pairs stay.
    let mut only_successful = config.pact.clone();
    only_successful.localise_in = LocaliseIn::Successful;
    let mut failed = episode.steps.clone();
    failed.last_mut().unwrap().terminated = false;
    let a = annotate(&failed, &model, &only_successful).unwrap().unwrap();
    assert!(a.segments.is_empty() && a.pairs.len() == annotation.pairs.len());
    let mut succeeded = episode.steps.clone();
    succeeded.last_mut().unwrap().terminated = true;
    let with_default = annotate(&succeeded, &model, &config.pact).unwrap().unwrap();
    assert_eq!(
        annotate(&succeeded, &model, &only_successful).unwrap().unwrap().segments,
        with_default.segments
    );
    assert!(
        !with_default.segments.is_empty(),
        "the progress model finds a segment before every takeover (a fallback at least)"
    );
    // Segments hold only policy steps, end before their t_h and carry their takeover's id.
    for s in &annotation.segments {
        assert!(s.segment.end < s.segment.intervention_step);
        assert!((s.segment.start..=s.segment.end).all(|t| !episode.steps[t].intervention));
        assert!(annotation.pairs.iter().any(|p| p.id == s.id));
    }
    // The learner writes them into the episode's online transitions.
    let demo_transitions: Vec<_> =
        demo_episodes.iter().flat_map(|e| e.steps.iter().map(transitions::transition)).collect();
    let mut learner = Learner::new(
        &config,
        demo_transitions[0].state.len(),
        AGENT_ACTION_DIM,
        &demo_transitions,
        &device::cpu(),
    )
    .unwrap();
    for step in &episode.steps {
        learner.add(&transitions::transition(step)).unwrap();
    }
    let labelled = learner.annotate(&annotation);
    assert_eq!(labelled, annotation.segments.iter().map(|s| s.segment.steps()).sum::<usize>());
    assert_eq!(learner.preferences.len(), annotation.pairs.len());
    for i in 0..learner.online.len() {
        let t = learner.online.get(i);
        let expected = annotation.weight(t.step as usize, config.pact.correction_decay_rate);
        assert_eq!(learner.online.segment(i), expected, "step {}", t.step);
    }
}

#[test]
fn the_corrected_target_uses_the_clipped_min_target_critic_at_t_h() {
    let mut config = Config::default().sac;
    config.hidden_dims = vec![8, 8];
    let device = device::cpu();
    let sac = Sac::new(config, 3, 2, &device, 11);
    let inner = sac.inner_device().clone();
    // Two pairs; rows: outside, pair 0 at omega 1, pair 1 at omega 0.25, pair 0 at omega 0.5.
    let pair_states = vec![0.1, -0.2, 0.3, 1.0, 0.5, -1.0];
    let pair_human = vec![0.9, -0.9, -0.5, 0.5];
    let pair_policy = vec![-0.9, 0.9, 0.5, -0.5];
    let inputs = |apply| CorrectionInputs {
        omega: vec![0.0, 1.0, 0.25, 0.5],
        row_pair: vec![None, Some(0), Some(1), Some(0)],
        pair_states: matrix(pair_states.clone(), 3, &inner),
        pair_human: matrix(pair_human.clone(), 2, &inner),
        pair_policy: matrix(pair_policy.clone(), 2, &inner),
        apply,
    };
    let y = vec![1.0f32, 2.0, 3.0, 4.0];
    // A_cf by hand from the target critics' clipped minimum.
    let q = |actions: &[f32]| {
        let v = sac
            .target_critics
            .min(matrix(pair_states.clone(), 3, &inner), matrix(actions.to_vec(), 2, &inner));
        v.into_data().try_to_vec::<f32>().unwrap()
    };
    let (q_pi, q_h) = (q(&pair_policy), q(&pair_human));
    let a: Vec<f32> = (0..2).map(|i| (q_pi[i] - q_h[i]).max(0.0)).collect();
    let expected = [1.0, 2.0 - a[0], 3.0 - 0.25 * a[1], 4.0 - 0.5 * a[0]];
    let (corrected, metrics) = sac.correct_target(matrix(y.clone(), 1, &inner), &inputs(true));
    let corrected = corrected.into_data().try_to_vec::<f32>().unwrap();
    for (got, want) in corrected.iter().zip(expected) {
        assert!((got - want).abs() < 1e-6, "{corrected:?} vs {expected:?}");
    }
    assert_eq!(metrics.segment_rows, 3);
    assert!((metrics.a_cf_mean - (a[0] + a[1]) / 2.0).abs() < 1e-6);
    assert!((metrics.segment_target_q - 3.0).abs() < 1e-6);
    // Measured but not applied (HIL-SERL, ablation C1): the target is untouched.
    let (kept, measured) = sac.correct_target(matrix(y.clone(), 1, &inner), &inputs(false));
    assert_eq!(kept.into_data().try_to_vec::<f32>().unwrap(), y);
    assert_eq!((measured.a_cf_mean, measured.applied), (metrics.a_cf_mean, false));
}

/// d/dmu of L over a single [1, D] mean, by autodiff.
fn gradient(mu: &[f32], loss: impl Fn(Tensor<2>) -> Tensor<1>) -> Vec<f32> {
    let device = Device::flex().autodiff();
    let mu =
        Tensor::<2>::from_data(TensorData::new(mu.to_vec(), [1, mu.len()]), &device).require_grad();
    let grads = loss(mu.clone()).backward();
    mu.grad(&grads).expect("mu is tracked").into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn proposition_1_the_mean_space_gradient_is_bounded_the_log_prob_one_is_not() {
    let device = Device::flex().autodiff();
    let constant =
        |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, v.len()]), &device);
    let (a_h, a_pi) = ([0.6f32, -0.2, 0.1], [-0.4f32, 0.3, 0.1]);
    let (u_h, u_pi): (Vec<f32>, Vec<f32>) =
        (a_h.iter().map(|a| a.atanh()).collect(), a_pi.iter().map(|a| a.atanh()).collect());
    for epsilon in [1.0f64, 0.1] {
        let bound = 4.0 + 4.0 / (epsilon * epsilon);
        // Over a grid of means, including tanh(mu) = a_pi where the repulsion peaks.
        let mut largest = 0.0f32;
        for m in -30..=30 {
            let shift = m as f32 * 0.1;
            let mu: Vec<f32> = u_pi.iter().map(|u| u + shift).collect();
            let g = gradient(&mu, |mu| {
                preference_loss(tanh(mu), constant(&a_h), constant(&a_pi), epsilon)
            });
            largest = g.iter().fold(largest, |acc, v| acc.max(v.abs()));
        }
        assert!(largest as f64 <= bound, "max |dL/dmu| {largest} > {bound}");
        assert!(largest > 0.0);
    }
    // L_log = -log sigmoid(d) = log(1 + e^-d), d = log pi(a_h) - log pi(a_pi),
    // with the sigma-independent terms cancelling; at mu = (u_h + u_pi)/2 its gradient is
    // |delta| / (2 sigma^2) per dimension: it grows without bound as sigma shrinks, while the
    // mean-space gradient does not depend on sigma at all.
    let midpoint: Vec<f32> = u_h.iter().zip(&u_pi).map(|(h, p)| (h + p) / 2.0).collect();
    let mut previous = 0.0;
    for sigma in [1.0f32, 0.3, 0.1, 0.03, 0.01] {
        let log_prob = |u: &[f32], mu: Tensor<2>| {
            let u = constant(u);
            (u - mu).powf_scalar(2.0).sum_dim(1) * (-0.5 / (sigma * sigma) as f64)
        };
        // log(1 + e^-d) written out: the stable softplus has a kink exactly at d = 0, where the
        // midpoint puts it, and its subgradient there is not the derivative.
        let g = gradient(&midpoint, |mu| {
            ((log_prob(&u_h, mu.clone()) - log_prob(&u_pi, mu)).neg().exp() + 1.0).log().sum()
        });
        let delta = (u_h[0] - u_pi[0]).abs();
        let expected = delta / (2.0 * sigma * sigma);
        assert!(
            (g[0].abs() - expected).abs() < 1e-3 * expected,
            "sigma {sigma}: {} vs {expected}",
            g[0]
        );
        assert!(g[0].abs() > previous);
        previous = g[0].abs();
    }
    assert!(
        previous > (4.0 + 4.0 / 1.0) * 100.0,
        "at sigma 0.01 the log-prob gradient dwarfs the mean-space bound"
    );
}

/// Absurd but finite readings in the demonstrations (two steps at f32::MAX) neither crash the
/// fit nor poison it: the inputs are standardised and the loss is bounded (a sigmoid against
/// targets in [0, 1]), so the fit stays finite and every prediction a progress value. (Its
/// divergence guard cannot be reached from valid inputs; a non-finite input is refused
/// before the fit, by episode.)
#[test]
fn absurd_demonstration_readings_leave_the_progress_fit_finite() {
    let dir = tempfile::tempdir().unwrap();
    let mut episodes = demos(3, dir.path());
    episodes[1].steps[4].proprio[0] = f32::MAX;
    episodes[2].steps[4].proprio[0] = f32::MAX;
    let mut config = Config::default().pact.progress;
    config.train_steps = 20;
    let model = ProgressModel::train(&steps(&episodes), &config, 0.98, 7, &device::cpu()).unwrap();
    assert!(model.meta.report.final_loss.is_finite());
    for e in &episodes {
        assert!(model.predict(&e.steps).unwrap().iter().all(|p| (0.0..=1.0).contains(p)));
    }
    episodes[0].steps[2].proprio[1] = f32::NAN;
    let err = ProgressModel::train(&steps(&episodes), &config, 0.98, 7, &device::cpu())
        .expect_err("refused")
        .to_string();
    assert!(err.contains("episode 0") && err.contains("non-finite"), "{err}");
}
