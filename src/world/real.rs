//! `RealArmEnv`: the [`Env`] of a physical (or emulated) arm behind an [`ArmDriver`], with the
//! simulation's observation and action layout, so policies, the operator and the learner do
//! not know which one they drive.
//!
//! A step: the 7-D action becomes a TCP target exactly as in simulation (twist scaled per
//! step, base frame), clipped to the workspace, solved by DLS IK on the arm's own kinematic
//! model (`arm::tcp_in_base`, numeric Jacobian) from the measured joints, passed through the
//! [`SafetyLayer`], and handed to the driver to reach over one control period (its streaming
//! thread interpolates at `a1x.stream_hz`); then the env waits out the period and observes.
//!
//! What the env knows of the task beyond the arm comes from its [`Surroundings`]: where an
//! episode starts, the task's features where they are measured (insertion's board at a known
//! pose; everything in the emulated arm's world), the task's own success rule where it can be
//! read, and cameras where the surroundings render their own. Success comes from the
//! [`SuccessSource`]: the operator's success key on the real arm (HIL-SERL's practice), or
//! the surroundings' rule.
//!
//! The gripper: on tasks with a learned gripper each step's command goes to the arm's gripper
//! frame; the others hold it closed. The arm's feedback does not report the gripper, so the
//! observation's gripper state is the commanded one.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;

use crate::camera::{Camera, CameraDevices, CameraName, Frame, convert};
use crate::config::Config;
use crate::env::bodies::{self, BodyPoses, BodyShapes};
use crate::env::control::ControlConfig;
use crate::env::gripper::GripperCommand;
use crate::env::{Action, Env, EnvError, EnvSpec, Frames, Observation, StepOutcome};
use crate::robot::arm::{self, ARM_DOF, FINGER_TRAVEL_M};
use crate::robot::driver::{ArmDriver, DriverError};
use crate::robot::ik;
use crate::robot::safety::SafetyLayer;
use crate::robot::workspace::Workspace;
use crate::world::surroundings::{Surroundings, TaskView};

/// Where an episode's success comes from.
#[derive(Debug, Clone)]
pub enum SuccessSource {
    /// A key or button the operator presses (set true; the env clears it at reset).
    Operator(Arc<AtomicBool>),
    /// The task's own rule, as the env's surroundings read it (the emulated arm's world, or
    /// insertion's measured board).
    Rule,
}

/// What the operator types on the real arm (one line each, then Enter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyCommand {
    /// An empty line: the episode has succeeded.
    Success,
    /// `e` or `stop`: e-stop, every later command holds the arm where it is.
    EStop,
    /// `r` or `resume`: release the e-stop.
    Resume,
}

impl KeyCommand {
    pub fn parse(line: &str) -> Option<Self> {
        match line.trim().to_ascii_lowercase().as_str() {
            "" => Some(KeyCommand::Success),
            "e" | "stop" => Some(KeyCommand::EStop),
            "r" | "resume" => Some(KeyCommand::Resume),
            _ => None,
        }
    }
}

/// The real arm's success flag for this process: the Enter key raises it, the env reads and
/// clears it at each step (a device's success button reaches the episode through the
/// person's session instead).
pub fn operator_success() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicBool::new(false))).clone()
}

/// The real arm's command queue for this process: the Enter key's success reaches a person's
/// session through it (the session on the real arm takes its commands from here), so Enter
/// also confirms that the objects are arranged after a reset.
pub fn operator_commands() -> crate::teleop::Commands {
    static QUEUE: std::sync::OnceLock<crate::teleop::Commands> = std::sync::OnceLock::new();
    QUEUE.get_or_init(crate::teleop::Commands::default).clone()
}

