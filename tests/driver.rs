//! The A1X driver against the emulated arm, over the same frames the real one speaks.

use std::time::Duration;

use pact::robot::driver::a1x::A1xConfig;
use pact::robot::driver::a1x::A1xDriver;
use pact::robot::driver::emulator::{Emulator, EmulatorConfig, InjectedFault};
use pact::robot::driver::transport::channel_pair;
use pact::robot::driver::{ArmDriver, DriverError, DriverState, Fault};

/// The defaults, with a watchdog limit that a loaded 2-core CI machine cannot trip by merely
/// descheduling the emulator's thread (the real arm's default is 50 ms).
fn config() -> A1xConfig {
    A1xConfig { feedback_timeout_ms: 250.0, ..A1xConfig::default() }
}

fn rig() -> (A1xDriver, Emulator, EmulatorConfig) {
    let (host, arm) = channel_pair(4096);
    let emulator_config = EmulatorConfig::default();
    let emulator = Emulator::spawn(emulator_config.clone(), arm);
    (A1xDriver::new(config(), Box::new(host)), emulator, emulator_config)
}

fn wait(ms: u64) {
    std::thread::sleep(Duration::from_millis(ms));
}

/// Polls `done` for up to 3 s (these are real threads on a possibly loaded machine).
fn eventually(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = std::time::Instant::now() + Duration::from_secs(3);
    while !done() {
        assert!(std::time::Instant::now() < deadline, "timed out waiting for {what}");
        wait(5);
    }
}

#[test]
fn enable_streams_the_current_position_before_the_enable_sequence() {
    let (mut driver, emulator, emulator_config) = rig();
    driver.connect().unwrap();
    assert_eq!(driver.health().state, DriverState::Connected);
    assert!(emulator.state().first_frames.is_empty(), "nothing is sent before enable");
    driver.enable().unwrap();
    assert_eq!(driver.health().state, DriverState::Enabled);
    eventually("the arm to enable", || emulator.state().enabled);
    let s = emulator.state();
    // The very first frame is a setpoint, equal to what the arm reads (true q + offset).
    assert_eq!(s.first_frames[0], 0x050);
    let p = s.first_p_des_rad.unwrap();
    for (j, p) in p.iter().enumerate() {
        let reading = emulator_config.initial_q_rad[j] + emulator_config.reading_offset_rad[j];
        assert!((p - reading).abs() <= 1.0 / 4700.0, "joint {j}: {p} vs {reading}");
    }
    // The function frames come after enable_hold_frames setpoints, in the order 1, 5, 6.
    let first_function = s.first_frames.iter().position(|id| *id == 0x053).unwrap();
    assert!(
        first_function >= A1xConfig::default().enable_hold_frames as usize,
        "{:?}",
        s.first_frames
    );
    assert!(s.first_frames[..first_function].iter().all(|id| *id == 0x050));
    assert_eq!(s.functions, vec![1, 5, 6]);
    assert!(s.enabled);
}

#[test]
fn targets_are_reached_and_offsets_apply_both_ways() {
    let (mut driver, emulator, emulator_config) = rig();
    driver.connect().unwrap();
    // Up: the driver reports true angles (reading - offset).
    let q = driver.joint_state().unwrap().q_rad;
    for (j, (q, initial)) in q.iter().zip(emulator_config.initial_q_rad).enumerate() {
        assert!((q - initial).abs() <= 1.0 / 4700.0, "joint {j}");
    }
    driver.enable().unwrap();
    let mut target = q;
    target[0] += 0.2;
    target[2] -= 0.1;
    driver.stream_joint_targets(target, Duration::from_millis(100)).unwrap();
    eventually("the arm to reach the target", || {
        (emulator.state().q_rad[0] - target[0]).abs() < 1e-3
    });
    wait(100);
    // Down: the arm's true angles reach the target itself, not target + offset.
    let truth = emulator.state().q_rad;
    for j in 0..6 {
        assert!((truth[j] - target[j]).abs() < 2e-3, "joint {j}: {} vs {}", truth[j], target[j]);
    }
    let seen = driver.joint_state().unwrap().q_rad;
    assert!((seen[2] - target[2]).abs() < 2e-3);
    assert!(driver.stream_joint_targets([f64::NAN; 6], Duration::ZERO).is_err());
}

