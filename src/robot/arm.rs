//! The Galaxea A1X as numbers: the kinematic table (from the vendor URDF) and forward
//! kinematics computed from it with nalgebra.
//!
//! This is deliberately independent of MuJoCo: the MJCF in `assets/a1x.xml` is written by hand
//! from the same table, and a test checks the two agree. The real-arm driver uses the limits here.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Number of arm joints (the gripper is separate).
pub const ARM_DOF: usize = 6;

/// One revolute joint of the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSpec {
    pub name: &'static str,
    /// Joint origin: the child frame's offset in its parent frame (origin rotations are zero).
    pub origin_in_parent_m: [f64; 3],
    /// Rotation axis in the child frame.
    pub axis: [f64; 3],
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub effort_limit_nm: f64,
    pub velocity_limit_rad_per_s: f64,
}

/// The six arm joints, base to wrist.
#[allow(
    clippy::approx_constant,
    reason = "the vendor's limits as printed (notes/a1x.md), not pi rounded by us"
)]
pub const JOINTS: [JointSpec; ARM_DOF] = [
    JointSpec {
        name: "arm_joint1",
        origin_in_parent_m: [0.0, 0.0, 0.08605],
        axis: [0.0, 0.0, 1.0],
        lower_rad: -2.8798,
        upper_rad: 2.8798,
        effort_limit_nm: 27.0,
        velocity_limit_rad_per_s: 10.472,
    },
    JointSpec {
        name: "arm_joint2",
        origin_in_parent_m: [0.0, 0.03075, 0.04925],
        axis: [0.0, 1.0, 0.0],
        lower_rad: 0.0,
        upper_rad: 3.1416,
        effort_limit_nm: 50.0,
        velocity_limit_rad_per_s: 12.566,
    },
    JointSpec {
        name: "arm_joint3",
        origin_in_parent_m: [-0.3, 0.00025, 0.0],
        axis: [0.0, 1.0, 0.0],
        lower_rad: -3.3161,
        upper_rad: 0.0,
        effort_limit_nm: 27.0,
        velocity_limit_rad_per_s: 10.472,
    },
    JointSpec {
        name: "arm_joint4",
        origin_in_parent_m: [0.1747, 0.0005, 0.075485],
        axis: [0.0, 1.0, 0.0],
        lower_rad: -1.5708,
        upper_rad: 1.5708,
        effort_limit_nm: 14.0,
        velocity_limit_rad_per_s: 32.987,
    },
    JointSpec {
        name: "arm_joint5",
        origin_in_parent_m: [0.08, -0.031498, 0.0405],
        axis: [0.0, 0.0, 1.0],
        lower_rad: -1.5708,
        upper_rad: 1.5708,
        effort_limit_nm: 14.0,
        velocity_limit_rad_per_s: 32.987,
    },
    JointSpec {
        name: "arm_joint6",
        origin_in_parent_m: [0.022503, 0.0, -0.0405],
        axis: [1.0, 0.0, 0.0],
        lower_rad: -2.8798,
        upper_rad: 2.8798,
        effort_limit_nm: 14.0,
        velocity_limit_rad_per_s: 32.987,
    },
];

/// gripper_link in arm_link6 (a fixed joint).
pub const GRIPPER_IN_LINK6_M: [f64; 3] = [0.08165, 0.0, 0.0];
/// The TCP, between the fingertips, in gripper_link.
pub const TCP_IN_GRIPPER_M: [f64; 3] = [0.045, 0.0, 0.0];
/// Each finger travels this far from closed (prismatic, coupled).
pub const FINGER_TRAVEL_M: f64 = 0.05;
/// The vendor's suggested home pose.
pub const HOME_POSE_RAD: [f64; ARM_DOF] = [0.0, 1.0, -1.6, 0.6, 0.0, 0.0];
/// A pose with the tool pointing straight down about 0.3 m in front of the base: the seed for
/// solving start poses of table-top tasks (j2 + j3 + j4 = pi/2 points the tool's +x down).
pub const TOOL_DOWN_POSE_RAD: [f64; ARM_DOF] = [0.0, 1.963, -1.325, 0.933, 0.0, 0.0];

/// The links forward kinematics places, base to tool: `arm_link1` .. `arm_link6`, then
/// `gripper_link` (the MJCF's and the URDF's body names).
pub const LINK_NAMES: [&str; ARM_DOF + 1] =
    ["arm_link1", "arm_link2", "arm_link3", "arm_link4", "arm_link5", "arm_link6", "gripper_link"];

/// The base frame's name (the world frame of the simulation).
pub const BASE_LINK: &str = "base_link";

/// Pose of each of [`LINK_NAMES`] in the base frame for joint positions `q_rad`, from the
/// joint table alone.
pub fn link_poses_in_base(q_rad: &[f64; ARM_DOF]) -> [Isometry3<f64>; ARM_DOF + 1] {
    let mut links = [Isometry3::identity(); ARM_DOF + 1];
    let mut pose = Isometry3::identity();
    for (i, (joint, &q)) in JOINTS.iter().zip(q_rad).enumerate() {
        let origin = Translation3::from(Vector3::from(joint.origin_in_parent_m));
        let axis = nalgebra::Unit::new_normalize(Vector3::from(joint.axis));
        pose *= Isometry3::from_parts(origin, UnitQuaternion::from_axis_angle(&axis, q));
        links[i] = pose;
    }
    links[ARM_DOF] = pose * Translation3::from(Vector3::from(GRIPPER_IN_LINK6_M));
    links
}

