//! The simulated operator: demonstrations, and taking over from a policy as a person would.

use std::collections::HashSet;

use pact::config::Config;
use pact::env::{ACTION_DIM, Action, Observation};
use pact::recording::Episode;
use pact::rollout::policy::{ConstantPolicy, Policy, RandomPolicy};
use pact::rollout::{derive_seed, run_episode};
use pact::teleop::TakeoverReason;
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;

fn operator(config: &Config, mode: Mode) -> (SimEnv, ScriptedOperator) {
    let (env, expert) = SimEnv::with_expert(config).unwrap();
    (env, ScriptedOperator::new(config.operator.clone(), config.control.control_hz, mode, expert))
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
        let episode = run_episode(
            &mut env,
            None,
            Some(&mut operator),
            attempt,
            derive_seed(0, attempt),
            &|| false,
        )
        .unwrap();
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
    let first =
        episode.steps.iter().position(|s| s.intervention).expect("the operator must take over");
    // The drift is a deviation from step 0, so the takeover comes exactly `delay` steps later.
    assert_eq!(first, delay);
    let handover = &episode.steps[first];
    assert!(handover.takeover_start);
    assert_eq!(handover.takeover_reason, Some(TakeoverReason::Away));
    assert_eq!(
        handover.deviation_onset_step,
        Some(0),
        "the ground truth: the deviation began at step 0"
    );
    assert!(
        episode
            .steps
            .iter()
            .filter(|s| !s.takeover_start)
            .all(|s| s.deviation_onset_step.is_none())
    );
    assert_eq!(
        handover.policy_action.as_deref(),
        Some(&rising_policy().0.0[..]),
        "the policy's action at the handover is kept"
    );
    assert_ne!(handover.executed_action, handover.policy_action.clone().unwrap());
    for step in &episode.steps[..first] {
        assert!(!step.intervention);
        assert_eq!(step.executed_action, step.policy_action.clone().unwrap());
    }
    assert_eq!(
        episode.summary.takeovers as usize,
        episode.steps.iter().filter(|s| s.takeover_start).count()
    );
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
    assert!(
        runs.len() >= 2,
        "a random policy should be taken over and handed back repeatedly: {flags:?}"
    );
    for (start, length) in runs {
        assert!(
            length >= config.operator.min_takeover_steps,
            "takeover at {start} lasted {length} steps"
        );
        // The policy had the arm for at least the reaction delay before each takeover.
        if start > 0 {
            let watched = &flags[start.saturating_sub(config.operator.reaction_delay_steps)..start];
            assert!(
                watched.iter().all(|on| !on),
                "takeover at {start} came without a reaction delay"
            );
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
    let handover =
        episode.steps.iter().find(|s| s.takeover_start).expect("the operator must take over");
    assert_eq!(handover.takeover_reason, Some(TakeoverReason::Force), "at step {}", handover.step);
    // Heading down while misaligned is already a deviation, so the operator may react up to
    // the reaction delay after the first pressing step, and no later.
    let t_h = handover.step as usize;
    let pressing_from = episode
        .steps
        .iter()
        .position(|s| s.contact_force_n > config.operator.max_contact_force_n)
        .unwrap();
    assert!(
        t_h >= pressing_from && t_h <= pressing_from + config.operator.reaction_delay_steps,
        "pressing from {pressing_from}, takeover at {t_h}"
    );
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

/// The task expert driving as the policy: nothing for a supervising operator to correct.
struct ExpertPolicy(Box<dyn pact::task::TaskExpert>);

impl Policy for ExpertPolicy {
    fn reset(&mut self, _seed: u64) {}
    fn act(&mut self, observation: &Observation) -> Action {
        self.0.action(observation)
    }
}

fn human_like(configure: impl FnOnce(&mut pact::task::operator::HumanLikeConfig)) -> Config {
    let mut config = Config::default();
    config.operator.profile = pact::task::operator::OperatorProfile::HumanLike;
    let h = &mut config.operator.human_like;
    (
        h.late_probability,
        h.miss_probability,
        h.false_alarm_probability,
        h.early_handback_probability,
    ) = (0.0, 0.0, 0.0, 0.0);
    configure(h);
    config.validate("test").unwrap();
    config
}

#[test]
fn the_human_like_operator_draws_its_reaction_delay_per_deviation() {
    // The rising policy deviates from step 0, so the first takeover comes after the drawn delay.
    let config = human_like(|h| h.reaction_delay_steps = [2, 6]);
    let mut counts = [0usize; 7];
    for seed in 0..300 {
        let episode = supervised(&config, &mut rising_policy(), seed);
        let first = episode
            .steps
            .iter()
            .find(|s| s.takeover_start)
            .expect("every deviation is caught when none is missed");
        assert_eq!(first.deviation_onset_step, Some(0));
        counts[first.step as usize] += 1;
    }
    // Uniform on 2..=6: 60 each of 300, give or take sampling noise (binomial std 6.9).
    assert_eq!(counts[..2], [0, 0]);
    for (delay, n) in counts.iter().enumerate().skip(2) {
        assert!((35..=85).contains(n), "delay {delay}: {n} of 300 ({counts:?})");
    }
    // Late reactions add their extra steps; a missed deviation is never taken over.
    let late = human_like(|h| {
        h.reaction_delay_steps = [2, 2];
        h.late_probability = 1.0;
        h.late_extra_steps = [4, 4];
    });
    assert_eq!(
        supervised(&late, &mut rising_policy(), 1).steps.iter().position(|s| s.takeover_start),
        Some(6)
    );
    let missed = human_like(|h| h.miss_probability = 1.0);
    assert!(
        supervised(&missed, &mut rising_policy(), 2).steps.iter().all(|s| !s.intervention),
        "the rising policy deviates throughout: one deviation, missed"
    );
}

#[test]
fn the_human_like_operator_raises_false_alarms_at_its_configured_rate() {
    let p = 0.05;
    let config = human_like(|h| h.false_alarm_probability = p);
    let (mut false_alarms, mut watched) = (0usize, 0usize);
    // The expert finishes in about 8 steps: 150 episodes watch over a thousand.
    for seed in 0..150 {
        let (mut env, mut operator) = operator(&config, Mode::Supervise);
        let (_, expert) = SimEnv::with_expert(&config).unwrap();
        let episode = run_episode(
            &mut env,
            Some(&mut ExpertPolicy(expert)),
            Some(&mut operator),
            0,
            derive_seed(7, seed),
            &|| false,
        )
        .unwrap();
        for s in &episode.steps {
            if s.takeover_start && s.takeover_reason == Some(TakeoverReason::FalseAlarm) {
                assert_eq!(
                    s.deviation_onset_step, None,
                    "a needless takeover has no deviation behind it"
                );
                false_alarms += 1;
            }
            // A false alarm can start on any step the operator watches.
            watched += (!s.intervention || s.takeover_start) as usize;
        }
    }
    let rate = false_alarms as f64 / watched as f64;
    // Within about three binomial standard deviations of p.
    let std = (p * (1.0 - p) / watched as f64).sqrt();
    assert!(
        watched > 1000 && (rate - p).abs() < 3.5 * std + 0.002,
        "{false_alarms} false alarms in {watched} watched steps: {rate:.4} vs {p}"
    );
}

#[test]
fn human_like_corrections_are_not_the_experts() {
    let expert_config = Config::default();
    let noisy = human_like(|h| {
        h.correction_noise_std = 0.3;
        h.correction_suboptimality = 0.5;
    });
    // The same seed: the expert profile's corrections against the human-like one's.
    let a = supervised(&expert_config, &mut rising_policy(), 5);
    let b = supervised(&noisy, &mut rising_policy(), 5);
    let corrections = |e: &Episode| {
        e.steps
            .iter()
            .filter(|s| s.intervention)
            .map(|s| s.executed_action.clone())
            .collect::<Vec<_>>()
    };
    assert!(!corrections(&a).is_empty() && !corrections(&b).is_empty());
    assert_ne!(corrections(&a)[0], corrections(&b)[0]);
    // Early handbacks: with probability 1 every takeover lasts exactly min_takeover_steps.
    let early = human_like(|h| h.early_handback_probability = 1.0);
    let e = supervised(&early, &mut rising_policy(), 6);
    let flags: Vec<bool> = e.steps.iter().map(|s| s.intervention).collect();
    let first = flags.iter().position(|f| *f).unwrap();
    let len = flags[first..].iter().take_while(|f| **f).count();
    assert!(
        len == early.operator.min_takeover_steps || first + len == flags.len(),
        "takeover of {len} steps"
    );
}

#[test]
fn a_bad_human_like_table_names_its_field() {
    for (edit, field) in [
        ("late_extra_steps = [5, 2]", "operator.human_like.late_extra_steps"),
        ("miss_probability = 1.5", "operator.human_like.miss_probability"),
        ("correction_noise_std = -0.1", "operator.human_like.correction_noise_std"),
    ] {
        let text =
            format!("[operator]\nprofile = \"human_like\"\n\n[operator.human_like]\n{edit}\n");
        let err = Config::from_toml_str(&text, "op.toml").unwrap_err().to_string();
        assert!(err.contains(field) && err.contains("op.toml"), "{err}");
    }
    let err = Config::from_toml_str("[operator]\nprofile = \"sloppy\"\n", "op.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("sloppy") || err.contains("profile"), "{err}");
}

/// The watcher with a fixed notice delay of `notice_delay_s` and a 0.2 s reaction, nothing
/// missed, no false alarms.
fn watcher(notice_delay_s: f64) -> Config {
    let mut config = Config::default();
    config.operator.profile = pact::task::operator::OperatorProfile::Watcher;
    config.operator.human_like.false_alarm_probability = 0.0;
    let w = &mut config.operator.watcher;
    (w.notice_delay_s, w.notice_delay_cv, w.reaction_time_s) = (notice_delay_s, 0.0, [0.2, 0.2]);
    (w.miss_probability, w.hard_miss_probability) = (0.0, 0.0);
    config.validate("test").unwrap();
    config
}

#[test]
fn the_watcher_takes_over_a_notice_delay_and_a_reaction_after_the_arm_went_wrong() {
    // The rising policy's first executed step already goes the wrong way (up, where the task
    // wants down): the ground truth dates the deviation to step 0 for every profile.
    let expert = supervised(&Config::default(), &mut rising_policy(), 21);
    let expert_t_h = expert.steps.iter().position(|s| s.takeover_start).unwrap();
    let at = |notice_delay_s: f64| {
        let episode = supervised(&watcher(notice_delay_s), &mut rising_policy(), 21);
        let first = episode.steps.iter().find(|s| s.takeover_start).expect("noticed").clone();
        assert_eq!(first.deviation_onset_step, Some(0), "dated to the first executed step");
        assert_eq!(first.takeover_reason, Some(TakeoverReason::Away));
        first.step as usize
    };
    let (one_s, two_s) = (at(1.0), at(2.0));
    // Seen once the tool is 2 cm off its line (at least one executed step), then 1 s of it at
    // 10 Hz (10 steps, the first visible one included) and 0.2 s (2 steps) to react.
    assert!(one_s >= 1 + 9 + 2, "takeover at {one_s}");
    // Everything before the takeover is the same episode: a second more is 10 steps later.
    assert_eq!(two_s, one_s + 10);
    assert!(one_s > expert_t_h, "the expert reacts to the proposal at {expert_t_h}");
}

#[test]
fn the_watcher_does_not_see_a_proposal_the_arm_does_not_carry_out() {
    // The same observation over and over (the arm not moving) while the policy proposes to
    // rise: the expert takes over on the proposal; the watcher sees no motion at all, only
    // that nothing progresses, once the stall window has passed.
    use pact::env::Env as _;
    use pact::teleop::InterventionSource as _;
    let config = watcher(1.0);
    let (mut env, mut watching) = operator(&config, Mode::Supervise);
    let observation = env.reset(5).unwrap();
    watching.reset(5);
    let (_, mut expert) = operator(&Config::default(), Mode::Supervise);
    expert.reset(5);
    let rise = rising_policy().0;
    let first = |op: &mut ScriptedOperator| {
        (0..60).find_map(|step| {
            op.intervene(&observation, &rise)?;
            Some((step, op.takeover_reason(), op.deviation_onset_steps_before()))
        })
    };
    let delay = config.operator.reaction_delay_steps;
    assert_eq!(first(&mut expert), Some((delay, Some(TakeoverReason::Away), Some(delay as u32))));
    // Stall seen at step stall_window_steps (no progress since step 0), noticed 10 steps
    // later (its first visible step counted), taken over 2 steps after that.
    let window = config.operator.stall_window_steps;
    let t_h = window + 9 + 2;
    assert_eq!(
        first(&mut watching),
        Some((t_h, Some(TakeoverReason::Stall), Some(t_h as u32))),
        "no progress since step 0"
    );
}

#[test]
fn the_watcher_leaves_a_good_policy_alone() {
    let config = watcher(1.0);
    for seed in [25, 26, 27] {
        let (_, expert) = SimEnv::with_expert(&config).unwrap();
        let episode = supervised(&config, &mut ExpertPolicy(expert), seed);
        assert!(episode.summary.success, "seed {seed}");
        assert_eq!(episode.summary.takeovers, 0, "seed {seed}");
    }
}
