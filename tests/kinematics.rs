//! The hand-written MJCF (assets/a1x.xml) against forward kinematics computed independently
//! from the A1X joint table (src/arm.rs, nalgebra only).

use pact::arm::{self, ARM_DOF, JOINTS};
use pact::config::Config;
use pact::env::sim::SimEnv;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn assert_model_matches_table(env: &mut SimEnv, q: &[f64; ARM_DOF]) {
    let model = env.model_tcp_in_base(q);
    let table = arm::tcp_in_base(q);
    let position_error_m = (model.translation.vector - table.translation.vector).norm();
    let rotation_error_rad = model.rotation.angle_to(&table.rotation);
    assert!(position_error_m < 1e-3, "q = {q:?}: TCP differs by {position_error_m} m");
    assert!(rotation_error_rad < 1e-3, "q = {q:?}: TCP rotation differs by {rotation_error_rad} rad");
}

#[test]
fn model_tcp_matches_independent_fk_at_named_poses() {
    let mut env = SimEnv::new(&Config::default()).unwrap();
    for q in [[0.0; ARM_DOF], arm::HOME_POSE_RAD, arm::TOOL_DOWN_POSE_RAD, [0.5, 1.2, -0.4, -1.0, 0.7, 1.5]] {
        assert_model_matches_table(&mut env, &q);
    }
}

#[test]
fn model_tcp_matches_independent_fk_at_random_poses_within_limits() {
    let mut env = SimEnv::new(&Config::default()).unwrap();
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..200 {
        let q: [f64; ARM_DOF] = std::array::from_fn(|i| rng.random_range(JOINTS[i].lower_rad..=JOINTS[i].upper_rad));
        assert_model_matches_table(&mut env, &q);
    }
}

#[test]
fn model_joint_limits_and_axes_follow_the_table() {
    let env = SimEnv::new(&Config::default()).unwrap();
    let model = env.model();
    for joint in &JOINTS {
        let id = model.name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, joint.name).unwrap();
        assert_eq!(model.jnt_range()[id], [joint.lower_rad, joint.upper_rad], "{}", joint.name);
        assert_eq!(model.jnt_axis()[id], joint.axis, "{}", joint.name);
    }
}
