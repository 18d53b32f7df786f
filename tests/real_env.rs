//! RealArmEnv over the A1X driver and the emulated arm: the observation layout of the
//! simulation, real moves, and the e-stop holding the arm.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use pact::config::Config;
use pact::env::{Action, Env, EnvError};
use pact::robot::arm;
use pact::robot::driver::emulator::{Emulator, InjectedFault};
use pact::world::real::{RealArmEnv, SuccessSource};
use pact::world::sim::SimEnv;
use pact::world::surroundings::{MeasuredBoard, Surroundings};

/// Insertion's board at its known pose: what these tests' env knows of the task.
fn board(config: &Config) -> Box<dyn Surroundings> {
    Box::new(MeasuredBoard::new(&config.insertion))
}

/// The emulated arm's true TCP once it has stopped moving (it follows its target with a lag, in
/// real time). How far it got within one control period depends on scheduling, which a loaded
/// 2-core CI machine does not promise; where it settles does not.
fn settled_tcp(emulator: &Emulator) -> Isometry3<f64> {
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut last = arm::tcp_in_base(&emulator.state().q_rad);
    loop {
        std::thread::sleep(Duration::from_millis(50));
        let now = arm::tcp_in_base(&emulator.state().q_rad);
        if (now.translation.vector - last.translation.vector).norm() < 1e-5
            || Instant::now() > deadline
        {
            return now;
        }
        last = now;
    }
}

