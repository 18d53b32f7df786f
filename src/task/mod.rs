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
pub mod pick;
pub mod pick_place;
pub mod press;
pub mod scene;

use std::fmt;
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel};
use nalgebra::Isometry3;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::env::{Action, Observation};

/// The paper's tasks (appendix, "Task Description").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskName {
    Press,
    Insertion,
    Pick,
    PickPlace,
    Assembly,
}

impl TaskName {
    pub const ALL: [TaskName; 5] =
        [TaskName::Press, TaskName::Insertion, TaskName::Pick, TaskName::PickPlace, TaskName::Assembly];

    pub fn as_str(self) -> &'static str {
        match self {
            TaskName::Press => "press",
            TaskName::Insertion => "insertion",
            TaskName::Pick => "pick",
            TaskName::PickPlace => "pick-place",
            TaskName::Assembly => "assembly",
        }
    }

    /// The name of the task's own table in a config (`[pick_place]` for pick-place).
    pub fn config_table(self) -> &'static str {
        match self {
            TaskName::PickPlace => "pick_place",
            other => other.as_str(),
        }
    }

    /// The embedded `configs/<task>.toml`: (its name, its text).
    pub fn embedded_config(self) -> (&'static str, &'static str) {
        match self {
            TaskName::Press => ("configs/press.toml (embedded)", include_str!("../../configs/press.toml")),
            TaskName::Insertion => ("configs/insertion.toml (embedded)", include_str!("../../configs/insertion.toml")),
            TaskName::Pick => ("configs/pick.toml (embedded)", include_str!("../../configs/pick.toml")),
            TaskName::PickPlace => ("configs/pick-place.toml (embedded)", include_str!("../../configs/pick-place.toml")),
            TaskName::Assembly => ("configs/assembly.toml (embedded)", include_str!("../../configs/assembly.toml")),
        }
    }

    /// The task in one sentence, as a language-conditioned dataset names it (LeRobot's `task`).
    pub fn instruction(self) -> &'static str {
        match self {
            TaskName::Press => "Press the toaster's lever fully down.",
            TaskName::Insertion => "Insert the square peg into the hole in the board.",
            TaskName::Pick => "Grasp the banana on the plate and lift it.",
            TaskName::PickPlace => "Pick up the eggplant and place it on the plate.",
            TaskName::Assembly => "Lift the red component off the third peg and seat it on the middle peg.",
        }
    }

    /// Whether the task learns the gripper (HIL-SERL's grasp critic) or keeps it locked.
    pub fn learned_gripper(self) -> bool {
        matches!(self, TaskName::Pick | TaskName::PickPlace | TaskName::Assembly)
    }
}

impl fmt::Display for TaskName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for TaskName {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|task| task.as_str() == s).ok_or_else(|| {
            let names: Vec<_> = Self::ALL.iter().map(|t| t.as_str()).collect();
            format!("unknown task `{s}`; the tasks are: {}", names.join(", "))
        })
    }
}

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
    control: &crate::config::ControlConfig,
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

/// Builds the simulated task and its expert from the config.
pub fn build(config: &crate::config::Config) -> Result<TaskWithExpert, crate::env::EnvError> {
    let (operator, control) = (&config.operator, &config.control);
    let grasp_expert = |strategy| Box::new(grasp::GraspExpert::new(strategy, operator, control));
    Ok(match config.task {
        TaskName::Press => (Box::new(press::Press::new(config.press.clone())), Box::new(press::PressExpert::new(&config.press, operator, control))),
        TaskName::Insertion => (
            Box::new(insertion::Insertion::new(config.insertion.clone())),
            Box::new(insertion::InsertionExpert::new(&config.insertion, operator, control)),
        ),
        TaskName::Pick => (Box::new(pick::Pick::new(config.pick.clone())), grasp_expert(pick::Pick::strategy())),
        TaskName::PickPlace => (Box::new(pick_place::PickPlace::new(config.pick_place.clone())), grasp_expert(pick_place::PickPlace::strategy())),
        TaskName::Assembly => (Box::new(assembly::Assembly::new(config.assembly.clone())), grasp_expert(assembly::Assembly::strategy(&config.assembly))),
    })
}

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
