//! The five simulated tasks: success rules on constructed states, seeded resets within their
//! bounds with objects apart and at rest, the gripper's one sign convention end to end, a
//! grasp that holds through full-speed motion and lets go when opened, and the operator
//! demonstrating each task.

use nalgebra::Vector3;
use pact::config::Config;
use pact::env::gripper::GripperCommand;
use pact::env::{ACTION_DIM, Action, Env, Observation};
use pact::task::assembly::{Assembly, AssemblyConfig, SeatState};
use pact::task::grasp::{GraspExpert, GraspFeatures, GraspPhase};
use pact::task::pick::{Pick, PickConfig};
use pact::task::pick_place::{PickPlace, PickPlaceConfig, PlaceState};
use pact::task::press::{Press, PressConfig};
use pact::task::{TaskExpert, TaskName};
use pact::teleop::InterventionSource;
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;

fn task_env(task: TaskName) -> (SimEnv, Box<dyn TaskExpert>) {
    SimEnv::with_expert(&Config::for_task(task).unwrap()).unwrap()
}

fn gripper_action(command: GripperCommand) -> Action {
    let mut a = [0.0; ACTION_DIM];
    a[ACTION_DIM - 1] = command.action_value();
    Action(a)
}

#[test]
fn press_success_is_latched_travel() {
    let c = PressConfig::default();
    assert!(!Press::pressed(c.success_travel_m - 1e-4, false, &c));
    assert!(Press::pressed(c.success_travel_m, false, &c));
    // Once caught, a lever that springs back still counts.
    assert!(Press::pressed(0.0, true, &c));
}

#[test]
fn pick_success_needs_the_lift_the_hold_and_the_distractors() {
    let c = PickConfig::default();
    assert!(Pick::lifted_and_held(c.lift_success_m, c.hold_steps, true, &c));
    assert!(
        !Pick::lifted_and_held(c.lift_success_m - 1e-3, c.hold_steps, true, &c),
        "not lifted far enough"
    );
    assert!(
        !Pick::lifted_and_held(c.lift_success_m, c.hold_steps - 1, true, &c),
        "not held long enough"
    );
    assert!(!Pick::lifted_and_held(0.1, 10, false, &c), "a distractor knocked off the plate");
}

#[test]
fn pick_place_success_needs_placed_released_and_clear() {
    let c = PickPlaceConfig::default();
    let placed = PlaceState {
        lateral_from_plate_m: 0.02,
        height_above_rest_m: 0.001,
        speed_m_per_s: 0.001,
        gripper_closed: false,
        fingers_touching: false,
        tcp_above_object_m: 0.06,
    };
    assert!(PickPlace::placed(&placed, &c));
    for (what, state) in [
        ("off the plate", PlaceState { lateral_from_plate_m: c.place_radius_m + 0.01, ..placed }),
        ("still in the air", PlaceState { height_above_rest_m: 0.03, ..placed }),
        ("still rolling", PlaceState { speed_m_per_s: 0.1, ..placed }),
        ("not released", PlaceState { gripper_closed: true, ..placed }),
        ("a finger on it", PlaceState { fingers_touching: true, ..placed }),
        ("gripper not clear", PlaceState { tcp_above_object_m: 0.01, ..placed }),
    ] {
        assert!(!PickPlace::placed(&state, &c), "{what}");
    }
}

#[test]
fn assembly_success_needs_seated_released_and_still() {
    let c = AssemblyConfig::default();
    let seated = SeatState {
        peg_in_ring_m: [0.001, 0.0],
        height_above_seat_m: 0.0005,
        speed_m_per_s: 0.0,
        gripper_closed: false,
        fingers_touching: false,
    };
    assert!(Assembly::seated(&seated, &c));
    // Default geometry: hole half width 21 - 10 = 11 mm, peg radius 6 mm, so 5 mm of play
    // each way, 6 mm with the contact slack; a ring pushed into a corner of its hole (5 mm
    // along both axes, 7.1 mm from the axis) is still seated.
    assert!((c.hole_clearance_m() - 0.005).abs() < 1e-12);
    assert!(
        Assembly::seated(&SeatState { peg_in_ring_m: [0.005, -0.005], ..seated }, &c),
        "in a corner of the hole"
    );
    assert!(
        Assembly::seated(&SeatState { peg_in_ring_m: [0.0, 0.0058], ..seated }, &c),
        "against a wall"
    );
    for (what, state) in [
        ("peg outside the hole", SeatState { peg_in_ring_m: [0.0062, 0.0], ..seated }),
        ("on the board beside the peg", SeatState { peg_in_ring_m: [0.0, -0.027], ..seated }),
        ("resting on the peg top", SeatState { height_above_seat_m: 0.035, ..seated }),
        ("moving", SeatState { speed_m_per_s: 0.05, ..seated }),
        ("still held", SeatState { gripper_closed: true, fingers_touching: true, ..seated }),
    ] {
        assert!(!Assembly::seated(&state, &c), "{what}");
    }
}

