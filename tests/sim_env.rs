//! The simulated env: IK tracking, workspace clipping, success detection, reset randomisation.

use pact::config::Config;
use pact::env::{ACTION_DIM, Action, Env, EnvError, Observation};
use pact::robot::workspace::tool_yaw_rad;
use pact::world::sim::SimEnv;

fn env() -> SimEnv {
    SimEnv::new(&Config::default()).unwrap()
}

fn action(components: &[(usize, f64)]) -> Action {
    let mut a = [0.0; ACTION_DIM];
    a[6] = -1.0;
    for &(i, v) in components {
        a[i] = v;
    }
    Action(a)
}

fn tcp(observation: &Observation) -> nalgebra::Vector3<f64> {
    observation.tcp_in_base.translation.vector
}

#[test]
fn ik_tracks_commanded_translation_per_step() {
    let config = Config::default();
    let step_m = config.control.max_translation_m_per_step;
    let mut env = env();
    for (axis, sign) in [(0, 1.0), (1, -1.0), (2, -1.0)] {
        let mut observation = env.reset(3).unwrap();
        for _ in 0..3 {
            let before = tcp(&observation);
            observation = env.step(&action(&[(axis, sign)])).unwrap().observation;
            let moved = tcp(&observation) - before;
            for i in 0..3 {
                let expected = if i == axis { sign * step_m } else { 0.0 };
                assert!(
                    (moved[i] - expected).abs() < 0.2 * step_m,
                    "axis {axis}: moved {moved:?}, expected {expected} on axis {i}"
                );
            }
        }
    }
}

#[test]
fn ik_tracks_commanded_yaw_and_zero_action_holds_still() {
    let config = Config::default();
    let mut env = env();
    let mut observation = env.reset(4).unwrap();
    for _ in 0..3 {
        let before = tool_yaw_rad(&observation.tcp_in_base.rotation);
        let position_before = tcp(&observation);
        observation = env.step(&action(&[(5, 0.5)])).unwrap().observation;
        let turned = tool_yaw_rad(&observation.tcp_in_base.rotation) - before;
        let expected = 0.5 * config.control.max_rotation_rad_per_step;
        assert!((turned - expected).abs() < 0.2 * expected, "turned {turned}, expected {expected}");
        assert!(
            (tcp(&observation) - position_before).norm() < 2e-3,
            "a pure rotation moved the TCP"
        );
    }
    let held = tcp(&observation);
    for _ in 0..10 {
        observation = env.step(&action(&[])).unwrap().observation;
    }
    assert!(
        (tcp(&observation) - held).norm() < 1e-3,
        "zero action drifted {} m",
        (tcp(&observation) - held).norm()
    );
}

#[test]
fn targets_outside_the_workspace_are_clipped() {
    let config = Config::default();
    let max = config.workspace.tcp_max_in_base_m;
    let min = config.workspace.tcp_min_in_base_m;
    let mut env = env();
    env.reset(5).unwrap();
    let mut clipped_steps = 0;
    for _ in 0..30 {
        let outcome = env.step(&action(&[(2, 1.0), (0, 1.0)])).unwrap();
        let p = tcp(&outcome.observation);
        assert!(p.z <= max[2] + 2e-3 && p.x <= max[0] + 2e-3, "TCP left the box: {p:?}");
        clipped_steps += outcome.workspace_clipped as u32;
    }
    assert!(clipped_steps > 10, "only {clipped_steps} steps were clipped");
    env.reset(5).unwrap();
    for _ in 0..30 {
        let p = tcp(&env.step(&action(&[(1, -1.0)])).unwrap().observation);
        assert!(p.y >= min[1] - 2e-3, "TCP left the box: {p:?}");
    }
    assert!(env.clip_counts().workspace > 20);
}

#[test]
fn tilting_is_limited() {
    let config = Config::default();
    let mut env = env();
    let mut observation = env.reset(6).unwrap();
    for _ in 0..20 {
        observation = env.step(&action(&[(3, 1.0)])).unwrap().observation;
    }
    let tilt = pact::robot::workspace::tilt_from_down_rad(&observation.tcp_in_base.rotation);
    assert!(tilt <= config.workspace.max_tilt_rad + 0.02, "tilt {tilt}");
    assert!(
        tilt >= config.workspace.max_tilt_rad - 0.05,
        "tilt {tilt}: the arm did not tilt to the limit"
    );
}

/// Drives the tip to a point `offset` from the hole (x, y) at a height, then presses down.
fn press_at_offset(
    env: &mut SimEnv,
    seed: u64,
    offset_m: [f64; 2],
    steps: usize,
) -> (bool, f64, Observation) {
    let mut observation = env.reset(seed).unwrap();
    let step_m = Config::default().control.max_translation_m_per_step;
    let mut max_force = 0.0f64;
    let mut any_success = false;
    for t in 0..steps {
        let f = &observation.task_features;
        let lateral = [(offset_m[0] - f[0]) / step_m, (offset_m[1] - f[1]) / step_m];
        // Line up first, then push down hard.
        let down = if t > 12 { -1.0 } else { 0.0 };
        let outcome = env
            .step(&action(&[
                (0, lateral[0].clamp(-1.0, 1.0)),
                (1, lateral[1].clamp(-1.0, 1.0)),
                (2, down),
            ]))
            .unwrap();
        any_success |= outcome.success;
        max_force = max_force.max(outcome.observation.contact_force_n);
        let done = outcome.done();
        observation = outcome.observation;
        if done {
            break;
        }
    }
    (any_success, max_force, observation)
}

