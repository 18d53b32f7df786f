//! Every task on the real-arm path, against the emulated arm and its world: the CAN frames,
//! the safety layer and the gripper frame drive a MuJoCo scene of the task whose cameras the
//! env captures like devices. The learned models see those cameras and the arm's own state,
//! never the task's.

#[path = "common/binary.rs"]
mod binary;

use std::sync::Arc;

use binary::{pact, text};
use pact::camera::CameraName;
use pact::config::Config;
use pact::env::{Action, Env, EnvError, ROBOT_STATE_DIM};
use pact::robot::Robot;
use pact::task::TaskName;
use pact::vision::ObservationMode;
use pact::vision::observation::{BackboneSource, POLICY_ENCODER_SEED, PixelEncoder, PixelEnv};
use pact::world::emulated::EmulatedWorld;
use pact::world::real::{RealArmEnv, SuccessSource};
use pact::world::sim::SimEnv;

const SIZE_PX: u32 = 32;

/// `task` on the emulated arm from its cameras, with short reset legs and a watchdog a loaded
/// machine does not trip by descheduling.
fn arm_config(task: TaskName, observations: ObservationMode) -> Config {
    let mut config = Config::for_task(task).unwrap();
    config.robot = Robot::A1xEmulated;
    config.vision.observations = observations;
    config.vision.image_size_px = SIZE_PX;
    config.a1x.reset_duration_s = 0.5;
    config.a1x.feedback_timeout_ms = 250.0;
    config
}

#[test]
fn a_state_run_on_the_arm_is_refused_for_every_task_whose_state_it_cannot_measure() {
    for robot in [Robot::A1xEmulated, Robot::A1x] {
        for task in TaskName::ALL {
            let mut config = arm_config(task, ObservationMode::State);
            config.robot = robot;
            let built = pact::world::make_env(&config).map(|_| ());
            if task == TaskName::Insertion {
                assert!(
                    !matches!(built, Err(EnvError::NoMeasuredState(_))),
                    "insertion's board is measured on {}",
                    robot.name()
                );
                continue;
            }
            let Err(EnvError::NoMeasuredState(refused)) = built else {
                panic!("{task} from state on {}: {:?}", robot.name(), built.err())
            };
            assert_eq!(refused, task);
            let said = EnvError::NoMeasuredState(task).to_string();
            assert!(said.contains("--obs pixels"), "{said}");
        }
    }
}

/// For every task: the policy's state on the emulated arm is the arm's own state followed by
/// the encoder's features of the frames both cameras just took, whatever the task's objects
/// do; the task's state stays in the observation for the scripted operator and the rule.
#[test]
fn no_task_state_reaches_a_learned_model_on_the_arm_for_any_task() {
    std::thread::scope(|scope| {
        for task in TaskName::ALL {
            scope.spawn(move || {
                let config = arm_config(task, ObservationMode::Pixels);
                let (mut env, expert) = pact::world::make_env(&config).unwrap();
                env.attach_cameras(&CameraName::ALL, SIZE_PX).unwrap();
                let first = env.reset(3).unwrap();
                let task_names = env.spec().state_names[ROBOT_STATE_DIM..].to_vec();
                assert!(!task_names.is_empty(), "{task}: the world measures its task");
                assert_eq!(first.task_features.len(), task_names.len(), "{task}");
                // Projections fitted on this episode's first frames: any encoder will do.
                let mut frames = vec![first.frames.clone()];
                let mut at = first;
                for _ in 0..3 {
                    at = env.step(&expert.action(&at)).unwrap().observation;
                    frames.push(at.frames.clone());
                }
                let encoder = Arc::new(
                    PixelEncoder::fit_frames(
                        BackboneSource::Seeded { seed: POLICY_ENCODER_SEED },
                        &CameraName::ALL,
                        SIZE_PX,
                        4,
                        &frames.iter().collect::<Vec<_>>(),
                    )
                    .unwrap(),
                );
                let mut env = PixelEnv::new(env, encoder.clone()).unwrap();
                assert!(
                    env.spec().state_names.iter().all(|n| !task_names.contains(n)),
                    "{task}: {:?}",
                    env.spec().state_names
                );
                let mut observation = env.reset(4).unwrap();
                for step in 0..4 {
                    let cameras: Vec<_> =
                        observation.frames.iter().map(|(c, f)| (*c, f.width)).collect();
                    assert_eq!(
                        cameras,
                        [(CameraName::Wrist, SIZE_PX), (CameraName::Side, SIZE_PX)]
                    );
                    let state = observation.state_vector();
                    assert_eq!(state.len(), ROBOT_STATE_DIM + encoder.feature_dim(), "{task}");
                    let own = pact::env::Observation {
                        image_features: None,
                        task_features: Vec::new(),
                        ..observation.clone()
                    }
                    .state_vector();
                    assert_eq!(&state[..ROBOT_STATE_DIM], own.as_slice(), "{task} step {step}");
                    assert_eq!(
                        &state[ROBOT_STATE_DIM..],
                        encoder.encode(&observation.frames).unwrap().as_slice(),
                        "{task} step {step}"
                    );
                    observation = env.step(&expert.action(&observation)).unwrap().observation;
                }
            });
        }
    });
}

