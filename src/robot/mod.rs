//! The Galaxea A1X: its kinematics as numbers (`arm`), the pure IK maths (`ik`), the tool
//! frame and workspace box (`workspace`), the safety layer every command passes (`safety`),
//! and the driver over its CAN frames (`driver`). Nothing here knows of tasks or learning.

pub mod arm;
pub mod driver;
pub mod ik;
pub mod safety;
pub mod workspace;

use serde::{Deserialize, Serialize};

/// Which arm a run drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Robot {
    /// The MuJoCo model of the A1X.
    Sim,
    /// The A1X driver over its CAN frames, against the in-process emulated arm.
    A1xEmulated,
    /// The real A1X on `a1x.interface` (SocketCAN; builds with `--features socketcan`), a
    /// person with a SpaceMouse intervening, success marked with the Enter key.
    A1x,
}

impl Robot {
    pub const ALL: [Robot; 3] = [Robot::Sim, Robot::A1xEmulated, Robot::A1x];

    /// The robot a name (as [`Robot::name`] writes it) stands for.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|robot| robot.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            Robot::Sim => "sim",
            Robot::A1xEmulated => "a1x-emulated",
            Robot::A1x => "a1x",
        }
    }
}
