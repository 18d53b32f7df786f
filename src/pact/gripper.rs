//! The gripper's counterpart of PACT's preference pairs, an extension beyond the paper
//! (`extensions.gripper_preference_weight`; `rl::extensions` says why): the paper's pairs are on
//! the continuous action only. At an operator step whose gripper command had another effect
//! than the policy's proposal, the commands with the policy's effect are dispreferred, and a
//! margin loss makes the grasp critic rank the operator's command above them.

use burn::tensor::Tensor;

use crate::env::gripper::GripperCommand;

/// The gripper counterpart of the preference pairs (our extension; the paper's pairs are on
/// the continuous action only). At an operator step where the policy proposed a gripper
/// command with a different *effect* (the state the gripper ends in), the commands with the
/// policy's effect are dispreferred to the operator's. Returns them as a bit mask over the
/// grasp critic's indices (bit i = index i), 0 where the two agree.
///
/// The mask names every command with the other effect, not just the one the policy chose:
/// while closed, "close" and "stay" both keep it closed, and the grasp critic is not to be
/// pushed apart on two commands that do the same thing.
pub fn dispreferred_gripper_commands(
    closed: bool,
    operator: GripperCommand,
    policy: GripperCommand,
) -> u8 {
    let wanted = operator.apply(closed);
    if policy.apply(closed) == wanted {
        return 0;
    }
    GripperCommand::ALL
        .iter()
        .filter(|c| c.apply(closed) != wanted)
        .fold(0, |mask, c| mask | 1 << c.index())
}

/// The grasp critic's large-margin preference loss (DQfD's margin, on the dispreferred
/// commands only) over the rows that carry a preference:
/// `L = sum_i max(0, max_{a in D_i} Q(s_i, a) + margin - Q(s_i, a_h,i)) / rows`, where `D_i` is
/// row i's dispreferred set and `a_h,i` the operator's command. `q` [n, 3] is tracked;
/// `operator_one_hot` [n, 3] one-hot of a_h; `dispreferred` [n, 3] 1 on D_i (rows with an empty
/// D_i contribute 0); `rows` the number of rows with a non-empty D_i. Returns [1].
pub fn gripper_margin_loss(
    q: Tensor<2>,
    operator_one_hot: Tensor<2>,
    dispreferred: Tensor<2>,
    margin: f64,
    rows: usize,
) -> Tensor<1> {
    // Commands outside D_i are pushed far below every Q, so the max picks from D_i alone and
    // a row with an empty D_i clamps to 0.
    const OUTSIDE: f64 = 1e6;
    let q_operator = (q.clone() * operator_one_hot).sum_dim(1);
    let outside = (dispreferred.clone().neg() + 1.0) * OUTSIDE;
    let q_dispreferred = (q - outside).max_dim(1);
    let hinge = (q_dispreferred + margin - q_operator).clamp_min(0.0);
    hinge.sum().reshape([1]) / rows.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn dispreferred_commands_are_those_with_the_other_effect() {
        use GripperCommand::{Close, Open, Stay};
        // Open gripper, operator closes, policy stays: stay and open leave it open (bits 1, 2).
        assert_eq!(dispreferred_gripper_commands(false, Close, Stay), 0b110);
        // ... policy opens (no change while open): the same set.
        assert_eq!(dispreferred_gripper_commands(false, Close, Open), 0b110);
        // Policy closes too: no preference.
        assert_eq!(dispreferred_gripper_commands(false, Close, Close), 0);
        // Closed, operator keeps it closed, policy opens: only open (bit 2).
        assert_eq!(dispreferred_gripper_commands(true, Stay, Open), 0b100);
        // Closed, operator keeps it, policy "closes" (no change): agreement.
        assert_eq!(dispreferred_gripper_commands(true, Stay, Close), 0);
        // Closed, operator opens, policy stays: close and stay (bits 0, 1).
        assert_eq!(dispreferred_gripper_commands(true, Open, Stay), 0b011);
        // Open, operator keeps it open, policy closes: only close.
        assert_eq!(dispreferred_gripper_commands(false, Stay, Close), 0b001);
    }

    /// By hand, margin 0.1, three rows:
    /// row 0: Q = (0.40, 0.45, 0.10), operator close (0), D = {stay, open}: max 0.45;
    ///        0.45 + 0.1 - 0.40 = 0.15;
    /// row 1: Q = (0.20, 0.30, 0.90), operator open (2), D = {close, stay}: 0.30 + 0.1 - 0.90 < 0
    ///        -> 0 (already preferred by more than the margin);
    /// row 2: no preference (D empty) -> 0, and not counted.
    /// Loss = (0.15 + 0) / 2 = 0.075.
    #[test]
    fn gripper_margin_loss_by_hand() {
        let d = Device::flex();
        let t = |v: [f32; 9]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [3, 3]), &d);
        let q = t([0.40, 0.45, 0.10, 0.20, 0.30, 0.90, 5.0, -5.0, 0.0]);
        let operator = t([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]);
        let dispreferred = t([0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let value = gripper_margin_loss(q, operator, dispreferred, 0.1, 2)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()[0];
        assert!((value - 0.075).abs() < 1e-6, "{value}");
    }
}
