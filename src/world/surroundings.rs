//! What the arm's env knows of its task beyond the arm: where an episode starts, what can be
//! measured of the objects, and whether the task's own success rule can be read. The real
//! arm measures little (its joints; insertion's board only because a person places it at a
//! known pose), so its learned models see the cameras; the emulated arm's world measures
//! everything, and hands the task's state to the scripted operator and the rule only.
//!
//! - [`MeasuredBoard`]: insertion with the board at `insertion.board_center_in_base_m`, zero
//!   yaw: the peg tip's offset from the hole follows from the arm's kinematics, so the task's
//!   state is measured (the one real-arm task that may train from state).
//! - [`Unmeasured`]: any task on the real arm, seen by cameras only: its start poses are drawn
//!   from the task's own start range (the simulated task's reset, objects ignored), and
//!   nothing of the objects is known.
//! - `emulated::EmulatedWorld`: the emulated arm's MuJoCo world, which follows that arm.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::camera::{Camera, CameraName};
use crate::config::Config;
use crate::env::bodies::{BodyPoses, BodyShapes};
use crate::env::{EnvError, TaskName};
use crate::robot::arm::{self, ARM_DOF};
use crate::robot::workspace::{tool_axis, tool_down_pose, tool_yaw_rad, wrap_quarter_turn};
use crate::task::insertion::InsertionConfig;
use crate::world::sim::SimEnv;

/// What a person arranges for an episode of `task` on the arm, once the arm holds at its
/// start pose.
pub fn arrangement(task: TaskName) -> &'static str {
    match task {
        TaskName::Press => "the toaster in reach, its lever up",
        TaskName::Insertion => "the board at its marked place, the peg in the gripper",
        TaskName::Pick => "the banana and the other food on the plate, the gripper empty",
        TaskName::PickPlace => "the eggplant beside the plate, the gripper empty",
        TaskName::Assembly => "the ring on the third peg, the gripper empty",
    }
}

/// What is known of the task at one look.
#[derive(Debug, Clone, Default)]
pub struct TaskView {
    /// The task's features, in the layout of its `feature_names` (empty: not measured).
    pub features: Vec<f64>,
    /// The task's success rule, where it can be read (none on the real arm: a person or a
    /// classifier says).
    pub rule_success: Option<bool>,
    /// Normal force between what the arm holds and the task's objects, N (0: not measured).
    pub contact_force_n: f64,
    /// Every body's pose, in the order of [`Surroundings::body_shapes`], where known.
    pub body_poses_in_world: Option<BodyPoses>,
}

/// The arm's surroundings, as its env sees them.
pub trait Surroundings {
    /// The TCP pose the episode of `seed` starts from (within the task's start range) and
    /// what was drawn, for the episode log.
    fn start_pose(&mut self, seed: u64) -> Result<(Isometry3<f64>, serde_json::Value), EnvError>;
    /// The arm has reached its start pose (joints `q_rad`, gripper in its state): the
    /// objects are arranged for the episode.
    fn arranged(&mut self, q_rad: &[f64; ARM_DOF], gripper_closed: bool) -> Result<(), EnvError>;
    /// What is known with the arm measured at `q_rad`, `elapsed_s` after the last look.
    fn look(&mut self, q_rad: &[f64; ARM_DOF], elapsed_s: f64) -> Result<TaskView, EnvError>;
    /// A camera of these surroundings, rendering at `size_px` square, where they render their
    /// own (the emulated world); none: the camera is a device (`vision.devices`).
    fn camera(&self, _name: CameraName, _size_px: u32) -> Option<Box<dyn Camera + Send>> {
        None
    }
    /// The bodies [`TaskView::body_poses_in_world`] places, where known.
    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        None
    }
}

/// Insertion's board at a known pose, the peg in the gripper: the task's state from the arm's
/// kinematics.
pub struct MeasuredBoard {
    insertion: InsertionConfig,
}

impl MeasuredBoard {
    pub fn new(insertion: &InsertionConfig) -> Self {
        Self { insertion: insertion.clone() }
    }

    fn hole_top_in_base(&self) -> Vector3<f64> {
        let [x, y] = self.insertion.board_center_in_base_m;
        Vector3::new(x, y, self.insertion.board_thickness_m)
    }

    /// The peg tip's offset from the hole's top centre (base frame = hole frame: zero yaw)
    /// and the tool's yaw error, as the simulated insertion's features.
    pub fn features(&self, q_rad: &[f64; ARM_DOF]) -> Vec<f64> {
        let tcp = arm::tcp_in_base(q_rad);
        let tip =
            tcp.translation.vector + tool_axis(&tcp.rotation) * self.insertion.peg_tip_beyond_tcp_m;
        let d = tip - self.hole_top_in_base();
        vec![d.x, d.y, d.z, wrap_quarter_turn(tool_yaw_rad(&tcp.rotation))]
    }
}

