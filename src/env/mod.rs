//! The environment interface shared by the simulation and the real arm.
//!
//! Invariants every `Env` keeps:
//! - the action is [`ACTION_DIM`] numbers in [-1, 1]: a TCP twist in the base frame
//!   (translation x, y, z, then rotation x, y, z, each scaled by the control config's
//!   per-step maxima) and a gripper command (-1 close, 0 stay, +1 open; see [`gripper`]);
//! - a non-finite action is an error, never executed; out-of-range components are clamped;
//! - the TCP target is clipped to the workspace and joint targets to the limits before they
//!   reach the arm, and the step reports that it clipped;
//! - the state vector layout is [`Observation::state_vector`], documented there.

pub mod action;
pub mod bodies;
pub mod control;
pub mod gripper;
mod task_name;

pub use task_name::TaskName;

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraName, Frame};
use crate::robot::arm::ARM_DOF;

/// Action components: 3 translation, 3 rotation, 1 gripper.
pub const ACTION_DIM: usize = 7;
/// Names of the action components, in order (each in [-1, 1], scaled by the control config's
/// per-step maxima; see the module docs).
pub const ACTION_NAMES: [&str; ACTION_DIM] = [
    "tcp_dx_in_base",
    "tcp_dy_in_base",
    "tcp_dz_in_base",
    "tcp_drx_in_base",
    "tcp_dry_in_base",
    "tcp_drz_in_base",
    "gripper",
];
/// Length of the proprioceptive vector q_t fed to the progress model (Eq. 2).
pub const PROPRIO_DIM: usize = 7;
/// Entries of the state vector before the task's own features.
pub const ROBOT_STATE_DIM: usize = 3 + 4 + 3 + 3 + 1 + ARM_DOF;

/// Names of the robot part of the state vector, in order.
pub const ROBOT_STATE_NAMES: [&str; ROBOT_STATE_DIM] = [
    "tcp_x_in_base_m",
    "tcp_y_in_base_m",
    "tcp_z_in_base_m",
    "tcp_quat_w",
    "tcp_quat_x",
    "tcp_quat_y",
    "tcp_quat_z",
    "tcp_vx_in_base_m_per_s",
    "tcp_vy_in_base_m_per_s",
    "tcp_vz_in_base_m_per_s",
    "tcp_wx_in_base_rad_per_s",
    "tcp_wy_in_base_rad_per_s",
    "tcp_wz_in_base_rad_per_s",
    "gripper_width_m",
    "joint1_rad",
    "joint2_rad",
    "joint3_rad",
    "joint4_rad",
    "joint5_rad",
    "joint6_rad",
];

/// One action: see the module docs for the layout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Action(pub [f64; ACTION_DIM]);

impl Action {
    pub const ZERO: Action = Action([0.0; ACTION_DIM]);

    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.0[0], self.0[1], self.0[2])
    }

    pub fn rotation(&self) -> Vector3<f64> {
        Vector3::new(self.0[3], self.0[4], self.0[5])
    }

    pub fn gripper(&self) -> f64 {
        self.0[6]
    }

    /// Clamps every component into [-1, 1]; a non-finite component is an error naming it.
    pub fn validated(&self) -> Result<Action, EnvError> {
        let mut out = *self;
        for (index, value) in out.0.iter_mut().enumerate() {
            if !value.is_finite() {
                return Err(EnvError::NonFiniteAction { index, value: *value });
            }
            *value = value.clamp(-1.0, 1.0);
        }
        Ok(out)
    }
}

/// The TCP target an action asks for from `current`: the twist scaled per step, translation and
/// rotation both in the base frame. Shared by the simulation and the real arm.
pub fn twist_target(
    current: &Isometry3<f64>,
    action: &Action,
    control: &crate::env::control::ControlConfig,
) -> Isometry3<f64> {
    let translation = action.translation() * control.max_translation_m_per_step;
    let rotation = nalgebra::UnitQuaternion::from_scaled_axis(
        action.rotation() * control.max_rotation_rad_per_step,
    );
    Isometry3::from_parts(
        nalgebra::Translation3::from(current.translation.vector + translation),
        rotation * current.rotation,
    )
}

/// What the robot and task sensors report at one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub tcp_in_base: Isometry3<f64>,
    /// Linear (m/s) then angular (rad/s) velocity of the TCP, base frame.
    pub tcp_velocity_in_base: [f64; 6],
    pub gripper_width_m: f64,
    /// The gripper's commanded state (true = closed): what the last command left it at.
    pub gripper_closed: bool,
    pub joint_positions_rad: [f64; ARM_DOF],
    /// Task-specific entries, named by the env spec.
    pub task_features: Vec<f64>,
    /// Contact normal force on the held object (N). A diagnostic and an operator cue, not part
    /// of the state vector (the real A1X has no force sensor).
    pub contact_force_n: f64,
    /// What the attached cameras saw at this step ([`Env::attach_cameras`]), in the order
    /// attached; empty when none are. Shared, so cloning an observation copies no pixels.
    pub frames: Frames,
    /// In pixel mode, the frozen encoder's features of `frames`
    /// ([`crate::vision::observation::PixelEnv`]): they take the task features' place in the
    /// state vector, so the learned models see only images and proprioception. `None` in state
    /// mode.
    pub image_features: Option<std::sync::Arc<[f32]>>,
}