/// Reads the operator's keys from standard input on a named thread: Enter marks success (the
/// key HIL-SERL's users asked for; a learned reward classifier can replace it at
/// [`SuccessSource`]), `e` + Enter is the e-stop, `r` + Enter releases it.
pub fn spawn_operator_keys(success: Arc<AtomicBool>, estop: Arc<AtomicBool>) {
    std::thread::Builder::new()
        .name("pact-operator-keys".into())
        .spawn(move || {
            let mut line = String::new();
            while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
                match KeyCommand::parse(&line) {
                    Some(KeyCommand::Success) => {
                        success.store(true, Ordering::SeqCst);
                        operator_commands().push(crate::teleop::Command::Success);
                    }
                    Some(KeyCommand::EStop) => {
                        estop.store(true, Ordering::SeqCst);
                        tracing::error!("E-STOP: the arm holds; type r + Enter to resume");
                    }
                    Some(KeyCommand::Resume) => {
                        estop.store(false, Ordering::SeqCst);
                        tracing::warn!("e-stop released");
                    }
                    None => tracing::warn!(
                        "unknown key command {:?}: Enter = success, e = e-stop, r = resume",
                        line.trim()
                    ),
                }
                line.clear();
            }
        })
        .expect("spawn the operator-keys thread");
    tracing::info!("keys: Enter = the episode succeeded, e + Enter = e-stop, r + Enter = resume");
}

/// How long an opened gripper is given to let go before the arm moves away.
const GRIPPER_RELEASE: Duration = Duration::from_millis(500);

/// Where a reset move's IK starts.
#[derive(Debug, Clone, Copy)]
enum IkSeed {
    /// The tool-down pose, as the simulation's reset: from wherever the arm stands the nearest
    /// solution may be a flipped wrist whose joint path leaves the workspace.
    ToolDown,
    /// The measured joints: a short move from where the arm is.
    Measured,
}

/// IK iterations per step (from the measured joints, close to the answer).
const IK_ITERATIONS: usize = 30;
/// IK iterations for a start pose (from the tool-down pose, as the simulation's reset).
const RESET_IK_ITERATIONS: usize = 300;
/// Joint error (rad) under which the reset move counts as arrived.
const ARRIVED_RAD: f64 = 2e-3;
/// Legs a reset may take (each up to the safety layer's joint step): ample for any start pose.
const MAX_RESET_LEGS: usize = 20;

/// The arm's links and their shapes, compiled from the arm's MJCF the first time a recording
/// asks (`None`, with a warning, if that fails: recordings then carry no 3D scene).
static ARM_LINK_SHAPES: std::sync::LazyLock<Option<Arc<BodyShapes>>> =
    std::sync::LazyLock::new(|| {
        BodyShapes::arm_links(crate::task::scene::ARM_MJCF)
            .map(Arc::new)
            .map_err(|e| tracing::warn!("the arm's shapes for recordings: {e}"))
            .ok()
    });

pub struct RealArmEnv {
    driver: Box<dyn ArmDriver>,
    safety: SafetyLayer,
    workspace: Workspace,
    joint_limit_margin_rad: f64,
    control: ControlConfig,
    spec: EnvSpec,
    surroundings: Box<dyn Surroundings>,
    /// What the surroundings showed at the last observation.
    last_view: TaskView,
    learned_gripper: bool,
    success: SuccessSource,
    reset_duration: Duration,
    reset_attempts: u32,
    reset_lift_m: f64,
    step_index: Option<usize>,
    next_tick: Instant,
    last_tcp: Option<(Instant, Isometry3<f64>)>,
    /// The joints of the last observation, for the links' poses.
    last_q_rad: Option<[f64; ARM_DOF]>,
    /// The gripper's commanded state (true = closed): tasks with a learned gripper start open,
    /// the others closed on their payload.
    gripper_closed: bool,
    last_reset: serde_json::Value,
    /// Ctrl-C: ends a reset that waits for the operator (the arm holding).
    stop: Arc<AtomicBool>,
    /// Where `attach_cameras` opens the views.
    camera_devices: CameraDevices,
    /// The views captured at every observation, and the square size their frames are made.
    cameras: Vec<Box<dyn Camera + Send>>,
    frame_size_px: u32,
}