impl Surroundings for MeasuredBoard {
    /// As in simulation: the peg tip above the board within the start ranges, tool down, a
    /// random yaw.
    fn start_pose(&mut self, seed: u64) -> Result<(Isometry3<f64>, serde_json::Value), EnvError> {
        let c = &self.insertion;
        let mut rng = StdRng::seed_from_u64(seed);
        let [cx, cy] = c.board_center_in_base_m;
        let tip = Vector3::new(
            cx + rng.random_range(-c.start_xy_range_m[0]..=c.start_xy_range_m[0]),
            cy + rng.random_range(-c.start_xy_range_m[1]..=c.start_xy_range_m[1]),
            c.board_thickness_m
                + rng.random_range(c.start_tip_height_m[0]..=c.start_tip_height_m[1]),
        );
        let yaw = rng.random_range(-c.start_yaw_range_rad..=c.start_yaw_range_rad);
        let start = tool_down_pose(tip + Vector3::new(0.0, 0.0, c.peg_tip_beyond_tcp_m), yaw);
        let drawn = serde_json::json!({
            "tip_start_in_base_m": [tip.x, tip.y, tip.z],
            "tool_start_yaw_rad": yaw,
        });
        Ok((start, drawn))
    }

    fn arranged(&mut self, _q: &[f64; ARM_DOF], _closed: bool) -> Result<(), EnvError> {
        Ok(())
    }

    fn look(&mut self, q_rad: &[f64; ARM_DOF], _elapsed_s: f64) -> Result<TaskView, EnvError> {
        let features = self.features(q_rad);
        let tip_in_hole = Vector3::new(features[0], features[1], features[2]);
        Ok(TaskView {
            rule_success: Some(crate::task::insertion::inserted(&tip_in_hole, &self.insertion)),
            features,
            ..TaskView::default()
        })
    }
}

/// A task on the real arm seen only by cameras: start poses from the task's start range,
/// nothing measured of the objects.
pub struct Unmeasured {
    /// The simulated task, used only to draw start poses (its objects are not the arm's).
    starts: SimEnv,
}

impl Unmeasured {
    pub fn new(config: &Config) -> Result<Self, EnvError> {
        Ok(Self { starts: SimEnv::new(config)? })
    }
}

impl Surroundings for Unmeasured {
    fn start_pose(&mut self, seed: u64) -> Result<(Isometry3<f64>, serde_json::Value), EnvError> {
        let start = self.starts.arrange(seed);
        let t = start.translation.vector;
        let drawn = serde_json::json!({
            "tcp_start_in_base_m": [t.x, t.y, t.z],
            "tool_start_yaw_rad": tool_yaw_rad(&start.rotation),
        });
        Ok((start, drawn))
    }

    fn arranged(&mut self, _q: &[f64; ARM_DOF], _closed: bool) -> Result<(), EnvError> {
        Ok(())
    }

    fn look(&mut self, _q_rad: &[f64; ARM_DOF], _elapsed_s: f64) -> Result<TaskView, EnvError> {
        Ok(TaskView::default())
    }
}

/// Measured features over another surroundings' start poses, objects, rule and cameras: the
/// emulated arm's world on a task that trains from measured state (insertion), whose models
/// must see what the real arm would measure, not the world's own state.
pub struct MeasuredIn<S> {
    pub board: MeasuredBoard,
    pub world: S,
}

impl<S: Surroundings> Surroundings for MeasuredIn<S> {
    fn start_pose(&mut self, seed: u64) -> Result<(Isometry3<f64>, serde_json::Value), EnvError> {
        self.world.start_pose(seed)
    }
    fn arranged(&mut self, q_rad: &[f64; ARM_DOF], closed: bool) -> Result<(), EnvError> {
        self.world.arranged(q_rad, closed)
    }
    fn look(&mut self, q_rad: &[f64; ARM_DOF], elapsed_s: f64) -> Result<TaskView, EnvError> {
        let seen = self.world.look(q_rad, elapsed_s)?;
        Ok(TaskView { features: self.board.features(q_rad), ..seen })
    }
    fn camera(&self, name: CameraName, size_px: u32) -> Option<Box<dyn Camera + Send>> {
        self.world.camera(name, size_px)
    }
    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        self.world.body_shapes()
    }
}
