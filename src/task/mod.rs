//! Tasks: what is on the table, how an episode starts, what success is, and what a skilled
//! operator would do. The arm, control and IK are shared (see `env::sim`); a task only adds
//! objects to the scene and reads them back.
//!
//! The paper's five tasks are named here; a task that has no simulation yet is refused with a
//! clear error rather than silently swapped for another.

pub mod insertion;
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

    /// The embedded `configs/<task>.toml`, where the task has a simulation.
    pub fn embedded_config(self) -> Option<(&'static str, &'static str)> {
        match self {
            TaskName::Insertion => Some(("configs/insertion.toml (embedded)", include_str!("../../configs/insertion.toml"))),
            _ => None,
        }
    }

    /// Tasks that can be run in simulation today.
    pub fn simulated() -> impl Iterator<Item = TaskName> {
        Self::ALL.into_iter().filter(|task| task.embedded_config().is_some())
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

/// A paper task asked for that has no simulation yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("task `{0}` is one of the paper's tasks but has no simulation yet; simulated tasks: {list}", list = simulated_list())]
pub struct NotSimulated(pub TaskName);

fn simulated_list() -> String {
    TaskName::simulated().map(TaskName::as_str).collect::<Vec<_>>().join(", ")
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
    fn status(&self, data: &MjData<Arc<MjModel>>) -> TaskStatus;
    /// The gripper command actually applied, given the one requested (tasks that hold their
    /// object for the whole episode lock it closed, as the paper's insertion task does).
    fn gripper_command(&self, requested: f64) -> f64;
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
}

/// A simulated task and its expert, built together from one config.
pub type TaskWithExpert = (Box<dyn Task>, Box<dyn TaskExpert>);

/// Builds the simulated task and its expert from the config.
pub fn build(config: &crate::config::Config) -> Result<TaskWithExpert, crate::env::EnvError> {
    match config.task {
        TaskName::Insertion => Ok((
            Box::new(insertion::Insertion::new(config.insertion.clone())),
            Box::new(insertion::InsertionExpert::new(&config.insertion, &config.operator, &config.control)),
        )),
        other => Err(NotSimulated(other).into()),
    }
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
        assert_eq!(TaskName::simulated().collect::<Vec<_>>(), vec![TaskName::Insertion]);
    }
}
