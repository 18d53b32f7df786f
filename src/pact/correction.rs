//! Preference-aware counterfactual correction (paper Eq. 6-8) as pure tensor functions.
//!
//! At an intervention point the operator's action should be worth more than the policy's. The
//! target critic's violation of that preference,
//! `A_cf = sg[max(Q_tgt(s_th, a_pi) - Q_tgt(s_th, a_h), 0)]` (clipped-min target critic),
//! is taken off the Bellman targets of the segment [t_a, t_r] before t_h, weighted by
//! omega(t): `y_corr = y - omega(t) A_cf` inside the segment, `y` elsewhere (omega = 0).

use burn::tensor::Tensor;

/// A_cf per preference pair, [n, 1], from the target critic's values of the policy's and the
/// operator's action at s_th. The inputs are constants (inner device): stop-gradient.
pub fn counterfactual_advantage(q_policy: Tensor<2>, q_human: Tensor<2>) -> Tensor<2> {
    (q_policy - q_human).clamp_min(0.0)
}

/// `y - omega * A_cf`, row by row; rows outside every segment carry omega = 0 and keep y.
pub fn corrected_target(target: Tensor<2>, omega: Tensor<2>, advantage: Tensor<2>) -> Tensor<2> {
    target - omega * advantage
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn column(values: &[f32]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(values.to_vec(), [values.len(), 1]), &Device::flex())
    }

    fn values(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn advantage_is_the_positive_part_of_the_preference_violation() {
        // Q(a_pi) - Q(a_h): 0.9 - 0.5 = 0.4 (violation); 0.3 - 0.7 = -0.4 -> 0; equal -> 0.
        let a = counterfactual_advantage(column(&[0.9, 0.3, 0.2]), column(&[0.5, 0.7, 0.2]));
        let a = values(a);
        assert!((a[0] - 0.4).abs() < 1e-6);
        assert_eq!(&a[1..], &[0.0, 0.0]);
    }

    #[test]
    fn corrected_targets_inside_and_outside_segments() {
        // Row 0 outside (omega 0): y stays 0.8. Row 1 at t_r (omega 1), A = 0.4: 0.9 - 0.4 =
        // 0.5. Row 2 at t_a with beta 3 (omega = e^-3 = 0.049787), A = 0.4: 0.7 - 0.019915 =
        // 0.680085. Row 3 inside but A = 0 (no violation): unchanged 0.6.
        let omega = column(&[0.0, 1.0, 0.049_787_07, 0.5]);
        let advantage = column(&[0.4, 0.4, 0.4, 0.0]);
        let y = values(corrected_target(column(&[0.8, 0.9, 0.7, 0.6]), omega, advantage));
        for (got, want) in y.iter().zip([0.8, 0.5, 0.680_085, 0.6]) {
            assert!((got - want).abs() < 1e-6, "{y:?}");
        }
    }
}
