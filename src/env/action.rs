//! The env's action and the agent's: the continuous actor outputs the 6-D end-effector twist,
//! and the gripper is handled apart (locked closed for insertion and press, the grasp critic's
//! greedy command for the learned-gripper tasks), as in the paper's hybrid setting.

use super::gripper::GripperCommand;
use super::{ACTION_DIM, Action};

/// The actor network's output size: the TCP twist.
pub const AGENT_ACTION_DIM: usize = 6;

/// Agent action (twist) and gripper command to env action.
pub fn env_action(agent: &[f32], gripper: GripperCommand) -> Action {
    let mut a = [0.0; ACTION_DIM];
    for (out, v) in a.iter_mut().zip(agent) {
        *out = *v as f64;
    }
    a[ACTION_DIM - 1] = gripper.action_value();
    Action(a)
}

/// Env action to agent action (drops the gripper).
pub fn agent_action(env: &[f64]) -> Vec<f32> {
    env[..AGENT_ACTION_DIM].iter().map(|v| *v as f32).collect()
}