#[cfg(test)]
impl Observation {
    /// An observation of nothing in particular, for tests of devices that ignore it.
    pub(crate) fn at_rest() -> Self {
        Self {
            tcp_in_base: nalgebra::Isometry3::identity(),
            tcp_velocity_in_base: [0.0; 6],
            gripper_width_m: 0.0,
            gripper_closed: true,
            joint_positions_rad: [0.0; 6],
            task_features: Vec::new(),
            contact_force_n: 0.0,
            frames: Default::default(),
            image_features: None,
        }
    }
}

/// One control step's camera frames.
pub type Frames = std::sync::Arc<[(CameraName, Frame)]>;

impl Observation {
    /// The policy's state vector: [`ROBOT_STATE_NAMES`] then the task features, or in pixel
    /// mode the image features instead (never both: the task's geometry is privileged).
    /// The quaternion is (w, x, y, z) with w >= 0, so equal rotations give equal vectors.
    pub fn state_vector(&self) -> Vec<f32> {
        let p = self.tcp_in_base.translation.vector;
        let q = self.tcp_in_base.rotation.quaternion();
        let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
        let mut robot = Vec::with_capacity(ROBOT_STATE_DIM);
        robot.extend([p.x, p.y, p.z, sign * q.w, sign * q.i, sign * q.j, sign * q.k]);
        robot.extend(self.tcp_velocity_in_base);
        robot.push(self.gripper_width_m);
        robot.extend(self.joint_positions_rad);
        let robot = robot.into_iter().map(|v| v as f32);
        match &self.image_features {
            Some(images) => robot.chain(images.iter().copied()).collect(),
            None => robot.chain(self.task_features.iter().map(|&v| v as f32)).collect(),
        }
    }

    /// q_t of Eq. 2: the six joint positions and the gripper width.
    pub fn proprio(&self) -> [f32; PROPRIO_DIM] {
        let mut q = [0.0; PROPRIO_DIM];
        for (out, value) in
            q.iter_mut().zip(self.joint_positions_rad.iter().chain([&self.gripper_width_m]))
        {
            *out = *value as f32;
        }
        q
    }
}

/// What one step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    pub observation: Observation,
    /// Sparse: 1.0 on the step that succeeds, else 0.0.
    pub reward: f64,
    /// The episode ended by success.
    pub terminated: bool,
    /// The episode ended by reaching the horizon.
    pub truncated: bool,
    pub success: bool,
    /// Whether the TCP target was clipped to the workspace this step.
    pub workspace_clipped: bool,
    /// Whether IK joint targets were clipped to the joint limits this step.
    pub joint_clipped: bool,
    /// Where a learned classifier judges success: what the env's own judge (the task's rule in
    /// simulation, the success key on the arm) said, logged beside the classifier's.
    pub rule_success: Option<bool>,
}

impl StepOutcome {
    /// The outcome of step `step_index` (counted from 1) under the sparse reward: 1 on success,
    /// which terminates; otherwise 0, truncated at the horizon.
    pub fn sparse(
        observation: Observation,
        success: bool,
        step_index: usize,
        horizon_steps: usize,
        workspace_clipped: bool,
        joint_clipped: bool,
    ) -> Self {
        Self {
            observation,
            reward: if success { 1.0 } else { 0.0 },
            terminated: success,
            truncated: !success && step_index >= horizon_steps,
            success,
            workspace_clipped,
            joint_clipped,
            rule_success: None,
        }
    }

    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Shapes and names an agent needs to know.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvSpec {
    pub task: TaskName,
    pub state_names: Vec<String>,
    pub action_dim: usize,
    pub proprio_dim: usize,
    pub control_hz: f64,
    pub horizon_steps: usize,
}

impl EnvSpec {
    pub fn state_dim(&self) -> usize {
        self.state_names.len()
    }
}

/// Errors an env reports. Every one names what went wrong.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("cannot build the simulation: {0}")]
    Model(String),
    #[error("action component {index} is {value}: actions must be finite")]
    NonFiniteAction { index: usize, value: f64 },
    #[error(
        "the simulation became unstable at step {step} (non-finite state); the episode cannot continue"
    )]
    Unstable { step: usize },
    #[error("step called before reset")]
    NotReset,
    #[error("arm driver: {0}")]
    Driver(String),
    /// The operator's device (SpaceMouse, gamepad, keyboard) could not be opened.
    #[error("intervention device ({device}): {detail}")]
    InterventionDevice { device: &'static str, detail: String },
    #[error(
        "task `{0}` on the arm is seen by its cameras only (the arm measures its own joints, not \
         the task's objects): run it with --obs pixels; insertion alone may train from state, its \
         board placed at a known pose"
    )]
    NoMeasuredState(TaskName),
    #[error("camera: {0}")]
    Camera(crate::camera::CameraError),
    #[error("reward classifier: {0}")]
    Classifier(String),
    #[error(
        "interrupted (Ctrl-C) while the env waited for the operator; the arm holds where it is"
    )]
    Interrupted,
    #[error(
        "this env has no cameras to attach (the simulation renders them with the `render` feature)"
    )]
    NoCameras,
    #[error("pixel observations: {0}")]
    Encoder(String),
}

