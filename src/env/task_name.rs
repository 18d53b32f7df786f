//! Which of the paper's five tasks an env runs: the name every layer passes around, and where
//! each task's embedded config is. The tasks themselves are `crate::task`.

use std::fmt;

use serde::{Deserialize, Serialize};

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
    pub const ALL: [TaskName; 5] = [
        TaskName::Press,
        TaskName::Insertion,
        TaskName::Pick,
        TaskName::PickPlace,
        TaskName::Assembly,
    ];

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
            TaskName::Press => {
                ("configs/press.toml (embedded)", include_str!("../../configs/press.toml"))
            }
            TaskName::Insertion => {
                ("configs/insertion.toml (embedded)", include_str!("../../configs/insertion.toml"))
            }
            TaskName::Pick => {
                ("configs/pick.toml (embedded)", include_str!("../../configs/pick.toml"))
            }
            TaskName::PickPlace => (
                "configs/pick-place.toml (embedded)",
                include_str!("../../configs/pick-place.toml"),
            ),
            TaskName::Assembly => {
                ("configs/assembly.toml (embedded)", include_str!("../../configs/assembly.toml"))
            }
        }
    }

    /// The task in one sentence, as a language-conditioned dataset names it (LeRobot's `task`).
    pub fn instruction(self) -> &'static str {
        match self {
            TaskName::Press => "Press the toaster's lever fully down.",
            TaskName::Insertion => "Insert the square peg into the hole in the board.",
            TaskName::Pick => "Grasp the banana on the plate and lift it.",
            TaskName::PickPlace => "Pick up the eggplant and place it on the plate.",
            TaskName::Assembly => {
                "Lift the red component off the third peg and seat it on the middle peg."
            }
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
