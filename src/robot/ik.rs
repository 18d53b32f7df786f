//! Differential inverse kinematics: damped least squares on the TCP Jacobian.
//!
//! `dq = J^T (J J^T + lambda^2 I)^-1 e`, with `e` the 6-D pose error (position, then rotation as
//! a rotation vector, both in the base frame) and `J` the 6 x 6 site Jacobian of the arm joints
//! (rows: linear then angular velocity). The iteration around it (re-evaluating J) lives with
//! whoever owns the kinematics: the MuJoCo env, or the real-arm env with its own model.

use nalgebra::{Isometry3, Matrix6, Vector6};

/// Pose error `target - current`: position (m) then rotation vector of `R_t R_c^T` (rad).
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// One damped-least-squares step for the joint change that reduces `error`.
pub fn dls_step(jacobian: &Matrix6<f64>, error: &Vector6<f64>, damping: f64) -> Vector6<f64> {
    let jjt = jacobian * jacobian.transpose() + Matrix6::identity() * (damping * damping);
    // J J^T + lambda^2 I is symmetric positive definite for lambda > 0: Cholesky always works.
    let solved = jjt.cholesky().expect("J J^T + lambda^2 I is positive definite").solve(error);
    jacobian.transpose() * solved
}

/// Whether an error is within tolerance (rotation tolerance is 10x the position one, in rad).
pub fn converged(error: &Vector6<f64>, tolerance_m: f64) -> bool {
    error.fixed_rows::<3>(0).norm() < tolerance_m
        && error.fixed_rows::<3>(3).norm() < 10.0 * tolerance_m
}

/// The Jacobian of `fk` at `q` by central differences (rows: linear then angular velocity, base
/// frame): for an arm without a MuJoCo model at hand (the real-arm env uses `arm::tcp_in_base`).
pub fn numeric_jacobian(fk: &dyn Fn(&[f64; 6]) -> Isometry3<f64>, q: &[f64; 6]) -> Matrix6<f64> {
    const H: f64 = 1e-6;
    let mut jacobian = Matrix6::zeros();
    for j in 0..6 {
        let (mut plus, mut minus) = (*q, *q);
        plus[j] += H;
        minus[j] -= H;
        let column = pose_error(&fk(&minus), &fk(&plus)) / (2.0 * H);
        jacobian.set_column(j, &column);
    }
    jacobian
}

/// DLS iterations from `seed` towards `target` with forward kinematics `fk`, each joint kept in
/// `[lower + margin, upper - margin]` by `clamp`. Returns the joints and whether `clamp` acted.
pub fn solve(
    fk: &dyn Fn(&[f64; 6]) -> Isometry3<f64>,
    clamp: &dyn Fn(&mut [f64; 6]) -> bool,
    seed: [f64; 6],
    target: &Isometry3<f64>,
    iterations: usize,
    tolerance_m: f64,
    damping: f64,
) -> ([f64; 6], bool) {
    let mut q = seed;
    let mut limited = false;
    for _ in 0..iterations {
        let error = pose_error(&fk(&q), target);
        if converged(&error, tolerance_m) {
            break;
        }
        let dq = dls_step(&numeric_jacobian(fk, &q), &error, damping);
        for (qi, dqi) in q.iter_mut().zip(dq.iter()) {
            *qi += dqi;
        }
        limited |= clamp(&mut q);
    }
    (q, limited)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn identity_jacobian_step_is_the_shrunk_error() {
        // J = I: dq = (1 + lambda^2)^-1 e.
        let e = Vector6::new(0.01, -0.02, 0.03, 0.1, 0.0, -0.1);
        let dq = dls_step(&Matrix6::identity(), &e, 0.5);
        assert!((dq - e / 1.25).norm() < 1e-12);
    }

    #[test]
    fn diagonal_jacobian_is_inverted_per_axis_without_damping_effects_at_small_lambda() {
        let j = Matrix6::from_diagonal(&Vector6::new(2.0, 0.5, 1.0, 4.0, 1.0, 0.25));
        let e = Vector6::new(0.2, 0.1, -0.3, 0.4, 0.0, 0.05);
        let dq = dls_step(&j, &e, 1e-6);
        // J_ii dq_i = e_i  ->  dq = (0.1, 0.2, -0.3, 0.1, 0, 0.2)
        let expected = Vector6::new(0.1, 0.2, -0.3, 0.1, 0.0, 0.2);
        assert!((dq - expected).norm() < 1e-6, "{dq}");
    }

    #[test]
    fn pose_error_of_a_pure_rotation_is_its_rotation_vector() {
        let current =
            Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), UnitQuaternion::identity());
        let target = Isometry3::from_parts(
            Translation3::new(0.1, 0.25, 0.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2),
        );
        let e = pose_error(&current, &target);
        assert!((e - Vector6::new(0.0, 0.05, 0.0, 0.0, 0.0, 0.2)).norm() < 1e-12, "{e}");
        assert!(!converged(&e, 1e-4));
        assert!(converged(&Vector6::new(5e-5, 0.0, 0.0, 5e-4, 0.0, 0.0), 1e-4));
    }

    #[test]
    fn numeric_ik_reaches_a_nearby_pose_of_the_arm_model() {
        let fk = |q: &[f64; 6]| crate::robot::arm::tcp_in_base(q);
        let start = crate::robot::arm::TOOL_DOWN_POSE_RAD;
        let mut goal_q = start;
        goal_q[0] += 0.05;
        goal_q[3] -= 0.04;
        let target = fk(&goal_q);
        let (q, limited) = solve(
            &fk,
            &|q| crate::robot::arm::clamp_to_limits(q, 0.02),
            start,
            &target,
            50,
            1e-5,
            0.01,
        );
        assert!(!limited);
        assert!(converged(&pose_error(&fk(&q), &target), 1e-5), "{q:?}");
    }
}
