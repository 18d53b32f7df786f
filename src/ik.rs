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
    error.fixed_rows::<3>(0).norm() < tolerance_m && error.fixed_rows::<3>(3).norm() < 10.0 * tolerance_m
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
        let current = Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), UnitQuaternion::identity());
        let target = Isometry3::from_parts(
            Translation3::new(0.1, 0.25, 0.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2),
        );
        let e = pose_error(&current, &target);
        assert!((e - Vector6::new(0.0, 0.05, 0.0, 0.0, 0.0, 0.2)).norm() < 1e-12, "{e}");
        assert!(!converged(&e, 1e-4));
        assert!(converged(&Vector6::new(5e-5, 0.0, 0.0, 5e-4, 0.0, 0.0), 1e-4));
    }
}
