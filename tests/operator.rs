//! The simulated operator: demonstrations, and taking over from a policy as a person would.

use std::collections::HashSet;

use pact::config::Config;
use pact::env::sim::SimEnv;
use pact::env::{ACTION_DIM, Action, Observation};
use pact::policy::{ConstantPolicy, Policy, RandomPolicy};
use pact::recording::Episode;
use pact::rollout::{derive_seed, run_episode};
use pact::teleop::TakeoverReason;
use pact::teleop::scripted::{Mode, ScriptedOperator};

fn operator(config: &Config, mode: Mode) -> (SimEnv, ScriptedOperator) {
    let (env, expert) = SimEnv::with_expert(config).unwrap();
    (env, ScriptedOperator::new(config.operator.clone(), mode, expert))
}

fn supervised(config: &Config, policy: &mut dyn Policy, seed: u64) -> Episode {
    let (mut env, mut operator) = operator(config, Mode::Supervise);
    run_episode(&mut env, Some(policy), Some(&mut operator), 0, seed, &|| false).unwrap()
}

/// Rises at every step: the operator always wants to go down at the start, so this deviates
/// ("away") from step 0.
fn rising_policy() -> ConstantPolicy {
    let mut a = [0.0; ACTION_DIM];
    a[2] = 0.8;
    a[6] = -1.0;
    ConstantPolicy(Action(a))
}

#[test]
fn the_operator_demonstrates_successfully_at_least_95_percent_of_the_time() {
    let config = Config::default();
    let (mut env, mut operator) = operator(&config, Mode::Demonstrate);
    let mut successes = 0;
    let mut boards = HashSet::new();
    for attempt in 0..50 {
        let episode = run_episode(&mut env, None, Some(&mut operator), attempt, derive_seed(0, attempt), &|| false).unwrap();
        successes += episode.summary.success as usize;
        assert!(episode.steps.iter().all(|s| s.policy_action.is_none() && !s.intervention));
        boards.insert(episode.summary.reset["board_xy_in_base_m"].to_string());
    }
    assert!(successes >= 48, "operator succeeded in {successes}/50 attempts");
    assert_eq!(boards.len(), 50, "every attempt should see the board somewhere else");
}

#[test]
fn a_biased_policy_is_taken_over_after_the_reaction_delay() {
    let config = Config::default();
    let delay = config.operator.reaction_delay_steps;
    let episode = supervised(&config, &mut rising_policy(), 21);
    let first = episode.steps.iter().position(|s| s.intervention).expect("the operator must take over");
    // The drift is a deviation from step 0, so the takeover comes exactly `delay` steps later.
    assert_eq!(first, delay);
    let handover = &episode.steps[first];
    assert!(handover.takeover_start);
    assert_eq!(handover.takeover_reason, Some(TakeoverReason::Away));
    assert_eq!(handover.deviation_onset_step, Some(0), "the ground truth: the deviation began at step 0");
    assert!(episode.steps.iter().filter(|s| !s.takeover_start).all(|s| s.deviation_onset_step.is_none()));
    assert_eq!(handover.policy_action.as_deref(), Some(&rising_policy().0.0[..]), "the policy's action at the handover is kept");
    assert_ne!(handover.executed_action, handover.policy_action.clone().unwrap());
    for step in &episode.steps[..first] {
        assert!(!step.intervention);
        assert_eq!(step.executed_action, step.policy_action.clone().unwrap());
    }
    assert_eq!(episode.summary.takeovers as usize, episode.steps.iter().filter(|s| s.takeover_start).count());
}

#[test]
fn the_reaction_delay_is_configurable() {
    let mut config = Config::default();
    config.operator.reaction_delay_steps = 6;
    let episode = supervised(&config, &mut rising_policy(), 22);
    assert_eq!(episode.steps.iter().position(|s| s.intervention), Some(6));
    // Every takeover waits out the delay after its deviation's first step.
    for s in episode.steps.iter().filter(|s| s.takeover_start) {
        assert_eq!(s.deviation_onset_step, Some(s.step - 6), "takeover at {}", s.step);
    }
}

#[test]
fn takeovers_last_at_least_the_minimum_and_hand_back() {
    let config = Config::default();
    let episode = supervised(&config, &mut RandomPolicy::new(), 23);
    let flags: Vec<bool> = episode.steps.iter().map(|s| s.intervention).collect();
    let mut runs = Vec::new();
    let mut start = None;
    for (t, &on) in flags.iter().enumerate() {
        match (on, start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                runs.push((s, t - s));
                start = None;
            }
            _ => {}
        }
    }
    assert!(runs.len() >= 2, "a random policy should be taken over and handed back repeatedly: {flags:?}");
    for (start, length) in runs {
        assert!(length >= config.operator.min_takeover_steps, "takeover at {start} lasted {length} steps");
        // The policy had the arm for at least the reaction delay before each takeover.
        if start > 0 {
            let watched = &flags[start.saturating_sub(config.operator.reaction_delay_steps)..start];
            assert!(watched.iter().all(|on| !on), "takeover at {start} came without a reaction delay");
        }
    }
}

/// Moves beside the hole and pushes down into the board.
struct PressBesideTheHole;

impl Policy for PressBesideTheHole {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, observation: &Observation) -> Action {
        let f = &observation.task_features;
        let mut a = [0.0; ACTION_DIM];
        a[0] = ((0.035 - f[0]) / 0.015).clamp(-1.0, 1.0);
        a[1] = (-f[1] / 0.015).clamp(-1.0, 1.0);
        a[2] = -1.0;
        a[6] = -1.0;
        Action(a)
    }
}

#[test]
fn pressing_into_the_board_makes_the_operator_take_over() {
    let config = Config::default();
    let episode = supervised(&config, &mut PressBesideTheHole, 24);
    let handover = episode.steps.iter().find(|s| s.takeover_start).expect("the operator must take over");
    assert_eq!(handover.takeover_reason, Some(TakeoverReason::Force), "at step {}", handover.step);
    // Heading down while misaligned is already a deviation, so the operator may react up to
    // the reaction delay after the first pressing step, and no later.
    let t_h = handover.step as usize;
    let pressing_from = episode.steps.iter().position(|s| s.contact_force_n > config.operator.max_contact_force_n).unwrap();
    assert!(t_h >= pressing_from && t_h <= pressing_from + config.operator.reaction_delay_steps, "pressing from {pressing_from}, takeover at {t_h}");
    assert!(handover.contact_force_n > config.operator.max_contact_force_n);
}

#[test]
fn a_good_policy_is_left_alone() {
    // The operator's own clean strategy, run as the policy: nothing to correct.
    struct Expert(Box<dyn pact::task::TaskExpert>);
    impl Policy for Expert {
        fn reset(&mut self, _seed: u64) {}
        fn act(&mut self, observation: &Observation) -> Action {
            self.0.action(observation)
        }
    }
    let config = Config::default();
    let (_, expert) = SimEnv::with_expert(&config).unwrap();
    let episode = supervised(&config, &mut Expert(expert), 25);
    assert!(episode.summary.success);
    assert_eq!(episode.summary.takeovers, 0);
}