#[test]
fn a_peg_pressed_beside_the_hole_does_not_succeed() {
    let mut env = env();
    let (success, max_force, observation) = press_at_offset(&mut env, 8, [0.03, 0.0], 30);
    assert!(!success);
    assert!(max_force > 1.0, "pressing on the board should be felt, got {max_force} N");
    let dz = observation.task_features[2];
    assert!(dz.abs() < 3e-3, "the tip should rest on the board top, dz = {dz}");
}

#[test]
fn a_peg_pushed_into_the_hole_succeeds_with_reward_and_termination() {
    let config = Config::default();
    let mut env = env();
    let mut observation = env.reset(9).unwrap();
    assert!(!env.step(&action(&[])).unwrap().success, "no success at the start");
    let step_m = config.control.max_translation_m_per_step;
    let mut finished = None;
    for t in 0..80 {
        let f = observation.task_features.clone();
        // Centre over the hole and correct yaw, then descend.
        let aligned = f[0].hypot(f[1]) < 1e-3 && f[3].abs() < 0.03;
        let down = if aligned || f[2] < 0.0 { -0.5 } else { 0.0 };
        let yaw = (-f[3] / config.control.max_rotation_rad_per_step).clamp(-1.0, 1.0);
        let outcome = env
            .step(&action(&[
                (0, (-f[0] / step_m).clamp(-1.0, 1.0)),
                (1, (-f[1] / step_m).clamp(-1.0, 1.0)),
                (2, down),
                (5, yaw),
            ]))
            .unwrap();
        if outcome.done() {
            finished = Some((t, outcome));
            break;
        }
        assert_eq!(outcome.reward, 0.0);
        observation = outcome.observation;
    }
    let (_, outcome) = finished.expect("the scripted insertion should finish");
    assert!(outcome.success && outcome.terminated && !outcome.truncated);
    assert_eq!(outcome.reward, 1.0);
    assert!(outcome.observation.task_features[2] <= -config.insertion.insertion_depth_m);
}

#[test]
fn the_horizon_truncates_without_reward() {
    let mut env = env();
    env.reset(10).unwrap();
    let horizon = Config::default().insertion.horizon_steps;
    for t in 1..=horizon {
        let outcome = env.step(&action(&[])).unwrap();
        assert_eq!(outcome.truncated, t == horizon);
        assert!(!outcome.terminated && outcome.reward == 0.0);
    }
}

#[test]
fn reset_randomisation_stays_within_the_configured_ranges_and_varies() {
    let config = Config::default();
    let c = &config.insertion;
    let mut env = env();
    let mut board_x = Vec::new();
    let mut board_yaw = Vec::new();
    for seed in 0..60 {
        let observation = env.reset(seed).unwrap();
        let reset = env.reset_summary();
        let xy: Vec<f64> = serde_json::from_value(reset["board_xy_in_base_m"].clone()).unwrap();
        let yaw = reset["board_yaw_rad"].as_f64().unwrap();
        let tip: Vec<f64> = serde_json::from_value(reset["tip_start_in_base_m"].clone()).unwrap();
        for i in 0..2 {
            assert!((xy[i] - c.board_center_in_base_m[i]).abs() <= c.board_xy_range_m[i] + 1e-12);
            assert!((tip[i] - c.board_center_in_base_m[i]).abs() <= c.start_xy_range_m[i] + 1e-12);
        }
        assert!(yaw.abs() <= c.board_yaw_range_rad + 1e-12);
        let height = tip[2] - c.board_thickness_m;
        assert!(
            height >= c.start_tip_height_m[0] - 1e-12 && height <= c.start_tip_height_m[1] + 1e-12
        );
        // The IK reached the drawn start: the tip sits where the reset put it.
        let f = &observation.task_features;
        let tip_measured = [xy[0] + f[0], xy[1] + f[1], c.board_thickness_m + f[2]];
        for i in 0..3 {
            assert!(
                (tip_measured[i] - tip[i]).abs() < 1e-3,
                "seed {seed}: tip {tip_measured:?} vs drawn {tip:?}"
            );
        }
        board_x.push(xy[0]);
        board_yaw.push(yaw);
    }
    let spread = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(spread(&board_x) > c.board_xy_range_m[0], "board x barely varies");
    assert!(spread(&board_yaw) > c.board_yaw_range_rad, "board yaw barely varies");
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    let mut a = env();
    let mut b = env();
    assert_eq!(a.reset(11).unwrap(), b.reset(11).unwrap());
    let step = action(&[(0, 0.3), (2, -0.4)]);
    for _ in 0..5 {
        assert_eq!(a.step(&step).unwrap(), b.step(&step).unwrap());
    }
    assert_ne!(a.reset(12).unwrap(), b.reset(11).unwrap());
}

#[test]
fn bad_actions_and_misuse_are_errors() {
    let mut env = env();
    assert!(matches!(env.step(&action(&[])), Err(EnvError::NotReset)));
    env.reset(0).unwrap();
    let err = env.step(&action(&[(2, f64::NAN)])).unwrap_err();
    assert!(matches!(err, EnvError::NonFiniteAction { index: 2, .. }), "{err}");
    // The rejected action was not executed: the episode goes on.
    env.step(&action(&[])).unwrap();
}