impl RealArmEnv {
    /// Wraps a connected driver: enables it (streaming the current position first).
    pub fn new(
        mut driver: Box<dyn ArmDriver>,
        config: &Config,
        spec: EnvSpec,
        success: SuccessSource,
        surroundings: Box<dyn Surroundings>,
    ) -> Result<Self, DriverError> {
        driver.enable()?;
        Ok(Self {
            driver,
            safety: SafetyLayer::new(config.safety.clone(), config.workspace.clone()),
            workspace: Workspace::from(&config.workspace),
            joint_limit_margin_rad: config.workspace.joint_limit_margin_rad,
            control: config.control.clone(),
            learned_gripper: spec.task.learned_gripper(),
            spec,
            surroundings,
            last_view: TaskView::default(),
            success,
            reset_duration: Duration::from_secs_f64(config.a1x.reset_duration_s),
            reset_attempts: config.a1x.reset_attempts,
            reset_lift_m: config.a1x.reset_lift_m,
            step_index: None,
            next_tick: Instant::now(),
            last_tcp: None,
            last_q_rad: None,
            gripper_closed: true,
            last_reset: serde_json::Value::Null,
            stop: Arc::new(AtomicBool::new(false)),
            camera_devices: config.vision.devices.clone(),
            cameras: Vec::new(),
            frame_size_px: config.vision.image_size_px,
        })
    }

    /// Views already open (a test's synthetic cameras, or devices opened elsewhere): every
    /// observation from the next reset on carries their frames at `size_px`.
    pub fn with_cameras(mut self, cameras: Vec<Box<dyn Camera + Send>>, size_px: u32) -> Self {
        self.cameras = cameras;
        self.frame_size_px = size_px;
        self
    }

    /// One frame of every attached view, centre-cropped and resized to the frame size.
    fn capture_frames(&mut self) -> Result<Frames, EnvError> {
        let size = self.frame_size_px;
        let frames: Vec<(CameraName, Frame)> = self
            .cameras
            .iter_mut()
            .map(|camera| {
                camera.capture().map(|frame| (camera.name(), convert::prepare(&frame, size)))
            })
            .collect::<Result<_, _>>()
            .map_err(EnvError::Camera)?;
        Ok(frames.into())
    }

    /// The flag that ends a reset waiting for the operator (the process's Ctrl-C flag, for
    /// the real arm).
    pub fn with_stop(mut self, stop: Arc<AtomicBool>) -> Self {
        self.stop = stop;
        self
    }

    /// The safety layer's e-stop input.
    pub fn estop(&self) -> Arc<AtomicBool> {
        self.safety.estop()
    }

    fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.control.control_hz)
    }

    fn ik(
        &self,
        seed: [f64; ARM_DOF],
        target: &Isometry3<f64>,
        iterations: usize,
    ) -> ([f64; ARM_DOF], bool) {
        let margin = self.joint_limit_margin_rad;
        ik::solve(
            &arm::tcp_in_base,
            &|q| arm::clamp_to_limits(q, margin),
            seed,
            target,
            iterations,
            self.control.ik_tolerance_m,
            self.control.ik_damping,
        )
    }

    fn observe(&mut self) -> Result<Observation, EnvError> {
        let state = self.driver.joint_state().map_err(driver_error)?;
        let tcp = arm::tcp_in_base(&state.q_rad);
        let now = Instant::now();
        let elapsed_s = self.last_tcp.map_or(0.0, |(at, _)| (now - at).as_secs_f64());
        let velocity = match self.last_tcp {
            Some((_, before)) if elapsed_s > 0.0 => {
                let v = (tcp.translation.vector - before.translation.vector) / elapsed_s;
                let w = (tcp.rotation * before.rotation.inverse()).scaled_axis() / elapsed_s;
                [v.x, v.y, v.z, w.x, w.y, w.z]
            }
            _ => [0.0; 6],
        };
        self.last_tcp = Some((now, tcp));
        self.last_q_rad = Some(state.q_rad);
        // The surroundings first: an emulated world moves on to now before its cameras see it.
        self.last_view = self.surroundings.look(&state.q_rad, elapsed_s)?;
        Ok(Observation {
            tcp_in_base: tcp,
            tcp_velocity_in_base: velocity,
            gripper_width_m: if self.gripper_closed { 0.0 } else { 2.0 * FINGER_TRAVEL_M },
            gripper_closed: self.gripper_closed,
            joint_positions_rad: state.q_rad,
            task_features: self.last_view.features.clone(),
            contact_force_n: self.last_view.contact_force_n,
            frames: self.capture_frames()?,
            image_features: None,
        })
    }

    /// Moves to `start` in legs, each passed through the safety layer over one
    /// `reset_duration` and waited out until the arm is there. Errs with the reason when a leg
    /// is not reached in time, the driver faults, or the safety layer lets the arm move no
    /// further (e-stop, limits) before the start.
    fn move_to(&mut self, start: &Isometry3<f64>, ik_seed: IkSeed) -> Result<(), String> {
        let mut measured = self.driver.joint_state().map_err(|e| e.to_string())?.q_rad;
        let seed = match ik_seed {
            IkSeed::ToolDown => arm::TOOL_DOWN_POSE_RAD,
            IkSeed::Measured => measured,
        };
        let (q_start, _) = self.ik(seed, start, RESET_IK_ITERATIONS);
        let leg_s = self.reset_duration.as_secs_f64();
        let max_gap = |a: &[f64; ARM_DOF], b: &[f64; ARM_DOF]| {
            (0..ARM_DOF).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
        };
        for _ in 0..MAX_RESET_LEGS {
            if max_gap(&measured, &q_start) < ARRIVED_RAD {
                return Ok(());
            }
            let q_leg = self.safety.filter(&measured, &q_start, leg_s);
            if max_gap(&q_leg, &measured) < ARRIVED_RAD / 2.0 {
                return Err(format!(
                    "the safety layer holds the arm {:.3} rad from the start pose (e-stop or a limit)",
                    max_gap(&measured, &q_start)
                ));
            }
            self.driver
                .stream_joint_targets(q_leg, self.reset_duration)
                .map_err(|e| e.to_string())?;
            let deadline = Instant::now() + self.reset_duration * 3 + Duration::from_secs(1);
            loop {
                if let Some(fault) = self.driver.health().fault {
                    return Err(format!("the driver faulted on the way: {fault}"));
                }
                measured = self.driver.joint_state().map_err(|e| e.to_string())?.q_rad;
                if max_gap(&measured, &q_leg) < ARRIVED_RAD {
                    break;
                }
                if Instant::now() > deadline {
                    return Err(format!(
                        "a leg was not reached within {:.1} s ({:.4} rad off)",
                        (self.reset_duration * 3).as_secs_f64() + 1.0,
                        max_gap(&measured, &q_leg)
                    ));
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        Err(format!("the start pose was not reached in {MAX_RESET_LEGS} legs"))
    }

    /// The scripted part of a reset, before the move to the start pose: a learned gripper opens
    /// where it is (letting go of what it holds: pick's banana drops back onto the plate), then
    /// the tool rises `reset_lift_m` straight up, clipped to the workspace.
    fn leave_task(&mut self) -> Result<(), String> {
        if self.learned_gripper {
            self.gripper_closed = false;
            self.command_gripper().map_err(|e| e.to_string())?;
            std::thread::sleep(GRIPPER_RELEASE);
        }
        if self.reset_lift_m > 0.0 {
            let q = self.driver.joint_state().map_err(|e| e.to_string())?.q_rad;
            let mut above = arm::tcp_in_base(&q);
            above.translation.vector.z += self.reset_lift_m;
            let (above, _) = self.workspace.clip(&above);
            self.move_to(&above, IkSeed::Measured)?;
        }
        Ok(())
    }

    /// Between reset attempts: holds, and clears a driver fault once fresh feedback is back
    /// (waiting up to one reset leg and a second for it).
    fn recover_driver(&mut self) {
        if self.driver.health().fault.is_none() {
            let _ = self.driver.hold();
            return;
        }
        let deadline = Instant::now() + self.reset_duration + Duration::from_secs(1);
        loop {
            match self.driver.reset() {
                Ok(()) => return,
                Err(e) if Instant::now() > deadline => {
                    tracing::warn!("the driver's fault did not clear: {e}");
                    return;
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    fn succeeded(&self) -> bool {
        match &self.success {
            SuccessSource::Operator(flag) => flag.load(Ordering::SeqCst),
            SuccessSource::Rule => self.last_view.rule_success.unwrap_or(false),
        }
    }

    /// Sends the gripper's commanded state to the arm.
    fn command_gripper(&mut self) -> Result<(), EnvError> {
        self.driver.gripper(if self.gripper_closed { -1.0 } else { 1.0 }).map_err(driver_error)
    }
}

fn driver_error(e: DriverError) -> EnvError {
    EnvError::Driver(e.to_string())
}

impl Env for RealArmEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn arrangement(&self) -> Option<String> {
        Some(format!(
            "the arm holds at its start pose: arrange {}",
            crate::world::surroundings::arrangement(self.spec.task)
        ))
    }

    /// The surroundings' bodies where they place them (the emulated world's), else the links
    /// forward kinematics places (the task's objects are not measured).
    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        self.surroundings.body_shapes().or_else(|| ARM_LINK_SHAPES.clone())
    }

    fn body_poses_in_world(&self) -> Option<BodyPoses> {
        if self.surroundings.body_shapes().is_some() {
            return self.last_view.body_poses_in_world.clone();
        }
        self.last_q_rad.as_ref().map(bodies::arm_link_poses)
    }

    /// Moves to a start pose the surroundings draw from the seed (the task's start range),
    /// the gripper open for a learned gripper and closed otherwise, waits until the arm is
    /// there, and then has the objects arranged.
    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        if self.last_q_rad.is_some()
            && let Err(why) = self.leave_task()
        {
            tracing::warn!("reset: leaving the task's objects: {why}; going to the start pose");
        }
        let (start, drawn) = self.surroundings.start_pose(seed)?;
        let (start, _) = self.workspace.clip(&start);
        self.last_reset = drawn;
        self.gripper_closed = !self.learned_gripper;
        self.command_gripper()?;
        if let SuccessSource::Operator(flag) = &self.success {
            flag.store(false, Ordering::SeqCst);
        }
        let mut attempts = 0;
        loop {
            attempts += 1;
            match self.move_to(&start, IkSeed::ToolDown) {
                Ok(()) => break,
                Err(why) if attempts < self.reset_attempts => {
                    tracing::warn!(
                        "reset, attempt {attempts} of {}: {why}; recovering and trying again",
                        self.reset_attempts
                    );
                    self.recover_driver();
                }
                Err(why) => {
                    let _ = self.driver.hold();
                    match &self.success {
                        // A person is there: the arm holds until they have looked at it.
                        SuccessSource::Operator(flag) => {
                            tracing::error!(
                                "reset failed {attempts} times (last: {why}). The arm holds where it is. Check it (clear the \
                                 workspace, release the e-stop), then press Enter to try again."
                            );
                            flag.store(false, Ordering::SeqCst);
                            while !flag.swap(false, Ordering::SeqCst) {
                                if self.stop.load(Ordering::SeqCst) {
                                    tracing::warn!(
                                        "interrupted while waiting for the operator; the arm holds where it is"
                                    );
                                    return Err(EnvError::Interrupted);
                                }
                                std::thread::sleep(Duration::from_millis(50));
                            }
                            self.recover_driver();
                            attempts = 0;
                        }
                        SuccessSource::Rule => {
                            return Err(EnvError::Driver(format!(
                                "the arm did not reach the start pose in {attempts} attempts (last: {why})"
                            )));
                        }
                    }
                }
            }
        }
        if let Some(summary) = self.last_reset.as_object_mut() {
            summary.insert("reset_attempts".into(), attempts.into());
        }
        let at = self.driver.joint_state().map_err(driver_error)?.q_rad;
        self.surroundings.arranged(&at, self.gripper_closed)?;
        self.step_index = Some(0);
        self.last_tcp = None;
        self.next_tick = Instant::now() + self.period();
        self.observe()
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        let step_index = self.step_index.ok_or(EnvError::NotReset)?;
        let action = action.validated()?;
        let measured = self.driver.joint_state().map_err(driver_error)?.q_rad;
        let target = crate::env::twist_target(&arm::tcp_in_base(&measured), &action, &self.control);
        let (target, clipped) = self.workspace.clip(&target);
        let (q_target, joint_clipped) = self.ik(measured, &target, IK_ITERATIONS);
        let q_safe = self.safety.filter(&measured, &q_target, self.period().as_secs_f64());
        self.driver.stream_joint_targets(q_safe, self.period()).map_err(driver_error)?;
        if self.learned_gripper {
            self.gripper_closed =
                GripperCommand::from_action(action.gripper()).apply(self.gripper_closed);
            self.command_gripper()?;
        }
        let now = Instant::now();
        if self.next_tick > now {
            std::thread::sleep(self.next_tick - now);
        }
        self.next_tick += self.period();
        let observation = self.observe()?;
        let success = self.succeeded();
        let step_index = step_index + 1;
        self.step_index = Some(step_index);
        Ok(StepOutcome::sparse(
            observation,
            success,
            step_index,
            self.spec.horizon_steps,
            clipped.any(),
            joint_clipped,
        ))
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.last_reset.clone()
    }

    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        Some(self.safety.counts())
    }

    /// Opens each view unless it is attached already: the surroundings' own camera where they
    /// render one (the emulated world), else its device (`vision.devices`); a device that
    /// cannot be opened is an error naming the camera and its path.
    fn attach_cameras(&mut self, cameras: &[CameraName], size_px: u32) -> Result<(), EnvError> {
        // The new devices first, so a failure leaves the attached views as they were.
        let mut opened: Vec<Box<dyn Camera + Send>> = Vec::new();
        for &name in cameras.iter().filter(|&&name| !self.cameras.iter().any(|c| c.name() == name))
        {
            match self.surroundings.camera(name, size_px) {
                Some(camera) => opened.push(camera),
                None => opened.push(self.camera_devices.open(name)?),
            }
        }
        let mut pool: Vec<Box<dyn Camera + Send>> = self.cameras.drain(..).chain(opened).collect();
        for &name in cameras {
            let index =
                pool.iter().position(|c| c.name() == name).expect("attached or opened above");
            self.cameras.push(pool.remove(index));
        }
        self.frame_size_px = size_px;
        Ok(())
    }
}

impl Drop for RealArmEnv {
    fn drop(&mut self) {
        // Leave the arm holding where it is (never released: it has no brakes).
        let _ = self.driver.hold();
    }
}

#[cfg(test)]
mod tests {
    use super::KeyCommand;

    #[test]
    fn key_commands() {
        assert_eq!(KeyCommand::parse("\n"), Some(KeyCommand::Success));
        assert_eq!(KeyCommand::parse(" E \n"), Some(KeyCommand::EStop));
        assert_eq!(KeyCommand::parse("stop"), Some(KeyCommand::EStop));
        assert_eq!(KeyCommand::parse("r\n"), Some(KeyCommand::Resume));
        assert_eq!(KeyCommand::parse("x"), None);
    }
}