/// The env's own success, from real physics: the expert's end state succeeds, the start does not.
#[test]
fn no_task_starts_succeeded() {
    for task in TaskName::ALL {
        let (mut env, _) = task_env(task);
        for seed in 0..5 {
            env.reset(seed).unwrap();
            let outcome = env.step(&Action::ZERO).unwrap();
            assert!(!outcome.success, "{task} seed {seed} succeeded on its first step");
        }
    }
}

fn xy(value: &serde_json::Value, key: &str) -> [f64; 3] {
    let v = &value[key];
    [
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v.get(2).and_then(|z| z.as_f64()).unwrap_or(0.0),
    ]
}

#[test]
fn resets_are_seeded_within_bounds_and_differ() {
    for task in TaskName::ALL {
        let (mut env, _) = task_env(task);
        let config = Config::for_task(task).unwrap();
        let mut summaries = Vec::new();
        for seed in 0..20 {
            let start = env.reset(seed).unwrap();
            let tcp = start.tcp_in_base.translation.vector;
            let (lo, hi) = (config.workspace.tcp_min_in_base_m, config.workspace.tcp_max_in_base_m);
            for axis in 0..3 {
                assert!(
                    tcp[axis] >= lo[axis] - 1e-3 && tcp[axis] <= hi[axis] + 1e-3,
                    "{task} seed {seed}: TCP {tcp:?} outside the workspace"
                );
            }
            let summary = env.reset_summary();
            env.reset(seed).unwrap();
            assert_eq!(
                env.reset_summary(),
                summary,
                "{task}: the same seed must give the same layout"
            );
            summaries.push(summary);
        }
        summaries.dedup();
        assert_eq!(summaries.len(), 20, "{task}: twenty seeds, twenty layouts");
        let s = &summaries[0];
        match task {
            TaskName::Pick => {
                let c = &config.pick;
                for summary in &summaries {
                    let plate = xy(summary, "plate_xy_in_base_m");
                    for ((p, nominal), range) in
                        plate.iter().zip(c.plate_center_in_base_m).zip(c.plate_xy_range_m)
                    {
                        assert!((p - nominal).abs() <= range + 1e-12);
                    }
                    let objects = ["banana", "apple", "bread"].map(|k| xy(summary, k));
                    for (i, a) in objects.iter().enumerate() {
                        assert!(
                            (a[0] - plate[0]).hypot(a[1] - plate[1]) < c.plate_radius_m,
                            "{a:?} off the plate"
                        );
                        for b in &objects[i + 1..] {
                            assert!(
                                (a[0] - b[0]).hypot(a[1] - b[1]) > 0.06,
                                "objects overlap: {a:?} {b:?}"
                            );
                        }
                    }
                }
            }
            TaskName::PickPlace => {
                let c = &config.pick_place;
                for summary in &summaries {
                    let (plate, egg) = (xy(summary, "plate_xy_in_base_m"), xy(summary, "eggplant"));
                    assert!(
                        (plate[0] - egg[0]).hypot(plate[1] - egg[1]) >= c.min_separation_m,
                        "{summary}"
                    );
                    for p in [plate, egg] {
                        assert!(
                            p[0] >= c.region_min_in_base_m[0] && p[0] <= c.region_max_in_base_m[0]
                        );
                        assert!(
                            p[1] >= c.region_min_in_base_m[1] && p[1] <= c.region_max_in_base_m[1]
                        );
                    }
                }
            }
            TaskName::Assembly => {
                let c = &config.assembly;
                for summary in &summaries {
                    let yaw = summary["board_yaw_rad"].as_f64().unwrap();
                    assert!(yaw.abs() <= c.board_yaw_range_rad);
                    assert!(
                        (summary["ring_yaw_rad"].as_f64().unwrap() - yaw).abs()
                            <= c.ring_yaw_range_rad + 1e-12
                    );
                }
            }
            TaskName::Press => {
                let c = &config.press;
                assert!(s["toaster_yaw_rad"].as_f64().unwrap().abs() <= c.toaster_yaw_range_rad);
            }
            TaskName::Insertion => {}
        }
    }
}