#[test]
fn dropped_feedback_trips_the_watchdog_and_the_driver_holds_until_reset() {
    let (mut driver, emulator, _) = rig();
    driver.connect().unwrap();
    driver.enable().unwrap();
    let held = driver.joint_state().unwrap().q_rad;
    emulator.inject(Some(InjectedFault::DropFeedback));
    eventually("the watchdog", || driver.health().state == DriverState::Faulted);
    let health = driver.health();
    assert!(matches!(health.fault, Some(Fault::FeedbackTimeout { .. })), "{health:?}");
    // Motion is refused, and the arm is still streamed the last measured position.
    let mut away = held;
    away[0] += 0.3;
    assert!(matches!(
        driver.stream_joint_targets(away, Duration::ZERO),
        Err(DriverError::Faulted(_))
    ));
    let commands = emulator.state().joint_commands;
    wait(50);
    let s = emulator.state();
    assert!(s.joint_commands > commands, "the driver keeps streaming the hold");
    assert!((s.target_rad.unwrap()[0] - held[0]).abs() < 1e-3);
    drop(s);
    // Reset needs fresh feedback.
    assert!(driver.reset().is_err());
    emulator.inject(None);
    eventually("a reset on fresh feedback", || driver.reset().is_ok());
    assert_eq!(driver.health().state, DriverState::Enabled);
    // A step target: the reading has not changed since before the dropout (the arm held
    // still), which is no sign of a frozen arm once it is told to move.
    driver.stream_joint_targets(away, Duration::ZERO).unwrap();
    eventually("the arm to move again", || (emulator.state().q_rad[0] - away[0]).abs() < 2e-3);
    assert_eq!(driver.health().fault, None);
}

#[test]
fn malformed_and_out_of_range_feedback_are_faults_not_data() {
    let (mut driver, emulator, _) = rig();
    driver.connect().unwrap();
    driver.enable().unwrap();
    emulator.inject(Some(InjectedFault::WrongLength));
    eventually("the watchdog", || driver.health().fault.is_some());
    let health = driver.health();
    assert!(health.bad_frames > 5, "{health:?}");
    assert!(
        matches!(health.fault, Some(Fault::FeedbackTimeout { .. })),
        "12-byte frames are no feedback: {health:?}"
    );

    let (mut driver, emulator, _) = rig();
    driver.connect().unwrap();
    driver.enable().unwrap();
    emulator.inject(Some(InjectedFault::OutOfRange));
    eventually("the range check", || driver.health().fault.is_some());
    assert!(
        matches!(driver.health().fault, Some(Fault::OutOfRange { joint: 0, .. })),
        "{:?}",
        driver.health()
    );
}

#[test]
fn release_then_enable_again_resends_the_whole_sequence() {
    let (mut driver, emulator, _) = rig();
    driver.connect().unwrap();
    driver.enable().unwrap();
    driver.release().unwrap();
    eventually("the release", || emulator.state().released);
    assert_eq!(driver.health().state, DriverState::Released);
    assert!(
        driver.stream_joint_targets([0.0; 6], Duration::ZERO).is_err(),
        "no motion while released"
    );
    driver.enable().unwrap();
    eventually("the arm to enable again", || emulator.state().enabled);
    let s = emulator.state();
    assert_eq!(s.functions, vec![1, 5, 6, 2, 1, 5, 6]);
    assert!(s.enabled && !s.released);
}

#[test]
fn connecting_to_a_silent_arm_is_a_clear_error() {
    let (host, arm) = channel_pair(4096);
    // Silent from its first frame (an `inject` after spawning races with the frames sent at start).
    let _emulator = Emulator::spawn(
        EmulatorConfig {
            initial_fault: Some(InjectedFault::DropFeedback),
            ..EmulatorConfig::default()
        },
        arm,
    );
    let config = A1xConfig { connect_timeout_ms: 100, ..config() };
    let mut driver = A1xDriver::new(config, Box::new(host));
    let err = driver.connect().unwrap_err().to_string();
    assert!(err.contains("no joint feedback") && err.contains("100 ms"), "{err}");
}

#[test]
fn a_frozen_reading_during_a_commanded_move_is_a_fault() {
    let (mut driver, emulator, _) = rig();
    driver.connect().unwrap();
    driver.enable().unwrap();
    // Holding still with a frozen payload is indistinguishable from a still arm: no fault.
    emulator.inject(Some(InjectedFault::FrozenPayload));
    wait(300);
    assert_eq!(driver.health().fault, None);
    let mut away = driver.joint_state().unwrap().q_rad;
    away[0] += 0.3;
    driver.stream_joint_targets(away, Duration::from_millis(50)).unwrap();
    eventually("the frozen-feedback check", || driver.health().fault.is_some());
    assert!(
        matches!(driver.health().fault, Some(Fault::FrozenFeedback { .. })),
        "{:?}",
        driver.health()
    );
}

#[test]
fn the_simulated_arm_offers_the_same_lifecycle() {
    use pact::world::sim_arm::SimArmDriver;
    let mut driver = SimArmDriver::new(0.002);
    assert!(driver.joint_state().is_err(), "no state before connect");
    driver.connect().unwrap();
    assert!(
        driver.stream_joint_targets([0.0; 6], Duration::ZERO).is_err(),
        "no motion before enable"
    );
    driver.enable().unwrap();
    let start = driver.joint_state().unwrap().q_rad;
    let mut target = start;
    target[0] += 0.2;
    target[3] -= 0.1;
    driver.stream_joint_targets(target, Duration::from_millis(200)).unwrap();
    eventually("the simulated arm to reach the target", || {
        let q = driver.joint_state().unwrap().q_rad;
        (0..6).all(|j| (q[j] - target[j]).abs() < 0.01)
    });
    driver.hold().unwrap();
    assert_eq!(driver.health().state, DriverState::Enabled);
    assert!(driver.health().feedback_age_ms.unwrap() < 1000.0);
}
