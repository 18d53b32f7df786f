//! The gripper command: the last action component, read as one of three discrete commands.
//!
//! One sign convention, everywhere (env, operator, grasp critic, SpaceMouse): **-1 closes,
//! +1 opens, 0 keeps** the gripper as it is. The env holds the gripper's commanded state
//! (open or closed) and a command only changes it; a "close" while closed does nothing. The
//! grasp critic's discrete actions are the same three commands by index, `index = command + 1`:
//! 0 close, 1 stay, 2 open (HIL-SERL's convention).

use serde::{Deserialize, Serialize};

/// Action values below this close the gripper, above its negation open it.
const COMMAND_THRESHOLD: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    Close,
    Stay,
    Open,
}

impl GripperCommand {
    /// Discrete actions of the grasp critic.
    pub const COUNT: usize = 3;
    pub const ALL: [GripperCommand; 3] =
        [GripperCommand::Close, GripperCommand::Stay, GripperCommand::Open];

    /// The command an action's gripper component asks for: below -0.5 close, above 0.5 open,
    /// otherwise stay (so a continuous or noisy value still means one thing).
    pub fn from_action(value: f64) -> Self {
        if value < -COMMAND_THRESHOLD {
            GripperCommand::Close
        } else if value > COMMAND_THRESHOLD {
            GripperCommand::Open
        } else {
            GripperCommand::Stay
        }
    }

    /// The action value that carries this command: -1, 0 or +1.
    pub fn action_value(self) -> f64 {
        match self {
            GripperCommand::Close => -1.0,
            GripperCommand::Stay => 0.0,
            GripperCommand::Open => 1.0,
        }
    }

    /// The grasp critic's index: 0 close, 1 stay, 2 open.
    pub fn index(self) -> usize {
        match self {
            GripperCommand::Close => 0,
            GripperCommand::Stay => 1,
            GripperCommand::Open => 2,
        }
    }

    pub fn from_index(index: usize) -> Option<Self> {
        Self::ALL.get(index).copied()
    }

    /// The gripper's commanded state (true = closed) after this command from `closed`.
    pub fn apply(self, closed: bool) -> bool {
        match self {
            GripperCommand::Close => true,
            GripperCommand::Open => false,
            GripperCommand::Stay => closed,
        }
    }

    /// Whether this command changes the state `closed` (close while open, open while closed):
    /// the steps HIL-SERL's grasp penalty falls on.
    pub fn toggles(self, closed: bool) -> bool {
        self.apply(closed) != closed
    }

    /// The command that takes the gripper from `closed` to `want_closed`: close, open, or stay
    /// when it is there already.
    pub fn towards(closed: bool, want_closed: bool) -> Self {
        match (closed, want_closed) {
            (false, true) => GripperCommand::Close,
            (true, false) => GripperCommand::Open,
            _ => GripperCommand::Stay,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_map_to_indices_and_back() {
        for (value, index, command) in [
            (-1.0, 0, GripperCommand::Close),
            (0.0, 1, GripperCommand::Stay),
            (1.0, 2, GripperCommand::Open),
        ] {
            assert_eq!(GripperCommand::from_action(value), command);
            assert_eq!(command.index(), index);
            assert_eq!(GripperCommand::from_index(index), Some(command));
            assert_eq!(command.action_value(), value);
            // index = command + 1, HIL-SERL's convention.
            assert_eq!(index as f64, value + 1.0);
        }
        assert_eq!(GripperCommand::from_index(3), None);
        assert_eq!(GripperCommand::from_action(-0.6), GripperCommand::Close);
        assert_eq!(GripperCommand::from_action(0.49), GripperCommand::Stay);
        assert_eq!(GripperCommand::from_action(0.51), GripperCommand::Open);
    }

    #[test]
    fn only_a_change_of_state_toggles() {
        assert!(GripperCommand::Close.toggles(false));
        assert!(!GripperCommand::Close.toggles(true));
        assert!(GripperCommand::Open.toggles(true));
        assert!(!GripperCommand::Open.toggles(false));
        assert!(!GripperCommand::Stay.toggles(true) && !GripperCommand::Stay.toggles(false));
        assert_eq!(GripperCommand::towards(false, true), GripperCommand::Close);
        assert_eq!(GripperCommand::towards(true, true), GripperCommand::Stay);
        assert_eq!(GripperCommand::towards(true, false), GripperCommand::Open);
    }
}