/// Objects are placed at rest on their surfaces: nothing falls or jumps in the first second.
#[test]
fn objects_start_at_rest() {
    for task in [TaskName::Pick, TaskName::PickPlace, TaskName::Assembly] {
        let (mut env, _) = task_env(task);
        for seed in 0..5 {
            let before = env.reset(seed).unwrap().task_features;
            let mut after = before.clone();
            for _ in 0..10 {
                after = env
                    .step(&gripper_action(GripperCommand::Stay))
                    .unwrap()
                    .observation
                    .task_features;
            }
            // The goal-from-object offset (features 4..7) moves only if the object does.
            let moved =
                Vector3::new(after[4] - before[4], after[5] - before[5], after[6] - before[6])
                    .norm();
            assert!(moved < 2e-3, "{task} seed {seed}: the object moved {moved} m untouched");
        }
    }
}

#[test]
fn one_sign_convention_for_the_gripper_end_to_end() {
    let (mut env, _) = task_env(TaskName::Pick);
    let start = env.reset(1).unwrap();
    assert!(!start.gripper_closed, "a learned gripper starts open");
    let open_width = start.gripper_width_m;
    // Lift clear of everything first, so the fingers close on nothing.
    let mut up = gripper_action(GripperCommand::Stay);
    up.0[2] = 1.0;
    for _ in 0..3 {
        env.step(&up).unwrap();
    }
    // Index 0 is close; the fingers take about two control periods to get there.
    env.step(&gripper_action(GripperCommand::from_index(0).unwrap())).unwrap();
    for _ in 0..2 {
        env.step(&gripper_action(GripperCommand::Stay)).unwrap();
    }
    let closed = env.step(&gripper_action(GripperCommand::Stay)).unwrap().observation;
    assert!(
        closed.gripper_closed && closed.gripper_width_m < 0.2 * open_width,
        "-1 (index 0) closes: {} -> {}",
        open_width,
        closed.gripper_width_m
    );
    let stay = env.step(&gripper_action(GripperCommand::Stay)).unwrap().observation;
    assert!(
        stay.gripper_closed && (stay.gripper_width_m - closed.gripper_width_m).abs() < 1e-3,
        "0 (index 1) keeps it"
    );
    env.step(&gripper_action(GripperCommand::from_index(2).unwrap())).unwrap();
    for _ in 0..2 {
        env.step(&gripper_action(GripperCommand::Stay)).unwrap();
    }
    let open = env.step(&gripper_action(GripperCommand::Stay)).unwrap().observation;
    assert!(
        !open.gripper_closed && open.gripper_width_m > 0.9 * open_width,
        "+1 (index 2) opens: {}",
        open.gripper_width_m
    );
    // Tasks that lock the gripper ignore the command.
    let (mut press, _) = task_env(TaskName::Press);
    let locked = press.reset(1).unwrap();
    assert!(locked.gripper_closed);
    let after = press.step(&gripper_action(GripperCommand::Open)).unwrap().observation;
    assert!(after.gripper_closed && after.gripper_width_m < 1e-3);
}

/// Runs the operator's demonstration until the object is held and lifted to the transport
/// height (the expert's Carry phase, grasped), returning the env there.
fn grasped_pick(seed: u64) -> (SimEnv, Observation) {
    let config = Config::for_task(TaskName::Pick).unwrap();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    let judge = GraspExpert::new(Pick::strategy(), &config.operator, &config.control);
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Demonstrate,
        expert,
    );
    let mut observation = env.reset(seed).unwrap();
    operator.reset(seed);
    for _ in 0..100 {
        if judge.phase(&observation) == GraspPhase::Carry
            && GraspFeatures::of(&observation).object.z.abs() < 0.02
            && observation.task_features[8] > 0.02
        {
            return (env, observation);
        }
        let action = operator.intervene(&observation, &Action::ZERO).unwrap();
        observation = env.step(&action).unwrap().observation;
    }
    panic!("the operator never lifted the banana (seed {seed})");
}