/// By hand, not `#[from]`: that would also make the camera's error this one's `source`, and the
/// command line, which prints an error with its chain of sources, would say it twice.
impl From<crate::camera::CameraError> for EnvError {
    fn from(error: crate::camera::CameraError) -> Self {
        Self::Camera(error)
    }
}

/// An environment: the simulated arm or the real one.
pub trait Env {
    fn spec(&self) -> &EnvSpec;
    /// What a person must do before the episode `reset` just started may run, where someone
    /// must: the arm's envs, whose objects no simulator places, say which objects go where.
    /// A person's session waits for them to confirm it; a scripted operator stands in and
    /// confirms at once (the emulated arm's world has arranged them).
    fn arrangement(&self) -> Option<String> {
        None
    }
    /// Starts an episode; the same seed gives the same start.
    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError>;
    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError>;
    /// What was randomised at the last reset (object poses), for logs.
    fn reset_summary(&self) -> serde_json::Value;
    /// What the safety layer in front of the arm has changed so far, if the env has one.
    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        None
    }
    /// From the next reset on, every observation carries a `size_px` x `size_px` frame of each
    /// of `cameras`.
    fn attach_cameras(&mut self, _cameras: &[CameraName], _size_px: u32) -> Result<(), EnvError> {
        Err(EnvError::NoCameras)
    }
    /// The bodies and shapes a 3D viewer draws ([`bodies`]); `None` where the env cannot say.
    fn body_shapes(&self) -> Option<std::sync::Arc<bodies::BodyShapes>> {
        None
    }
    /// Every body's pose in the world frame as of the last reset or step, in
    /// [`body_shapes`](Env::body_shapes)' order; `None` where the env cannot say.
    fn body_poses_in_world(&self) -> Option<bodies::BodyPoses> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn non_finite_actions_are_rejected_and_others_clamped() {
        let mut a = Action([0.5, -2.0, 3.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(a.validated().unwrap().0, [0.5, -1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        a.0[4] = f64::NAN;
        let err = a.validated().unwrap_err().to_string();
        assert!(err.contains("component 4"), "{err}");
    }

    #[test]
    fn state_vector_layout_and_quaternion_sign() {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let flipped = UnitQuaternion::new_unchecked(-rotation.into_inner());
        let observation = |rotation| Observation {
            tcp_in_base: Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), rotation),
            tcp_velocity_in_base: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            gripper_width_m: 0.04,
            gripper_closed: true,
            joint_positions_rad: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
            task_features: vec![7.0, 8.0],
            contact_force_n: 9.0,
            frames: Frames::default(),
            image_features: None,
        };
        let a = observation(rotation).state_vector();
        assert_eq!(a.len(), ROBOT_STATE_DIM + 2);
        assert_eq!(&a[0..3], &[0.1, 0.2, 0.3]);
        assert!(a[3] > 0.0);
        assert_eq!(a, observation(flipped).state_vector());
        assert_eq!(a[13], 0.04);
        assert_eq!(&a[20..], &[7.0, 8.0]);
        assert_eq!(observation(rotation).proprio(), [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.04]);
        // Pixel mode: the image features replace the task features, which then reach nothing.
        let pixels = |task_features: Vec<f64>| Observation {
            task_features,
            image_features: Some(vec![0.5f32, -0.5, 0.25].into()),
            ..observation(rotation)
        };
        let p = pixels(vec![7.0, 8.0]).state_vector();
        assert_eq!(p.len(), ROBOT_STATE_DIM + 3);
        assert_eq!(&p[..ROBOT_STATE_DIM], &a[..ROBOT_STATE_DIM]);
        assert_eq!(&p[ROBOT_STATE_DIM..], &[0.5, -0.5, 0.25]);
        assert_eq!(
            p,
            pixels(vec![-70.0, 80.0, 1.0]).state_vector(),
            "another task state, the same vector"
        );
    }
}
