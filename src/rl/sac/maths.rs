//! The SAC equations as pure tensor functions, each tested against hand-computed numbers.

use burn::tensor::Tensor;

/// ln(2 pi) / 2
const HALF_LOG_TWO_PI: f64 = 0.918_938_533_204_672_7;

/// Numerically stable softplus(x) = ln(1 + e^x) = max(x, 0) + ln(1 + e^-|x|).
pub fn softplus(x: Tensor<2>) -> Tensor<2> {
    x.clone().clamp_min(0.0) + (x.abs().neg().exp() + 1.0).log()
}

/// A tanh-squashed Gaussian sample and its log-probability.
///
/// `u = mu + sigma * eps`, `a = tanh(u)`, and
/// `log pi(a|s) = sum_i [ log N(u_i; mu_i, sigma_i) - log(1 - tanh(u_i)^2) ]`, with the
/// change-of-variables term in the stable form `log(1 - tanh(u)^2) = 2 (ln 2 - u - softplus(-2u))`.
/// Returns (a [batch, dim], log pi [batch, 1]).
pub fn squashed_gaussian_sample(
    mean: Tensor<2>,
    log_std: Tensor<2>,
    noise: Tensor<2>,
) -> (Tensor<2>, Tensor<2>) {
    let u = mean + log_std.clone().exp() * noise.clone();
    let gaussian = noise.powf_scalar(2.0) * (-0.5) - log_std - HALF_LOG_TWO_PI;
    let log_det = (softplus(u.clone() * (-2.0)) + u.clone() - std::f64::consts::LN_2) * 2.0;
    let log_prob = (gaussian + log_det).sum_dim(1);
    (crate::nn::tanh(u), log_prob)
}

/// The soft Bellman target with the clipped (minimum) target critic:
/// `y = r + gamma (1 - done) (min_i Q'_i(s', a') - alpha log pi(a'|s'))`, where `done` is 1 only
/// at true termination (a horizon cut still bootstraps). All inputs [batch, 1]; alpha [1].
pub fn bellman_target(
    reward: Tensor<2>,
    terminal: Tensor<2>,
    next_min_q: Tensor<2>,
    next_log_prob: Tensor<2>,
    alpha: Tensor<1>,
    gamma: f64,
    backup_entropy: bool,
) -> Tensor<2> {
    let soft_value =
        if backup_entropy { next_min_q - next_log_prob * alpha.unsqueeze() } else { next_min_q };
    reward + (terminal.neg() + 1.0) * soft_value * gamma
}

/// Polyak averaging of one parameter: `target <- tau * online + (1 - tau) * target`.
pub fn polyak<const D: usize>(target: Tensor<D>, online: Tensor<D>, tau: f64) -> Tensor<D> {
    online * tau + target * (1.0 - tau)
}

/// Temperature loss `alpha * mean(-log pi - target_entropy)`, with log pi held constant: it
/// lowers alpha when the policy's entropy is above target and raises it when below.
pub fn temperature_loss(alpha: Tensor<1>, log_prob: Tensor<2>, target_entropy: f64) -> Tensor<1> {
    let entropy_gap = (log_prob.detach().neg() - target_entropy).mean();
    alpha * entropy_gap
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn device() -> Device {
        Device::flex()
    }

    fn t2(rows: &[&[f32]]) -> Tensor<2> {
        let cols = rows[0].len();
        let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        Tensor::from_data(TensorData::new(flat, [rows.len(), cols]), &device())
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn close(a: &[f32], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((*x as f64 - y).abs() < tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn squashed_gaussian_log_prob_matches_hand_computation() {
        // mu = 0, log_std = 0, eps = 0.5: u = 0.5, a = tanh(0.5) = 0.462117157.
        // log N(0.5; 0, 1) = -0.125 - 0.918938533 = -1.043938533
        // log(1 - tanh(0.5)^2) = log(0.786447733) = -0.240229
        // log pi = -1.043938533 + 0.240229 = -0.803709
        // Second dim: mu = 1, log_std = ln 0.5, eps = -2: u = 0, a = 0,
        // log N = -2 - ln 0.5 - 0.918938533 = -2.225791353, log(1 - 0) = 0.
        let (a, log_prob) = squashed_gaussian_sample(
            t2(&[&[0.0, 1.0]]),
            t2(&[&[0.0, 0.5f32.ln()]]),
            t2(&[&[0.5, -2.0]]),
        );
        close(&values(a), &[0.462_117_157, 0.0], 1e-6);
        close(&values(log_prob), &[-0.803_709 - 2.225_791_353], 1e-5);
    }

    #[test]
    fn log_prob_correction_stays_finite_far_in_the_tails() {
        let (a, log_prob) = squashed_gaussian_sample(t2(&[&[30.0]]), t2(&[&[0.0]]), t2(&[&[0.0]]));
        assert_eq!(values(a), vec![1.0]);
        // log(1 - tanh(30)^2) = 2 (ln 2 - 30 - softplus(-60)) = 2 (0.693147 - 30) = -58.613706
        close(&values(log_prob), &[-0.918_938_533 + 58.613_706], 1e-3);
    }

    #[test]
    fn bellman_target_uses_the_clipped_min_and_stops_at_termination() {
        // y = r + gamma (1 - d) (min Q' - alpha log pi')
        // row 1: 0 + 0.98 * (5 - 0.1 * -2) = 0.98 * 5.2 = 5.096
        // row 2: terminal: y = r = 1
        let alpha = Tensor::<1>::from_floats([0.1], &device());
        let y = bellman_target(
            t2(&[&[0.0], &[1.0]]),
            t2(&[&[0.0], &[1.0]]),
            t2(&[&[5.0], &[7.0]]),
            t2(&[&[-2.0], &[-2.0]]),
            alpha.clone(),
            0.98,
            true,
        );
        close(&values(y), &[5.096, 1.0], 1e-5);
        let y = bellman_target(
            t2(&[&[0.5]]),
            t2(&[&[0.0]]),
            t2(&[&[5.0]]),
            t2(&[&[-2.0]]),
            alpha,
            0.98,
            false,
        );
        close(&values(y), &[0.5 + 0.98 * 5.0], 1e-5);
    }

    #[test]
    fn polyak_moves_the_target_by_tau() {
        let target = Tensor::<1>::from_floats([1.0, -2.0], &device());
        let online = Tensor::<1>::from_floats([3.0, 2.0], &device());
        // 0.005 * 3 + 0.995 * 1 = 1.01; 0.005 * 2 + 0.995 * -2 = -1.98
        close(&values(polyak(target, online, 0.005)), &[1.01, -1.98], 1e-6);
    }

    #[test]
    fn temperature_loss_matches_hand_computation_and_sign() {
        // alpha = 0.5, log pi = [-1, -3] -> entropy 2; target -3 -> gap 5 -> loss 2.5
        let alpha = Tensor::<1>::from_floats([0.5], &device());
        let loss = temperature_loss(alpha, t2(&[&[-1.0], &[-3.0]]), -3.0);
        close(&values(loss), &[2.5], 1e-6);
    }

    #[test]
    fn softplus_is_stable_both_ways() {
        close(
            &values(softplus(t2(&[&[0.0, 100.0, -100.0, 1.0]]))),
            &[std::f64::consts::LN_2, 100.0, 0.0, 1.313_261_7],
            1e-5,
        );
    }
}
