//! Where the TCP may go, and the tool-frame conventions everything else measures with.
//!
//! The A1X tool axis is +x of gripper_link (and of the TCP site). "Down" is -z of the base
//! frame. Table-top tasks keep the tool within `max_tilt_rad` of pointing down; the yaw about
//! the tool axis is free (joint 6 and the joint limits bound it).

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The tool axis (+x of the TCP frame) in the base frame.
pub fn tool_axis(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    rotation * Vector3::x()
}

/// Angle between the tool axis and straight down (rad, in [0, pi]).
pub fn tilt_from_down_rad(rotation: &UnitQuaternion<f64>) -> f64 {
    let axis = tool_axis(rotation);
    let down = -Vector3::z();
    // atan2 stays accurate near zero tilt, where acos of the dot product does not.
    axis.cross(&down).norm().atan2(axis.dot(&down))
}

/// The rotation (axis times angle, rad, base frame) that would bring the tool axis back to
/// straight down: what an operator turns to level a tilted tool.
pub fn tilt_correction_rad(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    let tilt_axis = tool_axis(rotation).cross(&-Vector3::z());
    if tilt_axis.norm() > 1e-9 {
        tilt_axis.normalize() * tilt_from_down_rad(rotation)
    } else {
        Vector3::zeros()
    }
}

/// Yaw of the tool about the vertical (rad): the heading of the tool's +y axis, measured so
/// that the pose `Rz(psi) * Ry(pi/2)` (tool straight down, rotated by psi) has yaw psi.
pub fn tool_yaw_rad(rotation: &UnitQuaternion<f64>) -> f64 {
    let y = rotation * Vector3::y();
    (-y.x).atan2(y.y)
}

/// The pose with the tool straight down, yawed by `yaw_rad`, at `position_m`.
pub fn tool_down_pose(position_m: Vector3<f64>, yaw_rad: f64) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
    Isometry3::from_parts(Translation3::from(position_m), rotation)
}

/// Wraps an angle into [-period/2, period/2): the yaw error of a shape that looks the same
/// after turning by `period_rad`.
pub fn wrap_symmetric(angle_rad: f64, period_rad: f64) -> f64 {
    (angle_rad + period_rad / 2.0).rem_euclid(period_rad) - period_rad / 2.0
}

/// Wraps an angle into [-pi/4, pi/4): the yaw error of a square peg in a square hole.
pub fn wrap_quarter_turn(angle_rad: f64) -> f64 {
    wrap_symmetric(angle_rad, std::f64::consts::FRAC_PI_2)
}

/// What clipping changed, counted by the env and logged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Clipped {
    pub position: bool,
    pub tilt: bool,
}

impl Clipped {
    pub fn any(&self) -> bool {
        self.position || self.tilt
    }
}

/// The TCP box and tilt limit, in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    pub tcp_min_in_base_m: Vector3<f64>,
    pub tcp_max_in_base_m: Vector3<f64>,
    pub max_tilt_rad: f64,
}

impl From<&WorkspaceConfig> for Workspace {
    fn from(config: &WorkspaceConfig) -> Self {
        Self {
            tcp_min_in_base_m: Vector3::from(config.tcp_min_in_base_m),
            tcp_max_in_base_m: Vector3::from(config.tcp_max_in_base_m),
            max_tilt_rad: config.max_tilt_rad,
        }
    }
}

impl Workspace {
    /// Clips a TCP target into the box and within the tilt limit. The tilt is reduced by the
    /// smallest rotation that does it, so the yaw about the tool axis is kept.
    pub fn clip(&self, target: &Isometry3<f64>) -> (Isometry3<f64>, Clipped) {
        let position = target.translation.vector;
        let clipped_position =
            position.zip_zip_map(&self.tcp_min_in_base_m, &self.tcp_max_in_base_m, |p, lo, hi| {
                p.clamp(lo, hi)
            });
        let mut rotation = target.rotation;
        let tilt = tilt_from_down_rad(&rotation);
        let mut clipped = Clipped { position: clipped_position != position, tilt: false };
        if tilt > self.max_tilt_rad {
            let axis = tool_axis(&rotation).cross(&-Vector3::z());
            // At tilt = pi the axis is undefined; any horizontal axis brings the tool back.
            let axis = Unit::try_new(axis, 1e-9).unwrap_or(Vector3::y_axis());
            rotation = UnitQuaternion::from_axis_angle(&axis, tilt - self.max_tilt_rad) * rotation;
            clipped.tilt = true;
        }
        (Isometry3::from_parts(Translation3::from(clipped_position), rotation), clipped)
    }

