//! Recorded steps as replay transitions: the state, the agent's part of the executed action,
//! and what the grasp critic learns from (its action, whether the step toggled the gripper,
//! and the commands an operator's step preferred its own to).

use crate::env::ACTION_DIM;
use crate::env::action::agent_action;
use crate::env::gripper::GripperCommand;
use crate::pact::gripper::dispreferred_gripper_commands;
use crate::recording::StepRecord;
use crate::rl::replay::Transition;

/// The grasp critic's action for a recorded step: the executed command, except that an
/// operator's step that left the gripper as it was counts as "stay" (a person holding the
/// close button, or the scripted operator, changes nothing by it).
pub fn grasp_action(step: &StepRecord) -> GripperCommand {
    let command = GripperCommand::from_action(step.executed_action[ACTION_DIM - 1]);
    let operator_step = step.intervention || step.policy_action.is_none();
    if operator_step && !step.gripper_toggled { GripperCommand::Stay } else { command }
}

/// A recorded step as a replay transition.
pub fn transition(step: &StepRecord) -> Transition {
    Transition {
        state: step.state.clone(),
        action: agent_action(&step.executed_action),
        reward: step.reward as f32,
        next_state: step.next_state.clone(),
        terminal: step.terminated,
        episode: step.episode,
        step: step.step,
        intervention: step.intervention,
        policy_action: step.policy_action.as_deref().map(agent_action),
        grasp_action: grasp_action(step).index() as u8,
        gripper_toggled: step.gripper_toggled,
        dispreferred_grasp_actions: dispreferred_grasp_actions(step),
    }
}

/// The gripper commands an operator step prefers its own to (bit mask over the grasp critic's
/// indices; see [`dispreferred_gripper_commands`]): 0 on the policy's own steps, in
/// demonstrations (no policy ran) and where the policy's proposal had the operator's effect.
pub fn dispreferred_grasp_actions(step: &StepRecord) -> u8 {
    match (&step.policy_action, step.intervention) {
        (Some(policy), true) => dispreferred_gripper_commands(
            step.gripper_closed,
            grasp_action(step),
            GripperCommand::from_action(policy[ACTION_DIM - 1]),
        ),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An open gripper at step `t`: the policy proposed `policy`, the operator (if `intervening`)
    /// executed `executed`.
    fn step(
        intervening: bool,
        policy: Option<GripperCommand>,
        executed: GripperCommand,
        closed: bool,
    ) -> StepRecord {
        let action = |g: GripperCommand| {
            let mut a = vec![0.1; ACTION_DIM];
            a[ACTION_DIM - 1] = g.action_value();
            a
        };
        StepRecord {
            policy_action: policy.map(action),
            executed_action: action(executed),
            intervention: intervening,
            gripper_toggled: executed.toggles(closed),
            gripper_closed: closed,
            ..StepRecord::still(3, 7, vec![0.0; 4])
        }
    }

    #[test]
    fn operator_steps_that_disagree_with_the_policy_carry_a_gripper_preference() {
        use GripperCommand::{Close, Open, Stay};
        // At the grasp point the operator closes while the policy would stay open.
        let t = transition(&step(true, Some(Stay), Close, false));
        assert_eq!((t.grasp_action, t.dispreferred_grasp_actions), (0, 0b110));
        // In transit the operator keeps it closed (its "close" changes nothing, so it is
        // "stay"), the policy would let go.
        let t = transition(&step(true, Some(Open), Close, true));
        assert_eq!((t.grasp_action, t.dispreferred_grasp_actions), (1, 0b100));
        // The policy's own step, a demonstration, and agreement: no preference.
        assert_eq!(transition(&step(false, Some(Open), Open, true)).dispreferred_grasp_actions, 0);
        assert_eq!(transition(&step(true, None, Close, false)).dispreferred_grasp_actions, 0);
        assert_eq!(
            transition(&step(true, Some(Close), Close, false)).dispreferred_grasp_actions,
            0
        );
    }
}
