//! Tasks: what is on the table, how an episode starts, what success is, and what a skilled
//! operator would do. The arm, control and IK are shared (see `env::sim`); a task only adds
//! objects to the scene and reads them back.
//!
//! The paper's five tasks, each with its embedded `configs/<task>.toml`: press and insertion
//! keep the gripper locked closed; pick, pick & place and assembly learn it (the grasp
//! critic). `grasp` holds what the three grasping tasks share, `layout` the seeded
//! randomisation of object poses, `scene` the MJCF composition.

pub mod assembly;
pub mod grasp;
pub mod insertion;
pub mod layout;
pub mod operator;
pub mod pick;
pub mod pick_place;
pub mod press;
pub mod scene;

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel};
use nalgebra::Isometry3;
use rand::rngs::StdRng;

pub use crate::env::TaskName;
use crate::env::{Action, Observation};

/// MJCF text a task adds to `assets/a1x.xml` at its two markers.
#[derive(Debug, Clone, Default)]
pub struct SceneFragments {
    /// Bodies in the world (boards, objects).
    pub world: String,
    /// Bodies rigidly held by the gripper.
    pub payload: String,
}

/// What the task reports after each step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TaskStatus {
    pub success: bool,
    /// Normal force between what the arm holds and the task's objects, summed (N).
    pub contact_force_n: f64,
}

/// A simulated task. Implementations hold the MuJoCo ids they need after `bind`.
pub trait Task: Send {
    fn name(&self) -> TaskName;
    fn horizon_steps(&self) -> usize;
    fn scene(&self) -> SceneFragments;
    /// Looks up the task's bodies, geoms and sites in the compiled model.
    fn bind(&mut self, model: &MjModel) -> Result<(), crate::env::EnvError>;
    /// Randomises the task's objects and returns the TCP pose the episode starts from.
    fn reset(&mut self, data: &mut MjData<Arc<MjModel>>, rng: &mut StdRng) -> Isometry3<f64>;
    /// Names of the task-specific entries at the end of the state vector.
    fn feature_names(&self) -> &'static [&'static str];
    /// The task-specific entries at the end of the state vector (after `forward`).
    fn features(&self, data: &MjData<Arc<MjModel>>) -> Vec<f64>;
    /// Success and contact after a step (or after `reset`), given the gripper's commanded
    /// state. Tasks whose success must hold for several steps count them here, so it is
    /// called once per step, in order.
    fn status(&mut self, data: &MjData<Arc<MjModel>>, gripper_closed: bool) -> TaskStatus;
    /// Whether the policy commands the gripper (HIL-SERL's grasp critic). Tasks that hold
    /// their object for the whole episode, or need no grasp, lock it closed (as the paper's
    /// insertion and press tasks do) and ignore the action's gripper component. One source
    /// of truth, [`TaskName::learned_gripper`], which the learner reads too.
    fn learned_gripper(&self) -> bool {
        self.name().learned_gripper()
    }
    /// What was randomised at the last reset, for the episode log.
    fn reset_summary(&self) -> serde_json::Value;
}

/// The task knowledge of a skilled operator: where to go next from an observation. The
/// scripted operator (teleop::scripted) adds imperfection and decides when to take over.
pub trait TaskExpert: Send {
    /// The clean corrective action (no noise), in [-1, 1] per component.
    fn action(&self, observation: &Observation) -> Action;
    /// Distance to the goal (m); used to notice a stalling policy.
    fn goal_distance_m(&self, observation: &Observation) -> f64;
    /// Whether the task is back on track, so that control can be handed back.
    fn on_track(&self, observation: &Observation) -> bool;
    /// Whether the operator should slow down for fine motion (close to contact).
    fn fine_phase(&self, observation: &Observation) -> bool;
    /// Whether the policy's gripper command is one the operator would not give here (closing
    /// away from the object, opening while carrying it off the goal): a deviation to take
    /// over on. Tasks with a locked gripper never see one.
    fn gripper_deviation(&self, _observation: &Observation, _policy_action: &Action) -> bool {
        false
    }
}

/// An expert's action from the displacement it wants this step: translation (m) and rotation
/// (axis times angle, rad), both in the base frame, each component scaled by the per-step
/// maxima and clamped to [-1, 1], then the gripper command.
pub(crate) fn scaled_action(
    translation_m: &nalgebra::Vector3<f64>,
    rotation_rad: &nalgebra::Vector3<f64>,
    gripper: crate::env::gripper::GripperCommand,
    control: &crate::env::control::ControlConfig,
) -> Action {
    let mut action = [0.0; crate::env::ACTION_DIM];
    for i in 0..3 {
        action[i] = (translation_m[i] / control.max_translation_m_per_step).clamp(-1.0, 1.0);
        action[3 + i] = (rotation_rad[i] / control.max_rotation_rad_per_step).clamp(-1.0, 1.0);
    }
    action[crate::env::ACTION_DIM - 1] = gripper.action_value();
    Action(action)
}

/// A simulated task and its expert, built together from one config.
pub type TaskWithExpert = (Box<dyn Task>, Box<dyn TaskExpert>);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_names_parse_and_print() {
        for task in TaskName::ALL {
            assert_eq!(task.as_str().parse::<TaskName>().unwrap(), task);
        }
        let err = "juggling".parse::<TaskName>().unwrap_err();
        assert!(err.contains("juggling") && err.contains("pick-place"), "{err}");
    }
}