/// The gripper's command crosses as the A1X's gripper frame (0x051) and the world's fingers
/// follow it; a task that locks the gripper holds it closed whatever the action says. The arm
/// reports no gripper position, so the observation's state is the commanded one.
#[test]
fn the_gripper_command_crosses_as_its_frame_and_the_worlds_fingers_follow() {
    for task in [TaskName::Pick, TaskName::Insertion] {
        let config = arm_config(task, ObservationMode::Pixels);
        let (sim, _) = SimEnv::with_expert(&config).unwrap();
        let (driver, emulator) = pact::world::emulated::connect(&config).unwrap();
        let world = EmulatedWorld::spawn(&config, emulator.shared_state()).unwrap();
        let mut env = RealArmEnv::new(
            Box::new(driver),
            &config,
            sim.spec().clone(),
            SuccessSource::Rule,
            Box::new(world),
        )
        .unwrap();
        let opening = || {
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
            loop {
                let opening = emulator.state().gripper_opening_m;
                if opening.is_some() || std::time::Instant::now() > deadline {
                    return opening;
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
        };
        let start = env.reset(5).unwrap();
        let width = |o: &pact::env::Observation| o.gripper_width_m;
        let close = Action([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        let open = Action([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        if task == TaskName::Pick {
            assert!(!start.gripper_closed && width(&start) > 0.04, "pick starts open");
            assert!(opening().unwrap() > 0.04, "the reset's open frame reached the arm");
            let open_gap = finger_gap(&mut env);
            assert!(open_gap > 0.1, "the world's fingers start open ({open_gap} m apart)");
            let closed = env.step(&close).unwrap().observation;
            assert!(closed.gripper_closed && width(&closed) == 0.0);
            // Streamed with the next setpoint: wait for the frame to land.
            std::thread::sleep(std::time::Duration::from_millis(100));
            assert!(emulator.state().gripper_opening_m.unwrap() < 0.005);
            let fingers = finger_gap(&mut env);
            assert!(
                fingers < open_gap - 0.05,
                "the world's fingers closed to {fingers} m, from {open_gap} m"
            );
            let opened = env.step(&open).unwrap().observation;
            assert!(!opened.gripper_closed);
            // The next reset lets go of whatever a closed gripper holds before it leaves.
            env.step(&close).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(100));
            assert!(emulator.state().gripper_opening_m.unwrap() < 0.005);
            let again = env.reset(6).unwrap();
            assert!(!again.gripper_closed && emulator.state().gripper_opening_m.unwrap() > 0.04);
        } else {
            assert!(start.gripper_closed, "insertion holds its peg");
            let commands = emulator.state().gripper_commands;
            let after = env.step(&open).unwrap().observation;
            assert!(after.gripper_closed, "a locked gripper ignores the action");
            assert!(opening().unwrap() < 0.005);
            std::thread::sleep(std::time::Duration::from_millis(100));
            assert_eq!(
                emulator.state().gripper_commands,
                commands,
                "no frame for a locked gripper"
            );
        }
    }
}

/// The distance between the world's fingers after a few still steps (they take some steps to
/// move), m.
fn finger_gap(env: &mut RealArmEnv) -> f64 {
    let mut gap = f64::INFINITY;
    for _ in 0..5 {
        env.step(&Action([0.0; 7])).unwrap();
        gap = env.body_poses_in_world().map_or(f64::INFINITY, |poses| {
            let shapes = env.body_shapes().unwrap();
            let at = |name: &str| {
                let i = shapes.names.iter().position(|b| b == name).unwrap();
                poses[i].translation.vector
            };
            (at("gripper_finger1") - at("gripper_finger2")).norm()
        });
    }
    gap
}

/// `pact demo` on the emulated arm for all five tasks: insertion from its measured state, the
/// others from their cameras; each keeps a successful demonstration whose steps carry both
/// cameras' frames.
#[test]
fn every_task_is_demonstrated_on_the_emulated_arm() {
    let dir = tempfile::tempdir().unwrap();
    std::thread::scope(|scope| {
        for task in TaskName::ALL {
            let dir = dir.path();
            scope.spawn(move || {
                let out = format!("{task}.mcap");
                let obs = if task == TaskName::Insertion { "state" } else { "pixels" };
                let said = pact(
                    &[
                        "demo",
                        "--robot",
                        "a1x-emulated",
                        "--task",
                        task.as_str(),
                        "--obs",
                        obs,
                        "--episodes",
                        "1",
                        "--out",
                        &out,
                    ],
                    dir,
                );
                assert!(said.status.success(), "{task}: {}", text(&said));
                let recording = pact::recording::read(&dir.join(&out), false).unwrap();
                let episode = &recording.episodes[0];
                assert!(episode.summary.success, "{task}");
                if task == TaskName::Insertion {
                    return;
                }
                let framed =
                    pact::recording::read_with_frames(&dir.join(&out), false, &[0]).unwrap();
                let steps = &framed.episodes[0].steps;
                for step in steps {
                    let cameras: Vec<_> = step.frames.iter().map(|(c, _)| *c).collect();
                    assert_eq!(cameras, CameraName::ALL, "{task} step {}", step.step);
                }
                // The frames after the success are kept: a success classifier learns from them.
                let last = steps.last().unwrap();
                let after: Vec<_> = last.next_frames.iter().map(|(c, _)| *c).collect();
                assert_eq!(after, CameraName::ALL, "{task}");
                assert_ne!(last.next_frames, last.frames, "{task}: the arm moved in the last step");
            });
        }
    });
}

/// A short pixel training of pick on the emulated arm with a success classifier as its reward:
/// the classifier is trained on simulated demonstrations first; then demonstrations, encoder,
/// progress model, the supervised episodes and the evaluation all run on the real-arm path,
/// each episode's success the classifier's with the world's rule logged beside it, and the
/// run's recording holds both cameras at every step.
#[test]
fn a_pixel_training_of_pick_runs_on_the_emulated_arm_with_a_classifier_as_its_reward() {
    let dir = tempfile::tempdir().unwrap();
    let config = "task = \"pick\"\n\
                  [training]\ndemo_episodes = 2\ntraining_starts = 20\neval_interval_env_steps = 0\nfinal_eval_episodes = 1\n\
                  [vision]\nimage_size_px = 32\npolicy_features = \"components\"\npolicy_components = 4\n\
                  [pact.progress]\ntrain_steps = 20\n\
                  [classifier]\nepisodes = 6\nrollouts = 2\nhold_steps_after_success = 2\ncomponents = 4\nmin_precision = 0.5\nholdout_fraction = 0.5\n\
                  [a1x]\nreset_duration_s = 0.5\nfeedback_timeout_ms = 250.0\n";
    std::fs::write(dir.path().join("tiny.toml"), config).unwrap();
    let out = pact(&["classifier", "train", "--config", "tiny.toml", "--out", "cls"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("chosen on 4 held-out episodes"), "{}", text(&out));
    for file in [
        "classifier.json",
        "pixel_encoder.json",
        "training-episodes.mcap",
        "training-rollouts.mcap",
    ] {
        assert!(dir.path().join("cls").join(file).is_file(), "{file}");
    }
    let out = pact(
        &[
            "classifier",
            "eval",
            "--model",
            "cls",
            "--episodes",
            "2",
            "--rollouts",
            "1",
            "--config",
            "tiny.toml",
        ],
        dir.path(),
    );
    assert!(out.status.success() && text(&out).contains("precision"), "{}", text(&out));
    assert!(
        text(&out).contains("each frame as the reward calls it (2 frames in a row): precision"),
        "{}",
        text(&out)
    );
    // Where its first call would end each episode, at the config's two calls in a row.
    assert!(
        text(&out).contains("as the reward (2 frames in a row), of 3 episodes"),
        "{}",
        text(&out)
    );
    let out = pact(
        &[
            "train",
            "--config",
            "tiny.toml",
            "--robot",
            "a1x-emulated",
            "--obs",
            "pixels",
            "--reward-classifier",
            "cls",
            "--steps",
            "30",
            "--run-dir",
            "run",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    // The classifier's disagreements with the world's rule are counted and said.
    assert!(
        text(&out).contains("the reward classifier against the task's rule over")
            && text(&out).contains("by the task's rule"),
        "{}",
        text(&out)
    );
    let path = dir.path().join("run/episodes.mcap");
    let recording = pact::recording::read_with_every_frame(&path, false).unwrap();
    assert!(!recording.episodes.is_empty());
    assert!(recording.header.config_toml.contains("robot = \"a1x-emulated\""));
    assert!(recording.header.config_toml.contains("reward_model = \"cls\""));
    for episode in &recording.episodes {
        assert!(episode.summary.rule_success.is_some(), "the world's rule is logged beside");
    }
    for episode in &recording.episodes {
        for step in &episode.steps {
            let sizes: Vec<_> = step.frames.iter().map(|(c, f)| (*c, f.width, f.height)).collect();
            assert_eq!(
                sizes,
                [(CameraName::Wrist, SIZE_PX, SIZE_PX), (CameraName::Side, SIZE_PX, SIZE_PX)],
                "episode {} step {}",
                episode.summary.episode,
                step.step
            );
        }
    }
    // A classifier of another task is refused by name.
    let out = pact(
        &[
            "train",
            "--task",
            "press",
            "--reward-classifier",
            "cls",
            "--steps",
            "10",
            "--run-dir",
            "press",
        ],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(text(&out).contains("judges pick, this run is press"), "{}", text(&out));
}