#[test]
fn the_real_arm_env_moves_observes_like_the_simulation_and_holds_on_estop() {
    let mut config = Config::default();
    config.a1x.reset_duration_s = 0.3;
    config.a1x.feedback_timeout_ms = 250.0;
    let (sim, _) = SimEnv::with_expert(&config).unwrap();
    let spec = sim.spec().clone();
    let (driver, emulator) = pact::world::emulated::connect(&config).unwrap();
    let mut env = RealArmEnv::new(
        Box::new(driver),
        &config,
        spec.clone(),
        SuccessSource::Rule,
        board(&config),
    )
    .unwrap();
    let start = env.reset(7).unwrap();
    // Same layout as the simulation's state vector.
    assert_eq!(start.state_vector().len(), spec.state_dim());
    // Tool down after the reset move, peg tip above the board.
    assert!(start.task_features[2] > 0.0, "{:?}", start.task_features);

    // +x at full action: the step's observation never shows the TCP going back or beyond one
    // step, and the arm settles about 1.5 cm (one step's full translation) further along x.
    let push = Action([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let moved = env.step(&push).unwrap().observation;
    let dx_observed = moved.tcp_in_base.translation.x - start.tcp_in_base.translation.x;
    assert!((0.0..0.02).contains(&dx_observed), "observed dx = {dx_observed}");
    let dx = settled_tcp(&emulator).translation.x - start.tcp_in_base.translation.x;
    assert!(dx > 0.012 && dx < 0.018, "settled dx = {dx}");
    let moved = env.step(&Action([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])).unwrap().observation;

    // E-stop: the command holds the measured position and is counted.
    env.estop().store(true, Ordering::SeqCst);
    let before = moved.tcp_in_base.translation.vector;
    let mut last = moved;
    for _ in 0..3 {
        last = env.step(&push).unwrap().observation;
    }
    let drift = (last.tcp_in_base.translation.vector - before).norm();
    assert!(drift < 0.004, "the arm kept moving {drift} m under e-stop");
    assert_eq!(env.safety_counts().unwrap().estop, 3);
    env.estop().store(false, Ordering::SeqCst);
    env.step(&push).unwrap();
    let resumed = settled_tcp(&emulator);
    assert!(
        resumed.translation.x > last.tcp_in_base.translation.x + 0.01,
        "the arm did not move again after the e-stop"
    );
}

/// An env over the emulated arm with short reset legs and a watchdog a loaded machine does not
/// trip by descheduling.
fn emulated_env(reset_attempts: u32) -> (RealArmEnv, Emulator) {
    let mut config = Config::default();
    config.a1x.reset_duration_s = 0.3;
    config.a1x.feedback_timeout_ms = 250.0;
    config.a1x.reset_attempts = reset_attempts;
    let (sim, _) = SimEnv::with_expert(&config).unwrap();
    let (driver, emulator) = pact::world::emulated::connect(&config).unwrap();
    (
        RealArmEnv::new(
            Box::new(driver),
            &config,
            sim.spec().clone(),
            SuccessSource::Rule,
            board(&config),
        )
        .unwrap(),
        emulator,
    )
}

#[test]
fn a_reset_whose_feedback_drops_out_recovers_and_arrives() {
    let (mut env, emulator) = emulated_env(5);
    let observation = std::thread::scope(|scope| {
        scope.spawn(|| {
            // Mid-move: the feedback stops for longer than the watchdog allows, then returns.
            std::thread::sleep(Duration::from_millis(120));
            emulator.inject(Some(InjectedFault::DropFeedback));
            std::thread::sleep(Duration::from_millis(600));
            emulator.inject(None);
        });
        env.reset(7)
    });
    let observation = observation.expect("the reset recovers");
    let attempts = env.reset_summary()["reset_attempts"].as_u64().unwrap();
    assert!(attempts >= 2, "the dropout should have cost an attempt, took {attempts}");
    // It is where a clean reset of the same seed puts it: tool down above the board.
    assert!(observation.task_features[2] > 0.0, "{:?}", observation.task_features);
    // Every leg went through the safety layer.
    assert!(env.safety_counts().unwrap().commands >= attempts);
}

#[test]
fn a_reset_the_safety_layer_holds_fails_after_its_attempts_and_the_arm_stays() {
    let (mut env, emulator) = emulated_env(2);
    let before = emulator.state().q_rad;
    env.estop().store(true, Ordering::SeqCst);
    let error = env.reset(7).unwrap_err().to_string();
    assert!(error.contains("2 attempts") && error.contains("safety layer"), "{error}");
    let after = emulator.state().q_rad;
    for j in 0..6 {
        assert!(
            (after[j] - before[j]).abs() < 1e-3,
            "joint {j} moved under e-stop: {} -> {}",
            before[j],
            after[j]
        );
    }
    assert_eq!(env.safety_counts().unwrap().estop, 2);
}

/// The real arm after its reset attempts: the arm holds and the env waits for the operator's
/// Enter; Ctrl-C ends that wait with `Interrupted` (not a hang), the arm still where it was.
#[test]
fn ctrl_c_ends_a_reset_waiting_for_the_operator() {
    let mut config = Config::default();
    config.a1x.reset_duration_s = 0.3;
    config.a1x.feedback_timeout_ms = 250.0;
    config.a1x.reset_attempts = 1;
    let (sim, _) = SimEnv::with_expert(&config).unwrap();
    let (driver, emulator) = pact::world::emulated::connect(&config).unwrap();
    let enter = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let mut env = RealArmEnv::new(
        Box::new(driver),
        &config,
        sim.spec().clone(),
        SuccessSource::Operator(enter.clone()),
        board(&config),
    )
    .unwrap()
    .with_stop(stop.clone());
    // The e-stop keeps every reset leg from moving, so the attempt fails and the env waits.
    env.estop().store(true, Ordering::SeqCst);
    let before = emulator.state().q_rad;
    let started = Instant::now();
    let result = std::thread::scope(|scope| {
        scope.spawn(|| {
            std::thread::sleep(Duration::from_millis(1500));
            stop.store(true, Ordering::SeqCst);
        });
        env.reset(3)
    });
    let waited = started.elapsed();
    assert!(matches!(result, Err(EnvError::Interrupted)), "{:?}", result.map(|_| ()));
    assert!(
        waited >= Duration::from_millis(1500) && waited < Duration::from_secs(10),
        "returned after {waited:?}"
    );
    assert!(!enter.load(Ordering::SeqCst));
    let after = emulator.state().q_rad;
    for j in 0..6 {
        assert!(
            (after[j] - before[j]).abs() < 1e-3,
            "joint {j} moved: {} -> {}",
            before[j],
            after[j]
        );
    }
}

/// A camera that delivers 64 x 48 frames of one colour, a little brighter each capture, and
/// fails (a device gone) once `fail_after` frames are taken.
struct SyntheticCamera {
    name: pact::camera::CameraName,
    frames: u8,
    fail_after: u8,
}

impl pact::camera::Camera for SyntheticCamera {
    fn name(&self) -> pact::camera::CameraName {
        self.name
    }

    fn capture(&mut self) -> Result<pact::camera::Frame, pact::camera::CameraError> {
        if self.frames >= self.fail_after {
            return Err(pact::camera::CameraError::Device {
                camera: self.name.as_str(),
                path: "/dev/video9".into(),
                detail: "the device went away".into(),
            });
        }
        self.frames += 1;
        // Left and right 8 columns red (cropped away: a 48 x 48 centre square remains), the rest grey.
        let rgb = (0..48 * 64)
            .flat_map(
                |i| if i % 64 < 8 || i % 64 >= 56 { [255, 0, 0] } else { [10 * self.frames; 3] },
            )
            .collect();
        pact::camera::Frame::new(64, 48, rgb)
    }
}

#[test]
fn the_real_arm_env_captures_its_cameras_at_every_observation_and_names_one_that_fails() {
    use pact::camera::CameraName;
    let (env, _emulator) = emulated_env(1);
    let cameras: Vec<Box<dyn pact::camera::Camera + Send>> = vec![
        Box::new(SyntheticCamera { name: CameraName::Side, frames: 0, fail_after: 3 }),
        Box::new(SyntheticCamera { name: CameraName::Wrist, frames: 0, fail_after: 100 }),
    ];
    let mut env = env.with_cameras(cameras, 16);
    // Attaching views already open keeps them, in the order asked for.
    env.attach_cameras(&[CameraName::Wrist, CameraName::Side], 16).unwrap();
    let first = env.reset(1).unwrap();
    let names: Vec<CameraName> = first.frames.iter().map(|(c, _)| *c).collect();
    assert_eq!(names, [CameraName::Wrist, CameraName::Side]);
    for (_, frame) in first.frames.iter() {
        assert_eq!((frame.width, frame.height), (16, 16));
        // The centre square only: no red from the cropped edges.
        assert!(
            frame.rgb.chunks_exact(3).all(|px| px[0] == px[1] && px[1] == px[2] && px[0] == 10),
            "{:?}",
            &frame.rgb[..12]
        );
    }
    let next = env.step(&Action([0.0; 7])).unwrap().observation;
    assert!(next.frames.iter().all(|(_, f)| f.rgb[0] == 20), "a new frame per observation");
    env.step(&Action([0.0; 7])).unwrap();
    // The side camera's fourth capture fails: the step errs, naming the camera and its device.
    let err = env.step(&Action([0.0; 7])).err().unwrap().to_string();
    assert!(
        err.contains("side") && err.contains("/dev/video9") && err.contains("went away"),
        "{err}"
    );
    // A view that is not open is opened from vision.devices, which names none here.
    let (mut bare, _emulator) = emulated_env(1);
    let err = bare.attach_cameras(&[CameraName::Wrist], 16).unwrap_err().to_string();
    assert!(err.contains("wrist"), "{err}");
}