    pub fn contains(&self, position_m: &Vector3<f64>) -> bool {
        (0..3).all(|i| {
            position_m[i] >= self.tcp_min_in_base_m[i] && position_m[i] <= self.tcp_max_in_base_m[i]
        })
    }
}

/// Where the TCP may go. Targets outside are clipped before IK, never passed through.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Lower corner of the TCP box, base frame.
    pub tcp_min_in_base_m: [f64; 3],
    /// Upper corner of the TCP box, base frame.
    pub tcp_max_in_base_m: [f64; 3],
    /// Largest angle between the tool axis and straight down.
    pub max_tilt_rad: f64,
    /// Joint targets stay this far inside the joint limits.
    pub joint_limit_margin_rad: f64,
}

impl Default for WorkspaceConfig {
    /// `[workspace]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "workspace")
    }
}

impl WorkspaceConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x < y)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        for axis in 0..3 {
            if !(self.tcp_min_in_base_m[axis] < self.tcp_max_in_base_m[axis]) {
                return Err((
                    "workspace.tcp_min_in_base_m",
                    format!("must be below tcp_max_in_base_m on every axis (axis {axis})"),
                ));
            }
        }
        if !(self.max_tilt_rad >= 0.0 && self.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return Err((
                "workspace.max_tilt_rad",
                format!("must be in [0, pi/2), got {}", self.max_tilt_rad),
            ));
        }
        Ok(())
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn workspace() -> Workspace {
        Workspace {
            tcp_min_in_base_m: Vector3::new(0.1, -0.2, 0.05),
            tcp_max_in_base_m: Vector3::new(0.4, 0.2, 0.3),
            max_tilt_rad: 0.3,
        }
    }

    #[test]
    fn tool_down_pose_has_zero_tilt_and_its_yaw() {
        for yaw in [-1.0, 0.0, 0.4, 2.0] {
            let pose = tool_down_pose(Vector3::zeros(), yaw);
            assert!(tilt_from_down_rad(&pose.rotation) < 1e-9);
            assert!((tool_yaw_rad(&pose.rotation) - yaw).abs() < 1e-9);
        }
    }

    #[test]
    fn positions_outside_the_box_are_clipped_to_its_faces() {
        let target = tool_down_pose(Vector3::new(0.5, -0.3, 0.0), 0.0);
        let (clipped, what) = workspace().clip(&target);
        assert_eq!(clipped.translation.vector, Vector3::new(0.4, -0.2, 0.05));
        assert_eq!(what, Clipped { position: true, tilt: false });
        let inside = tool_down_pose(Vector3::new(0.2, 0.0, 0.1), 0.0);
        assert_eq!(workspace().clip(&inside).1, Clipped::default());
        assert_eq!(workspace().clip(&inside).0, inside);
    }

    #[test]
    fn tilt_beyond_the_limit_is_reduced_to_the_limit_keeping_yaw() {
        let yaw = 0.7;
        let tilted = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.8)
            * tool_down_pose(Vector3::zeros(), yaw).rotation;
        let target = Isometry3::from_parts(Translation3::new(0.2, 0.0, 0.1), tilted);
        assert!((tilt_from_down_rad(&tilted) - 0.8).abs() < 1e-9);
        let (clipped, what) = workspace().clip(&target);
        assert!(what.tilt && !what.position);
        assert!((tilt_from_down_rad(&clipped.rotation) - 0.3).abs() < 1e-9);
        // The smallest correction: 0.5 rad about a horizontal axis, moving the tool axis in
        // the vertical plane it was in (no twist about the tool axis is added).
        let correction = clipped.rotation * tilted.inverse();
        assert!((correction.angle() - 0.5).abs() < 1e-9);
        assert!(correction.axis().unwrap().z.abs() < 1e-9);
        let plane = nalgebra::Matrix3::from_columns(&[
            tool_axis(&clipped.rotation),
            tool_axis(&tilted),
            -Vector3::z(),
        ]);
        assert!(plane.determinant().abs() < 1e-9);
    }

    #[test]
    fn quarter_turn_wrapping() {
        assert!((wrap_quarter_turn(0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_quarter_turn(FRAC_PI_2 + 0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_quarter_turn(-FRAC_PI_2 - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_quarter_turn(FRAC_PI_4 + 0.01) - (-FRAC_PI_4 + 0.01)).abs() < 1e-12);
    }
}