/// Pose of the TCP in the base frame for joint positions `q_rad`, from the joint table alone.
pub fn tcp_in_base(q_rad: &[f64; ARM_DOF]) -> Isometry3<f64> {
    link_poses_in_base(q_rad)[ARM_DOF] * Translation3::from(Vector3::from(TCP_IN_GRIPPER_M))
}

/// The arm as a kinematic URDF, written from the joint table: links, revolute joints with
/// their axes and limits, the fixed gripper link. No meshes or inertials (the table has
/// none); the `<mujoco>` element lets MuJoCo load it as it is (it bounds the missing masses)
/// and other URDF readers skip it. Recordings carry it so viewers can draw the frame tree.
pub fn urdf() -> String {
    let mut xml = String::from("<?xml version=\"1.0\"?>\n<robot name=\"a1x\">\n");
    xml.push_str("  <mujoco><compiler boundmass=\"0.001\" boundinertia=\"0.000001\" discardvisual=\"false\"/></mujoco>\n");
    xml.push_str(&format!("  <link name=\"{BASE_LINK}\"/>\n"));
    for name in LINK_NAMES {
        xml.push_str(&format!("  <link name=\"{name}\"/>\n"));
    }
    let xyz = |v: [f64; 3]| format!("{} {} {}", v[0], v[1], v[2]);
    for (i, joint) in JOINTS.iter().enumerate() {
        let parent = if i == 0 { BASE_LINK } else { LINK_NAMES[i - 1] };
        xml.push_str(&format!(
            "  <joint name=\"{}\" type=\"revolute\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{}\"/>\n    \
             <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n    <axis xyz=\"{}\"/>\n    \
             <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>\n  </joint>\n",
            joint.name,
            LINK_NAMES[i],
            xyz(joint.origin_in_parent_m),
            xyz(joint.axis),
            joint.lower_rad,
            joint.upper_rad,
            joint.effort_limit_nm,
            joint.velocity_limit_rad_per_s,
        ));
    }
    xml.push_str(&format!(
        "  <joint name=\"gripper_fixed\" type=\"fixed\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    \
         <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n  </joint>\n</robot>\n",
        LINK_NAMES[ARM_DOF - 1],
        LINK_NAMES[ARM_DOF],
        xyz(GRIPPER_IN_LINK6_M)
    ));
    xml
}

/// Clamps joint positions to the limits shrunk by `margin_rad`; returns whether any moved.
pub fn clamp_to_limits(q_rad: &mut [f64; ARM_DOF], margin_rad: f64) -> bool {
    let mut clamped = false;
    for (q, joint) in q_rad.iter_mut().zip(&JOINTS) {
        let limited = q.clamp(joint.lower_rad + margin_rad, joint.upper_rad - margin_rad);
        clamped |= limited != *q;
        *q = limited;
    }
    clamped
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn zero_pose_tcp_is_the_sum_of_offsets() {
        // At q = 0 every frame is parallel to the base, so the TCP is the plain sum of offsets.
        let p = tcp_in_base(&[0.0; ARM_DOF]).translation.vector;
        let x = -0.3 + 0.1747 + 0.08 + 0.022503 + 0.08165 + 0.045;
        let y = 0.03075 + 0.00025 + 0.0005 - 0.031498;
        let z = 0.08605 + 0.04925 + 0.075485 + 0.0405 - 0.0405;
        assert!((p - Vector3::new(x, y, z)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn pitch_sum_of_half_pi_points_the_tool_down() {
        let pose = tcp_in_base(&TOOL_DOWN_POSE_RAD);
        let tool_axis = pose.rotation * Vector3::x();
        assert!((tool_axis - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-3, "{tool_axis}");
        assert!(
            (TOOL_DOWN_POSE_RAD[1] + TOOL_DOWN_POSE_RAD[2] + TOOL_DOWN_POSE_RAD[3] - FRAC_PI_2)
                .abs()
                < 1e-3
        );
    }

    #[test]
    fn base_yaw_rotates_the_tcp_about_z() {
        let a = tcp_in_base(&HOME_POSE_RAD).translation.vector;
        let mut q = HOME_POSE_RAD;
        q[0] = FRAC_PI_2;
        let b = tcp_in_base(&q).translation.vector;
        assert!((b - Vector3::new(-a.y, a.x, a.z)).norm() < 1e-12);
    }

    #[test]
    fn clamping_respects_the_margin() {
        let mut q = [10.0, -1.0, 1.0, 0.0, 0.0, -10.0];
        assert!(clamp_to_limits(&mut q, 0.02));
        assert_eq!(q[0], 2.8798 - 0.02);
        assert_eq!(q[1], 0.02);
        assert_eq!(q[2], -0.02);
        assert_eq!(q[5], -2.8798 + 0.02);
        let mut inside = HOME_POSE_RAD;
        assert!(!clamp_to_limits(&mut inside, 0.02));
    }
}