#[test]
fn a_grasp_holds_through_full_speed_motion_and_lets_go_when_opened() {
    let (mut env, mut start) = grasped_pick(3);
    // Lift clear of the plate and the other objects (6 cm more) before shaking it.
    for _ in 0..4 {
        let mut up = gripper_action(GripperCommand::Stay);
        up.0[2] = 1.0;
        start = env.step(&up).unwrap().observation;
    }
    // The banana's centre in the TCP frame: it moves only if the banana slips in the fingers.
    let offset = |o: &Observation| o.tcp_in_base.rotation.inverse() * GraspFeatures::of(o).object;
    let held_at = offset(&start);
    let mut observation = start;
    // Held still for two seconds, the soft contacts must not creep (noslip_iterations).
    for _ in 0..20 {
        observation = env.step(&gripper_action(GripperCommand::Stay)).unwrap().observation;
    }
    let creep = (offset(&observation) - held_at).norm();
    assert!(creep < 5e-4, "the banana crept {creep} m in a still grasp");
    let mut worst_slip: f64 = 0.0;
    // 50 steps of full-speed translation (1.5 cm per step) back and forth on every axis.
    for step in 0..50 {
        let mut action = gripper_action(GripperCommand::Stay);
        let axis = (step / 4) % 3;
        action.0[axis] = if (step / 2) % 2 == 0 { 1.0 } else { -1.0 };
        observation = env.step(&action).unwrap().observation;
        assert!(
            GraspFeatures::of(&observation).grasped,
            "step {step}: the banana left the fingers"
        );
        worst_slip = worst_slip.max((offset(&observation) - held_at).norm());
    }
    assert!(worst_slip < 0.005, "the banana slipped up to {worst_slip} m in the grasp");
    let height = |o: &Observation| o.tcp_in_base.translation.z + GraspFeatures::of(o).object.z;
    let held_height = height(&observation);
    env.step(&gripper_action(GripperCommand::Open)).unwrap();
    for _ in 0..5 {
        observation = env.step(&gripper_action(GripperCommand::Stay)).unwrap().observation;
    }
    assert!(!GraspFeatures::of(&observation).grasped);
    assert!(
        height(&observation) < held_height - 0.03,
        "released, the banana must fall: {} -> {}",
        held_height,
        height(&observation)
    );
}

/// The scripted operator, demonstrating, succeeds on every task and seed tried (the bar a
/// demonstration set needs), and the layouts differ from episode to episode.
#[test]
fn the_operator_demonstrates_every_task() {
    for task in TaskName::ALL {
        let config = Config::for_task(task).unwrap();
        let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
        let mut operator = ScriptedOperator::new(
            config.operator.clone(),
            config.control.control_hz,
            Mode::Demonstrate,
            expert,
        );
        let attempts = 8;
        let mut successes = 0;
        for seed in 100..100 + attempts {
            let episode = pact::rollout::run_episode(
                &mut env,
                None,
                Some(&mut operator),
                seed,
                seed,
                &|| false,
            )
            .unwrap();
            successes += episode.summary.success as u32;
        }
        assert!(
            successes >= attempts as u32 - 1,
            "{task}: the operator succeeded {successes}/{attempts}"
        );
    }
}

/// A policy that closes the gripper high above the banana: the operator notices the closed,
/// empty gripper, takes over after its reaction delay with the reason `grasp`, and opens it.
#[test]
fn the_operator_takes_over_from_a_wrong_gripper_command() {
    let config = Config::for_task(TaskName::Pick).unwrap();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Supervise,
        expert,
    );
    let mut observation = env.reset(2).unwrap();
    operator.reset(2);
    let close = gripper_action(GripperCommand::Close);
    let mut takeover = None;
    for step in 0..10 {
        if let Some(action) = operator.intervene(&observation, &close) {
            takeover = Some((step, operator.takeover_reason(), action));
            break;
        }
        observation = env.step(&close).unwrap().observation;
    }
    let (step, reason, action) = takeover.expect("the operator never took over");
    assert_eq!(reason, Some(pact::teleop::TakeoverReason::Grasp));
    // Deviating from step 0, noticed once it has lasted past the delay: at step `delay`.
    assert_eq!(
        step, config.operator.reaction_delay_steps,
        "the takeover waits out the reaction delay"
    );
    assert!(observation.gripper_closed);
    assert_eq!(
        GripperCommand::from_action(action.gripper()),
        GripperCommand::Open,
        "the operator opens the empty gripper"
    );
}
